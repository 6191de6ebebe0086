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
        match (&mut self.phase, pending) {
            (Phase::Transfer { bone, mv, t, s, .. }, Pending::Transfer { t: t_req }) => {
                *t = released(*t, t_req, scale);
                if *t >= mv.duration_s() {
                    self.phase = Phase::Follow {
                        bone: *bone,
                        s: *s,
                        cursor: Cursor::default(),
                    };
                }
            }
            (
                Phase::Retreat {
                    bone,
                    t,
                    duration_s,
                    s,
                    q_to,
                    ..
                },
                Pending::Retreat { t: t_req },
            ) => {
                *t = released(*t, t_req, scale);
                if *t >= *duration_s {
                    self.phase = transfer(*bone, q_now, *s, q_to, arm, cfg);
                }
            }
            (
                Phase::Follow { bone, s, cursor },
                Pending::Follow {
                    s: s_req,
                    cursor: c_req,
                },
            ) => {
                let (bone, s_new) = (*bone, released(*s, s_req, scale));
                let Some(p) = active[bone.index()].as_deref() else {
                    return false;
                };
                if s_new >= p.trajectory.duration_s() {
                    return self.next_bone(bone, q_now, active, order, arm, cfg);
                }
                (*s, *cursor) = (s_new, c_req);
            }
            (
                Phase::Rejoin {
                    bone,
                    s,
                    t,
                    duration_s,
                    ..
                },
                Pending::Rejoin { t: t_req },
            ) => {
                *t = released(*t, t_req, scale);
                if *t >= *duration_s {
                    self.phase = Phase::Follow {
                        bone: *bone,
                        s: *s,
                        cursor: Cursor::default(),
                    };
                }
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

/// Where a move's clock stands once the gate released the share `scale` of the step from `t`
/// to `t_req` (0: none of it, 1: all of it).
fn released(t: f64, t_req: f64, scale: f64) -> f64 {
    t + scale * (t_req - t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_released_share_of_a_step_moves_the_clock_that_far() {
        assert_eq!(released(2.0, 2.5, 0.0), 2.0);
        assert_eq!(released(2.0, 2.5, 1.0), 2.5);
        assert_eq!(released(2.0, 2.5, 0.5), 2.25);
    }
}
