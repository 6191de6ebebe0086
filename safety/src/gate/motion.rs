//! The motion the gate releases: the candidate setpoint (scaled until every limit holds and
//! verified at its own forward kinematics), the hold, and the stopping ramps.
//!
//! *Scaling.* The candidate lies on the step from the last released setpoint `q⁻` to the
//! request `q*`: `q(s) = q⁻ + s (q* − q⁻)`, `s ∈ [0, 1]`. Joint velocity and acceleration
//! limits bound `s` analytically; the tool speed and the braking distance are checked at the
//! candidate's pose and `s` is reduced (proportionally, then by bisection) until they hold.
//! The acceleration between two steps is the change of their chord velocities over the time
//! between the chords' midpoints, `(dt⁻ + dt) / 2`: steps of unequal length (a skipped
//! deadline) are judged by what the arm must do, not by the length of the present step.
//!
//! *Braking distance.* From every candidate the gate predicts the stop it would make — all
//! joints decelerating together at their limits, ending at `q + v T / 2` with
//! `T = max_j |v_j| / a_j` — and requires the burr there to satisfy the geometric limits too.
//! So the last released setpoint always has a stop that ends inside the limits, which is the
//! stop the gate performs when a later request fails.
//!
//! *Stopping ramp.* Path-preserving: the velocity vector shrinks uniformly by the largest
//! factor the acceleration limits allow, `v ← v (1 − dt/T)`, until rest.

// Per-joint loops index several arrays in lockstep (limits, request, previous state): an
// index reads better than a four-way zip.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Isometry3, Vector3};

use super::{Gate, Geometry, Released};
use crate::command::DriveState;
use crate::config::MAX_KEEP_OUT;
use crate::decision::Outcome;
use crate::input::{GateInput, MotionContext};
use crate::reason::{Reason, ReasonSet, StopCategory};
use crate::types::{JOINTS, Joints, ToolKinematics};
use crate::volume::MAX_BONES;

/// Relative slack of limit comparisons (floating-point rounding of exact-at-limit values).
const SLACK: f64 = 1e-9;
/// Bisection steps when scaling for the tool speed or the braking distance.
const BISECTION_STEPS: usize = 6;
/// False-position steps of the braking-distance search along the joint-space ray.
const RAY_STEPS: usize = 4;

pub(crate) fn pose_is_finite(p: &Isometry3<f64>) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

/// Clearances of the burr to each geometric limit of a context, m (∞ where one does not
/// apply): each keep-out zone and each bone volume its own, so that "no deeper" holds for
/// every one of them (a burr inside one zone, or one bone, may not go into the next by as much
/// as it leaves the first). A bone's is a margin: its planned cuts allowed to within the cut
/// tolerance (exactly, for the measured burr's check).
#[derive(Debug, Clone, Copy)]
pub(super) struct Clearances {
    workspace: f64,
    keep_out: [f64; MAX_KEEP_OUT],
    plane: f64,
    boundary: f64,
    bone: [f64; MAX_BONES],
}

/// The kind of limit a clearance is to (see [`Clearances::each`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Limit {
    Workspace,
    KeepOut,
    Plane,
    Boundary,
    Bone,
}

impl Clearances {
    /// No limit anywhere (what a non-jog check compares with: only jog looks at `before`).
    const NONE: Clearances = Clearances {
        workspace: f64::INFINITY,
        keep_out: [f64::INFINITY; MAX_KEEP_OUT],
        plane: f64::INFINITY,
        boundary: f64::INFINITY,
        bone: [f64::INFINITY; MAX_BONES],
    };

    /// Every limit's clearance with its kind, in a fixed order (zones and bones by index).
    pub(super) fn each(&self) -> impl Iterator<Item = (f64, Limit)> + '_ {
        std::iter::once((self.workspace, Limit::Workspace))
            .chain(self.keep_out.iter().map(|c| (*c, Limit::KeepOut)))
            .chain([(self.plane, Limit::Plane), (self.boundary, Limit::Boundary)])
            .chain(self.bone.iter().map(|c| (*c, Limit::Bone)))
    }

    pub(super) fn min(&self) -> f64 {
        self.each().map(|(c, _)| c).fold(f64::INFINITY, f64::min)
    }
}

/// One evaluated candidate.
#[derive(Debug, Clone, Copy)]
struct Eval {
    q: Joints,
    v: Joints,
    qd: Joints,
    pose: Isometry3<f64>,
    stop: ReasonSet,
    scalable: ReasonSet,
    speed_ratio: f64,
    /// Smallest geometric margin at the candidate's braking end point, m.
    brake_margin: f64,
    /// The candidate's clearances (for the decision).
    clear: Clearances,
}

impl Eval {
    fn ok(&self) -> bool {
        self.stop.is_empty() && self.scalable.is_empty()
    }
}

impl Gate {
    /// Clearances of a burr centre `p` to the workspace box, the keep-out zones and, when
    /// given (already validated), the cut constraint and the bone volumes (their planned cuts
    /// allowed to within the cut tolerance).
    pub(super) fn clearances(&self, p: &Vector3<f64>, geo: &Geometry<'_>) -> Clearances {
        self.clearances_allowing(p, geo, self.cfg.cut_tolerance_m)
    }

    /// The clearances of a burr at `p` as distances to each limit itself, 0 on it, ∞ where
    /// none applies, the bone volumes' planned cuts allowed exactly. What the measured burr is
    /// checked against.
    pub(super) fn raw_clearances(&self, p: &Vector3<f64>, geo: &Geometry<'_>) -> Clearances {
        self.clearances_allowing(p, geo, 0.0)
    }

    /// [`Gate::clearances`] with the bone volumes' planned cuts allowed to within `bone_tol`.
    fn clearances_allowing(
        &self,
        p: &Vector3<f64>,
        geo: &Geometry<'_>,
        bone_tol: f64,
    ) -> Clearances {
        let r = self.cfg.burr_radius_m;
        let mut c = Clearances::NONE;
        c.workspace = self.cfg.workspace.inside_clearance(p);
        for (k, z) in c.keep_out.iter_mut().zip(&self.cfg.keep_out) {
            *k = z.wall(p, r).clearance_m;
        }
        if let Some(cut) = geo.cut {
            c.plane = cut.plane_wall(p, r).clearance_m;
            c.boundary = cut.boundary_clearance(p, r);
        }
        for (k, v) in c.bone.iter_mut().zip(&geo.bones) {
            if let Some(v) = v {
                *k = v.margin(p, r, bone_tol);
            }
        }
        c
    }

    /// Per-limit margins of `now` (≥ 0 passes): the clearance beyond the limit's threshold, or
    /// how much it improved on `before` where that is more: a burr that finds itself beyond a
    /// limit can always move back in, never deeper — the surgeon guiding it back in jog, and
    /// in automatic motion the burr a slipping bone carried below its moved plane, leaving
    /// along the rejoin path once the bone is registered again. (Before the burr is beyond a
    /// limit, the improvement is never the larger margin.) Returns the violated limits and
    /// the smallest margin.
    fn margins(&self, now: &Clearances, before: &Clearances) -> (ReasonSet, f64) {
        let tol = self.cfg.cut_tolerance_m;
        let mut r = ReasonSet::EMPTY;
        let mut least = f64::INFINITY;
        for ((n, kind), (b, _)) in now.each().zip(before.each()) {
            if n == f64::INFINITY {
                continue;
            }
            let (threshold, reason) = match kind {
                Limit::Workspace => (0.0, Reason::WorkspaceBox),
                Limit::KeepOut => (0.0, Reason::KeepOutZone),
                Limit::Plane => (-tol, Reason::CutPlane),
                Limit::Boundary => (-tol, Reason::CutBoundary),
                Limit::Bone => (0.0, Reason::BoneVolume),
            };
            let mut m = n - threshold;
            if n - b > m {
                m = n - b;
            }
            // NaN (not expected: inputs are checked finite) counts as a violation.
            if m.is_nan() || m < 0.0 {
                r.insert(reason);
            }
            least = least.min(m);
        }
        (r, least)
    }

    fn speed_limit(&self, ctx: &MotionContext<'_>) -> f64 {
        let t = &self.cfg.tcp_speed;
        match ctx {
            MotionContext::Idle => f64::INFINITY,
            MotionContext::Rapid => t.rapid_m_s,
            MotionContext::Cutting(_) | MotionContext::CuttingUnconstrained => t.cutting_m_s,
            MotionContext::Jog(_) => t.jog_m_s,
        }
    }

    /// The candidate at scale `s`, with everything it violates.
    #[allow(clippy::too_many_arguments)]
    fn evaluate<K: ToolKinematics + ?Sized>(
        &self,
        s: f64,
        d: &Joints,
        input: &GateInput<'_>,
        dt: f64,
        kin: &K,
        geo: &Geometry<'_>,
        before: &Clearances,
    ) -> Eval {
        let lim = &self.cfg.joints;
        let jog = input.context.is_jog();
        let mut e = Eval {
            q: [0.0; JOINTS],
            v: [0.0; JOINTS],
            qd: [0.0; JOINTS],
            pose: self.pose_prev,
            stop: ReasonSet::EMPTY,
            scalable: ReasonSet::EMPTY,
            speed_ratio: 0.0,
            brake_margin: f64::INFINITY,
            clear: Clearances::NONE,
        };
        for j in 0..JOINTS {
            e.q[j] = if s >= 1.0 {
                input.q_request_rad[j]
            } else {
                self.q_prev[j] + s * d[j]
            };
            e.v[j] = (e.q[j] - self.q_prev[j]) / dt;
            e.qd[j] = s.min(1.0) * input.qd_request_rad_s[j];
            let lo = lim.min_rad[j] + lim.margin_rad[j];
            let hi = lim.max_rad[j] - lim.margin_rad[j];
            let inside = e.q[j] >= lo && e.q[j] <= hi;
            let no_further =
                jog && e.q[j] >= lo.min(self.q_prev[j]) && e.q[j] <= hi.max(self.q_prev[j]);
            e.stop
                .insert_if(!(inside || no_further), Reason::JointPositionLimit);
        }
        e.pose = kin.robot_from_tool(&e.q);
        if !pose_is_finite(&e.pose) {
            e.stop.insert(Reason::KinematicsFault);
            return e;
        }
        let p = e.pose.translation.vector;
        let limit = self.speed_limit(&input.context);
        let tcp = (p - self.pose_prev.translation.vector).norm() / dt;
        let wrist = (self.wrist_point(&e.pose) - self.wrist_point(&self.pose_prev)).norm() / dt;
        e.speed_ratio = tcp.max(wrist) / limit;
        e.scalable
            .insert_if(e.speed_ratio > 1.0 + SLACK, Reason::TcpSpeedLimit);
        let now = self.clearances(&p, geo);
        e.stop = e.stop.union(self.margins(&now, before).0);
        e.clear = now;

        let t_stop = (0..JOINTS)
            .map(|j| e.v[j].abs() / lim.max_acceleration_rad_s2[j])
            .fold(0.0, f64::max);
        if t_stop > 0.0 {
            let mut qb = e.q;
            for j in 0..JOINTS {
                qb[j] += e.v[j] * t_stop * 0.5;
            }
            let pb = kin.robot_from_tool(&qb);
            if !pose_is_finite(&pb) {
                e.stop.insert(Reason::KinematicsFault);
                return e;
            }
            let at_stop = self.clearances(&pb.translation.vector, geo);
            let (bad, margin) = self.margins(&at_stop, before);
            e.brake_margin = margin;
            e.scalable
                .insert_if(!bad.is_empty(), Reason::BrakingDistance);
        }
        e
    }

    /// The candidate for a motion request, or the reasons it must stop.
    pub(super) fn plan<K: ToolKinematics + ?Sized>(
        &self,
        input: &GateInput<'_>,
        dt: f64,
        kin: &K,
        geo: &Geometry<'_>,
        force_scale: f64,
    ) -> Result<Released, ReasonSet> {
        let lim = &self.cfg.joints;
        let mut d = [0.0; JOINTS];
        let mut stop = ReasonSet::EMPTY;
        for j in 0..JOINTS {
            d[j] = input.q_request_rad[j] - self.q_prev[j];
            let jump = self.cfg.setpoint_jump_factor * lim.max_velocity_rad_s[j];
            stop.insert_if(
                d[j].abs() > jump * dt || input.qd_request_rad_s[j].abs() > jump,
                Reason::SetpointJump,
            );
        }
        if !stop.is_empty() {
            return Err(stop);
        }

        // Analytic bounds on s from the joint velocity and acceleration limits. A step's
        // velocity is its chord's, `v = d / dt`: the mean over the step, the velocity at the
        // step's midpoint. The previous step's chord spans `v_prev_dt_s`, so the two
        // velocities are `(dt + v_prev_dt_s) / 2` apart in time, and that is the time the
        // acceleration limit acts over. With steps of one period this is `dt`; after a
        // skipped deadline (one step of 2 ms, then 1 ms) judging the change over `dt` alone
        // made a deceleration at 90 % of the limit look like 135 % of it: a protective stop
        // on every late wake-up in a braking phase (issue 12).
        let span = 0.5 * (dt + self.v_prev_dt_s);
        let mut scale_r = ReasonSet::EMPTY;
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for j in 0..JOINTS {
            let vmax = lim.max_velocity_rad_s[j];
            let a_dt = lim.max_acceleration_rad_s2[j] * span;
            let vp = self.v_prev[j];
            if d[j] != 0.0 {
                let s_v = vmax * dt / d[j].abs();
                if s_v < hi {
                    hi = s_v;
                    scale_r.insert(Reason::JointVelocityLimit);
                }
                let a = (vp - a_dt) * dt / d[j];
                let b = (vp + a_dt) * dt / d[j];
                let (l, h) = if d[j] > 0.0 { (a, b) } else { (b, a) };
                lo = lo.max(l);
                if h < hi {
                    hi = h;
                    scale_r.insert(Reason::JointAccelerationLimit);
                }
            } else if vp.abs() > a_dt * (1.0 + SLACK) {
                lo = f64::INFINITY;
            }
            let ff = input.qd_request_rad_s[j].abs();
            if ff > vmax && vmax / ff < hi {
                hi = vmax / ff;
                scale_r.insert(Reason::JointVelocityLimit);
            }
        }
        if force_scale < hi {
            hi = force_scale;
            scale_r.insert(Reason::CuttingForceHigh);
        }
        if hi < lo - SLACK {
            let mut r = scale_r;
            r.insert(Reason::JointAccelerationLimit);
            return Err(r);
        }
        let lo = lo.min(hi);

        let jog = input.context.is_jog();
        // Where the last released burr was: a burr beyond a limit may move no further out
        // ([`Gate::margins`]), and the braking search starts from it.
        let before = self.clearances(&self.pose_prev.translation.vector, geo);
        let e_hi = self.evaluate(hi, &d, input, dt, kin, geo, &before);
        if !e_hi.stop.is_empty() {
            return Err(e_hi.stop);
        }
        if e_hi.ok() {
            return Ok(self.released(e_hi, hi, scale_r));
        }
        scale_r = scale_r.union(e_hi.scalable);

        // Estimate the largest s for each scalable limit, then verify.
        let mut s = hi;
        if e_hi.scalable.contains(Reason::TcpSpeedLimit) && e_hi.speed_ratio.is_finite() {
            s = s.min(hi / e_hi.speed_ratio * (1.0 - 1e-6));
        }
        if e_hi.scalable.contains(Reason::BrakingDistance) {
            s = s.min(self.braking_scale(hi, &d, dt, kin, geo, &before, jog, e_hi.brake_margin));
        }
        let mut s = s.max(lo);
        // The tool speed is linear in s only to first order: refine the estimate from the
        // candidate's own ratio before falling back to bisection.
        for _ in 0..3 {
            let e = self.evaluate(s, &d, input, dt, kin, geo, &before);
            if e.ok() {
                return Ok(self.released(e, s, scale_r));
            }
            let only_speed =
                e.stop.is_empty() && e.scalable == [Reason::TcpSpeedLimit].into_iter().collect();
            if !only_speed || !e.speed_ratio.is_finite() || s <= lo {
                break;
            }
            s = (s / e.speed_ratio * (1.0 - 1e-6)).max(lo);
        }

        // Fallback: bisection between a feasible lower end and the infeasible estimate.
        let mut best = self.evaluate(lo, &d, input, dt, kin, geo, &before);
        if !best.ok() {
            return Err(scale_r.union(best.stop).union(best.scalable));
        }
        let (mut a, mut b) = (lo, s);
        for _ in 0..BISECTION_STEPS {
            let m = 0.5 * (a + b);
            let e = self.evaluate(m, &d, input, dt, kin, geo, &before);
            if e.ok() {
                a = m;
                best = e;
            } else {
                b = m;
            }
        }
        Ok(self.released(best, a, scale_r))
    }

    /// The largest scale whose braking end point keeps every geometric margin.
    ///
    /// The candidate `q⁻ + s d` and its braking end point `q⁻ + (s + k s²) d`,
    /// `k = T(1) / (2 dt)`, lie on one joint-space ray, so the search is for the first point
    /// `λ*` of the ray where the margin turns negative (false position with the Illinois
    /// correction, one forward kinematics per step, from `λ = 0` — the last released setpoint,
    /// inside — and the full request's braking end point, outside); then `s + k s² = λ*`.
    #[allow(clippy::too_many_arguments)]
    fn braking_scale<K: ToolKinematics + ?Sized>(
        &self,
        hi: f64,
        d: &Joints,
        dt: f64,
        kin: &K,
        geo: &Geometry<'_>,
        before: &Clearances,
        jog: bool,
        margin_hi: f64,
    ) -> f64 {
        let lim = &self.cfg.joints;
        let t1 = (0..JOINTS)
            .map(|j| (d[j] / dt).abs() / lim.max_acceleration_rad_s2[j])
            .fold(0.0, f64::max);
        let k = t1 / (2.0 * dt);
        let start = if jog {
            *before
        } else {
            self.clearances(&self.pose_prev.translation.vector, geo)
        };
        let (mut a, mut ma) = (0.0, self.margins(&start, &start).1);
        let (mut b, mut mb) = (hi + k * hi * hi, margin_hi);
        if !(ma >= 0.0 && mb < 0.0 && b > 0.0) {
            return 0.0;
        }
        let mut side = 0i8;
        for _ in 0..RAY_STEPS {
            let lam = (a + (b - a) * ma / (ma - mb)).clamp(a + 1e-3 * (b - a), b - 1e-3 * (b - a));
            let mut q = self.q_prev;
            for j in 0..JOINTS {
                q[j] += lam * d[j];
            }
            let pose = kin.robot_from_tool(&q);
            if !pose_is_finite(&pose) {
                break;
            }
            let m = self
                .margins(&self.clearances(&pose.translation.vector, geo), before)
                .1;
            if m >= 0.0 {
                (a, ma) = (lam, m);
                if side == 1 {
                    mb *= 0.5;
                }
                side = 1;
                if m < 1e-7 {
                    break;
                }
            } else {
                (b, mb) = (lam, m);
                if side == -1 {
                    ma *= 0.5;
                }
                side = -1;
            }
        }
        let lam = a * (1.0 - 1e-6);
        if k > 0.0 {
            (crate::geometry::sqrt(1.0 + 4.0 * k * lam) - 1.0) / (2.0 * k)
        } else {
            lam
        }
    }

    fn released(&self, e: Eval, s: f64, scale_reasons: ReasonSet) -> Released {
        let pass = s >= 1.0;
        let tol = self.cfg.cut_tolerance_m;
        Released {
            clearance: Some(e.clear.min()),
            within_cut: e.clear.plane >= -tol && e.clear.boundary >= -tol,
            q: e.q,
            v: e.v,
            qd: e.qd,
            pose: e.pose,
            drive: DriveState::Follow,
            outcome: if pass { Outcome::Pass } else { Outcome::Scale },
            scale: s.clamp(0.0, 1.0),
            scale_reasons: if pass {
                ReasonSet::EMPTY
            } else {
                scale_reasons
            },
        }
    }

    /// One step of the synchronised deceleration from the last released state: the velocity
    /// shrinks by what the limits allow over the time between this step's midpoint and the
    /// last one's, as in `plan`.
    fn brake(&self, dt: f64) -> (Joints, Joints) {
        let lim = &self.cfg.joints;
        let span = 0.5 * (dt + self.v_prev_dt_s);
        let t = (0..JOINTS)
            .map(|j| self.v_prev[j].abs() / lim.max_acceleration_rad_s2[j])
            .fold(0.0, f64::max);
        let f = if t <= span { 0.0 } else { 1.0 - span / t };
        let mut q = self.q_prev;
        let mut v = [0.0; JOINTS];
        for j in 0..JOINTS {
            v[j] = self.v_prev[j] * f;
            q[j] += v[j] * dt;
        }
        (q, v)
    }

    fn pose_of<K: ToolKinematics + ?Sized>(&self, q: &Joints, kin: &K) -> Isometry3<f64> {
        if *q == self.q_prev {
            return self.pose_prev;
        }
        let p = kin.robot_from_tool(q);
        if pose_is_finite(&p) {
            p
        } else {
            self.pose_prev
        }
    }

    /// Idle: brake to rest if still moving, then hold.
    pub(super) fn hold_step<K: ToolKinematics + ?Sized>(&self, dt: f64, kin: &K) -> Released {
        let (q, v) = self.brake(dt);
        let moving = v.iter().any(|x| *x != 0.0);
        Released {
            clearance: None,
            within_cut: false,
            q,
            v,
            qd: v,
            pose: self.pose_of(&q, kin),
            drive: if moving {
                DriveState::Follow
            } else {
                DriveState::Hold
            },
            outcome: Outcome::Hold,
            scale: 0.0,
            scale_reasons: ReasonSet::EMPTY,
        }
    }

    /// One cycle of the latched stop: the ramp, the hold, or power off.
    pub(super) fn stop_step<K: ToolKinematics + ?Sized>(&mut self, dt: f64, kin: &K) -> Released {
        let Some(mut s) = self.stop else {
            return self.hold_step(dt, kin);
        };
        s.elapsed_s += dt;
        let (q, v, drive) = if s.category == StopCategory::Cat0 || !s.braking {
            if s.category == StopCategory::Cat2 {
                (self.q_prev, [0.0; JOINTS], DriveState::Hold)
            } else {
                // Powered off: follow the measured arm so that power returns without a jump.
                let q = if self.measured_ok {
                    self.q_measured
                } else {
                    self.q_prev
                };
                (q, [0.0; JOINTS], DriveState::PowerOff)
            }
        } else {
            let (q, v) = self.brake(dt);
            let moving = v.iter().any(|x| *x != 0.0);
            s.braking = moving;
            let drive = match (moving, s.category) {
                (true, _) => DriveState::Follow,
                (false, StopCategory::Cat2) => DriveState::Hold,
                (false, _) => DriveState::PowerOff,
            };
            (q, v, drive)
        };
        self.stop = Some(s);
        Released {
            clearance: None,
            within_cut: false,
            q,
            v,
            qd: v,
            pose: self.pose_of(&q, kin),
            drive,
            outcome: Outcome::Stop(s.category),
            scale: 0.0,
            scale_reasons: ReasonSet::EMPTY,
        }
    }
}
