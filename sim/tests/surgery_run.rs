//! The short surgery of the CI: the same code path as `tka-sim surgery` (digitizer, one
//! `tka-register --publish` process, the controller's session over iceoryx2, the simulated arm
//! cutting, the evaluation), on the tibia alone and with fewer points.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::Command;

use sim::run::HardwareParams;
use sim::run::surgery::{ModelFile, SurgeryOptions, run_surgery};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `tka-register`, next to this package's `tka-sim`; built with the same profile when missing
/// (`cargo test -p sim` alone does not build other packages' executables).
fn tka_register() -> PathBuf {
    let sim = PathBuf::from(env!("CARGO_BIN_EXE_tka-sim"));
    let dir = sim.parent().expect("target folder").to_path_buf();
    let exe = dir.join("tka-register");
    if !exe.exists() {
        let profile = dir
            .file_name()
            .and_then(|s| s.to_str())
            .unwrap_or("debug")
            .to_string();
        let profile = if profile == "debug" {
            "dev".to_string()
        } else {
            profile
        };
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args([
                "build",
                "-p",
                "tka-register-cli",
                "--bin",
                "tka-register",
                "--profile",
                &profile,
            ])
            .current_dir(root())
            .status()
            .expect("cargo runs");
        assert!(status.success(), "building tka-register failed");
    }
    exe
}

/// A short tibia surgery in the exact world (seed 3, 120 points), writing into `out`, no
/// images or meshes.
fn tibia_surgery(out: std::path::PathBuf) -> SurgeryOptions {
    SurgeryOptions {
        plans: vec![root().join("data/plans/tibia.toml")],
        seed: 3,
        points: 120,
        noise_mm: 0.3,
        outliers: 0.1,
        landmark_error_mm: 2.0,
        pose_offset_mm: 5.0,
        pose_rotation_deg: 3.0,
        rate_hz: 1000.0,
        hardware: HardwareParams::default(),
        model: ModelFile::Surface,
        register_exe: tka_register(),
        out,
        outputs: false,
        progress: false,
        log_every: 0,
        world: sim::realism::WorldErrors::exact(),
        pattern: sim::digitizer::Pattern::Accessible,
    }
}

#[test]
fn a_short_surgery_meets_the_goal_end_to_end() {
    let out = std::env::temp_dir().join(format!("tka-surgery-ci-{}", std::process::id()));
    let opts = SurgeryOptions {
        outputs: true,
        ..tibia_surgery(out.clone())
    };
    let r = run_surgery(&opts).expect("the surgery runs");
    assert_eq!(r.registration.len(), 1);
    let reg = &r.registration[0];
    assert_eq!(reg.bone, "tibia");
    assert!(reg.angle_deg < 1.0 && reg.translation_mm < 1.0, "{reg:?}");
    assert_eq!(r.planes.len(), 1);
    let p = &r.planes[0].eval;
    assert!(p.position_error_mm.unwrap() < 1.0, "{p:?}");
    assert!(p.orientation_error_deg.unwrap() < 1.0, "{p:?}");
    assert!(p.uncut_fraction.unwrap() < 0.05, "{p:?}");
    assert!(r.passed);
    assert_eq!(r.controller.final_mode, controller::modes::Mode::Done);
    assert_eq!(r.controller.allocations_after_start, 0);
    // The registration process wrote its result and its log.
    assert!(out.join("tibia/registration.json").exists());
    // The run's page: every image and link it names exists next to it, and it shows the
    // plane's deviation image and the rendered bone.
    let html_path = sim::run::surgery_html::write_surgery_html(&out, &r).expect("report.html");
    let refs = tka_report::html::check_references(&html_path).expect("every reference exists");
    assert!(
        !refs.is_empty(),
        "{} refers to nothing",
        html_path.display()
    );
    for expected in [
        "tibia_tibial.png",
        "tibia_resected.png",
        "tibia_resected.stl",
    ] {
        assert!(
            refs.iter().any(|r| r == expected),
            "{expected} not in {refs:?}"
        );
    }
    let html = std::fs::read_to_string(&html_path).unwrap();
    assert!(
        !html.contains("<script"),
        "the page must read without JavaScript"
    );
    assert!(
        !html.contains("http://") && !html.contains("https://"),
        "no network"
    );
    assert!(html.contains("weakest direction") && html.contains(&reg.weakest_direction));
    let _ = std::fs::remove_dir_all(&out);
}

/// The realistic world through the whole surgery, against the exact one; and the campaign's
/// worker pool: the same reports on one thread as on two.
#[test]
fn a_refused_registration_cuts_nothing_and_the_run_ends_without_idling_to_its_limit() {
    let out = std::env::temp_dir().join(format!("tka-surgery-refused-{}", std::process::id()));
    // 5 mm of digitizer noise: residuals far over the verdict's 1 mm.
    let opts = SurgeryOptions {
        noise_mm: 5.0,
        ..tibia_surgery(out.clone())
    };
    let r = run_surgery(&opts).expect("the surgery runs");
    let result: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("tibia/registration.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(result["valid"], false, "{result}");
    // The controller refused it too: nothing moved, nothing was cut.
    assert_eq!(r.controller.final_mode, controller::modes::Mode::Idle);
    assert!(!r.passed);
    assert_eq!(
        r.planes[0].eval.uncut_fraction,
        Some(1.0),
        "{:?}",
        r.planes[0]
    );
    assert_eq!(r.planes[0].eval.position_error_mm, None);
    // The session ran its short limit, not the 6 h a job may take.
    let limit = sim::run::surgery::REFUSED_RUN_S;
    assert!((r.simulated_s - limit).abs() < 1.0, "{} s", r.simulated_s);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_realistic_world_costs_accuracy_and_the_thread_count_changes_nothing() {
    use sim::realism::WorldErrors;
    use sim::run::campaign::run_seeds;
    let out = std::env::temp_dir().join(format!("tka-surgery-real-{}", std::process::id()));
    let base = tibia_surgery(out.join("exact"));
    let real = SurgeryOptions {
        world: WorldErrors::realistic(),
        out: out.join("real"),
        ..base.clone()
    };
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .expect("a pool")
    };
    let two = pool(2).install(|| run_seeds(vec![base.clone(), real.clone()], None));
    let two = two.expect("the surgeries run");
    let one = pool(1).install(|| run_seeds(vec![base.clone(), real.clone()], None));
    let one = one.expect("the surgeries run");
    let key = |r: &sim::run::surgery::SurgeryReport| {
        serde_json::json!({
            "registration": r.registration,
            "planes": r.planes,
            // Not simulated_s: it includes the wait for the registration processes, which
            // run on the wall clock.
            "passed": r.passed,
            "world": r.world_sources,
            "ct": r.ct_model_error,
        })
    };
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(key(a), key(b));
    }
    let (exact, real) = (&one[0].registration[0], &one[1].registration[0]);
    assert!(one[0].world_sources.is_empty());
    assert_eq!(
        one[1].world_sources,
        ["ct_model", "cartilage", "arm", "reference"]
    );
    // The exact world scores against the truth itself; the realistic one against the
    // fiducials' reference, which differs from it by up to about 0.5° and 0.25 mm.
    assert_eq!(exact.angle_deg, exact.angle_truth_deg);
    assert_ne!(real.angle_deg, real.angle_truth_deg);
    let ref_gap = (real.translation_mm - real.translation_truth_mm).abs();
    assert!(ref_gap < 0.5, "{real:?}");
    // The model error is the world's 0.4 mm (with the staircase on top).
    let ct = one[1].ct_model_error[0].1;
    assert!(ct.rms_mm > 0.4 && ct.rms_mm < 0.6, "{ct:?}");
    // CT model error and cartilage: the registration's error against the truth grows from
    // hundredths of a millimetre to tenths (the probe: up to about 1.4 mm).
    assert!(exact.actual_tre_truth_mm < 0.15, "{exact:?}");
    assert!(
        real.actual_tre_truth_mm > exact.actual_tre_truth_mm + 0.1
            && real.actual_tre_truth_mm < 3.0,
        "{real:?}"
    );
    // Which way the registration errs (`helical_rms_deg` of campaign.json and budget.json): per
    // axis, the RMS over the runs of each run's helical component; and a run's components are
    // its angle.
    let summary = sim::run::campaign::summarise(&one, 1.0);
    for axis in 0..3 {
        let c = [exact.helical_deg[axis], real.helical_deg[axis]];
        let want = ((c[0] * c[0] + c[1] * c[1]) / 2.0).sqrt();
        let got = summary.registration[0].helical_rms_deg[axis];
        assert!((got - want).abs() < 1e-12, "axis {axis}: {got} vs {want}");
    }
    for r in [exact, real] {
        let h = nalgebra::Vector3::from(r.helical_deg);
        assert!((h.norm() - r.angle_deg).abs() < 1e-9, "{r:?}");
    }
    assert!(real.helical_deg.iter().any(|c| c.abs() > 0.01), "{real:?}");
    // The robot as the instrument: the same digitization (same seeds), every point and
    // landmark read through the arm's kinematic error (tenths of a millimetre), not the
    // measuring arm's points as they are.
    let mut robot = SurgeryOptions {
        world: WorldErrors::realistic(),
        out: out.join("robot"),
        ..base.clone()
    };
    robot.world.digitizer.instrument = sim::realism::Instrument::Robot;
    let by_robot = run_surgery(&robot).expect("the surgery runs");
    assert_eq!(
        by_robot.digitizing_instrument,
        sim::realism::Instrument::Robot
    );
    for file in ["data.csv", "data_landmarks.csv"] {
        let read = |run: &str| registration::read_points(&out.join(run).join("tibia").join(file));
        let (faro, robot) = (read("real").unwrap(), read("robot").unwrap());
        assert_eq!(faro.len(), robot.len());
        let off: Vec<f64> = faro
            .iter()
            .zip(&robot)
            .map(|(f, r)| (r - f).norm())
            .collect();
        let rms = registration::stats::rms(&off);
        assert!((0.02e-3..1.0e-3).contains(&rms), "{file}: {rms}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_tibia_that_slips_mid_cut_is_stopped_re_registered_over_iceoryx2_and_finished() {
    // The tibia slips 1 mm (0.3° turn) 60 s into its cutting; the monitor sees it, the gate
    // stops, a `tka-register reregister --publish` process takes over from the first one, the
    // session's planner plans the new registration, the operator resets, accepts, resumes.
    let out = std::env::temp_dir().join(format!("tka-surgery-slip-{}", std::process::id()));
    let mut opts = tibia_surgery(out.clone());
    opts.hardware.monitor.enabled = true;
    opts.hardware.bone_motion = Some(
        sim::cutting::MotionScript::parse(
            "seed = 5\n[[event]]\nkind = \"slip\"\nbone = \"tibia\"\nwhen = \"cutting\"\n\
             after_s = 60\nmagnitude_mm = 1.0\nrotation_deg = 0.3\nduration_ms = 5\n",
        )
        .unwrap(),
    );
    let r = run_surgery(&opts).expect("the surgery runs");
    assert_eq!(r.bone_motion.len(), 1, "{:?}", r.bone_motion);
    let rec = &r.bone_motion[0];
    assert!(rec.failure.is_none(), "{rec:?}");
    assert!(rec.detected_ms.is_some_and(|d| d <= 25.0), "{rec:?}");
    assert!(rec.true_move_mm > 0.5, "{rec:?}");
    assert!(
        rec.reregistration_error_mm.is_some_and(|e| e < 0.5),
        "{rec:?}"
    );
    assert!(rec.accepted && rec.resumed_at_s.is_some(), "{rec:?}");
    assert!(out.join("tibia/reregistration-1.json").exists());
    assert_eq!(r.controller.final_mode, controller::modes::Mode::Done);
    let p = &r.planes[0].eval;
    assert!(p.position_error_mm.unwrap() < 1.0, "{p:?}");
    assert!(p.orientation_error_deg.unwrap() < 1.0, "{p:?}");
    assert!(r.passed);
    assert_eq!(r.controller.allocations_after_start, 0);
    let _ = std::fs::remove_dir_all(&out);
}
