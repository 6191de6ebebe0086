//! The registration result as it crosses process boundaries (iceoryx2 shared memory).
//!
//! One fixed-size `#[repr(C)]` payload, shared by the publisher (`tka-register`) and the
//! subscriber (`tka-controller`). It holds only plain numbers: no pointers, no `String`,
//! nothing with `Drop`, and no padding, so every byte is defined and covered by the checksum.
//! Units are SI (metres); the pose is `robot_from_ct`: it maps CT (plan) coordinates into
//! the robot base frame.
//!
//! Three identities travel with a result (layout version 2):
//!
//! - **The model's** ([`ModelId`]): the SHA-256 of the bytes of the model file that was
//!   registered ([`model_identity`]). The plan names its model file; the controller hashes it
//!   the same way and refuses a registration of any other model.
//! - **The publisher's** ([`PublisherId`]): a random 64-bit number drawn when the publisher
//!   starts, and its process id. `sequence` counts that publisher's results, so it orders
//!   results of one publisher only: every new publisher starts again at 1.
//! - **The registration's** ([`RegistrationMsg::registration_id`], [`ValidRegistration::id`]):
//!   a digest of what was registered — bone, model identity, `robot_from_ct` and the quality
//!   figures — and of nothing else (not the sequence, heartbeat, stamp or publisher). Two
//!   messages are the same registration exactly when their identities are equal, whichever
//!   process sent them.
//!
//! The publisher re-sends the same result with an increasing `heartbeat` and a fresh
//! `stamp_ns` so that a subscriber can tell a live publisher from a dead one.

use std::path::Path;

use crc::{CRC_64_XZ, Crc};
use iceoryx2::prelude::*;
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use sha2::{Digest, Sha256};

/// `b"TKAR"` as a little-endian `u32`: identifies the payload.
pub const MAGIC: u32 = u32::from_le_bytes(*b"TKAR");
/// Layout version; bump on any change of [`RegistrationMsg`].
pub const VERSION: u16 = 2;
/// Default iceoryx2 service name the controller subscribes to.
pub const DEFAULT_SERVICE: &str = "tka/registration";

/// Flag bit: the registration is valid and may be used to cut.
pub const FLAG_VALID: u8 = 1 << 0;

/// Orthonormality tolerance of the rotation part of a received pose.
pub const RIGIDITY_TOLERANCE: f64 = 1e-6;

/// Registration identities have this many bits: they are exact as JSON numbers and as the
/// `f64` value of a telemetry note.
pub const REGISTRATION_ID_BITS: u32 = 53;

const CRC64: Crc<u64> = Crc::<u64>::new(&CRC_64_XZ);

/// Domain separation of the registration identity's digest.
const REGISTRATION_ID_DOMAIN: &[u8] = b"tka registration identity v2\0";

/// Which bone: of a registration, a plan, a model, a simulated patient. The one bone type of
/// the workspace; on the wire it is one byte ([`Bone::from_u8`]), in files and on command lines
/// its lower-case name ([`Bone::name`]; serde and clap's `ValueEnum` behind the features of
/// those names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "lowercase")
)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[repr(u8)]
pub enum Bone {
    /// Distal femur.
    Femur = 1,
    /// Proximal tibia.
    Tibia = 2,
}

impl Bone {
    /// Decodes the wire byte.
    pub fn from_u8(v: u8) -> Option<Bone> {
        match v {
            1 => Some(Bone::Femur),
            2 => Some(Bone::Tibia),
            _ => None,
        }
    }

    /// Lower-case name used on command lines and in files.
    pub fn name(self) -> &'static str {
        match self {
            Bone::Femur => "femur",
            Bone::Tibia => "tibia",
        }
    }

    /// Parses the lower-case name.
    pub fn from_name(s: &str) -> Option<Bone> {
        match s {
            "femur" => Some(Bone::Femur),
            "tibia" => Some(Bone::Tibia),
            _ => None,
        }
    }

    /// Both bones, femur first (the order of a knee's plans, reports and tables).
    pub const ALL: [Bone; 2] = [Bone::Femur, Bone::Tibia];

    /// A dense index, femur 0 and tibia 1: for per-bone arrays (`[T; 2]`).
    pub fn index(self) -> usize {
        match self {
            Bone::Femur => 0,
            Bone::Tibia => 1,
        }
    }
}

impl core::str::FromStr for Bone {
    type Err = String;
    /// The lower-case name, with a message naming both for anything else.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Bone::from_name(s).ok_or_else(|| format!("unknown bone '{s}' (expected femur or tibia)"))
    }
}

impl core::fmt::Display for Bone {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a received message was refused. `Copy` and string-free: used on the control path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum WireError {
    /// Magic number or layout version do not match, or the reserved word is not zero.
    #[error("not a registration message of layout version {VERSION}")]
    BadHeader,
    /// The checksum does not match the payload.
    #[error("checksum mismatch")]
    Checksum,
    /// The bone byte is not a known bone.
    #[error("unknown bone")]
    UnknownBone,
    /// A number in the payload is NaN or infinite.
    #[error("non-finite value in the payload")]
    NotFinite,
    /// The pose is not a rigid transform (rotation not orthonormal, det not +1, or last row not 0 0 0 1).
    #[error("pose is not rigid")]
    NotRigid,
    /// The publisher marked the result invalid.
    #[error("registration marked invalid by its publisher")]
    Invalid,
}

/// The identity of a bone model: the SHA-256 of its file's bytes ([`model_identity`]).
///
/// The same file gives the same identity on every machine; any change of the file (another
/// patient, another segmentation, a re-export) gives another.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct ModelId(pub [u8; 32]);

impl ModelId {
    /// The identity of a model file's content.
    pub fn of_bytes(bytes: &[u8]) -> ModelId {
        ModelId(Sha256::digest(bytes).into())
    }

    /// Lower-case hexadecimal, 64 digits (as `sha256sum` prints it).
    pub fn hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
}

impl core::fmt::Debug for ModelId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "ModelId({})", self.hex())
    }
}

impl core::fmt::Display for ModelId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.hex())
    }
}

/// The identity of the model file at `path`: the SHA-256 of its bytes. The one definition that
/// `tka-register` (what it registered) and the controller (what the plan names) both use; it
/// reads the bytes only and parses no format.
pub fn model_identity(path: &Path) -> Result<ModelId, crate::Error> {
    let bytes = std::fs::read(path).map_err(|e| crate::Error::io(path, e))?;
    Ok(ModelId::of_bytes(&bytes))
}

/// Who published a message: a random number drawn when the publisher started, and its process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PublisherId {
    /// Random, non-zero, drawn once per publisher.
    pub id: u64,
    /// The publishing process's id (for the logs; processes ids are reused, `id` is not).
    pub pid: u32,
}

impl PublisherId {
    /// A fresh identity for a publisher in this process.
    pub fn random() -> PublisherId {
        let mut id = 0;
        while id == 0 {
            // The OS's random source; should it ever fail, the clock and the process id still
            // make the identity differ from any earlier publisher's.
            id = getrandom::u64().unwrap_or_else(|_| {
                crate::ipc::monotonic_ns() ^ (u64::from(std::process::id()) << 40)
            });
        }
        PublisherId {
            id,
            pid: std::process::id(),
        }
    }
}

/// The registration result on the wire (layout version 2). See the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tka_registration_msg_v2")]
#[repr(C)]
pub struct RegistrationMsg {
    /// [`PublisherId::id`] of the sender.
    pub publisher_id: u64,
    /// Counts the sender's results, from 1 (a new publisher starts again at 1). Orders the
    /// results of one publisher; it does not identify a registration.
    pub sequence: u64,
    /// Increments with every send, including heartbeats.
    pub heartbeat: u64,
    /// Publisher's `CLOCK_MONOTONIC` at send time, nanoseconds.
    pub stamp_ns: u64,
    /// `robot_from_ct`, 4×4 row-major, metres.
    pub robot_from_ct: [f64; 16],
    /// RMS distance of the inliers to the model after registration, metres.
    pub rms_m: f64,
    /// The weakest-direction figure of the constraint matrix: its smallest eigenvalue divided by
    /// its largest (1 = equally constrained in every direction, 0 = a free direction).
    pub weakest_constraint: f64,
    /// Largest predicted target registration error over the plan's targets, metres.
    pub predicted_tre_m: f64,
    /// [`ModelId`] of the model file that was registered: SHA-256 of its bytes.
    pub model_id: [u8; 32],
    /// Number of data points used in the final registration.
    pub inliers: u32,
    /// Number of data points removed as outliers.
    pub outliers: u32,
    /// [`PublisherId::pid`] of the sender.
    pub publisher_pid: u32,
    /// Zero.
    pub reserved: u32,
    /// [`MAGIC`].
    pub magic: u32,
    /// [`VERSION`].
    pub version: u16,
    /// [`Bone`] as its `u8`.
    pub bone: u8,
    /// Bit set of `FLAG_*`.
    pub flags: u8,
    /// CRC-64/XZ over every field above, in declaration order, little-endian.
    pub checksum: u64,
}

/// A registration that passed [`RegistrationMsg::validate`], in the controller's types.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidRegistration {
    /// The registration's identity ([`RegistrationMsg::registration_id`]): equal for equal
    /// content, whoever sent it; never 0.
    pub id: u64,
    /// Which bone.
    pub bone: Bone,
    /// The model that was registered.
    pub model: ModelId,
    /// Who sent it.
    pub publisher: PublisherId,
    /// The publisher's sequence number.
    pub sequence: u64,
    /// Heartbeat counter of the message it came from.
    pub heartbeat: u64,
    /// Publisher's monotonic send time, ns.
    pub stamp_ns: u64,
    /// The pose mapping CT coordinates into the robot frame.
    pub robot_from_ct: Isometry3<f64>,
    /// RMS residual, metres.
    pub rms_m: f64,
    /// See [`RegistrationMsg::weakest_constraint`].
    pub weakest_constraint: f64,
    /// See [`RegistrationMsg::predicted_tre_m`].
    pub predicted_tre_m: f64,
    /// Inlier count.
    pub inliers: u32,
    /// Outlier count.
    pub outliers: u32,
}

/// What the publisher knows about a result, before it is framed for the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationSummary {
    /// Which bone.
    pub bone: Bone,
    /// The model file that was registered ([`model_identity`]).
    pub model: ModelId,
    /// `robot_from_ct`.
    pub robot_from_ct: Isometry3<f64>,
    /// RMS residual, metres.
    pub rms_m: f64,
    /// See [`RegistrationMsg::weakest_constraint`].
    pub weakest_constraint: f64,
    /// See [`RegistrationMsg::predicted_tre_m`].
    pub predicted_tre_m: f64,
    /// Inlier count.
    pub inliers: u32,
    /// Outlier count.
    pub outliers: u32,
    /// Whether the result may be used to cut.
    pub valid: bool,
}

impl RegistrationMsg {
    /// Frames a result from `publisher`: fills header, flags and checksum.
    pub fn new(
        summary: &RegistrationSummary,
        publisher: PublisherId,
        sequence: u64,
        heartbeat: u64,
        stamp_ns: u64,
    ) -> Self {
        let mut msg = RegistrationMsg {
            publisher_id: publisher.id,
            sequence,
            heartbeat,
            stamp_ns,
            robot_from_ct: isometry_to_row_major(&summary.robot_from_ct),
            rms_m: summary.rms_m,
            weakest_constraint: summary.weakest_constraint,
            predicted_tre_m: summary.predicted_tre_m,
            model_id: summary.model.0,
            inliers: summary.inliers,
            outliers: summary.outliers,
            publisher_pid: publisher.pid,
            reserved: 0,
            magic: MAGIC,
            version: VERSION,
            bone: summary.bone as u8,
            flags: if summary.valid { FLAG_VALID } else { 0 },
            checksum: 0,
        };
        msg.checksum = msg.compute_checksum();
        msg
    }

    /// Re-stamps the same result as a heartbeat (new counter and time, checksum updated).
    pub fn heartbeat(&self, heartbeat: u64, stamp_ns: u64) -> Self {
        let mut msg = *self;
        msg.heartbeat = heartbeat;
        msg.stamp_ns = stamp_ns;
        msg.checksum = msg.compute_checksum();
        msg
    }

    /// CRC-64/XZ over every field but `checksum`, little-endian, in declaration order.
    pub fn compute_checksum(&self) -> u64 {
        let mut d = CRC64.digest();
        d.update(&self.publisher_id.to_le_bytes());
        d.update(&self.sequence.to_le_bytes());
        d.update(&self.heartbeat.to_le_bytes());
        d.update(&self.stamp_ns.to_le_bytes());
        for v in &self.robot_from_ct {
            d.update(&v.to_le_bytes());
        }
        d.update(&self.rms_m.to_le_bytes());
        d.update(&self.weakest_constraint.to_le_bytes());
        d.update(&self.predicted_tre_m.to_le_bytes());
        d.update(&self.model_id);
        d.update(&self.inliers.to_le_bytes());
        d.update(&self.outliers.to_le_bytes());
        d.update(&self.publisher_pid.to_le_bytes());
        d.update(&self.reserved.to_le_bytes());
        d.update(&self.magic.to_le_bytes());
        d.update(&self.version.to_le_bytes());
        d.update(&[self.bone, self.flags]);
        d.finalize()
    }

    /// The registration's identity: the first [`REGISTRATION_ID_BITS`] bits of a SHA-256 over
    /// the bone, the model identity, `robot_from_ct` and the quality figures (RMS, weakest
    /// constraint, predicted TRE, inliers, outliers), little-endian; never 0. Not over the
    /// sequence, heartbeat, stamp, publisher or flags: a heartbeat, a restarted publisher or
    /// a replay of the same result is the same registration; any change of what was
    /// registered is another. Allocation-free (about a microsecond).
    pub fn registration_id(&self) -> u64 {
        let mut h = Sha256::new();
        h.update(REGISTRATION_ID_DOMAIN);
        h.update([self.bone]);
        h.update(self.model_id);
        for v in &self.robot_from_ct {
            h.update(v.to_le_bytes());
        }
        h.update(self.rms_m.to_le_bytes());
        h.update(self.weakest_constraint.to_le_bytes());
        h.update(self.predicted_tre_m.to_le_bytes());
        h.update(self.inliers.to_le_bytes());
        h.update(self.outliers.to_le_bytes());
        let digest = h.finalize();
        let mut first = [0u8; 8];
        first.copy_from_slice(&digest[..8]);
        let id = u64::from_le_bytes(first) & ((1u64 << REGISTRATION_ID_BITS) - 1);
        id.max(1)
    }

    /// The publisher of a message whose header and checksum hold (its other fields may still
    /// be refused by [`validate`](Self::validate)), `None` for a damaged one: who sent a refused
    /// result. Allocation-free.
    pub fn intact_publisher(&self) -> Option<PublisherId> {
        let intact = self.magic == MAGIC
            && self.version == VERSION
            && self.reserved == 0
            && self.checksum == self.compute_checksum();
        intact.then_some(PublisherId {
            id: self.publisher_id,
            pid: self.publisher_pid,
        })
    }

    /// Checks header, checksum, bone, finiteness, rigidity and the valid flag, in that order.
    /// Allocation-free; safe to call in the control loop.
    pub fn validate(&self) -> Result<ValidRegistration, WireError> {
        if self.magic != MAGIC || self.version != VERSION || self.reserved != 0 {
            return Err(WireError::BadHeader);
        }
        if self.checksum != self.compute_checksum() {
            return Err(WireError::Checksum);
        }
        let bone = Bone::from_u8(self.bone).ok_or(WireError::UnknownBone)?;
        let finite = self.robot_from_ct.iter().all(|v| v.is_finite())
            && self.rms_m.is_finite()
            && self.weakest_constraint.is_finite()
            && self.predicted_tre_m.is_finite();
        if !finite {
            return Err(WireError::NotFinite);
        }
        let robot_from_ct = isometry_from_row_major(&self.robot_from_ct, RIGIDITY_TOLERANCE)
            .ok_or(WireError::NotRigid)?;
        if self.flags & FLAG_VALID == 0 {
            return Err(WireError::Invalid);
        }
        Ok(ValidRegistration {
            id: self.registration_id(),
            bone,
            model: ModelId(self.model_id),
            publisher: PublisherId {
                id: self.publisher_id,
                pid: self.publisher_pid,
            },
            sequence: self.sequence,
            heartbeat: self.heartbeat,
            stamp_ns: self.stamp_ns,
            robot_from_ct,
            rms_m: self.rms_m,
            weakest_constraint: self.weakest_constraint,
            predicted_tre_m: self.predicted_tre_m,
            inliers: self.inliers,
            outliers: self.outliers,
        })
    }
}

/// A 4×4 homogeneous matrix, row-major.
pub fn isometry_to_row_major(iso: &Isometry3<f64>) -> [f64; 16] {
    let m = iso.to_homogeneous();
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[4 * r + c] = m[(r, c)];
        }
    }
    out
}

/// Reads a row-major 4×4 matrix as a rigid transform, or `None` when it is not rigid within
/// `tol` (rotation columns orthonormal, determinant +1, last row `0 0 0 1`) or not finite.
pub fn isometry_from_row_major(m: &[f64; 16], tol: f64) -> Option<Isometry3<f64>> {
    let h = Matrix4::from_row_slice(m);
    if h.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let last = [h[(3, 0)], h[(3, 1)], h[(3, 2)], h[(3, 3)] - 1.0];
    if last.iter().any(|v| v.abs() > tol) {
        return None;
    }
    let r: Matrix3<f64> = h.fixed_view::<3, 3>(0, 0).into_owned();
    let gram = r.transpose() * r - Matrix3::identity();
    if gram.iter().any(|v| v.abs() > tol) || (r.determinant() - 1.0).abs() > tol {
        return None;
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Some(Isometry3::from_parts(
        Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]),
        rot,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    const PUBLISHER: PublisherId = PublisherId { id: 7, pid: 70 };

    fn summary() -> RegistrationSummary {
        RegistrationSummary {
            bone: Bone::Femur,
            model: ModelId::of_bytes(b"ply\nformat ascii 1.0\n"),
            robot_from_ct: Isometry3::new(
                Vector3::new(0.5, -0.1, 0.2),
                Vector3::new(0.1, -0.2, 0.3),
            ),
            rms_m: 0.0004,
            weakest_constraint: 0.2,
            predicted_tre_m: 0.0003,
            inliers: 190,
            outliers: 10,
            valid: true,
        }
    }

    #[test]
    fn layout_has_no_padding() {
        // 4 u64 + 16 f64 + 3 f64 + 32 u8 + 4 u32 + u32 + u16 + 2 u8 + u64
        // = 32 + 128 + 24 + 32 + 16 + 4 + 2 + 2 + 8
        assert_eq!(core::mem::size_of::<RegistrationMsg>(), 248);
        assert_eq!(core::mem::align_of::<RegistrationMsg>(), 8);
    }

    #[test]
    fn round_trip_validates() {
        let s = summary();
        let msg = RegistrationMsg::new(&s, PUBLISHER, 3, 7, 1_000);
        let v = msg.validate().unwrap();
        assert_eq!(v.bone, Bone::Femur);
        assert_eq!(v.sequence, 3);
        assert_eq!(v.model, s.model);
        assert_eq!(v.publisher, PUBLISHER);
        assert_eq!(v.outliers, 10);
        assert!(
            (v.robot_from_ct.to_homogeneous() - s.robot_from_ct.to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
        let hb = msg.heartbeat(8, 2_000);
        assert_eq!(hb.validate().unwrap().heartbeat, 8);
    }

    #[test]
    fn the_identity_is_the_content_not_the_sender() {
        let s = summary();
        let id = RegistrationMsg::new(&s, PUBLISHER, 3, 7, 1_000).registration_id();
        assert!(id != 0 && id < 1 << REGISTRATION_ID_BITS);
        // Another publisher, sequence, heartbeat and stamp: the same registration.
        let other = PublisherId { id: 99, pid: 990 };
        let again = RegistrationMsg::new(&s, other, 1, 1, 5).heartbeat(4, 9);
        assert_eq!(again.validate().unwrap().id, id);
        // Anything registered differently is another registration.
        let mut moved = s;
        moved.robot_from_ct.translation.vector.x += 0.003;
        let mut other_model = s;
        other_model.model = ModelId::of_bytes(b"ply\nformat ascii 1.0\ncomment\n");
        let mut other_bone = s;
        other_bone.bone = Bone::Tibia;
        let mut other_rms = s;
        other_rms.rms_m *= 1.0 + 1e-12;
        let mut other_outliers = s;
        other_outliers.outliers += 1;
        for changed in [moved, other_model, other_bone, other_rms, other_outliers] {
            let m = RegistrationMsg::new(&changed, PUBLISHER, 3, 7, 1_000);
            assert_ne!(m.registration_id(), id, "{changed:?}");
        }
    }

    #[test]
    fn model_identity_is_the_sha256_of_the_file() {
        let dir = std::env::temp_dir().join(format!("tka-wire-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.ply");
        std::fs::write(&path, b"abc").unwrap();
        // SHA-256("abc"), FIPS 180-2 appendix B.1.
        assert_eq!(
            model_identity(&path).unwrap().hex(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        let missing = model_identity(&dir.join("none.ply"))
            .unwrap_err()
            .to_string();
        assert!(missing.contains("none.ply"), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn publishers_draw_distinct_identities() {
        let a = PublisherId::random();
        let b = PublisherId::random();
        assert!(a.id != 0 && b.id != 0 && a.id != b.id);
        assert_eq!(a.pid, std::process::id());
    }

    #[test]
    fn every_corruption_is_refused() {
        let msg = RegistrationMsg::new(&summary(), PUBLISHER, 1, 1, 1);
        let mut m = msg;
        m.robot_from_ct[3] += 1e-3;
        assert_eq!(m.validate(), Err(WireError::Checksum));
        let mut m = msg;
        m.model_id[31] ^= 1;
        assert_eq!(m.validate(), Err(WireError::Checksum));
        let mut m = msg;
        m.publisher_id ^= 1;
        assert_eq!(m.validate(), Err(WireError::Checksum));
        let mut m = msg;
        m.magic = 0;
        assert_eq!(m.validate(), Err(WireError::BadHeader));
        let mut m = msg;
        m.version = 1;
        m.checksum = m.compute_checksum();
        assert_eq!(m.validate(), Err(WireError::BadHeader));
        let mut m = msg;
        m.reserved = 1;
        m.checksum = m.compute_checksum();
        assert_eq!(m.validate(), Err(WireError::BadHeader));
        let mut m = msg;
        m.robot_from_ct[0] = f64::NAN;
        m.checksum = m.compute_checksum();
        assert_eq!(m.validate(), Err(WireError::NotFinite));
        let mut m = msg;
        m.robot_from_ct[0] *= 1.01;
        m.checksum = m.compute_checksum();
        assert_eq!(m.validate(), Err(WireError::NotRigid));
        let mut m = msg;
        m.bone = 9;
        m.checksum = m.compute_checksum();
        assert_eq!(m.validate(), Err(WireError::UnknownBone));
        let mut s = summary();
        s.valid = false;
        assert_eq!(
            RegistrationMsg::new(&s, PUBLISHER, 1, 1, 1).validate(),
            Err(WireError::Invalid)
        );
    }

    #[test]
    fn reflection_is_not_rigid() {
        let mut m = isometry_to_row_major(&Isometry3::identity());
        m[0] = -1.0;
        assert!(isometry_from_row_major(&m, 1e-6).is_none());
    }
}
