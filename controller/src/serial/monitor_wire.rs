//! The bone-reference tracker's wire protocol (version 1): frames, pose and command messages,
//! and a streaming decoder that finds frames in a byte stream and survives corruption.
//! Specified byte by byte in `docs/serial.md` ("The bone-monitor protocol"); this module and
//! that document must agree.
//!
//! A frame: `C3 3C | ver | type | len | seq (u16) | payload (len bytes) | CRC-32C (u32)`, all
//! little-endian, the CRC over `ver ..= payload` — the servo protocol's frame with its own
//! sync bytes (a monitor plugged into the servo's port, or the reverse, finds no frame at all)
//! and the servo protocol's CRC, sealed and found by [`super::frame`]. Poses (device → host,
//! type `0x81`) carry one bone's reference pose in the device's frame: translation in µm
//! (`i32`), rotation as a unit quaternion scaled by 2³⁰ (`i32`). Commands (host → device, type
//! `0x01`) start and stop the stream.
//!
//! Everything here is allocation-free and panic-free; the emulated tracker
//! ([`monitor_peer`](super::monitor_peer)) speaks the protocol with these same functions.

use core::fmt;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// The two sync bytes that start every frame (not the servo protocol's `A5 5A`).
pub const SYNC: [u8; 2] = [0xC3, 0x3C];
/// Protocol version carried in every frame.
pub const VERSION: u8 = 1;

use super::frame::{self, Format, i32_at, u16_at, u32_at};
/// The frame layout shared with the other binary protocol ([`super::frame`]).
pub use super::frame::{CRC_LEN, DECODER_CAPACITY, DecodeFault, HEADER_LEN};

/// This protocol's frames: its sync bytes, version and frame types.
const FORMAT: Format = Format {
    sync: SYNC,
    version: VERSION,
    payload_len,
};
/// Frame type of a command (host → device).
pub const TYPE_COMMAND: u8 = 0x01;
/// Frame type of a pose (device → host).
pub const TYPE_POSE: u8 = 0x81;
/// Payload length of a command.
pub const COMMAND_PAYLOAD_LEN: usize = 4;
/// Payload length of a pose.
pub const POSE_PAYLOAD_LEN: usize = 40;
/// Whole command frame, bytes.
pub const COMMAND_FRAME_LEN: usize = HEADER_LEN + COMMAND_PAYLOAD_LEN + CRC_LEN;
/// Whole pose frame, bytes.
pub const POSE_FRAME_LEN: usize = HEADER_LEN + POSE_PAYLOAD_LEN + CRC_LEN;
/// Translations on the wire are in µm.
pub const MICRO: f64 = 1e6;
/// Quaternion components on the wire are scaled by 2³⁰ (resolution 9.3e-10).
pub const QUAT_SCALE: f64 = (1u32 << 30) as f64;
/// A decoded quaternion's norm may differ from 1 by this much (rounding is 1e-9; more is a
/// device bug or corruption the CRC missed).
pub const QUAT_NORM_TOLERANCE: f64 = 1e-3;
/// Bones the protocol knows: 0 femur, 1 tibia.
pub const BONES: u8 = 2;
/// Per-bone rates a start command may ask for, Hz.
pub const RATE_RANGE_HZ: core::ops::RangeInclusive<u16> = 100..=1000;

/// Status bits of a pose frame (payload byte 1). Bits not defined here are reserved, sent as
/// zero; a pose with a reserved bit set is dropped as a bad frame.
pub mod status_bits {
    /// The reference was measured in this sample: an optical tracker saw the bone's marker
    /// array and fitted it within its residual limit; a linkage read every joint's encoder.
    /// Cleared: no pose (the pose fields are zero and ignored).
    pub const SEEN: u8 = 1 << 0;
    /// The device's self-check passes (camera synchronised and in its temperature range; the
    /// linkage's encoders healthy and no joint at its mechanical stop). Fail-safe polarity:
    /// cleared is a device fault, the fault code says which.
    pub const DEVICE_OK: u8 = 1 << 1;
    /// The device is a mechanical linkage (cleared: an optical tracker). Informational.
    pub const LINKAGE: u8 = 1 << 2;
    /// Every defined bit.
    pub const ALL: u8 = SEEN | DEVICE_OK | LINKAGE;
}

/// Commands (command payload byte 0).
pub mod commands {
    /// Stop streaming (after the frame under way).
    pub const STOP: u8 = 0;
    /// Start streaming the bones of the mask at the rate given.
    pub const START: u8 = 1;
}

/// Why the monitor reports itself not OK (pose payload byte 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MonitorFault {
    /// No fault code (status bit 1 cleared without one: still a fault).
    None,
    /// The sensing element: camera, or a linkage encoder.
    Sensor,
    /// Outside its temperature range (an optical tracker warming up).
    Temperature,
    /// A linkage joint at its mechanical stop: the bone may have moved beyond the linkage.
    AtStop,
    /// The device lost its calibration (its frame can no longer be trusted).
    Calibration,
    /// A code this version does not know.
    Other(u8),
}

impl MonitorFault {
    /// From the wire.
    pub fn from_wire(code: u8) -> Self {
        match code {
            0 => MonitorFault::None,
            1 => MonitorFault::Sensor,
            2 => MonitorFault::Temperature,
            3 => MonitorFault::AtStop,
            4 => MonitorFault::Calibration,
            c => MonitorFault::Other(c),
        }
    }

    /// To the wire.
    pub fn to_wire(self) -> u8 {
        match self {
            MonitorFault::None => 0,
            MonitorFault::Sensor => 1,
            MonitorFault::Temperature => 2,
            MonitorFault::AtStop => 3,
            MonitorFault::Calibration => 4,
            MonitorFault::Other(c) => c,
        }
    }
}

impl fmt::Display for MonitorFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MonitorFault::None => f.write_str("not OK (no fault code)"),
            MonitorFault::Sensor => f.write_str("sensor fault (camera or encoder)"),
            MonitorFault::Temperature => f.write_str("outside its temperature range"),
            MonitorFault::AtStop => f.write_str("linkage joint at its mechanical stop"),
            MonitorFault::Calibration => f.write_str("calibration lost"),
            MonitorFault::Other(c) => write!(f, "fault code {c}"),
        }
    }
}

/// One bone's reference as the device measured it. SI units, the device's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMsg {
    /// Which bone (0 femur, 1 tibia).
    pub bone: u8,
    /// [`status_bits`].
    pub status: u8,
    /// The fault, [`MonitorFault::None`] when the device is OK.
    pub fault: MonitorFault,
    /// Sequence number of the newest command the device accepted (0 before any).
    pub ack_seq: u16,
    /// From the measurement to the frame's first byte on the wire, µs (the device's own
    /// figure: exposure, processing, queueing).
    pub latency_us: u16,
    /// The device's clock at the measurement, µs (wraps). It must advance with every new
    /// measurement of this bone; a repeated measurement repeats it.
    pub device_time_us: u32,
    /// The reference's pose in the device's frame (identity when not [`status_bits::SEEN`]).
    pub device_from_reference: Isometry3<f64>,
}

impl PoseMsg {
    /// True when a status bit is set.
    pub fn has(&self, bit: u8) -> bool {
        self.status & bit != 0
    }
}

/// A start or stop command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandMsg {
    /// [`commands`].
    pub command: u8,
    /// Bones to stream: bit 0 femur, bit 1 tibia (0 with a stop).
    pub bones: u8,
    /// Per-bone rate, Hz, within [`RATE_RANGE_HZ`] (0 with a stop).
    pub rate_hz: u16,
}

impl CommandMsg {
    /// Start streaming `bones` (bit mask) at `rate_hz` per bone.
    pub fn start(bones: u8, rate_hz: u16) -> Self {
        CommandMsg {
            command: commands::START,
            bones,
            rate_hz,
        }
    }

    /// Stop streaming.
    pub fn stop() -> Self {
        CommandMsg {
            command: commands::STOP,
            bones: 0,
            rate_hz: 0,
        }
    }
}

/// A decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// A pose with its sequence number.
    Pose(u16, PoseMsg),
    /// A command with its sequence number.
    Command(u16, CommandMsg),
}

/// Why a pose cannot be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncodeError {
    /// A translation component is non-finite or beyond ±2147 m.
    Translation,
    /// A bone id the protocol does not know.
    Bone,
}

fn to_wire(v: f64, scale: f64) -> Option<i32> {
    let m = (v * scale).round();
    if m.is_finite() && m >= f64::from(i32::MIN) && m <= f64::from(i32::MAX) {
        Some(m as i32)
    } else {
        None
    }
}

/// Writes header and CRC around a payload already in `frame[HEADER_LEN..]`.
fn seal(frame: &mut [u8], kind: u8, seq: u16) {
    FORMAT.seal(frame, kind, seq);
}

/// Encodes a pose frame (the device side). The pose fields are written as zero when the
/// status lacks [`status_bits::SEEN`]. `out` is unspecified on error and must not be sent.
pub fn encode_pose(
    seq: u16,
    msg: &PoseMsg,
    out: &mut [u8; POSE_FRAME_LEN],
) -> Result<(), EncodeError> {
    if msg.bone >= BONES {
        return Err(EncodeError::Bone);
    }
    let p = &mut out[HEADER_LEN..HEADER_LEN + POSE_PAYLOAD_LEN];
    p.fill(0);
    p[0] = msg.bone;
    p[1] = msg.status;
    p[2] = msg.fault.to_wire();
    p[4..6].copy_from_slice(&msg.ack_seq.to_le_bytes());
    p[6..8].copy_from_slice(&msg.latency_us.to_le_bytes());
    p[8..12].copy_from_slice(&msg.device_time_us.to_le_bytes());
    if msg.has(status_bits::SEEN) {
        let t = &msg.device_from_reference.translation.vector;
        for (chunk, v) in p[12..24].chunks_exact_mut(4).zip(t.iter()) {
            let m = to_wire(*v, MICRO).ok_or(EncodeError::Translation)?;
            chunk.copy_from_slice(&m.to_le_bytes());
        }
        let q = msg.device_from_reference.rotation.quaternion();
        let wxyz = [q.w, q.i, q.j, q.k];
        for (chunk, v) in p[24..40].chunks_exact_mut(4).zip(wxyz) {
            // |component| ≤ 1 of a unit quaternion: always representable.
            let m = to_wire(v, QUAT_SCALE).unwrap_or(0);
            chunk.copy_from_slice(&m.to_le_bytes());
        }
    }
    seal(out, TYPE_POSE, seq);
    Ok(())
}

/// Encodes a command frame (the host side).
pub fn encode_command(seq: u16, msg: &CommandMsg, out: &mut [u8; COMMAND_FRAME_LEN]) {
    let p = &mut out[HEADER_LEN..HEADER_LEN + COMMAND_PAYLOAD_LEN];
    p[0] = msg.command;
    p[1] = msg.bones;
    p[2..4].copy_from_slice(&msg.rate_hz.to_le_bytes());
    seal(out, TYPE_COMMAND, seq);
}

/// Payload length of a frame type this version knows.
fn payload_len(kind: u8) -> Option<usize> {
    match kind {
        TYPE_COMMAND => Some(COMMAND_PAYLOAD_LEN),
        TYPE_POSE => Some(POSE_PAYLOAD_LEN),
        _ => None,
    }
}

/// Finds this protocol's frames of one type in a byte stream and decodes their payloads
/// ([`frame::Decoder`]: feed it with `space` + `filled` or `push`, then call `next_frame`
/// until it returns `None`).
pub type Decoder = frame::Decoder<Message>;

impl Decoder {
    /// A decoder for poses (the host side).
    pub fn for_poses() -> Self {
        Self::new(FORMAT, TYPE_POSE, decode_payload)
    }

    /// A decoder for commands (the device side).
    pub fn for_commands() -> Self {
        Self::new(FORMAT, TYPE_COMMAND, decode_payload)
    }
}

fn decode_payload(kind: u8, seq: u16, p: &[u8]) -> Option<Message> {
    match kind {
        TYPE_POSE => decode_pose(p).map(|m| Message::Pose(seq, m)),
        TYPE_COMMAND => {
            let msg = CommandMsg {
                command: p[0],
                bones: p[1],
                rate_hz: u16_at(p, 2),
            };
            let valid = match msg.command {
                commands::STOP => msg.bones == 0 && msg.rate_hz == 0,
                commands::START => {
                    msg.bones != 0
                        && msg.bones >> BONES == 0
                        && RATE_RANGE_HZ.contains(&msg.rate_hz)
                }
                _ => false,
            };
            valid.then_some(Message::Command(seq, msg))
        }
        _ => None,
    }
}

fn decode_pose(p: &[u8]) -> Option<PoseMsg> {
    let (bone, status) = (p[0], p[1]);
    if bone >= BONES || status & !status_bits::ALL != 0 || p[3] != 0 {
        return None;
    }
    let mut pose = Isometry3::identity();
    if status & status_bits::SEEN != 0 {
        let t = |i: usize| f64::from(i32_at(p, 12 + 4 * i)) / MICRO;
        let c = |i: usize| f64::from(i32_at(p, 24 + 4 * i)) / QUAT_SCALE;
        let q = Quaternion::new(c(0), c(1), c(2), c(3));
        if (q.norm() - 1.0).abs() > QUAT_NORM_TOLERANCE {
            return None;
        }
        pose = Isometry3::from_parts(
            Translation3::new(t(0), t(1), t(2)),
            UnitQuaternion::from_quaternion(q),
        );
    }
    Some(PoseMsg {
        bone,
        status,
        fault: MonitorFault::from_wire(p[2]),
        ack_seq: u16_at(p, 4),
        latency_us: u16_at(p, 6),
        device_time_us: u32_at(p, 8),
        device_from_reference: pose,
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::{Unit, Vector3};

    use super::*;

    fn pose() -> PoseMsg {
        PoseMsg {
            bone: 1,
            status: status_bits::SEEN | status_bits::DEVICE_OK,
            fault: MonitorFault::None,
            ack_seq: 0x0102,
            latency_us: 3500,
            device_time_us: 1_000_000,
            device_from_reference: Isometry3::from_parts(
                Translation3::new(0.1, -0.25, 1.5),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 90f64.to_radians()),
            ),
        }
    }

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    /// The example frames of docs/serial.md, byte for byte.
    #[test]
    fn the_documented_example_frames() {
        let mut f = [0u8; POSE_FRAME_LEN];
        encode_pose(0x0010, &pose(), &mut f).unwrap();
        assert_eq!(f.len(), 51);
        assert_eq!(
            f.to_vec(),
            hex(
                "C3 3C 01 81 28 10 00 01 03 00 00 02 01 AC 0D 40 42 0F 00 A0 86 01 00 \
                 70 2F FC FF 60 E3 16 00 CD 3C 41 2D 00 00 00 00 00 00 00 00 CD 3C 41 2D \
                 88 3C 21 FB"
            )
        );
        let mut c = [0u8; COMMAND_FRAME_LEN];
        encode_command(0x0102, &CommandMsg::start(0b11, 250), &mut c);
        assert_eq!(
            c.to_vec(),
            hex("C3 3C 01 01 04 02 01 01 03 FA 00 91 7E 3A 89")
        );
    }

    #[test]
    fn round_trip_within_the_resolution() {
        let mut f = [0u8; POSE_FRAME_LEN];
        let axis = Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8));
        for k in 0..200 {
            let mut msg = pose();
            msg.device_from_reference = Isometry3::from_parts(
                Translation3::new(-0.8 + 1e-4 * f64::from(k), 0.123_456_7, -2.0),
                UnitQuaternion::from_axis_angle(&axis, -3.1 + 0.031 * f64::from(k)),
            );
            encode_pose(k as u16, &msg, &mut f).unwrap();
            let mut d = Decoder::for_poses();
            d.push(&f);
            let Some(Ok(Message::Pose(seq, got))) = d.next_frame() else {
                panic!("frame {k} did not decode");
            };
            assert_eq!(seq, k as u16);
            let dt = got.device_from_reference.translation.vector
                - msg.device_from_reference.translation.vector;
            assert!(dt.amax() <= 0.5e-6 + 1e-12, "{k}: {dt:?}");
            let da = got
                .device_from_reference
                .rotation
                .angle_to(&msg.device_from_reference.rotation);
            assert!(da < 1e-8, "{k}: {da}");
            assert_eq!(
                (
                    got.bone,
                    got.status,
                    got.ack_seq,
                    got.latency_us,
                    got.device_time_us
                ),
                (
                    msg.bone,
                    msg.status,
                    msg.ack_seq,
                    msg.latency_us,
                    msg.device_time_us
                )
            );
        }
    }

    #[test]
    fn every_single_bit_flip_is_caught_and_the_next_frame_survives() {
        let (mut a, mut b) = ([0u8; POSE_FRAME_LEN], [0u8; POSE_FRAME_LEN]);
        encode_pose(1, &pose(), &mut a).unwrap();
        encode_pose(2, &pose(), &mut b).unwrap();
        let mut d = Decoder::for_poses();
        d.push(&b);
        let Some(Ok(want)) = d.next_frame() else {
            panic!("the unflipped frame must decode")
        };
        for bit in 0..POSE_FRAME_LEN * 8 {
            let mut bad = a;
            bad[bit / 8] ^= 1 << (bit % 8);
            let mut d = Decoder::for_poses();
            d.push(&bad);
            d.push(&b);
            let (mut good, mut faults) = (0, 0);
            while let Some(r) = d.next_frame() {
                match r {
                    Ok(m) => {
                        assert_eq!(m, want, "bit {bit}");
                        good += 1;
                    }
                    Err(_) => faults += 1,
                }
            }
            assert_eq!(good, 1, "bit {bit}: the following frame must decode");
            assert!(faults <= 1, "bit {bit}: {faults} faults for one flip");
        }
    }

    #[test]
    fn impossible_content_is_refused_even_with_a_good_crc() {
        let decode = |edit: fn(&mut [u8; POSE_FRAME_LEN])| {
            let mut f = [0u8; POSE_FRAME_LEN];
            encode_pose(3, &pose(), &mut f).unwrap();
            edit(&mut f);
            seal(&mut f, TYPE_POSE, 3);
            let mut d = Decoder::for_poses();
            d.push(&f);
            d.next_frame()
        };
        assert!(matches!(decode(|_| {}), Some(Ok(Message::Pose(3, _)))));
        // Bone 2, a reserved status bit, the reserved byte, a quaternion of norm 0.87.
        let edits: [fn(&mut [u8; POSE_FRAME_LEN]); 4] = [
            |f| f[7] = 2,
            |f| f[8] |= 1 << 3,
            |f| f[10] = 1,
            |f| f[31..35].copy_from_slice(&(1i32 << 28).to_le_bytes()),
        ];
        for (k, edit) in edits.into_iter().enumerate() {
            assert_eq!(decode(edit), Some(Err(DecodeFault::Content)), "edit {k}");
        }
        // A command frame on the pose decoder is a header fault; nonsense commands are refused.
        let mut c = [0u8; COMMAND_FRAME_LEN];
        encode_command(1, &CommandMsg::start(0b01, 250), &mut c);
        let mut d = Decoder::for_poses();
        d.push(&c);
        assert_eq!(d.next_frame(), Some(Err(DecodeFault::Header)));
        for bad in [
            CommandMsg::start(0, 250),
            CommandMsg::start(0b100, 250),
            CommandMsg::start(0b01, 99),
            CommandMsg::start(0b01, 1001),
            CommandMsg {
                command: 7,
                bones: 1,
                rate_hz: 250,
            },
        ] {
            encode_command(1, &bad, &mut c);
            let mut d = Decoder::for_commands();
            d.push(&c);
            assert_eq!(d.next_frame(), Some(Err(DecodeFault::Content)), "{bad:?}");
        }
    }

    #[test]
    fn an_unseen_reference_carries_no_pose_and_bad_values_are_not_encoded() {
        let mut msg = pose();
        msg.status = status_bits::DEVICE_OK;
        let mut f = [0u8; POSE_FRAME_LEN];
        encode_pose(4, &msg, &mut f).unwrap();
        assert!(f[19..47].iter().all(|&b| b == 0));
        let mut d = Decoder::for_poses();
        d.push(&f);
        let Some(Ok(Message::Pose(_, got))) = d.next_frame() else {
            panic!()
        };
        assert_eq!(got.device_from_reference, Isometry3::identity());
        msg.status |= status_bits::SEEN;
        msg.device_from_reference.translation.x = f64::NAN;
        assert_eq!(encode_pose(4, &msg, &mut f), Err(EncodeError::Translation));
        msg.bone = 2;
        assert_eq!(encode_pose(4, &msg, &mut f), Err(EncodeError::Bone));
    }
}
