//! The bone-motion checks (issue 15 §3): a bone that moved more than the threshold since its
//! registration, at the burr or at the bone's reference, stops the motion with category 1 and
//! the spindle off, latched; a stale or missing monitor stops as well (category 2). Each check has a test
//! that trips it and one, at the boundary, that does not.
// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use safety::{
    BoneMotionStatus, Decision, GateConfig, GateInput, JogMode, MotionContext, Outcome, Reason,
    SafetyError, StopCategory,
};

fn moved(translation_m: Vector3<f64>) -> BoneMotionStatus {
    BoneMotionStatus {
        moved_from_registered: Isometry3::from_parts(
            Translation3::from(translation_m),
            UnitQuaternion::identity(),
        ),
        ..BoneMotionStatus::still()
    }
}

/// One cycle of `ctx` requesting a 2 mm/s step in +x with the registration's bone (0) read as
/// `m`.
fn with_motion(rig: &mut Rig<Gantry>, ctx: MotionContext<'_>, m: BoneMotionStatus) -> Decision {
    let q = rig.offset(xyz(2e-6, 0.0, 0.0));
    let mut i: GateInput<'_> = rig.input(ctx, q);
    i.bone_motion[0] = m;
    rig.step(&i).decision
}

fn assert_stop(d: &Decision, r: Reason) {
    assert!(d.active.contains(r), "{r} not active: {d:?}");
    let category = if r == Reason::BoneMotion {
        StopCategory::Cat1
    } else {
        StopCategory::Cat2
    };
    assert_eq!(d.outcome, Outcome::Stop(category), "{d:?}");
    assert!(!d.spindle_on, "the spindle stops with the bone: {d:?}");
}

fn assert_clear(d: &Decision) {
    assert!(
        !d.active.contains(Reason::BoneMotion)
            && !d.active.contains(Reason::BoneMotionMonitorStale)
            && !d.active.contains(Reason::BoneMotionMonitorMissing),
        "{d:?}"
    );
    assert!(!d.outcome.is_stop(), "{d:?}");
}

mod bone_motion {
    use super::*;

    #[test]
    fn a_slip_above_the_threshold_stops_cutting_and_rapids_with_the_spindle_off() {
        let c = test_cut(1);
        let mut rig = gantry();
        let d = with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            BoneMotionStatus::still(),
        );
        assert_clear(&d);
        assert!(d.spindle_on, "cutting before the slip");
        let d = with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            moved(Vector3::new(0.0, 0.0, 0.31e-3)),
        );
        assert_stop(&d, Reason::BoneMotion);
        assert_eq!(d.first, Some(Reason::BoneMotion));
        let mut rig = gantry();
        let d = with_motion(
            &mut rig,
            MotionContext::Rapid,
            moved(Vector3::new(0.2e-3, -0.25e-3, 0.0)),
        );
        assert_stop(&d, Reason::BoneMotion);
        let mut rig = gantry();
        let d = with_motion(
            &mut rig,
            MotionContext::Jog(JogMode::InPlane(&c)),
            moved(Vector3::new(0.0, 0.4e-3, 0.0)),
        );
        assert_stop(&d, Reason::BoneMotion);
    }

    #[test]
    fn below_the_threshold_and_outside_registered_contexts_it_does_not_trip() {
        let c = test_cut(1);
        let mut rig = gantry();
        assert_clear(&with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            moved(Vector3::new(0.0, 0.0, 0.29e-3)),
        ));
        // Free jog and translation jog do not use the registration: the bone may move.
        let mut rig = gantry();
        let far = moved(Vector3::new(0.0, 3e-3, 0.0));
        assert_clear(&with_motion(
            &mut rig,
            MotionContext::Jog(JogMode::TranslationOnly),
            far,
        ));
        assert_eq!(rig.idle().outcome, Outcome::Hold);
    }

    #[test]
    fn a_rotation_counts_where_it_moves_the_burr_or_the_bone_reference() {
        // A turn about an axis through the burr moves the burr's bone point by nothing, but
        // the bone's CT origin (0.3, -0.1, 0.05), 0.33 m away, by 0.33 m · angle.
        let c = test_cut(1);
        let mut rig = gantry();
        let burr = Point3::from(rig.burr());
        let turn = |angle: f64| BoneMotionStatus {
            moved_from_registered: Translation3::from(burr.coords)
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle)
                * Translation3::from(-burr.coords),
            ..BoneMotionStatus::still()
        };
        let reference = Vector3::new(0.3, -0.1, 0.05);
        let lever = (reference - burr.coords).xy().norm();
        assert_clear(&with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            turn(0.25e-3 / lever),
        ));
        let d = with_motion(&mut rig, MotionContext::Cutting(&c), turn(0.35e-3 / lever));
        assert_stop(&d, Reason::BoneMotion);
    }

    #[test]
    fn the_stop_latches_until_the_bone_is_back_within_the_threshold() {
        let c = test_cut(1);
        let mut rig = gantry();
        let slip = moved(Vector3::new(0.0, 0.0, 1e-3));
        assert_stop(
            &with_motion(&mut rig, MotionContext::Cutting(&c), slip),
            Reason::BoneMotion,
        );
        for _ in 0..200 {
            with_motion(&mut rig, MotionContext::Cutting(&c), slip);
        }
        assert_eq!(
            rig.gate.reset(),
            Err(SafetyError::ResetRefused(Reason::BoneMotion))
        );
        // Re-registered: the monitor reads the bone's displacement from the new registration.
        let d = with_motion(&mut rig, MotionContext::Idle, BoneMotionStatus::still());
        assert!(d.outcome.is_stop(), "still latched: {d:?}");
        rig.gate.reset().unwrap();
        assert_clear(&with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            BoneMotionStatus::still(),
        ));
    }

    #[test]
    fn standing_still_a_moved_bone_is_seen_but_a_stale_monitor_is_not() {
        // A stop raised first by another sensor (the force of a slip into the burr) holds the
        // arm in `Idle`: the moved bone must still be seen there, latched, and hold the reset.
        let mut rig = gantry();
        let d = with_motion(
            &mut rig,
            MotionContext::Idle,
            moved(Vector3::new(0.0, 0.0, 1e-3)),
        );
        assert!(d.active.contains(Reason::BoneMotion), "{d:?}");
        assert_eq!(d.outcome, Outcome::Stop(StopCategory::Cat1), "{d:?}");
        assert_eq!(
            rig.gate.reset(),
            Err(SafetyError::ResetRefused(Reason::BoneMotion))
        );
        // Standing still, a stale or missing reading is no reason to stop.
        let mut rig = gantry();
        let stale = BoneMotionStatus {
            age_cycles: 10_000,
            ..BoneMotionStatus::still()
        };
        assert_clear(&with_motion(&mut rig, MotionContext::Idle, stale));
        // Without a registration there is no bone to watch.
        let mut rig = gantry();
        let q = rig.offset(xyz(0.0, 0.0, 0.0));
        let mut i: GateInput<'_> = rig.input(MotionContext::Idle, q);
        i.registration.present = false;
        i.bone_motion[0] = moved(Vector3::new(0.0, 0.0, 1e-3));
        assert_clear(&rig.step(&i).decision);
    }

    #[test]
    fn a_non_finite_reading_stops() {
        let c = test_cut(1);
        let mut rig = gantry();
        let d = with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            moved(Vector3::new(f64::NAN, 0.0, 0.0)),
        );
        assert_stop(&d, Reason::BoneMotion);
    }

    #[test]
    fn the_threshold_is_configurable_and_validated() {
        let mut cfg = gantry_config();
        cfg.bone_motion.max_displacement_m = 0.5e-3;
        let c = test_cut(1);
        let mut rig = Rig::ready(cfg.clone(), Gantry, GANTRY_HOME);
        assert_clear(&with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            moved(Vector3::new(0.0, 0.0, 0.45e-3)),
        ));
        cfg.bone_motion.max_displacement_m = f64::NAN;
        assert!(matches!(
            cfg.validate(),
            Err(SafetyError::InvalidConfig {
                field: "bone_motion.max_displacement_m",
                ..
            })
        ));
        assert_eq!(
            GateConfig::default().bone_motion.max_displacement_m,
            0.3e-3,
            "the documented default"
        );
    }
}

mod monitor_stale {
    use super::*;

    #[test]
    fn trips() {
        let c = test_cut(1);
        let mut rig = gantry();
        let max = rig.gate.config().bone_motion.max_age_cycles;
        let d = with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            BoneMotionStatus {
                age_cycles: max + 1,
                ..BoneMotionStatus::still()
            },
        );
        assert_stop(&d, Reason::BoneMotionMonitorStale);
        // A monitor lost for good reads `u32::MAX`.
        let mut rig = gantry();
        let d = with_motion(
            &mut rig,
            MotionContext::Rapid,
            BoneMotionStatus {
                age_cycles: u32::MAX,
                ..BoneMotionStatus::still()
            },
        );
        assert_stop(&d, Reason::BoneMotionMonitorStale);
    }

    #[test]
    fn does_not_trip() {
        let c = test_cut(1);
        let mut rig = gantry();
        let max = rig.gate.config().bone_motion.max_age_cycles;
        assert_clear(&with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            BoneMotionStatus {
                age_cycles: max,
                ..BoneMotionStatus::still()
            },
        ));
    }
}

mod monitor_missing {
    use super::*;

    #[test]
    fn trips_when_required() {
        let mut cfg = gantry_config();
        cfg.bone_motion.required = true;
        let c = test_cut(1);
        let mut rig = Rig::ready(cfg, Gantry, GANTRY_HOME);
        let d = with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            BoneMotionStatus::not_fitted(),
        );
        assert_stop(&d, Reason::BoneMotionMonitorMissing);
    }

    #[test]
    fn does_not_trip_when_not_required() {
        let c = test_cut(1);
        let mut rig = gantry();
        assert_clear(&with_motion(
            &mut rig,
            MotionContext::Cutting(&c),
            BoneMotionStatus::not_fitted(),
        ));
    }
}
