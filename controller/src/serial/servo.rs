//! [`ServoLink`]: the joint-servo controller of the retrofitted arm over our binary protocol
//! ([`servo_wire`](super::servo_wire)), as a [`RobotBackend`].
//!
//! The host side of the protocol's two watchdogs lives here: `read` fails with
//! [`SerialError::Timeout`] when no valid state arrived for `state_timeout_ms`. The servo side
//! (power off and brake when setpoints stop while powered) is the far end's job; its trip shows
//! up here as [`SerialError::DeviceFault`]. Corrupted frames are dropped and counted; a burst
//! of them in a row is [`SerialError::CrcBurst`].

use super::config::ServoConfig;
use super::error::{DeviceFault, FrameFault, Link, OpenError, SerialError};
use super::port::{RawPort, TxQueue};
use super::servo_wire::{
    self as wire, DecodeFault, Decoder, FaultCode, Message, SETPOINT_FRAME_LEN, SeqTracker,
    SetpointMsg, StateMsg, status_bits,
};
use super::{ms_to_ns, ns_to_ms};
use crate::hw::{
    DriveState, DriveStatus, GatedCommand, HardwareInputs, JointFeedback, RobotBackend,
};

const LINK: Link = Link::Servo;
/// Read system calls per `read` at most. `read` drains the port until it is empty, so the
/// state it returns is the newest even after the loop fell behind; this only bounds the work
/// (256 × 1 KiB covers any tty buffer many times over).
const MAX_READS: usize = 256;
/// Setpoints sent since a state last acknowledged a newer one, beyond which the servo is not
/// applying them (`SerialError::NotAcknowledged`): 20 ms at the loop's rate, the servo's own setpoint
/// watchdog — or, when the host watchdog is relaxed beyond 10 ms (the simulated devices'
/// tests on a loaded machine), as many as it lasts twice over. A servo acknowledges each
/// setpoint in the state after it, 1–3 behind; the transmit queue replaces unsent ones only up
/// to `stall_calls` in a row.
pub const ACK_LAG_MAX: u16 = 20;

/// Counters of the link since it opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ServoStats {
    /// Valid states accepted.
    pub states: u64,
    /// Frames dropped for a CRC mismatch.
    pub crc_errors: u64,
    /// Frames dropped for an impossible header.
    pub header_errors: u64,
    /// Frames dropped for a field out of range.
    pub content_errors: u64,
    /// States missing (sequence gaps).
    pub lost: u64,
    /// States dropped as duplicates or out of order.
    pub stale: u64,
    /// States accepted whose servo clock had not advanced (a servo repeating itself): they do
    /// not feed the host watchdog, and the loop sees their measurement age.
    pub repeated: u64,
    /// Bytes skipped while hunting for sync.
    pub skipped_bytes: u64,
    /// Setpoints handed to the port.
    pub setpoints: u64,
    /// Setpoints replaced by a newer one before any of their bytes went out.
    pub superseded: u64,
    /// Sequence number of the newest setpoint sent.
    pub tx_seq: u16,
    /// Newest setpoint the servo acknowledged.
    pub ack_seq: u16,
    /// Corrupted setpoints the servo reports having dropped (its wrapping counter).
    pub servo_rx_errors: u16,
    /// Times the servo was seen numbering its states afresh (it restarted).
    pub restarts: u64,
}

/// The joint-servo controller as the loop's [`RobotBackend`].
#[derive(Debug)]
pub struct ServoLink {
    port: RawPort,
    cfg: ServoConfig,
    decoder: Decoder,
    tx: TxQueue<{ 2 * SETPOINT_FRAME_LEN }>,
    rx_seq: SeqTracker,
    tx_seq: u16,
    latest: StateMsg,
    last_rx_ns: Option<u64>,
    bad_in_row: u16,
    stalled_calls: u16,
    /// A restart seen and not yet reported.
    restarted: bool,
    /// Whether `read` checks the acknowledgements (from the end of the handshake on).
    acks_checked: bool,
    /// Setpoints sent since a state last acknowledged a newer one.
    unacknowledged: u16,
    stats: ServoStats,
}

impl ServoLink {
    /// Opens `cfg.port` and shakes hands: sends power-off setpoints (the servo's safe state;
    /// they also clear a watchdog trip left from an earlier session) until a state without
    /// a fault acknowledges one. Blocks up to `cfg.open_timeout_ms`: call it before the loop.
    pub fn open(cfg: ServoConfig) -> Result<Self, OpenError> {
        cfg.validate_fields()?;
        let port = RawPort::open(LINK, &cfg.port, cfg.baud)?;
        Self::start(port, cfg)
    }

    /// As [`open`](Self::open), on a port opened elsewhere (`cfg.port` is then only a name).
    pub fn with_port(tty: serialport::TTYPort, cfg: ServoConfig) -> Result<Self, OpenError> {
        cfg.validate_fields()?;
        let port = RawPort::from_tty(LINK, tty)?;
        Self::start(port, cfg)
    }

    fn start(port: RawPort, cfg: ServoConfig) -> Result<Self, OpenError> {
        let mut s = Self {
            port,
            cfg,
            decoder: Decoder::for_states(),
            tx: TxQueue::default(),
            rx_seq: SeqTracker::default(),
            tx_seq: 0,
            latest: StateMsg {
                status: status_bits::BRAKES,
                drive: DriveState::PowerOff,
                fault: FaultCode::None,
                ack_seq: 0,
                rx_errors: 0,
                servo_time_us: 0,
                q_rad: [0.0; 6],
                qd_rad_s: [0.0; 6],
            },
            last_rx_ns: None,
            bad_in_row: 0,
            stalled_calls: 0,
            restarted: false,
            acks_checked: false,
            unacknowledged: 0,
            stats: ServoStats::default(),
        };
        let power_off = SetpointMsg {
            drive: DriveState::PowerOff,
            spindle: false,
            cycle: 0,
            q_rad: [0.0; 6],
            qd_rad_s: [0.0; 6],
        };
        let clock = std::time::Instant::now();
        let now = || clock.elapsed().as_nanos() as u64;
        let fail = |s: &Self, source| OpenError::Link {
            port: s.port.name().to_owned(),
            source,
        };
        // Start the sequence somewhere new, so that an acknowledgement left over from an
        // earlier session is unlikely to fall among this handshake's numbers.
        s.tx_seq = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| (d.subsec_nanos() >> 8) as u16)
            .unwrap_or(0);
        let first = s.tx_seq.wrapping_add(1);
        let mut acked: Option<u16> = None;
        let mut last_fault = None;
        while now() < ms_to_ns(s.cfg.open_timeout_ms) {
            match s.send(&power_off) {
                // Not real time yet: a slow start of the far end is waited for, up to the
                // timeout (the loop's `command` reports a stall after `stall_calls`).
                Ok(()) | Err(SerialError::StalledWrite { .. }) => {}
                Err(e) => return Err(fail(&s, e)),
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
            match s.read(now()) {
                Ok(_) if s.stats.states > 0 => {
                    last_fault = None;
                    let ack = s.latest.ack_seq;
                    let ours = ack.wrapping_sub(first) <= s.tx_seq.wrapping_sub(first);
                    // Two different acknowledgements of this handshake's setpoints: the servo
                    // hears us and answers, both directions work.
                    if ours && acked.is_some_and(|a| a != ack) {
                        s.last_rx_ns = None;
                        s.stalled_calls = 0;
                        s.restarted = false;
                        s.acks_checked = true;
                        s.unacknowledged = 0;
                        return Ok(s);
                    }
                    if ours {
                        acked = Some(ack);
                    }
                }
                Ok(_) | Err(SerialError::Timeout { .. }) => {}
                // A fault that power-off does not clear keeps being reported; say which.
                Err(e @ SerialError::DeviceFault { .. }) => last_fault = Some(e),
                Err(e) => return Err(fail(&s, e)),
            }
        }
        match last_fault {
            Some(e) => Err(fail(&s, e)),
            None => Err(OpenError::NoAnswer {
                link: LINK,
                port: s.port.name().to_owned(),
                what: "power-off setpoints",
                timeout_ms: s.cfg.open_timeout_ms,
            }),
        }
    }

    /// Counters since the link opened.
    pub fn stats(&self) -> ServoStats {
        self.stats
    }

    /// The newest valid state, whatever its age or status (for telemetry after an error).
    pub fn last_state(&self) -> &StateMsg {
        &self.latest
    }

    /// The configuration in use.
    pub fn config(&self) -> &ServoConfig {
        &self.cfg
    }

    /// The port (its name, and the bytes waiting in it).
    pub fn port(&self) -> &RawPort {
        &self.port
    }

    /// Encodes and writes one setpoint. Private: only a [`GatedCommand`] reaches the wire
    /// (and the power-off handshake of `open`).
    fn send(&mut self, msg: &SetpointMsg) -> Result<(), SerialError> {
        self.tx.flush(&mut self.port)?;
        let seq = self.tx_seq.wrapping_add(1);
        let mut frame = [0u8; SETPOINT_FRAME_LEN];
        wire::encode_setpoint(seq, msg, &mut frame)
            .map_err(|joint| SerialError::BadSetpoint { link: LINK, joint })?;
        self.tx_seq = seq;
        self.stats.tx_seq = seq;
        let before = self.tx.pending();
        if !self.tx.supersede(&frame) {
            // Cannot happen with room for two frames; treated as a stalled write.
            return Err(self.stalled());
        }
        if self.tx.pending() <= before {
            self.stats.superseded += 1;
        }
        self.stats.setpoints += 1;
        self.unacknowledged = self.unacknowledged.saturating_add(1);
        if self.tx.flush(&mut self.port)? > 0 {
            self.stalled_calls = self.stalled_calls.saturating_add(1);
            if self.stalled_calls >= self.cfg.stall_calls {
                return Err(self.stalled());
            }
        } else {
            self.stalled_calls = 0;
        }
        Ok(())
    }

    fn stalled(&self) -> SerialError {
        SerialError::StalledWrite {
            link: LINK,
            pending: self.tx.pending() as u16,
            calls: self.stalled_calls,
        }
    }

    /// Decodes what the decoder holds; `Err` on a burst of corrupted frames.
    fn decode(&mut self) -> Result<bool, SerialError> {
        let mut fresh = false;
        while let Some(r) = self.decoder.next_frame() {
            let fault = match r {
                Ok(Message::State(seq, msg)) => {
                    if self.rx_seq.accept(seq) {
                        self.restarted |= self.rx_seq.take_restart();
                        // Fresh only when the servo's clock moved: a state repeated unchanged
                        // is no news, and the host watchdog must see it as such.
                        let advanced = self.stats.states == 0
                            || msg.servo_time_us != self.latest.servo_time_us;
                        self.latest = msg;
                        self.bad_in_row = 0;
                        self.stats.states += 1;
                        if msg.ack_seq != self.stats.ack_seq {
                            self.unacknowledged = 0;
                        }
                        self.stats.ack_seq = msg.ack_seq;
                        self.stats.servo_rx_errors = msg.rx_errors;
                        if advanced {
                            fresh = true;
                        } else {
                            self.stats.repeated += 1;
                        }
                    }
                    continue;
                }
                // The state decoder only yields states.
                Ok(Message::Setpoint(..)) => FrameFault::Content,
                Err(DecodeFault::Crc) => FrameFault::Crc,
                Err(DecodeFault::Header) => FrameFault::Header,
                Err(DecodeFault::Content) => FrameFault::Content,
            };
            match fault {
                FrameFault::Crc => self.stats.crc_errors += 1,
                FrameFault::Header => self.stats.header_errors += 1,
                FrameFault::Content
                | FrameFault::Status(_)
                | FrameFault::Range(_)
                | FrameFault::Jump(_) => self.stats.content_errors += 1,
            }
            self.bad_in_row = self.bad_in_row.saturating_add(1);
            if self.bad_in_row >= self.cfg.crc_burst {
                let count = core::mem::take(&mut self.bad_in_row);
                return Err(SerialError::CrcBurst {
                    link: LINK,
                    count,
                    last: fault,
                });
            }
        }
        Ok(fresh)
    }
}

impl RobotBackend for ServoLink {
    type Error = SerialError;

    /// Drains the port and returns the newest valid state (stamped with the loop time of the
    /// call it arrived in, and with the servo's own clock as its source stamp). Fails when no
    /// state with an advancing servo clock arrived for longer than the host watchdog, on a
    /// burst of corrupted frames, when the servo reports a fault, or when the port hung up.
    fn read(&mut self, now_ns: u64) -> Result<JointFeedback, SerialError> {
        let mut fresh = false;
        for _ in 0..MAX_READS {
            let space = self.decoder.space();
            let room = space.len();
            let n = self.port.read(space)?;
            self.decoder.filled(n);
            fresh |= self.decode()?;
            if n < room {
                break;
            }
        }
        self.stats.lost = self.rx_seq.lost;
        self.stats.stale = self.rx_seq.stale;
        self.stats.restarts = self.rx_seq.restarts;
        self.stats.skipped_bytes = self.decoder.skipped();
        if fresh {
            self.last_rx_ns = Some(now_ns);
        }
        let last = *self.last_rx_ns.get_or_insert(now_ns);
        let silent = now_ns.saturating_sub(last);
        if silent > ms_to_ns(self.cfg.state_timeout_ms) {
            return Err(SerialError::Timeout {
                link: LINK,
                silent_ms: ns_to_ms(silent),
                limit_ms: self.cfg.state_timeout_ms,
            });
        }
        if core::mem::take(&mut self.restarted) {
            return Err(SerialError::PeerRestarted { link: LINK });
        }
        let s = &self.latest;
        if s.has(status_bits::FAULT) || s.has(status_bits::WATCHDOG) {
            let code = match s.fault {
                FaultCode::None if s.has(status_bits::WATCHDOG) => FaultCode::Watchdog,
                code => code,
            };
            return Err(SerialError::DeviceFault {
                link: LINK,
                fault: DeviceFault::Servo(code),
            });
        }
        // A servo that refuses what it is sent (a restarted one refuses hold and follow until
        // a power-off) still reports, powered off: without this the host would go on holding
        // a powered-off arm it believes servoed, and learn of it from the first motion's
        // tracking error.
        let limit = u16::try_from(self.cfg.state_timeout_ms.saturating_mul(2))
            .unwrap_or(u16::MAX)
            .max(ACK_LAG_MAX);
        if self.acks_checked && self.unacknowledged > limit {
            return Err(SerialError::NotAcknowledged {
                link: LINK,
                behind: self.unacknowledged,
            });
        }
        Ok(JointFeedback {
            q_rad: s.q_rad,
            qd_rad_s: s.qd_rad_s,
            stamp_ns: last,
            source_stamp: u64::from(s.servo_time_us),
            status: DriveStatus {
                powered: s.has(status_bits::POWERED),
                brakes_engaged: s.has(status_bits::BRAKES),
                fault: false,
            },
        })
    }

    /// Encodes the gated setpoint and writes it without waiting. A setpoint the port could not
    /// take yet is replaced by this newer one if none of its bytes went out; bytes left
    /// unsent for `stall_calls` calls in a row are [`SerialError::StalledWrite`].
    fn command(&mut self, _now_ns: u64, cmd: GatedCommand) -> Result<(), SerialError> {
        let msg = SetpointMsg {
            drive: cmd.drive(),
            spindle: cmd.spindle_on() && cmd.drive() == DriveState::Follow,
            cycle: cmd.cycle() as u32,
            q_rad: *cmd.q_rad(),
            qd_rad_s: *cmd.qd_rad_s(),
        };
        self.send(&msg)
    }

    /// The e-stop and the enabling device of the newest valid state (status bits 4 and 5),
    /// whatever its status otherwise: a faulted servo still reports its inputs. Before the
    /// first state: the e-stop pressed, nothing enabled (the initial status has neither bit).
    fn hardware_inputs(&self) -> Option<HardwareInputs> {
        Some(self.latest.inputs())
    }
}

#[cfg(test)]
mod tests {
    //! The setpoint path (`send`, which `command` wraps) over a pseudo-terminal, against a
    //! minimal servo written here: it acknowledges every setpoint with a state that reports
    //! the setpoint's position. The full simulated servo runs in `sim/tests/peers_servo.rs`.

    use std::io::{Read, Write};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};
    use std::time::Duration;

    use super::*;
    use crate::serial::servo_wire::{STATE_FRAME_LEN, encode_state};

    struct Echo {
        received: Arc<Mutex<Vec<(u16, SetpointMsg)>>>,
        deaf: Arc<AtomicBool>,
        /// Set: the servo reboots (and clears it): its states number from 1 again, and, as
        /// the specification says, its new session refuses hold and follow (not applied, not
        /// acknowledged) until a power-off.
        reboot: Arc<AtomicBool>,
        stop: Arc<AtomicBool>,
        thread: Option<std::thread::JoinHandle<()>>,
    }

    impl Drop for Echo {
        fn drop(&mut self) {
            self.stop.store(true, Ordering::SeqCst);
            if let Some(t) = self.thread.take() {
                t.join().unwrap();
            }
        }
    }

    fn echo_servo() -> (Echo, serialport::TTYPort) {
        echo_servo_from(0)
    }

    /// The echo servo, its states numbered from `first + 1`.
    fn echo_servo_from(first: u16) -> (Echo, serialport::TTYPort) {
        use serialport::SerialPort;
        let (mut master, slave) = serialport::TTYPort::pair().unwrap();
        master.set_timeout(Duration::from_millis(1)).unwrap();
        let received = Arc::new(Mutex::new(Vec::new()));
        let deaf = Arc::new(AtomicBool::new(false));
        let reboot = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (r, d, b, s) = (received.clone(), deaf.clone(), reboot.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut dec = Decoder::for_setpoints();
            let (mut seq, mut clock) = (first, 0u32);
            // (a session is open, the newest setpoint acknowledged)
            let (mut session, mut acked) = (true, 0u16);
            let mut buf = [0u8; 512];
            while !s.load(Ordering::SeqCst) {
                if d.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(1));
                    continue;
                }
                if b.swap(false, Ordering::SeqCst) {
                    (seq, session, acked) = (0, false, 0);
                }
                let n = master.read(&mut buf).unwrap_or(0);
                dec.push(&buf[..n]);
                while let Some(Ok(Message::Setpoint(sq, sp))) = dec.next_frame() {
                    r.lock().unwrap().push((sq, sp));
                    session |= sp.drive == DriveState::PowerOff;
                    let drive = if session {
                        acked = sq;
                        sp.drive
                    } else {
                        DriveState::PowerOff
                    };
                    seq = seq.wrapping_add(1);
                    clock += 1000;
                    let state = StateMsg {
                        status: if drive == DriveState::PowerOff {
                            status_bits::BRAKES
                        } else {
                            status_bits::POWERED
                        },
                        drive,
                        fault: FaultCode::None,
                        ack_seq: acked,
                        rx_errors: 0,
                        servo_time_us: clock,
                        q_rad: sp.q_rad,
                        qd_rad_s: sp.qd_rad_s,
                    };
                    let mut f = [0u8; STATE_FRAME_LEN];
                    encode_state(seq, &state, &mut f).unwrap();
                    let _ = master.write_all(&f);
                }
            }
        });
        let echo = Echo {
            received,
            deaf,
            reboot,
            stop,
            thread: Some(thread),
        };
        (echo, slave)
    }

    fn follow(q0: f64, cycle: u32) -> SetpointMsg {
        SetpointMsg {
            drive: DriveState::Follow,
            spindle: false,
            cycle,
            q_rad: [q0, -q0, 0.5, 0.0, 1.0, -1.0],
            qd_rad_s: [0.1, 0.0, 0.0, 0.0, 0.0, -0.1],
        }
    }

    #[test]
    fn setpoints_reach_the_wire_in_order_and_come_back_as_states() {
        let (echo, port) = echo_servo();
        let mut link = ServoLink::with_port(port, ServoConfig::new("pty")).unwrap();
        let handshake = echo.received.lock().unwrap().len();
        assert!(handshake >= 2, "the handshake sends power-off setpoints");
        assert!(
            echo.received
                .lock()
                .unwrap()
                .iter()
                .all(|(_, sp)| sp.drive == DriveState::PowerOff)
        );
        let mut now = 0;
        for k in 0..100u32 {
            link.send(&follow(f64::from(k) * 1e-3, k)).unwrap();
            std::thread::sleep(Duration::from_millis(1));
            now += 1_000_000;
            link.read(now).unwrap();
        }
        std::thread::sleep(Duration::from_millis(10));
        let fb = link.read(now + 1).unwrap();
        assert!((fb.q_rad[0] - 0.099).abs() < 1e-9, "{:?}", fb.q_rad);
        assert!(fb.status.powered && !fb.status.brakes_engaged);
        let got = echo.received.lock().unwrap();
        let ours: Vec<_> = got
            .iter()
            .filter(|(_, sp)| sp.drive == DriveState::Follow)
            .collect();
        assert_eq!(ours.len(), 100);
        let first = ours[0].0;
        for (k, (seq, sp)) in ours.iter().enumerate() {
            let want = follow(k as f64 * 1e-3, k as u32);
            assert_eq!((sp.drive, sp.cycle), (want.drive, want.cycle));
            // The wire carries µrad and µrad/s: equal to within half a unit.
            for j in 0..6 {
                assert!(
                    (sp.q_rad[j] - want.q_rad[j]).abs() <= 0.5e-6,
                    "setpoint {k}"
                );
                assert!(
                    (sp.qd_rad_s[j] - want.qd_rad_s[j]).abs() <= 0.5e-6,
                    "setpoint {k}"
                );
            }
            assert_eq!(
                *seq,
                first.wrapping_add(k as u16),
                "consecutive sequence numbers"
            );
        }
        assert_eq!(link.stats().superseded, 0);
    }

    #[test]
    fn a_peer_that_stops_reading_stalls_the_write_and_newer_setpoints_supersede() {
        let (echo, port) = echo_servo();
        let mut link = ServoLink::with_port(port, ServoConfig::new("pty")).unwrap();
        echo.deaf.store(true, Ordering::SeqCst);
        let mut result = Ok(());
        for k in 0..10_000 {
            result = link.send(&follow(0.0, k));
            if result.is_err() {
                break;
            }
        }
        let err = result.unwrap_err();
        assert!(
            matches!(
                err,
                SerialError::StalledWrite {
                    link: Link::Servo,
                    calls: 3,
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("write stalled"), "{err}");
        // The frame the port took half of is finished first; the one queued behind it was
        // replaced by the newest rather than sent late.
        assert!(link.stats().superseded >= 1, "{:?}", link.stats());
    }

    #[test]
    fn unrepresentable_setpoints_never_reach_the_wire() {
        let (echo, port) = echo_servo();
        let mut link = ServoLink::with_port(port, ServoConfig::new("pty")).unwrap();
        let before = link.stats().tx_seq;
        let mut sp = follow(0.0, 1);
        sp.q_rad[2] = f64::INFINITY;
        let err = link.send(&sp).unwrap_err();
        assert_eq!(
            err,
            SerialError::BadSetpoint {
                link: Link::Servo,
                joint: 2
            }
        );
        assert_eq!(link.stats().tx_seq, before);
        std::thread::sleep(Duration::from_millis(5));
        let n = echo.received.lock().unwrap().len();
        assert!(
            echo.received.lock().unwrap()[..n]
                .iter()
                .all(|(_, s)| s.drive == DriveState::PowerOff)
        );
    }

    #[test]
    fn a_silent_port_fails_the_handshake_naming_the_device() {
        let (_master, slave) = serialport::TTYPort::pair().unwrap();
        let mut cfg = ServoConfig::new("pty");
        cfg.open_timeout_ms = 30;
        let err = ServoLink::with_port(slave, cfg).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, OpenError::NoAnswer { .. }), "{err:?}");
        assert!(
            text.contains("/dev/pts/") && text.contains("power-off setpoints"),
            "{text}"
        );
    }

    /// Follow setpoints every millisecond and the link read after each, for `n` of them:
    /// the reads' results.
    fn follow_for(
        link: &mut ServoLink,
        now: &mut u64,
        n: u32,
    ) -> Vec<Result<JointFeedback, SerialError>> {
        (0..n)
            .map(|k| {
                link.send(&follow(1e-3, k)).unwrap();
                std::thread::sleep(Duration::from_millis(1));
                *now += 1_000_000;
                link.read(*now)
            })
            .collect()
    }

    #[test]
    fn a_servo_that_reboots_is_a_restart_then_unacknowledged_until_a_power_off() {
        // Two reboots: numbering afresh from below the host's last accepted state (20 000),
        // which the sequence rule alone would drop as stale for 32 768 states (33 s of
        // `timeout` on a link that delivers every state), and from "ahead" of it (40 000:
        // 0 is then 25 536 ahead), which it would accept as a gap: powered off, refusing hold
        // and follow, and reported as healthy.
        for first in [20_000u16, 40_000] {
            let (echo, port) = echo_servo_from(first);
            let mut cfg = ServoConfig::new("pty");
            // A loaded machine's scheduling must not be what fails this test.
            cfg.state_timeout_ms = 200;
            let limit = u32::from(2 * 200u16);
            let mut link = ServoLink::with_port(port, cfg).unwrap();
            let mut now = 0;
            assert!(
                follow_for(&mut link, &mut now, 20)
                    .iter()
                    .all(Result::is_ok)
            );
            echo.reboot.store(true, Ordering::SeqCst);
            let reads = follow_for(&mut link, &mut now, limit + 40);
            let errors: Vec<_> = reads.iter().filter_map(|r| r.err()).collect();
            let first_error = errors.first().copied();
            if first < 0x8000 {
                assert_eq!(
                    first_error,
                    Some(SerialError::PeerRestarted { link: Link::Servo }),
                    "{first}: {errors:?}"
                );
                assert_eq!(link.stats().restarts, 1);
            }
            assert!(
                errors
                    .iter()
                    .any(|e| matches!(e, SerialError::NotAcknowledged { behind, .. } if u32::from(*behind) > limit)),
                "{first}: {errors:?}"
            );
            assert!(
                !errors
                    .iter()
                    .any(|e| matches!(e, SerialError::Timeout { .. })),
                "{first}: {errors:?}"
            );
            // A power-off opens the servo's new session: acknowledged again, powered off.
            let off = SetpointMsg {
                drive: DriveState::PowerOff,
                ..follow(0.0, 0)
            };
            let mut last = Err(SerialError::Disconnected { link: Link::Servo });
            for _ in 0..10 {
                link.send(&off).unwrap();
                std::thread::sleep(Duration::from_millis(1));
                now += 1_000_000;
                last = link.read(now);
            }
            let fb = last.unwrap();
            assert!(!fb.status.powered && fb.status.brakes_engaged, "{first}");
        }
    }
}
