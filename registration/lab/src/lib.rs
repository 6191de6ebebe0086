//! The registration laboratory: what the registration is tried on, kept out of the library that
//! runs in the operating room.
//!
//! - [`synthetic`]: the generated distal femur and proximal tibia (meshes with region labels,
//!   fiducials and preregistration landmarks) and the random perturbations of the paper's
//!   protocol.
//! - [`digitizer`]: the one simulated digitizer (the paper's FARO arm, 0.3 mm at 95%): the
//!   experiments' and tests' on these bones, and the simulator's on its own (`sim::digitizer`).
//! - [`experiment`]: the paper's validation tables (Tables 2–4), the plain-ICP vs full-protocol
//!   success rates and the vertex-matching bias, run on a generated bone or on a model file
//!   with region labels (`tka-register experiment`).
//!
//! It depends on `registration` and nothing else of ours; the `tka-register` binary
//! (`tka-register-cli`), the tests of the registration algorithms on generated bones
//! (`tests/`, the benchmarks in `benches/`) and the simulator's digitizer use it. See docs/registration.md for the figures.

// `!(x > 0.0)` is deliberate throughout: unlike `x <= 0.0` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod digitizer;
pub mod experiment;
pub mod synthetic;
