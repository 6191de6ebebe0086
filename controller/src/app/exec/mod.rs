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
//!
//! The pieces: the data ([`Phase`], [`Position`], [`Request`]: `phase`), the pause ramp
//! (`ramp`), the moves off the path as pure functions (`moves`), proposing a setpoint
//! (`request`) and committing it (`advance`); this file holds the state and the operator's
//! transitions (start, halt, retarget, resume).

mod advance;
mod moves;
mod phase;
mod ramp;
mod request;

use nalgebra::Isometry3;
use safety::{Gate, Joints};
use wire::Bone;

use super::ControllerConfig;
use super::job::PlannedBone;
use crate::kinematics::Puma560;
use crate::modes::Mode;
use crate::path::Cursor;
use moves::{rejoin_duration_s, retreat_to, transfer};
pub use phase::{Phase, Position, Request};
use ramp::PauseRamp;

/// Smallest distance from the path that needs a rejoin move, m: what separates an arm the job
/// paused on its path (there to rounding) from one a stop braked along its joint-space chord
/// past the point where the job's clock stopped. Resumed without a rejoin, the path restarts
/// from that point, behind the arm: a step of up to this distance in the first cycle from rest,
/// which the gate can only release in part, and the arm, chasing the path as it ramps up, then
/// cannot stop where it must (`joint_acceleration_limit`). At 20 µm, the threshold before, the
/// serial rehearsal stopped on every resume after short stops until the braking had added up
/// to more than that.
const REJOIN_EPS_M: f64 = 1e-7;
/// Smallest orientation error from the path that needs a rejoin move, rad (see
/// [`REJOIN_EPS_M`]).
const REJOIN_EPS_RAD: f64 = 1e-6;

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
    ramp: PauseRamp,
    pending: Pending,
    position: Option<Position>,
}

impl Default for Exec {
    fn default() -> Self {
        Exec {
            phase: Phase::None,
            ramp: PauseRamp::default(),
            pending: Pending::None,
            position: None,
        }
    }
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
            Mode::Paused => has_phase && self.ramp.is_up(),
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
        self.ramp.reset();
        self.pending = Pending::None;
    }

    /// Stops following at once (a registration hazard): the loop asks the gate to hold, which
    /// brakes the arm where it is instead of finishing the ramp along a path it can no longer
    /// trust.
    pub fn halt(&mut self) {
        self.ramp.reset();
        self.pending = Pending::None;
    }

    /// After a protective stop's reset: the next resume ramps up from rest.
    pub fn after_stop(&mut self) {
        self.ramp.reset();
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
        self.ramp.reset();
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

    /// This cycle's pause-ramp rate: up while executing, down otherwise.
    fn rate(&mut self, mode: Mode, dt_s: f64, cfg: &ControllerConfig) -> f64 {
        self.ramp
            .step(mode == Mode::Executing, dt_s, cfg.pause_ramp_s)
    }
}

/// The tibia's plan, planned at its default placement, and the arm and configuration it is
/// cut with: what the pieces' tests run on.
#[cfg(test)]
mod fixture {
    use super::*;
    use crate::app::{BonePlan, Wiring, plan_bone};

    pub(super) fn tibia() -> (PlannedBone, Puma560, ControllerConfig) {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/plans/tibia.toml");
        let plan = BonePlan::load(file.as_ref(), registration::io::read_model_points).unwrap();
        let planned = plan_bone(
            &plan,
            &Puma560::corke(),
            &plan.plan.default_robot_from_ct,
            1,
        );
        let w = Wiring::for_plans(&[plan], 1000.0).unwrap();
        (planned.unwrap(), w.arm, w.config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(
        e: &mut Exec,
        mode: Mode,
        cycles: usize,
        active: &[Option<Box<PlannedBone>>; 2],
        q: &mut Joints,
        arm: &Puma560,
        cfg: &ControllerConfig,
    ) {
        for _ in 0..cycles {
            if let Some(r) = e.request(mode, 1e-3, active, arm, q, cfg) {
                *q = r.q_rad;
            }
            e.advance(1.0, q, active, &[Bone::Tibia], arm, cfg);
        }
    }

    #[test]
    fn a_job_moves_to_the_trajectorys_start_then_follows_it_and_a_pause_ramps_it_down() {
        let (p, arm, cfg) = super::fixture::tibia();
        let start = p.trajectory.start_joints();
        let mut active = [None, None];
        active[Bone::Tibia.index()] = Some(Box::new(p));
        let p = active[Bone::Tibia.index()].as_deref().unwrap();

        let mut e = Exec::default();
        assert!(!e.moving(Mode::Executing), "no job yet");
        let mut q = start;
        q[0] += 0.02;
        e.start(Bone::Tibia, p, &q, &arm, &cfg);
        assert!(matches!(e.phase(), Phase::Transfer { s, .. } if *s == 0.0));
        assert!(e.moving(Mode::Executing));
        assert!(
            !e.moving(Mode::Paused),
            "at rest: a pause has nothing to ramp down"
        );

        run(&mut e, Mode::Executing, 1, &active, &mut q, &arm, &cfg);
        assert_eq!(e.position().map(|p| p.segment), Some("transfer"));
        let mut cycles = 0;
        while matches!(e.phase(), Phase::Transfer { .. }) && cycles < 60_000 {
            run(&mut e, Mode::Executing, 1, &active, &mut q, &arm, &cfg);
            cycles += 1;
        }
        assert!(matches!(e.phase(), Phase::Follow { .. }), "{:?}", e.phase());
        let moved = q
            .iter()
            .zip(&start)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(moved < 1e-9, "at the start joints: {moved}");

        run(&mut e, Mode::Executing, 500, &active, &mut q, &arm, &cfg);
        let Phase::Follow { s: s_run, .. } = *e.phase() else {
            panic!("{:?}", e.phase())
        };
        assert!(s_run > 0.0);
        // An operator's pause: the ramp comes down over `pause_ramp_s` and the job stops on
        // its path.
        run(&mut e, Mode::Paused, 10, &active, &mut q, &arm, &cfg);
        assert!(e.moving(Mode::Paused), "still ramping down");
        let ramp_cycles = (cfg.pause_ramp_s / 1e-3).ceil() as usize;
        run(
            &mut e,
            Mode::Paused,
            ramp_cycles,
            &active,
            &mut q,
            &arm,
            &cfg,
        );
        assert!(!e.moving(Mode::Paused));
        let Phase::Follow { s: s_paused, .. } = *e.phase() else {
            panic!("{:?}", e.phase())
        };
        assert!(s_paused > s_run && s_paused < s_run + cfg.pause_ramp_s);
        run(&mut e, Mode::Paused, 100, &active, &mut q, &arm, &cfg);
        assert!(
            matches!(*e.phase(), Phase::Follow { s, .. } if s == s_paused),
            "at rest"
        );
    }
}
