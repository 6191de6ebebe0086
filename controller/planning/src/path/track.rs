//! Following a toolpath through the arm's IK (every 2 mm and 2°, in one configuration, inside
//! the limits with margin, out of the singularity zones, no joint jumps; transits retried
//! through tilted middle orientations when needed), and timing it from the joint rates found.

// Joint-indexed arithmetic over several arrays at once reads best with an index.
#![allow(clippy::needless_range_loop)]

use kinematics::WrapIntoLimits;
use nalgebra::{Isometry3, Point3, UnitQuaternion};
use safety::Joints;

use super::reach::{ReachOptions, ReachReason, limit_distance, outside_reason, singular_reason};
use super::trajectory::slerp;
use super::{Move, PathError, PlaneSummary, Segment, SegmentKind, Trajectory, Trapezoid};
use crate::plan::Plan;
use kinematics::{Config, IkError, IkOptions, Puma560, SingularityThresholds};

/// What tracking a toolpath through IK found.
struct Tracked {
    /// Per move: largest |dq/du| and |d²q/du²| per joint (zero for skipped moves).
    rates: Vec<([f64; 6], [f64; 6])>,
    /// Joints at the first waypoint.
    start: Joints,
    /// Per move: the tracked joints at its start (the path's own joint 6 winding included).
    starts: Vec<Joints>,
    /// Smallest and largest angle each joint takes.
    lo: Joints,
    hi: Joints,
    /// Per plane: smallest singularity closeness and limit distance seen.
    closeness: Vec<(f64, f64)>,
}

/// The fixed inputs of tracking.
struct Tracker<'a> {
    plan: &'a Plan,
    robot_from_ct: &'a Isometry3<f64>,
    arm: &'a Puma560,
    config: Config,
    opts: &'a ReachOptions,
    ik_opts: IkOptions,
    start: Option<Joints>,
}

/// Ways tried, in order, to turn the tool during a transit whose plain interpolation fails:
/// through a middle orientation tilted about the tool's x or y axis (deg), which bends the
/// tool axis's path sideways, and turned about the tool axis (deg), which the round burr does
/// not mind. `(0, 0, 0)` is the plain slerp.
const TRANSIT_VIAS_DEG: [(f64, f64, f64); 13] = [
    (0.0, 0.0, 0.0),
    (20.0, 0.0, 0.0),
    (-20.0, 0.0, 0.0),
    (0.0, 20.0, 0.0),
    (0.0, -20.0, 0.0),
    (40.0, 0.0, 0.0),
    (-40.0, 0.0, 0.0),
    (0.0, 40.0, 0.0),
    (0.0, -40.0, 0.0),
    (0.0, 0.0, 90.0),
    (0.0, 0.0, -90.0),
    (60.0, 0.0, 0.0),
    (-60.0, 0.0, 0.0),
];

impl Tracker<'_> {
    fn fail(&self, mv: &Move, p_ct: Point3<f64>, reason: ReachReason) -> PathError {
        PathError::Unreachable {
            plane: self
                .plan
                .planes
                .get(mv.plane)
                .map_or_else(String::new, |p| p.name.clone()),
            layer: mv.layer,
            pass: mv.pass,
            kind: mv.kind,
            point_ct_mm: [p_ct.x * 1e3, p_ct.y * 1e3, p_ct.z * 1e3],
            reason,
        }
    }

    /// Tracks one move from `q_prev` (updated), returning its largest |dq/du|, |d²q/du²|.
    fn track_move(
        &self,
        mv: &Move,
        transit: bool,
        q_prev: &mut Option<Joints>,
        out: &mut Tracked,
    ) -> Result<([f64; 6], [f64; 6]), PathError> {
        let (arm, opts, config) = (self.arm, self.opts, self.config);
        let l = arm.limits();
        let len = mv.length_m();
        let turn_angle = mv.from_rot.angle_to(&mv.to_rot);
        let zone = if transit {
            &opts.transit_singularity
        } else {
            &opts.singularity
        };
        let n = ((len / opts.sample_step_m)
            .ceil()
            .max((turn_angle / opts.sample_step_rad).ceil()))
        .max(1.0) as usize;
        let mut dq_max = [0.0f64; 6];
        let mut ddq_max = [0.0f64; 6];
        let mut last_d: Option<Joints> = None;
        let i0 = if q_prev.is_some() { 1 } else { 0 };
        for i in i0..=n {
            let u = i as f64 / n as f64;
            let p_ct = mv.from + (mv.to - mv.from) * u;
            let rot = slerp(&mv.from_rot, &mv.to_rot, u);
            let target = self.robot_from_ct * Isometry3::from_parts(p_ct.coords.into(), rot);
            let q = match *q_prev {
                Some(qp) => {
                    let r = arm.ik_nearest(&target, &qp, &self.ik_opts).map_err(|e| {
                        let reason = match e {
                            IkError::OutsideLimits | IkError::ConfigurationUnavailable => {
                                match arm.ik(&target, config) {
                                    // Report the joint that leaves its range, at its tracked
                                    // angle.
                                    Some(q) => {
                                        let near = l.wrap_near(&q, &qp, -10.0).unwrap_or(q);
                                        outside_reason(arm, &near, opts)
                                    }
                                    None => ReachReason::Unreachable,
                                }
                            }
                            IkError::NonFinite | IkError::Unreachable => ReachReason::Unreachable,
                            // `IkError` is `#[non_exhaustive]` (another crate): a wildcard is
                            // required.
                            _ => ReachReason::Unreachable,
                        };
                        self.fail(mv, p_ct, reason)
                    })?;
                    r.q_rad
                }
                None => {
                    let q = arm
                        .ik(&target, config)
                        .ok_or_else(|| self.fail(mv, p_ct, ReachReason::Unreachable))?;
                    let mid: Joints = self.start.unwrap_or_else(|| {
                        core::array::from_fn(|j| 0.5 * (l.min_rad[j] + l.max_rad[j]))
                    });
                    let q = l
                        .wrap_near(&q, &mid, opts.limit_margin_rad)
                        .ok_or_else(|| self.fail(mv, p_ct, outside_reason(arm, &q, opts)))?;
                    out.start = q;
                    q
                }
            };
            let s = arm.singularity(&q);
            if let Some(r) = singular_reason(&s, zone) {
                return Err(self.fail(mv, p_ct, r));
            }
            if let Some(c) = out.closeness.get_mut(mv.plane).filter(|_| !transit) {
                c.0 = c.0.min(opts.singularity.closeness(&s));
                c.1 = c.1.min(limit_distance(arm, &q));
            }
            for j in 0..6 {
                out.lo[j] = out.lo[j].min(q[j]);
                out.hi[j] = out.hi[j].max(q[j]);
            }
            if let Some(qp) = *q_prev {
                let d: Joints = core::array::from_fn(|j| (q[j] - qp[j]) * n as f64);
                for j in 0..6 {
                    let step = (q[j] - qp[j]).abs();
                    if step > opts.max_joint_step_rad {
                        return Err(self.fail(
                            mv,
                            p_ct,
                            ReachReason::JointJump {
                                joint: j as u8 + 1,
                                step_deg: step.to_degrees(),
                            },
                        ));
                    }
                    dq_max[j] = dq_max[j].max(d[j].abs());
                    if let Some(ld) = last_d {
                        ddq_max[j] = ddq_max[j].max(((d[j] - ld[j]) * n as f64).abs());
                    }
                }
                last_d = Some(d);
            }
            *q_prev = Some(q);
        }
        Ok((dq_max, ddq_max))
    }
}

fn turning(m: &Move) -> bool {
    m.from_rot.angle_to(&m.to_rot) > 1e-9
}

/// Whether move `k` is part of a transit between planes (it turns the tool, leaves a plane for
/// the transit sphere, or comes in from it).
fn is_transit(moves: &[Move], k: usize) -> bool {
    let mv = &moves[k];
    turning(mv)
        || (mv.kind == SegmentKind::Retract
            && moves
                .get(k + 1)
                .is_none_or(|next| next.plane != mv.plane || turning(next)))
        || (mv.kind == SegmentKind::Rapid && k > 0 && turning(&moves[k - 1]))
}

/// `group` turning from its first to its last orientation through a middle orientation:
/// `slerp(first, last, ½)` tilted by `(about x, about y, about z)` degrees in the tool frame.
fn via(group: &[Move], (ax, ay, az): (f64, f64, f64)) -> Vec<Move> {
    let (Some(first), Some(last)) = (group.first(), group.last()) else {
        return Vec::new();
    };
    let (ra, rb) = (first.from_rot, last.to_rot);
    let tilt = UnitQuaternion::from_euler_angles(ax.to_radians(), ay.to_radians(), az.to_radians());
    let mid = slerp(&ra, &rb, 0.5) * tilt;
    let m = group.len() as f64;
    let at = |i: usize| {
        let f = i as f64 / m;
        if f <= 0.5 {
            slerp(&ra, &mid, 2.0 * f)
        } else {
            slerp(&mid, &rb, 2.0 * f - 1.0)
        }
    };
    group
        .iter()
        .enumerate()
        .map(|(i, mv)| Move {
            from_rot: at(i),
            to_rot: at(i + 1),
            ..*mv
        })
        .collect()
}

/// Follows the toolpath through `arm`'s IK, nearest solution to the previous waypoint, in
/// `config`, from `start` (or the configuration's solution at the first waypoint, wrapped
/// near the middle of the limits). Transits whose plain interpolation fails are retried through
/// the middle orientations of [`TRANSIT_VIAS_DEG`]; the moves are updated to the one that passes.
#[allow(clippy::too_many_arguments)]
fn track(
    plan: &Plan,
    moves: &mut [Move],
    robot_from_ct: &Isometry3<f64>,
    arm: &Puma560,
    config: Config,
    opts: &ReachOptions,
    start: Option<Joints>,
) -> Result<Tracked, PathError> {
    let ik_opts = IkOptions {
        limit_margin_rad: opts.limit_margin_rad,
        dls_zone: SingularityThresholds {
            wrist: 1e-9,
            elbow: 1e-9,
            shoulder_m: 1e-9,
        },
        config: Some(config),
        ..IkOptions::default()
    };
    let tr = Tracker {
        plan,
        robot_from_ct,
        arm,
        config,
        opts,
        ik_opts,
        start,
    };
    let mut out = Tracked {
        rates: Vec::with_capacity(moves.len()),
        start: [0.0; 6],
        starts: Vec::with_capacity(moves.len()),
        lo: [f64::INFINITY; 6],
        hi: [f64::NEG_INFINITY; 6],
        closeness: vec![(f64::INFINITY, f64::INFINITY); plan.planes.len()],
    };
    let mut q_prev: Option<Joints> = None;
    let mut k = 0;
    while k < moves.len() {
        // A turning group: choose the spin offset that tracks, then track it for real.
        if turning(&moves[k]) && q_prev.is_some() {
            let end = (k..moves.len())
                .find(|&e| !turning(&moves[e]))
                .unwrap_or(moves.len());
            for tilt in TRANSIT_VIAS_DEG {
                let cand = via(&moves[k..end], tilt);
                let (mut q, mut scratch) = (
                    q_prev,
                    Tracked {
                        rates: Vec::new(),
                        starts: Vec::new(),
                        closeness: out.closeness.clone(),
                        ..out
                    },
                );
                if cand
                    .iter()
                    .all(|mv| tr.track_move(mv, true, &mut q, &mut scratch).is_ok())
                {
                    moves[k..end].copy_from_slice(&cand);
                    break;
                }
            }
            for i in k..end {
                let q0 = q_prev;
                let rates = tr.track_move(&moves[i], true, &mut q_prev, &mut out)?;
                out.rates.push(rates);
                out.starts.push(q0.unwrap_or(out.start));
            }
            k = end;
            continue;
        }
        let mv = moves[k];
        let q0 = q_prev;
        if mv.length_m() < 1e-9 && !turning(&mv) {
            out.rates.push(([0.0; 6], [0.0; 6]));
        } else {
            let rates = tr.track_move(&mv, is_transit(moves, k), &mut q_prev, &mut out)?;
            out.rates.push(rates);
        }
        out.starts.push(q0.unwrap_or(out.start));
        k += 1;
    }
    Ok(out)
}

/// Checks every segment of a toolpath (CT frame) through IK in configuration `config`, and
/// times it: trapezoids whose peak speed and acceleration keep the nominal speed, the tool's
/// acceleration, the angular limits and `limit_fraction` of the joint limits.
///
/// Joint 6 turns more than a full turn (±266°): a first pass tracks the path with its limits
/// lifted to find how far it winds, and the start angle is then chosen so that the winding
/// stays inside the limits.
pub fn check_and_time(
    plan: &Plan,
    moves: &[Move],
    robot_from_ct: &Isometry3<f64>,
    arm: &Puma560,
    config: Config,
    opts: &ReachOptions,
) -> Result<Trajectory, PathError> {
    let mut moves = moves.to_vec();
    let l = *arm.limits();
    let mut free = l;
    free.min_rad[5] = -1e3;
    free.max_rad[5] = 1e3;
    let dry = track(
        plan,
        &mut moves,
        robot_from_ct,
        &arm.with_limits(free),
        config,
        opts,
        None,
    )?;
    let (lo6, hi6) = (
        l.min_rad[5] + opts.limit_margin_rad,
        l.max_rad[5] - opts.limit_margin_rad,
    );
    let mut start = dry.start;
    // Shift by whole turns so the excursion [lo, hi] sits as centrally as the range allows.
    let centre = 0.5 * (dry.lo[5] + dry.hi[5]);
    let k = ((0.5 * (lo6 + hi6) - centre) / core::f64::consts::TAU).round();
    start[5] += k * core::f64::consts::TAU;
    let tracked = track(
        plan,
        &mut moves,
        robot_from_ct,
        arm,
        config,
        opts,
        Some(start),
    )?;
    let mut planes: Vec<PlaneSummary> = plan
        .planes
        .iter()
        .enumerate()
        .map(|(i, p)| PlaneSummary {
            plane: i,
            name: p.name.clone(),
            layers_m: Vec::new(),
            path_length_m: 0.0,
            estimated_s: 0.0,
            t_start_s: f64::NAN,
            tool_spin_rad: 0.0,
            min_singularity_closeness: tracked.closeness[i].0,
            min_limit_distance_rad: tracked.closeness[i].1,
        })
        .collect();
    let mut segments = Vec::with_capacity(moves.len());
    let mut t = 0.0;
    for ((mv, (dq_max, ddq_max)), start_joints) in
        moves.iter().zip(&tracked.rates).zip(&tracked.starts)
    {
        let len = mv.length_m();
        let turn_angle = mv.from_rot.angle_to(&mv.to_rot);
        if len < 1e-9 && turn_angle < 1e-9 {
            continue;
        }
        // Caps on the path rate u̇ (1/s) and its acceleration ü (1/s²).
        let accel = plan.cutting.acceleration_m_s2;
        let mut v = f64::INFINITY;
        let mut a = f64::INFINITY;
        if len > 1e-9 {
            v = v.min(mv.speed_m_s / len);
            a = a.min(accel / len);
        }
        if turn_angle > 1e-9 {
            v = v.min(opts.angular_speed_rad_s / turn_angle);
            a = a.min(opts.angular_accel_rad_s2 / turn_angle);
        }
        let f = opts.limit_fraction;
        for j in 0..6 {
            if dq_max[j] > 0.0 {
                v = v.min(f * l.max_velocity_rad_s[j] / dq_max[j]);
                a = a.min(0.5 * f * l.max_acceleration_rad_s2[j] / dq_max[j]);
            }
            // q̈ = q'' u̇² + q' ü: the curvature term keeps within the other half.
            if ddq_max[j] > 0.0 {
                v = v.min((0.5 * f * l.max_acceleration_rad_s2[j] / ddq_max[j]).sqrt());
            }
        }
        let profile = Trapezoid::new(v, a);
        let (fr, tr) = (
            robot_from_ct.rotation * mv.from_rot,
            robot_from_ct.rotation * mv.to_rot,
        );
        segments.push(Segment {
            kind: mv.kind,
            plane: mv.plane,
            layer: mv.layer,
            pass: mv.pass,
            t0_s: t,
            profile,
            from: robot_from_ct * mv.from,
            to: robot_from_ct * mv.to,
            from_rot: fr,
            to_rot: tr,
            speed_m_s: mv.speed_m_s,
            start_joints: *start_joints,
            turn: if turn_angle > 1e-9 {
                (tr * fr.inverse()).scaled_axis()
            } else {
                nalgebra::Vector3::zeros()
            },
        });
        if let Some(s) = planes.get_mut(mv.plane) {
            if s.t_start_s.is_nan() {
                s.t_start_s = t;
            }
            s.path_length_m += len;
            s.estimated_s += profile.duration();
        }
        t += profile.duration();
    }
    Ok(Trajectory {
        segments,
        config,
        start_joints: tracked.start,
        planes,
        planes_robot: plan
            .planes
            .iter()
            .map(|p| p.transformed(robot_from_ct))
            .collect(),
        robot_from_ct: *robot_from_ct,
    })
}
