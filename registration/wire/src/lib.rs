//! What crosses process boundaries, in one small crate that every side uses (copper-rs keeps
//! its payloads apart from its tasks the same way): `tka-register` publishes with it, the
//! controller's real-time executable subscribes with it, the simulator plays both.
//!
//! - The registration message ([`RegistrationMsg`], fixed-size `#[repr(C)]`, checksummed) and
//!   what it carries: the [`Bone`], the model's identity ([`ModelId`], [`model_identity`]), the
//!   publisher's ([`PublisherId`]), the checked result ([`ValidRegistration`]).
//! - Its iceoryx2 plumbing ([`ipc`]): publisher with heartbeat, allocation-free subscriber,
//!   liveness monitor, isolated namespaces for tests, `CLOCK_MONOTONIC` ([`monotonic_ns`]).
//! - The operator's commands and their iceoryx2 request–response service, both ends
//!   ([`operator`]: `tka-controller op` sends, the controller's loop answers).
//! - Result files written atomically ([`files::write_atomic`]), which both sides write.
//!
//! Nothing here pulls a registration algorithm, a file-format parser or a command-line crate:
//! the controller's build stays free of them. `Bone` gets serde and clap's `ValueEnum` behind
//! the `serde` and `clap` features.
//!
//! ```
//! use nalgebra::{Isometry3, Vector3};
//! use wire::{Bone, ModelId, PublisherId, RegistrationMsg, RegistrationSummary};
//!
//! let summary = RegistrationSummary {
//!     bone: Bone::Tibia,
//!     model: ModelId::of_bytes(b"the model file's bytes"),
//!     robot_from_ct: Isometry3::new(Vector3::new(0.6, 0.0, 0.2), Vector3::zeros()),
//!     rms_m: 2e-4,
//!     weakest_constraint: 0.05,
//!     predicted_tre_m: 1e-4,
//!     inliers: 190,
//!     outliers: 10,
//!     valid: true,
//! };
//! let publisher = PublisherId { id: 7, pid: 70 };
//! let msg = RegistrationMsg::new(&summary, publisher, 1, 1, 0);
//! let checked = msg.validate().expect("a valid, rigid, checksummed result");
//! assert_eq!(checked.bone, Bone::Tibia);
//!
//! let mut corrupted = msg;
//! corrupted.rms_m += 1e-9;
//! assert_eq!(corrupted.validate(), Err(wire::WireError::Checksum));
//! ```

pub mod error;
pub mod files;
pub mod ipc;
mod msg;
pub mod operator;

pub use error::Error;
pub use ipc::monotonic_ns;
pub use msg::*;
