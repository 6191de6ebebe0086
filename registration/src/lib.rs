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
//! - [`mod@reregister`]: the quick re-registration after the bone moved ([`reregister::reregister`],
//!   from the previous registration and 10–30 new points).
//! - [`report`], [`itk`]: `INIT.json`/`RESULT.json` and the ITK transform file.
//! - [`wire`], [`ipc`]: the message and its iceoryx2 publisher, subscriber and liveness monitor
//!   (the `wire` crate, re-exported: the controller uses it without this crate).
//!
//! SI units inside; see `docs/registration.md` for the command line, conventions and figures.
//!
//! Where to start: read the model ([`read_model`]), make it a [`Surface`], and [`register`] the
//! digitized points to it from a start ([`Init`]: four landmark pairs, or a transform):
//!
//! ```
//! use nalgebra::{Isometry3, Vector3};
//! use registration::{Init, Options, Surface, read_model, register};
//!
//! # fn main() -> Result<(), registration::Error> {
//! let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/bones/tibia.ply");
//! let model = read_model(file.as_ref())?; // millimetres in the file, metres here
//! let surface = Surface::new(&model)?;
//! // 200 points "digitized" on the bone, in a data frame 5 cm and 10° away from the CT's.
//! let data_from_model =
//!     Isometry3::new(Vector3::new(0.05, -0.02, 0.01), Vector3::new(0.0, 0.0, 0.17));
//! let step = model.points.len() / 200;
//! let data: Vec<_> = model.points.iter().step_by(step).map(|p| data_from_model * p).collect();
//! // Started 3 mm and 2° off, as the landmark fit leaves it.
//! let off = Isometry3::new(Vector3::new(0.003, 0.0, 0.0), Vector3::new(0.035, 0.0, 0.0));
//! let start = (off * data_from_model).inverse();
//! let r = register(&surface, &data, &Init::Transform(start), &Options::default())?;
//! let residual = r.model_from_data * data_from_model; // the identity when exact
//! assert!(residual.translation.vector.norm() < 1e-4 && residual.rotation.angle() < 1e-3);
//! assert!(r.rms < 1e-4);
//! # Ok(())
//! # }
//! ```

// `!(x > 0.0)` is deliberate throughout: unlike `x <= 0.0` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

// Reading models and points, and models prepared before surgery.
pub mod io;
pub mod prepared;

// The model ready for closest-point queries.
pub mod bvh;
pub mod geometry;
mod store;
pub mod surface;

// The paper's stages, and the protocol that runs them.
pub mod envelope;
pub mod icp;
pub mod landmarks;
pub mod protocol;
pub mod restarts;

// Judging a registration.
pub mod diagnostics;
pub mod evaluate;
pub mod stats;
pub mod verdict;

// After the bone moved.
pub mod reregister;

// Writing results.
pub mod itk;
pub mod report;

mod error;

/// The wire crate, under the names this crate gave its modules before it was split out:
/// `registration::wire::Bone`, `registration::ipc::Publisher`.
pub use ::wire::{self, ipc};
pub use error::Error;
pub use io::{Model, read_model, read_model_points, read_points};
pub use protocol::{Init, Options, Registration, register};
pub use reregister::{QuickOptions, Reregistration, reregister};
pub use surface::Surface;
