//! The safety gate in the loop of the serial tests: its own output through
//! `RobotBackend::command`. A stand-in kinematics (joints 0–2 are the burr position, 3–5 its
//! roll-pitch-yaw) lets force-guided jog turn a push into joint setpoints the gate releases.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use controller::hw::JointFeedback;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use safety::{
    Gate, GateConfig, GateInput, Jog, JogConfig, JogInput, JogMode, Joints, MotionContext, Outcome,
    RegistrationStatus, StopCategory, ToolKinematics, Wrench,
};

pub const HOME: Joints = [0.4, 0.0, 0.3, 0.0, 0.0, 0.0];

struct Cartesian;

impl ToolKinematics for Cartesian {
    fn robot_from_tool(&self, q: &Joints) -> Isometry3<f64> {
        let r = UnitQuaternion::from_euler_angles(q[3], q[4], q[5]);
        Isometry3::from_parts(Translation3::new(q[0], q[1], q[2]), r)
    }
}

fn ik(pose: &Isometry3<f64>) -> Joints {
    let (r, p, y) = pose.rotation.euler_angles();
    let t = pose.translation.vector;
    [t.x, t.y, t.z, r, p, y]
}

/// The loop's gate and jog, one cycle per call.
pub struct Loop {
    gate: Gate,
    jog: Jog,
    cycle: u64,
}

impl Loop {
    pub fn new() -> Self {
        // This loop sends no feed-forward (the servo lags its setpoint by q̇/kp) and sleeps
        // 1 ms a cycle on the wall clock of a shared machine. The test is about the link, not
        // the tracking: 30 mm, as the per-joint bound of these joints (metres) is.
        let mut cfg = GateConfig::default();
        cfg.measured.tracking_error_m = 0.03;
        let gate = Gate::new(cfg).unwrap();
        let jog = Jog::new(JogConfig::default(), &gate).unwrap();
        Self {
            gate,
            jog,
            cycle: 0,
        }
    }

    /// Gates one cycle: the surgeon pushes with `push_n` along x (enabling held).
    pub fn cycle(&mut self, fb: &JointFeedback, push_n: f64) -> safety::GateOutput {
        self.cycle += 1;
        let push = Wrench {
            force_n: Vector3::new(push_n, 0.0, 0.0),
            torque_nm: Vector3::zeros(),
        };
        let mut input = GateInput {
            cycle: self.cycle,
            now_ns: self.cycle * 1_000_000,
            dt_s: 0.001,
            context: MotionContext::Idle,
            q_request_rad: fb.q_rad,
            qd_request_rad_s: [0.0; 6],
            q_measured_rad: fb.q_rad,
            qd_measured_rad_s: fb.qd_rad_s,
            measured_age_cycles: 0,
            wrench_sensor: Wrench::zero(),
            wrench_age_cycles: 0,
            registration: RegistrationStatus::absent(),
            bone_volumes: [None; safety::MAX_BONES],
            bone_motion: [safety::BoneMotionStatus::not_fitted(); safety::MAX_BONES],
            overrun_streak: 0,
            enabling_held: false,
            estop_pressed: false,
            shutdown: false,
        };
        if self.cycle == 1 {
            // Start-up: the gate is latched with the drives off until a reset.
            let out = self.gate.check(&input, &Cartesian);
            assert_eq!(out.decision.outcome, Outcome::Stop(StopCategory::Cat0));
            self.gate.reset().unwrap();
            self.gate.tare(&Wrench::zero()).unwrap();
            return out;
        }
        let mode = JogMode::TranslationOnly;
        let step = self.jog.step(
            &self.gate,
            &JogInput {
                dt_s: 0.001,
                mode,
                wrench_sensor: push,
                wrench_age_cycles: 0,
                enabling_held: true,
            },
        );
        input.context = MotionContext::Jog(mode);
        input.q_request_rad = ik(&step.robot_from_tool_target);
        input.wrench_sensor = push;
        input.enabling_held = true;
        // The caller judges the decision: a starved machine may make the gate stop (tracking
        // error), which is the gate doing its job, not the link failing.
        self.gate.check(&input, &Cartesian)
    }
}
