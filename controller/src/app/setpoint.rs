//! Steps 4–6 of the cycle: the next setpoint, the safety gate, the backend.
//!
//! - [`job_setpoint`]: executing (or ramping down a pause), the trajectory sample and its IK,
//!   and the gate's context for it ([`move_context`]: a move through material without its
//!   constraint is never a rapid);
//! - `Controller::jog_setpoint`: in Jog, the admittance law, its IK, and the joint step shaped
//!   for the gate (`jog_shape`);
//! - otherwise hold;
//! - the gate's `GatedCommand` goes to the backend, and the decision back into the modes: a
//!   latched stop under its own reason ([`stop_cause`]), a pause for a failed IK, or the job's
//!   progress.

use safety::{
    CutConstraint, Decision, GateInput, JogInput, JogStatus, Joints, MotionContext, Outcome,
    Reason, RegistrationStatus,
};
use wire::Bone;

use super::Controller;
use super::ControllerConfig;
use super::exec::Exec;
use super::job::PlannedBone;
use super::jog_shape::shape_jog_step;
use crate::hw::{ErrorCode, RobotBackend};
use crate::kinematics::Puma560;
use crate::modes::{Event, HardwareFault, JogMode, LoopPause, Mode, StopReason};
use crate::telemetry::Note;

/// What the loop asks the gate for this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Setpoint<'a> {
    /// Joint setpoint, rad.
    pub q_rad: Joints,
    /// Its velocity feed-forward, rad/s.
    pub qd_rad_s: Joints,
    /// What the arm is doing, for the gate.
    pub context: MotionContext<'a>,
    /// The bone whose registration the gate checks (`None`: the job's bone in progress, when
    /// standing still).
    pub bone: Option<Bone>,
    /// The job's next pose had no IK solution (the loop pauses; the gate holds).
    pub ik_failed: bool,
}

impl Setpoint<'_> {
    /// Hold where the gate last released the arm.
    pub fn hold(q_released: Joints) -> Self {
        Setpoint {
            q_rad: q_released,
            qd_rad_s: [0.0; 6],
            context: MotionContext::Idle,
            bone: None,
            ik_failed: false,
        }
    }
}

/// The gate's context for an automatic move: through material under its constraint, through
/// material without one (the gate stops: `constraint_missing`), or a rapid.
pub(super) fn move_context(
    in_material: bool,
    constraint: Option<&CutConstraint>,
) -> MotionContext<'_> {
    match (in_material, constraint) {
        (true, Some(c)) => MotionContext::Cutting(c),
        (true, None) => MotionContext::CuttingUnconstrained,
        (false, _) => MotionContext::Rapid,
    }
}

/// The gate's jog mode for the operator's: in-plane jog without a plane is translation only.
pub(super) fn jog_safety_mode(mode: JogMode, plane: Option<&CutConstraint>) -> safety::JogMode<'_> {
    match (mode, plane) {
        (JogMode::Free, _) => safety::JogMode::Free,
        (JogMode::Translation, _) | (JogMode::InPlane, None) => safety::JogMode::TranslationOnly,
        (JogMode::InPlane, Some(c)) => safety::JogMode::InPlane(c),
    }
}

/// The reason a stop decision is a protective stop under: its first reason, but the start-up
/// latch (drives off until powered) and the shutdown's own stop are not protective stops —
/// another reason active with them (an e-stop while the drives are off) is.
pub(super) fn stop_cause(d: &Decision) -> Option<Reason> {
    match d.first {
        Some(Reason::StartUp | Reason::Shutdown) => d
            .active
            .iter()
            .find(|r| !matches!(r, Reason::StartUp | Reason::Shutdown)),
        first => first,
    }
}

/// Executing (or a pause ramping down): the trajectory's sample, through IK, with the gate's
/// context for it.
pub(super) fn job_setpoint<'a>(
    exec: &mut Exec,
    mode: Mode,
    dt_s: f64,
    active: &'a [Option<Box<PlannedBone>>; 2],
    arm: &Puma560,
    q_released: &Joints,
    cfg: &ControllerConfig,
) -> Setpoint<'a> {
    let Some(r) = exec.request(mode, dt_s, active, arm, q_released, cfg) else {
        return Setpoint {
            ik_failed: true,
            ..Setpoint::hold(*q_released)
        };
    };
    let constraint = r.plane.filter(|_| r.in_material).and_then(|k| {
        active[r.bone.index()]
            .as_deref()
            .and_then(|p| p.constraints.get(k))
    });
    Setpoint {
        q_rad: r.q_rad,
        qd_rad_s: r.qd_rad_s,
        context: move_context(r.in_material, constraint),
        bone: Some(r.bone),
        ik_failed: false,
    }
}

impl Controller {
    /// Steps 4–6: the setpoint, the gate, the backend, and the decision's consequences.
    pub(super) fn setpoint_gate_command<R: RobotBackend>(
        &mut self,
        now_ns: u64,
        dt_s: f64,
        overrun_streak: u32,
        robot: &mut R,
    ) -> Decision {
        let mode = self.modes.mode();
        // The jog's bone outlives the jog only into the stop it ended in, until the reset.
        if !matches!(mode, Mode::Jog | Mode::ProtectiveStop | Mode::Fault) {
            self.jog_bone = None;
        }
        let q_released = *self.gate.released_q();
        // In-plane jog's constraint: a copy (heapless, no allocation) the setpoint borrows.
        let jog_constraint: Option<CutConstraint> = if mode == Mode::Jog {
            self.jog_plane().cloned()
        } else {
            None
        };
        let sp = if matches!(mode, Mode::Executing | Mode::Paused) && self.exec.moving(mode) {
            let (exec, active) = (&mut self.exec, &self.active);
            job_setpoint(exec, mode, dt_s, active, &self.arm, &q_released, &self.cfg)
        } else if mode == Mode::Jog {
            self.jog_setpoint(now_ns, dt_s, &q_released, jog_constraint.as_ref())
        } else {
            Setpoint::hold(q_released)
        };
        let moving = sp.context.is_motion();
        // Standing still (paused, stopped, ready), the gate still watches the bone of the job
        // in progress: a bone that moved while the arm stood is a moved bone, and a stop
        // raised first by another sensor must also know it (bone motion asks for a new
        // registration).
        // With no job that is the bone the in-plane jog moved against, in the jog and in the
        // stop it ended in: a stop raised for a moved bone is not reset while the bone stays
        // moved.
        let reg_bone = match sp.bone {
            None if !moving => self.exec.progress().map(|p| p.0).or(self.jog_bone),
            b => b,
        };
        // The bones' volumes, placed by the registrations in use (before the job, the newest):
        // the gate keeps the burr out of them outside their planned cuts.
        let mut bone_volumes = [None; safety::MAX_BONES];
        for (slot, b) in bone_volumes.iter_mut().zip(self.order.iter()) {
            let i = b.index();
            *slot = self.active[i]
                .as_deref()
                .or(self.planned[i].as_deref())
                .map(|p| &p.volume);
        }
        let s = &self.sensors;
        let input = GateInput {
            cycle: self.cycle,
            now_ns,
            dt_s,
            context: sp.context,
            q_request_rad: sp.q_rad,
            qd_request_rad_s: sp.qd_rad_s,
            q_measured_rad: s.fb.q_rad,
            qd_measured_rad_s: s.fb.qd_rad_s,
            measured_age_cycles: s.fb_age,
            wrench_sensor: s.wrench.sensor,
            wrench_age_cycles: s.wrench_age,
            registration: self.registration_status(reg_bone),
            bone_volumes,
            bone_motion: self.bone_motion.statuses(),
            overrun_streak,
            enabling_held: self.inputs.enabling_held(),
            estop_pressed: self.inputs.estop_pressed(),
            shutdown: self.shutdown.is_some(),
        };
        let ik_failed = sp.ik_failed;
        let out = self.gate.check(&input, &self.arm);
        let decision = out.decision;
        if let Err(e) = robot.command(now_ns, out.command) {
            if let Some((what, code, n)) = self.links.command_error(HardwareFault::Robot, e.code())
            {
                self.log.note(now_ns, what, code, n);
            }
            self.feed(now_ns, Event::Fault(HardwareFault::Robot));
        }
        self.after_gate(now_ns, mode, moving, ik_failed, &decision);
        decision
    }

    /// The decision back into the modes: a stop (unless already stopped, booting or shutting
    /// down), a pause for a failed IK, or the job's progress by the gate's scale.
    fn after_gate(&mut self, now_ns: u64, mode: Mode, moving: bool, ik_failed: bool, d: &Decision) {
        if let Outcome::Stop(_) = d.outcome {
            let cause = stop_cause(d);
            let now_mode = self.modes.mode();
            if let Some(reason) = cause
                && !matches!(
                    now_mode,
                    Mode::ProtectiveStop | Mode::Boot | Mode::ShuttingDown
                )
            {
                self.stop_reason.get_or_insert(StopReason::Gate(reason));
                self.feed(now_ns, Event::GateStop(reason));
            }
        } else if ik_failed {
            self.feed(now_ns, Event::Pause(LoopPause::IkNoSolution));
        } else if moving && mode != Mode::Jog {
            let q_now = *self.gate.released_q();
            let (scale, active, order) = (d.scale, &self.active, &self.order);
            if self
                .exec
                .advance(scale, &q_now, active, order, &self.arm, &self.cfg)
            {
                self.feed(now_ns, Event::JobFinished);
            }
        }
    }

    /// In Jog: the admittance law's target through IK, shaped into a joint step the gate can
    /// release (`jog_shape`); a `jog_wall_limited` note when a new wall shapes the approach.
    fn jog_setpoint<'c>(
        &mut self,
        now_ns: u64,
        dt_s: f64,
        q_released: &Joints,
        plane: Option<&'c CutConstraint>,
    ) -> Setpoint<'c> {
        let jog_mode = jog_safety_mode(self.modes.jog_mode(), plane);
        let out = self.jog.step(
            &self.gate,
            &JogInput {
                dt_s,
                mode: jog_mode,
                wrench_sensor: self.sensors.wrench.sensor,
                wrench_age_cycles: self.sensors.wrench_age,
                enabling_held: self.inputs.enabling_held(),
            },
        );
        // The jog slows itself before a wall, so the gate seldom has to: say so in the log
        // once per episode (the wall, the clearance in mm).
        if let Some(w) = out.wall_limited
            && self.jog_wall.limited_by(w, now_ns)
        {
            let mm = out.nearest_wall_m.map_or(f64::NAN, |c| c * 1e3);
            self.log.note(now_ns, Note::JogWallLimited, w.code(), mm);
        }
        let bone = match jog_mode {
            safety::JogMode::InPlane(_) => self
                .exec
                .progress()
                .map(|p| p.0)
                .or(self.order.first().copied()),
            safety::JogMode::Free | safety::JogMode::TranslationOnly => None,
        };
        if bone.is_some() {
            self.jog_bone = bone;
        }
        let mut sp = Setpoint {
            context: MotionContext::Jog(jog_mode),
            bone,
            ..Setpoint::hold(*q_released)
        };
        if matches!(out.status, JogStatus::Active)
            && let Ok(r) =
                self.arm
                    .ik_nearest(&out.robot_from_tool_target, q_released, &self.cfg.ik)
        {
            (sp.q_rad, sp.qd_rad_s) = shape_jog_step(
                &r.q_rad,
                q_released,
                self.gate.released_qd(),
                dt_s,
                self.gate.released_step_s(),
                &self.cfg.gate.joints,
            );
        }
        sp
    }

    /// The plane in-plane jog is confined to: the one being cut, else the first planned one.
    pub(super) fn jog_plane(&self) -> Option<&CutConstraint> {
        if let Some((bone, plane, _, _)) = self.exec.progress() {
            return self.active[bone.index()]
                .as_deref()
                .and_then(|p| p.constraints.get(plane));
        }
        self.order.iter().find_map(|b| {
            let i = b.index();
            self.active[i]
                .as_deref()
                .or(self.planned[i].as_deref())
                .and_then(|p| p.constraints.first())
        })
    }

    /// What the gate knows of `bone`'s newest registration (absent without a bone).
    fn registration_status(&self, bone: Option<Bone>) -> RegistrationStatus {
        let Some(bone) = bone else {
            return RegistrationStatus::absent();
        };
        let slot = self.intake.slot(bone);
        let Some(r) = slot.latest else {
            return RegistrationStatus::absent();
        };
        let period_ns = (1e9 / self.cfg.rate_hz) as u64;
        RegistrationStatus {
            present: true,
            age_cycles: (slot.heartbeat_age_ns / period_ns.max(1)).min(u64::from(u32::MAX)) as u32,
            publisher_alive: slot.publisher_alive(),
            id: r.id,
            bone: bone.index() as u8,
            robot_from_ct: r.robot_from_ct.to_homogeneous(),
            rms_m: r.rms_m,
            weakest_constraint: r.weakest_constraint,
            predicted_tre_m: r.predicted_tre_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::log::tests::decision;
    use safety::{ReasonSet, StopCategory};

    fn constraint() -> CutConstraint {
        use nalgebra::{Vector2, Vector3};
        let square = [
            Vector2::new(-0.01, -0.01),
            Vector2::new(0.01, -0.01),
            Vector2::new(0.01, 0.01),
            Vector2::new(-0.01, 0.01),
        ];
        CutConstraint::new(Vector3::zeros(), Vector3::z(), Vector3::x(), &square, 1).unwrap()
    }

    #[test]
    fn a_move_through_material_without_its_constraint_is_never_a_rapid() {
        let c = constraint();
        assert_eq!(move_context(true, Some(&c)), MotionContext::Cutting(&c));
        assert_eq!(
            move_context(true, None),
            MotionContext::CuttingUnconstrained
        );
        assert_eq!(move_context(false, Some(&c)), MotionContext::Rapid);
        assert_eq!(move_context(false, None), MotionContext::Rapid);
    }

    #[test]
    fn in_plane_jog_without_a_plane_is_translation_only() {
        let c = constraint();
        assert_eq!(
            jog_safety_mode(JogMode::Free, Some(&c)),
            safety::JogMode::Free
        );
        assert_eq!(
            jog_safety_mode(JogMode::Translation, Some(&c)),
            safety::JogMode::TranslationOnly
        );
        assert_eq!(
            jog_safety_mode(JogMode::InPlane, None),
            safety::JogMode::TranslationOnly
        );
        assert_eq!(
            jog_safety_mode(JogMode::InPlane, Some(&c)),
            safety::JogMode::InPlane(&c)
        );
    }

    #[test]
    fn the_start_up_latch_and_the_shutdown_are_no_protective_stop_but_what_trips_with_them_is() {
        let stop = Outcome::Stop(StopCategory::Cat1);
        let d = decision(stop, Some(Reason::WrenchStale));
        assert_eq!(stop_cause(&d), Some(Reason::WrenchStale));
        let mut d = decision(stop, Some(Reason::StartUp));
        d.active.insert(Reason::StartUp);
        assert_eq!(stop_cause(&d), None, "the drives-off wait");
        d.active.insert(Reason::EStop);
        assert_eq!(stop_cause(&d), Some(Reason::EStop), "an e-stop in Idle");
        let mut d = decision(stop, Some(Reason::Shutdown));
        d.active = ReasonSet::EMPTY;
        d.active.insert(Reason::Shutdown);
        d.active.insert(Reason::StartUp);
        assert_eq!(stop_cause(&d), None);
    }

    #[test]
    fn holding_asks_for_no_motion_at_the_released_joints() {
        let q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        let h = Setpoint::hold(q);
        assert_eq!((h.q_rad, h.qd_rad_s), (q, [0.0; 6]));
        assert!(!h.context.is_motion() && !h.ik_failed && h.bone.is_none());
    }
}
