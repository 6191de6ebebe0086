//! An emulated bone-reference tracker: a thread on the device (master) end of a
//! pseudo-terminal that speaks the bone-monitor protocol ([`monitor_wire`](super::monitor_wire))
//! as the firmware must (docs/serial.md): it answers start and stop commands, acknowledges
//! them in its poses, and streams one pose per streamed bone per period on its own wall clock,
//! from a pose source the test (or the simulator) gives. Faults are injected from the handle:
//! damaged frames (a bit flipped, bytes lost), garbage between frames, the reference out of
//! sight, a frozen measurement, a device fault, a deaf receiver, a stalled stream, a pulled
//! cable.
//!
//! Not real-time code: it allocates and blocks as it likes. The host end opens the slave
//! (`/dev/pts/N`) exactly as it would a real port.

use std::io::{self, Read, Write};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use serialport::{SerialPort, TTYPort};

use super::monitor_wire::{
    self as wire, BONES, CommandMsg, Decoder, Message, MonitorFault, POSE_FRAME_LEN, PoseMsg,
    commands, status_bits,
};

/// What the pose source is asked for: one bone's reference at one of the device's frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Which bone (0 femur, 1 tibia).
    pub bone: u8,
    /// The frame's sequence number, 32 bits (the wire carries its low 16).
    pub seq: u32,
    /// The device's clock at the measurement, µs since the device started.
    pub time_us: u64,
}

/// Set-up of the emulated tracker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MonitorPeerConfig {
    /// The latency each pose declares, µs.
    pub latency_us: u16,
    /// Report itself as a mechanical linkage (status bit 2).
    pub linkage: bool,
    /// Stream from power-up without a command: (bone mask, rate Hz) — a device left running
    /// by an earlier session.
    pub streaming_at_start: Option<(u8, u16)>,
}

impl Default for MonitorPeerConfig {
    /// An optical tracker: 3 ms of latency, silent until started.
    fn default() -> Self {
        MonitorPeerConfig {
            latency_us: 3000,
            linkage: false,
            streaming_at_start: None,
        }
    }
}

/// What the device did so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MonitorPeerStatus {
    /// Pose frames written (whole or damaged).
    pub frames: u64,
    /// Valid commands received (while not deaf).
    pub commands: u64,
    /// Streaming now.
    pub streaming: bool,
    /// The bones streamed (mask) and the rate, from the last start command.
    pub bones: u8,
    /// Per-bone rate, Hz.
    pub rate_hz: u16,
    /// Sequence numbers of the frames sent damaged (bit flipped or bytes lost).
    pub damaged: Vec<u32>,
    /// Sequence numbers of the frames the line refused, whole or in part (the host had stopped
    /// reading and the pseudo-terminal was full: lost before the driver could see them).
    pub unsent: Vec<u32>,
    /// Sequence number of the newest frame sent.
    pub last_seq: Option<u32>,
    /// Sequence number of the first frame that repeated the last measurement since the newest
    /// [`MonitorPeer::freeze`]`(true)` (a frame formed just before the call is still fresh).
    pub first_frozen_seq: Option<u32>,
    /// The thread ended (the cable pulled, or the host end closed).
    pub ended: bool,
}

#[derive(Debug, Default)]
struct Ctl {
    corrupt: u32,
    drop_bytes: usize,
    garbage: Vec<u8>,
    marker_lost: bool,
    freeze: bool,
    stall: bool,
    deaf: bool,
    fault: Option<MonitorFault>,
    unplug: bool,
}

#[derive(Debug, Default)]
struct Shared {
    ctl: Mutex<Ctl>,
    status: Mutex<MonitorPeerStatus>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The emulated tracker's handle. Dropping it pulls the cable and joins the thread.
#[derive(Debug)]
pub struct MonitorPeer {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl MonitorPeer {
    /// A pseudo-terminal pair with the device on its master end; returns the host end (open it
    /// with `SerialBoneMonitor::with_port`, or take its path).
    pub fn pair(
        cfg: MonitorPeerConfig,
        source: impl FnMut(Tick) -> Option<Isometry3<f64>> + Send + 'static,
    ) -> io::Result<(Self, TTYPort)> {
        let (master, slave) = TTYPort::pair().map_err(io::Error::from)?;
        Ok((Self::spawn(master, cfg, source)?, slave))
    }

    /// Runs the device on `master`. `source` gives the reference's pose in the device frame
    /// (`None`: not seen).
    pub fn spawn(
        mut master: TTYPort,
        cfg: MonitorPeerConfig,
        source: impl FnMut(Tick) -> Option<Isometry3<f64>> + Send + 'static,
    ) -> io::Result<Self> {
        master
            .set_timeout(Duration::ZERO)
            .map_err(io::Error::from)?;
        let shared = Arc::new(Shared::default());
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("monitor-peer".into())
            .spawn(move || {
                Device::new(cfg, Box::new(source)).run(&mut master, &s);
                lock(&s.status).ended = true;
            })?;
        Ok(MonitorPeer {
            shared,
            thread: Some(thread),
        })
    }

    fn ctl(&self) -> MutexGuard<'_, Ctl> {
        lock(&self.shared.ctl)
    }

    /// A snapshot of the device's status.
    pub fn status(&self) -> MonitorPeerStatus {
        lock(&self.shared.status).clone()
    }

    /// Flips one bit in the payload of each of the next `frames` frames.
    pub fn corrupt(&self, frames: u32) {
        self.ctl().corrupt += frames;
    }

    /// The next frame loses its first `bytes` bytes.
    pub fn drop_bytes(&self, bytes: usize) {
        self.ctl().drop_bytes = bytes;
    }

    /// Writes `bytes` before the next frame.
    pub fn garbage(&self, bytes: &[u8]) {
        self.ctl().garbage.extend_from_slice(bytes);
    }

    /// The reference is out of sight (status bit 0 cleared) while `on`.
    pub fn marker_lost(&self, on: bool) {
        self.ctl().marker_lost = on;
    }

    /// Repeats each bone's last measurement (its clock and pose) in new frames while `on`.
    pub fn freeze(&self, on: bool) {
        self.ctl().freeze = on;
    }

    /// Sends nothing while `on` (the stream stalls; commands are still heard).
    pub fn stall(&self, on: bool) {
        self.ctl().stall = on;
    }

    /// Ignores every command while `on`.
    pub fn deaf(&self, on: bool) {
        self.ctl().deaf = on;
    }

    /// Reports itself not OK with `fault` (status bit 1 cleared); `None` clears it.
    pub fn fault(&self, fault: Option<MonitorFault>) {
        self.ctl().fault = fault;
    }

    /// Pulls the cable: the thread closes its end and ends.
    pub fn unplug(&mut self) {
        self.ctl().unplug = true;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for MonitorPeer {
    fn drop(&mut self) {
        self.unplug();
    }
}

type Source = Box<dyn FnMut(Tick) -> Option<Isometry3<f64>> + Send>;

struct Device {
    cfg: MonitorPeerConfig,
    source: Source,
    seq: u32,
    ack: u16,
    streaming: Option<(u8, u16)>,
    /// Each bone's last measurement: its clock and pose (for a frozen device).
    last: [Option<(u32, Option<Isometry3<f64>>)>; BONES as usize],
}

impl Device {
    fn new(cfg: MonitorPeerConfig, source: Source) -> Self {
        Device {
            cfg,
            source,
            seq: 0,
            ack: 0,
            streaming: cfg.streaming_at_start,
            last: [None; BONES as usize],
        }
    }

    fn run(&mut self, port: &mut TTYPort, shared: &Shared) {
        let start = Instant::now();
        let mut next = start;
        let mut dec = Decoder::for_commands();
        let mut buf = [0u8; 256];
        loop {
            if lock(&shared.ctl).unplug {
                return;
            }
            let n = match port.read(&mut buf) {
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock
                    ) =>
                {
                    0
                }
                // The host closed its end.
                Err(_) => return,
            };
            if !lock(&shared.ctl).deaf {
                dec.push(&buf[..n]);
                while let Some(r) = dec.next_frame() {
                    if let Ok(Message::Command(seq, cmd)) = r {
                        self.command(seq, cmd, shared);
                        next = Instant::now();
                    }
                }
            }
            let now = Instant::now();
            if let Some((bones, rate_hz)) = self.streaming
                && now >= next
            {
                let time_us = next.duration_since(start).as_micros() as u64;
                if !lock(&shared.ctl).stall {
                    for bone in (0..BONES).filter(|b| bones & (1 << b) != 0) {
                        if self.send(port, shared, bone, time_us).is_err() {
                            return;
                        }
                    }
                }
                next += Duration::from_micros(1_000_000 / u64::from(rate_hz.max(1)));
                if now.duration_since(next) > Duration::from_millis(100) {
                    next = now; // starved: resume the schedule rather than burst
                }
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }

    fn command(&mut self, seq: u16, cmd: CommandMsg, shared: &Shared) {
        self.ack = seq;
        self.streaming = match cmd.command {
            commands::START => Some((cmd.bones, cmd.rate_hz)),
            _ => None,
        };
        let mut st = lock(&shared.status);
        st.commands += 1;
        st.streaming = self.streaming.is_some();
        if let Some((bones, rate_hz)) = self.streaming {
            st.bones = bones;
            st.rate_hz = rate_hz;
        }
    }

    fn send(&mut self, port: &mut TTYPort, shared: &Shared, bone: u8, t_us: u64) -> io::Result<()> {
        let seq = self.seq;
        self.seq = self.seq.wrapping_add(1);
        let (marker_lost, freeze, fault, garbage, corrupt, drop_bytes) = {
            let mut c = lock(&shared.ctl);
            let corrupt = c.corrupt > 0;
            c.corrupt = c.corrupt.saturating_sub(1);
            (
                c.marker_lost,
                c.freeze,
                c.fault,
                core::mem::take(&mut c.garbage),
                corrupt,
                core::mem::take(&mut c.drop_bytes),
            )
        };
        let slot = &mut self.last[usize::from(bone)];
        let (time_us, pose) = match (*slot, freeze) {
            (Some(last), true) => last,
            _ => {
                let time_us = t_us as u32;
                let pose = (self.source)(Tick {
                    bone,
                    seq,
                    time_us: t_us,
                });
                (time_us, pose)
            }
        };
        *slot = Some((time_us, pose));
        let mut status = if fault.is_some() {
            0
        } else {
            status_bits::DEVICE_OK
        };
        if self.cfg.linkage {
            status |= status_bits::LINKAGE;
        }
        if pose.is_some() && !marker_lost {
            status |= status_bits::SEEN;
        }
        let msg = PoseMsg {
            bone,
            status,
            fault: fault.unwrap_or(MonitorFault::None),
            ack_seq: self.ack,
            latency_us: self.cfg.latency_us,
            device_time_us: time_us,
            device_from_reference: pose.unwrap_or_else(Isometry3::identity),
        };
        let mut frame = [0u8; POSE_FRAME_LEN];
        if wire::encode_pose(seq as u16, &msg, &mut frame).is_err() {
            // A pose the wire cannot carry: sent as not seen.
            let unseen = PoseMsg {
                status: status & !status_bits::SEEN,
                ..msg
            };
            let _ = wire::encode_pose(seq as u16, &unseen, &mut frame);
        }
        if corrupt {
            let at = wire::HEADER_LEN + (seq as usize % wire::POSE_PAYLOAD_LEN);
            frame[at] ^= 1 << (seq % 8);
        }
        let damaged = corrupt || drop_bytes > 0;
        let bytes = &frame[drop_bytes.min(POSE_FRAME_LEN)..];
        let written = match port
            .write_all(&garbage)
            .and_then(|()| port.write_all(bytes))
        {
            Ok(()) => true,
            // The host stopped reading and the line is full: the frame is lost.
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock
                ) =>
            {
                false
            }
            Err(e) => return Err(e),
        };
        let mut st = lock(&shared.status);
        st.frames += 1;
        st.last_seq = Some(seq);
        if !freeze {
            st.first_frozen_seq = None;
        } else if st.first_frozen_seq.is_none() {
            st.first_frozen_seq = Some(seq);
        }
        if damaged {
            st.damaged.push(seq);
        }
        if !written {
            st.unsent.push(seq);
        }
        Ok(())
    }
}
