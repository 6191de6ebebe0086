//! The registration's basin experiment: the cartilage-like outliers of the digitizer, and a
//! tiny case set written, read back, registered and scored (the full run is `tka-sim basin`).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap fails the test

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use registration::restarts::Restarts;
use registration::verdict::Criteria;
use sim::basin::cases::errors;
use sim::basin::{CaseConfig, run_ours, write_cases};
use sim::bone::{Bone, BoneShape, Tibia};
use sim::digitizer::cartilage::is_articular;
use sim::digitizer::{Cartilage, Digitizer, DigitizerConfig};

fn pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.5, -0.1, 0.2),
        UnitQuaternion::from_euler_angles(0.3, -0.5, 1.2),
    )
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn cartilage_moves_a_share_of_the_articular_points_out_by_0_2_to_1_mm_and_nothing_else() {
    let tibia = Tibia::adult();
    let d = Digitizer::new(&tibia);
    let plain = DigitizerConfig {
        points: 400,
        noise_95_m: 0.0,
        outlier_fraction: 0.1,
        seed: 9,
        ..DigitizerConfig::default()
    };
    let wet = DigitizerConfig {
        cartilage: Cartilage {
            fraction: 0.5,
            ..Cartilage::default()
        },
        ..plain.clone()
    };
    let a = d.digitize(&pose(), &plain).unwrap();
    let b = d.digitize(&pose(), &wet).unwrap();
    assert!(a.cartilage.is_empty());
    assert_eq!(a.outliers, b.outliers);
    let articular: Vec<usize> = (0..400)
        .filter(|i| {
            !b.outliers.contains(i)
                && is_articular(Bone::Tibia, &b.surface_ct_m[*i], b.point_regions[*i])
        })
        .collect();
    assert!(articular.len() > 50, "{}", articular.len());
    assert_eq!(
        b.cartilage.len(),
        (0.5 * articular.len() as f64).round() as usize
    );
    let ct_from_robot = pose().inverse();
    for i in 0..400 {
        let moved = (b.points_robot_m[i] - a.points_robot_m[i]).norm();
        if b.cartilage.contains(&i) {
            assert!(articular.contains(&i));
            assert!((0.2e-3..=1e-3).contains(&moved), "{moved}");
            // Outward, along the normal.
            let s = b.surface_ct_m[i];
            let off = ct_from_robot * b.points_robot_m[i] - s;
            assert!(off.normalize().dot(&tibia.normal(&s)) > 0.999);
        } else {
            assert_eq!(moved, 0.0, "point {i} moved");
        }
    }
    assert_eq!(a.landmarks, b.landmarks);
}

#[test]
fn a_small_case_set_is_written_registered_and_scored() {
    let dir = std::env::temp_dir().join(format!("tka-sim-basin-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let config = CaseConfig {
        bones: vec![Bone::Tibia],
        points: vec![60],
        data_sets: 1,
        starts: 1,
        angles_deg: vec![0.0, 40.0],
        offsets_mm: vec![10.0],
        bones_dir: root().join("data/bones"),
        plans_dir: root().join("data/plans"),
        ..CaseConfig::default()
    };
    let set = write_cases(&config, &dir).unwrap();
    assert_eq!(set.cases.len(), 2);
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cases.json")).unwrap()).unwrap();
    assert_eq!(index["format"], "tka-basin-cases/1");
    let c = &index["cases"][1];
    for key in [
        "model",
        "data",
        "start_model_from_data",
        "truth_model_from_data",
        "success",
    ] {
        assert!(!c[key].is_null(), "no {key}");
    }
    assert!(dir.join(c["model"].as_str().unwrap()).exists());
    assert!(dir.join(c["data"].as_str().unwrap()).exists());
    assert_eq!(c["success"]["rotation_deg"], 1.0);
    // The start is exactly 40° (and the angle-0 start 0°) from the truth.
    let ds = &set.data_sets[0];
    let targets = &set.models[0].targets_ct_m;
    let (rot0, _) = errors(&set.cases[0].start, &ds.truth, targets);
    let (rot, pos) = errors(&set.cases[1].start, &ds.truth, targets);
    assert!(rot0 < 1e-9 && (rot - 40.0).abs() < 1e-9, "{rot0} {rot}");
    assert!(pos > 10.0, "{pos}");
    let out = run_ours(&set, &[Restarts::Schedule], &Criteria::default(), |_, _| {}).unwrap();
    assert_eq!(out.len(), 2);
    for o in &out {
        assert!(o.success, "{o:?}");
        assert!(o.valid, "{o:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
