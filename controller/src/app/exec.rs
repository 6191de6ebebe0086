//! Job execution: where the arm is along the job, and the setpoint it asks for next.
//!
//! A job runs its bones in order. For each: a synchronised joint move to the trajectory's start
//! joints ([`Phase::Transfer`]), then the planned trajectory ([`Phase::Follow`]). After a pause
//! that moved the arm off the path (a jog, a protective stop's braking), it first returns in a
//! straight line to the path ([`Phase::Rejoin`]). A trajectory replanned for a new registration
//! is joined at the start of the layer being cut, in the air: the burr first leaves the bone
//! along the plane's normal up to the layer's rapid height ([`Phase::Retreat`]), then a joint
//! move brings the arm to the joints the new trajectory was checked with there (joint 6's
//! winding included: a Cartesian move would take the nearest wrist solution, and the new
//! trajectory may spin the tool differently).
//!
//! Trajectory time advances by `dt · rate · scale`: `rate` is the pause ramp (a smooth 0 → 1
//! when running, 1 → 0 when pausing, so an operator's pause stops the arm on its path) and
//! `scale` is the gate's factor for this cycle. [`Exec::request`] proposes the next setpoint;
//! [`Exec::advance`] commits it once the gate has said how much of it was released.
//! Allocation-free.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use safety::{Gate, Joints};
use wire::Bone;

use super::ControllerConfig;
use super::job::PlannedBone;
use crate::kinematics::{IkOptions, Puma560};
use crate::modes::Mode;
use crate::path::{Cursor, JointMove};

/// Smallest distance from the path that needs a rejoin move, m.
const REJOIN_EPS_M: f64 = 2e-5;
/// Smallest orientation error from the path that needs a rejoin move, rad.
const REJOIN_EPS_RAD: f64 = 2e-4;

/// Where the job is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Phase {
    /// No job.
    #[default]
    None,
    /// Joint move to `bone`'s trajectory at `s`: its start, or a layer's start after a
    /// replanning.
    Transfer {
        /// The bone.
        bone: Bone,
        /// The move.
        mv: JointMove,
        /// Time along it, s.
        t: f64,
        /// Trajectory time the move leads to, s.
        s: f64,
        /// The trajectory's tracked joints there (the move's end).
        to: Joints,
    },
    /// Out of the bone along the plane's normal, orientation kept, before a [`Phase::Transfer`]
    /// to `bone`'s trajectory at `s`.
    Retreat {
        /// The bone.
        bone: Bone,
        /// The pose the move starts from.
        from: Isometry3<f64>,
        /// The pose it ends at: `from` raised to the layer's rapid height.
        to: Isometry3<f64>,
        /// Time along the move, s.
        t: f64,
        /// Its duration, s.
        duration_s: f64,
        /// Trajectory time the transfer after it leads to, s.
        s: f64,
        /// The trajectory's tracked joints there.
        q_to: Joints,
    },
    /// Following `bone`'s trajectory.
    Follow {
        /// The bone.
        bone: Bone,
        /// Trajectory time, s.
        s: f64,
        /// Sampling cursor.
        cursor: Cursor,
    },
    /// Straight back to `bone`'s trajectory at `s`.
    Rejoin {
        /// The bone.
        bone: Bone,
        /// The pose the move starts from.
        from: Isometry3<f64>,
        /// Trajectory time it rejoins at.
        s: f64,
        /// Time along the move, s.
        t: f64,
        /// Its duration, s.
        duration_s: f64,
    },
    /// Every bone done.
    Done,
}

/// Where the tool is along the job, for logs and the jog's plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Position {
    /// The bone.
    pub bone: Bone,
    /// Plane index.
    pub plane: usize,
    /// Layer index.
    pub layer: usize,
    /// Pass index.
    pub pass: usize,
    /// Segment kind (`"transfer"`, `"rejoin"`, or the path segment's).
    pub segment: &'static str,
}

/// The setpoint the job asks for this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    /// Joint setpoint, rad.
    pub q_rad: Joints,
    /// Joint velocity feed-forward, rad/s.
    pub qd_rad_s: Joints,
    /// The bone it works on.
    pub bone: Bone,
    /// The plane whose constraint applies, when in material.
    pub plane: Option<usize>,
    /// The move goes through bone (the active constraint applies).
    pub in_material: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Pending {
    None,
    Transfer { t: f64 },
    Follow { s: f64, cursor: Cursor },
    Rejoin { t: f64 },
    Retreat { t: f64 },
}

/// The execution state. See the module documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exec {
    phase: Phase,
    ramp: f64,
    pending: Pending,
    position: Option<Position>,
}

impl Default for Exec {
    fn default() -> Self {
        Exec {
            phase: Phase::None,
            ramp: 0.0,
            pending: Pending::None,
            position: None,
        }
    }
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

impl Exec {
    /// The phase.
    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    /// Where the tool is along the job (`None` before the first request).
    pub fn position(&self) -> Option<Position> {
        self.position
    }

    /// `(bone, plane, layer, pass)` of the path being followed.
    pub fn progress(&self) -> Option<(Bone, usize, usize, usize)> {
        self.position.map(|p| (p.bone, p.plane, p.layer, p.pass))
    }

    /// True while the arm moves under the job: executing with a phase, or still ramping down
    /// after a pause.
    pub fn moving(&self, mode: Mode) -> bool {
        let has_phase = !matches!(self.phase, Phase::None | Phase::Done);
        match mode {
            Mode::Executing => has_phase,
            Mode::Paused => has_phase && self.ramp > 0.0,
            Mode::Boot
            | Mode::Idle
            | Mode::Ready
            | Mode::Done
            | Mode::Jog
            | Mode::ProtectiveStop
            | Mode::Fault
            | Mode::ShuttingDown => false,
        }
    }

    /// Starts the job on `bone` from the arm's joints `q_now`.
    pub fn start(
        &mut self,
        bone: Bone,
        p: &PlannedBone,
        q_now: &Joints,
        arm: &Puma560,
        cfg: &ControllerConfig,
    ) {
        self.phase = transfer(bone, q_now, 0.0, &p.trajectory.start_joints(), arm, cfg);
        self.ramp = 0.0;
        self.pending = Pending::None;
    }

    /// Stops following at once (a registration hazard): the loop asks the gate to hold, which
    /// brakes the arm where it is instead of finishing the ramp along a path it can no longer
    /// trust.
    pub fn halt(&mut self) {
        self.ramp = 0.0;
        self.pending = Pending::None;
    }

    /// After a protective stop's reset: the next resume ramps up from rest.
    pub fn after_stop(&mut self) {
        self.ramp = 0.0;
        self.pending = Pending::None;
    }

    /// A new trajectory for `bone` was put in use (a new registration, accepted while the arm
    /// waits at `pose_now`, joints `q_now`): continue it from the start of the layer being
    /// cut, cutting air where the old one already removed bone. Mid-transfer, the transfer
    /// leads to the new start instead.
    pub fn retarget(
        &mut self,
        bone: Bone,
        p: &PlannedBone,
        pose_now: &Isometry3<f64>,
        q_now: &Joints,
        arm: &Puma560,
        cfg: &ControllerConfig,
    ) {
        let on_bone = match self.phase {
            Phase::Transfer { bone: b, .. }
            | Phase::Follow { bone: b, .. }
            | Phase::Rejoin { bone: b, .. }
            | Phase::Retreat { bone: b, .. } => b == bone,
            Phase::None | Phase::Done => false,
        };
        if !on_bone {
            return;
        }
        let to_start = matches!(self.phase, Phase::Transfer { s, .. } if s == 0.0);
        let (plane, layer) = match self.position {
            Some(pos) if !to_start => (pos.plane, pos.layer),
            _ => {
                let start = p.trajectory.start_joints();
                self.phase = transfer(bone, q_now, 0.0, &start, arm, cfg);
                self.pending = Pending::None;
                return;
            }
        };
        let segments = p.trajectory.segments();
        let Some(first) = segments
            .iter()
            .find(|g| g.plane == plane && g.layer == layer)
            .or_else(|| segments.first())
        else {
            return;
        };
        let (s, q_to) = (first.t0_s, first.start_joints);
        self.pending = Pending::None;
        self.phase = match retreat_to(p, first.plane, first.layer, pose_now) {
            Some(to) => {
                let d = (to.translation.vector - pose_now.translation.vector).norm();
                Phase::Retreat {
                    bone,
                    from: *pose_now,
                    to,
                    t: 0.0,
                    duration_s: rejoin_duration_s(d, 0.0, cfg),
                    s,
                    q_to,
                }
            }
            None => transfer(bone, q_now, s, &q_to, arm, cfg),
        };
    }

    /// Resuming: if the arm is off the path, return to it first.
    pub fn resume(
        &mut self,
        gate: &Gate,
        active: &[Option<Box<PlannedBone>>; 2],
        arm: &Puma560,
        cfg: &ControllerConfig,
    ) {
        self.ramp = 0.0;
        let pose = *gate.released_pose();
        match self.phase {
            Phase::Transfer { bone, s, to, .. } => {
                // Restart the joint move from where the arm is now.
                self.phase = transfer(bone, gate.released_q(), s, &to, arm, cfg);
            }
            Phase::Retreat {
                bone, to, s, q_to, ..
            } => {
                let d = (to.translation.vector - pose.translation.vector).norm();
                self.phase = Phase::Retreat {
                    bone,
                    from: pose,
                    to,
                    t: 0.0,
                    duration_s: rejoin_duration_s(d, 0.0, cfg),
                    s,
                    q_to,
                };
            }
            Phase::Follow { bone, s, .. } | Phase::Rejoin { bone, s, .. } => {
                let Some(p) = active[bone.index()].as_deref() else {
                    return;
                };
                let target = p
                    .trajectory
                    .sample(&mut Cursor::default(), s)
                    .robot_from_tool;
                let d = (target.translation.vector - pose.translation.vector).norm();
                let a = target.rotation.angle_to(&pose.rotation);
                if d < REJOIN_EPS_M && a < REJOIN_EPS_RAD {
                    self.phase = Phase::Follow {
                        bone,
                        s,
                        cursor: Cursor::default(),
                    };
                } else {
                    self.phase = Phase::Rejoin {
                        bone,
                        from: pose,
                        s,
                        t: 0.0,
                        duration_s: rejoin_duration_s(d, a, cfg),
                    };
                }
            }
            Phase::None | Phase::Done => {}
        }
        self.pending = Pending::None;
    }

    fn rate(&mut self, mode: Mode, dt_s: f64, cfg: &ControllerConfig) -> f64 {
        let step = dt_s / cfg.pause_ramp_s.max(1e-3);
        self.ramp = if mode == Mode::Executing {
            (self.ramp + step).min(1.0)
        } else {
            (self.ramp - step).max(0.0)
        };
        smoothstep(self.ramp)
    }

    /// The setpoint the job asks for this cycle, or `None` when no joint solution reaches
    /// the path's target (the loop then pauses).
    pub fn request(
        &mut self,
        mode: Mode,
        dt_s: f64,
        active: &[Option<Box<PlannedBone>>; 2],
        arm: &Puma560,
        q_now: &Joints,
        cfg: &ControllerConfig,
    ) -> Option<Request> {
        let rate = self.rate(mode, dt_s, cfg);
        let inv_dt = if dt_s > 0.0 { 1.0 / dt_s } else { 0.0 };
        let qd_of = |q: &Joints| core::array::from_fn(|j| (q[j] - q_now[j]) * inv_dt);
        match self.phase {
            Phase::None | Phase::Done => None,
            Phase::Transfer { bone, mv, t, s, .. } => {
                let t_req = t + dt_s * rate;
                let (q, _) = mv.sample(t_req);
                self.pending = Pending::Transfer { t: t_req };
                // Where it leads: the start, or the layer a replanned trajectory is joined at.
                let (plane, layer) =
                    active[bone.index()]
                        .as_deref()
                        .filter(|_| s > 0.0)
                        .map_or((0, 0), |p| {
                            let g = p.trajectory.sample(&mut Cursor::default(), s);
                            (g.plane, g.layer)
                        });
                self.position = Some(Position {
                    bone,
                    plane,
                    layer,
                    pass: 0,
                    segment: "transfer",
                });
                Some(Request {
                    q_rad: q,
                    qd_rad_s: qd_of(&q),
                    bone,
                    plane: None,
                    in_material: false,
                })
            }
            Phase::Follow { bone, s, cursor } => {
                let p = active[bone.index()].as_deref()?;
                let mut cursor = cursor;
                let s_req = s + dt_s * rate;
                let sample = p.trajectory.sample(&mut cursor, s_req);
                let q = joints_at(arm, p, &sample.robot_from_tool, q_now, cfg)?;
                self.pending = Pending::Follow { s: s_req, cursor };
                self.position = Some(Position {
                    bone,
                    plane: sample.plane,
                    layer: sample.layer,
                    pass: sample.pass,
                    segment: sample.kind.name(),
                });
                Some(Request {
                    q_rad: q,
                    qd_rad_s: qd_of(&q),
                    bone,
                    plane: Some(sample.plane),
                    in_material: sample.kind.in_material(),
                })
            }
            Phase::Retreat {
                bone,
                from,
                to,
                t,
                duration_s,
                s,
                ..
            } => {
                let p = active[bone.index()].as_deref()?;
                let target = p.trajectory.sample(&mut Cursor::default(), s);
                let t_req = t + dt_s * rate;
                let u = smoothstep(t_req / duration_s);
                let pos = from.translation.vector.lerp(&to.translation.vector, u);
                let pose = Isometry3::from_parts(Translation3::from(pos), from.rotation);
                let q = joints_at(arm, p, &pose, q_now, cfg)?;
                self.pending = Pending::Retreat { t: t_req };
                // Out through the kerf the old trajectory cut: the plane's constraint applies.
                Some(self.straight_request(bone, &target, "retreat", true, q, qd_of(&q)))
            }
            Phase::Rejoin {
                bone,
                from,
                s,
                t,
                duration_s,
            } => {
                let p = active[bone.index()].as_deref()?;
                let target = p.trajectory.sample(&mut Cursor::default(), s);
                let t_req = t + dt_s * rate;
                let u = smoothstep(t_req / duration_s);
                let pos = from
                    .translation
                    .vector
                    .lerp(&target.robot_from_tool.translation.vector, u);
                let rot: UnitQuaternion<f64> = from
                    .rotation
                    .try_slerp(&target.robot_from_tool.rotation, u, 1e-9)
                    .unwrap_or(target.robot_from_tool.rotation);
                let pose = Isometry3::from_parts(Translation3::from(pos), rot);
                let q = joints_at(arm, p, &pose, q_now, cfg)?;
                self.pending = Pending::Rejoin { t: t_req };
                let in_material = target.kind.in_material();
                Some(self.straight_request(bone, &target, "rejoin", in_material, q, qd_of(&q)))
            }
        }
    }

    /// The request of a straight move off the path (a rejoin, a retreat) towards `target`,
    /// and the position it reports.
    fn straight_request(
        &mut self,
        bone: Bone,
        target: &crate::path::Sample,
        segment: &'static str,
        in_material: bool,
        q_rad: Joints,
        qd_rad_s: Joints,
    ) -> Request {
        self.position = Some(Position {
            bone,
            plane: target.plane,
            layer: target.layer,
            pass: target.pass,
            segment,
        });
        Request {
            q_rad,
            qd_rad_s,
            bone,
            plane: Some(target.plane),
            in_material,
        }
    }

    /// Commits the last request, of which the gate released the share `scale`. Returns true
    /// when the job's last bone has just finished.
    pub fn advance(
        &mut self,
        scale: f64,
        q_now: &Joints,
        active: &[Option<Box<PlannedBone>>; 2],
        order: &[Bone],
        arm: &Puma560,
        cfg: &ControllerConfig,
    ) -> bool {
        let scale = if scale.is_finite() {
            scale.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let pending = core::mem::replace(&mut self.pending, Pending::None);
        match (self.phase, pending) {
            (
                Phase::Transfer {
                    bone, mv, t, s, to, ..
                },
                Pending::Transfer { t: t_req },
            ) => {
                let t = t + scale * (t_req - t);
                if t >= mv.duration_s() {
                    self.phase = Phase::Follow {
                        bone,
                        s,
                        cursor: Cursor::default(),
                    };
                } else {
                    self.phase = Phase::Transfer { bone, mv, t, s, to };
                }
            }
            (
                Phase::Retreat {
                    bone,
                    from,
                    to,
                    t,
                    duration_s,
                    s,
                    q_to,
                },
                Pending::Retreat { t: t_req },
            ) => {
                let t = t + scale * (t_req - t);
                self.phase = if t >= duration_s {
                    transfer(bone, q_now, s, &q_to, arm, cfg)
                } else {
                    Phase::Retreat {
                        bone,
                        from,
                        to,
                        t,
                        duration_s,
                        s,
                        q_to,
                    }
                };
            }
            (Phase::Follow { bone, s, .. }, Pending::Follow { s: s_req, cursor }) => {
                let s = s + scale * (s_req - s);
                let Some(p) = active[bone.index()].as_deref() else {
                    return false;
                };
                if s >= p.trajectory.duration_s() {
                    return self.next_bone(bone, q_now, active, order, arm, cfg);
                }
                self.phase = Phase::Follow { bone, s, cursor };
            }
            (
                Phase::Rejoin {
                    bone,
                    from,
                    s,
                    t,
                    duration_s,
                },
                Pending::Rejoin { t: t_req },
            ) => {
                let t = t + scale * (t_req - t);
                self.phase = if t >= duration_s {
                    Phase::Follow {
                        bone,
                        s,
                        cursor: Cursor::default(),
                    }
                } else {
                    Phase::Rejoin {
                        bone,
                        from,
                        s,
                        t,
                        duration_s,
                    }
                };
            }
            // A phase with a request of another kind, or none: nothing to commit.
            (
                Phase::None
                | Phase::Done
                | Phase::Transfer { .. }
                | Phase::Retreat { .. }
                | Phase::Follow { .. }
                | Phase::Rejoin { .. },
                Pending::None
                | Pending::Transfer { .. }
                | Pending::Follow { .. }
                | Pending::Rejoin { .. }
                | Pending::Retreat { .. },
            ) => {}
        }
        false
    }

    fn next_bone(
        &mut self,
        done: Bone,
        q_now: &Joints,
        active: &[Option<Box<PlannedBone>>; 2],
        order: &[Bone],
        arm: &Puma560,
        cfg: &ControllerConfig,
    ) -> bool {
        let next = order
            .iter()
            .skip_while(|b| **b != done)
            .nth(1)
            .and_then(|b| active[b.index()].as_deref().map(|p| (*b, p)));
        match next {
            Some((bone, p)) => {
                self.phase = transfer(bone, q_now, 0.0, &p.trajectory.start_joints(), arm, cfg);
                false
            }
            None => {
                self.phase = Phase::Done;
                self.position = None;
                true
            }
        }
    }
}

/// The joints reaching `pose` nearest `q_now`, in the trajectory's arm configuration (its
/// path, or a straight move off it).
fn joints_at(
    arm: &Puma560,
    p: &PlannedBone,
    pose: &Isometry3<f64>,
    q_now: &Joints,
    cfg: &ControllerConfig,
) -> Option<Joints> {
    let opts = IkOptions {
        config: Some(p.trajectory.config()),
        ..cfg.ik
    };
    arm.ik_nearest(pose, q_now, &opts).ok().map(|s| s.q_rad)
}

/// A joint move from `q_now` to `to`, the tracked joints of `bone`'s trajectory at `s`.
fn transfer(
    bone: Bone,
    q_now: &Joints,
    s: f64,
    to: &Joints,
    arm: &Puma560,
    cfg: &ControllerConfig,
) -> Phase {
    Phase::Transfer {
        bone,
        mv: JointMove::new(q_now, to, arm.limits(), cfg.transfer_fraction),
        t: 0.0,
        s,
        to: *to,
    }
}

/// A straight move's duration over `d` metres and `a` radians (smoothstep timing peaks at
/// 1.5× the mean speed).
fn rejoin_duration_s(d: f64, a: f64, cfg: &ControllerConfig) -> f64 {
    (d / cfg.rejoin_speed_m_s)
        .max(a / cfg.rejoin_angular_speed_rad_s)
        .max(cfg.rejoin_min_s)
        * 1.5
}

/// Where the burr at `pose_now` leaves the bone before joining `plane`'s `layer` of a new
/// trajectory: raised along the plane's normal to the layer's rapid height, its orientation
/// kept. `None` when it is there already (in the air above the layer).
fn retreat_to(
    p: &PlannedBone,
    plane: usize,
    layer: usize,
    pose_now: &Isometry3<f64>,
) -> Option<Isometry3<f64>> {
    let pl = p.trajectory.planes_robot().get(plane)?;
    let n = pl.normal.into_inner();
    let h = |x: &nalgebra::Point3<f64>| (x - pl.point).dot(&n);
    let layer_segments = || {
        p.trajectory
            .segments()
            .iter()
            .filter(move |g| g.plane == plane && g.layer == layer)
    };
    let height_of = |kinds: &[crate::path::SegmentKind]| {
        layer_segments()
            .filter(|g| kinds.contains(&g.kind))
            .flat_map(|g| [h(&g.from), h(&g.to)])
            .fold(None, |m: Option<(f64, f64)>, v| {
                Some(m.map_or((v, v), |(lo, hi)| (lo.min(v), hi.max(v))))
            })
    };
    use crate::path::SegmentKind as K;
    let (_, cut_hi) = height_of(&[K::Cut])?;
    // The approaches descend from the layer's rapid height (the transits into a plane may
    // come from much higher).
    let (rapid_lo, rapid_hi) = height_of(&[K::Approach]).or_else(|| height_of(&[K::Rapid]))?;
    // The air side of the plane: where the rapids are, against the cuts.
    let up = if rapid_hi > cut_hi { 1.0 } else { -1.0 };
    let rapid = if up > 0.0 { rapid_hi } else { rapid_lo };
    let now = h(&pose_now.translation.vector.into());
    let rise = (rapid - now) * up;
    (rise > 1e-4).then(|| {
        Isometry3::from_parts(
            Translation3::from(pose_now.translation.vector + n * (rapid - now)),
            pose_now.rotation,
        )
    })
}
