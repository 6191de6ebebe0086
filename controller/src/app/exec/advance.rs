//! Committing a setpoint: the share of the proposed step the gate released moves the job along,
//! and a move or a bone that is complete hands over to the next.

use safety::Joints;
use wire::Bone;

use super::moves::transfer;
use super::{Exec, Pending, Phase};
use crate::app::ControllerConfig;
use crate::app::job::PlannedBone;
use crate::kinematics::Puma560;
use crate::path::Cursor;

impl Exec {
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
