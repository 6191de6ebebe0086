//! `tka-sim cut` in CI: the tibial plane cut with the exact registration, through the
//! controller's loop on the simulated arm. Isolates the machining error: within 0.2 mm and
//! 0.2°, overcut at most 0.1 mm, nothing removed outside the allowed prism.

use std::path::PathBuf;

use sim::run::HardwareParams;
use sim::run::cut::{CutOptions, run_cut};

#[test]
fn the_tibial_cut_with_the_exact_registration_is_within_0_2_mm_and_0_2_deg() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let opts = CutOptions {
        plans: vec![root.join("data/plans/tibia.toml")],
        rate_hz: 1000.0,
        seed: 1,
        hardware: HardwareParams::default(),
        out: std::env::temp_dir(),
        outputs: false,
        lateness_trace: None,
    };
    let (report, outcome, _) = run_cut(&opts).expect("the cut runs");
    assert_eq!(
        report.final_mode, "done",
        "stopped: {:?}",
        report.stop_reason
    );
    assert_eq!(report.planes.len(), 1);
    let p = &report.planes[0].eval;
    assert!(p.position_error_mm.unwrap() <= 0.2, "{p:?}");
    assert!(p.orientation_error_deg.unwrap() <= 0.2, "{p:?}");
    assert!(p.max_overcut_mm <= 0.1, "{p:?}");
    assert!(p.uncut_fraction.unwrap() < 0.01, "{p:?}");
    assert_eq!(p.removed_outside_mm3, 0.0, "{p:?}");
    assert_eq!(outcome.bones[0].removed_outside_mm3, 0.0);
    // The planned 772 s of cutting, not much more.
    assert!(
        (770.0..800.0).contains(&report.simulated_s),
        "{}",
        report.simulated_s
    );
}

#[test]
fn the_burr_bends_and_the_fixation_gives_under_the_cutting_force_and_the_plane_stays_proud() {
    use sim::arm::{ArmTruth, burr_bend};
    use sim::cutting::motion::Fixation;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let run = |truth: Option<ArmTruth>| {
        let mut hardware = HardwareParams::default();
        hardware.arm.truth = truth;
        let opts = CutOptions {
            plans: vec![root.join("data/plans/tibia.toml")],
            rate_hz: 1000.0,
            seed: 1,
            hardware,
            out: std::env::temp_dir(),
            outputs: false,
            lateness_trace: None,
        };
        let (report, _, theatre) = run_cut(&opts).expect("the cut runs");
        assert_eq!(report.final_mode, "done", "{:?}", report.stop_reason);
        (report.planes[0].eval.clone(), theatre.arm)
    };
    let (rigid, nominal) = run(None);
    // The arm exactly its model; only the burr (`burr_mm_per_n`) and the fixation
    // (`fixation_mm_per_n`, 0: rigid) compliant.
    let compliant = |burr_mm_per_n: f64, fixation_mm_per_n: f64| ArmTruth {
        kin: nominal,
        compliance_rad_per_nm: [0.0; 6],
        backlash_rad: [0.0; 6],
        burr_compliance_m_per_n: burr_mm_per_n * 1e-3,
        fixation: (fixation_mm_per_n > 0.0).then(|| Fixation {
            stiffness_n_per_m: 1.0 / (fixation_mm_per_n * 1e-3),
            time_constant_s: sim::arm::COMPLIANCE_TAU_S,
        }),
    };
    // Ten and twenty times the realistic world's (0.02 and 0.01 mm/N), so that the effect
    // stands out of the machining's own error.
    let grown = |p: &sim::evaluate::PlaneReport| {
        p.position_error_mm.unwrap() - rigid.position_error_mm.unwrap()
    };
    let (burr, _) = run(Some(compliant(0.2, 0.0)));
    let (fixation, _) = run(Some(compliant(0.0, 0.2)));
    let (both, _) = run(Some(compliant(0.2, 0.2)));
    // The finishing layer's force across the plane pushes the bone away from the burr: material
    // left proud by the fixation's give. The burr approaches the plane along its normal, so
    // the force across the plane is along its axis and its bend moves it within the plane:
    // no depth. Measured: 0.009 mm rigid; fixation +0.082 mm, burr −0.001 mm, both +0.088 mm
    // (0.44 N across the plane; at the realistic world's 0.01 mm/N, some 4 µm).
    assert!(
        (0.03..0.4).contains(&grown(&fixation)),
        "{rigid:?}\n{fixation:?}"
    );
    assert!(grown(&burr).abs() < 0.01, "{rigid:?}\n{burr:?}");
    assert!(
        (grown(&both) - grown(&fixation)).abs() < 0.01,
        "{both:?}\n{fixation:?}"
    );
    assert!(
        both.max_overcut_mm <= rigid.max_overcut_mm + 0.05,
        "{both:?}"
    );
    // The bend is across the burr's axis only.
    let axis = nalgebra::Vector3::z();
    let f = nalgebra::Vector3::new(3.0, -4.0, 10.0);
    let bend = burr_bend(&f, &axis, 0.02e-3);
    assert!((bend - nalgebra::Vector3::new(0.06e-3, -0.08e-3, 0.0)).norm() < 1e-12);
    assert_eq!(burr_bend(&(axis * 5.0), &axis, 0.02e-3).norm(), 0.0);
}
