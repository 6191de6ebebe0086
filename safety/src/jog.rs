//! Force-guided jog: the surgeon pushes the tool, an admittance law turns the contact wrench
//! into a tool twist.
//!
//! Per axis, `M ẍ + D ẋ = F` with no spring (K = 0, as ros2_controllers' admittance controller
//! with zero stiffness), discretised implicitly so it is stable for any step:
//! `v⁺ = (M v + dt F) / (M + D dt)`, starting from the twist the gate actually released (so the
//! virtual mass feels every limit the gate applied). `F` is the contact wrench at the burr
//! (bias and tool weight removed by the gate's [`crate::WrenchModel`]) through a continuous
//! deadband. Then, in order:
//! - the constraint mode: free (translation and rotation about the burr), translation only,
//!   or in-plane (translation confined to the removable side of the resection plane and the
//!   prism over its boundary);
//! - walls — the workspace box, keep-out zones and, in-plane, the plane and the prism sides:
//!   the speed *towards* a wall at clearance `c` is at most
//!   `min(v_max, √(2 a_wall c), 2 a_wall c / |v|, v_max · smoothstep(c / band))`, so the burr
//!   slows smoothly and stops on the wall instead of hitting it; beyond a wall it is pulled
//!   back. The `2 a_wall c / |v|` term is for the gate's braking check: a stop brakes every
//!   joint together, so towards the wall the burr keeps coming for as long as its whole speed
//!   `|v|` (mostly along the wall, in a diagonal push) takes to stop;
//! - the speed limit (0.25 m/s at the burr and at the wrist, ISO 10218-1 hand guiding) and an
//!   acceleration limit relative to the released twist.
//!
//! The output is a twist and the target pose one step ahead of the gate's last released pose;
//! the loop turns the pose into a joint setpoint (IK) and passes it through the gate in the
//! same `Jog` context. Any doubt — gate stopped, enabling released, stale or non-finite force,
//! a spike — halts the jog (zero twist) and the gate stops the arm for the same reason.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::config::{GateConfig, HAND_GUIDING_MAX_SPEED_M_S};
use crate::error::SafetyError;
use crate::gate::Gate;
use crate::geometry::Wall;
use crate::input::JogMode;
use crate::reason::Reason;
use crate::types::{Twist, Wrench};

/// Admittance parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JogConfig {
    /// Virtual mass, kg.
    pub mass_kg: f64,
    /// Virtual linear damping, N·s/m (steady speed = force / damping).
    pub damping_n_s_m: f64,
    /// Virtual rotational inertia, kg·m².
    pub inertia_kg_m2: f64,
    /// Virtual rotational damping, N·m·s/rad.
    pub angular_damping_nm_s_rad: f64,
    /// Force deadband, N (forces below it move nothing; above it, only the excess counts).
    pub force_deadband_n: f64,
    /// Torque deadband, N·m.
    pub torque_deadband_nm: f64,
    /// Speed limit of the burr centre and the wrist, m/s (≤ 0.25 and ≤ the gate's jog limit).
    pub max_speed_m_s: f64,
    /// Angular speed limit, rad/s.
    pub max_angular_speed_rad_s: f64,
    /// Linear acceleration limit, m/s².
    pub max_acceleration_m_s2: f64,
    /// Angular acceleration limit, rad/s².
    pub max_angular_acceleration_rad_s2: f64,
    /// Width of the stiffening band inside a wall, m.
    pub stiffening_band_m: f64,
    /// Deceleration the approach to a wall is shaped for, m/s² (≤ the acceleration limit).
    pub wall_deceleration_m_s2: f64,
    /// Pull-back speed per metre of penetration beyond a wall, 1/s.
    pub restore_gain_1_s: f64,
    /// Largest pull-back speed, m/s.
    pub max_restore_speed_m_s: f64,
}

impl Default for JogConfig {
    /// 10 N moves the burr at about 0.17 m/s; 2 N deadband; 5 mm stiffening band.
    fn default() -> Self {
        JogConfig {
            mass_kg: 2.0,
            damping_n_s_m: 60.0,
            inertia_kg_m2: 0.02,
            angular_damping_nm_s_rad: 0.6,
            force_deadband_n: 2.0,
            torque_deadband_nm: 0.1,
            max_speed_m_s: HAND_GUIDING_MAX_SPEED_M_S,
            max_angular_speed_rad_s: 0.8,
            max_acceleration_m_s2: 1.5,
            max_angular_acceleration_rad_s2: 6.0,
            stiffening_band_m: 0.005,
            wall_deceleration_m_s2: 0.75,
            restore_gain_1_s: 5.0,
            max_restore_speed_m_s: 0.01,
        }
    }
}

impl JogConfig {
    /// Checks every value against itself and the gate's configuration.
    pub fn validate(&self, gate: &GateConfig) -> Result<(), SafetyError> {
        let pos = |v: f64, field: &'static str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SafetyError::InvalidConfig {
                    field,
                    problem: "must be finite and > 0",
                })
            }
        };
        pos(self.mass_kg, "jog.mass_kg")?;
        pos(self.damping_n_s_m, "jog.damping_n_s_m")?;
        pos(self.inertia_kg_m2, "jog.inertia_kg_m2")?;
        pos(
            self.angular_damping_nm_s_rad,
            "jog.angular_damping_nm_s_rad",
        )?;
        pos(self.max_speed_m_s, "jog.max_speed_m_s")?;
        pos(self.max_angular_speed_rad_s, "jog.max_angular_speed_rad_s")?;
        pos(self.max_acceleration_m_s2, "jog.max_acceleration_m_s2")?;
        pos(
            self.max_angular_acceleration_rad_s2,
            "jog.max_angular_acceleration_rad_s2",
        )?;
        pos(self.stiffening_band_m, "jog.stiffening_band_m")?;
        pos(self.wall_deceleration_m_s2, "jog.wall_deceleration_m_s2")?;
        pos(self.restore_gain_1_s, "jog.restore_gain_1_s")?;
        pos(self.max_restore_speed_m_s, "jog.max_restore_speed_m_s")?;
        let nonneg = self.force_deadband_n >= 0.0 && self.torque_deadband_nm >= 0.0;
        let checks = [
            (nonneg, "jog.force_deadband_n", "deadbands must be >= 0"),
            (
                self.max_speed_m_s <= gate.tcp_speed.jog_m_s,
                "jog.max_speed_m_s",
                "exceeds the gate's tcp_speed.jog_m_s",
            ),
            (
                self.force_deadband_n < gate.force.jog_force_n,
                "jog.force_deadband_n",
                "must be below the gate's jog force limit",
            ),
            (
                self.wall_deceleration_m_s2 <= self.max_acceleration_m_s2,
                "jog.wall_deceleration_m_s2",
                "must not exceed jog.max_acceleration_m_s2",
            ),
        ];
        for (ok, field, problem) in checks {
            if !ok {
                return Err(SafetyError::InvalidConfig { field, problem });
            }
        }
        Ok(())
    }
}

/// What the loop hands the jog each cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JogInput<'a> {
    /// Cycle period, s.
    pub dt_s: f64,
    /// Constraint mode (the same the loop passes the gate as `MotionContext::Jog`).
    pub mode: JogMode<'a>,
    /// Newest force/torque sample, sensor frame, as read.
    pub wrench_sensor: Wrench,
    /// Its age, cycles.
    pub wrench_age_cycles: u32,
    /// The enabling device is held.
    pub enabling_held: bool,
}

/// Whether the jog moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JogStatus {
    /// Following the surgeon's push (possibly at rest inside the deadband).
    Active,
    /// Not moving, for this reason.
    Halted(Reason),
}

/// One jog step's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JogOutput {
    /// Commanded twist of the burr, robot frame.
    pub twist: Twist,
    /// Target tool pose one step ahead of the gate's last released pose; IK it and gate it.
    pub robot_from_tool_target: Isometry3<f64>,
    /// Contact wrench at the burr, robot-frame axes (zero when halted for bad data).
    pub contact_robot: Wrench,
    /// Active or halted.
    pub status: JogStatus,
    /// A speed or acceleration limit cut the twist.
    pub limited: bool,
    /// Smallest clearance to a wall considered, m.
    pub nearest_wall_m: Option<f64>,
    /// The first wall that cut the approach speed this step, if any: the jog's own answer to
    /// a wall, before the gate would have to scale or stop (the controller logs it).
    pub wall_limited: Option<WallKind>,
}

/// What a jog wall belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WallKind {
    /// A face of the workspace box.
    Workspace,
    /// A keep-out zone.
    KeepOut,
    /// The resection plane (in-plane mode).
    Plane,
    /// An edge of the plane's boundary polygon (in-plane mode).
    Boundary,
}

impl WallKind {
    /// A stable snake-case code for logs; `workspace_box` and `keep_out` as the gate's
    /// reasons for the same walls.
    pub const fn code(self) -> &'static str {
        match self {
            WallKind::Workspace => "workspace_box",
            WallKind::KeepOut => "keep_out",
            WallKind::Plane => "plane",
            WallKind::Boundary => "plane_boundary",
        }
    }
}

/// The admittance controller. See the module documentation.
#[derive(Debug, Clone)]
pub struct Jog {
    cfg: JogConfig,
}

/// Smallest speed change the wall limiter applies, m/s.
const WALL_EPS: f64 = 1e-12;

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// `v` shrunk by `deadband` in magnitude (continuous: zero up to the deadband, then the excess).
fn deadband(v: Vector3<f64>, deadband: f64) -> Vector3<f64> {
    let n = v.norm();
    if n <= deadband || n == 0.0 {
        Vector3::zeros()
    } else {
        v * ((n - deadband) / n)
    }
}

/// `v` with its change from `from` limited to `max_change`; true when limited.
fn limit_change(v: Vector3<f64>, from: Vector3<f64>, max_change: f64) -> (Vector3<f64>, bool) {
    let dv = v - from;
    let n = dv.norm();
    if n > max_change {
        (from + dv * (max_change / n), true)
    } else {
        (v, false)
    }
}

impl Jog {
    /// A jog controller for this gate.
    pub fn new(cfg: JogConfig, gate: &Gate) -> Result<Jog, SafetyError> {
        cfg.validate(gate.config())?;
        Ok(Jog { cfg })
    }

    /// The parameters.
    pub fn config(&self) -> &JogConfig {
        &self.cfg
    }

    /// The largest speed allowed towards a wall at clearance `c`, m/s (negative: must recede).
    pub fn approach_limit_m_s(&self, c: f64, v_max: f64) -> f64 {
        let k = &self.cfg;
        if c < 0.0 {
            return -(k.restore_gain_1_s * -c).min(k.max_restore_speed_m_s);
        }
        let braking = crate::geometry::sqrt(2.0 * k.wall_deceleration_m_s2 * c);
        v_max
            .min(braking)
            .min(v_max * smoothstep(c / k.stiffening_band_m))
    }

    /// Calls `f` with every wall near enough to matter for a burr at `p`.
    fn for_each_wall(
        &self,
        gate: &Gate,
        mode: &JogMode<'_>,
        p: &Vector3<f64>,
        mut f: impl FnMut(WallKind, Wall),
    ) {
        let g = gate.config();
        let r = g.burr_radius_m;
        for w in g.workspace.inside_walls(p) {
            f(WallKind::Workspace, w);
        }
        for z in &g.keep_out {
            f(WallKind::KeepOut, z.wall(p, r));
        }
        if let JogMode::InPlane(c) = mode {
            f(WallKind::Plane, c.plane_wall(p, r));
            let q = c.to_plane(p);
            if c.contains(&q) {
                for i in 0..c.boundary_m.len() {
                    f(WallKind::Boundary, c.edge_wall(i, &q, true, r));
                }
            } else {
                f(WallKind::Boundary, c.nearest_edge_wall(p, r));
            }
        }
    }

    /// One admittance step from the gate's last released state. See the module documentation.
    pub fn step(&mut self, gate: &Gate, input: &JogInput<'_>) -> JogOutput {
        let pose = *gate.released_pose();
        let g = gate.config();
        let halted = |reason, contact| JogOutput {
            twist: Twist::zero(),
            robot_from_tool_target: pose,
            contact_robot: contact,
            status: JogStatus::Halted(reason),
            limited: false,
            nearest_wall_m: None,
            wall_limited: None,
        };
        if let Some(r) = gate.stop_reason() {
            return halted(r, Wrench::zero());
        }
        let dt = input.dt_s;
        if !dt.is_finite() {
            return halted(Reason::NonFiniteTime, Wrench::zero());
        }
        if dt < g.timing.min_dt_s || dt > g.timing.max_dt_s {
            return halted(Reason::TimingInvalid, Wrench::zero());
        }
        if !input.enabling_held {
            return halted(Reason::EnablingReleased, Wrench::zero());
        }
        if !input.wrench_sensor.is_finite() {
            return halted(Reason::NonFiniteWrench, Wrench::zero());
        }
        if input.wrench_age_cycles > g.freshness.wrench_max_age_cycles {
            return halted(Reason::WrenchStale, Wrench::zero());
        }
        if !gate.wrench_model().is_tared() {
            return halted(Reason::NotTared, Wrench::zero());
        }
        if let JogMode::InPlane(c) = input.mode
            && !(c.is_finite() && c.validity_problem().is_none())
        {
            return halted(Reason::ConstraintInvalid, Wrench::zero());
        }
        let contact = gate
            .wrench_model()
            .contact_robot(&input.wrench_sensor, &pose);
        if contact.force_n.norm() > g.force.jog_force_n
            || contact.torque_nm.norm() > g.force.jog_torque_nm
        {
            return halted(Reason::JogForceSpike, contact);
        }

        let k = &self.cfg;
        let now = gate.released_twist();
        let free = matches!(input.mode, JogMode::Free);
        let f = deadband(contact.force_n, k.force_deadband_n);
        let mut v = (now.linear_m_s * k.mass_kg + f * dt) / (k.mass_kg + k.damping_n_s_m * dt);
        let mut w = if free {
            let t = deadband(contact.torque_nm, k.torque_deadband_nm);
            (now.angular_rad_s * k.inertia_kg_m2 + t * dt)
                / (k.inertia_kg_m2 + k.angular_damping_nm_s_rad * dt)
        } else {
            Vector3::zeros()
        };

        // Walls: two passes, so that a correction for one wall is checked against the others.
        let v_max = k.max_speed_m_s.min(g.tcp_speed.jog_m_s);
        let p = pose.translation.vector;
        let mut nearest = f64::INFINITY;
        let mut walled = None;
        // A stop brakes the whole motion at once: towards a wall the burr keeps coming for as
        // long as the speed along it takes to stop, so the approach is also held to what that
        // time allows (`c ≥ v_n · |v| / 2a`).
        let speed = v.norm().min(v_max);
        for _ in 0..2 {
            self.for_each_wall(gate, &input.mode, &p, |kind, wall| {
                nearest = nearest.min(wall.clearance_m);
                let mut allowed = self.approach_limit_m_s(wall.clearance_m, v_max);
                if wall.clearance_m > 0.0 && speed > 0.0 {
                    allowed =
                        allowed.min(2.0 * k.wall_deceleration_m_s2 * wall.clearance_m / speed);
                }
                let approach = -wall.normal.dot(&v);
                if approach > allowed + WALL_EPS {
                    v += wall.normal * (approach - allowed);
                    walled.get_or_insert(kind);
                }
            });
        }

        // Speed limits: angular, then burr and wrist speed together.
        let mut limited = false;
        let wn = w.norm();
        if wn > k.max_angular_speed_rad_s {
            w *= k.max_angular_speed_rad_s / wn;
            limited = true;
        }
        let lever = gate.wrist_point(&pose) - p;
        let fastest = v.norm().max((v + w.cross(&lever)).norm());
        if fastest > v_max {
            let s = v_max / fastest;
            v *= s;
            w *= s;
            limited = true;
        }
        let (v, lim_v) = limit_change(v, now.linear_m_s, k.max_acceleration_m_s2 * dt);
        let (w, lim_w) = if free {
            limit_change(w, now.angular_rad_s, k.max_angular_acceleration_rad_s2 * dt)
        } else {
            (Vector3::zeros(), false)
        };
        let twist = Twist {
            linear_m_s: v,
            angular_rad_s: w,
        };
        let target = Isometry3::from_parts(
            Translation3::from(p + v * dt),
            UnitQuaternion::from_scaled_axis(w * dt) * pose.rotation,
        );
        JogOutput {
            twist,
            robot_from_tool_target: target,
            contact_robot: contact,
            status: JogStatus::Active,
            limited: limited || lim_v || lim_w,
            nearest_wall_m: nearest.is_finite().then_some(nearest),
            wall_limited: walled,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadband_is_continuous_and_smoothstep_is_bounded() {
        let v = Vector3::new(3.0, 4.0, 0.0);
        assert_eq!(deadband(v, 6.0), Vector3::zeros());
        assert!((deadband(v, 2.0).norm() - 3.0).abs() < 1e-12);
        assert!((deadband(v, 5.0 - 1e-9).norm()).abs() < 1e-8);
        assert_eq!(smoothstep(-1.0), 0.0);
        assert_eq!(smoothstep(2.0), 1.0);
        assert!((smoothstep(0.5) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn default_validates_and_limits_are_checked() {
        let g = GateConfig::default();
        JogConfig::default().validate(&g).unwrap();
        for c in [
            JogConfig {
                max_speed_m_s: 0.3,
                ..Default::default()
            },
            JogConfig {
                damping_n_s_m: f64::NAN,
                ..Default::default()
            },
            JogConfig {
                wall_deceleration_m_s2: 2.0,
                ..Default::default()
            },
        ] {
            assert!(c.validate(&g).is_err());
        }
    }
}
