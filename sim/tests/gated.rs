//! The simulated arm and sensor in a loop with the real safety gate: gated commands reach the
//! servo model, start-up and the emergency stop drop the drives, and a scripted push of the
//! surgeon's hand moves the arm through force-guided jog (sensor → jog → gate → backend).
#![allow(clippy::unwrap_used)] // a test: a failed unwrap is a failed run

use controller::hw::{Clock, ForceSensor, RobotBackend, WrenchSample};
use controller::rt::StepClock;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use safety::{
    GateConfig, GateInput, JOINTS, Jog, JogConfig, JogInput, JogMode, Joints, MotionContext,
    RegistrationStatus, StopCategory, ToolKinematics, Wrench,
};
use sim::arm::{SimArm, SimArmParams};
use sim::cutting::{ForceParams, World};
use sim::ft::{FtParams, SimForceSensor};

/// Joints 0–2 are the burr position, 3–5 its roll, pitch, yaw.
#[derive(Debug, Clone, Copy)]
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

struct Rig {
    gate: safety::Gate,
    arm: SimArm<Cartesian>,
    ft: SimForceSensor,
    clock: StepClock,
    world: sim::cutting::SharedWorld,
    cycle: u64,
    last: Option<WrenchSample>,
}

impl Rig {
    fn new() -> Self {
        let cfg = GateConfig::default();
        let world = World::new(3e-3, ForceParams::default()).into_shared();
        let home = [0.4, 0.0, 0.3, 0.0, 0.0, 0.0];
        let arm = SimArm::new(SimArmParams::default(), home, Cartesian, world.clone());
        let ft = SimForceSensor::new(FtParams::default().with_tool_load(&cfg.tool), world.clone());
        Rig {
            gate: safety::Gate::new(cfg).unwrap(),
            arm,
            ft,
            clock: StepClock::new(0),
            world,
            cycle: 0,
            last: None,
        }
    }

    /// One 1 ms cycle: read, gate `q_request` in `context`, command, wait.
    fn cycle(
        &mut self,
        context: MotionContext<'_>,
        q_request: Joints,
        enabling: bool,
        estop: bool,
    ) -> safety::Decision {
        self.cycle += 1;
        let now = self.clock.now_ns();
        let fb = self.arm.read(now).unwrap();
        if let Some(s) = self.ft.read(now).unwrap() {
            self.last = Some(s);
        }
        let sample = self.last.unwrap_or_default();
        // The step's velocity as feed-forward, as the controller sends it: without it the
        // servos lag their setpoint by q̇/kp, which the gate sees as tracking error.
        let q_prev = *self.gate.released_q();
        let qd_request: Joints = if context.is_motion() {
            core::array::from_fn(|j| (q_request[j] - q_prev[j]) / 0.001)
        } else {
            [0.0; JOINTS]
        };
        let input = GateInput {
            cycle: self.cycle,
            now_ns: now,
            dt_s: 0.001,
            context,
            q_request_rad: q_request,
            qd_request_rad_s: qd_request,
            q_measured_rad: fb.q_rad,
            qd_measured_rad_s: fb.qd_rad_s,
            measured_age_cycles: 0,
            wrench_sensor: sample.sensor,
            wrench_age_cycles: ((now - sample.stamp_ns) / 1_000_000) as u32,
            registration: RegistrationStatus::absent(),
            bone_volumes: [None; safety::MAX_BONES],
            bone_motion: [safety::BoneMotionStatus::not_fitted(); safety::MAX_BONES],
            overrun_streak: 0,
            enabling_held: enabling,
            estop_pressed: estop,
            shutdown: false,
        };
        let out = self.gate.check(&input, &Cartesian);
        self.arm.command(now, out.command).unwrap();
        self.clock.wait_until(now + 1_000_000);
        out.decision
    }

    fn tool_x(&self) -> f64 {
        self.arm.robot_from_tool().translation.x
    }
}

#[test]
fn hand_guided_jog_through_the_gate_moves_the_simulated_arm() {
    let mut rig = Rig::new();
    let home = [0.4, 0.0, 0.3, 0.0, 0.0, 0.0];
    // Start-up: the gate latches with the drives off; the servos keep their brakes on.
    let d = rig.cycle(MotionContext::Idle, home, false, false);
    assert_eq!(d.outcome, safety::Outcome::Stop(StopCategory::Cat0));
    assert!(
        rig.arm
            .read(rig.clock.now_ns())
            .unwrap()
            .status
            .brakes_engaged
    );
    rig.gate.reset().unwrap();
    rig.ft.tare().unwrap();
    rig.cycle(MotionContext::Idle, home, false, false);
    rig.gate.tare(&rig.last.unwrap().sensor).unwrap();
    let mut jog = Jog::new(JogConfig::default(), &rig.gate).unwrap();

    // The surgeon pushes 10 N along robot x for 0.5 s.
    rig.world.borrow_mut().set_hand_wrench(Wrench {
        force_n: Vector3::new(10.0, 0.0, 0.0),
        torque_nm: Vector3::zeros(),
    });
    let x0 = rig.tool_x();
    let mode = JogMode::TranslationOnly;
    let mut peak_speed: f64 = 0.0;
    for _ in 0..500 {
        let wrench = rig.last.unwrap().sensor;
        let step = jog.step(
            &rig.gate,
            &JogInput {
                dt_s: 0.001,
                mode,
                wrench_sensor: wrench,
                wrench_age_cycles: 0,
                enabling_held: true,
            },
        );
        let d = rig.cycle(
            MotionContext::Jog(mode),
            ik(&step.robot_from_tool_target),
            true,
            false,
        );
        assert!(!matches!(d.outcome, safety::Outcome::Stop(_)), "{d:?}");
        peak_speed = peak_speed.max(rig.world.borrow().tool_velocity_robot_m_s().norm());
    }
    let moved = rig.tool_x() - x0;
    assert!(moved > 5e-3, "the arm follows the push: {moved} m");
    let sideways = rig.arm.robot_from_tool().translation.y - home[1];
    assert!(
        sideways.abs() < 0.01 * moved,
        "along the push only: {sideways} m sideways"
    );
    eprintln!(
        "jog: moved {:.1} mm, peak {:.0} mm/s",
        moved * 1e3,
        peak_speed * 1e3
    );
    assert!(
        peak_speed <= safety::HAND_GUIDING_MAX_SPEED_M_S * 1.05,
        "{peak_speed} m/s"
    );
    assert!(rig.arm.read(rig.clock.now_ns()).unwrap().status.powered);

    // Let go: the arm comes to rest.
    rig.world.borrow_mut().set_hand_wrench(Wrench::zero());
    for _ in 0..1000 {
        let wrench = rig.last.unwrap().sensor;
        let step = jog.step(
            &rig.gate,
            &JogInput {
                dt_s: 0.001,
                mode,
                wrench_sensor: wrench,
                wrench_age_cycles: 0,
                enabling_held: true,
            },
        );
        rig.cycle(
            MotionContext::Jog(mode),
            ik(&step.robot_from_tool_target),
            true,
            false,
        );
    }
    assert!(rig.world.borrow().tool_velocity_robot_m_s().norm() < 1e-3);

    // Emergency stop: category 0, drives off, brakes on, the arm stops within the brakes' time.
    let q = ik(&rig.arm.robot_from_tool());
    let d = rig.cycle(MotionContext::Idle, q, false, true);
    assert_eq!(d.outcome, safety::Outcome::Stop(StopCategory::Cat0));
    for _ in 0..200 {
        rig.cycle(MotionContext::Idle, q, false, true);
    }
    let fb = rig.arm.read(rig.clock.now_ns()).unwrap();
    assert!(fb.status.brakes_engaged && !fb.status.powered);
    assert_eq!(rig.arm.servo().truth().qd_rad_s, [0.0; JOINTS]);
}
