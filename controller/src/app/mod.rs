//! The controller application: the per-cycle [`Controller`], the fixed-rate [`runner`], job
//! planning off the real-time thread, and the iceoryx2 registration link with its supervisor.
//!
//! `tka-controller run` and the simulator's runs (`tka-sim cut`, `surgery`, …) are the same
//! code: they differ only in the clock, the backends and the registration source they hand in.

mod bone_motion;
mod commands;
pub mod cycle;
pub mod exec;
mod handoff;
pub mod inputs;
pub mod ipc;
pub mod job;
mod jog_shape;
mod log;
pub mod recycle;
pub mod runner;
mod sensors;
pub mod session;
mod setpoint;
pub mod shutdown;
mod wiring;

pub use cycle::{Controller, ControllerParts, Io, StepReport};
pub use inputs::InputSource;
pub use job::{
    BONE_VOLUME_MARGIN_M, BonePlan, PlanFailure, PlannedBone, ReadModel, bone_volume, plan_bone,
    plane_centres_ct,
};
pub use runner::{LoopHooks, LoopLimits, LoopReport, NoHooks, run_loop};
pub use shutdown::{ShutdownReport, SignalFlags, SignalWatch};
pub use wiring::{INBOX_CAPACITY, RECYCLE_CAPACITY, Wired, Wiring};

use safety::{GateConfig, JogConfig, StopCategory};

use crate::kinematics::{IkOptions, JointLimits, Puma560};
use crate::plan::Tool;

/// Errors of setting the controller up. (The cycle itself has none: hardware errors become
/// mode changes.)
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AppError {
    /// The safety configuration was refused.
    #[error("safety configuration: {0}")]
    Safety(safety::SafetyError),
    /// A plan or its bone model could not be loaded.
    #[error("{0}")]
    Plan(String),
    /// A configuration value is wrong.
    #[error("configuration: {0}")]
    Config(String),
    /// The iceoryx2 link could not be set up.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// A thread could not be started.
    #[error("thread: {0}")]
    Thread(String),
}

/// Everything the controller is configured with.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// Control rate, Hz (250–2000).
    pub rate_hz: f64,
    /// The safety gate's limits.
    pub gate: GateConfig,
    /// The force-guided jog's admittance.
    pub jog: JogConfig,
    /// Inverse kinematics options for the loop's setpoints.
    pub ik: IkOptions,
    /// A registration publisher whose heartbeat is older than this is lost, ns.
    pub heartbeat_timeout_ns: u64,
    /// Telemetry: every Nth cycle is logged (and every cycle whose gate decision is not
    /// `pass` or `hold`).
    pub telemetry_every: u32,
    /// Duration of the path-following ramp of an operator's pause and of a resume, s.
    pub pause_ramp_s: f64,
    /// Mean speed of a rejoin move back to the path, m/s.
    pub rejoin_speed_m_s: f64,
    /// Mean angular speed of a rejoin move, rad/s.
    pub rejoin_angular_speed_rad_s: f64,
    /// Shortest rejoin move, s.
    pub rejoin_min_s: f64,
    /// Share of the joint velocity and acceleration limits a transfer move uses.
    pub transfer_fraction: f64,
    /// Where the e-stop and the enabling device come from: the operator's commands, or the
    /// robot backend's hardware inputs (`--backend serial`).
    pub safety_inputs: InputSource,
}

/// Joint speed caps of the gate, rad/s: surgical speeds, well under the arm's limits, so that
/// the stopping distance from full speed (which the joint margins must cover) stays small.
/// The planner times trajectories against these caps too ([`gated_limits`]), so that a
/// planned path never meets the gate's speed limit.
pub const GATE_JOINT_SPEED_RAD_S: [f64; 6] = [0.5, 0.5, 0.5, 0.7, 0.7, 0.7];
/// Joint margins of the gate, rad: they cover the stopping distance `v²/2a + v·dt_max` from
/// the caps above (at the Puma's accelerations: 3.0° for joints 1–3 and 3.1° for the wrist
/// at 1 kHz, where `dt_max` is 10 ms; 3.9° and 4.3° at 250 Hz, where it is 40 ms), and they
/// are narrower than the planner's 5° ([`crate::path::ReachOptions::limit_margin_rad`]), so
/// that whatever the planner accepts the gate lets through.
pub const GATE_JOINT_MARGIN_RAD: [f64; 6] = [4.5 * core::f64::consts::PI / 180.0; 6];

/// The arm's joint limits with the velocities capped at the gate's [`GATE_JOINT_SPEED_RAD_S`]:
/// the envelope both the gate and the planner work in.
pub fn gated_limits(arm: &Puma560) -> JointLimits {
    let mut l = *arm.limits();
    l.max_velocity_rad_s =
        core::array::from_fn(|j| GATE_JOINT_SPEED_RAD_S[j].min(l.max_velocity_rad_s[j]));
    l
}

impl ControllerConfig {
    /// The configuration for `arm` (its joint limits), the plan's tool and a control rate.
    pub fn new(arm: &Puma560, tool: &Tool, rate_hz: f64) -> Result<ControllerConfig, AppError> {
        if !(250.0..=2000.0).contains(&rate_hz) {
            return Err(AppError::Config(format!(
                "rate {rate_hz} Hz is outside 250–2000 Hz"
            )));
        }
        let limits = gated_limits(arm);
        let mut gate = GateConfig {
            // One joint-limit type: the arm's, with the gate's margin.
            joints: JointLimits {
                margin_rad: GATE_JOINT_MARGIN_RAD,
                ..limits
            },
            ..GateConfig::default()
        };
        gate.burr_radius_m = tool.radius_m;
        let period = 1.0 / rate_hz;
        gate.timing.min_dt_s = 0.4 * period;
        gate.timing.max_dt_s = (10.0 * period).max(0.01);
        // Registration age is judged in wall time by the supervisor; 2 s at any rate.
        gate.freshness.registration_max_age_cycles = (2.0 * rate_hz) as u32;
        gate.freshness.wrench_max_age_cycles = ((0.02 * rate_hz) as u32).max(5);
        // Servo states arrive on the servo's own 1 kHz clock, through a serial adapter's
        // latency: a 5 ms gap is tolerated before the measurement counts as stale.
        gate.freshness.measurement_max_age_cycles = ((0.005 * rate_hz) as u32).max(3);
        // The measured burr is compared with the path released over the last 16 ms: the servo's
        // lag along the path (its velocity loop, ~5 ms) and the link's latency.
        gate.measured.tracking_window_cycles =
            ((0.016 * rate_hz).round() as u32).clamp(1, safety::MAX_TRACKING_WINDOW as u32);
        gate.stop.estop_category = StopCategory::Cat0;
        gate.validate().map_err(AppError::Safety)?;
        Ok(ControllerConfig {
            rate_hz,
            gate,
            // The servos catch up with a setpoint that stops accelerating by moving faster
            // than it for a moment (about 2 % at the jog's acceleration): the jog aims 4 %
            // under the 250 mm/s the gate holds the setpoints to, so the arm itself stays
            // under it too (`tka-sim jog`, docs/jog.md).
            jog: JogConfig {
                max_speed_m_s: 0.96 * safety::HAND_GUIDING_MAX_SPEED_M_S,
                ..JogConfig::default()
            },
            ik: IkOptions::default(),
            heartbeat_timeout_ns: 1_000_000_000,
            telemetry_every: 10,
            pause_ramp_s: 0.3,
            rejoin_speed_m_s: 0.005,
            rejoin_angular_speed_rad_s: 0.2,
            rejoin_min_s: 0.3,
            transfer_fraction: 0.25,
            safety_inputs: InputSource::Operator,
        })
    }

    /// The control period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::ReachOptions;
    use crate::plan::ToolKind;

    #[test]
    fn the_gate_config_is_valid_across_the_rate_range_and_looser_than_the_planner() {
        let arm = Puma560::corke();
        let tool = Tool {
            kind: ToolKind::BallBurr,
            radius_m: 0.003,
            length_m: 0.006,
            flange_from_tool: nalgebra::Isometry3::translation(0.0, 0.0, 0.15),
        };
        for rate in [250.0, 500.0, 1000.0, 2000.0] {
            let c = ControllerConfig::new(&arm, &tool, rate).unwrap();
            assert!(c.gate.validate().is_ok(), "{rate} Hz");
        }
        assert!(ControllerConfig::new(&arm, &tool, 249.0).is_err());
        let planner = ReachOptions::default();
        for j in 0..6 {
            assert!(
                GATE_JOINT_MARGIN_RAD[j] < planner.limit_margin_rad,
                "joint {}",
                j + 1
            );
            let l = gated_limits(&arm);
            assert!(l.max_velocity_rad_s[j] <= GATE_JOINT_SPEED_RAD_S[j]);
            assert!(l.max_velocity_rad_s[j] <= arm.limits().max_velocity_rad_s[j]);
        }
    }
}
