//! Non-fiducial registration of a CT bone model to points digitized on the exposed bone,
//! after the paper in `../shared/seed/registration-tka-paper.txt` (sections 3–5).
//!
//! Data flow: landmarks → preregistration → ICP → perturbation restarts → outlier elimination →
//! ICP again → diagnostics → [`wire::RegistrationMsg`] over iceoryx2 to the controller.
//!
//! - [`io`]: PLY/STL/CSV/XYZ readers (millimetres in files, metres out): [`io::read_model`],
//!   [`io::read_points`].
//! - [`surface`]: the model ready for closest-point queries (kd-tree, normals, triangles);
//!   [`prepared`]: the same computed before surgery (`tka-register prepare`) and read back fast.
//! - [`landmarks`], [`icp`], [`protocol`]: the paper's stages; [`protocol::register`] runs them all.
//! - [`diagnostics`]: constraint matrix, weakest directions, covariance, predicted TRE.
//! - [`evaluate`]: the paper's error transformation (the paper's Tables 2–4 are run by the
//!   laboratory, `tka-lab`, on its generated bones).
//! - [`reregister`]: the quick re-registration after the bone moved ([`reregister::reregister`],
//!   from the previous registration and 10–30 new points).
//! - [`report`], [`itk`]: `INIT.json`/`RESULT.json` and the ITK transform file.
//! - [`wire`], [`ipc`]: the message and its iceoryx2 publisher, subscriber and liveness monitor
//!   (the `wire` crate, re-exported: the controller uses it without this crate).
//!
//! SI units inside; see `docs/registration.md` for the command line, conventions and figures.

// `!(x > 0.0)` is deliberate throughout: unlike `x <= 0.0` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bvh;
pub mod diagnostics;
pub mod envelope;
pub mod error;
pub mod evaluate;
pub mod geometry;
pub mod icp;
pub mod io;
pub mod itk;
pub mod landmarks;
pub mod prepared;
pub mod protocol;
pub mod report;
pub mod reregister;
pub mod restarts;
pub mod stats;
pub mod surface;
pub mod verdict;

/// The wire crate, under the names this crate gave its modules before it was split out:
/// `registration::wire::Bone`, `registration::ipc::Publisher`.
pub use ::wire::{self, ipc};
pub use error::Error;
pub use reregister::{QuickOptions, Reregistration, reregister};
