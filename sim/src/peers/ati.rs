//! The simulated ATI serial F/T controller: the far end of `controller::serial::AtiSensor`.
//!
//! It answers the ASCII command set the driver uses — each command echoed with CR LF and
//! followed by the `>` prompt: `CD B` / `CD A` (binary / ASCII output), `SB` (bias at the
//! present load), `SZ` (remove the bias), `QS` (stream; any received byte stops it) — and
//! streams records computed from a [`WrenchSource`] at the sensor's rate, never faster than
//! the configured baud rate carries 13-byte records. Counts beyond the `i16` range saturate
//! and set the status byte.

use std::io;
use std::sync::Arc;
use std::time::Duration;

use controller::hw::Wrench;
use controller::serial::ati::{self, Record};
use controller::serial::serialport::TTYPort;

use super::model::WrenchSource;
use super::{DeviceThread, Pacer, Unplug, host_gone, lock, pty_pair, read_available, write_frame};

/// The status bit the simulated controller sets when a gauge saturates.
pub const STATUS_SATURATED: u8 = 0x01;

/// Settings of the simulated F/T controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AtiPeerConfig {
    /// Counts per newton of the simulated calibration.
    pub counts_per_n: f64,
    /// Counts per newton-metre.
    pub counts_per_nm: f64,
    /// The sensor's own output rate, Hz (limited further by `baud`). Default 7000.
    pub rate_hz: f64,
    /// The line's baud rate: records go out at most at `baud / 130` per second. Default 115200.
    pub baud: u32,
}

impl AtiPeerConfig {
    /// A controller with this calibration, at its default rates.
    pub fn new(counts_per_n: f64, counts_per_nm: f64) -> Self {
        Self {
            counts_per_n,
            counts_per_nm,
            rate_hz: 7000.0,
            baud: 115_200,
        }
    }

    /// Records per second actually streamed.
    pub fn stream_rate_hz(&self) -> f64 {
        self.rate_hz.min(ati::max_records_per_s(self.baud))
    }
}

/// What the simulated controller is doing, as seen from outside.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AtiPeerStatus {
    /// Streaming records now.
    pub streaming: bool,
    /// Binary output selected.
    pub binary: bool,
    /// Records sent.
    pub records: u64,
    /// Commands received (each CR-terminated line).
    pub commands: u64,
    /// `SB` commands executed.
    pub biases: u64,
    /// Times `QS` started a stream.
    pub streams_started: u64,
    /// False once the thread ended (host gone, or unplugged).
    pub running: bool,
}

#[derive(Debug, Default)]
struct Control {
    stall: bool,
    status: u8,
    misalign: usize,
    drop: usize,
    unplug: bool,
}

impl Unplug for Control {
    fn unplug(&mut self) {
        self.unplug = true;
    }
}

type Shared = super::Shared<Control, AtiPeerStatus>;

/// A running simulated F/T controller. Dropping it pulls the cable and joins the thread.
#[derive(Debug)]
pub struct AtiPeer {
    dev: DeviceThread<Control, AtiPeerStatus>,
}

impl AtiPeer {
    /// Starts the device on a new pseudo-terminal pair, loaded by `source`. Returns it with
    /// the host's end of the pair.
    pub fn spawn<W: WrenchSource + 'static>(
        cfg: AtiPeerConfig,
        source: W,
    ) -> io::Result<(Self, TTYPort)> {
        let (master, slave, path) = pty_pair()?;
        let shared = Shared::new(AtiPeerStatus {
            running: true,
            ..AtiPeerStatus::default()
        });
        let device = Device {
            cfg,
            source,
            port: master,
            shared: Arc::clone(&shared),
            line: Vec::with_capacity(64),
            bias: Wrench::zero(),
            status: AtiPeerStatus {
                running: true,
                ..AtiPeerStatus::default()
            },
        };
        let dev = DeviceThread::spawn("sim-ati-peer", path, shared, move || device.run())?;
        Ok((Self { dev }, slave))
    }

    /// The host end's device path (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        self.dev.path()
    }

    /// A snapshot of the device.
    pub fn status(&self) -> AtiPeerStatus {
        self.dev.status()
    }

    /// Stops (or resumes) streaming output while still "streaming" (a hung controller).
    pub fn stall(&self, on: bool) {
        self.dev.ctl().stall = on;
    }

    /// Sets the status byte of the records from now on (0: healthy).
    pub fn set_status(&self, status: u8) {
        self.dev.ctl().status = status;
    }

    /// Inserts `n` stray bytes into the stream once (a glitch that shifts the alignment).
    pub fn misalign(&self, n: usize) {
        self.dev.ctl().misalign += n;
    }

    /// Loses the first `n` bytes of the next record (a byte dropped on the line).
    pub fn drop_bytes(&self, n: usize) {
        self.dev.ctl().drop += n;
    }

    /// Pulls the cable: closes the device's end and waits for the thread.
    pub fn unplug(mut self) {
        self.dev.stop();
    }
}

/// Line faults to apply to the next record.
#[derive(Debug, Clone, Copy)]
struct Glitch {
    /// Stray bytes before it.
    extra: usize,
    /// Bytes of it lost.
    lost: usize,
}

struct Device<W> {
    cfg: AtiPeerConfig,
    source: W,
    port: TTYPort,
    shared: Arc<Shared>,
    line: Vec<u8>,
    bias: Wrench,
    status: AtiPeerStatus,
}

impl<W: WrenchSource> Device<W> {
    fn run(mut self) {
        let period = Duration::from_secs_f64(1.0 / self.cfg.stream_rate_hz().max(1.0));
        let mut pacer = Pacer::new(period);
        let mut buf = [0u8; 256];
        loop {
            let (stall, status, glitch, unplug) = {
                let mut c = lock(&self.shared.ctl);
                let glitch = Glitch {
                    extra: core::mem::take(&mut c.misalign),
                    lost: core::mem::take(&mut c.drop),
                };
                (c.stall, c.status, glitch, c.unplug)
            };
            if unplug {
                break;
            }
            let n = match read_available(&mut self.port, &mut buf) {
                Ok(n) => n,
                Err(e) if host_gone(&e) => break,
                Err(_) => 0,
            };
            let mut ok = true;
            for &b in &buf[..n] {
                ok &= self.on_byte(b, pacer.t_s()).is_ok();
            }
            if self.status.streaming && !stall {
                ok &= self.stream(pacer.t_s(), status, glitch).is_ok();
            }
            if !ok {
                break;
            }
            *lock(&self.shared.status) = self.status;
            pacer.wait();
        }
        self.status.running = false;
        *lock(&self.shared.status) = self.status;
    }

    fn say(&mut self, bytes: &[u8]) -> io::Result<()> {
        write_frame(&mut self.port, bytes).map(|_| ())
    }

    fn on_byte(&mut self, b: u8, t_s: f64) -> io::Result<()> {
        if self.status.streaming {
            // Any byte stops the stream; the controller then prompts.
            self.status.streaming = false;
            return self.say(b"\r\n>");
        }
        if b != b'\r' {
            if self.line.len() < 64 {
                self.line.push(b);
            }
            return Ok(());
        }
        let line = core::mem::take(&mut self.line);
        let cmd = String::from_utf8_lossy(&line).trim().to_ascii_uppercase();
        self.status.commands += 1;
        let mut answer = line.clone();
        answer.extend_from_slice(b"\r\n");
        self.say(&answer)?;
        match cmd.as_str() {
            "" => {}
            "CD B" => self.status.binary = true,
            "CD A" => self.status.binary = false,
            "SB" => {
                self.bias = self.source.wrench(t_s);
                self.status.biases += 1;
            }
            "SZ" => self.bias = Wrench::zero(),
            "QS" => {
                self.status.streaming = true;
                self.status.streams_started += 1;
                return Ok(()); // records follow the echo, no prompt
            }
            _ => self.say(b"Error\r\n")?,
        }
        self.say(b">")
    }

    fn stream(&mut self, t_s: f64, status: u8, glitch: Glitch) -> io::Result<()> {
        let w = self.source.wrench(t_s);
        let values = [
            (w.force_n.x - self.bias.force_n.x) * self.cfg.counts_per_n,
            (w.force_n.y - self.bias.force_n.y) * self.cfg.counts_per_n,
            (w.force_n.z - self.bias.force_n.z) * self.cfg.counts_per_n,
            (w.torque_nm.x - self.bias.torque_nm.x) * self.cfg.counts_per_nm,
            (w.torque_nm.y - self.bias.torque_nm.y) * self.cfg.counts_per_nm,
            (w.torque_nm.z - self.bias.torque_nm.z) * self.cfg.counts_per_nm,
        ];
        let mut rec = Record {
            status,
            counts: [0; 6],
        };
        for (c, v) in rec.counts.iter_mut().zip(values) {
            let r = v.round();
            if !(f64::from(i16::MIN)..=f64::from(i16::MAX)).contains(&r) {
                rec.status |= STATUS_SATURATED;
            }
            *c = r.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;
        }
        if glitch.extra > 0 {
            // Stray bytes that look like a loaded sensor's data, not like zeros.
            self.say(&vec![0x5A; glitch.extra])?;
        }
        if self.status.binary {
            let bytes = rec.encode();
            self.say(&bytes[glitch.lost.min(bytes.len())..])?;
        } else {
            let c = rec.counts;
            let text = format!(
                "{},{},{},{},{},{},{}\r\n",
                rec.status, c[0], c[1], c[2], c[3], c[4], c[5]
            );
            self.say(text.as_bytes())?;
        }
        self.status.records += 1;
        Ok(())
    }
}
