//! The registration process killed mid-cut: a real `tka-register` process publishing over
//! iceoryx2 (built by the workspace's test command, found in `target/<profile>/`), SIGKILLed
//! while the controller's session mills the tibia; the controller must pause with the
//! publisher-lost reason, and a resume must be stopped by the gate. Its own test binary:
//! after the kill the loop runs on the wall clock.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use sim::run::faults::{Fault, Reaction};

#[test]
fn killing_the_registration_process_mid_cut_pauses_and_the_gate_refuses_to_resume() {
    // Fail loudly, with the command that builds it, when tka-register is missing.
    tests::workspace_exe("tka-register").unwrap();
    let r = tests::run_fault(Fault::RegistrationProcessKilled).unwrap();
    assert!(r.passed, "{}", tests::describe(&r));
    assert_eq!(r.expected_reaction, Reaction::Pause);
    assert!(
        r.reason
            .starts_with("registration_publisher_lost (tibia): paused")
            && r.reason.ends_with("registration_publisher_lost"),
        "{}",
        r.reason
    );
    for check in [
        "process killed",
        "resume stopped by the gate",
        "at rest in time",
    ] {
        let c = r.check(check).unwrap();
        assert!(c.ok, "{check}: {}", c.detail);
    }
}
