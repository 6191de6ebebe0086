//! The registration laboratory: what the registration is tried on, kept out of the library that
//! runs in the operating room.
//!
//! - [`synthetic`]: the generated distal femur and proximal tibia (meshes with region labels,
//!   fiducials and preregistration landmarks) and the random perturbations of the paper's
//!   protocol.
//! - [`digitizer`]: the one simulated digitizer (the paper's FARO arm, 0.3 mm at 95%): the
//!   experiments' and tests' on these bones, and the simulator's on its own (`sim::digitizer`).
//! - [`experiment`]: the paper's validation tables (Tables 1–5), the plain-ICP vs full-protocol
//!   success rates and the vertex-matching bias, run on a generated bone or on a model file
//!   with region labels (`tka-register experiment`).
//!
//! It depends on `registration` and nothing else of ours; the `tka-register` binary
//! (`tka-register-cli`), the tests of the registration algorithms on generated bones
//! (`tests/`, the benchmarks in `benches/`) and the simulator's digitizer use it. See docs/registration.md for the figures.

//! Where to start: a generated bone ([`tibia`], [`femur`]), digitized by [`digitize_mesh`] over
//! some of its regions, registered by the library from a perturbed start:
//!
//! ```
//! use rand::SeedableRng;
//! use registration::io::Model;
//! use registration::protocol::{Init, Options, register};
//! use registration::surface::Surface;
//! use tka_lab::{DigitizerOptions, Regions, digitize_mesh, perturbation, sigma_from_95, tibia};
//!
//! let bone = tibia();
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! // 100 points on the plateau (region 1) and around it (2), 0.3 mm noise at 95%, no outliers.
//! let options = DigitizerOptions {
//!     count: 100,
//!     regions: Regions::Shares(vec![(1, 0.75), (2, 0.25)]),
//!     noise_sigma: sigma_from_95(0.3e-3),
//!     outlier_fraction: 0.0,
//!     outlier_offset: (0.002, 0.006),
//! };
//! let digitized = digitize_mesh(&bone.model, &bone.triangle_regions, &options, &mut rng)?;
//! // The points are in the model frame: the truth is the identity. Start 10° and 5 mm off it.
//! let centre = registration::geometry::centroid(&digitized.points);
//! let start = perturbation(&mut rng, &centre, 10f64.to_radians(), 5e-3);
//! // The lattice the paper registered to: the mesh's vertices with estimated normals.
//! let lattice = Model { triangles: None, normals: None, ..bone.model.clone() };
//! let surface = Surface::new(&lattice)?;
//! let r = register(&surface, &digitized.points, &Init::Transform(start), &Options::default())?;
//! let fiducials = registration::geometry::centroid(&bone.fiducials);
//! let off = (r.model_from_data * fiducials - fiducials).norm();
//! assert!(r.model_from_data.rotation.angle().to_degrees() < 1.0 && off < 1e-3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

// `!(x > 0.0)` is deliberate throughout: unlike `x <= 0.0` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod digitizer;
pub mod experiment;
pub mod synthetic;

pub use digitizer::{
    CHI3_95, DigitizeError, Digitized, DigitizerOptions, Regions, Touchable, digitize,
    digitize_mesh, sigma_from_95,
};
pub use experiment::{Settings, Specimen};
pub use synthetic::{SyntheticBone, bone, femur, perturbation, tibia};
