//! A burst of corrupted frames on the joint-servo serial link (`ServoLink` over a pty to the
//! simulated servo controller), with the controller's loop on the wall clock: the driver reports
//! the burst, the controller faults and brakes the arm to a hold, the reason in its log. Its
//! own test binary: wall-clock timing must not share the cores with the simulated scenarios.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use sim::run::faults::{Fault, Reaction};

#[test]
fn a_burst_of_crc_errors_on_the_servo_link_faults_and_brakes_to_a_hold() {
    let r = tests::run_fault(Fault::SerialCrcBurst).unwrap();
    assert!(r.passed, "{}", tests::describe(&r));
    assert_eq!(r.expected_reaction, Reaction::FaultHold);
    assert!(
        r.reason
            .starts_with("robot_link_fault (servo link: 3 corrupted frames in a row"),
        "{}",
        r.reason
    );
}
