//! A burst of corrupted frames on the joint-servo serial link (`ServoLink` over a pty to the
//! simulated servo controller), with the controller's loop on the wall clock: the driver reports
//! the burst, the controller faults and brakes the arm to a hold, the reason in its log. Its
//! own test binary: wall-clock timing must not share the cores with the simulated scenarios.
//! With it, the operator's safety inputs on the serial backend (protocol version 2): the
//! hardware e-stop, and software over iceoryx2 that may press it but not release it.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::{Mutex, MutexGuard, PoisonError};

use sim::run::faults::{Fault, FaultResult, Reaction};

/// One scenario at a time: each keeps wall-clock time against its own simulated servo.
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The stops a stalled machine causes (a VM pausing the loop's thread past its 10 ms deadline,
/// a late servo frame), as the result's reason begins.
const STALLS: [&str; 5] = [
    "timing_invalid",
    "overrun_streak",
    "measurement_stale",
    "wrench_stale",
    "robot_link_fault",
];

/// `fault`'s scenario, run again (up to three times in all) when the machine stalled the loop
/// into a stop before the fault was injected: that run says nothing of the behaviour under
/// test, which a run that reached the injection is judged on in full. Measured here: the burst
/// scenario stopped so (`timing_invalid`, a 10 ms deadline missed) in 1 of 15 runs of this file
/// alone on the machine, and once in a run of the whole suite.
fn run_serial(fault: Fault) -> FaultResult {
    let mut attempt = 1;
    loop {
        let r = tests::run_fault(fault).unwrap();
        let stalled = !r.passed
            && r.injected.starts_with("never")
            && STALLS.iter().any(|s| r.reason.starts_with(s));
        if !stalled || attempt == 3 {
            return r;
        }
        eprintln!(
            "{}: run {attempt} stalled before the injection ({}): again",
            fault.name(),
            r.reason
        );
        attempt += 1;
    }
}

#[test]
fn a_burst_of_crc_errors_on_the_servo_link_faults_and_brakes_to_a_hold() {
    let _one = one_at_a_time();
    let r = run_serial(Fault::SerialCrcBurst);
    assert!(r.passed, "{}", tests::describe(&r));
    assert_eq!(r.expected_reaction, Reaction::FaultHold);
    assert!(
        r.reason
            .starts_with("robot_link_fault (servo link: 3 corrupted frames in a row"),
        "{}",
        r.reason
    );
}

#[test]
fn the_hardware_estop_is_a_category_0_stop_and_the_servo_cuts_power_itself() {
    let _one = one_at_a_time();
    let r = run_serial(Fault::HardwareEstop);
    assert!(r.passed, "{}", tests::describe(&r));
    assert_eq!(r.expected_reaction, Reaction::StopCat0);
    assert_eq!(r.reason, "estop");
}

#[test]
fn software_over_iceoryx2_may_press_the_estop_but_not_release_it_nor_enable() {
    let _one = one_at_a_time();
    let r = run_serial(Fault::IpcCannotReleaseEstop);
    assert!(r.passed, "{}", tests::describe(&r));
    for c in [
        "software cannot release it",
        "software cannot enable",
        "the button's cycle releases it",
    ] {
        assert!(
            r.check(c).is_some_and(|c| c.ok),
            "{c}: {}",
            tests::describe(&r)
        );
    }
}
