//! The fault campaign in process, on simulated time: each fault injected into the controller's
//! real loop on the simulated arm, sensor and tibia (mid-cut on the finishing layer, or in
//! force-guided jog), and the plan faults. Every test asserts the scenario's checks — the
//! reaction, the stop time against its category's bound, the burr within 0.1 mm of the plane,
//! nothing removed outside the prism, the reason in the controller's log — and pins the reason.
//! The same scenarios are `tka-sim faults` (`sim::run::faults`).
//!
//! The killed registration process and the serial link are in `faults_ipc.rs` and
//! `faults_serial.rs` (they run on the wall clock, one at a time).

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use sim::run::faults::{Fault, FaultResult, Reaction};

fn passed(fault: Fault) -> FaultResult {
    let r = tests::run_fault(fault).unwrap();
    assert!(r.passed, "{}", tests::describe(&r));
    r
}

fn check_ok(r: &FaultResult, name: &str) {
    let c = r
        .check(name)
        .unwrap_or_else(|| panic!("{}: no check {name}", r.fault));
    assert!(c.ok, "{}: {}: {}", r.fault, name, c.detail);
}

#[test]
fn a_new_registration_mid_cut_pauses_on_the_path_until_accepted() {
    let r = passed(Fault::NewRegistration);
    assert_eq!(r.expected_reaction, Reaction::Pause);
    assert!(
        r.reason.starts_with("new_registration (tibia)"),
        "{}",
        r.reason
    );
    check_ok(&r, "at rest on the path");
    // Resume is refused until the operator accepts the new registration.
    assert_eq!(
        r.check("waits for the operator").map(|c| c.detail.as_str()),
        Some("resume refused after a second at rest")
    );
}

#[test]
fn a_corrupt_registration_message_is_rejected_and_pauses() {
    let r = passed(Fault::CorruptRegistration);
    assert!(r.reason.ends_with("registration_checksum"), "{}", r.reason);
    check_ok(&r, "registration in use kept");
}

#[test]
fn a_nan_registration_message_is_rejected_and_pauses() {
    let r = passed(Fault::NanRegistration);
    assert!(
        r.reason.ends_with("registration_not_finite"),
        "{}",
        r.reason
    );
    check_ok(&r, "registration in use kept");
}

#[test]
fn a_stale_force_sensor_stops_category_2() {
    let r = passed(Fault::ForceSensorStale);
    assert_eq!(r.reason, "wrench_stale");
    assert_eq!(r.expected_reaction, Reaction::StopCat2);
    // Detected when the samples are older than the gate allows (20 cycles at 1 kHz).
    let d = r.detected_ms.unwrap();
    assert!((19.0..=22.0).contains(&d), "{d} ms");
}

#[test]
fn a_disconnected_force_sensor_is_a_fault_that_brakes_to_a_hold() {
    let r = passed(Fault::ForceSensorDisconnected);
    assert_eq!(r.reason, "force_sensor_fault");
    assert_eq!(r.expected_reaction, Reaction::FaultHold);
}

#[test]
fn a_force_spike_above_the_cutting_limit_stops_category_2() {
    let r = passed(Fault::ForceSpike);
    assert_eq!(r.reason, "cutting_overload");
}

#[test]
fn a_silent_robot_link_is_stopped_by_the_servo_watchdog() {
    // The last state keeps being returned until the link times out; it does not advance, so
    // it ages and the gate stops on a stale measurement first (before the source stamp, the
    // repeated state counted as fresh until the link's timeout).
    let r = passed(Fault::RobotLinkTimeout);
    assert_eq!(r.reason, "measurement_stale");
    assert_eq!(r.expected_reaction, Reaction::ServoWatchdog);
    check_ok(&r, "the link fault is logged too");
}

#[test]
fn a_streak_of_loop_overruns_stops_category_1() {
    let r = passed(Fault::LoopOverruns);
    assert_eq!(r.reason, "overrun_streak");
    assert_eq!(r.expected_reaction, Reaction::StopCat1);
}

#[test]
fn the_emergency_stop_drops_the_drives_in_the_same_cycle() {
    let r = passed(Fault::EmergencyStop);
    assert_eq!(r.reason, "estop");
    check_ok(&r, "drives off in the same cycle");
    assert_eq!(r.detected_ms, Some(0.0));
}

#[test]
fn releasing_the_enabling_device_in_jog_stops_without_speeding_up() {
    // Before the jog sent its velocity feed-forward, the servos lagged the setpoint and the
    // stopping ramp's feed-forward came on top: the arm sped up to twice its speed while
    // "stopping" (campaign finding, fixed in controller/src/app/cycle.rs).
    let r = passed(Fault::EnablingReleasedInJog);
    assert_eq!(r.reason, "enabling_released");
    check_ok(&r, "slows down while stopping");
    check_ok(&r, "released at speed");
}

#[test]
fn a_joint_limit_approached_in_jog_stops_inside_the_hard_limit() {
    let r = passed(Fault::JointLimit);
    assert_eq!(r.reason, "joint_position_limit");
    check_ok(&r, "joint limit respected");
}

#[test]
fn the_workspace_boundary_approached_in_jog_is_never_crossed() {
    let r = passed(Fault::WorkspaceBoundary);
    check_ok(&r, "workspace respected");
}

#[test]
fn an_unreachable_plan_is_refused_naming_the_waypoint() {
    let r = passed(Fault::UnreachablePlan);
    assert!(
        r.reason.contains("layer") && r.reason.contains("at CT ("),
        "{}",
        r.reason
    );
    assert_eq!(r.stop_ms, Some(0.0));
}

#[test]
fn a_plan_with_a_bad_plane_is_refused_naming_the_field() {
    let r = passed(Fault::BadPlane);
    assert!(r.reason.contains(": planes[0].normal: "), "{}", r.reason);
}

#[test]
fn an_encoder_offset_is_a_tracking_error_stopped_before_the_servo_moves_the_arm() {
    // With the old 0.03 rad per joint nothing reacted, and the servo took the burr ~1 mm into
    // the bone that stays.
    let r = passed(Fault::EncoderOffset);
    assert_eq!(r.reason, "tracking_error");
    assert_eq!(r.expected_reaction, Reaction::StopCat0);
    check_ok(&r, "the offset would overcut");
    assert!(r.max_burr_beyond_plane_mm < 0.05, "{r:?}");
}

#[test]
fn a_servo_repeating_its_state_goes_stale_and_stops_category_1() {
    let r = passed(Fault::FrozenFeedback);
    assert_eq!(r.reason, "measurement_stale");
    assert_eq!(r.expected_reaction, Reaction::StopCat1);
    assert!(r.detected_ms.unwrap() <= 7.0, "{:?}", r.detected_ms);
}

#[test]
fn a_servo_lag_spike_is_stopped_on_the_tracking_error() {
    let r = passed(Fault::ServoLagSpike);
    assert_eq!(r.reason, "tracking_error");
    check_ok(&r, "slows down while stopping");
}

#[test]
fn a_drifting_joint_is_stopped_by_the_measured_burr_against_the_plane() {
    let r = passed(Fault::JointDrift);
    assert_eq!(r.reason, "measured_beyond_constraint");
    check_ok(&r, "the measured burr against the plane stopped it");
}

#[test]
fn a_trajectory_without_its_constraints_stops_at_the_first_plunge() {
    let r = passed(Fault::MissingConstraint);
    assert_eq!(r.reason, "constraint_missing");
    assert_eq!(r.expected_reaction, Reaction::StopCat2);
    check_ok(&r, "no bone cut without its constraint");
}

#[test]
fn sigterm_mid_cut_is_a_controlled_stop_then_the_drives_off() {
    let r = passed(Fault::SigtermMidCut);
    assert_eq!(r.expected_reaction, Reaction::StopCat1);
    check_ok(&r, "drives off before the end");
    assert!(r.reason.contains("shutdown (sigterm)"), "{}", r.reason);
}

#[test]
fn boot_leaves_the_drives_off_until_the_operator_powers_them() {
    let r = passed(Fault::BootStaysPoweredOff);
    check_ok(&r, "drives off until power on");
    check_ok(&r, "power on powers them");
}

#[test]
fn the_whole_job_rides_through_this_machines_late_wake_ups() {
    let r = passed(Fault::JitterTrace);
    assert_eq!(r.expected_reaction, Reaction::RidesThrough);
    check_ok(&r, "the trace skips deadlines");
    assert!(r.max_overcut_mm <= 0.1, "{}", r.max_overcut_mm);
}

/// The finished planes of a bone-motion scenario after its recovery, against the moved bone.
fn finished_within_goal(r: &FaultResult) {
    let a = r.recovery.as_ref().expect("a recovery");
    assert!(a.done, "{}", tests::describe(r));
    for (plane, mm, deg) in &a.planes {
        assert!(
            mm.is_some_and(|e| e <= 1.0) && deg.is_some_and(|e| e <= 1.0),
            "{plane}: {mm:?} mm, {deg:?}°"
        );
    }
}

#[test]
fn a_slip_into_the_burr_mid_finishing_stops_in_50_ms_then_is_re_registered_and_finished() {
    let r = passed(Fault::BoneSlip1Finishing);
    assert_eq!(r.expected_reaction, Reaction::StopCat1);
    assert!(r.stop_ms.is_some_and(|s| s <= 50.0), "{:?}", r.stop_ms);
    // The slip carried 0.8 mm of bone into the spinning burr: measured, not hidden.
    assert!(r.max_overcut_mm > 0.5, "{}", r.max_overcut_mm);
    check_ok(&r, "bone motion latched");
    check_ok(&r, "re-registered, accepted, resumed, done");
    finished_within_goal(&r);
}

#[test]
fn a_slip_during_a_rapid_stops_and_the_job_resumes_on_the_new_registration() {
    let r = passed(Fault::BoneSlip3Rapid);
    assert_eq!(r.reason, "bone_motion");
    finished_within_goal(&r);
}

#[test]
fn a_creep_is_stopped_at_the_threshold_and_recovered_once_the_fixation_is_tightened() {
    let r = passed(Fault::BoneCreep);
    assert_eq!(r.reason, "bone_motion");
    let rec = &r.recovery.as_ref().unwrap().recovery;
    assert!(rec.true_move_mm > 0.25, "{rec:?}");
    finished_within_goal(&r);
}

#[test]
fn a_monitor_dropout_stops_and_the_bone_is_registered_again_before_cutting_on() {
    let r = passed(Fault::BoneMonitorDropout);
    assert_eq!(r.reason, "bone_motion_monitor_stale");
    assert_eq!(r.expected_reaction, Reaction::StopCat2);
    finished_within_goal(&r);
}
