//! The stopping behaviour of each category, latching and reset, escalation, monitored
//! standstill, and the guarantee that a stop from cutting ends inside the plane tolerance.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::*;
use safety::{
    Decision, DriveState, GateConfig, JOINTS, Joints, MotionContext, Outcome, Reason, SafetyError,
    StopCategory, StopPhase,
};

/// Mixed joint speeds, so that a path-preserving stop is visible (rad/s).
const V: Joints = [0.3, -0.2, 0.25, 0.5, 0.1, -0.4];

fn arm_cfg() -> GateConfig {
    let mut c = GateConfig::default();
    c.tcp_speed.rapid_m_s = 10.0;
    c
}

/// The serial arm moving at `V` in a rapid move.
fn moving_arm(cfg: GateConfig) -> Rig<SerialArm> {
    let mut rig = Rig::ready(cfg, SerialArm, ARM_HOME);
    let d = rig.cruise(MotionContext::Rapid, V, 200);
    assert_eq!(d.outcome, Outcome::Pass, "at cruise speed: {d:?}");
    rig
}

/// Runs cycles with `spoil` until the stop is at rest (at most 2 s); returns the decisions.
fn run_stop(rig: &mut Rig<SerialArm>, spoil: impl Fn(&mut safety::GateInput<'_>)) -> Vec<Decision> {
    let mut out = Vec::new();
    for _ in 0..2000 {
        let q = rig.offset(V.map(|v| v * rig.dt_s));
        let mut i = rig.input(MotionContext::Rapid, q);
        spoil(&mut i);
        let d = rig.step(&i).decision;
        out.push(d);
        if d.stop_phase == Some(StopPhase::AtRest) {
            break;
        }
    }
    out
}

/// Checks a controlled stop: every cycle within the acceleration limits, the velocity shrinking
/// along the initial direction, at rest within the configured bound.
fn assert_controlled_stop(cfg: &GateConfig, ds: &[Decision], cat: StopCategory, rest: DriveState) {
    let amax = cfg.joints.max_acceleration_rad_s2;
    let mut prev = V;
    for (k, d) in ds.iter().enumerate() {
        assert_eq!(d.outcome, Outcome::Stop(cat), "cycle {k}: {d:?}");
        for j in 0..JOINTS {
            let a = (d.qd_rad_s[j] - prev[j]).abs() / 0.001;
            assert!(
                a <= amax[j] * (1.0 + 1e-9),
                "cycle {k} joint {j}: {a} rad/s²"
            );
            // Path-preserving: the same direction, shrinking.
            assert!(d.qd_rad_s[j] * V[j] >= 0.0 && d.qd_rad_s[j].abs() <= prev[j].abs() + 1e-15);
            let ratio = d.qd_rad_s[j] / V[j];
            assert!((ratio - d.qd_rad_s[0] / V[0]).abs() < 1e-9, "synchronised");
        }
        prev = d.qd_rad_s;
    }
    let last = ds.last().unwrap();
    assert_eq!(last.stop_phase, Some(StopPhase::AtRest));
    assert_eq!(last.drive, rest);
    assert!(last.qd_rad_s.iter().all(|v| *v == 0.0));
    let t = last.stop_elapsed_s;
    assert!(t <= cfg.stop.max_controlled_stop_s, "stopped in {t} s");
    // The worst joint (J4: 0.5 rad/s at 8 rad/s²) needs 62.5 ms; the synchronised stop takes
    // exactly the longest joint's time, to the cycle.
    let need = (0..JOINTS)
        .map(|j| V[j].abs() / amax[j])
        .fold(0.0, f64::max);
    assert!((t - need).abs() <= 0.0011, "{t} s vs {need} s");
    for d in &ds[..ds.len() - 1] {
        assert_eq!(d.drive, DriveState::Follow, "drives powered while braking");
    }
}

#[test]
fn category_0_powers_off_in_the_same_cycle() {
    let mut rig = moving_arm(arm_cfg());
    let ds = run_stop(&mut rig, |i| i.estop_pressed = true);
    let d = ds[0];
    assert_eq!(ds.len(), 1);
    assert_eq!(d.outcome, Outcome::Stop(StopCategory::Cat0));
    assert_eq!(
        (d.drive, d.stop_phase),
        (DriveState::PowerOff, Some(StopPhase::AtRest))
    );
    assert_eq!(d.first, Some(Reason::EStop));
    // While off, the command follows the measured arm (it coasts on its brakes).
    rig.q_measured[0] += 0.001;
    let d = rig.idle();
    assert_eq!(d.drive, DriveState::PowerOff);
    assert_eq!(d.q_rad, rig.q_measured);
}

#[test]
fn category_1_brakes_within_limits_then_powers_off() {
    let cfg = arm_cfg();
    let mut rig = moving_arm(cfg.clone());
    let ds = run_stop(&mut rig, |i| i.overrun_streak = 10);
    assert_eq!(ds[0].first, Some(Reason::OverrunStreak));
    assert_controlled_stop(&cfg, &ds, StopCategory::Cat1, DriveState::PowerOff);
}

#[test]
fn a_shutdown_brakes_within_limits_powers_off_and_refuses_reset() {
    // Issue 12: the run ends (quit, SIGINT, SIGTERM) with the arm moving: a controlled stop
    // along the path, then the drives off, and no reset while the run is ending.
    let cfg = arm_cfg();
    let mut rig = moving_arm(cfg.clone());
    let ds = run_stop(&mut rig, |i| i.shutdown = true);
    assert_eq!(ds[0].first, Some(Reason::Shutdown));
    assert!(ds.len() > 5, "braked over several cycles: {}", ds.len());
    assert_controlled_stop(&cfg, &ds, StopCategory::Cat1, DriveState::PowerOff);
    assert_eq!(
        rig.gate.reset(),
        Err(SafetyError::ResetRefused(Reason::Shutdown))
    );
}

#[test]
fn a_shutdown_escalates_a_category_2_hold_to_power_off() {
    let cfg = arm_cfg();
    let mut rig = moving_arm(cfg.clone());
    let ds = run_stop(&mut rig, |i| i.enabling_held = false);
    assert_eq!(ds.last().unwrap().drive, DriveState::Hold);
    let mut i = rig.input(MotionContext::Idle, *rig.gate.released_q());
    i.shutdown = true;
    i.enabling_held = false;
    let d = rig.step(&i).decision;
    assert_eq!(
        (d.outcome, d.drive),
        (Outcome::Stop(StopCategory::Cat1), DriveState::PowerOff)
    );
}

#[test]
fn category_2_brakes_within_limits_then_holds() {
    let cfg = arm_cfg();
    let mut rig = moving_arm(cfg.clone());
    let ds = run_stop(&mut rig, |i| i.enabling_held = false);
    assert_eq!(ds[0].first, Some(Reason::EnablingReleased));
    assert_controlled_stop(&cfg, &ds, StopCategory::Cat2, DriveState::Hold);
    let held = ds.last().unwrap().q_rad;
    for _ in 0..10 {
        let d = rig.go(MotionContext::Rapid, rig.offset(V.map(|v| v * 0.001)));
        assert_eq!(
            (d.drive, d.q_rad),
            (DriveState::Hold, held),
            "holds, ignoring requests"
        );
    }
}

#[test]
fn a_stop_at_rest_powers_off_at_once_for_category_1() {
    let mut rig = Rig::ready(arm_cfg(), SerialArm, ARM_HOME);
    let q = *rig.gate.released_q();
    let mut i = rig.input(MotionContext::Idle, q);
    i.measured_age_cycles = 50;
    let d = rig.step(&i).decision;
    assert_eq!(
        (d.outcome, d.drive),
        (Outcome::Stop(StopCategory::Cat1), DriveState::PowerOff)
    );
}

#[test]
fn stops_latch_until_reset_and_reset_waits_for_the_cause_and_the_ramp() {
    let mut rig = moving_arm(arm_cfg());
    let q = rig.offset(V.map(|v| v * 0.001));
    let mut i = rig.input(MotionContext::Rapid, q);
    i.enabling_held = false;
    rig.step(&i);
    assert_eq!(rig.gate.reset(), Err(SafetyError::StopInProgress));
    let ds = run_stop(&mut rig, |i| i.enabling_held = false);
    assert_eq!(ds.last().unwrap().stop_phase, Some(StopPhase::AtRest));
    assert_eq!(
        rig.gate.reset(),
        Err(SafetyError::ResetRefused(Reason::EnablingReleased))
    );
    // The cause is gone (the enabling device is held again), but the stop stays latched.
    let d = rig.go(MotionContext::Rapid, *rig.gate.released_q());
    assert_eq!(d.outcome, Outcome::Stop(StopCategory::Cat2));
    assert_eq!(d.first, Some(Reason::EnablingReleased));
    assert!(d.active.is_empty(), "no cause left: {d:?}");
    rig.gate.reset().unwrap();
    let d = rig.go(MotionContext::Rapid, *rig.gate.released_q());
    assert_eq!(d.outcome, Outcome::Pass);
    assert!(d.latched.is_empty() && d.first.is_none());
}

#[test]
fn a_worse_cause_escalates_a_controlled_stop_to_category_0() {
    let mut rig = moving_arm(arm_cfg());
    let q = rig.offset(V.map(|v| v * 0.001));
    let mut i = rig.input(MotionContext::Rapid, q);
    i.enabling_held = false;
    assert_eq!(rig.step(&i).decision.stop_phase, Some(StopPhase::Braking));
    let mut i = rig.input(MotionContext::Rapid, q);
    i.estop_pressed = true;
    let d = rig.step(&i).decision;
    assert_eq!(
        (d.outcome, d.drive),
        (Outcome::Stop(StopCategory::Cat0), DriveState::PowerOff)
    );
    assert_eq!(
        d.first,
        Some(Reason::EnablingReleased),
        "the first cause is kept"
    );
    assert!(d.latched.contains(Reason::EStop) && d.latched.contains(Reason::EnablingReleased));
}

#[test]
fn after_power_off_the_reset_resumes_from_where_the_arm_is() {
    let mut rig = moving_arm(arm_cfg());
    run_stop(&mut rig, |i| i.estop_pressed = true);
    // The arm coasts 5 mrad on its brakes.
    rig.q_measured[1] += 0.005;
    let coasted = rig.q_measured;
    rig.idle();
    rig.gate.reset().unwrap();
    for _ in 0..3 {
        let d = rig.idle();
        assert_eq!(
            (d.outcome, d.drive, d.q_rad),
            (Outcome::Hold, DriveState::Hold, coasted)
        );
        assert!(!d.active.contains(Reason::TrackingError));
    }
}

/// After a power-off the arm coasts on its brakes; a reset waits until it is still (every
/// joint within the velocity estimate's margin), then resumes from where it is.
#[test]
fn after_power_off_the_reset_waits_for_the_arm_to_be_still() {
    let mut rig = moving_arm(arm_cfg());
    run_stop(&mut rig, |i| i.estop_pressed = true);
    let margin = arm_cfg().measured.velocity_margin_rad_s;
    for (speed, still) in [(0.8, false), (1.01 * margin, false), (0.99 * margin, true)] {
        let q = *rig.gate.released_q();
        let mut i = rig.input(MotionContext::Idle, q);
        i.qd_measured_rad_s[1] = speed;
        rig.step(&i);
        let reset = rig.gate.reset();
        if still {
            reset.unwrap();
        } else {
            assert_eq!(reset, Err(SafetyError::StopInProgress), "at {speed} rad/s");
        }
    }
}

#[test]
fn the_estop_category_is_configurable_to_1() {
    let mut cfg = arm_cfg();
    cfg.stop.estop_category = StopCategory::Cat1;
    let mut rig = moving_arm(cfg.clone());
    let ds = run_stop(&mut rig, |i| i.estop_pressed = true);
    assert_controlled_stop(&cfg, &ds, StopCategory::Cat1, DriveState::PowerOff);
}

#[test]
fn a_category_2_hold_is_monitored_and_escalates_when_the_arm_moves() {
    let mut rig = moving_arm(arm_cfg());
    run_stop(&mut rig, |i| i.enabling_held = false);
    rig.q_measured[2] += 0.031; // pushed away from the held position
    let d = rig.idle();
    assert_eq!(
        (d.outcome, d.drive),
        (Outcome::Stop(StopCategory::Cat0), DriveState::PowerOff)
    );
    assert!(d.active.contains(Reason::TrackingError));
}

#[test]
fn going_idle_while_moving_brakes_smoothly_without_a_stop() {
    let cfg = arm_cfg();
    let mut rig = moving_arm(cfg.clone());
    let mut prev = V;
    let mut n = 0;
    loop {
        let d = rig.idle();
        assert_eq!(d.outcome, Outcome::Hold);
        for j in 0..JOINTS {
            let a = (d.qd_rad_s[j] - prev[j]).abs() / 0.001;
            assert!(a <= cfg.joints.max_acceleration_rad_s2[j] * (1.0 + 1e-9));
        }
        prev = d.qd_rad_s;
        n += 1;
        if d.drive == DriveState::Hold {
            break;
        }
        assert_eq!(d.drive, DriveState::Follow);
        assert!(n < 200);
    }
    assert!(rig.gate.stop_category().is_none());
    assert_eq!(
        rig.go(MotionContext::Rapid, *rig.gate.released_q()).outcome,
        Outcome::Pass
    );
}

#[test]
fn a_plunge_into_the_plane_is_slowed_then_stopped_inside_the_tolerance() {
    let c = test_cut(1);
    let cfg = gantry_config();
    let mut rig = Rig::ready(cfg.clone(), Gantry, GANTRY_HOME);
    let limit = 0.1 + cfg.burr_radius_m - cfg.cut_tolerance_m;
    let mut scaled_for_braking = 0;
    let mut stopped = None;
    // The trajectory plunges through the plane at 25 mm/s (below the cutting speed limit).
    for k in 0..3000 {
        let q = rig.offset(xyz(0.0, 0.0, -25e-6));
        let d = rig.go(MotionContext::Cutting(&c), q);
        assert!(
            rig.burr().z >= limit,
            "cycle {k}: released below the limit: {d:?}"
        );
        if d.active.contains(Reason::BrakingDistance) && d.outcome == Outcome::Scale {
            scaled_for_braking += 1;
        }
        if d.outcome.is_stop() {
            stopped = stopped.or(Some(d));
            if d.stop_phase == Some(StopPhase::AtRest) {
                break;
            }
        }
    }
    let d = stopped.expect("the plunge stops");
    assert_eq!(d.first, Some(Reason::CutPlane));
    assert!(scaled_for_braking > 0, "slowed before stopping");
    assert!(
        rig.burr().z >= limit && rig.burr().z < limit + 1e-4,
        "{}",
        rig.burr().z - limit
    );
}
