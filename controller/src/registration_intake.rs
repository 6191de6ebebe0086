//! Registration intake: the loop's view of the registrations it may cut with.
//!
//! Each cycle the loop polls a [`RegistrationSource`] (iceoryx2 subscribers on hardware and in
//! the surgery simulation, a fixed in-process registration in `tka-sim cut`), validates every
//! new message ([`RegistrationMsg::validate`]: checksum, finiteness, rigidity, bone, validity
//! flag), checks that it is of the bone and of a model file its plan names ([`BoneBinding`]) and
//! that its publisher's sequence does not go backwards, and keeps per bone the newest valid
//! registration and the one **in use**.
//!
//! A registration is told apart from another by its identity ([`ValidRegistration::id`], a
//! digest of what was registered), never by its sequence number: a new publisher process
//! starts again at sequence 1, and a different result from it is still a new registration,
//! while the same result from a restarted publisher is the same one. The sequence orders the
//! messages of one publisher ([`PublisherId`]) only.
//!
//! The registration in use is the one the operator was shown when the job became Ready, or
//! accepted since; a registration with another identity is a hazard the loop pauses for until
//! the operator accepts it. The publisher's liveness is judged outside the loop (iceoryx2's
//! dead-node check allocates), by a supervisor thread whose verdict, and its age, the source
//! reports: a verdict older than [`VERDICT_MAX_AGE_NS`] (a hung or dead supervisor) counts as a
//! publisher that is not alive.
//!
//! Allocation-free; `Copy` types only (and the bindings, fixed-capacity).

use wire::{Bone, ModelId, PublisherId, RegistrationMsg, ValidRegistration, WireError};

/// The most model files one bone's registrations may be of (the plan's model and its
/// `registration_models`).
pub const MAX_MODELS: usize = 1 + crate::plan::MAX_REGISTRATION_MODELS;

/// A supervisor verdict older than this counts as "publisher not alive", ns: five periods of
/// the supervisor (`app::ipc::SUPERVISOR_PERIOD`, 50 ms), so that a supervisor thread that
/// hangs or dies pauses the job within a quarter of a second — four times sooner than a
/// silent publisher's heartbeat timeout — while a supervisor merely delayed by a loaded
/// machine's scheduler for up to 200 ms is not mistaken for a hung one.
pub const VERDICT_MAX_AGE_NS: u64 = 250_000_000;

/// How the supervisor sees a bone's publisher.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkStatus {
    /// The publishing process is alive (its iceoryx2 node is not dead).
    pub alive: bool,
    /// Wall-clock time since its last heartbeat arrived, ns (`u64::MAX` when none yet).
    pub heartbeat_age_ns: u64,
    /// Wall-clock age of this verdict: time since the supervisor wrote it, ns (`u64::MAX`
    /// when it never did). Above [`VERDICT_MAX_AGE_NS`] the verdict is not believed.
    pub verdict_age_ns: u64,
}

impl LinkStatus {
    /// A link that is alive with a heartbeat just now.
    pub const FRESH: LinkStatus = LinkStatus {
        alive: true,
        heartbeat_age_ns: 0,
        verdict_age_ns: 0,
    };
}

/// What one bone's registrations must be of: the bone, and the identities of the model files
/// its plan names (`model`, `registration_models`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BoneBinding {
    /// The bone.
    pub bone: Bone,
    /// The model identities a registration of this bone may carry (at least one).
    pub models: heapless::Vec<ModelId, MAX_MODELS>,
}

impl BoneBinding {
    /// A bone bound to one model.
    pub fn new(bone: Bone, model: ModelId) -> BoneBinding {
        let mut models = heapless::Vec::new();
        let _ = models.push(model);
        BoneBinding { bone, models }
    }
}

/// Where registrations come from.
pub trait RegistrationSource {
    /// The newest message for `bone` since the last call, if any. Allocation-free, non-blocking.
    fn poll(&mut self, bone: Bone) -> Option<RegistrationMsg>;
    /// The supervisor's latest verdict on `bone`'s publisher.
    fn link(&self, bone: Bone) -> LinkStatus;
}

/// Something the mode machine must hear about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntakeEvent {
    /// A valid registration with another identity than the newest one arrived.
    Received {
        /// The bone.
        bone: Bone,
        /// Its identity.
        id: u64,
        /// Its publisher's sequence number.
        sequence: u64,
    },
    /// A valid message came from another publisher than the last one (a restarted or new
    /// `tka-register` process).
    PublisherChanged {
        /// The bone.
        bone: Bone,
        /// The new publisher.
        publisher: PublisherId,
    },
    /// A message was refused.
    Rejected {
        /// The bone of the service it came on.
        bone: Bone,
        /// Why.
        why: RejectReason,
    },
    /// The supervisor's verdict on the bone's publisher is older than
    /// [`VERDICT_MAX_AGE_NS`]: the supervisor thread hangs or died.
    SupervisorStale(Bone),
    /// The publisher is gone, its heartbeat is older than the limit, or the supervisor's
    /// verdict is.
    PublisherLost(Bone),
    /// It is back.
    PublisherBack(Bone),
}

/// Why a message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RejectReason {
    /// Failed validation.
    Wire(WireError),
    /// Valid, but for the other bone.
    WrongBone,
    /// Valid, but of a model file the plan does not name.
    WrongModel,
    /// Sequence lower than one already seen from the same publisher (a stale or replayed
    /// message).
    SequenceBackwards,
}

impl RejectReason {
    /// Stable code for logs.
    pub fn code(self) -> &'static str {
        match self {
            RejectReason::Wire(WireError::BadHeader) => "registration_bad_header",
            RejectReason::Wire(WireError::Checksum) => "registration_checksum",
            RejectReason::Wire(WireError::UnknownBone) => "registration_unknown_bone",
            RejectReason::Wire(WireError::NotFinite) => "registration_not_finite",
            RejectReason::Wire(WireError::NotRigid) => "registration_not_rigid",
            RejectReason::Wire(WireError::Invalid) => "registration_marked_invalid",
            RejectReason::Wire(_) => "registration_invalid",
            RejectReason::WrongBone => "registration_wrong_bone",
            RejectReason::WrongModel => "registration_wrong_model",
            RejectReason::SequenceBackwards => "registration_sequence_backwards",
        }
    }
}

/// One bone's registrations.
#[derive(Debug, Clone, Copy, Default)]
pub struct BoneSlot {
    /// The newest valid registration.
    pub latest: Option<ValidRegistration>,
    /// The registration the job uses: the one the job became Ready with (what the operator
    /// was shown and started), or the one the operator accepted since.
    pub in_use: Option<ValidRegistration>,
    /// Loop time of the last valid message (heartbeats included), ns.
    pub last_seen_ns: Option<u64>,
    /// The last refusal since a message was taken (a refusal is reported once until it
    /// changes or a message is taken: a publisher re-sending a refused message at 10 Hz is
    /// one event, not ten a second).
    pub last_rejection: Option<RejectReason>,
    /// Whether the publisher was alive at the last update.
    pub alive: bool,
    /// Heartbeat age at the last update (its age in the verdict plus the verdict's), ns.
    pub heartbeat_age_ns: u64,
    /// The loss of the publisher was reported and it has not come back since. It comes back
    /// with a valid message taken after the loss, from a live link: the link alone is the
    /// *service's* publisher, which may be another process than the one `latest` came from
    /// (one whose messages are refused says nothing for `latest`).
    pub lost: bool,
    /// A valid message was taken since the loss was reported.
    pub confirmed_since_loss: bool,
    /// The supervisor's verdict was too old at the last update.
    pub supervisor_stale: bool,
    /// The publisher has been seen alive at least once. Until then a dead link is "not yet
    /// connected", not "lost": the loop may read a registration from shared memory a moment
    /// before the supervisor's first liveness check reports the publisher.
    pub ever_alive: bool,
}

impl BoneSlot {
    /// The publisher of `latest` is alive: the link is, and no loss was reported since that
    /// the publisher has not come back from (see [`BoneSlot::lost`]).
    pub fn publisher_alive(&self) -> bool {
        self.alive && !self.lost
    }

    /// A registration other than the one in use (another identity) is the newest.
    pub fn superseded(&self) -> bool {
        match (self.latest, self.in_use) {
            (Some(l), Some(u)) => l.id != u.id,
            _ => false,
        }
    }
}

/// Maximum events one update can produce (two bones × (message, publisher change,
/// supervisor, link)).
pub const MAX_EVENTS: usize = 8;

/// The intake. See the module documentation.
#[derive(Debug, Clone)]
pub struct RegistrationIntake {
    slots: [BoneSlot; 2],
    required: [bool; 2],
    models: [heapless::Vec<ModelId, MAX_MODELS>; 2],
    heartbeat_timeout_ns: u64,
}

const BONES: [Bone; 2] = [Bone::Femur, Bone::Tibia];

impl RegistrationIntake {
    /// An intake for the bones the job cuts, each bound to its plan's models; a publisher
    /// whose heartbeat is older than `heartbeat_timeout_ns` counts as lost. A bone bound to no
    /// model refuses every registration.
    pub fn new(bindings: &[BoneBinding], heartbeat_timeout_ns: u64) -> Self {
        let mut required = [false; 2];
        let mut models = [heapless::Vec::new(), heapless::Vec::new()];
        for b in bindings {
            required[b.bone.index()] = true;
            models[b.bone.index()] = b.models.clone();
        }
        Self {
            slots: [BoneSlot::default(); 2],
            required,
            models,
            heartbeat_timeout_ns,
        }
    }

    /// The slot of a bone.
    pub fn slot(&self, bone: Bone) -> &BoneSlot {
        &self.slots[bone.index()]
    }

    /// The bones the job needs.
    pub fn required(&self) -> impl Iterator<Item = Bone> + '_ {
        BONES.into_iter().filter(|b| self.required[b.index()])
    }

    /// Polls the source for every required bone and returns what changed.
    pub fn update<S: RegistrationSource>(
        &mut self,
        source: &mut S,
        now_ns: u64,
    ) -> heapless::Vec<IntakeEvent, MAX_EVENTS> {
        let mut events = heapless::Vec::new();
        for bone in BONES {
            let i = bone.index();
            if !self.required[i] {
                continue;
            }
            let slot = &mut self.slots[i];
            if let Some(msg) = source.poll(bone) {
                // Who sent a refused result (when its header and checksum hold).
                let refused_from = match msg.validate() {
                    Err(e) => {
                        reject(slot, &mut events, bone, RejectReason::Wire(e));
                        msg.intact_publisher()
                    }
                    Ok(v) if v.bone != bone => {
                        reject(slot, &mut events, bone, RejectReason::WrongBone);
                        Some(v.publisher)
                    }
                    Ok(v) if !self.models[i].contains(&v.model) => {
                        reject(slot, &mut events, bone, RejectReason::WrongModel);
                        Some(v.publisher)
                    }
                    Ok(v) => {
                        let previous = slot.latest;
                        let same_publisher =
                            previous.is_some_and(|p| p.publisher.id == v.publisher.id);
                        if same_publisher && previous.is_some_and(|p| v.sequence < p.sequence) {
                            reject(slot, &mut events, bone, RejectReason::SequenceBackwards);
                        } else {
                            slot.last_seen_ns = Some(now_ns);
                            slot.last_rejection = None;
                            slot.confirmed_since_loss = true;
                            if previous.is_some() && !same_publisher {
                                let _ = events.push(IntakeEvent::PublisherChanged {
                                    bone,
                                    publisher: v.publisher,
                                });
                            }
                            if previous.map(|p| p.id) != Some(v.id) {
                                let _ = events.push(IntakeEvent::Received {
                                    bone,
                                    id: v.id,
                                    sequence: v.sequence,
                                });
                            }
                            slot.latest = Some(v);
                        }
                        None
                    }
                };
                // A refused result from another publisher than the newest registration's: the
                // bone's service has a new publisher, and it disowns the registration we hold —
                // whose publisher is lost, whether or not the supervisor saw the handover (a
                // new process can take the service over between two of its checks, and its
                // heartbeats then keep the link alive).
                let disowned = refused_from
                    .is_some_and(|p| slot.latest.is_some_and(|l| l.publisher.id != p.id));
                if disowned && !slot.lost {
                    slot.lost = true;
                    slot.confirmed_since_loss = false;
                    let _ = events.push(IntakeEvent::PublisherLost(bone));
                }
            }
            let link = source.link(bone);
            let verdict_fresh = link.verdict_age_ns <= VERDICT_MAX_AGE_NS;
            if !verdict_fresh && !slot.supervisor_stale && slot.ever_alive {
                let _ = events.push(IntakeEvent::SupervisorStale(bone));
            }
            slot.supervisor_stale = !verdict_fresh;
            // The heartbeat's age now: its age when the verdict was written, plus the
            // verdict's own (up to 250 ms: without it a heartbeat 0.99 s old when written
            // passed for fresh until 1.24 s).
            let heartbeat_age_ns = link.heartbeat_age_ns.saturating_add(link.verdict_age_ns);
            let alive =
                verdict_fresh && link.alive && heartbeat_age_ns <= self.heartbeat_timeout_ns;
            slot.heartbeat_age_ns = heartbeat_age_ns;
            slot.ever_alive |= alive;
            if !slot.lost && !alive && slot.ever_alive && slot.latest.is_some() {
                slot.lost = true;
                slot.confirmed_since_loss = false;
                let _ = events.push(IntakeEvent::PublisherLost(bone));
            } else if slot.lost && alive && slot.confirmed_since_loss {
                slot.lost = false;
                let _ = events.push(IntakeEvent::PublisherBack(bone));
            }
            slot.alive = alive;
        }
        events
    }

    /// Every required bone has a valid registration from a live publisher.
    pub fn all_usable(&self) -> bool {
        self.required().all(|b| {
            let s = self.slot(b);
            s.latest.is_some() && s.publisher_alive()
        })
    }

    /// Puts the newest registration of every required bone in use (when the job becomes
    /// Ready: these are the registrations the operator is shown and starts with).
    pub fn take_all_into_use(&mut self) {
        for i in 0..2 {
            if self.required[i] {
                self.slots[i].in_use = self.slots[i].latest;
            }
        }
    }

    /// Puts the newest registration of `bone` in use (the operator accepted it).
    pub fn accept(&mut self, bone: Bone) {
        let s = &mut self.slots[bone.index()];
        s.in_use = s.latest;
    }

    /// The registration in use for `bone`.
    pub fn in_use(&self, bone: Bone) -> Option<&ValidRegistration> {
        self.slot(bone).in_use.as_ref()
    }

    /// The required bones whose newest registration is not the one in use.
    pub fn superseded(&self) -> impl Iterator<Item = Bone> + '_ {
        self.required().filter(|b| self.slot(*b).superseded())
    }

    /// The model identities a registration of `bone` may carry.
    pub fn models(&self, bone: Bone) -> &[ModelId] {
        &self.models[bone.index()]
    }
}

/// Records a refusal; reports it unless it repeats the slot's last one.
fn reject(
    slot: &mut BoneSlot,
    events: &mut heapless::Vec<IntakeEvent, MAX_EVENTS>,
    bone: Bone,
    why: RejectReason,
) {
    if slot.last_rejection != Some(why) {
        let _ = events.push(IntakeEvent::Rejected { bone, why });
    }
    slot.last_rejection = Some(why);
}

/// A source that always offers the same registrations: `tka-sim cut` (the exact pose), tests,
/// and fault injection (replace a message, kill the publisher).
#[derive(Debug, Clone)]
pub struct FixedRegistrations {
    msgs: [Option<RegistrationMsg>; 2],
    pending: [bool; 2],
    links: [LinkStatus; 2],
}

impl FixedRegistrations {
    /// No registration, publishers alive.
    pub fn new() -> Self {
        Self {
            msgs: [None; 2],
            pending: [false; 2],
            links: [LinkStatus::FRESH; 2],
        }
    }

    /// Publishes `msg` on its bone's channel (delivered on the next poll).
    pub fn publish(&mut self, bone: Bone, msg: RegistrationMsg) {
        self.msgs[bone.index()] = Some(msg);
        self.pending[bone.index()] = true;
    }

    /// Sets what the supervisor reports for `bone`.
    pub fn set_link(&mut self, bone: Bone, link: LinkStatus) {
        self.links[bone.index()] = link;
    }
}

impl Default for FixedRegistrations {
    fn default() -> Self {
        Self::new()
    }
}

impl RegistrationSource for FixedRegistrations {
    fn poll(&mut self, bone: Bone) -> Option<RegistrationMsg> {
        let i = bone.index();
        if std::mem::take(&mut self.pending[i]) {
            self.msgs[i]
        } else {
            None
        }
    }

    fn link(&self, bone: Bone) -> LinkStatus {
        self.links[bone.index()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Vector3};
    use wire::RegistrationSummary;

    const A: PublisherId = PublisherId { id: 11, pid: 100 };
    const B: PublisherId = PublisherId { id: 22, pid: 200 };

    fn model(bone: Bone) -> ModelId {
        ModelId::of_bytes(bone.name().as_bytes())
    }

    fn bound(bones: &[Bone]) -> Vec<BoneBinding> {
        bones
            .iter()
            .map(|b| BoneBinding::new(*b, model(*b)))
            .collect()
    }

    fn summary(bone: Bone, x_m: f64) -> RegistrationSummary {
        RegistrationSummary {
            bone,
            model: model(bone),
            robot_from_ct: Isometry3::new(Vector3::new(x_m, 0.0, 0.3), Vector3::zeros()),
            rms_m: 3e-4,
            weakest_constraint: 0.3,
            predicted_tre_m: 2e-4,
            inliers: 190,
            outliers: 10,
            valid: true,
        }
    }

    /// A registration of `bone` at x = 0.5 m + `offset_mm`, from `publisher`.
    fn from(publisher: PublisherId, bone: Bone, offset_mm: f64, sequence: u64) -> RegistrationMsg {
        RegistrationMsg::new(
            &summary(bone, 0.5 + offset_mm * 1e-3),
            publisher,
            sequence,
            1,
            0,
        )
    }

    fn msg(bone: Bone, sequence: u64) -> RegistrationMsg {
        // Each sequence a different result, as one publisher sends them.
        from(A, bone, sequence as f64, sequence)
    }

    fn id_of(m: &RegistrationMsg) -> u64 {
        m.validate().unwrap().id
    }

    #[test]
    fn valid_registrations_make_the_job_usable() {
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[Bone::Femur, Bone::Tibia]), 500_000_000);
        let femur = msg(Bone::Femur, 1);
        src.publish(Bone::Femur, femur);
        let ev = intake.update(&mut src, 0);
        assert_eq!(
            ev.as_slice(),
            &[IntakeEvent::Received {
                bone: Bone::Femur,
                id: id_of(&femur),
                sequence: 1
            }]
        );
        assert!(!intake.all_usable(), "the tibia is still missing");
        src.publish(Bone::Tibia, msg(Bone::Tibia, 1));
        intake.update(&mut src, 1);
        assert!(intake.all_usable());
    }

    #[test]
    fn a_registration_marked_invalid_is_refused_and_never_used() {
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[Bone::Femur]), 500_000_000);
        // What `tka-register` publishes when its verdict says invalid: FLAG_VALID clear.
        let mut invalid = msg(Bone::Femur, 1);
        invalid.flags &= !wire::FLAG_VALID;
        invalid.checksum = invalid.compute_checksum();
        src.publish(Bone::Femur, invalid);
        let ev = intake.update(&mut src, 0);
        assert!(matches!(
            ev[0],
            IntakeEvent::Rejected {
                why: RejectReason::Wire(WireError::Invalid),
                ..
            }
        ));
        assert!(intake.slot(Bone::Femur).latest.is_none());
        assert!(!intake.all_usable());
    }

    #[test]
    fn corrupt_wrong_bone_and_backwards_messages_are_refused() {
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[Bone::Femur]), 500_000_000);
        src.publish(Bone::Femur, msg(Bone::Femur, 5));
        intake.update(&mut src, 0);
        let mut bad = msg(Bone::Femur, 6);
        bad.robot_from_ct[0] = f64::NAN;
        src.publish(Bone::Femur, bad);
        let ev = intake.update(&mut src, 1);
        assert!(matches!(
            ev[0],
            IntakeEvent::Rejected {
                why: RejectReason::Wire(WireError::Checksum),
                ..
            }
        ));
        src.publish(Bone::Femur, msg(Bone::Tibia, 7));
        let ev = intake.update(&mut src, 2);
        assert!(matches!(
            ev[0],
            IntakeEvent::Rejected {
                why: RejectReason::WrongBone,
                ..
            }
        ));
        src.publish(Bone::Femur, msg(Bone::Femur, 4));
        let ev = intake.update(&mut src, 3);
        assert!(matches!(
            ev[0],
            IntakeEvent::Rejected {
                why: RejectReason::SequenceBackwards,
                ..
            }
        ));
        assert_eq!(intake.slot(Bone::Femur).latest.unwrap().sequence, 5);
    }

    #[test]
    fn a_registration_of_a_model_the_plan_does_not_name_is_refused() {
        let mut src = FixedRegistrations::new();
        let surface = ModelId::of_bytes(b"tibia surface mesh");
        let mut binding = BoneBinding::new(Bone::Tibia, model(Bone::Tibia));
        binding.models.push(surface).unwrap();
        let mut intake = RegistrationIntake::new(&[binding], 500_000_000);
        let mut other = summary(Bone::Tibia, 0.5);
        other.model = ModelId::of_bytes(b"another patient's tibia");
        src.publish(Bone::Tibia, RegistrationMsg::new(&other, A, 1, 1, 0));
        let ev = intake.update(&mut src, 0);
        assert_eq!(
            ev.as_slice(),
            &[IntakeEvent::Rejected {
                bone: Bone::Tibia,
                why: RejectReason::WrongModel
            }]
        );
        assert_eq!(RejectReason::WrongModel.code(), "registration_wrong_model");
        // Its heartbeats are refused too, silently: one report per refusal.
        src.publish(
            Bone::Tibia,
            RegistrationMsg::new(&other, A, 1, 2, 100_000_000),
        );
        assert!(intake.update(&mut src, 1).is_empty());
        assert!(intake.slot(Bone::Tibia).latest.is_none());
        assert!(!intake.all_usable());
        // Either file the plan names is accepted.
        other.model = surface;
        src.publish(Bone::Tibia, RegistrationMsg::new(&other, A, 1, 1, 0));
        assert!(matches!(
            intake.update(&mut src, 1).as_slice(),
            [IntakeEvent::Received { .. }]
        ));
        // A bone bound to nothing refuses everything (fail closed).
        let mut unbound = RegistrationIntake::new(
            &[BoneBinding {
                bone: Bone::Tibia,
                models: heapless::Vec::new(),
            }],
            500_000_000,
        );
        src.publish(Bone::Tibia, msg(Bone::Tibia, 1));
        assert!(matches!(
            unbound.update(&mut src, 0).as_slice(),
            [IntakeEvent::Rejected {
                why: RejectReason::WrongModel,
                ..
            }]
        ));
    }

    #[test]
    fn a_new_identity_supersedes_the_one_in_use_until_accepted() {
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[Bone::Femur]), 500_000_000);
        let first = msg(Bone::Femur, 1);
        src.publish(Bone::Femur, first);
        intake.update(&mut src, 0);
        intake.take_all_into_use();
        // A heartbeat of the same result is not news.
        src.publish(Bone::Femur, first.heartbeat(2, 10));
        assert!(intake.update(&mut src, 1).is_empty());
        assert!(!intake.slot(Bone::Femur).superseded());
        src.publish(Bone::Femur, msg(Bone::Femur, 2));
        intake.update(&mut src, 2);
        assert!(intake.slot(Bone::Femur).superseded());
        assert_eq!(intake.superseded().collect::<Vec<_>>(), [Bone::Femur]);
        assert_eq!(intake.in_use(Bone::Femur).unwrap().id, id_of(&first));
        intake.accept(Bone::Femur);
        assert!(!intake.slot(Bone::Femur).superseded());
    }

    #[test]
    fn a_new_publisher_starting_at_sequence_1_with_another_result_is_a_new_registration() {
        // The defect of issue 12: every tka-register process starts at sequence 1.
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[Bone::Tibia]), 500_000_000);
        let old = from(A, Bone::Tibia, 0.0, 1);
        src.publish(Bone::Tibia, old);
        intake.update(&mut src, 0);
        intake.take_all_into_use();
        let moved = from(B, Bone::Tibia, 3.0, 1);
        src.publish(Bone::Tibia, moved);
        let ev = intake.update(&mut src, 1);
        assert_eq!(
            ev.as_slice(),
            &[
                IntakeEvent::PublisherChanged {
                    bone: Bone::Tibia,
                    publisher: B
                },
                IntakeEvent::Received {
                    bone: Bone::Tibia,
                    id: id_of(&moved),
                    sequence: 1
                }
            ]
        );
        assert!(intake.slot(Bone::Tibia).superseded());
        assert_eq!(intake.in_use(Bone::Tibia).unwrap().id, id_of(&old));
    }

    #[test]
    fn a_new_publisher_with_the_same_result_is_the_same_registration() {
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[Bone::Tibia]), 500_000_000);
        src.publish(Bone::Tibia, from(A, Bone::Tibia, 0.0, 4));
        intake.update(&mut src, 0);
        intake.take_all_into_use();
        // Another process, sequence 1 (lower than 4: fine, it is another publisher).
        src.publish(Bone::Tibia, from(B, Bone::Tibia, 0.0, 1));
        let ev = intake.update(&mut src, 1);
        assert_eq!(
            ev.as_slice(),
            &[IntakeEvent::PublisherChanged {
                bone: Bone::Tibia,
                publisher: B
            }]
        );
        assert!(!intake.slot(Bone::Tibia).superseded());
        assert_eq!(intake.slot(Bone::Tibia).latest.unwrap().publisher, B);
        // And B's own order holds from then on.
        src.publish(Bone::Tibia, from(B, Bone::Tibia, 0.0, 0));
        assert!(matches!(
            intake.update(&mut src, 2).as_slice(),
            [IntakeEvent::Rejected {
                why: RejectReason::SequenceBackwards,
                ..
            }]
        ));
    }

    #[test]
    fn publisher_loss_and_stale_heartbeat_are_reported() {
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[Bone::Tibia]), 500_000_000);
        src.publish(Bone::Tibia, msg(Bone::Tibia, 1));
        intake.update(&mut src, 0);
        src.set_link(
            Bone::Tibia,
            LinkStatus {
                heartbeat_age_ns: 600_000_000,
                ..LinkStatus::FRESH
            },
        );
        assert_eq!(
            intake.update(&mut src, 1).as_slice(),
            &[IntakeEvent::PublisherLost(Bone::Tibia)]
        );
        assert!(!intake.all_usable());
        // A live link alone is not the publisher back: its next heartbeat is.
        src.set_link(Bone::Tibia, LinkStatus::FRESH);
        assert!(intake.update(&mut src, 2).is_empty());
        assert!(!intake.all_usable());
        src.publish(Bone::Tibia, msg(Bone::Tibia, 1));
        assert_eq!(
            intake.update(&mut src, 2).as_slice(),
            &[IntakeEvent::PublisherBack(Bone::Tibia)]
        );
        src.set_link(
            Bone::Tibia,
            LinkStatus {
                alive: false,
                ..LinkStatus::FRESH
            },
        );
        assert_eq!(
            intake.update(&mut src, 3).as_slice(),
            &[IntakeEvent::PublisherLost(Bone::Tibia)]
        );
    }

    /// A source and an intake for `bone` alone, publisher A's first registration taken and in
    /// use (usable).
    fn usable(bone: Bone, heartbeat_timeout_ns: u64) -> (FixedRegistrations, RegistrationIntake) {
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[bone]), heartbeat_timeout_ns);
        src.publish(bone, msg(bone, 1));
        intake.update(&mut src, 0);
        intake.take_all_into_use();
        assert!(intake.all_usable());
        (src, intake)
    }

    #[test]
    fn an_old_supervisor_verdict_is_a_lost_publisher() {
        let (mut src, mut intake) = usable(Bone::Tibia, 500_000_000);
        // The verdict says "alive, heartbeat fresh" but nobody has written it for too long.
        src.set_link(
            Bone::Tibia,
            LinkStatus {
                verdict_age_ns: VERDICT_MAX_AGE_NS,
                ..LinkStatus::FRESH
            },
        );
        assert!(
            intake.update(&mut src, 1).is_empty(),
            "at the bound: still believed"
        );
        src.set_link(
            Bone::Tibia,
            LinkStatus {
                verdict_age_ns: VERDICT_MAX_AGE_NS + 1,
                ..LinkStatus::FRESH
            },
        );
        assert_eq!(
            intake.update(&mut src, 2).as_slice(),
            &[
                IntakeEvent::SupervisorStale(Bone::Tibia),
                IntakeEvent::PublisherLost(Bone::Tibia)
            ]
        );
        assert!(!intake.all_usable());
        assert!(intake.slot(Bone::Tibia).supervisor_stale);
        assert!(intake.update(&mut src, 3).is_empty(), "reported once");
        // The supervisor writes again and relays the publisher's next heartbeat.
        src.set_link(Bone::Tibia, LinkStatus::FRESH);
        src.publish(Bone::Tibia, msg(Bone::Tibia, 1));
        assert_eq!(
            intake.update(&mut src, 4).as_slice(),
            &[IntakeEvent::PublisherBack(Bone::Tibia)]
        );
        assert!(intake.all_usable());
    }

    #[test]
    fn a_heartbeat_ages_with_the_verdict_that_reports_it() {
        // The supervisor wrote "heartbeat 0.9 s old" 0.2 s ago: it is 1.1 s old now, past the
        // 1 s timeout, though each age alone is within its own limit.
        let (mut src, mut intake) = usable(Bone::Femur, 1_000_000_000);
        let at = |verdict_age_ns| LinkStatus {
            alive: true,
            heartbeat_age_ns: 900_000_000,
            verdict_age_ns,
        };
        src.set_link(Bone::Femur, at(50_000_000));
        assert!(intake.update(&mut src, 1).is_empty());
        assert!(intake.all_usable());
        src.set_link(Bone::Femur, at(200_000_000));
        assert_eq!(
            intake.update(&mut src, 2).as_slice(),
            &[IntakeEvent::PublisherLost(Bone::Femur)]
        );
        assert_eq!(intake.slot(Bone::Femur).heartbeat_age_ns, 1_100_000_000);
    }

    /// What publisher B sends on the femur's service that the intake refuses: a result marked
    /// invalid, and one of a model the plan does not name.
    fn refused_by_b() -> [RegistrationMsg; 2] {
        let mut invalid = from(B, Bone::Femur, 3.0, 1);
        invalid.flags &= !wire::FLAG_VALID;
        invalid.checksum = invalid.compute_checksum();
        let mut other = summary(Bone::Femur, 0.5);
        other.model = ModelId::of_bytes(b"another patient's femur");
        [invalid, RegistrationMsg::new(&other, B, 2, 1, 0)]
    }

    #[test]
    fn a_refused_result_from_a_new_publisher_disowns_the_old_one_without_a_seen_loss() {
        // Publisher A's registration is in use. A ends and B takes the bone's service over
        // between two of the supervisor's checks: the link never looks dead, B's heartbeats
        // keep it fresh. B's result is refused (marked invalid, or of another model): A's
        // registration must stop being usable all the same — the live publisher disowns it.
        let [invalid, wrong_model] = refused_by_b();
        // A damaged message names nobody: no loss from it.
        let mut damaged = from(B, Bone::Femur, 3.0, 1);
        damaged.checksum ^= 1;
        for refused in [invalid, wrong_model] {
            let (mut src, mut intake) = usable(Bone::Femur, 500_000_000);
            src.publish(Bone::Femur, damaged);
            intake.update(&mut src, 1);
            assert!(intake.all_usable(), "a damaged message disowned A");
            src.publish(Bone::Femur, refused);
            let ev = intake.update(&mut src, 2);
            assert!(
                ev.contains(&IntakeEvent::PublisherLost(Bone::Femur)),
                "{ev:?}"
            );
            assert!(!intake.all_usable());
            assert!(!intake.slot(Bone::Femur).publisher_alive());
            // Only a valid message after the loss ends it (here B's, a new registration).
            src.publish(Bone::Femur, from(B, Bone::Femur, 3.0, 2));
            let ev = intake.update(&mut src, 3);
            assert!(
                ev.contains(&IntakeEvent::PublisherBack(Bone::Femur)),
                "{ev:?}"
            );
            assert!(intake.all_usable());
        }
    }

    #[test]
    fn a_lost_publishers_registration_is_not_revived_by_another_publishers_refused_one() {
        // Publisher A's registration is in use; A ends; B starts on the bone's service (the
        // link is alive again) but its result is refused (marked invalid, or of a model the
        // plan does not name). A's registration must not become usable again: its publisher
        // is gone, and the live one disowns it.
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[Bone::Femur]), 500_000_000);
        let first = from(A, Bone::Femur, 0.0, 1);
        src.publish(Bone::Femur, first);
        intake.update(&mut src, 0);
        intake.take_all_into_use();
        assert!(intake.all_usable());
        src.set_link(
            Bone::Femur,
            LinkStatus {
                alive: false,
                ..LinkStatus::FRESH
            },
        );
        assert_eq!(
            intake.update(&mut src, 1).as_slice(),
            &[IntakeEvent::PublisherLost(Bone::Femur)]
        );
        src.set_link(Bone::Femur, LinkStatus::FRESH);
        let [invalid, wrong_model] = refused_by_b();
        for (t, refused) in [(2, invalid), (3, wrong_model), (4, invalid)] {
            src.publish(Bone::Femur, refused);
            let ev = intake.update(&mut src, t);
            assert!(
                !ev.contains(&IntakeEvent::PublisherBack(Bone::Femur)),
                "{ev:?}"
            );
            assert!(!intake.all_usable());
            assert!(!intake.slot(Bone::Femur).publisher_alive());
            assert_eq!(
                intake.slot(Bone::Femur).latest.map(|r| r.id),
                Some(id_of(&first))
            );
        }
        // B then publishes the identical registration (the same data registered again): the
        // same registration, from a live publisher.
        src.publish(Bone::Femur, from(B, Bone::Femur, 0.0, 3));
        let ev = intake.update(&mut src, 5);
        assert!(
            ev.contains(&IntakeEvent::PublisherBack(Bone::Femur)),
            "{ev:?}"
        );
        assert!(intake.all_usable());
        assert!(!intake.slot(Bone::Femur).superseded());
    }

    #[test]
    fn a_registration_read_before_the_first_liveness_check_is_not_a_lost_publisher() {
        let mut src = FixedRegistrations::new();
        let mut intake = RegistrationIntake::new(&bound(&[Bone::Tibia]), 500_000_000);
        // The message is in shared memory; the supervisor has not reported the link yet.
        src.set_link(
            Bone::Tibia,
            LinkStatus {
                alive: false,
                heartbeat_age_ns: u64::MAX,
                verdict_age_ns: u64::MAX,
            },
        );
        src.publish(Bone::Tibia, msg(Bone::Tibia, 1));
        let ev = intake.update(&mut src, 0);
        assert!(
            matches!(ev.as_slice(), [IntakeEvent::Received { .. }]),
            "{ev:?}"
        );
        assert!(!intake.all_usable());
        src.set_link(Bone::Tibia, LinkStatus::FRESH);
        assert!(intake.update(&mut src, 1).is_empty());
        assert!(intake.all_usable());
    }
}
