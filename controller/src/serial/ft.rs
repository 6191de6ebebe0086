//! [`AtiSensor`]: the wrist force/torque sensor over the ATI serial F/T controller, as a
//! [`ForceSensor`].
//!
//! The stream has no checksum, so alignment is kept by construction and checked by physics:
//! a stream starts aligned after `QS` on a flushed port; a record with a non-zero status byte,
//! a count beyond the overload range or a jump no real load makes sends the driver through
//! *restart* — stop the stream (CR), let it drain, flush, send `QS`, find its echo — during
//! which `read` returns `Ok(None)`. A non-zero status on the first record after a restart
//! cannot be misalignment and is reported as a device fault. Too many restarts in a window
//! are an error. Taring (`SB`) goes through the same sequence. Everything is a state machine
//! driven by `read`, so no call waits.

use nalgebra::Vector3;

use super::ati::{self, Matcher, Record};
use super::config::{AtiConfig, RESTART_HISTORY};
use super::error::{DeviceFault, FrameFault, Link, OpenError, SerialError};
use super::port::{RawPort, TxQueue};
use super::{ms_to_ns, ns_to_ms};
use crate::hw::{ForceSensor, Wrench, WrenchSample};

const LINK: Link = Link::ForceSensor;
/// Bytes read from the port per `read` system call.
const RX_CHUNK: usize = 256;
/// Read system calls per `read` at most. `read` drains the port until it is empty, so the
/// state it returns is the newest even after the loop fell behind; this only bounds the work
/// (256 × 256 B = 64 KiB, the most a tty buffers).
const MAX_READS: usize = 256;

/// What the link is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FtState {
    /// Records are flowing.
    Streaming,
    /// The stream is being restarted (after a bad record, or for a tare): no samples.
    Restarting,
}

/// Counters of the link since it opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FtStats {
    /// Valid records.
    pub records: u64,
    /// Stream restarts for a bad record (not counting tares, realignments and start-up).
    pub restarts: u64,
    /// Periodic realignments (`realign_every_ms`).
    pub realigns: u64,
    /// Records dropped for a non-zero status byte.
    pub status_errors: u64,
    /// Records dropped for a count beyond the overload range.
    pub range_errors: u64,
    /// Records dropped for an implausible jump.
    pub jump_errors: u64,
    /// Tares done.
    pub tares: u64,
    /// Bytes discarded outside records (answers, drained stream).
    pub discarded_bytes: u64,
}

/// The command sent last, or what was awaited.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Step {
    Stop,
    Binary,
    Bias,
    Stream,
    Records,
}

impl Step {
    fn name(self) -> &'static str {
        match self {
            Step::Stop => "stop (CR)",
            Step::Binary => "CD B",
            Step::Bias => "SB",
            Step::Stream => "QS",
            Step::Records => "the first record",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Streaming,
    /// Stop sent at `since` (`None`: at the next `read`, which knows the time); everything
    /// received is discarded until the drain time is over.
    Stopping {
        since: Option<u64>,
    },
    /// A command was sent; waiting for its prompt.
    AwaitPrompt,
    /// `QS` sent; waiting for its echo.
    AwaitEcho,
}

/// The ATI serial F/T controller as the loop's [`ForceSensor`].
#[derive(Debug)]
pub struct AtiSensor {
    port: RawPort,
    cfg: AtiConfig,
    tx: TxQueue<32>,
    phase: Phase,
    /// When the present restart began, and how long it may take until the echo, ms.
    restart_began: u64,
    restart_limit_ms: u32,
    need_binary: bool,
    need_bias: bool,
    last_cmd: Step,
    /// The step that timed out last (for the start-up's error).
    failed: Step,
    prompt: Matcher,
    echo: Matcher,
    rec: [u8; ati::RECORD_LEN],
    rec_len: usize,
    /// The first record after a restart is aligned by construction.
    first_after_restart: bool,
    prev_counts: Option<[i16; 6]>,
    latest: Option<WrenchSample>,
    last_valid_ns: Option<u64>,
    /// When the present stream began (for the periodic realignment).
    stream_since: Option<u64>,
    seq: u32,
    restart_times: [u64; RESTART_HISTORY],
    restart_next: usize,
    limit_counts: [i32; 6],
    step_counts: [i32; 6],
    stats: FtStats,
}

impl AtiSensor {
    /// Opens `cfg.port` and starts the stream (stop, flush, `CD B`, `QS`, first valid record).
    /// Blocks up to `cfg.open_timeout_ms`: call it before the loop starts.
    pub fn open(cfg: AtiConfig) -> Result<Self, OpenError> {
        cfg.validate()?;
        let port = RawPort::open(LINK, &cfg.port, cfg.baud)?;
        Self::start(port, cfg)
    }

    /// As [`open`](Self::open), on a port opened elsewhere (`cfg.port` is then only a name).
    pub fn with_port(tty: serialport::TTYPort, cfg: AtiConfig) -> Result<Self, OpenError> {
        cfg.validate()?;
        let port = RawPort::from_tty(LINK, tty)?;
        Self::start(port, cfg)
    }

    fn start(port: RawPort, cfg: AtiConfig) -> Result<Self, OpenError> {
        let c = cfg.calibration;
        let counts = |range: f64, per: f64, factor: f64| -> i32 {
            (range * per * factor).min(f64::from(i16::MAX) + 1.0) as i32
        };
        let fl = counts(c.force_range_n, c.counts_per_n, cfg.overload_factor);
        let tl = counts(c.torque_range_nm, c.counts_per_nm, cfg.overload_factor);
        let fs = counts(c.force_range_n, c.counts_per_n, cfg.max_step_fraction).max(1);
        let ts = counts(c.torque_range_nm, c.counts_per_nm, cfg.max_step_fraction).max(1);
        let mut s = Self {
            port,
            tx: TxQueue::default(),
            phase: Phase::Streaming,
            restart_began: 0,
            restart_limit_ms: 0,
            need_binary: true,
            need_bias: false,
            last_cmd: Step::Stop,
            failed: Step::Stop,
            prompt: Matcher::new(ati::PROMPT),
            echo: Matcher::new(ati::STREAM_ECHO),
            rec: [0; ati::RECORD_LEN],
            rec_len: 0,
            first_after_restart: true,
            prev_counts: None,
            latest: None,
            last_valid_ns: None,
            stream_since: None,
            seq: 0,
            restart_times: [0; RESTART_HISTORY],
            restart_next: 0,
            limit_counts: [fl, fl, fl, tl, tl, tl],
            step_counts: [fs, fs, fs, ts, ts, ts],
            stats: FtStats::default(),
            cfg,
        };
        let clock = std::time::Instant::now();
        let now = || clock.elapsed().as_nanos() as u64;
        let fail = |s: &Self, source: SerialError| match source {
            SerialError::Timeout { .. } => OpenError::NoAnswer {
                link: LINK,
                port: s.port.name().to_owned(),
                what: s.failed.name(),
                timeout_ms: s.cfg.restart_timeout_ms,
            },
            source => OpenError::Link {
                port: s.port.name().to_owned(),
                source,
            },
        };
        let limit = s.cfg.restart_timeout_ms;
        s.begin_restart(Some(now()), limit)
            .map_err(|e| fail(&s, e))?;
        let deadline = ms_to_ns(s.cfg.open_timeout_ms);
        loop {
            match s.read(now()) {
                Ok(Some(_)) => break,
                Ok(None) => {}
                Err(e) => return Err(fail(&s, e)),
            }
            if now() > deadline {
                return Err(OpenError::NoAnswer {
                    link: LINK,
                    port: s.port.name().to_owned(),
                    what: "the first record",
                    timeout_ms: s.cfg.open_timeout_ms,
                });
            }
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        // The loop's clock starts anew: the first `read` anchors the timeout.
        s.last_valid_ns = None;
        s.stream_since = None;
        s.latest = None;
        Ok(s)
    }

    /// Streaming or restarting.
    pub fn state(&self) -> FtState {
        if self.phase == Phase::Streaming {
            FtState::Streaming
        } else {
            FtState::Restarting
        }
    }

    /// Counters since the link opened.
    pub fn stats(&self) -> FtStats {
        self.stats
    }

    /// The configuration in use.
    pub fn config(&self) -> &AtiConfig {
        &self.cfg
    }

    /// The port (its name, and the bytes waiting in it).
    pub fn port(&self) -> &RawPort {
        &self.port
    }

    /// Stops the stream and queues the commands that follow the drain.
    /// The limit of a restart that only re-synchronises the stream: the drain plus the
    /// stream's own timeout, so that a device that stops answering is reported as fast
    /// while restarting as while streaming.
    fn quick_restart_ms(&self) -> u32 {
        self.cfg.drain_ms.saturating_add(self.cfg.timeout_ms)
    }

    /// Stops the stream; the restart must reach the echo of `QS` within `limit_ms`.
    fn begin_restart(&mut self, now: Option<u64>, limit_ms: u32) -> Result<(), SerialError> {
        self.restart_limit_ms = limit_ms;
        self.tx.clear();
        self.send(ati::CMD_STOP, Step::Stop)?;
        self.phase = Phase::Stopping { since: now };
        self.restart_began = now.unwrap_or(0);
        self.rec_len = 0;
        self.first_after_restart = true;
        Ok(())
    }

    /// A bad record: restart, and say so when the budget of restarts is spent.
    fn restart_for(&mut self, now: u64, fault: FrameFault) -> Result<(), SerialError> {
        self.stats.restarts += 1;
        self.restart_times[self.restart_next] = now;
        self.restart_next = (self.restart_next + 1) % RESTART_HISTORY;
        let window = ms_to_ns(self.cfg.restart_window_ms);
        let recent = self
            .restart_times
            .iter()
            .filter(|&&t| t != 0 && now.saturating_sub(t) <= window)
            .count();
        self.begin_restart(Some(now), self.quick_restart_ms())?;
        if recent > usize::from(self.cfg.max_restarts) {
            return Err(SerialError::BadFrames {
                link: LINK,
                count: recent as u16,
                window_ms: self.cfg.restart_window_ms,
                last: fault,
            });
        }
        Ok(())
    }

    fn send(&mut self, cmd: &[u8], step: Step) -> Result<(), SerialError> {
        self.last_cmd = step;
        if !self.tx.push(cmd) {
            return Err(SerialError::StalledWrite {
                link: LINK,
                pending: self.tx.pending() as u16,
                calls: 1,
            });
        }
        self.tx.flush(&mut self.port).map(|_| ())
    }

    /// After the drain or a prompt: flush, then the next command of the sequence.
    fn next_command(&mut self) -> Result<(), SerialError> {
        self.port.discard_input()?;
        self.prompt.reset();
        self.echo.reset();
        if self.need_binary {
            self.need_binary = false;
            self.phase = Phase::AwaitPrompt;
            self.send(ati::CMD_BINARY, Step::Binary)
        } else if self.need_bias {
            self.need_bias = false;
            self.phase = Phase::AwaitPrompt;
            self.stats.tares += 1;
            self.send(ati::CMD_BIAS, Step::Bias)
        } else {
            self.phase = Phase::AwaitEcho;
            self.send(ati::CMD_STREAM, Step::Stream)
        }
    }

    /// Checks a complete record; keeps it when valid.
    fn take_record(&mut self, now: u64) -> Result<(), SerialError> {
        let r = Record::parse(&self.rec);
        let first = core::mem::replace(&mut self.first_after_restart, false);
        if r.status != 0 {
            self.stats.status_errors += 1;
            if first {
                self.begin_restart(Some(now), self.quick_restart_ms())?;
                return Err(SerialError::DeviceFault {
                    link: LINK,
                    fault: DeviceFault::FtStatus(r.status),
                });
            }
            return self.restart_for(now, FrameFault::Status(r.status));
        }
        let beyond = |limits: &[i32; 6], values: [i32; 6]| {
            (0..6).find(|&axis| values[axis].abs() > limits[axis])
        };
        if let Some(axis) = beyond(&self.limit_counts, r.counts.map(i32::from)) {
            self.stats.range_errors += 1;
            return self.restart_for(now, FrameFault::Range(axis as u8));
        }
        if let (false, Some(prev)) = (first, self.prev_counts) {
            let mut step = [0i32; 6];
            for ((d, c), p) in step.iter_mut().zip(r.counts).zip(prev) {
                *d = i32::from(c) - i32::from(p);
            }
            if let Some(axis) = beyond(&self.step_counts, step) {
                self.stats.jump_errors += 1;
                return self.restart_for(now, FrameFault::Jump(axis as u8));
            }
        }
        self.prev_counts = Some(r.counts);
        let c = self.cfg.calibration;
        let f = |i: usize| f64::from(r.counts[i]) / c.counts_per_n;
        let t = |i: usize| f64::from(r.counts[i]) / c.counts_per_nm;
        self.seq = self.seq.wrapping_add(1);
        self.latest = Some(WrenchSample {
            sensor: Wrench {
                force_n: Vector3::new(f(0), f(1), f(2)),
                torque_nm: Vector3::new(t(3), t(4), t(5)),
            },
            stamp_ns: now,
            seq: self.seq,
        });
        self.last_valid_ns = Some(now);
        self.stats.records += 1;
        Ok(())
    }

    /// Feeds received bytes through the present phase.
    fn consume(&mut self, now: u64, bytes: &[u8]) -> Result<(), SerialError> {
        let mut i = 0;
        while i < bytes.len() {
            match self.phase {
                Phase::Streaming => {
                    let n = (ati::RECORD_LEN - self.rec_len).min(bytes.len() - i);
                    self.rec[self.rec_len..self.rec_len + n].copy_from_slice(&bytes[i..i + n]);
                    self.rec_len += n;
                    i += n;
                    if self.rec_len == ati::RECORD_LEN {
                        self.rec_len = 0;
                        self.take_record(now)?;
                    }
                }
                Phase::Stopping { .. } => {
                    self.stats.discarded_bytes += (bytes.len() - i) as u64;
                    return Ok(());
                }
                Phase::AwaitPrompt => {
                    let b = bytes[i];
                    i += 1;
                    self.stats.discarded_bytes += 1;
                    if self.prompt.feed(b) {
                        // Whatever follows in this read came before the next command.
                        self.stats.discarded_bytes += (bytes.len() - i) as u64;
                        return self.next_command();
                    }
                }
                Phase::AwaitEcho => {
                    let b = bytes[i];
                    i += 1;
                    self.stats.discarded_bytes += 1;
                    if self.echo.feed(b) {
                        self.phase = Phase::Streaming;
                        self.rec_len = 0;
                        self.first_after_restart = true;
                        self.last_valid_ns = Some(now);
                        self.stream_since = Some(now);
                    }
                }
            }
        }
        Ok(())
    }

    /// Time-driven transitions and timeouts.
    fn tick(&mut self, now: u64) -> Result<(), SerialError> {
        match self.phase {
            Phase::Stopping { since: None } => {
                self.phase = Phase::Stopping { since: Some(now) };
                self.restart_began = now;
                Ok(())
            }
            Phase::Stopping { since: Some(since) } => {
                if now.saturating_sub(since) >= ms_to_ns(self.cfg.drain_ms) {
                    self.next_command()?;
                }
                Ok(())
            }
            Phase::AwaitPrompt | Phase::AwaitEcho => {
                let waited = now.saturating_sub(self.restart_began);
                let limit_ms = self.restart_limit_ms;
                if waited > ms_to_ns(limit_ms) {
                    // Report it, and try again: the device may come back.
                    self.failed = self.last_cmd;
                    match self.last_cmd {
                        Step::Binary => self.need_binary = true,
                        Step::Bias => self.need_bias = true,
                        Step::Stop | Step::Stream | Step::Records => {}
                    }
                    self.begin_restart(Some(now), limit_ms)?;
                    return Err(SerialError::Timeout {
                        link: LINK,
                        silent_ms: ns_to_ms(waited),
                        limit_ms,
                    });
                }
                Ok(())
            }
            Phase::Streaming => {
                let last = *self.last_valid_ns.get_or_insert(now);
                let silent = now.saturating_sub(last);
                if silent > ms_to_ns(self.cfg.timeout_ms) {
                    // Report it, and restart the stream: it resumes if the device comes back.
                    self.failed = Step::Records;
                    self.begin_restart(Some(now), self.quick_restart_ms())?;
                    return Err(SerialError::Timeout {
                        link: LINK,
                        silent_ms: ns_to_ms(silent),
                        limit_ms: self.cfg.timeout_ms,
                    });
                }
                let since = *self.stream_since.get_or_insert(now);
                let every = ms_to_ns(self.cfg.realign_every_ms);
                if every > 0 && now.saturating_sub(since) >= every {
                    self.stats.realigns += 1;
                    self.begin_restart(Some(now), self.quick_restart_ms())?;
                }
                Ok(())
            }
        }
    }
}

impl ForceSensor for AtiSensor {
    type Error = SerialError;

    /// Drains the port, checks every record, returns the newest valid one (if any arrived
    /// since the last call). Never blocks; `Ok(None)` while restarting.
    fn read(&mut self, now_ns: u64) -> Result<Option<WrenchSample>, SerialError> {
        self.tx.flush(&mut self.port)?;
        let mut buf = [0u8; RX_CHUNK];
        for _ in 0..MAX_READS {
            let n = self.port.read(&mut buf)?;
            self.consume(now_ns, &buf[..n])?;
            if n < RX_CHUNK {
                break;
            }
        }
        self.tick(now_ns)?;
        Ok(self.latest.take())
    }

    /// Starts a tare: stops the stream, sends `SB`, restarts the stream. Returns at once;
    /// `read` gives `Ok(None)` until the first biased record (a few ms), so call it with the
    /// tool free and before the gate needs fresh forces.
    fn tare(&mut self) -> Result<(), SerialError> {
        self.need_bias = true;
        self.prev_counts = None;
        // The restart's clock starts at the next `read`, which knows the time.
        self.begin_restart(None, self.cfg.restart_timeout_ms)
    }
}
