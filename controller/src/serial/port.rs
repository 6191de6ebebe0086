//! A serial port for the real-time loop: opened and configured by `serialport` (a `TTYPort`),
//! then used through its file descriptor in non-blocking mode, so that a read or write
//! never waits and never allocates (`serialport`'s own `Read`/`Write` poll with a timeout and
//! build `String` errors). The system calls (`fcntl`, `read`, `write`, `tcflush`) go through
//! `rustix`: safe, allocation-free, errors as `Errno` numbers. [`TxQueue`] holds what the port
//! did not take yet.

use std::os::fd::{AsRawFd, BorrowedFd, RawFd};

use rustix::fs::{OFlags, fcntl_getfl, fcntl_setfl};
use rustix::io::Errno;
use rustix::termios::{QueueSelector, tcflush};

use serialport::{DataBits, FlowControl, Parity, SerialPort, StopBits, TTYPort};

use super::error::{Link, OpenError, SerialError};

/// How often an operation interrupted by a signal is retried before giving up for this call.
const EINTR_RETRIES: usize = 4;

/// A non-blocking serial port on its raw file descriptor.
#[derive(Debug)]
pub struct RawPort {
    /// Owns the descriptor (closed on drop) and keeps `serialport`'s exclusive lock.
    tty: TTYPort,
    fd: RawFd,
    link: Link,
    name: String,
}

impl RawPort {
    /// Opens `path` at `baud`, 8 data bits, no parity, one stop bit, no flow control, in
    /// exclusive mode, then switches it to non-blocking and discards stale input. An empty
    /// `path` is a configuration error of the link's `port` field.
    pub fn open(link: Link, path: &str, baud: u32) -> Result<Self, OpenError> {
        if path.is_empty() {
            return Err(OpenError::Config {
                link,
                field: "port",
                why: "no serial device given",
            });
        }
        let tty = serialport::new(path, baud)
            .data_bits(DataBits::Eight)
            .parity(Parity::None)
            .stop_bits(StopBits::One)
            .flow_control(FlowControl::None)
            .open_native()
            .map_err(|source| OpenError::Port {
                link,
                port: path.to_owned(),
                source,
            })?;
        Self::from_tty(link, tty)
    }

    /// Wraps a port opened elsewhere (a `TTYPort::pair()` end, for instance): switches it to
    /// non-blocking and discards stale input.
    pub fn from_tty(link: Link, tty: TTYPort) -> Result<Self, OpenError> {
        let fd = tty.as_raw_fd();
        let name = tty.name().unwrap_or_else(|| format!("fd {fd}"));
        let mut port = Self {
            tty,
            fd,
            link,
            name,
        };
        let os_error = |port: &RawPort, what: &'static str, e: Errno| OpenError::Port {
            link,
            port: port.name.clone(),
            source: serialport::Error::new(
                serialport::ErrorKind::Io(std::io::Error::from(e).kind()),
                what,
            ),
        };
        let flags =
            fcntl_getfl(port.fd()).map_err(|e| os_error(&port, "fcntl(F_GETFL) failed", e))?;
        fcntl_setfl(port.fd(), flags | OFlags::NONBLOCK)
            .map_err(|e| os_error(&port, "fcntl(F_SETFL, O_NONBLOCK) failed", e))?;
        port.discard_input().map_err(|source| OpenError::Link {
            port: port.name.clone(),
            source,
        })?;
        Ok(port)
    }

    /// The device path (or `fd N` for an unnamed descriptor).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The link this port serves (used in its errors).
    pub fn link(&self) -> Link {
        self.link
    }

    /// Reads what is available into `buf`, without waiting. `Ok(0)` means nothing was
    /// available; a hang-up (end of file) is [`SerialError::Disconnected`].
    pub fn read(&mut self, buf: &mut [u8]) -> Result<usize, SerialError> {
        if buf.is_empty() {
            return Ok(0);
        }
        for _ in 0..EINTR_RETRIES {
            match rustix::io::read(self.fd(), &mut *buf) {
                Ok(n) if n > 0 => return Ok(n),
                // A tty in raw mode reads 0 only at end of file: the other end hung up.
                Ok(_) => return Err(SerialError::Disconnected { link: self.link }),
                Err(Errno::INTR) => continue,
                Err(e) => return self.classify(e),
            }
        }
        Ok(0)
    }

    /// Writes as much of `buf` as the port takes now, without waiting; returns how much.
    pub fn write(&mut self, buf: &[u8]) -> Result<usize, SerialError> {
        if buf.is_empty() {
            return Ok(0);
        }
        for _ in 0..EINTR_RETRIES {
            match rustix::io::write(self.fd(), buf) {
                Ok(n) => return Ok(n),
                Err(Errno::INTR) => continue,
                Err(e) => return self.classify(e),
            }
        }
        Ok(0)
    }

    /// Discards everything received and not read yet (`tcflush(TCIFLUSH)`; does not wait).
    pub fn discard_input(&mut self) -> Result<(), SerialError> {
        tcflush(self.fd(), QueueSelector::IFlush).or_else(|e| self.classify(e).map(|_| ()))
    }

    /// The descriptor, borrowed for as long as `self`.
    fn fd(&self) -> BorrowedFd<'_> {
        // SAFETY: `self.fd` is the descriptor `self.tty` owns and keeps open until it is
        // dropped with `self`; the borrow cannot outlive `self`.
        unsafe { BorrowedFd::borrow_raw(self.fd) }
    }

    /// Maps a failed call's error: would-block is "nothing now", hang-up errors are a
    /// disconnection, anything else is reported with its number.
    fn classify(&self, e: Errno) -> Result<usize, SerialError> {
        match e {
            // EWOULDBLOCK equals EAGAIN on Linux, not everywhere.
            e if e == Errno::AGAIN || e == Errno::WOULDBLOCK => Ok(0),
            Errno::IO | Errno::NXIO | Errno::NODEV | Errno::BADF | Errno::PIPE => {
                Err(SerialError::Disconnected { link: self.link })
            }
            e => Err(SerialError::Io {
                link: self.link,
                errno: e.raw_os_error(),
            }),
        }
    }

    /// Bytes received and not read yet (for benchmarks and diagnostics; outside the real-time
    /// path). The `serialport` handle itself never leaves the port: through it
    /// (`TTYPort::try_clone_native`) anyone could write frames on the line, around the safety
    /// gate whose `GatedCommand` is the only thing the backends send.
    ///
    /// ```compile_fail
    /// fn second_writer(link: &controller::serial::ServoLink) {
    ///     let _ = link.port().tty();
    /// }
    /// ```
    pub fn bytes_to_read(&self) -> Result<u32, SerialError> {
        use serialport::SerialPort;
        self.tty.bytes_to_read().map_err(|_| SerialError::Io {
            link: self.link,
            errno: 0,
        })
    }
}

/// Bytes waiting to be written, in a fixed buffer of `N` bytes.
///
/// The last frame pushed can be replaced while none of its bytes has been sent, so that a
/// newer setpoint supersedes one the port could not take yet instead of queueing behind it.
#[derive(Debug, Clone)]
pub struct TxQueue<const N: usize> {
    buf: [u8; N],
    start: usize,
    end: usize,
    /// Where the last pushed frame begins.
    tail: usize,
}

impl<const N: usize> Default for TxQueue<N> {
    fn default() -> Self {
        Self {
            buf: [0; N],
            start: 0,
            end: 0,
            tail: 0,
        }
    }
}

impl<const N: usize> TxQueue<N> {
    /// Bytes waiting.
    pub fn pending(&self) -> usize {
        self.end - self.start
    }

    /// Drops everything waiting.
    pub fn clear(&mut self) {
        self.start = 0;
        self.end = 0;
        self.tail = 0;
    }

    /// Appends `frame`; false (and nothing queued) when it does not fit.
    pub fn push(&mut self, frame: &[u8]) -> bool {
        if self.end + frame.len() > N {
            self.compact();
        }
        if self.end + frame.len() > N {
            return false;
        }
        self.tail = self.end;
        self.buf[self.end..self.end + frame.len()].copy_from_slice(frame);
        self.end += frame.len();
        true
    }

    /// Replaces the last pushed frame with `frame` when none of its bytes went out yet,
    /// otherwise appends it. False when it does not fit.
    pub fn supersede(&mut self, frame: &[u8]) -> bool {
        if self.pending() > 0 && self.start <= self.tail {
            self.end = self.tail;
        }
        self.push(frame)
    }

    /// Writes what the port takes now; returns the bytes still waiting.
    pub fn flush(&mut self, port: &mut RawPort) -> Result<usize, SerialError> {
        while self.start < self.end {
            let n = port.write(&self.buf[self.start..self.end])?;
            if n == 0 {
                break;
            }
            self.start += n;
        }
        if self.start == self.end {
            self.clear();
        }
        Ok(self.pending())
    }

    fn compact(&mut self) {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.tail = self.tail.saturating_sub(self.start);
            self.start = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_device_path_is_the_links_port_field_not_an_os_error() {
        for link in [Link::ForceSensor, Link::Servo, Link::BoneMonitor] {
            assert!(matches!(
                RawPort::open(link, "", 115_200),
                Err(OpenError::Config {
                    link: l,
                    field: "port",
                    ..
                }) if l == link
            ));
        }
    }

    #[test]
    fn supersede_replaces_an_unsent_frame_only() {
        let mut q = TxQueue::<16>::default();
        assert!(q.push(&[1, 2, 3, 4]));
        assert!(q.supersede(&[5, 6, 7, 8]));
        assert_eq!(&q.buf[q.start..q.end], &[5, 6, 7, 8]);
        // Once sending began, the remainder stays and the new frame queues behind it.
        q.start += 2;
        assert!(q.supersede(&[9, 9, 9, 9]));
        assert_eq!(&q.buf[q.start..q.end], &[7, 8, 9, 9, 9, 9]);
        // The tail frame itself is untouched: it is replaced, the remainder kept.
        assert!(q.supersede(&[1, 1, 1, 1]));
        assert_eq!(&q.buf[q.start..q.end], &[7, 8, 1, 1, 1, 1]);
    }

    #[test]
    fn push_refuses_what_does_not_fit() {
        let mut q = TxQueue::<6>::default();
        assert!(q.push(&[1, 2, 3, 4]));
        assert!(!q.push(&[5, 6, 7]));
        assert_eq!(q.pending(), 4);
        q.start = 3;
        assert!(q.push(&[5, 6, 7]));
        assert_eq!(&q.buf[q.start..q.end], &[4, 5, 6, 7]);
    }

    #[test]
    fn pty_read_write_and_hang_up() {
        use std::io::{Read, Write};
        let (mut master, slave) = TTYPort::pair().unwrap();
        let mut port = RawPort::from_tty(Link::Servo, slave).unwrap();
        let mut buf = [0u8; 8];
        assert_eq!(
            port.read(&mut buf).unwrap(),
            0,
            "nothing to read must not block"
        );
        master.write_all(b"abc").unwrap();
        let mut got = 0;
        for _ in 0..1000 {
            got += port.read(&mut buf[got..]).unwrap();
            if got == 3 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_micros(100));
        }
        assert_eq!(&buf[..3], b"abc");
        assert_eq!(port.write(b"xyz").unwrap(), 3);
        let mut back = [0u8; 3];
        master.read_exact(&mut back).unwrap();
        assert_eq!(&back, b"xyz");
        drop(master);
        assert_eq!(
            port.read(&mut buf),
            Err(SerialError::Disconnected { link: Link::Servo })
        );
        assert_eq!(
            port.write(b"x"),
            Err(SerialError::Disconnected { link: Link::Servo })
        );
    }
}
