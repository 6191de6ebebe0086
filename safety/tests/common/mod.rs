//! Test rig shared by the integration tests and the benchmark: two analytic kinematics of our
//! own (the crate cannot use the controller's Puma model) and a harness that plays the loop.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Isometry3, Matrix4, Translation3, UnitQuaternion, Vector2, Vector3};
use safety::{
    CutConstraint, Decision, Gate, GateConfig, GateInput, GateOutput, JOINTS, Joints,
    MotionContext, RegistrationStatus, ToolKinematics, Wrench,
};

/// A six-revolute serial arm shaped like a Puma 560 (waist, shoulder, elbow, wrist roll,
/// pitch, roll) with a 0.2 m burr: the tool z axis runs along the shaft to the burr.
#[derive(Debug, Clone, Copy)]
pub struct SerialArm;

impl ToolKinematics for SerialArm {
    fn robot_from_tool(&self, q: &Joints) -> Isometry3<f64> {
        let rz = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
        let ry = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::y_axis(), a);
        let rx = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a);
        let t = |x: f64, z: f64| {
            Isometry3::from_parts(Translation3::new(x, 0.0, z), UnitQuaternion::identity())
        };
        let r = |q: UnitQuaternion<f64>| Isometry3::from_parts(Translation3::identity(), q);
        r(rz(q[0]))
            * t(0.0, 0.66)
            * r(ry(q[1]))
            * t(0.43, 0.0)
            * r(ry(q[2]))
            * t(0.43, 0.0)
            * r(rx(q[3]) * ry(q[4]) * rx(q[5]))
            * t(0.2, 0.0)
            * r(ry(core::f64::consts::FRAC_PI_2))
    }
}

/// A Cartesian arm: joints 0–2 are the burr position (m), 3–5 roll/pitch/yaw (rad); the tool
/// points down (`Rx(π)`) at zero angles. Its inverse kinematics is exact, which makes it the
/// arm for closed-loop jog and geometry tests.
#[derive(Debug, Clone, Copy)]
pub struct Gantry;

fn tool_down() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI)
}

impl ToolKinematics for Gantry {
    fn robot_from_tool(&self, q: &Joints) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(q[0], q[1], q[2]),
            UnitQuaternion::from_euler_angles(q[3], q[4], q[5]) * tool_down(),
        )
    }
}

impl Gantry {
    /// Exact inverse kinematics.
    pub fn ik(&self, pose: &Isometry3<f64>) -> Joints {
        let (r, p, y) = (pose.rotation * tool_down().inverse()).euler_angles();
        let t = pose.translation.vector;
        [t.x, t.y, t.z, r, p, y]
    }
}

/// Home of the serial arm: elbow up, burr pointing down about (0.53, 0, 0.17) m.
pub const ARM_HOME: Joints = [0.0, -0.3, 1.6, 0.0, 0.27, 0.0];

/// Home of the gantry: burr 17 mm above the test cut's limit.
pub const GANTRY_HOME: Joints = [0.4, 0.0, 0.12, 0.0, 0.0, 0.0];

/// Gate configuration for the gantry: metres for the first three joints.
pub fn gantry_config() -> GateConfig {
    let mut c = GateConfig::default();
    c.joints.min_rad = [-1.0, -1.0, -1.0, -3.0, -3.0, -3.0];
    c.joints.max_rad = [1.0, 1.0, 1.0, 3.0, 3.0, 3.0];
    c.joints.margin_rad = [0.05, 0.05, 0.05, 0.2, 0.2, 0.2];
    c.joints.max_velocity_rad_s = [0.5, 0.5, 0.5, 1.5, 1.5, 1.5];
    c.joints.max_acceleration_rad_s2 = [4.0, 4.0, 4.0, 8.0, 8.0, 8.0];
    c.tracking_error_rad = [0.005, 0.005, 0.005, 0.02, 0.02, 0.02];
    c.workspace = safety::Aabb::new(Vector3::new(-0.8, -0.8, -0.8), Vector3::new(0.8, 0.8, 0.8));
    c
}

/// The test cut: plane z = 0.1 with material to remove above (+z), a 60 mm square around
/// (0.4, 0).
pub fn test_cut(registration_id: u64) -> CutConstraint {
    let h = 0.03;
    let pts = [
        Vector2::new(-h, -h),
        Vector2::new(h, -h),
        Vector2::new(h, h),
        Vector2::new(-h, h),
    ];
    CutConstraint::new(
        Vector3::new(0.4, 0.0, 0.1),
        Vector3::z(),
        Vector3::x(),
        &pts,
        registration_id,
    )
    .unwrap()
}

/// A registration that passes every check.
pub fn good_registration(id: u64) -> RegistrationStatus {
    let iso = Isometry3::from_parts(
        Translation3::new(0.3, -0.1, 0.05),
        UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
    );
    RegistrationStatus {
        present: true,
        age_cycles: 10,
        publisher_alive: true,
        id,
        bone: 0,
        robot_from_ct: iso.to_homogeneous(),
        rms_m: 0.0004,
        weakest_constraint: 0.2,
        predicted_tre_m: 0.0005,
    }
}

/// A homogeneous matrix that is not rigid (scaled 0.1 %).
pub fn scaled_matrix() -> Matrix4<f64> {
    let mut m = good_registration(1).robot_from_ct;
    m[(0, 0)] *= 1.001;
    m
}

/// The bias the rig's simulated sensor carries.
pub fn sensor_bias() -> Wrench {
    Wrench {
        force_n: Vector3::new(1.5, -2.0, 4.0),
        torque_nm: Vector3::new(0.05, -0.1, 0.02),
    }
}

/// What an ideal sensor with [`sensor_bias`] reads at `robot_from_tool` when the contact
/// wrench at the burr is `contact_robot` (robot-frame axes): the gate's model run backwards.
pub fn sensor_reading(
    gate: &Gate,
    robot_from_tool: &Isometry3<f64>,
    contact_robot: &Wrench,
) -> Wrench {
    let m = gate.wrench_model();
    let rs = m.robot_from_sensor(robot_from_tool);
    let f_s = rs.rotation.inverse_transform_vector(&contact_robot.force_n);
    let burr_s = m.load().tool_from_sensor.inverse().translation.vector;
    let t_s = rs
        .rotation
        .inverse_transform_vector(&contact_robot.torque_nm)
        + burr_s.cross(&f_s);
    let w = m.weight_sensor(robot_from_tool);
    let b = sensor_bias();
    Wrench {
        force_n: f_s + w.force_n + b.force_n,
        torque_nm: t_s + w.torque_nm + b.torque_nm,
    }
}

/// A contact force along `dir` of `n` newtons.
pub fn push(dir: Vector3<f64>, n: f64) -> Wrench {
    Wrench {
        force_n: dir.normalize() * n,
        torque_nm: Vector3::zeros(),
    }
}

/// Plays the control loop around a gate: a perfect servo (the measured joints are the
/// previous command), a sensor that reads a chosen contact wrench, a registration.
pub struct Rig<K> {
    pub gate: Gate,
    pub kin: K,
    pub cycle: u64,
    pub now_ns: u64,
    pub dt_s: f64,
    pub q_measured: Joints,
    pub registration: RegistrationStatus,
    pub contact_robot: Wrench,
    pub last: Option<Decision>,
}

impl<K: ToolKinematics> Rig<K> {
    /// A gate at `home`, through start-up, reset and tare: ready to move.
    pub fn ready(cfg: GateConfig, kin: K, home: Joints) -> Rig<K> {
        let mut rig = Rig::started(cfg, kin, home);
        rig.gate.reset().unwrap();
        rig.idle();
        let w = sensor_reading(&rig.gate, rig.gate.released_pose(), &Wrench::zero());
        rig.gate.tare(&w).unwrap();
        rig
    }

    /// A gate at `home` after one start-up cycle, still latched in `StartUp`.
    pub fn started(cfg: GateConfig, kin: K, home: Joints) -> Rig<K> {
        let mut rig = Rig::fresh(cfg, kin, home);
        rig.idle();
        rig
    }

    /// A gate that has seen no cycle yet.
    pub fn fresh(cfg: GateConfig, kin: K, home: Joints) -> Rig<K> {
        let gate = Gate::new(cfg).unwrap();
        Rig {
            gate,
            kin,
            cycle: 0,
            now_ns: 0,
            dt_s: 0.001,
            q_measured: home,
            registration: good_registration(1),
            contact_robot: Wrench::zero(),
            last: None,
        }
    }

    /// A good input for `context` requesting `q`: fresh data, enabling held, no e-stop.
    pub fn input<'a>(&self, context: MotionContext<'a>, q: Joints) -> GateInput<'a> {
        GateInput {
            cycle: self.cycle + 1,
            now_ns: self.now_ns + (self.dt_s * 1e9) as u64,
            dt_s: self.dt_s,
            context,
            q_request_rad: q,
            qd_request_rad_s: [0.0; JOINTS],
            q_measured_rad: self.q_measured,
            qd_measured_rad_s: *self.gate.released_qd(),
            measured_age_cycles: 0,
            wrench_sensor: sensor_reading(
                &self.gate,
                self.gate.released_pose(),
                &self.contact_robot,
            ),
            wrench_age_cycles: 0,
            registration: self.registration,
            bone_volumes: [None; safety::MAX_BONES],
            // A fitted monitor on a still bone: every test passes through the bone-motion check.
            bone_motion: [safety::BoneMotionStatus::still(); safety::MAX_BONES],
            overrun_streak: 0,
            enabling_held: true,
            estop_pressed: false,
            shutdown: false,
        }
    }

    /// Runs one cycle with `input` (its cycle and time become the rig's).
    pub fn step(&mut self, input: &GateInput<'_>) -> GateOutput {
        let out = self.gate.check(input, &self.kin);
        self.cycle = self.cycle.max(input.cycle);
        self.now_ns = self.now_ns.max(input.now_ns);
        if out.command.drive() != safety::DriveState::PowerOff {
            self.q_measured = *out.command.q_rad();
        }
        self.last = Some(out.decision);
        out
    }

    /// One cycle of `context` towards `q`, otherwise good input.
    pub fn go(&mut self, context: MotionContext<'_>, q: Joints) -> Decision {
        let i = self.input(context, q);
        self.step(&i).decision
    }

    /// One idle cycle.
    pub fn idle(&mut self) -> Decision {
        let q = *self.gate.released_q();
        self.go(MotionContext::Idle, q)
    }

    /// The released setpoint plus `dq`.
    pub fn offset(&self, dq: Joints) -> Joints {
        let mut q = *self.gate.released_q();
        for j in 0..JOINTS {
            q[j] += dq[j];
        }
        q
    }

    /// Requests `v` (joint units per second) from the released setpoint for `n` cycles in
    /// `context`; returns the last decision.
    pub fn cruise(&mut self, context: MotionContext<'_>, v: Joints, n: usize) -> Decision {
        let mut d = None;
        for _ in 0..n {
            let q = self.offset(v.map(|x| x * self.dt_s));
            d = Some(self.go(context, q));
        }
        d.unwrap_or_else(|| self.idle())
    }

    /// The burr centre of the last released setpoint.
    pub fn burr(&self) -> Vector3<f64> {
        self.gate.released_pose().translation.vector
    }
}

/// A ready gantry rig at [`GANTRY_HOME`].
pub fn gantry() -> Rig<Gantry> {
    Rig::ready(gantry_config(), Gantry, GANTRY_HOME)
}

/// A ready serial-arm rig at [`ARM_HOME`] with the default (Puma 560-class) limits.
pub fn arm() -> Rig<SerialArm> {
    Rig::ready(GateConfig::default(), SerialArm, ARM_HOME)
}

/// `[x, y, z, 0, 0, 0]` offset for the gantry.
pub fn xyz(x: f64, y: f64, z: f64) -> Joints {
    [x, y, z, 0.0, 0.0, 0.0]
}
