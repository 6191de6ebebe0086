//! Proposing the next setpoint: where each phase puts the tool after this cycle's step of
//! trajectory time, and the joints that reach it. Nothing is committed here: [`Exec::advance`]
//! does that once the gate has said how much of the step it released.

use safety::Joints;
use wire::Bone;

use super::moves::{joints_at, raised_pose, smoothstep, straight_pose};
use super::{Exec, Pending, Phase, Position, Request};
use crate::app::ControllerConfig;
use crate::app::job::PlannedBone;
use crate::kinematics::Puma560;
use crate::modes::Mode;
use crate::path::Cursor;

impl Exec {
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
                let pose = raised_pose(&from, &to, smoothstep(t_req / duration_s));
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
                let pose = straight_pose(&from, &target.robot_from_tool, u);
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
}
