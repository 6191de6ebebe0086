//! Planning a resection, before the loop runs or on its planner thread (it allocates and takes
//! milliseconds; the loop only samples what it produced):
//!
//! - [`plan`]: the plan file (TOML, millimetres and degrees at the edge, SI inside), validated
//!   with the file, line and field of every problem ([`plan::Plan::load`]), and the
//!   registration result file ([`plan::read_registration`]).
//! - [`path`]: the planes' milling passes in 2–3 mm layers ([`path::passes`]), the toolpath,
//!   reachability and the choice of spin ([`path::reach`]), timed trajectories
//!   ([`path::plan_trajectory`]) and their allocation-free sampler, SVG pictures of the passes.
//!
//! The thinnest real use, what the controller's planner thread does for each registration:
//!
//! ```
//! use kinematics::Puma560;
//! use planning::{Cursor, Plan, ReachOptions, plan_trajectory};
//!
//! let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
//! let plan = Plan::load(format!("{root}/data/plans/tibia.toml")).expect("a valid plan");
//! assert_eq!(plan.planes.len(), 1);
//! // The model's points (CT, m), read by the executable's reader: planning parses no mesh.
//! let model = registration::io::read_model_points(&plan.model).expect("the tibia model");
//! let robot_from_ct = plan.default_robot_from_ct; // a registration's, in the operating room
//! let planned = plan_trajectory(&plan, &model, &robot_from_ct, &Puma560::corke(), &ReachOptions::default())
//!     .expect("reachable at the default placement");
//! let trajectory = &planned.trajectory;
//! // What the loop does each cycle, allocation-free: sample the target pose at a time.
//! let mut cursor = Cursor::default();
//! let halfway = trajectory.sample(&mut cursor, trajectory.duration_s() / 2.0);
//! assert_eq!(halfway.plane, 0);
//! assert!(trajectory.duration_s() > 60.0);
//! ```

pub mod path;
pub mod plan;

pub use path::{Cursor, PathError, Planned, ReachOptions, Sample, Trajectory, plan_trajectory};
pub use plan::{Plan, PlanError};
