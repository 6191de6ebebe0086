//! The controller: the fixed-rate real-time loop that mills a resection plan with a Puma 560,
//! every command passing the safety gate (`safety::GatedCommand` is the only command type a
//! backend accepts).
//!
//! Where to start: a [`Wiring`] turns the job's plans into a [`Controller`] and the channels it
//! talks through; [`Controller::step`] is one cycle (read the sensors → newest registrations and
//! trajectories → operator commands and modes → setpoint → gate → backend → telemetry), and
//! [`run_loop`] runs cycles on a [`Clock`]'s absolute deadlines. `tka-controller run` does the
//! same inside a session ([`app::session`]: the planner and registration supervisor threads,
//! the logger, the operator's interfaces).
//!
//! The modules, by what they are:
//! - the hardware ports: [`hw`] (clock, arm, wrist sensor, bone monitor: small traits the
//!   serial drivers, the emulated rig and the simulator implement);
//! - the loop: [`app`] (the cycle, job execution, runner, session), [`modes`] (the state
//!   machine), [`registration_intake`] (checking and holding registrations), [`operator`]
//!   (commands in, replies out) and [`telemetry`] (records out, the logger);
//! - real-time plumbing: [`rt`] (clocks, deadlines, statistics, scheduling, allocation
//!   counts);
//! - implementations of the ports: [`serial`] (ATI F/T sensor, servo link, bone monitor) and
//!   [`emulated`] (an in-memory rig for tests and `--backend emulated`);
//! - the arm model and the offline planning, their own crates re-exported: [`kinematics`],
//!   [`plan`], [`path`].
//!
//! The loop allocates nothing, blocks on nothing, shares no lock and does not panic after
//! start-up; fallible set-up and every allocation happen in [`Wiring::build`].
//!
//! ```
//! use controller::emulated;
//! use controller::hw::NoBoneMonitor;
//! use controller::kinematics::Puma560;
//! use controller::modes::OperatorCommand;
//! use controller::registration_intake::FixedRegistrations;
//! use controller::{BonePlan, Io, Mode, Wiring, plan_bone};
//! use wire::{PublisherId, RegistrationMsg, RegistrationSummary};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! // Start-up (fallible, allocating): the plan, a registration of its bone and the trajectory
//! // planned for it, the controller and its channels, an emulated arm and wrist sensor.
//! let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/plans/tibia.toml");
//! let plan = BonePlan::load(file.as_ref(), registration::io::read_model_points)?;
//! let pose = plan.plan.default_robot_from_ct;
//! let summary = RegistrationSummary {
//!     bone: plan.bone(),
//!     model: plan.model_id(),
//!     robot_from_ct: pose,
//!     rms_m: 3e-4,
//!     weakest_constraint: 0.2,
//!     predicted_tre_m: 3e-4,
//!     inliers: 190,
//!     outliers: 10,
//!     valid: true,
//! };
//! let msg = RegistrationMsg::new(&summary, PublisherId { id: 1, pid: 1 }, 1, 1, 0);
//! let planned = plan_bone(&plan, &Puma560::corke(), &pose, msg.registration_id())
//!     .map_err(|f| f.message)?;
//! let q0 = planned.trajectory.start_joints();
//! let mut registrations = FixedRegistrations::new();
//! registrations.publish(plan.bone(), msg);
//! let wiring = Wiring::for_plans(&[plan], 1000.0)?;
//! let (mut robot, mut ft) = emulated::rig(q0, wiring.arm, wiring.config.gate.tool);
//! let mut wired = wiring.build()?;
//! wired.send_planned(planned)?;
//!
//! // The loop: one cycle per millisecond, the operator powering the drives and starting.
//! let mut io = Io {
//!     robot: &mut robot,
//!     ft: &mut ft,
//!     registrations: &mut registrations,
//!     bone_monitor: &mut NoBoneMonitor,
//! };
//! let ctl = &mut wired.ctl;
//! let mut now_ns = 1_000_000_000;
//! for _ in 0..2000 {
//!     let report = ctl.step(now_ns, 1e-3, 0, &mut io);
//!     if matches!(report.mode, Mode::Idle | Mode::Ready) && ctl.awaiting_power_on() {
//!         ctl.command(now_ns, OperatorCommand::PowerOn);
//!     }
//!     if report.mode == Mode::Ready {
//!         ctl.command(now_ns, OperatorCommand::EnableHeld);
//!         ctl.command(now_ns, OperatorCommand::Start);
//!     }
//!     now_ns += 1_000_000;
//! }
//! assert_eq!(ctl.mode(), Mode::Executing);
//! assert!(wired.telemetry.try_iter().count() > 0);
//! # Ok(())
//! # }
//! ```

// The ports.
pub mod hw;

// The loop.
pub mod app;
pub mod modes;
pub mod operator;
pub mod registration_intake;
pub mod telemetry;

// Real-time plumbing.
pub mod rt;

// Implementations of the ports.
pub mod emulated;
pub mod serial;

// The arm model and the offline planning are their own crates; re-exported under the names the
// loop's users know (`controller::kinematics::Puma560`, `controller::plan::Plan`).
pub use kinematics;
pub use planning::{path, plan};

pub use app::{
    AppError, BonePlan, Controller, ControllerConfig, Io, LoopHooks, LoopLimits, LoopReport,
    PlannedBone, StepReport, Wired, Wiring, plan_bone, run_loop,
};
pub use hw::{BoneMonitor, Clock, ForceSensor, RobotBackend};
pub use modes::{Event, Mode};
pub use rt::{StepClock, WallClock};
pub use telemetry::Telemetry;
