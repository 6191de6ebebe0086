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
//! ```
//! use kinematics::Puma560;
//! use planning::path::{ReachOptions, plan_trajectory};
//! use planning::plan::Plan;
//!
//! let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
//! let plan = Plan::load(format!("{root}/data/plans/tibia.toml")).expect("a valid plan");
//! assert_eq!(plan.planes.len(), 1);
//! # let _ = (plan_trajectory, ReachOptions::default(), Puma560::corke());
//! ```

pub mod path;
pub mod plan;
