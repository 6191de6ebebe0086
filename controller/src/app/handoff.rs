//! Step 2 of the cycle: the registration hand-off — what the registration intake and the
//! planner deliver becomes what the job may cut with.
//!
//! - the intake's events (received, rejected, publisher lost or back…) are logged, and those
//!   that endanger a job become mode events: another registration than the one in use waits
//!   for the operator's acceptance ([`supersedes`]);
//! - each bone's newest registration takes the bone monitor's reading as its reference;
//! - planned trajectories are taken from the planner (the replaced ones handed back to be freed
//!   off the loop thread);
//! - Ready is earned per bone ([`bone_ready`], [`monitor_watches`]) and, once entered, puts the
//!   registrations it was earned with in use.

use safety::{BoneMotionLimits, BoneMotionStatus};

use super::Controller;
use crate::modes::{Event, Mode, Outcome as ModeOutcome, RegistrationHazard};
use crate::registration_intake::{IntakeEvent, RegistrationSource};
use crate::telemetry::Note;

/// A registration `id` just received is another than the one in use (`in_use`): it must be
/// accepted before it is cut with. No registration in use: nothing to supersede.
pub(super) fn supersedes(in_use: Option<u64>, id: u64) -> bool {
    in_use.is_some_and(|u| u != id)
}

/// The bone monitor lets the job start on a bone: a fitted monitor must be delivering (the
/// first rapid would stop on `bone_motion_monitor_stale`), and a bone without one is fine
/// unless the gate requires a monitor.
pub(super) fn monitor_watches(m: &BoneMotionStatus, limits: &BoneMotionLimits) -> bool {
    if m.fitted {
        m.age_cycles <= limits.max_age_cycles
    } else {
        !limits.required
    }
}

/// One bone is ready: it has a registration (`latest`), a trajectory planned for exactly that
/// one, no other registration in use, and the monitor lets it start.
pub(super) fn bone_ready(
    latest: Option<u64>,
    planned_for: Option<u64>,
    in_use: Option<u64>,
    watched: bool,
) -> bool {
    latest.is_some() && planned_for == latest && in_use.is_none_or(|u| Some(u) == latest) && watched
}

impl Controller {
    /// The intake's events of this cycle: logged, and the hazards fed to the mode machine.
    pub(super) fn take_registrations<S: RegistrationSource>(
        &mut self,
        now_ns: u64,
        source: &mut S,
    ) {
        let events = self.intake.update(source, now_ns);
        let job = self.modes.job_active();
        for ev in events {
            match ev {
                IntakeEvent::Received { bone, id, .. } => {
                    self.log
                        .note(now_ns, Note::RegistrationReceived, bone.name(), id as f64);
                    let in_use = self.intake.in_use(bone).map(|r| r.id);
                    if supersedes(in_use, id) {
                        let hazard = RegistrationHazard::NewRegistration;
                        self.feed(now_ns, Event::Registration(bone, hazard));
                    }
                }
                IntakeEvent::PublisherChanged { bone, publisher } => {
                    let pid = f64::from(publisher.pid);
                    self.log
                        .note(now_ns, Note::RegistrationPublisherChanged, bone.name(), pid);
                }
                IntakeEvent::Rejected { bone, why } => {
                    let i = bone.index() as f64;
                    self.log
                        .note(now_ns, Note::RegistrationRejected, why.code(), i);
                    if job {
                        let hazard = RegistrationHazard::Rejected;
                        self.feed(now_ns, Event::Registration(bone, hazard));
                    }
                }
                IntakeEvent::SupervisorStale(bone) => {
                    self.log
                        .note(now_ns, Note::RegistrationSupervisorStale, bone.name(), 0.0);
                }
                IntakeEvent::PublisherLost(bone) => {
                    self.log
                        .note(now_ns, Note::RegistrationPublisherLost, bone.name(), 0.0);
                    let hazard = RegistrationHazard::PublisherLost;
                    self.feed(now_ns, Event::Registration(bone, hazard));
                }
                IntakeEvent::PublisherBack(bone) => {
                    self.log
                        .note(now_ns, Note::RegistrationPublisherBack, bone.name(), 0.0);
                }
            }
        }
    }

    /// Each bone's newest registration takes the monitor's reading of the bone as its
    /// reference (once, when it arrives and the monitor is fresh).
    pub(super) fn register_bone_references(&mut self, now_ns: u64) {
        for i in 0..self.order.len() {
            let bone = self.order[i];
            let id = self.intake.slot(bone).latest.map(|r| r.id);
            if self.bone_motion.register(bone.index(), id) {
                let value = id.unwrap_or(0) as f64;
                self.log
                    .note(now_ns, Note::BoneMonitorReference, bone.name(), value);
            }
        }
    }

    /// Takes the planner's new trajectories while the recycler has room for the ones they
    /// replace (which go back to be freed off the loop thread).
    pub(super) fn take_planned(&mut self, now_ns: u64) {
        self.recycle.send_waiting();
        while self.recycle.room_for_planned()
            && let Ok(p) = self.inbox.try_recv()
        {
            let i = p.bone.index();
            let id = p.registration_id as f64;
            self.log
                .note(now_ns, Note::TrajectoryPlanned, p.bone.name(), id);
            if let Some(old) = self.planned[i].replace(p) {
                self.recycle.hand_back(old);
            }
        }
    }

    /// Ready: every bone has a usable registration and a trajectory planned for it, and no
    /// registration other than the one in use (the one the job was Ready with, or accepted
    /// since) waits for the operator.
    pub(super) fn ready(&self) -> bool {
        self.intake.all_usable()
            && self.modes.awaiting_acceptance().is_none()
            && self.order.iter().all(|b| {
                let i = b.index();
                let slot = self.intake.slot(*b);
                bone_ready(
                    slot.latest.map(|r| r.id),
                    self.planned[i].as_ref().map(|p| p.registration_id),
                    slot.in_use.map(|u| u.id),
                    monitor_watches(&self.bone_motion.status(i), &self.cfg.gate.bone_motion),
                )
            })
    }

    /// Tells the mode machine whether the job is Ready; entering Ready puts the registrations
    /// in use: what Ready shows the operator is what Start cuts with, and from now on any
    /// other registration waits for acceptance.
    pub(super) fn update_ready(&mut self, now_ns: u64) {
        let ready = self.ready();
        if let ModeOutcome::Transition(t) = self.feed(now_ns, Event::RegistrationsReady(ready))
            && t.to == Mode::Ready
        {
            self.intake.take_all_into_use();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_another_registration_than_the_one_in_use_supersedes() {
        assert!(!supersedes(None, 7), "before Ready nothing is in use");
        assert!(
            !supersedes(Some(7), 7),
            "the same one again (a restarted publisher)"
        );
        assert!(supersedes(Some(7), 8));
    }

    #[test]
    fn a_fitted_monitor_must_deliver_and_a_required_one_must_be_there() {
        let mut limits = BoneMotionLimits {
            max_age_cycles: 50,
            required: false,
            ..safety::GateConfig::default().bone_motion
        };
        let mut m = BoneMotionStatus::not_fitted();
        assert!(monitor_watches(&m, &limits));
        limits.required = true;
        assert!(!monitor_watches(&m, &limits));
        m.fitted = true;
        m.age_cycles = 50;
        assert!(monitor_watches(&m, &limits));
        m.age_cycles = 51;
        assert!(!monitor_watches(&m, &limits), "a stale monitor");
    }

    #[test]
    fn a_bone_is_ready_with_a_trajectory_for_its_newest_registration_and_nothing_else_in_use() {
        assert!(bone_ready(Some(3), Some(3), None, true));
        assert!(bone_ready(Some(3), Some(3), Some(3), true));
        assert!(!bone_ready(None, None, None, true), "no registration");
        assert!(
            !bone_ready(Some(3), Some(2), None, true),
            "planned for an older one"
        );
        assert!(!bone_ready(Some(3), None, None, true), "not planned yet");
        assert!(
            !bone_ready(Some(3), Some(3), Some(2), true),
            "another one in use"
        );
        assert!(
            !bone_ready(Some(3), Some(3), None, false),
            "the monitor does not watch"
        );
    }
}
