//! The digitizer: noise, outliers, regions, landmark picking, determinism, its files and CLI.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use sim::bone::mesh::{bone_surface, region_areas};
use sim::bone::{Anatomy, Bone, BoneError, BoneShape, Femur, Tibia, region};
use sim::digitizer::{
    CHI3_95, DigitizedCase, Digitizer, DigitizerConfig, plan_placement, read_pose, write_case,
};

fn pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.5, -0.1, 0.2),
        UnitQuaternion::from_euler_angles(0.3, -0.5, 1.2),
    )
}

#[allow(clippy::unwrap_used)] // a test helper: failing to make the folder fails the test
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tka-sim-digitizer-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The instrument error of each point: what was reported minus where the true surface point is.
fn errors(case: &DigitizedCase) -> Vec<Vector3<f64>> {
    case.points_robot_m
        .iter()
        .zip(&case.surface_ct_m)
        .map(|(p, s)| p - case.robot_from_ct * s)
        .collect()
}

#[test]
fn noise_is_0_3_mm_at_95_percent() {
    let femur = Femur::adult();
    let config = DigitizerConfig {
        points: 4000,
        outlier_fraction: 0.0,
        seed: 11,
        ..Default::default()
    };
    let case = Digitizer::new(&femur).digitize(&pose(), &config).unwrap();
    let e = errors(&case);
    let n = (3 * e.len()) as f64;
    let mean = e.iter().map(|v| v.sum()).sum::<f64>() / n;
    let sigma = (e.iter().map(|v| v.norm_squared()).sum::<f64>() / n).sqrt();
    let expected = 0.3e-3 / CHI3_95;
    assert!((expected * 1e3 - 0.1073).abs() < 1e-4);
    assert!(mean.abs() < 0.05 * expected, "mean error {mean}");
    assert!(
        (sigma / expected - 1.0).abs() < 0.03,
        "σ {} mm, expected {} mm",
        sigma * 1e3,
        expected * 1e3
    );
    let within = e.iter().filter(|v| v.norm() <= 0.3e-3).count() as f64 / e.len() as f64;
    assert!(
        (within - 0.95).abs() < 0.012,
        "{within:.4} of 3D errors within 0.3 mm"
    );
}

#[test]
fn outliers_are_the_requested_share_2_to_6_mm_off_the_bone() {
    let tibia = Tibia::adult();
    let config = DigitizerConfig {
        points: 1000,
        outlier_fraction: 0.1,
        seed: 5,
        ..Default::default()
    };
    let case = Digitizer::new(&tibia).digitize(&pose(), &config).unwrap();
    assert_eq!(case.outliers.len(), 100);
    assert!(case.outliers.windows(2).all(|w| w[0] < w[1]));
    let ct_from_robot = case.robot_from_ct.inverse();
    let sigma = config.sigma_m();
    let mut offsets = Vec::new();
    for (i, p) in case.points_robot_m.iter().enumerate() {
        let q = ct_from_robot * p;
        let d = tibia.sdf_m(&q);
        if case.outliers.binary_search(&i).is_ok() {
            let along = (q - case.surface_ct_m[i]).dot(&tibia.normal(&case.surface_ct_m[i]));
            assert!(
                (2e-3 - 5.0 * sigma..6e-3 + 5.0 * sigma).contains(&along),
                "offset {along}"
            );
            assert!(d > 1e-3, "outlier {i} only {d} m off the bone");
            offsets.push(along);
        } else {
            assert!(d.abs() < 6.0 * sigma, "inlier {i} is {d} m off the bone");
        }
    }
    let mean = offsets.iter().sum::<f64>() / offsets.len() as f64;
    assert!((mean - 4e-3).abs() < 0.3e-3, "mean outlier offset {mean}");
    // Uniform over 2–6 mm: both halves populated.
    let low = offsets.iter().filter(|&&o| o < 4e-3).count();
    assert!((35..=65).contains(&low), "{low} of 100 offsets below 4 mm");
}

#[test]
fn points_come_from_the_chosen_regions_in_proportion_to_their_area() {
    let tibia = Tibia::adult();
    let regions = vec![region::TIBIA_A, region::TIBIA_B, region::TIBIA_C];
    let config = DigitizerConfig {
        points: 3000,
        regions: regions.clone(),
        outlier_fraction: 0.0,
        seed: 3,
        ..Default::default()
    };
    let case = Digitizer::new(&tibia).digitize(&pose(), &config).unwrap();
    for (s, &r) in case.surface_ct_m.iter().zip(&case.point_regions) {
        assert!(regions.contains(&r));
        assert_eq!(tibia.region(s), r);
        assert!(tibia.sdf_m(s).abs() < 1e-9, "sample off the surface");
    }
    let areas = region_areas(&bone_surface(&tibia, 1e-3), &tibia);
    let selected: f64 = regions.iter().map(|&r| areas[usize::from(r)]).sum();
    for &r in &regions {
        let expected = areas[usize::from(r)] / selected;
        let got = case.point_regions.iter().filter(|&&p| p == r).count() as f64 / 3000.0;
        assert!(
            (got - expected).abs() < 0.03,
            "region {r}: {got:.3} of the points, {expected:.3} of the area"
        );
    }
    // The default samples the accessible regions only: never the femur's posterior compartment.
    let femur = Femur::adult();
    let case = Digitizer::new(&femur)
        .digitize(
            &pose(),
            &DigitizerConfig {
                points: 500,
                ..Default::default()
            },
        )
        .unwrap();
    assert!(
        case.point_regions
            .iter()
            .all(|&r| r == region::FEMUR_DISTAL_ANTERIOR || r == region::FEMUR_SIDES)
    );
}

#[test]
fn landmarks_are_picked_on_the_surface_with_the_requested_error() {
    let femur = Femur::adult();
    let digitizer = Digitizer::new(&femur);
    let mut sum2 = 0.0;
    let mut count = 0;
    for seed in 0..60 {
        let config = DigitizerConfig {
            points: 1,
            seed,
            ..Default::default()
        };
        let case = digitizer.digitize(&pose(), &config).unwrap();
        for (l, model) in case.landmarks.iter().zip(femur.landmarks()) {
            assert_eq!(l.model_ct_m, model.point_m);
            assert!(
                femur.sdf_m(&l.touched_ct_m).abs() < 1e-9,
                "touched point off the surface"
            );
            let noise = l.data_robot_m - case.robot_from_ct * l.touched_ct_m;
            assert!(noise.norm() < 6.0 * config.sigma_m());
            sum2 += (l.touched_ct_m - l.model_ct_m).norm_squared();
            count += 1;
        }
    }
    let rms = (sum2 / f64::from(count)).sqrt();
    assert!(
        (rms - 2e-3).abs() < 0.25e-3,
        "RMS picking error {} mm",
        rms * 1e3
    );
    // Without picking error the landmarks are touched exactly where planned.
    let exact = DigitizerConfig {
        points: 1,
        landmark_error_m: 0.0,
        noise_95_m: 0.0,
        ..Default::default()
    };
    let case = digitizer.digitize(&pose(), &exact).unwrap();
    for l in &case.landmarks {
        assert!((l.touched_ct_m - l.model_ct_m).norm() < 1e-9);
        assert!((l.data_robot_m - pose() * l.model_ct_m).norm() < 1e-9);
    }
}

#[test]
fn same_seed_same_case_and_files_other_seed_other_points() {
    let tibia = Tibia::adult();
    let digitizer = Digitizer::new(&tibia);
    let config = DigitizerConfig {
        seed: 42,
        ..Default::default()
    };
    let a = digitizer.digitize(&pose(), &config).unwrap();
    let b = Digitizer::new(&tibia).digitize(&pose(), &config).unwrap();
    assert_eq!(a, b);
    let c = digitizer
        .digitize(
            &pose(),
            &DigitizerConfig {
                seed: 43,
                ..config.clone()
            },
        )
        .unwrap();
    assert_ne!(a.points_robot_m, c.points_robot_m);

    let (da, db) = (scratch("det-a"), scratch("det-b"));
    write_case(&da, &a, &config).unwrap();
    write_case(&db, &b, &config).unwrap();
    for f in [
        "data.csv",
        "data_landmarks.csv",
        "model_landmarks.csv",
        "truth.json",
    ] {
        assert_eq!(
            std::fs::read(da.join(f)).unwrap(),
            std::fs::read(db.join(f)).unwrap(),
            "{f}"
        );
    }
    for d in [da, db] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[allow(clippy::unwrap_used)] // a test helper: a malformed file fails the test
fn read_csv(path: &Path) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("x,y,z"), "{}: header", path.display());
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

#[test]
fn case_files_hold_the_data_in_mm_and_the_truth() {
    let femur = Femur::adult();
    let config = DigitizerConfig {
        points: 150,
        seed: 9,
        ..Default::default()
    };
    let case = Digitizer::new(&femur).digitize(&pose(), &config).unwrap();
    let dir = scratch("files");
    write_case(&dir, &case, &config).unwrap();
    let data = read_csv(&dir.join("data.csv"));
    assert_eq!(data.len(), 150);
    for (row, p) in data.iter().zip(&case.points_robot_m) {
        assert!((Vector3::from(*row) - p.coords * 1e3).norm() < 1e-5);
    }
    assert_eq!(read_csv(&dir.join("data_landmarks.csv")).len(), 4);
    let fiducials = read_csv(&dir.join("fiducials.csv"));
    for (row, f) in fiducials.iter().zip(femur.fiducials_m()) {
        assert!((Vector3::from(*row) - f.coords * 1e3).norm() < 1e-5);
    }
    let model = read_csv(&dir.join("model_landmarks.csv"));
    for (row, l) in model.iter().zip(femur.landmarks()) {
        assert!((Vector3::from(*row) - l.point_m.coords * 1e3).norm() < 1e-5);
    }
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    assert_eq!(truth["bone"], "femur");
    assert_eq!(truth["robot_from_ct"], truth["data_from_model"]);
    assert_eq!(truth["outlier_indices"].as_array().unwrap().len(), 15);
    assert_eq!(truth["fiducials_ct_mm"].as_array().unwrap().len(), 5);
    assert!((truth["digitizer"]["sigma_mm"].as_f64().unwrap() - 0.10732).abs() < 1e-4);
    // truth.json serves as a pose file, and its pose is the one used.
    let back = read_pose(&dir.join("truth.json")).unwrap();
    assert!(
        (back.to_homogeneous() - pose().to_homogeneous())
            .abs()
            .max()
            < 1e-12
    );
    let m = truth["model_from_data"][0][3].as_f64().unwrap();
    assert!((m - pose().inverse().translation.x * 1e3).abs() < 1e-9);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_poses_and_parameters_are_refused_with_their_name() {
    let dir = scratch("bad");
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let scaled = write(
        "scaled.json",
        r#"{"robot_from_ct": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#,
    );
    let e = read_pose(&scaled).unwrap_err().to_string();
    assert!(
        e.contains("scaled.json") && e.contains("robot_from_ct") && e.contains("not a rotation"),
        "{e}"
    );
    let row = write(
        "row.json",
        r#"{"robot_from_ct": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,1,1]]}"#,
    );
    assert!(
        read_pose(&row)
            .unwrap_err()
            .to_string()
            .contains("last row")
    );
    let broken = write("broken.json", "{\n  \"robot_from_ct\": [[1,0,0,0],\n oops");
    let e = read_pose(&broken).unwrap_err().to_string();
    assert!(e.contains("broken.json") && e.contains("line 3"), "{e}");
    let missing = read_pose(&dir.join("none.json")).unwrap_err();
    assert!(matches!(missing, BoneError::Io { .. }));
    std::fs::remove_dir_all(&dir).unwrap();

    let tibia = Tibia::adult();
    let digitizer = Digitizer::new(&tibia);
    for (config, name) in [
        (
            DigitizerConfig {
                points: 0,
                ..Default::default()
            },
            "--points",
        ),
        (
            DigitizerConfig {
                outlier_fraction: 1.5,
                ..Default::default()
            },
            "--outliers",
        ),
        (
            DigitizerConfig {
                noise_95_m: -1e-3,
                ..Default::default()
            },
            "--noise-mm",
        ),
        (
            DigitizerConfig {
                landmark_error_m: f64::NAN,
                ..Default::default()
            },
            "--landmark-error-mm",
        ),
    ] {
        let e = digitizer
            .digitize(&pose(), &config)
            .unwrap_err()
            .to_string();
        assert!(e.contains(name), "{e}");
    }
    let e = digitizer
        .digitize(
            &pose(),
            &DigitizerConfig {
                regions: vec![5],
                ..Default::default()
            },
        )
        .unwrap_err();
    assert!(matches!(e, BoneError::UnknownRegion { code: 5, .. }));
    let e = digitizer
        .digitize(
            &pose(),
            &DigitizerConfig {
                regions: vec![0],
                ..Default::default()
            },
        )
        .unwrap_err();
    assert!(matches!(e, BoneError::UnknownRegion { code: 0, .. }));
}

#[test]
fn default_pose_puts_both_bones_in_front_of_the_arm() {
    for kind in [Bone::Femur, Bone::Tibia] {
        let plan = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../data/plans/{}.toml", kind.name()));
        let pose = plan_placement(&plan).unwrap();
        let bone = Anatomy::adult(kind);
        for l in bone.landmarks() {
            let p = pose * l.point_m;
            assert!(
                p.x > 0.35 && p.x < 0.75 && p.coords.norm() < 0.9,
                "{kind} {} at {p:?}",
                l.name
            );
        }
    }
}

#[test]
fn cli_writes_the_same_case_for_the_same_seed() {
    let exe = env!("CARGO_BIN_EXE_tka-sim");
    let (a, b) = (scratch("cli-a"), scratch("cli-b"));
    for dir in [&a, &b] {
        // From the repository's root, where the default plan path points.
        let status = Command::new(exe)
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .args([
                "digitize",
                "--bone",
                "tibia",
                "--pose-default",
                "--points",
                "120",
                "--regions",
                "1,2",
            ])
            .args([
                "--noise-mm",
                "0.3",
                "--outliers",
                "0.1",
                "--landmark-error-mm",
                "2",
                "--seed",
                "3",
            ])
            .arg("--out")
            .arg(dir)
            .output()
            .unwrap();
        assert!(
            status.status.success(),
            "{}",
            String::from_utf8_lossy(&status.stderr)
        );
    }
    for f in [
        "data.csv",
        "data_landmarks.csv",
        "model_landmarks.csv",
        "truth.json",
    ] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
    assert_eq!(read_csv(&a.join("data.csv")).len(), 120);
    let bad = Command::new(exe)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args([
            "digitize",
            "--bone",
            "tibia",
            "--pose-default",
            "--regions",
            "9",
            "--out",
        ])
        .arg(&a)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("region 9"));
    let ply = a.join("tibia.ply");
    let made = Command::new(exe)
        .args(["bone", "--bone", "tibia", "--out"])
        .arg(&ply)
        .output()
        .unwrap();
    assert!(made.status.success() && ply.exists() && a.join("tibia.stl").exists());
    for d in [a, b] {
        std::fs::remove_dir_all(d).unwrap();
    }
}
