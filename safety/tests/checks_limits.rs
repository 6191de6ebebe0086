//! One test that trips each motion-limit check and one, at the boundary, that does not: joint
//! position, velocity and acceleration, setpoint jumps, tool speed, braking distance, the
//! workspace box, keep-out zones, the cut plane and the boundary prism, and the constraint's
//! own validity. Scalable limits "trip" by slowing the motion to exactly the limit.
// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

mod common;

use common::*;
use nalgebra::{Vector2, Vector3};
use safety::{
    CutConstraint, Decision, GateConfig, JogMode, Joints, KeepOut, MotionContext, Outcome, Reason,
    StopCategory,
};

fn rig_at(cfg: GateConfig, home: Joints) -> Rig<Gantry> {
    Rig::ready(cfg, Gantry, home)
}

fn fast_cfg() -> GateConfig {
    let mut c = gantry_config();
    c.tcp_speed.rapid_m_s = 10.0;
    c
}

fn step(rig: &mut Rig<Gantry>, ctx: MotionContext<'_>, dq: Joints) -> Decision {
    let q = rig.offset(dq);
    rig.go(ctx, q)
}

fn assert_stop(d: &Decision, r: Reason) {
    assert!(d.active.contains(r), "{r} not active: {d:?}");
    assert_eq!(d.outcome, Outcome::Stop(StopCategory::Cat2), "{d:?}");
}

fn assert_scaled(d: &Decision, r: Reason) {
    assert!(d.active.contains(r), "{r} not active: {d:?}");
    assert_eq!(d.outcome, Outcome::Scale, "{d:?}");
    assert!(d.scale > 0.0 && d.scale < 1.0);
}

fn assert_clear(d: &Decision, r: Reason) {
    assert!(!d.active.contains(r), "{r} active: {d:?}");
    assert!(!d.outcome.is_stop(), "{d:?}");
}

fn wide() -> GateConfig {
    let mut c = gantry_config();
    c.workspace.max_m = Vector3::new(2.0, 2.0, 2.0);
    c
}

mod joint_position_limit {
    use super::*;
    const NEAR: Joints = [0.949999, 0.0, 0.12, 0.0, 0.0, 0.0];

    #[test]
    fn trips() {
        let mut rig = rig_at(wide(), NEAR);
        assert_stop(
            &step(&mut rig, MotionContext::Rapid, xyz(2e-6, 0.0, 0.0)),
            Reason::JointPositionLimit,
        );
    }

    #[test]
    fn does_not_trip() {
        let mut rig = rig_at(wide(), NEAR);
        assert_clear(
            &step(&mut rig, MotionContext::Rapid, xyz(0.5e-6, 0.0, 0.0)),
            Reason::JointPositionLimit,
        );
    }

    #[test]
    fn measured_beyond_the_hard_limit_trips() {
        let mut rig = rig_at(wide(), NEAR);
        let q = *rig.gate.released_q();
        let mut i = rig.input(MotionContext::Idle, q);
        i.q_measured_rad[0] = 1.0001;
        let d = rig.step(&i).decision;
        assert!(d.active.contains(Reason::JointPositionLimit) && d.outcome.is_stop());
    }

    /// A joint read past its hard limit (a wrapped encoder, a reading in the wrong unit)
    /// cannot be where the arm was released to, the margin inside: the arm is not following,
    /// and the stop powers the drives off rather than holding them on that reading.
    #[test]
    fn measured_beyond_the_hard_limit_while_released_inside_powers_off() {
        for ctx in [MotionContext::Idle, MotionContext::Rapid] {
            let mut rig = rig_at(wide(), [0.5, 0.0, 0.12, 0.0, 0.0, 0.0]);
            let q = *rig.gate.released_q();
            let mut i = rig.input(ctx, q);
            i.q_measured_rad[0] = 1.2;
            let d = rig.step(&i).decision;
            assert!(d.active.contains(Reason::JointPositionLimit), "{d:?}");
            assert!(d.active.contains(Reason::TrackingError), "{d:?}");
            assert_eq!(d.outcome, Outcome::Stop(StopCategory::Cat0), "{d:?}");
        }
    }

    #[test]
    fn jog_may_move_back_inside_but_not_further_out() {
        let inside_margin = [0.97, 0.0, 0.12, 0.0, 0.0, 0.0];
        let jog = MotionContext::Jog(JogMode::Free);
        let mut rig = rig_at(wide(), inside_margin);
        assert_clear(
            &step(&mut rig, jog, xyz(-1e-6, 0.0, 0.0)),
            Reason::JointPositionLimit,
        );
        let mut rig = rig_at(wide(), inside_margin);
        assert_stop(
            &step(&mut rig, jog, xyz(1e-6, 0.0, 0.0)),
            Reason::JointPositionLimit,
        );
        let mut rig = rig_at(wide(), inside_margin);
        assert_stop(
            &step(&mut rig, MotionContext::Rapid, xyz(-1e-6, 0.0, 0.0)),
            Reason::JointPositionLimit,
        );
    }
}

mod joint_velocity_limit {
    use super::*;

    fn at_speed() -> Rig<Gantry> {
        let mut rig = rig_at(fast_cfg(), [-0.4, 0.0, 0.12, 0.0, 0.0, 0.0]);
        rig.cruise(MotionContext::Rapid, xyz(0.499, 0.0, 0.0), 200);
        assert!((rig.last.unwrap().tcp_speed_m_s - 0.499).abs() < 1e-9);
        rig
    }

    #[test]
    fn trips() {
        let mut rig = at_speed();
        let d = step(&mut rig, MotionContext::Rapid, xyz(0.6e-3, 0.0, 0.0));
        assert_scaled(&d, Reason::JointVelocityLimit);
        assert!(
            (d.tcp_speed_m_s - 0.5).abs() < 1e-9,
            "released at the limit: {d:?}"
        );
        assert_eq!(d.first, Some(Reason::JointVelocityLimit));
    }

    #[test]
    fn does_not_trip() {
        let mut rig = at_speed();
        let d = step(&mut rig, MotionContext::Rapid, xyz(0.4995e-3, 0.0, 0.0));
        assert_clear(&d, Reason::JointVelocityLimit);
        assert_eq!(d.outcome, Outcome::Pass);
    }

    #[test]
    fn feed_forward_beyond_the_limit_is_scaled() {
        let mut rig = rig_at(fast_cfg(), GANTRY_HOME);
        let q = rig.offset(xyz(1e-6, 0.0, 0.0));
        let mut i = rig.input(MotionContext::Rapid, q);
        i.qd_request_rad_s[1] = 0.6;
        let d = rig.step(&i).decision;
        assert_scaled(&d, Reason::JointVelocityLimit);
        assert!((d.qd_rad_s[1] - 0.5).abs() < 1e-12);
    }
}

mod joint_acceleration_limit {
    use super::*;

    #[test]
    fn trips() {
        let mut rig = gantry();
        // 10 mm/s in one cycle from rest is 10 m/s²: released at 4 m/s² · 1 ms.
        let d = step(&mut rig, MotionContext::Rapid, xyz(1e-5, 0.0, 0.0));
        assert_scaled(&d, Reason::JointAccelerationLimit);
        assert!((d.tcp_speed_m_s - 0.004).abs() < 1e-9, "{d:?}");
    }

    #[test]
    fn does_not_trip() {
        let mut rig = gantry();
        let d = step(&mut rig, MotionContext::Rapid, xyz(3e-6, 0.0, 0.0));
        assert_clear(&d, Reason::JointAccelerationLimit);
        assert_eq!(d.outcome, Outcome::Pass);
    }

    /// Joint 0 of the gantry braking from 0.4 m/s at `share` of its 4 m/s² limit, sampled the
    /// way the loop samples a trajectory: each request is where the trajectory is `dt` after
    /// the last one, and the cycle after `late` covers a skipped deadline (`dt` = 2 ms). Returns
    /// the decisions of the cycles from the skip on.
    fn brake_through_a_skipped_deadline(share: f64, late: usize) -> Vec<Decision> {
        let mut rig = rig_at(fast_cfg(), GANTRY_HOME);
        let v0 = 0.4;
        rig.cruise(MotionContext::Rapid, xyz(v0, 0.0, 0.0), 120);
        let x0 = rig.gate.released_q()[0];
        let a = share * 4.0;
        let x = |t: f64| x0 + v0 * t - 0.5 * a * t * t;
        let mut t = 0.0;
        let mut out = Vec::new();
        for k in 0..60 {
            rig.dt_s = if k == late { 0.002 } else { 0.001 };
            t += rig.dt_s;
            let mut q = *rig.gate.released_q();
            q[0] = x(t);
            let d = rig.go(MotionContext::Rapid, q);
            if k >= late {
                out.push(d);
            }
        }
        out
    }

    #[test]
    fn a_skipped_deadline_does_not_turn_a_feasible_deceleration_into_a_stop() {
        // Issue 12: the chord velocity before the skip spans 2 ms, the one after 1 ms; their
        // midpoints are 1.5 ms apart, so the trajectory's 90 % deceleration changes them by
        // 1.35 times what one millisecond at the limit allows. Judged over the 1 ms of the
        // present cycle alone, that was a deceleration beyond the limit: a protective stop.
        for d in brake_through_a_skipped_deadline(0.9, 20) {
            assert_clear(&d, Reason::JointAccelerationLimit);
            assert_eq!(d.outcome, Outcome::Pass, "{d:?}");
        }
    }

    #[test]
    fn a_deceleration_beyond_the_limit_across_a_skipped_deadline_still_stops() {
        // 1.2 times the limit, measured over the time between the chords' midpoints.
        let ds = brake_through_a_skipped_deadline(1.2, 20);
        assert!(
            ds.iter()
                .any(|d| d.outcome.is_stop() && d.first == Some(Reason::JointAccelerationLimit)),
            "{:?}",
            ds.first()
        );
    }

    #[test]
    fn an_abrupt_halt_request_is_a_stop_with_a_ramp() {
        let mut rig = gantry();
        rig.cruise(MotionContext::Rapid, xyz(0.1, 0.0, 0.0), 60);
        let d = step(&mut rig, MotionContext::Rapid, xyz(0.0, 0.0, 0.0));
        assert_stop(&d, Reason::JointAccelerationLimit);
        assert!(d.tcp_speed_m_s > 0.09, "braking, not halting: {d:?}");
    }
}

mod setpoint_jump {
    use super::*;

    #[test]
    fn trips() {
        let mut rig = rig_at(fast_cfg(), GANTRY_HOME);
        assert_stop(
            &step(&mut rig, MotionContext::Rapid, xyz(0.0, 2.1e-3, 0.0)),
            Reason::SetpointJump,
        );
        let mut rig = rig_at(fast_cfg(), GANTRY_HOME);
        let q = *rig.gate.released_q();
        let mut i = rig.input(MotionContext::Rapid, q);
        i.qd_request_rad_s[0] = 2.1;
        assert_stop(&rig.step(&i).decision, Reason::SetpointJump);
    }

    #[test]
    fn does_not_trip() {
        let mut rig = rig_at(fast_cfg(), GANTRY_HOME);
        let d = step(&mut rig, MotionContext::Rapid, xyz(0.0, 1.9e-3, 0.0));
        assert_clear(&d, Reason::SetpointJump);
        assert_eq!(
            d.outcome,
            Outcome::Scale,
            "an overspeed below the jump factor is slowed"
        );
    }
}

mod tcp_speed_limit {
    use super::*;

    fn cutting_at(v: f64) -> (Rig<Gantry>, CutConstraint) {
        let c = test_cut(1);
        let mut rig = gantry();
        rig.cruise(MotionContext::Cutting(&c), xyz(v, 0.0, 0.0), 30);
        (rig, c)
    }

    #[test]
    fn trips() {
        let (mut rig, c) = cutting_at(0.0299);
        let d = step(&mut rig, MotionContext::Cutting(&c), xyz(4e-5, 0.0, 0.0));
        assert_scaled(&d, Reason::TcpSpeedLimit);
        assert!(
            d.tcp_speed_m_s <= 0.03 * (1.0 + 1e-9) && d.tcp_speed_m_s > 0.0299,
            "{d:?}"
        );
    }

    #[test]
    fn does_not_trip() {
        let (mut rig, c) = cutting_at(0.0299);
        let d = step(&mut rig, MotionContext::Cutting(&c), xyz(2.99e-5, 0.0, 0.0));
        assert_clear(&d, Reason::TcpSpeedLimit);
        assert_eq!(d.outcome, Outcome::Pass);
    }

    #[test]
    fn the_wrist_is_limited_too_when_turning_about_the_burr() {
        let mut cfg = gantry_config();
        cfg.joints.max_acceleration_rad_s2[3] = 80.0;
        let mut rig = rig_at(cfg, GANTRY_HOME);
        let roll = |w: f64| [0.0, 0.0, 0.0, w, 0.0, 0.0];
        rig.cruise(MotionContext::Rapid, roll(0.99), 40);
        let before = rig.gate.wrist_point(rig.gate.released_pose());
        let d = step(&mut rig, MotionContext::Rapid, roll(1.2e-3));
        assert_scaled(&d, Reason::TcpSpeedLimit);
        let wrist = (rig.gate.wrist_point(rig.gate.released_pose()) - before).norm() / 0.001;
        assert!(
            wrist <= 0.15 * (1.0 + 1e-9) && wrist > 0.14,
            "wrist {wrist}"
        );
        assert!(d.tcp_speed_m_s < 1e-9, "the burr centre does not move");
    }
}

mod braking_distance {
    use super::*;

    /// Burr 30 µm above the plane limit (z = 0.1029).
    fn above_plane() -> (Rig<Gantry>, CutConstraint) {
        let c = test_cut(1);
        let rig = rig_at(gantry_config(), [0.4, 0.0, 0.1029 + 3e-5, 0.0, 0.0, 0.0]);
        (rig, c)
    }

    #[test]
    fn trips() {
        let (mut rig, c) = above_plane();
        // Approach at 3, then 6 mm/s (21 µm left), then ask for 10 mm/s: within the joint
        // limits and the candidate stays 11 µm above the limit, but a stop from 10 mm/s takes
        // 12.5 µm and would end beyond it. Slowed instead.
        rig.cruise(MotionContext::Cutting(&c), xyz(0.0, 0.0, -0.003), 1);
        rig.cruise(MotionContext::Cutting(&c), xyz(0.0, 0.0, -0.006), 1);
        let d = step(&mut rig, MotionContext::Cutting(&c), xyz(0.0, 0.0, -1e-5));
        assert_scaled(&d, Reason::BrakingDistance);
        let v = d.tcp_speed_m_s;
        let left = rig.burr().z - 0.1029;
        assert!(
            v * v / 8.0 <= left + 1e-12,
            "a stop from {v} m/s ends inside ({left} m left)"
        );
    }

    #[test]
    fn does_not_trip() {
        let (mut rig, c) = above_plane();
        let d = step(&mut rig, MotionContext::Cutting(&c), xyz(0.0, 0.0, -1e-6));
        assert_clear(&d, Reason::BrakingDistance);
        assert_eq!(d.outcome, Outcome::Pass);
    }
}

mod workspace_box {
    use super::*;
    const NEAR: Joints = [0.799999, 0.0, 0.12, 0.0, 0.0, 0.0];

    #[test]
    fn trips() {
        let mut rig = rig_at(gantry_config(), NEAR);
        assert_stop(
            &step(&mut rig, MotionContext::Rapid, xyz(2e-6, 0.0, 0.0)),
            Reason::WorkspaceBox,
        );
    }

    #[test]
    fn does_not_trip() {
        let mut rig = rig_at(gantry_config(), NEAR);
        assert_clear(
            &step(&mut rig, MotionContext::Rapid, xyz(0.5e-6, 0.0, 0.0)),
            Reason::WorkspaceBox,
        );
    }
}

mod keep_out_zone {
    use super::*;

    fn cfg() -> GateConfig {
        let mut c = gantry_config();
        let zone = KeepOut::Sphere {
            centre_m: Vector3::new(0.4, 0.05, 0.12),
            radius_m: 0.01,
        };
        c.keep_out.push(zone).unwrap();
        c
    }
    // Clearance of the 3 mm burr to the 10 mm ball: 1 µm.
    const NEAR: Joints = [0.4, 0.05 - 0.013 - 1e-6, 0.12, 0.0, 0.0, 0.0];

    #[test]
    fn trips() {
        let mut rig = rig_at(cfg(), NEAR);
        assert_stop(
            &step(&mut rig, MotionContext::Rapid, xyz(0.0, 2e-6, 0.0)),
            Reason::KeepOutZone,
        );
    }

    #[test]
    fn does_not_trip() {
        let mut rig = rig_at(cfg(), NEAR);
        let d = step(&mut rig, MotionContext::Rapid, xyz(0.0, 0.5e-6, 0.0));
        assert_clear(&d, Reason::KeepOutZone);
        assert!(d.clearance_m.unwrap() < 1e-6);
    }

    /// A burr 6 mm inside one zone may jog out of it, but not into the next zone on its way
    /// (each zone's own "no deeper", not the least clearance of all: that one improves as the
    /// burr leaves the first zone, whatever it enters).
    #[test]
    fn jog_out_of_one_zone_may_not_enter_the_next() {
        let zones = |both: bool| {
            let mut c = gantry_config();
            for y in [0.0, 0.02].into_iter().take(if both { 2 } else { 1 }) {
                let zone = KeepOut::Sphere {
                    centre_m: Vector3::new(0.4, y, 0.12),
                    radius_m: 0.01,
                };
                c.keep_out.push(zone).unwrap();
            }
            c
        };
        // 0.5 mm short of the second zone (the 3 mm burr, the 10 mm ball), 6.5 mm inside the
        // first; jogged along +y at up to 10 mm/s for 0.3 s.
        let edge = 0.02 - 0.013;
        let start: Joints = [0.4, edge - 5e-4, 0.12, 0.0, 0.0, 0.0];
        let jog = MotionContext::Jog(JogMode::Free);
        let run = |both: bool| {
            let mut rig = rig_at(zones(both), start);
            let mut last = None;
            for _ in 0..300 {
                let d = step(&mut rig, jog, xyz(0.0, 1e-5, 0.0));
                last = Some(d);
                if d.outcome.is_stop() {
                    break;
                }
            }
            last.unwrap()
        };
        let one = run(false);
        assert!(
            !one.outcome.is_stop() && one.q_rad[1] > edge + 1e-3,
            "{one:?}"
        );
        let two = run(true);
        assert_stop(&two, Reason::KeepOutZone);
        assert!(
            two.q_rad[1] <= edge + 1e-9,
            "entered the second zone: {two:?}"
        );
    }
}

mod cut_plane {
    use super::*;
    // Burr centre at r − tol + 1 µm above the plane: penetrating 99 µm, inside the tolerance.
    const NEAR: Joints = [0.4, 0.0, 0.1 + 0.003 - 0.0001 + 1e-6, 0.0, 0.0, 0.0];

    #[test]
    fn trips() {
        let c = test_cut(1);
        let mut rig = rig_at(gantry_config(), NEAR);
        assert_stop(
            &step(&mut rig, MotionContext::Cutting(&c), xyz(0.0, 0.0, -2e-6)),
            Reason::CutPlane,
        );
    }

    #[test]
    fn does_not_trip() {
        let c = test_cut(1);
        let mut rig = rig_at(gantry_config(), NEAR);
        let d = step(&mut rig, MotionContext::Cutting(&c), xyz(0.0, 0.0, -0.5e-6));
        assert_clear(&d, Reason::CutPlane);
        assert!(d.clearance_m.unwrap() < -0.0000994, "{d:?}");
    }
}

/// A burr already beyond the plane (a bone that slipped into it, then registered again):
/// automatic motion may take it back out, never deeper (the margin is how much it improved).
mod beyond_the_plane {
    use super::*;
    // Burr centre 0.8 mm below where the plane's tolerance ends.
    const DEEP: Joints = [0.4, 0.0, 0.1 + 0.003 - 0.0001 - 0.0008, 0.0, 0.0, 0.0];

    #[test]
    fn automatic_motion_rises_out_through_the_tolerance_but_never_sinks() {
        let c = test_cut(1);
        let mut rig = rig_at(gantry_config(), DEEP);
        let d = step(&mut rig, MotionContext::Cutting(&c), xyz(0.0, 0.0, -1e-6));
        assert_stop(&d, Reason::CutPlane);
        let mut rig = rig_at(gantry_config(), DEEP);
        let d = step(&mut rig, MotionContext::Cutting(&c), xyz(2e-6, 0.0, 0.0));
        assert_clear(&d, Reason::CutPlane);
        // Up at 2 mm/s until well above the tolerance: never stopped on the way.
        let mut rig = rig_at(gantry_config(), DEEP);
        for k in 0..600 {
            let d = step(&mut rig, MotionContext::Cutting(&c), xyz(0.0, 0.0, 2e-6));
            assert_clear(&d, Reason::CutPlane);
            assert!(!d.outcome.is_stop(), "cycle {k}: {d:?}");
        }
        assert!(rig.burr().z > 0.1 + 0.003, "{}", rig.burr().z);
    }

    #[test]
    fn the_measured_burr_a_servo_lag_behind_is_not_stopped_where_the_released_one_crosses_in() {
        let c = test_cut(1);
        let mut rig = rig_at(gantry_config(), DEEP);
        for k in 0..600 {
            let q = rig.offset(xyz(0.0, 0.0, 2e-6));
            let mut i = rig.input(MotionContext::Cutting(&c), q);
            // The arm 20 µm behind (below) the released setpoint.
            i.q_measured_rad = rig.offset(xyz(0.0, 0.0, -20e-6));
            let d = rig.step(&i).decision;
            assert!(
                !d.active.contains(Reason::MeasuredBeyondConstraint) && !d.outcome.is_stop(),
                "cycle {k}: {d:?}"
            );
        }
        // Deeper than the released burr by more than the tolerance is still a stop.
        let mut rig = rig_at(gantry_config(), DEEP);
        let q = rig.offset(xyz(0.0, 0.0, 2e-6));
        let mut i = rig.input(MotionContext::Cutting(&c), q);
        i.q_measured_rad = rig.offset(xyz(0.0, 0.0, -0.15e-3));
        let d = rig.step(&i).decision;
        assert!(d.active.contains(Reason::MeasuredBeyondConstraint), "{d:?}");
    }
}

mod cut_boundary {
    use super::*;
    // Burr centre 2.9 mm − 1 µm inside the +x edge: its surface 99 µm beyond, inside tolerance.
    const NEAR: Joints = [0.4 + 0.03 - 0.0029 - 1e-6, 0.0, 0.12, 0.0, 0.0, 0.0];

    #[test]
    fn trips() {
        let c = test_cut(1);
        let mut rig = rig_at(gantry_config(), NEAR);
        assert_stop(
            &step(&mut rig, MotionContext::Cutting(&c), xyz(2e-6, 0.0, 0.0)),
            Reason::CutBoundary,
        );
    }

    #[test]
    fn does_not_trip() {
        let c = test_cut(1);
        let mut rig = rig_at(gantry_config(), NEAR);
        assert_clear(
            &step(&mut rig, MotionContext::Cutting(&c), xyz(0.5e-6, 0.0, 0.0)),
            Reason::CutBoundary,
        );
    }

    #[test]
    fn in_plane_jog_is_held_to_the_prism_too() {
        let c = test_cut(1);
        let mut rig = rig_at(gantry_config(), NEAR);
        let jog = MotionContext::Jog(JogMode::InPlane(&c));
        assert_stop(
            &step(&mut rig, jog, xyz(2e-6, 0.0, 0.0)),
            Reason::CutBoundary,
        );
    }
}

mod constraint_invalid {
    use super::*;

    #[test]
    fn trips() {
        let mut c = test_cut(1);
        c.boundary_m.truncate(2);
        let d = step(
            &mut gantry(),
            MotionContext::Cutting(&c),
            xyz(0.0, 0.0, 0.0),
        );
        assert_stop(&d, Reason::ConstraintInvalid);
        let mut c = test_cut(1);
        c.normal = Vector3::new(0.0, 0.0, 1.01);
        let d = step(
            &mut gantry(),
            MotionContext::Cutting(&c),
            xyz(0.0, 0.0, 0.0),
        );
        assert_stop(&d, Reason::ConstraintInvalid);
        let mut c = test_cut(1);
        c.u_axis = Vector3::new(0.0, 0.0, 1.0);
        let d = step(
            &mut gantry(),
            MotionContext::Cutting(&c),
            xyz(0.0, 0.0, 0.0),
        );
        assert_stop(&d, Reason::ConstraintInvalid);
    }

    #[test]
    fn does_not_trip() {
        // A valid non-convex boundary is fine.
        let pts = [
            Vector2::new(-0.03, -0.03),
            Vector2::new(0.03, -0.03),
            Vector2::new(0.03, 0.0),
            Vector2::new(0.0, 0.0),
            Vector2::new(0.0, 0.03),
            Vector2::new(-0.03, 0.03),
        ];
        let c = CutConstraint::new(
            Vector3::new(0.41, 0.01, 0.1),
            Vector3::z(),
            Vector3::x(),
            &pts,
            1,
        )
        .unwrap();
        let d = step(
            &mut gantry(),
            MotionContext::Cutting(&c),
            xyz(0.0, 0.0, 0.0),
        );
        assert_clear(&d, Reason::ConstraintInvalid);
    }
}
