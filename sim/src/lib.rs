//! The kinematic simulator: the operating room around the controller — the arm's servos, the
//! wrist force sensor, the bones and the burr removing them, the bone-motion monitor, the
//! digitizer — behind the same traits as the hardware (`controller::hw`), and the evaluation
//! of how well the bone was cut. `tka-sim` (`src/bin/tka-sim`) runs it from the command line.
//!
//! Where to start: a [`Theatre`] loads the plans and voxelises their bones once;
//! [`run_job`] runs the controller's own loop ([`controller::run_loop`]) on simulated time
//! against a fresh [`Stage`] of it (simulated arm, sensor and monitor in one [`World`]) and
//! evaluates the cuts. [`run`] holds the scenarios built on that: `tka-sim cut`, the surgery,
//! jog, accuracy and fault campaigns, the devices on PTYs.
//!
//! The modules, by what they are:
//! - the simulated hardware: [`arm`] (servo model and link), [`ft`] (wrist sensor), the
//!   bone-motion monitor ([`SimBoneMonitor`]), [`peers`] (the serial devices' far ends, for the
//!   drivers on PTYs), [`realism`] (the world's error sources);
//! - the bones and the cutting: [`bone`] (the anatomy as distance fields, the CT-derived
//!   models), [`cutting`] (voxels, dexels, the world, scripted bone motion), [`evaluate`] (the
//!   cut measured against the plan);
//! - the registration's side: [`digitizer`] (the digitizer on these bones), [`basin`] (the
//!   far-start experiment);
//! - the runs: [`run`].
//!
//! ```
//! use controller::app::NoHooks;
//! use sim::run::{GivenRegistration, JobOptions};
//! use sim::{Bone, HardwareParams, Theatre, run_job};
//!
//! # fn main() -> Result<(), sim::Error> {
//! let plan = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/plans/tibia_short.toml");
//! let theatre = Theatre::load(&[plan.as_ref()], 1000.0, HardwareParams::default())?;
//! // The bone lies where the plan expects it, and the controller is told exactly that.
//! let pose = theatre.bones[0].plan.plan.default_robot_from_ct;
//! let given = [GivenRegistration::exact(Bone::Tibia, pose)];
//! let opts = JobOptions {
//!     max_simulated_s: 5.0,
//!     ..JobOptions::default()
//! };
//! let out = run_job(&theatre, &[pose], &given, &opts, &mut NoHooks)?;
//! assert_eq!(out.stop_reason, None);
//! assert!((out.simulated_s - 5.0).abs() < 0.01);
//! assert_eq!(out.bones[0].removed_outside_mm3, 0.0);
//! # Ok(())
//! # }
//! ```

// The simulated hardware.
pub mod arm;
pub mod ft;
mod monitor;
pub mod peers;
pub mod realism;

// The bones and the cutting.
pub mod bone;
pub mod cutting;
pub mod evaluate;

// The registration's side.
pub mod basin;
pub mod digitizer;

// The runs.
pub mod run;

mod error;

pub use arm::{SimArm, SimArmParams};
pub use bone::{Anatomy, Bone};
pub use cutting::World;
pub use error::Error;
pub use ft::{FtParams, SimForceSensor};
pub use monitor::{MonitorError, MonitorParams, SimBoneMonitor};
pub use run::{HardwareParams, JobOptions, Stage, Theatre, run_job};
