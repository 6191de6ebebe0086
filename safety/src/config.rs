//! The gate's configuration, validated once at start-up by [`crate::Gate::new`].
//!
//! Every limit is in SI units with the unit in the name. [`GateConfig::default`] holds the
//! values for a Puma 560-class arm milling bone with a 6 mm burr; a deployment overrides them
//! from its own configuration file and the gate re-validates.

use heapless::Vec;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::error::SafetyError;
use crate::geometry::{Aabb, KeepOut};
use crate::reason::StopCategory;
use crate::types::{JOINTS, Joints};
use crate::wrench::ToolLoad;

/// Largest number of keep-out zones.
pub const MAX_KEEP_OUT: usize = 8;

/// The hand-guiding speed limit of ISO 10218-1 (reduced speed), m/s.
pub const HAND_GUIDING_MAX_SPEED_M_S: f64 = 0.25;

/// Joint limits of the arm: the one joint-limit type of the workspace. The kinematics
/// (`kinematics::puma560_limits`, `margin_rad` zero) and the planner use the ranges, speeds and
/// accelerations; the gate adds its `margin_rad`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Hard lower limits, rad.
    pub min_rad: Joints,
    /// Hard upper limits, rad.
    pub max_rad: Joints,
    /// Margin inside the hard limits that released setpoints keep, rad. Must cover the
    /// stopping distance from full speed, so that a stop begun at the margin ends inside the
    /// hard limits. Zero in the arm's own limits; the gate sets its own.
    pub margin_rad: Joints,
    /// Joint speed limits, rad/s.
    pub max_velocity_rad_s: Joints,
    /// Joint acceleration limits, rad/s² (also the deceleration of the gate's stop ramps).
    pub max_acceleration_rad_s2: Joints,
}

impl JointLimits {
    /// True when every joint lies inside `[min + margin, max − margin]` (`margin` given, not
    /// [`JointLimits::margin_rad`]: the planner and the IK choose their own).
    pub fn contains(&self, q_rad: &Joints, margin_rad: f64) -> bool {
        q_rad
            .iter()
            .enumerate()
            .all(|(j, &q)| q >= self.min_rad[j] + margin_rad && q <= self.max_rad[j] - margin_rad)
    }
}

/// Speed limits of the burr centre and of the wrist (the sensor origin), per context, m/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TcpSpeedLimits {
    /// Automatic cutting.
    pub cutting_m_s: f64,
    /// Automatic rapid (non-cutting) moves.
    pub rapid_m_s: f64,
    /// Force-guided jog; at most 0.25 m/s (ISO 10218-1 reduced speed).
    pub jog_m_s: f64,
}

/// Force and torque limits on the contact wrench at the burr, per context.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceLimits {
    /// Cutting: above this force the feed slows down linearly, N.
    pub cutting_slowdown_n: f64,
    /// Cutting: the feed factor reached at `cutting_stop_n` (0 < f ≤ 1).
    pub cutting_min_scale: f64,
    /// Cutting: protective stop above this force, N.
    pub cutting_stop_n: f64,
    /// Cutting: protective stop above this torque about the burr centre, N·m.
    pub cutting_torque_nm: f64,
    /// Rapid moves: collision threshold, N.
    pub rapid_force_n: f64,
    /// Rapid moves: collision threshold, N·m.
    pub rapid_torque_nm: f64,
    /// Jog: force spike threshold, N.
    pub jog_force_n: f64,
    /// Jog: torque spike threshold, N·m.
    pub jog_torque_nm: f64,
}

/// How old data may be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Freshness {
    /// Force/torque sample age beyond which motion stops, cycles.
    pub wrench_max_age_cycles: u32,
    /// Joint measurement age beyond which the gate stops, cycles.
    pub measurement_max_age_cycles: u32,
    /// Registration age (since its last message or heartbeat) beyond which motion stops, cycles.
    pub registration_max_age_cycles: u32,
    /// Overruns in a row that stop the arm.
    pub max_overrun_streak: u32,
}

/// What a registration must satisfy to be used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationLimits {
    /// Largest RMS residual, m.
    pub max_rms_m: f64,
    /// Smallest weakest-constraint figure (0..1).
    pub min_weakest_constraint: f64,
    /// Largest predicted target registration error, m.
    pub max_predicted_tre_m: f64,
    /// Tolerance on `RᵀR = I`, `det R = 1` and the last row `0 0 0 1`.
    pub rigidity_tolerance: f64,
}

/// Accepted cycle periods.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Smallest accepted `dt_s`, s.
    pub min_dt_s: f64,
    /// Largest accepted `dt_s`, s (covers a missed cycle).
    pub max_dt_s: f64,
}

/// Stop behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopConfig {
    /// Category of the emergency stop: `Cat0` or `Cat1` (IEC 60204-1 allows no other).
    pub estop_category: StopCategory,
    /// Bound on the duration of a controlled stop (categories 1 and 2), s. Validated against
    /// the worst case `max_j(v_max/a_max) + max_dt`.
    pub max_controlled_stop_s: f64,
}

/// Longest tracking window the gate keeps, cycles.
pub const MAX_TRACKING_WINDOW: usize = 32;

/// What the *measured* arm must satisfy: the gate's second channel, which checks where the
/// arm is (the forward kinematics of the measured joints) and not only what it was told.
/// docs/safety.md §4 derives the defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredLimits {
    /// Largest distance of the measured burr centre from the burr path the gate released over
    /// the last `tracking_window_cycles` cycles, m.
    pub tracking_error_m: f64,
    /// How many of the last released setpoints the measured burr is compared with (the
    /// servo's latency and lag along the path), cycles, 1..=[`MAX_TRACKING_WINDOW`].
    pub tracking_window_cycles: u32,
    /// How far the measured burr may go beyond the cut plane, the prism, the workspace box, a
    /// keep-out zone or a bone volume, m; at least the cut tolerance.
    pub position_tolerance_m: f64,
    /// A measured joint speed above `velocity_factor` × its limit plus
    /// `velocity_margin_rad_s` is a runaway (≥ 1).
    pub velocity_factor: f64,
    /// Allowance for the noise of the measured velocity, rad/s.
    pub velocity_margin_rad_s: f64,
}

/// The bone-motion monitor's limits (docs/bone-motion.md derives them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneMotionLimits {
    /// Largest displacement of the bone since its registration, at the burr (the last released
    /// and the measured burr centre) and at the bone's reference, m. Default 0.3 mm.
    pub max_displacement_m: f64,
    /// Age of the monitor's reading beyond which motion stops, cycles (default 25: 25 ms at
    /// 1 kHz, two periods of a 100 Hz monitor and its 5 ms latency).
    pub max_age_cycles: u32,
    /// Motion that needs a registration stops when no monitor watches the bone. Off by
    /// default (a rig without a monitor); a deployment with one sets it.
    pub required: bool,
}

/// Everything the gate checks against. See the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct GateConfig {
    /// Joint position, velocity and acceleration limits.
    pub joints: JointLimits,
    /// Largest deviation of the measured joints from the released command, per joint, rad (a
    /// coarse backstop of [`MeasuredLimits::tracking_error_m`], and what detects a wrist
    /// joint that turns the tool about its own axis).
    pub tracking_error_rad: Joints,
    /// Limits on the measured arm.
    pub measured: MeasuredLimits,
    /// A requested step faster than this multiple of the velocity limit is a discontinuity
    /// (stop), not an overspeed to slow down.
    pub setpoint_jump_factor: f64,
    /// Burr-centre and wrist speed limits.
    pub tcp_speed: TcpSpeedLimits,
    /// Box the burr centre must stay in, robot frame.
    pub workspace: Aabb,
    /// Regions the burr must not enter, robot frame.
    pub keep_out: Vec<KeepOut, MAX_KEEP_OUT>,
    /// Burr radius, m.
    pub burr_radius_m: f64,
    /// Allowed penetration beyond the resection plane and the boundary prism, m.
    pub cut_tolerance_m: f64,
    /// Force and torque limits.
    pub force: ForceLimits,
    /// The tool on the force sensor.
    pub tool: ToolLoad,
    /// Data age limits.
    pub freshness: Freshness,
    /// Registration quality limits.
    pub registration: RegistrationLimits,
    /// Accepted cycle periods.
    pub timing: Timing,
    /// Stop behaviour.
    pub stop: StopConfig,
    /// The bone-motion monitor's limits.
    pub bone_motion: BoneMotionLimits,
}

fn deg(v: [f64; JOINTS]) -> Joints {
    v.map(f64::to_radians)
}

impl Default for GateConfig {
    /// Puma 560-class arm (joint ranges of the Unimate Puma 560), speeds reduced for surgery,
    /// 6 mm burr, a 1.2 kg tool 0.15 m behind the sensor, 1 kHz loop.
    fn default() -> Self {
        GateConfig {
            joints: JointLimits {
                min_rad: deg([-160.0, -225.0, -45.0, -110.0, -100.0, -266.0]),
                max_rad: deg([160.0, 45.0, 225.0, 170.0, 100.0, 266.0]),
                margin_rad: deg([6.0, 6.0, 6.0, 10.0, 10.0, 10.0]),
                max_velocity_rad_s: [0.8, 0.8, 0.8, 1.5, 1.5, 1.5],
                max_acceleration_rad_s2: [4.0, 4.0, 4.0, 8.0, 8.0, 8.0],
            },
            tracking_error_rad: [0.03; JOINTS],
            measured: MeasuredLimits {
                tracking_error_m: 0.0005,
                tracking_window_cycles: 16,
                position_tolerance_m: 0.0001,
                velocity_factor: 1.25,
                velocity_margin_rad_s: 0.1,
            },
            setpoint_jump_factor: 4.0,
            tcp_speed: TcpSpeedLimits {
                cutting_m_s: 0.03,
                rapid_m_s: 0.15,
                jog_m_s: HAND_GUIDING_MAX_SPEED_M_S,
            },
            workspace: Aabb::new(Vector3::new(-0.9, -0.9, -0.6), Vector3::new(0.9, 0.9, 1.2)),
            keep_out: Vec::new(),
            burr_radius_m: 0.003,
            cut_tolerance_m: 0.0001,
            force: ForceLimits {
                cutting_slowdown_n: 20.0,
                cutting_min_scale: 0.2,
                cutting_stop_n: 40.0,
                cutting_torque_nm: 3.0,
                rapid_force_n: 15.0,
                rapid_torque_nm: 2.0,
                jog_force_n: 80.0,
                jog_torque_nm: 8.0,
            },
            tool: ToolLoad {
                mass_kg: 1.2,
                com_sensor_m: Vector3::new(0.0, 0.0, 0.07),
                tool_from_sensor: Isometry3::from_parts(
                    Translation3::new(0.0, 0.0, -0.15),
                    UnitQuaternion::identity(),
                ),
                gravity_robot_m_s2: Vector3::new(0.0, 0.0, -9.81),
                max_bias_force_n: 60.0,
                max_bias_torque_nm: 6.0,
                // Above the controller's own line for keeping the bias on entering jog
                // (`JOG_LOADED_N`, 10 N), below the cutting and jog stops (40 N, 80 N).
                max_retare_load_n: 15.0,
            },
            freshness: Freshness {
                wrench_max_age_cycles: 20,
                measurement_max_age_cycles: 3,
                registration_max_age_cycles: 2000,
                max_overrun_streak: 10,
            },
            registration: RegistrationLimits {
                max_rms_m: 0.001,
                min_weakest_constraint: 0.01,
                max_predicted_tre_m: 0.001,
                rigidity_tolerance: 1e-6,
            },
            timing: Timing {
                min_dt_s: 0.0004,
                max_dt_s: 0.010,
            },
            stop: StopConfig {
                estop_category: StopCategory::Cat0,
                max_controlled_stop_s: 0.5,
            },
            bone_motion: BoneMotionLimits {
                max_displacement_m: 0.0003,
                max_age_cycles: 25,
                required: false,
            },
        }
    }
}

/// `Err(InvalidConfig)` unless `ok`.
fn need(ok: bool, field: &'static str, problem: &'static str) -> Result<(), SafetyError> {
    if ok {
        Ok(())
    } else {
        Err(SafetyError::InvalidConfig { field, problem })
    }
}

fn positive(v: f64, field: &'static str) -> Result<(), SafetyError> {
    need(v.is_finite() && v > 0.0, field, "must be finite and > 0")
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl GateConfig {
    /// Checks every value; the first problem found names its field.
    pub fn validate(&self) -> Result<(), SafetyError> {
        self.validate_joints()?;
        positive(self.setpoint_jump_factor, "setpoint_jump_factor")?;
        need(
            self.setpoint_jump_factor >= 1.0,
            "setpoint_jump_factor",
            "must be >= 1",
        )?;
        let t = &self.tcp_speed;
        positive(t.cutting_m_s, "tcp_speed.cutting_m_s")?;
        positive(t.rapid_m_s, "tcp_speed.rapid_m_s")?;
        positive(t.jog_m_s, "tcp_speed.jog_m_s")?;
        need(
            t.jog_m_s <= HAND_GUIDING_MAX_SPEED_M_S,
            "tcp_speed.jog_m_s",
            "exceeds the 0.25 m/s hand-guiding speed of ISO 10218-1",
        )?;
        need(
            self.workspace.is_valid(),
            "workspace",
            "needs finite corners, min < max",
        )?;
        need(
            self.keep_out.iter().all(KeepOut::is_valid),
            "keep_out",
            "a zone is not finite or is degenerate",
        )?;
        positive(self.burr_radius_m, "burr_radius_m")?;
        need(
            self.cut_tolerance_m.is_finite()
                && self.cut_tolerance_m >= 0.0
                && self.cut_tolerance_m < self.burr_radius_m,
            "cut_tolerance_m",
            "must be >= 0 and below the burr radius",
        )?;
        self.validate_measured()?;
        self.validate_force()?;
        self.validate_tool()?;
        let fr = &self.freshness;
        need(
            fr.wrench_max_age_cycles >= 1,
            "freshness.wrench_max_age_cycles",
            "must be >= 1",
        )?;
        need(
            fr.registration_max_age_cycles >= 1,
            "freshness.registration_max_age_cycles",
            "must be >= 1",
        )?;
        need(
            fr.max_overrun_streak >= 1,
            "freshness.max_overrun_streak",
            "must be >= 1",
        )?;
        let r = &self.registration;
        positive(r.max_rms_m, "registration.max_rms_m")?;
        positive(r.max_predicted_tre_m, "registration.max_predicted_tre_m")?;
        need(
            (0.0..=1.0).contains(&r.min_weakest_constraint),
            "registration.min_weakest_constraint",
            "must be in 0..=1",
        )?;
        positive(r.rigidity_tolerance, "registration.rigidity_tolerance")?;
        need(
            r.rigidity_tolerance < 0.01,
            "registration.rigidity_tolerance",
            "must be < 0.01",
        )?;
        positive(self.timing.min_dt_s, "timing.min_dt_s")?;
        positive(self.timing.max_dt_s, "timing.max_dt_s")?;
        need(
            self.timing.min_dt_s <= self.timing.max_dt_s && self.timing.max_dt_s <= 0.1,
            "timing.max_dt_s",
            "must be >= min_dt_s and <= 0.1",
        )?;
        need(
            self.stop.estop_category != StopCategory::Cat2,
            "stop.estop_category",
            "an emergency stop is category 0 or 1 (IEC 60204-1, ISO 10218-1)",
        )?;
        positive(
            self.stop.max_controlled_stop_s,
            "stop.max_controlled_stop_s",
        )?;
        need(
            self.stop.max_controlled_stop_s >= self.worst_stop_time_s(),
            "stop.max_controlled_stop_s",
            "is shorter than a stop from the velocity limits takes",
        )?;
        let b = &self.bone_motion;
        positive(b.max_displacement_m, "bone_motion.max_displacement_m")?;
        need(
            b.max_displacement_m <= 0.005,
            "bone_motion.max_displacement_m",
            "must be <= 5 mm",
        )?;
        need(
            b.max_age_cycles >= 1,
            "bone_motion.max_age_cycles",
            "must be >= 1",
        )?;
        Ok(())
    }

    /// The longest a controlled stop from the velocity limits takes, s.
    pub fn worst_stop_time_s(&self) -> f64 {
        let j = &self.joints;
        (0..JOINTS)
            .map(|i| j.max_velocity_rad_s[i] / j.max_acceleration_rad_s2[i])
            .fold(0.0, f64::max)
            + self.timing.max_dt_s
    }

    fn validate_joints(&self) -> Result<(), SafetyError> {
        let j = &self.joints;
        for i in 0..JOINTS {
            need(
                j.min_rad[i].is_finite() && j.max_rad[i].is_finite() && j.min_rad[i] < j.max_rad[i],
                "joints.min_rad",
                "must be finite and below joints.max_rad",
            )?;
            positive(j.max_velocity_rad_s[i], "joints.max_velocity_rad_s")?;
            positive(
                j.max_acceleration_rad_s2[i],
                "joints.max_acceleration_rad_s2",
            )?;
            positive(self.tracking_error_rad[i], "tracking_error_rad")?;
            let m = j.margin_rad[i];
            need(
                m.is_finite() && m >= 0.0,
                "joints.margin_rad",
                "must be finite and >= 0",
            )?;
            need(
                j.min_rad[i] + m < j.max_rad[i] - m,
                "joints.margin_rad",
                "leaves no range between the margins",
            )?;
            let v = j.max_velocity_rad_s[i];
            let stopping = v * v / (2.0 * j.max_acceleration_rad_s2[i]) + v * self.timing.max_dt_s;
            need(
                m >= stopping,
                "joints.margin_rad",
                "is smaller than the stopping distance from the velocity limit",
            )?;
        }
        Ok(())
    }

    fn validate_measured(&self) -> Result<(), SafetyError> {
        let m = &self.measured;
        positive(m.tracking_error_m, "measured.tracking_error_m")?;
        need(
            m.tracking_window_cycles >= 1
                && m.tracking_window_cycles as usize <= MAX_TRACKING_WINDOW,
            "measured.tracking_window_cycles",
            "must be in 1..=32",
        )?;
        need(
            m.position_tolerance_m.is_finite()
                && m.position_tolerance_m >= self.cut_tolerance_m
                && m.position_tolerance_m < self.burr_radius_m,
            "measured.position_tolerance_m",
            "must be at least cut_tolerance_m and below the burr radius",
        )?;
        need(
            m.velocity_factor.is_finite() && m.velocity_factor >= 1.0,
            "measured.velocity_factor",
            "must be finite and >= 1",
        )?;
        need(
            m.velocity_margin_rad_s.is_finite() && m.velocity_margin_rad_s >= 0.0,
            "measured.velocity_margin_rad_s",
            "must be finite and >= 0",
        )
    }

    fn validate_force(&self) -> Result<(), SafetyError> {
        let f = &self.force;
        positive(f.cutting_slowdown_n, "force.cutting_slowdown_n")?;
        positive(f.cutting_stop_n, "force.cutting_stop_n")?;
        need(
            f.cutting_slowdown_n <= f.cutting_stop_n,
            "force.cutting_slowdown_n",
            "must not exceed force.cutting_stop_n",
        )?;
        need(
            f.cutting_min_scale > 0.0 && f.cutting_min_scale <= 1.0,
            "force.cutting_min_scale",
            "must be in (0, 1]",
        )?;
        positive(f.cutting_torque_nm, "force.cutting_torque_nm")?;
        positive(f.rapid_force_n, "force.rapid_force_n")?;
        positive(f.rapid_torque_nm, "force.rapid_torque_nm")?;
        positive(f.jog_force_n, "force.jog_force_n")?;
        positive(f.jog_torque_nm, "force.jog_torque_nm")
    }

    fn validate_tool(&self) -> Result<(), SafetyError> {
        let t = &self.tool;
        need(
            t.mass_kg.is_finite() && t.mass_kg >= 0.0,
            "tool.mass_kg",
            "must be finite and >= 0",
        )?;
        need(
            finite3(&t.com_sensor_m),
            "tool.com_sensor_m",
            "must be finite",
        )?;
        need(
            finite3(&t.gravity_robot_m_s2),
            "tool.gravity_robot_m_s2",
            "must be finite",
        )?;
        let q = t.tool_from_sensor.rotation.quaternion();
        need(
            finite3(&t.tool_from_sensor.translation.vector)
                && q.coords.iter().all(|v| v.is_finite())
                && (q.norm() - 1.0).abs() < 1e-9,
            "tool.tool_from_sensor",
            "must be finite with a unit rotation",
        )?;
        positive(t.max_bias_force_n, "tool.max_bias_force_n")?;
        positive(t.max_bias_torque_nm, "tool.max_bias_torque_nm")?;
        positive(t.max_retare_load_n, "tool.max_retare_load_n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid() {
        GateConfig::default().validate().unwrap();
    }

    fn field_of(c: &GateConfig) -> &'static str {
        match c.validate() {
            Err(SafetyError::InvalidConfig { field, .. }) => field,
            other => panic!("expected InvalidConfig, got {other:?}"),
        }
    }

    #[test]
    fn each_bad_value_names_its_field() {
        type Spoiler = fn(&mut GateConfig);
        let cases: [(&str, Spoiler); 23] = [
            ("measured.tracking_error_m", |c| {
                c.measured.tracking_error_m = 0.0
            }),
            ("measured.tracking_window_cycles", |c| {
                c.measured.tracking_window_cycles = 33
            }),
            ("measured.position_tolerance_m", |c| {
                c.measured.position_tolerance_m = 0.00005
            }),
            ("measured.velocity_factor", |c| {
                c.measured.velocity_factor = 0.9
            }),
            ("joints.min_rad", |c| {
                c.joints.min_rad[2] = c.joints.max_rad[2]
            }),
            ("joints.max_velocity_rad_s", |c| {
                c.joints.max_velocity_rad_s[0] = 0.0
            }),
            ("joints.max_acceleration_rad_s2", |c| {
                c.joints.max_acceleration_rad_s2[5] = f64::NAN
            }),
            ("joints.margin_rad", |c| c.joints.margin_rad[0] = 0.01),
            ("tracking_error_rad", |c| c.tracking_error_rad[1] = -1.0),
            ("setpoint_jump_factor", |c| c.setpoint_jump_factor = 0.5),
            ("tcp_speed.jog_m_s", |c| c.tcp_speed.jog_m_s = 0.3),
            ("workspace", |c| c.workspace.max_m.x = c.workspace.min_m.x),
            ("cut_tolerance_m", |c| c.cut_tolerance_m = 0.004),
            ("force.cutting_slowdown_n", |c| {
                c.force.cutting_slowdown_n = 50.0
            }),
            ("tool.mass_kg", |c| c.tool.mass_kg = f64::INFINITY),
            ("freshness.wrench_max_age_cycles", |c| {
                c.freshness.wrench_max_age_cycles = 0
            }),
            ("registration.min_weakest_constraint", |c| {
                c.registration.min_weakest_constraint = 2.0
            }),
            ("timing.max_dt_s", |c| c.timing.max_dt_s = 0.0001),
            ("stop.estop_category", |c| {
                c.stop.estop_category = StopCategory::Cat2
            }),
            ("stop.max_controlled_stop_s", |c| {
                c.stop.max_controlled_stop_s = 0.1
            }),
            ("bone_motion.max_displacement_m", |c| {
                c.bone_motion.max_displacement_m = 0.0
            }),
            ("bone_motion.max_displacement_m", |c| {
                c.bone_motion.max_displacement_m = 0.01
            }),
            ("bone_motion.max_age_cycles", |c| {
                c.bone_motion.max_age_cycles = 0
            }),
        ];
        for (field, spoil) in cases {
            let mut c = GateConfig::default();
            spoil(&mut c);
            assert_eq!(field_of(&c), field);
        }
        let mut c = GateConfig::default();
        c.keep_out
            .push(KeepOut::Sphere {
                centre_m: Vector3::zeros(),
                radius_m: 0.0,
            })
            .unwrap();
        assert_eq!(field_of(&c), "keep_out");
    }
}
