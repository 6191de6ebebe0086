//! Reachability and timing. Before any motion the whole toolpath is checked through the arm's
//! inverse kinematics — every waypoint (and points along every segment) has a solution inside
//! the joint limits with a margin, in one arm configuration throughout (no configuration
//! change), outside the singularity zones (no crossing), with no joint jump — and the first
//! failure is reported in CT millimetres. The same joint samples give each segment's largest
//! joint rates per unit of path, from which its speed and acceleration are capped so that the
//! joint velocity and acceleration limits hold.
//!
//! This module holds the options, the reasons and the choice of the arm configuration and the
//! tool spins; the tracking and the timing are in `track.rs` ([`check_and_time`]).

// Joint-indexed arithmetic over several arrays at once reads best with an index.
#![allow(clippy::needless_range_loop)]

use core::f64::consts::PI;
use kinematics::WrapIntoLimits;

use nalgebra::{Isometry3, Point3, UnitQuaternion};
use safety::Joints;

use super::toolpath::tool_rotation;
use super::{PathError, PlanePasses};
use crate::plan::Plan;
use kinematics::{Config, Puma560, Singularity, SingularityThresholds};

/// Options of the reachability check and the timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachOptions {
    /// Margin every joint keeps from its limits, rad (default 5°).
    pub limit_margin_rad: f64,
    /// Singularity zones the path must stay out of (default: twice the loop's damping zone,
    /// so the loop never needs damped least squares on a planned path).
    pub singularity: SingularityThresholds,
    /// Singularity zones transits between planes (in the air, at rapid speed) must stay out
    /// of (default: the loop's damping zone). Crossing a singularity is refused anywhere.
    pub transit_singularity: SingularityThresholds,
    /// Spacing of the IK checks along a segment, m.
    pub sample_step_m: f64,
    /// Spacing of the IK checks along a turning segment, rad.
    pub sample_step_rad: f64,
    /// Largest joint change between two check points, rad (more is a jump: a branch switch).
    pub max_joint_step_rad: f64,
    /// Step of the tool-spin search, rad.
    pub spin_step_rad: f64,
    /// Largest tool angular speed, rad/s.
    pub angular_speed_rad_s: f64,
    /// Largest tool angular acceleration, rad/s².
    pub angular_accel_rad_s2: f64,
    /// Share of the joint velocity and acceleration limits the plan may use (the rest is
    /// headroom for the finite-difference estimate and for the loop).
    pub limit_fraction: f64,
}

impl Default for ReachOptions {
    fn default() -> Self {
        let z = SingularityThresholds::default();
        Self {
            limit_margin_rad: 5f64.to_radians(),
            singularity: SingularityThresholds {
                wrist: 2.0 * z.wrist,
                elbow: 2.0 * z.elbow,
                shoulder_m: 2.0 * z.shoulder_m,
            },
            transit_singularity: z,
            sample_step_m: 2e-3,
            sample_step_rad: 2f64.to_radians(),
            max_joint_step_rad: 0.2,
            spin_step_rad: 15f64.to_radians(),
            angular_speed_rad_s: 0.5,
            angular_accel_rad_s2: 2.0,
            limit_fraction: 0.9,
        }
    }
}

/// Which singularity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SingularityKind {
    /// Joints 4 and 6 aligned.
    Wrist,
    /// Arm stretched or folded.
    Elbow,
    /// Wrist centre over the joint-1 axis.
    Shoulder,
}

/// Why a waypoint fails the check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReachReason {
    /// Out of the arm's reach.
    Unreachable,
    /// Solutions exist, none inside the limits with margin; `joint` (1-based) is the first
    /// joint of the configuration's solution outside them.
    OutsideLimits {
        /// 1-based joint number.
        joint: u8,
        /// Its angle, deg.
        angle_deg: f64,
    },
    /// Inside a singularity zone.
    Singularity {
        /// Which.
        which: SingularityKind,
        /// The measure's value (|sin q5|, elbow cosine, or metres).
        value: f64,
        /// The zone's threshold.
        threshold: f64,
    },
    /// The configuration's solution is not where the path was: the arm would have to change
    /// configuration.
    ConfigurationChange,
    /// A joint would jump between neighbouring waypoints.
    JointJump {
        /// 1-based joint number.
        joint: u8,
        /// The jump, deg.
        step_deg: f64,
    },
}

impl core::fmt::Display for ReachReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ReachReason::Unreachable => write!(f, "out of the arm's reach"),
            ReachReason::OutsideLimits { joint, angle_deg } => {
                write!(
                    f,
                    "joint {joint} at {angle_deg:.1}° is outside its limits less the margin"
                )
            }
            ReachReason::Singularity {
                which,
                value,
                threshold,
            } => {
                write!(
                    f,
                    "{which:?} singularity (measure {value:.3} below {threshold:.3})"
                )
            }
            ReachReason::ConfigurationChange => {
                write!(f, "the arm would have to change configuration")
            }
            ReachReason::JointJump { joint, step_deg } => {
                write!(f, "joint {joint} would jump {step_deg:.1}°")
            }
        }
    }
}

/// The arm configuration and per-plane tool orientations chosen for a plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Choice {
    /// Arm configuration for the whole plan.
    pub config: Config,
    /// Tool spin per plane, rad.
    pub spins: Vec<f64>,
    /// `ct_from_tool` per plane.
    pub rotations: Vec<UnitQuaternion<f64>>,
}

pub(super) fn singular_reason(s: &Singularity, t: &SingularityThresholds) -> Option<ReachReason> {
    let cands = [
        (SingularityKind::Wrist, s.wrist.abs(), t.wrist),
        (SingularityKind::Elbow, s.elbow.abs(), t.elbow),
        (SingularityKind::Shoulder, s.shoulder_m.abs(), t.shoulder_m),
    ];
    cands
        .into_iter()
        .filter(|c| c.1 < c.2)
        .min_by(|a, b| (a.1 / a.2).total_cmp(&(b.1 / b.2)))
        .map(|(which, value, threshold)| ReachReason::Singularity {
            which,
            value,
            threshold,
        })
}

pub(super) fn limit_distance(arm: &Puma560, q: &Joints) -> f64 {
    let l = arm.limits();
    (0..6)
        .map(|j| (q[j] - l.min_rad[j]).min(l.max_rad[j] - q[j]))
        .fold(f64::INFINITY, f64::min)
}

/// Score of one pose in one configuration: > 0 when feasible, larger is better.
fn pose_score(
    arm: &Puma560,
    t: &Isometry3<f64>,
    c: Config,
    opts: &ReachOptions,
) -> Result<f64, ReachReason> {
    let q = arm.ik(t, c).ok_or(ReachReason::Unreachable)?;
    let l = arm.limits();
    let mid: Joints = core::array::from_fn(|j| 0.5 * (l.min_rad[j] + l.max_rad[j]));
    let Some(w) = l.wrap_near(&q, &mid, opts.limit_margin_rad) else {
        return Err(outside_reason(arm, &q, opts));
    };
    let s = arm.singularity(&w);
    if let Some(r) = singular_reason(&s, &opts.singularity) {
        return Err(r);
    }
    let lim = (limit_distance(arm, &w) - opts.limit_margin_rad) / 30f64.to_radians();
    Ok(opts.singularity.closeness(&s).min(1.0 + lim))
}

pub(super) fn outside_reason(arm: &Puma560, q: &Joints, opts: &ReachOptions) -> ReachReason {
    let l = arm.limits();
    for j in 0..6 {
        if kinematics::wrap_into(
            q[j],
            q[j],
            l.min_rad[j] + opts.limit_margin_rad,
            l.max_rad[j] - opts.limit_margin_rad,
        )
        .is_none()
        {
            return ReachReason::OutsideLimits {
                joint: j as u8 + 1,
                angle_deg: q[j].to_degrees(),
            };
        }
    }
    ReachReason::OutsideLimits {
        joint: 0,
        angle_deg: 0.0,
    }
}

/// A plane's spin may score this share of its best spin's score if it turns the wrist less.
const SPIN_SCORE_SHARE: f64 = 0.6;

/// Chooses one arm configuration for the plan and a tool spin for each plane (the plan's, or
/// the best of a search) so that every plane's key points (its polygon at the finishing and
/// the rapid heights, and its centre) are reachable, preferring poses far from singularities
/// and limits.
pub fn choose(
    plan: &Plan,
    passes: &[PlanePasses],
    robot_from_ct: &Isometry3<f64>,
    arm: &Puma560,
    opts: &ReachOptions,
) -> Result<Choice, PathError> {
    let keys: Vec<Vec<Point3<f64>>> = plan
        .planes
        .iter()
        .zip(passes)
        .map(|(p, pp)| {
            let mut k = Vec::new();
            let c = p
                .polygon
                .iter()
                .fold(nalgebra::Vector2::zeros(), |s, v| s + v.coords)
                / p.polygon.len() as f64;
            for h in [plan.tool.tcp_height_m(), pp.rapid_height_m] {
                k.extend(
                    p.polygon
                        .iter()
                        .map(|uv| p.from_plane(&(uv + (c - uv.coords) * 0.1), h)),
                );
                k.push(p.from_plane(&c.into(), h));
            }
            k
        })
        .collect();
    let n_spin = ((2.0 * PI) / opts.spin_step_rad).round().max(1.0) as usize;
    let mut best: Option<(f64, Config, Vec<f64>)> = None;
    // The configuration that got furthest through the planes, where it stopped, and why.
    let mut furthest: Option<(usize, ReachReason)> = None;
    for c in Config::ALL {
        let mut spins = Vec::with_capacity(plan.planes.len());
        let mut worst = f64::INFINITY;
        let mut ok = true;
        // Joint 6 at the previous plane's centre, unwrapped: the wrist's roll accumulates from
        // plane to plane through the transits, and its range (±266°) holds only about a turn
        // and a half, so each plane takes, among its good spins, the one that turns joint 6
        // least from where the previous plane left it.
        let mut j6_prev: Option<f64> = None;
        for (i, p) in plan.planes.iter().enumerate() {
            let candidates: Vec<f64> = match p.tool_spin_rad {
                Some(s) => vec![s],
                None => (0..n_spin)
                    .map(|k| k as f64 * 2.0 * PI / n_spin as f64 - PI)
                    .collect(),
            };
            let mut feasible: Vec<(f64, f64, f64)> = Vec::new(); // (score, spin, j6 at centre)
            let mut plane_fail = ReachReason::Unreachable;
            for spin in candidates {
                let rot = tool_rotation(p, spin);
                let mut score = f64::INFINITY;
                for k in &keys[i] {
                    let t = robot_from_ct * Isometry3::from_parts(k.coords.into(), rot);
                    match pose_score(arm, &t, c, opts) {
                        Ok(s) => score = score.min(s),
                        Err(r) => {
                            plane_fail = r;
                            score = f64::NEG_INFINITY;
                            break;
                        }
                    }
                }
                if score > 0.0 {
                    let centre = keys[i].last().copied().unwrap_or(p.point);
                    let t = robot_from_ct * Isometry3::from_parts(centre.coords.into(), rot);
                    let j6 = arm.ik(&t, c).map_or(0.0, |q| q[5]);
                    feasible.push((score, spin, j6));
                }
            }
            let top = feasible
                .iter()
                .map(|f| f.0)
                .fold(f64::NEG_INFINITY, f64::max);
            let unwrap_near = |a: f64, r: f64| a + ((r - a) / (2.0 * PI)).round() * 2.0 * PI;
            let pick = feasible
                .iter()
                .filter(|f| f.0 >= SPIN_SCORE_SHARE * top)
                .min_by(|a, b| {
                    let turn = |f: &(f64, f64, f64)| {
                        j6_prev.map_or(-f.0, |r| (unwrap_near(f.2, r) - r).abs())
                    };
                    turn(a).total_cmp(&turn(b))
                })
                .copied();
            match pick {
                Some((s, spin, j6)) => {
                    worst = worst.min(s);
                    spins.push(spin);
                    j6_prev = Some(j6_prev.map_or(j6, |r| unwrap_near(j6, r)));
                }
                None => {
                    if furthest.is_none_or(|(f, _)| i > f) {
                        furthest = Some((i, plane_fail));
                    }
                    ok = false;
                    break;
                }
            }
        }
        if ok && best.as_ref().is_none_or(|(b, _, _)| worst > *b) {
            best = Some((worst, c, spins));
        }
    }
    let Some((_, config, spins)) = best else {
        let (i, reason) = furthest.unwrap_or((0, ReachReason::Unreachable));
        return Err(PathError::NoConfiguration {
            plane: plan.planes[i].name.clone(),
            reason,
        });
    };
    let rotations = plan
        .planes
        .iter()
        .zip(&spins)
        .map(|(p, s)| tool_rotation(p, *s))
        .collect();
    Ok(Choice {
        config,
        spins,
        rotations,
    })
}

pub use super::track::check_and_time;
