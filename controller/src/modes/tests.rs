//! The mode machine's transitions, one scenario per test.

use super::*;
use OperatorCommand as Op;
use safety::Reason;

fn ready() -> ModeMachine {
    let mut m = ModeMachine::new();
    m.handle(Event::StartupComplete);
    m.handle(Event::RegistrationsReady(true));
    assert_eq!(m.mode(), Mode::Ready);
    m
}

fn to(outcome: Outcome) -> Mode {
    match outcome {
        Outcome::Transition(t) => t.to,
        other => panic!("expected a transition, got {other:?}"),
    }
}

#[test]
fn nominal_job() {
    let mut m = ready();
    assert_eq!(to(m.handle(Event::Operator(Op::Start))), Mode::Executing);
    assert_eq!(to(m.handle(Event::Operator(Op::Pause))), Mode::Paused);
    assert_eq!(to(m.handle(Event::Operator(Op::Resume))), Mode::Executing);
    assert_eq!(to(m.handle(Event::JobFinished)), Mode::Done);
    assert!(!m.job_active());
}

#[test]
fn no_start_without_registrations() {
    let mut m = ModeMachine::new();
    m.handle(Event::StartupComplete);
    assert!(matches!(
        m.handle(Event::Operator(Op::Start)),
        Outcome::Refused(_)
    ));
    assert_eq!(m.mode(), Mode::Idle);
    m.handle(Event::RegistrationsReady(true));
    m.handle(Event::RegistrationsReady(false));
    assert_eq!(m.mode(), Mode::Idle);
}

#[test]
fn new_registration_mid_cut_needs_acceptance() {
    let mut m = ready();
    m.handle(Event::Operator(Op::Start));
    let t = m.handle(Event::Registration(
        Bone::Femur,
        RegistrationHazard::NewRegistration,
    ));
    assert_eq!(to(t), Mode::Paused);
    assert!(matches!(
        m.handle(Event::Operator(Op::Resume)),
        Outcome::Refused(_)
    ));
    assert_eq!(
        m.handle(Event::Operator(Op::AcceptRegistration)),
        Outcome::Noted
    );
    assert_eq!(to(m.handle(Event::Operator(Op::Resume))), Mode::Executing);
}

#[test]
fn new_registration_before_start_leaves_ready_until_accepted() {
    let mut m = ready();
    let t = m.handle(Event::Registration(
        Bone::Tibia,
        RegistrationHazard::NewRegistration,
    ));
    assert_eq!(to(t), Mode::Idle);
    assert_eq!(m.awaiting_acceptance(), Some(Bone::Tibia));
    // Ready is not re-earned, and Start says why.
    assert_eq!(m.handle(Event::RegistrationsReady(true)), Outcome::None);
    match m.handle(Event::Operator(Op::Start)) {
        Outcome::Refused(r) => assert!(r.why.contains("accepted"), "{}", r.why),
        other => panic!("start taken: {other:?}"),
    }
    assert_eq!(
        m.handle(Event::Operator(Op::AcceptRegistration)),
        Outcome::Noted
    );
    assert_eq!(to(m.handle(Event::RegistrationsReady(true))), Mode::Ready);
    assert_eq!(to(m.handle(Event::Operator(Op::Start))), Mode::Executing);
}

#[test]
fn abort_keeps_a_new_registration_waiting() {
    let mut m = ready();
    m.handle(Event::Operator(Op::Start));
    m.handle(Event::Registration(
        Bone::Femur,
        RegistrationHazard::NewRegistration,
    ));
    assert_eq!(to(m.handle(Event::Operator(Op::Abort))), Mode::Idle);
    assert_eq!(m.awaiting_acceptance(), Some(Bone::Femur));
    assert_eq!(m.handle(Event::RegistrationsReady(true)), Outcome::None);
}

#[test]
fn publisher_loss_pauses() {
    let mut m = ready();
    m.handle(Event::Operator(Op::Start));
    let t = m.handle(Event::Registration(
        Bone::Tibia,
        RegistrationHazard::PublisherLost,
    ));
    assert_eq!(to(t), Mode::Paused);
    assert_eq!(m.awaiting_acceptance(), None);
}

#[test]
fn gate_stops_latch_until_the_gate_resets() {
    let mut m = ready();
    m.handle(Event::Operator(Op::Start));
    assert_eq!(
        to(m.handle(Event::GateStop(Reason::CuttingOverload))),
        Mode::ProtectiveStop
    );
    // The operator's reset is only noted: the gate decides.
    assert_eq!(m.handle(Event::Operator(Op::Reset)), Outcome::Noted);
    assert_eq!(m.mode(), Mode::ProtectiveStop);
    assert!(matches!(
        m.handle(Event::Operator(Op::Resume)),
        Outcome::Refused(_)
    ));
    assert_eq!(to(m.handle(Event::GateReset)), Mode::Paused);
}

#[test]
fn faults_latch_until_cleared_and_reset() {
    let mut m = ready();
    assert_eq!(
        to(m.handle(Event::Fault(HardwareFault::ForceSensor))),
        Mode::Fault
    );
    assert!(matches!(
        m.handle(Event::Operator(Op::Reset)),
        Outcome::Refused(_)
    ));
    m.handle(Event::FaultCleared);
    assert_eq!(to(m.handle(Event::Operator(Op::Reset))), Mode::Idle);
}

#[test]
fn jog_returns_where_it_came_from() {
    let mut m = ready();
    m.handle(Event::Operator(Op::Start));
    m.handle(Event::Operator(Op::Pause));
    assert_eq!(
        to(m.handle(Event::Operator(Op::JogOn(JogMode::InPlane)))),
        Mode::Jog
    );
    assert_eq!(m.jog_mode(), JogMode::InPlane);
    assert_eq!(to(m.handle(Event::Operator(Op::JogOff))), Mode::Paused);
    // Not from Executing: the job must be paused first.
    m.handle(Event::Operator(Op::Resume));
    assert!(matches!(
        m.handle(Event::Operator(Op::JogOn(JogMode::Free))),
        Outcome::Refused(_)
    ));
}

#[test]
fn shutting_down_is_final() {
    let mut m = ready();
    m.handle(Event::Operator(Op::Start));
    let t = m.handle(Event::Shutdown(ShutdownCause::Sigterm));
    assert_eq!(to(t), Mode::ShuttingDown);
    assert!(!m.job_active());
    for e in [
        Event::GateStop(Reason::Shutdown),
        Event::Fault(HardwareFault::Robot),
        Event::RegistrationsReady(true),
        Event::JobFinished,
        Event::GateReset,
    ] {
        assert_eq!(m.handle(e), Outcome::None, "{e:?}");
    }
    assert!(matches!(
        m.handle(Event::Operator(Op::Resume)),
        Outcome::Refused(_)
    ));
    assert_eq!(m.handle(Event::Operator(Op::EStop)), Outcome::Noted);
    assert_eq!(m.mode(), Mode::ShuttingDown);
}

#[test]
fn abort_ends_the_job() {
    let mut m = ready();
    m.handle(Event::Operator(Op::Start));
    assert_eq!(to(m.handle(Event::Operator(Op::Abort))), Mode::Idle);
    assert!(!m.job_active());
    // Ready is earned again from the registrations.
    assert_eq!(to(m.handle(Event::RegistrationsReady(true))), Mode::Ready);
}

/// The log's JSON of a cause is a public contract: the enums serialise to the codes the log
/// always had (`{"gate_stop":"estop"}`, `{"loop":"ik_no_solution"}`).
#[test]
fn causes_serialise_to_the_codes_the_log_always_had() {
    let json = |c: Cause| serde_json::to_value(c).unwrap();
    assert_eq!(
        json(Cause::GateStop(Reason::EStop)),
        serde_json::json!({"gate_stop": "estop"})
    );
    assert_eq!(
        json(Cause::Loop(LoopPause::IkNoSolution)),
        serde_json::json!({"loop": "ik_no_solution"})
    );
    assert_eq!(
        json(Cause::Operator(Op::Start)),
        serde_json::json!({"operator": "start"})
    );
    for r in Reason::ALL {
        assert_eq!(json(Cause::GateStop(*r))["gate_stop"], r.code());
    }
    assert_eq!(StopReason::Gate(Reason::WrenchStale).code(), "wrench_stale");
    assert_eq!(
        StopReason::Fault(HardwareFault::ForceSensor).code(),
        "force_sensor_fault"
    );
}

/// Every cause of a transition into Paused is counted under its own code.
#[test]
fn pause_causes_have_the_codes_of_stats_json() {
    let of = |c: Cause| PauseCause::of(&c).code();
    assert_eq!(of(Cause::Operator(Op::Pause)), "operator");
    assert_eq!(of(Cause::Operator(Op::JogOff)), "operator");
    let bone = Bone::Tibia;
    assert_eq!(
        of(Cause::Registration(bone, RegistrationHazard::PublisherLost)),
        "registration_publisher_lost"
    );
    assert_eq!(
        of(Cause::Registration(
            bone,
            RegistrationHazard::NewRegistration
        )),
        "registration_new"
    );
    assert_eq!(
        of(Cause::Registration(bone, RegistrationHazard::Rejected)),
        "registration_rejected"
    );
    assert_eq!(of(Cause::ResetAccepted), "reset_after_stop");
    assert_eq!(of(Cause::Loop(LoopPause::IkNoSolution)), "ik_no_solution");
}
