//! The safety gate every motion command passes, and force-guided jog.
//!
//! The gate is the only way to reach a robot backend: backends accept a [`GatedCommand`], and
//! only this crate can construct one. The crate depends on no other crate of ours, allocates
//! nothing, and builds without `std` (feature `std`, on by default, adds `std::error::Error`).
//!
//! Each 1 ms cycle the loop fills a [`GateInput`] and calls [`Gate::check`]; the gate computes
//! the tool pose of what it is about to release through [`ToolKinematics`], and returns the
//! [`GatedCommand`] for the backend with a [`Decision`] (outcome, scale factor, reasons). In
//! force-guided jog, [`Jog::step`] turns the measured wrench into the next tool pose, which the
//! loop converts to joints and gates like any other setpoint. See `docs/safety.md`.
//!
//! ```
//! use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
//! use safety::*;
//!
//! /// Stand-in for the controller's Puma 560 model: joints 0–2 are the burr position.
//! struct Cartesian;
//! impl ToolKinematics for Cartesian {
//!     fn robot_from_tool(&self, q: &Joints) -> Isometry3<f64> {
//!         let r = UnitQuaternion::from_euler_angles(q[3], q[4], q[5]);
//!         Isometry3::from_parts(Translation3::new(q[0], q[1], q[2]), r)
//!     }
//! }
//! fn ik(pose: &Isometry3<f64>) -> Joints {
//!     let (r, p, y) = pose.rotation.euler_angles();
//!     let t = pose.translation.vector;
//!     [t.x, t.y, t.z, r, p, y]
//! }
//!
//! # fn main() -> Result<(), SafetyError> {
//! let mut gate = Gate::new(GateConfig::default())?; // validated once, at start-up
//! let home: Joints = [0.4, 0.0, 0.3, 0.0, 0.0, 0.0];
//! let mut input = GateInput {
//!     cycle: 1,
//!     now_ns: 1_000_000,
//!     dt_s: 0.001,
//!     context: MotionContext::Idle,
//!     q_request_rad: home,
//!     qd_request_rad_s: [0.0; JOINTS],
//!     q_measured_rad: home,
//!     qd_measured_rad_s: [0.0; JOINTS],
//!     measured_age_cycles: 0,
//!     wrench_sensor: Wrench::zero(),
//!     wrench_age_cycles: 0,
//!     registration: RegistrationStatus::absent(),
//!     bone_volumes: [None; MAX_BONES],
//!     bone_motion: [BoneMotionStatus::not_fitted(); MAX_BONES],
//!     overrun_streak: 0,
//!     enabling_held: false,
//!     estop_pressed: false,
//!     shutdown: false,
//! };
//!
//! // Start-up: latched with the drives off until a valid measurement and an explicit reset.
//! let out = gate.check(&input, &Cartesian);
//! assert_eq!(out.decision.outcome, Outcome::Stop(StopCategory::Cat0));
//! assert_eq!(out.decision.first, Some(Reason::StartUp));
//! gate.reset()?;
//! gate.tare(&input.wrench_sensor)?; // tool free: this reading is the bias plus its weight
//!
//! // A force-guided jog cycle: the surgeon pushes 10 N along x.
//! let mut jog = Jog::new(JogConfig::default(), &gate)?;
//! let mode = JogMode::TranslationOnly;
//! let push = Wrench { force_n: Vector3::new(10.0, 0.0, 0.0), torque_nm: Vector3::zeros() };
//! let step = jog.step(
//!     &gate,
//!     &JogInput { dt_s: 0.001, mode, wrench_sensor: push, wrench_age_cycles: 0, enabling_held: true },
//! );
//! input.cycle += 1;
//! input.now_ns += 1_000_000;
//! input.context = MotionContext::Jog(mode);
//! input.q_request_rad = ik(&step.robot_from_tool_target);
//! input.wrench_sensor = push;
//! input.enabling_held = true;
//! let out = gate.check(&input, &Cartesian);
//! // backend.command(now_ns, out.command)?;  — the only way to the drives
//! let d = out.decision;
//! match d.outcome {
//!     Outcome::Pass | Outcome::Scale => {} // trajectory clock += d.scale * dt
//!     Outcome::Hold => {}
//!     Outcome::Stop(_) => unreachable!("log d.first and d.active.iter().map(Reason::code)"),
//! }
//! assert_eq!(d.drive, DriveState::Follow);
//! assert!(out.command.q_rad()[0] > home[0]);
//! # Ok(())
//! # }
//! ```
#![cfg_attr(not(feature = "std"), no_std)]

pub mod command;
pub mod config;
pub mod constraint;
pub mod decision;
pub mod error;
pub mod gate;
pub mod geometry;
pub mod input;
pub mod jog;
pub mod reason;
pub mod types;
pub mod volume;
pub mod wrench;

pub use command::{DriveState, GatedCommand};
pub use config::{
    BoneMotionLimits, ForceLimits, Freshness, GateConfig, HAND_GUIDING_MAX_SPEED_M_S, JointLimits,
    MAX_KEEP_OUT, MAX_TRACKING_WINDOW, MeasuredLimits, RegistrationLimits, StopConfig,
    TcpSpeedLimits, Timing,
};
pub use constraint::{CutConstraint, MAX_BOUNDARY_VERTICES};
pub use decision::{Decision, GateOutput, Outcome, StopPhase};
pub use error::SafetyError;
pub use gate::Gate;
pub use geometry::{Aabb, KeepOut, Wall};
pub use input::{BoneMotionStatus, GateInput, JogMode, MotionContext, RegistrationStatus};
pub use jog::{Jog, JogConfig, JogInput, JogOutput, JogStatus, WallKind};
pub use reason::{Reason, ReasonSet, StopCategory};
pub use types::{JOINTS, Joints, ToolKinematics, Twist, Wrench};
pub use volume::{BoneVolume, Face, MAX_BONE_FACES, MAX_BONES, MAX_REMOVABLE};
pub use wrench::{ToolLoad, WrenchModel};
