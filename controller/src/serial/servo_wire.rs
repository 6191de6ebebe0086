//! The joint-servo wire protocol (version 2): frames, CRC-32C, setpoint and state messages,
//! and a streaming decoder that finds frames in a byte stream and survives corruption.
//! Specified byte by byte in `docs/serial.md`; this module and that document must agree.
//!
//! A frame: `A5 5A | ver | type | len | seq (u16) | payload (len bytes) | CRC-32C (u32)`, all
//! little-endian, the CRC over `ver ..= payload`. Setpoints (host → servo, type `0x01`) and
//! states (servo → host, type `0x81`) have fixed lengths, so a corrupted length is caught
//! before waiting for bytes that will never come.
//!
//! Version 2 (issue 12) adds the operator's safety inputs to the state frame: the e-stop
//! circuit and the enabling device, read by the servo controller as digital inputs (status bits
//! 4 and 5, fail-safe polarity: a cleared bit is the e-stop pressed and the enabling device
//! released). A version-1 frame is refused as a bad header.
//!
//! Everything here is allocation-free and panic-free; the simulated servo controller in
//! `sim::peers` speaks the protocol with these same functions.

use core::fmt;

use crc::{CRC_32_ISCSI, Crc};

use crate::hw::{DriveState, Joints};
use safety::JOINTS;

/// The two sync bytes that start every frame.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// Protocol version carried in every frame.
pub const VERSION: u8 = 2;

use super::frame::{self, Format, u16_at, u32_at};
/// The frame layout shared with the other binary protocol ([`super::frame`]).
pub use super::frame::{CRC_LEN, DECODER_CAPACITY, DecodeFault, HEADER_LEN};

/// This protocol's frames: its sync bytes, version and frame types.
const FORMAT: Format = Format {
    sync: SYNC,
    version: VERSION,
    payload_len,
};
/// Frame type of a setpoint (host → servo).
pub const TYPE_SETPOINT: u8 = 0x01;
/// Frame type of a state (servo → host).
pub const TYPE_STATE: u8 = 0x81;
/// Payload length of a setpoint.
pub const SETPOINT_PAYLOAD_LEN: usize = 8 + 2 * 4 * JOINTS;
/// Payload length of a state.
pub const STATE_PAYLOAD_LEN: usize = 12 + 2 * 4 * JOINTS;
/// Whole setpoint frame, bytes.
pub const SETPOINT_FRAME_LEN: usize = HEADER_LEN + SETPOINT_PAYLOAD_LEN + CRC_LEN;
/// Whole state frame, bytes.
pub const STATE_FRAME_LEN: usize = HEADER_LEN + STATE_PAYLOAD_LEN + CRC_LEN;
/// Positions on the wire are in µrad, velocities in µrad/s.
pub const MICRO: f64 = 1e6;

/// CRC-32C (Castagnoli, iSCSI): poly 0x1EDC6F41, reflected, init and xorout 0xFFFFFFFF,
/// check value 0xE3069283 for `"123456789"`.
pub const CRC32C: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// Flag bits of a setpoint frame (byte 1 of its payload). Bits not defined here are reserved,
/// sent as zero; a setpoint with a reserved bit set is dropped as a bad frame.
pub mod setpoint_flags {
    /// The spindle (burr) runs. The servo controller runs the spindle only while the newest
    /// applied setpoint has this bit and drive state follow; every power-off, hold, latched
    /// fault or watchdog trip stops it.
    pub const SPINDLE: u8 = 1 << 0;
    /// Every defined bit.
    pub const ALL: u8 = SPINDLE;
}

/// Status bits of a state frame (byte 0 of its payload).
pub mod status_bits {
    /// Drive power is on.
    pub const POWERED: u8 = 1 << 0;
    /// Brakes are engaged.
    pub const BRAKES: u8 = 1 << 1;
    /// A fault is latched (the fault code says which); the drives are off.
    pub const FAULT: u8 = 1 << 2;
    /// The servo watchdog tripped (no valid setpoint in time); set together with `FAULT`.
    pub const WATCHDOG: u8 = 1 << 3;
    /// Version 2: the e-stop circuit is closed (both channels), i.e. the e-stop is **not**
    /// pressed. Cleared: pressed, a wire broken, or the channels disagree.
    pub const ESTOP_CLEAR: u8 = 1 << 4;
    /// Version 2: the enabling device is in its enabling (middle) position. Cleared: released,
    /// or pressed through to its panic position.
    pub const ENABLE_HELD: u8 = 1 << 5;
}

/// Why the servo controller faulted (state payload bytes 2–3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultCode {
    /// No fault.
    None,
    /// No valid setpoint within the servo watchdog's timeout.
    Watchdog,
    /// An amplifier reported a fault.
    Amplifier,
    /// A joint's following error exceeded its limit (or a setpoint jumped).
    FollowingError,
    /// An encoder fault.
    Encoder,
    /// A setpoint was refused (beyond the servo's own joint limits).
    SetpointRejected,
    /// A code this version does not know.
    Other(u16),
}

impl FaultCode {
    /// From the wire.
    pub fn from_wire(code: u16) -> Self {
        match code {
            0 => FaultCode::None,
            1 => FaultCode::Watchdog,
            2 => FaultCode::Amplifier,
            3 => FaultCode::FollowingError,
            4 => FaultCode::Encoder,
            5 => FaultCode::SetpointRejected,
            c => FaultCode::Other(c),
        }
    }

    /// To the wire.
    pub fn to_wire(self) -> u16 {
        match self {
            FaultCode::None => 0,
            FaultCode::Watchdog => 1,
            FaultCode::Amplifier => 2,
            FaultCode::FollowingError => 3,
            FaultCode::Encoder => 4,
            FaultCode::SetpointRejected => 5,
            FaultCode::Other(c) => c,
        }
    }
}

impl fmt::Display for FaultCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultCode::None => f.write_str("no fault"),
            FaultCode::Watchdog => f.write_str("watchdog tripped (setpoints stopped), powered off"),
            FaultCode::Amplifier => f.write_str("amplifier fault"),
            FaultCode::FollowingError => f.write_str("following error beyond limit"),
            FaultCode::Encoder => f.write_str("encoder fault"),
            FaultCode::SetpointRejected => f.write_str("setpoint rejected"),
            FaultCode::Other(c) => write!(f, "fault code {c}"),
        }
    }
}

/// Drive state byte: 0 power off, 1 hold, 2 follow.
pub fn drive_to_wire(d: DriveState) -> u8 {
    match d {
        DriveState::PowerOff => 0,
        DriveState::Hold => 1,
        DriveState::Follow => 2,
    }
}

/// Drive state from its byte; `None` for an unknown value.
pub fn drive_from_wire(b: u8) -> Option<DriveState> {
    match b {
        0 => Some(DriveState::PowerOff),
        1 => Some(DriveState::Hold),
        2 => Some(DriveState::Follow),
        _ => None,
    }
}

/// A joint setpoint as it travels to the servo controller. SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointMsg {
    /// What the drives do.
    pub drive: DriveState,
    /// The spindle runs ([`setpoint_flags::SPINDLE`]); the gate sets it only with follow.
    pub spindle: bool,
    /// The control cycle it was gated in (low 32 bits), for latency tracing.
    pub cycle: u32,
    /// Joint positions, rad.
    pub q_rad: Joints,
    /// Joint velocity feed-forward, rad/s.
    pub qd_rad_s: Joints,
}

/// The servo controller's measured state. SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateMsg {
    /// `status_bits`.
    pub status: u8,
    /// The drive state the servo applies now.
    pub drive: DriveState,
    /// The latched fault, `FaultCode::None` when none.
    pub fault: FaultCode,
    /// Sequence number of the newest setpoint the servo accepted.
    pub ack_seq: u16,
    /// Corrupted setpoint frames the servo dropped (wrapping counter).
    pub rx_errors: u16,
    /// The servo's own clock, µs (wraps).
    pub servo_time_us: u32,
    /// Measured joint positions, rad.
    pub q_rad: Joints,
    /// Measured joint velocities, rad/s.
    pub qd_rad_s: Joints,
}

impl StateMsg {
    /// True when a status bit is set.
    pub fn has(&self, bit: u8) -> bool {
        self.status & bit != 0
    }

    /// The safety inputs this state reports (status bits 4 and 5, fail-safe polarity).
    pub fn inputs(&self) -> crate::hw::HardwareInputs {
        crate::hw::HardwareInputs {
            estop_pressed: !self.has(status_bits::ESTOP_CLEAR),
            enabling_held: self.has(status_bits::ENABLE_HELD),
        }
    }
}

/// A decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// A setpoint with its sequence number.
    Setpoint(u16, SetpointMsg),
    /// A state with its sequence number.
    State(u16, StateMsg),
}

/// Converts SI to the wire's micro-units; `None` when non-finite or out of `i32` range.
fn to_micro(v: f64) -> Option<i32> {
    let m = (v * MICRO).round();
    if m.is_finite() && m >= f64::from(i32::MIN) && m <= f64::from(i32::MAX) {
        Some(m as i32)
    } else {
        None
    }
}

fn put_joints(out: &mut [u8], values: &Joints) -> Result<(), u8> {
    for (j, (chunk, v)) in out.chunks_exact_mut(4).zip(values).enumerate() {
        let m = to_micro(*v).ok_or(j as u8)?;
        chunk.copy_from_slice(&m.to_le_bytes());
    }
    Ok(())
}

fn get_joints(inp: &[u8]) -> Joints {
    let mut q = [0.0; JOINTS];
    for (v, chunk) in q.iter_mut().zip(inp.chunks_exact(4)) {
        *v = f64::from(i32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]])) / MICRO;
    }
    q
}

/// Writes header and CRC around a payload already in `frame[HEADER_LEN..]`.
fn seal(frame: &mut [u8], kind: u8, seq: u16) {
    FORMAT.seal(frame, kind, seq);
}

/// Encodes a setpoint frame. `Err(joint)` when a value of that joint is not representable
/// (non-finite, or beyond ±2147 rad or rad/s); `out` is then unspecified and must not be sent.
pub fn encode_setpoint(
    seq: u16,
    msg: &SetpointMsg,
    out: &mut [u8; SETPOINT_FRAME_LEN],
) -> Result<(), u8> {
    let p = &mut out[HEADER_LEN..HEADER_LEN + SETPOINT_PAYLOAD_LEN];
    p[0] = drive_to_wire(msg.drive);
    p[1] = if msg.spindle {
        setpoint_flags::SPINDLE
    } else {
        0
    };
    p[2..4].copy_from_slice(&[0, 0]);
    p[4..8].copy_from_slice(&msg.cycle.to_le_bytes());
    put_joints(&mut p[8..32], &msg.q_rad)?;
    put_joints(&mut p[32..56], &msg.qd_rad_s)?;
    seal(out, TYPE_SETPOINT, seq);
    Ok(())
}

/// Encodes a state frame (the servo side). `Err(joint)` as for [`encode_setpoint`].
pub fn encode_state(seq: u16, msg: &StateMsg, out: &mut [u8; STATE_FRAME_LEN]) -> Result<(), u8> {
    let p = &mut out[HEADER_LEN..HEADER_LEN + STATE_PAYLOAD_LEN];
    p[0] = msg.status;
    p[1] = drive_to_wire(msg.drive);
    p[2..4].copy_from_slice(&msg.fault.to_wire().to_le_bytes());
    p[4..6].copy_from_slice(&msg.ack_seq.to_le_bytes());
    p[6..8].copy_from_slice(&msg.rx_errors.to_le_bytes());
    p[8..12].copy_from_slice(&msg.servo_time_us.to_le_bytes());
    put_joints(&mut p[12..36], &msg.q_rad)?;
    put_joints(&mut p[36..60], &msg.qd_rad_s)?;
    seal(out, TYPE_STATE, seq);
    Ok(())
}

/// Payload length of a frame type this version knows.
fn payload_len(kind: u8) -> Option<usize> {
    match kind {
        TYPE_SETPOINT => Some(SETPOINT_PAYLOAD_LEN),
        TYPE_STATE => Some(STATE_PAYLOAD_LEN),
        _ => None,
    }
}

/// Finds this protocol's frames of one type in a byte stream and decodes their payloads
/// ([`frame::Decoder`]: feed it with `space` + `filled` or `push`, then call `next_frame`
/// until it returns `None`).
pub type Decoder = frame::Decoder<Message>;

impl Decoder {
    /// A decoder for states (the host side).
    pub fn for_states() -> Self {
        Self::new(FORMAT, TYPE_STATE, decode_payload)
    }

    /// A decoder for setpoints (the servo side).
    pub fn for_setpoints() -> Self {
        Self::new(FORMAT, TYPE_SETPOINT, decode_payload)
    }
}

fn decode_payload(kind: u8, seq: u16, p: &[u8]) -> Option<Message> {
    match kind {
        TYPE_SETPOINT if p[1] & !setpoint_flags::ALL != 0 => None,
        TYPE_SETPOINT => Some(Message::Setpoint(
            seq,
            SetpointMsg {
                drive: drive_from_wire(p[0])?,
                spindle: p[1] & setpoint_flags::SPINDLE != 0,
                cycle: u32_at(p, 4),
                q_rad: get_joints(&p[8..32]),
                qd_rad_s: get_joints(&p[32..56]),
            },
        )),
        TYPE_STATE => Some(Message::State(
            seq,
            StateMsg {
                status: p[0],
                drive: drive_from_wire(p[1])?,
                fault: FaultCode::from_wire(u16_at(p, 2)),
                ack_seq: u16_at(p, 4),
                rx_errors: u16_at(p, 6),
                servo_time_us: u32_at(p, 8),
                q_rad: get_joints(&p[12..36]),
                qd_rad_s: get_joints(&p[36..60]),
            },
        )),
        _ => None,
    }
}

/// Tracks a peer's sequence numbers: accepts only newer frames, counts lost ones, and sees a
/// peer that numbers afresh (it restarted).
#[derive(Debug, Clone, Copy, Default)]
pub struct SeqTracker {
    last: Option<u16>,
    /// The newest of the frames refused in a row, and how many of them came in order.
    behind: Option<(u16, u16)>,
    restarted: bool,
    /// Frames missing between accepted ones (sequence gaps).
    pub lost: u64,
    /// Frames dropped as duplicates or older than one accepted.
    pub stale: u64,
    /// Times the peer was seen numbering afresh.
    pub restarts: u64,
}

/// Frames refused in a row, each newer than the one before, that make a restart: a peer
/// numbering afresh from below the last accepted number sends nothing else, while a line that
/// re-delivers an old frame now and then (an echo, a stuck buffer) breaks the run.
pub const RESTART_RUN: u16 = 8;

impl SeqTracker {
    /// True when `seq` is newer than the last accepted one (modulo 2¹⁶, half the range ahead),
    /// or when it completes a run of [`RESTART_RUN`] refused frames in order: the peer
    /// restarted its numbering, which is accepted from there ([`Self::take_restart`] says so).
    pub fn accept(&mut self, seq: u16) -> bool {
        let Some(last) = self.last else {
            self.last = Some(seq);
            return true;
        };
        let ahead = seq.wrapping_sub(last);
        if ahead != 0 && ahead < 0x8000 {
            self.lost += u64::from(ahead - 1);
            self.last = Some(seq);
            self.behind = None;
            return true;
        }
        self.stale += 1;
        let run = match self.behind {
            Some((prev, n)) if (1..0x8000).contains(&seq.wrapping_sub(prev)) => n + 1,
            _ => 1,
        };
        if run >= RESTART_RUN {
            self.last = Some(seq);
            self.behind = None;
            self.restarted = true;
            self.restarts += 1;
            return true;
        }
        self.behind = Some((seq, run));
        false
    }

    /// Whether the peer was seen restarting its numbering since the last call.
    pub fn take_restart(&mut self) -> bool {
        core::mem::take(&mut self.restarted)
    }

    /// Forgets the peer's position (after the peer restarted).
    pub fn reset(&mut self) {
        self.last = None;
        self.behind = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-by-bit CRC-32C, written from the polynomial, independent of the `crc` crate.
    fn crc32c_reference(data: &[u8]) -> u32 {
        let mut crc = 0xFFFF_FFFFu32;
        for &b in data {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0x82F6_3B78
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    fn setpoint() -> SetpointMsg {
        SetpointMsg {
            drive: DriveState::Follow,
            spindle: false,
            cycle: 0x0102_0304,
            q_rad: [0.1, -0.2, 1.5, 0.0, -3.0, 2.5],
            qd_rad_s: [0.01, 0.0, -0.5, 0.0, 0.0, 1.0],
        }
    }

    fn state() -> StateMsg {
        StateMsg {
            status: status_bits::POWERED | status_bits::ESTOP_CLEAR | status_bits::ENABLE_HELD,
            drive: DriveState::Hold,
            fault: FaultCode::None,
            ack_seq: 41,
            rx_errors: 2,
            servo_time_us: 123_456,
            q_rad: [0.1, -0.2, 1.5, 0.0, -3.0, 2.5],
            qd_rad_s: [0.0; 6],
        }
    }

    #[test]
    fn crc_is_castagnoli() {
        assert_eq!(CRC32C.checksum(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c_reference(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn setpoint_frame_matches_the_documented_layout() {
        let mut f = [0u8; SETPOINT_FRAME_LEN];
        encode_setpoint(0x1234, &setpoint(), &mut f).unwrap();
        assert_eq!(f.len(), 67);
        assert_eq!(&f[..7], &[0xA5, 0x5A, 0x02, 0x01, 56, 0x34, 0x12]);
        assert_eq!(&f[7..15], &[2, 0, 0, 0, 0x04, 0x03, 0x02, 0x01]);
        // q[0] = 0.1 rad = 100000 µrad = 0x000186A0; q[1] = -200000 = 0xFFFCF2C0.
        assert_eq!(
            &f[15..23],
            &[0xA0, 0x86, 0x01, 0x00, 0xC0, 0xF2, 0xFC, 0xFF]
        );
        // qd[0] = 0.01 rad/s = 10000 µrad/s = 0x2710.
        assert_eq!(&f[39..43], &[0x10, 0x27, 0x00, 0x00]);
        let crc = crc32c_reference(&f[2..63]);
        assert_eq!(&f[63..], &crc.to_le_bytes());
    }

    #[test]
    fn state_frame_matches_the_documented_layout() {
        let mut f = [0u8; STATE_FRAME_LEN];
        encode_state(7, &state(), &mut f).unwrap();
        assert_eq!(f.len(), 71);
        assert_eq!(&f[..7], &[0xA5, 0x5A, 0x02, 0x81, 60, 7, 0]);
        // Status 0x31: powered, e-stop circuit closed, enabling device held.
        assert_eq!(
            &f[7..19],
            &[0x31, 1, 0, 0, 41, 0, 2, 0, 0x40, 0xE2, 0x01, 0x00]
        );
        let crc = crc32c_reference(&f[2..67]);
        assert_eq!(&f[67..], &crc.to_le_bytes());
    }

    /// The example frames of docs/serial.md, byte for byte.
    #[test]
    fn the_documented_example_frames() {
        fn hex(s: &str) -> Vec<u8> {
            s.split_whitespace()
                .map(|b| u8::from_str_radix(b, 16).unwrap())
                .collect()
        }
        let mut f = [0u8; SETPOINT_FRAME_LEN];
        encode_setpoint(0x1234, &setpoint(), &mut f).unwrap();
        assert_eq!(
            f.to_vec(),
            hex(
                "A5 5A 02 01 38 34 12 02 00 00 00 04 03 02 01 A0 86 01 00 C0 F2 FC FF 60 E3 16 00 \
                 00 00 00 00 40 39 D2 FF A0 25 26 00 10 27 00 00 00 00 00 00 E0 5E F8 FF 00 00 \
                 00 00 00 00 00 00 40 42 0F 00 46 38 5F 46"
            )
        );
        let mut g = [0u8; STATE_FRAME_LEN];
        encode_state(7, &state(), &mut g).unwrap();
        assert_eq!(
            g.to_vec(),
            hex(
                "A5 5A 02 81 3C 07 00 31 01 00 00 29 00 02 00 40 E2 01 00 A0 86 01 00 C0 F2 FC FF \
                 60 E3 16 00 00 00 00 00 40 39 D2 FF A0 25 26 00 00 00 00 00 00 00 00 00 00 \
                 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 22 3D 48 25"
            )
        );
    }

    #[test]
    fn the_inputs_are_fail_safe_and_version_1_is_refused() {
        let mut s = state();
        assert_eq!(
            s.inputs(),
            crate::hw::HardwareInputs {
                estop_pressed: false,
                enabling_held: true
            }
        );
        // A cleared bit (a v1 servo, a broken wire) is the e-stop pressed, nothing enabled.
        s.status = status_bits::POWERED;
        assert!(s.inputs().estop_pressed && !s.inputs().enabling_held);
        let mut f = [0u8; STATE_FRAME_LEN];
        encode_state(3, &state(), &mut f).unwrap();
        f[2] = 1;
        let crc = CRC32C.checksum(&f[2..HEADER_LEN + STATE_PAYLOAD_LEN]);
        f[HEADER_LEN + STATE_PAYLOAD_LEN..].copy_from_slice(&crc.to_le_bytes());
        let mut d = Decoder::for_states();
        d.push(&f);
        assert_eq!(d.next_frame(), Some(Err(DecodeFault::Header)));
    }

    #[test]
    fn round_trip_through_the_decoder() {
        let mut f = [0u8; STATE_FRAME_LEN];
        encode_state(9, &state(), &mut f).unwrap();
        let mut d = Decoder::for_states();
        // Garbage, a partial frame, then the rest.
        d.push(&[0x00, 0xA5, 0x13, 0x5A]);
        assert_eq!(d.next_frame(), None);
        d.push(&f[..20]);
        assert_eq!(d.next_frame(), None);
        d.push(&f[20..]);
        assert_eq!(d.next_frame(), Some(Ok(Message::State(9, state()))));
        assert_eq!(d.next_frame(), None);
        assert_eq!(d.skipped(), 4);
    }

    #[test]
    fn every_single_bit_flip_is_caught_and_the_next_frame_survives() {
        let mut a = [0u8; SETPOINT_FRAME_LEN];
        let mut b = [0u8; SETPOINT_FRAME_LEN];
        encode_setpoint(1, &setpoint(), &mut a).unwrap();
        encode_setpoint(2, &setpoint(), &mut b).unwrap();
        for bit in 0..SETPOINT_FRAME_LEN * 8 {
            let mut bad = a;
            bad[bit / 8] ^= 1 << (bit % 8);
            let mut d = Decoder::for_setpoints();
            d.push(&bad);
            d.push(&b);
            let mut good = 0;
            let mut faults = 0;
            while let Some(r) = d.next_frame() {
                match r {
                    Ok(Message::Setpoint(seq, msg)) => {
                        assert_eq!((seq, msg), (2, setpoint()), "bit {bit}");
                        good += 1;
                    }
                    Ok(other) => panic!("bit {bit}: unexpected {other:?}"),
                    Err(_) => faults += 1,
                }
            }
            assert_eq!(good, 1, "bit {bit}: the following frame must decode");
            // A flip in the sync bytes loses the frame silently (the sequence gap shows it).
            assert!(faults <= 1, "bit {bit}: {faults} faults for one flip");
        }
    }

    #[test]
    fn the_spindle_is_bit_0_of_the_flags_and_reserved_bits_are_refused() {
        let mut f = [0u8; SETPOINT_FRAME_LEN];
        let on = SetpointMsg {
            spindle: true,
            ..setpoint()
        };
        encode_setpoint(5, &on, &mut f).unwrap();
        assert_eq!(f[8], 0x01, "payload byte 1, frame byte 8");
        let mut d = Decoder::for_setpoints();
        d.push(&f);
        assert_eq!(d.next_frame(), Some(Ok(Message::Setpoint(5, on))));
        // Off is 0.
        encode_setpoint(6, &setpoint(), &mut f).unwrap();
        assert_eq!(f[8], 0x00);
        // A reserved bit, sealed with a valid CRC: dropped as a bad frame.
        f[8] = 0x02;
        seal(&mut f, TYPE_SETPOINT, 6);
        let mut d = Decoder::for_setpoints();
        d.push(&f);
        assert_eq!(d.next_frame(), Some(Err(DecodeFault::Content)));
    }

    #[test]
    fn wrong_direction_and_bad_drive_are_rejected() {
        let mut f = [0u8; SETPOINT_FRAME_LEN];
        encode_setpoint(1, &setpoint(), &mut f).unwrap();
        let mut d = Decoder::for_states();
        d.push(&f);
        assert_eq!(d.next_frame(), Some(Err(DecodeFault::Header)));
        // A valid CRC over an unknown drive byte.
        f[7] = 9;
        seal(&mut f, TYPE_SETPOINT, 1);
        let mut d = Decoder::for_setpoints();
        d.push(&f);
        assert_eq!(d.next_frame(), Some(Err(DecodeFault::Content)));
    }

    #[test]
    fn unrepresentable_values_name_their_joint() {
        let mut f = [0u8; SETPOINT_FRAME_LEN];
        let mut sp = setpoint();
        sp.q_rad[3] = f64::NAN;
        assert_eq!(encode_setpoint(1, &sp, &mut f), Err(3));
        let mut sp = setpoint();
        sp.qd_rad_s[5] = 3000.0;
        assert_eq!(encode_setpoint(1, &sp, &mut f), Err(5));
    }

    #[test]
    fn sequence_tracker_counts_gaps_and_refuses_old_frames() {
        let mut t = SeqTracker::default();
        assert!(t.accept(65534));
        assert!(t.accept(65535));
        assert!(t.accept(2)); // wraps, 0 and 1 lost
        assert_eq!(t.lost, 2);
        assert!(!t.accept(2));
        assert!(!t.accept(65535));
        assert_eq!(t.stale, 2);
        assert!(!t.take_restart());
    }

    #[test]
    fn a_peer_numbering_afresh_from_below_is_a_restart_and_old_frames_now_and_then_are_not() {
        let mut t = SeqTracker::default();
        for seq in 20_000..20_100 {
            assert!(t.accept(seq));
        }
        // Old frames re-delivered out of order, with new ones between: never a restart.
        for k in 0..100u16 {
            assert!(!t.accept(19_990 - (k % 7) * 3));
            assert!(t.accept(20_100 + k));
        }
        assert!(!t.take_restart());
        // The peer starts again at 0: refused until the run completes, then taken from there.
        for seq in 0..RESTART_RUN - 1 {
            assert!(!t.accept(seq), "{seq}");
        }
        assert!(t.accept(RESTART_RUN - 1));
        assert!(t.take_restart());
        assert!(!t.take_restart(), "said once");
        assert_eq!(t.restarts, 1);
        assert!(t.accept(RESTART_RUN));
        assert!(!t.accept(RESTART_RUN - 2), "the new numbering is tracked");
    }
}
