//! Simulated devices on the far side of the serial links: an ATI serial F/T controller and
//! the retrofitted Puma's joint-servo controller. Each runs in its own thread on its own wall
//! clock and serves the master end of a pseudo-terminal pair; the controller's drivers
//! (`controller::serial`) open the other end exactly as they would open `/dev/ttyUSB0`.
//!
//! Both take their physics from a small trait ([`JointModel`], [`WrenchSource`]) and accept
//! fault injection from the test that runs them (corrupted frames, stalls, a pulled cable).
//! These threads are not real-time code: they allocate and block as they like.

pub mod ati;
pub mod model;
pub mod servo;

use std::io::{self, Read};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use controller::serial::serialport::{SerialPort, TTYPort};

pub use ati::{AtiPeer, AtiPeerConfig, AtiPeerStatus};
pub use model::{ConstantWrench, JointModel, WrenchSource, puma560_servo};
pub use servo::{ServoPeer, ServoPeerConfig, ServoPeerStatus};

/// A pseudo-terminal pair: the device's (master) end, and the host's end with its path.
/// Keep the host end open until the driver has opened the path: a pty whose host side is
/// closed by everyone reads as hung up, and the device thread ends.
pub fn pty_pair() -> io::Result<(TTYPort, TTYPort, String)> {
    let (mut master, slave) = TTYPort::pair().map_err(io::Error::from)?;
    let path = slave
        .name()
        .ok_or_else(|| io::Error::other("the pseudo-terminal has no device path"))?;
    // Reads never wait, so the device thread keeps its own clock; writes wait briefly.
    master
        .set_timeout(Duration::ZERO)
        .map_err(io::Error::from)?;
    Ok((master, slave, path))
}

/// What a device's thread and its handle share: the fault controls the test sets (`C`) and
/// the status the device publishes (`S`).
#[derive(Debug)]
pub(crate) struct Shared<C, S> {
    pub ctl: Mutex<C>,
    pub status: Mutex<S>,
}

impl<C: Default, S> Shared<C, S> {
    pub fn new(status: S) -> Arc<Self> {
        Arc::new(Shared {
            ctl: Mutex::new(C::default()),
            status: Mutex::new(status),
        })
    }
}

/// Locks a mutex shared with a device thread; a thread that panicked holding it leaves the
/// data as it was, which is still the best account of the device.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Fault controls that include pulling the cable.
pub(crate) trait Unplug {
    /// Asks the device thread to close its end and end.
    fn unplug(&mut self);
}

/// A running device thread on its pseudo-terminal. Dropping it pulls the cable and joins the
/// thread.
#[derive(Debug)]
pub(crate) struct DeviceThread<C: Unplug, S> {
    shared: Arc<Shared<C, S>>,
    thread: Option<JoinHandle<()>>,
    path: String,
}

impl<C: Unplug, S: Copy> DeviceThread<C, S> {
    /// Runs `device` on a thread called `name`; `path` is the host end's device path.
    pub fn spawn(
        name: &str,
        path: String,
        shared: Arc<Shared<C, S>>,
        device: impl FnOnce() + Send + 'static,
    ) -> io::Result<Self> {
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(device)?;
        Ok(DeviceThread {
            shared,
            thread: Some(thread),
            path,
        })
    }

    /// The host end's device path (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// A snapshot of the device's status.
    pub fn status(&self) -> S {
        *lock(&self.shared.status)
    }

    /// The fault controls, locked.
    pub fn ctl(&self) -> MutexGuard<'_, C> {
        lock(&self.shared.ctl)
    }
}

impl<C: Unplug, S> DeviceThread<C, S> {
    /// Pulls the cable and waits for the thread.
    pub fn stop(&mut self) {
        lock(&self.shared.ctl).unplug();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl<C: Unplug, S> Drop for DeviceThread<C, S> {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Reads what is waiting on `port` without waiting; `Err` when the host end is gone.
pub(crate) fn read_available(port: &mut TTYPort, buf: &mut [u8]) -> io::Result<usize> {
    match port.read(buf) {
        Ok(n) => Ok(n),
        Err(e) if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock => {
            Ok(0)
        }
        Err(e) => Err(e),
    }
}

/// How long a device waits for the host to take a frame before dropping it.
const WRITE_WAIT: Duration = Duration::from_millis(20);

/// Writes `bytes`, waiting up to [`WRITE_WAIT`] for room; `Ok(false)` when the host stopped
/// reading and the line stayed full (the rest is dropped, as a UART overrun would), `Err`
/// when the host end is gone.
pub(crate) fn write_frame(port: &mut TTYPort, bytes: &[u8]) -> io::Result<bool> {
    use std::io::Write;
    port.set_timeout(WRITE_WAIT).map_err(io::Error::from)?;
    let result = port.write_all(bytes);
    port.set_timeout(Duration::ZERO).map_err(io::Error::from)?;
    match result {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock => {
            Ok(false)
        }
        Err(e) => Err(e),
    }
}

/// Linux `errno` of I/O on a pty master whose slave side is closed.
const EIO: i32 = 5;

/// Whether an I/O error means the host closed its end.
pub(crate) fn host_gone(e: &io::Error) -> bool {
    e.raw_os_error() == Some(EIO) || e.kind() == io::ErrorKind::BrokenPipe
}

/// Absolute deadlines on the wall clock: `wait` sleeps to the next one; after an overrun it
/// skips to the next deadline ahead (a device does not send a burst of stale frames).
#[derive(Debug)]
pub(crate) struct Pacer {
    start: Instant,
    next: Instant,
    period: Duration,
}

impl Pacer {
    pub(crate) fn new(period: Duration) -> Self {
        let now = Instant::now();
        Self {
            start: now,
            next: now + period,
            period,
        }
    }

    /// Seconds since the device started.
    pub(crate) fn t_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    pub(crate) fn wait(&mut self) {
        let now = Instant::now();
        if self.next > now {
            std::thread::sleep(self.next - now);
        }
        self.next += self.period;
        let now = Instant::now();
        while self.next + self.period < now {
            self.next += self.period;
        }
    }
}
