//! The realistic world's error sources, each shown to do what docs/sim.md says (on: the error
//! it adds is about the expected size; off: nothing changes). The CT model error, the
//! reference and the world file have unit tests next to their code; the surgery-level effect
//! and the thread-count independence are in `surgery_run.rs`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap fails the test

use controller::kinematics::Puma560;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use sim::arm::{deflect, take_up_backlash};
use sim::bone::{Bone, BoneRegions, BoneShape, Femur};
use sim::digitizer::cartilage::{CartilageLayer, is_articular};
use sim::digitizer::{Digitizer, DigitizerConfig, Pattern};
use sim::realism::WorldErrors;
use sim::realism::arm::{residual_rms_m, true_arm};

fn pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.5, -0.1, 0.2),
        UnitQuaternion::from_euler_angles(0.3, -0.5, 1.2),
    )
}

#[test]
fn the_off_cartilage_pattern_takes_no_point_where_the_layer_can_lift_it() {
    for bone in [Bone::Femur, Bone::Tibia] {
        let shape = sim::bone::Anatomy::adult(bone);
        let d = Digitizer::new(&shape);
        let wet = DigitizerConfig {
            points: 400,
            seed: 7,
            cartilage_layer: Some(CartilageLayer::default()),
            ..DigitizerConfig::default()
        };
        let on_articular = |c: &sim::digitizer::DigitizedCase| {
            (0..c.points_robot_m.len())
                .filter(|&i| is_articular(bone, &c.surface_ct_m[i], c.point_regions[i]))
                .count()
        };
        let everywhere = d.digitize(&pose(), &wet).unwrap();
        // The default pattern: a good share of the points on the articular surfaces, most of
        // them lifted.
        assert!(
            on_articular(&everywhere) > 80,
            "{bone}: {}",
            on_articular(&everywhere)
        );
        assert!(everywhere.cartilage.len() > 50, "{bone}");
        let off = d
            .digitize(
                &pose(),
                &DigitizerConfig {
                    pattern: Pattern::OffCartilage,
                    ..wet.clone()
                },
            )
            .unwrap();
        assert_eq!(off.points_robot_m.len(), 400);
        // Sampled on the triangles off the layer, projected onto the exact surface: a point
        // or two can land across the layer's edge, none lifted by more than the edge allows.
        assert!(on_articular(&off) <= 4, "{bone}: {}", on_articular(&off));
        assert!(off.cartilage.len() <= 4, "{bone}: {:?}", off.cartilage);
        // Still spread over every accessible region.
        for r in bone.accessible_regions() {
            let n = off.point_regions.iter().filter(|&&p| p == *r).count();
            assert!(n > 10, "{bone}: region {r} has {n} points");
        }
    }
}

#[test]
fn the_cartilage_layer_puts_most_articular_points_half_a_millimetre_to_two_off_the_bone() {
    let femur = Femur::adult();
    let d = Digitizer::new(&femur);
    let dry = DigitizerConfig {
        points: 400,
        noise_95_m: 0.0,
        outlier_fraction: 0.1,
        seed: 5,
        ..DigitizerConfig::default()
    };
    let layer = CartilageLayer::default();
    let wet = DigitizerConfig {
        cartilage_layer: Some(layer),
        ..dry.clone()
    };
    let a = d.digitize(&pose(), &dry).unwrap();
    let b = d.digitize(&pose(), &wet).unwrap();
    // Off: today's case, bit for bit.
    assert_eq!(
        a,
        d.digitize(&pose(), &DigitizerConfig { ..dry.clone() })
            .unwrap()
    );
    assert!(a.cartilage.is_empty());
    assert_eq!(a.outliers, b.outliers);
    assert_eq!(a.landmarks, b.landmarks);
    let articular: Vec<usize> = (0..400)
        .filter(|i| {
            !b.outliers.contains(i)
                && is_articular(Bone::Femur, &b.surface_ct_m[*i], b.point_regions[*i])
        })
        .collect();
    assert!(articular.len() > 80, "{}", articular.len());
    let share = b.cartilage.len() as f64 / articular.len() as f64;
    // Pierced to the bone 30% of the time.
    assert!((share - 0.7).abs() < 0.1, "{share}");
    let ct_from_robot = pose().inverse();
    let mut offs = Vec::new();
    for i in 0..400 {
        let moved = (b.points_robot_m[i] - a.points_robot_m[i]).norm();
        if b.cartilage.contains(&i) {
            assert!(articular.contains(&i));
            // t (1 − u): 2 mm ± 25% times 0.4–0.9.
            assert!((0.2e-3..2.8e-3).contains(&moved), "{moved}");
            let s = b.surface_ct_m[i];
            let off = ct_from_robot * b.points_robot_m[i] - s;
            assert!(off.normalize().dot(&femur.normal(&s)) > 0.999);
            offs.push(moved * 1e3);
        } else {
            assert_eq!(moved, 0.0, "point {i} moved");
        }
    }
    let mean = offs.iter().sum::<f64>() / offs.len() as f64;
    // E[t (1 − u)] = 2 mm × 0.65 = 1.3 mm; the spread is not a constant.
    assert!((mean - 1.3).abs() < 0.2, "{mean}");
    let within = offs.iter().filter(|o| (0.5..=2.0).contains(*o)).count();
    assert!(
        within as f64 > 0.85 * offs.len() as f64,
        "{within}/{}",
        offs.len()
    );
    let (lo, hi) = offs
        .iter()
        .fold((f64::MAX, 0.0_f64), |(l, h), o| (l.min(*o), h.max(*o)));
    assert!(hi - lo > 0.8, "{lo}..{hi}");
}

#[test]
fn the_true_arm_misses_by_its_residual_and_the_nominal_one_not_at_all() {
    let nominal = Puma560::corke().with_tool(Isometry3::translation(0.0, 0.0, 0.15));
    let q = [0.1, 0.8, -2.6, 0.2, 0.7, 0.1];
    let w = WorldErrors::realistic();
    let t = true_arm(&nominal, &w.arm, &q, 3);
    let miss = (t.kin.fk(&q).translation.vector - nominal.fk(&q).translation.vector).norm();
    // One configuration of a 0.3 mm RMS residual.
    assert!((0.03e-3..1.2e-3).contains(&miss), "{miss}");
    assert!((residual_rms_m(&t.kin, &nominal, &q) - 0.3e-3).abs() < 1e-5);
    assert_eq!(t.kin.flange_from_tool(), nominal.flange_from_tool());
}

#[test]
fn backlash_lags_a_reversal_by_half_its_width() {
    let width = [0.02_f64.to_radians(); 6];
    let mut link = [0.0; 6];
    // Forward 1°: the link trails by half the width.
    take_up_backlash(&mut link, &[1f64.to_radians(); 6], &width);
    for l in link {
        assert!((l - (1f64.to_radians() - 0.01f64.to_radians())).abs() < 1e-12);
    }
    // Back by less than the width: the link does not move.
    let before = link;
    take_up_backlash(&mut link, &[(1.0 - 0.015_f64).to_radians(); 6], &width);
    assert_eq!(link, before);
    // Further back: it leads by half the width.
    take_up_backlash(&mut link, &[0.5f64.to_radians(); 6], &width);
    for l in link {
        assert!((l - (0.5f64.to_radians() + 0.01f64.to_radians())).abs() < 1e-12);
    }
    let mut none = [0.3; 6];
    take_up_backlash(&mut none, &[0.4; 6], &[0.0; 6]);
    assert_eq!(none, [0.4; 6]);
}

#[test]
fn compliance_gives_way_along_the_cutting_force_by_j_c_jt_f() {
    let arm = Puma560::corke().with_tool(Isometry3::translation(0.0, 0.0, 0.15));
    let q = [0.1, 0.8, -2.6, 0.2, 0.7, 0.1];
    let c = WorldErrors::realistic().arm.compliance_rad_per_nm;
    let f = Vector3::new(10.0, -5.0, 3.0);
    let qd = deflect(&arm, &q, &f, &c);
    let dx = arm.fk(&qd).translation.vector - arm.fk(&q).translation.vector;
    // Gives way along the force (a positive semi-definite compliance), by micrometres.
    assert!(dx.dot(&f) > 0.0);
    assert!((1e-6..100e-6).contains(&dx.norm()), "{}", dx.norm());
    assert_eq!(deflect(&arm, &q, &Vector3::zeros(), &c), q);
    assert_eq!(deflect(&arm, &q, &f, &[0.0; 6]), q);
}

/// What the paper's trials on the femur share: a scratch folder `NAME-PID`, the default-size
/// femur and the realistic world.
struct FemurExperiment {
    dir: std::path::PathBuf,
    root: std::path::PathBuf,
    shape: sim::bone::Anatomy,
    world: WorldErrors,
}

impl FemurExperiment {
    fn new(name: &str) -> Self {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        Self {
            dir: std::env::temp_dir().join(format!("{name}-{}", std::process::id())),
            world: WorldErrors::load(&root.join(sim::realism::REALISTIC_WORLD)).unwrap(),
            shape: sim::bone::Anatomy::with_size(Bone::Femur, 75e-3, 80e-3, sim::bone::Side::Right),
            root,
        }
    }

    /// World draw `seed`: the true bone and its CT model (labelled meshes), and the error's
    /// figures.
    fn models(
        &self,
        seed: u64,
    ) -> (
        registration::Model,
        registration::Model,
        sim::realism::ct::ModelErrorStats,
    ) {
        let (bone_ply, ct_ply, stats) = sim::realism::ct::write_experiment_models(
            &self.root.join("data/bones/femur.stl"),
            &self.shape,
            &self.world.ct_model,
            seed,
            &self.dir,
        )
        .unwrap();
        (
            registration::read_model(&bone_ply).unwrap(),
            registration::read_model(&ct_ply).unwrap(),
            stats,
        )
    }
}

impl Drop for FemurExperiment {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The paper's conditions for the experiments here: its digitizer, 5% outliers 2–6 mm off,
/// `trials` per cell, optionally its fiducial reference.
fn paper_settings(
    options: &registration::Options,
    trials: usize,
    seed: u64,
    reference: bool,
) -> tka_lab::experiment::Settings {
    use tka_lab::experiment::{Reference, Settings};
    let sigma = tka_lab::digitizer::sigma_from_95(0.3e-3);
    Settings {
        options: options.clone(),
        noise_sigma: sigma,
        outlier_fraction: 0.05,
        outlier_offset: (2e-3, 6e-3),
        trials,
        seed,
        reference: reference.then_some(Reference {
            ct_sigma: 0.08e-3,
            digitizer_sigma: sigma,
        }),
    }
}

/// The paper's Table 2 (femur, 144 points, 3 perturbations of 10°/10 mm here) under `options`:
/// the mean orientation error after outlier elimination, degrees, from the markdown.
fn table2_deg(
    spec: &tka_lab::experiment::Specimen,
    options: &registration::Options,
    seed: u64,
    reference: bool,
) -> f64 {
    let settings = paper_settings(options, 3, seed, reference);
    let md = tka_lab::experiment::table2(spec, &settings).unwrap();
    let row = md
        .lines()
        .find(|l| l.starts_with("| 10°/10 mm | orientation"))
        .unwrap();
    let after = row.split('|').nth(4).unwrap().trim();
    let (d, m) = after.split_once('°').unwrap();
    let m = m.split('\'').next().unwrap();
    d.parse::<f64>().unwrap() + m.parse::<f64>().unwrap() / 60.0
}

#[test]
fn the_papers_trials_on_the_ct_model_err_as_the_papers_did() {
    use registration::icp::{IcpOptions, Metric};
    use tka_lab::experiment::Specimen;
    let femur = FemurExperiment::new("tka-ct-model");
    // The paper's algorithm: point-to-point on the model's points, its 0.5° restarts.
    let paper_algorithm = registration::Options {
        icp: IcpOptions {
            metric: Metric::PointToPoint,
            matching: registration::surface::Matching::Vertices,
            ..IcpOptions::default()
        },
        ..registration::Options::paper()
    };
    let ours = registration::Options::default();
    let draws = 3;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (mut ours_bone, mut ours_ct, mut paper_ct, mut paper_ct_reference) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for seed in 1..=draws {
        let (truth, ct, stats) = femur.models(seed);
        assert!((stats.rms_mm - 0.42).abs() < 0.05, "{stats:?}");
        // Both labelled, the same mesh, the CT model's vertices moved.
        assert_eq!(truth.triangles, ct.triangles);
        assert_eq!(truth.regions, ct.regions);
        assert_ne!(truth.points, ct.points);
        let spec = |model, triangles| {
            Specimen::from_model(Bone::Femur, model, "model", triangles)
                .unwrap()
                .with_truth_surface(truth.clone(), "bone")
                .unwrap()
        };
        ours_bone.push(table2_deg(&spec(truth.clone(), true), &ours, seed, false));
        ours_ct.push(table2_deg(&spec(ct.clone(), true), &ours, seed, false));
        let lattice = spec(ct, false);
        paper_ct.push(table2_deg(&lattice, &paper_algorithm, seed, false));
        paper_ct_reference.push(table2_deg(&lattice, &paper_algorithm, seed, true));
    }
    let (ours_bone, ours_ct) = (mean(&ours_bone), mean(&ours_ct));
    let (paper_ct, paper_ct_reference) = (mean(&paper_ct), mean(&paper_ct_reference));
    // Ours on the exact bone: a few arc minutes; on its CT model the error grows several-fold.
    assert!(ours_bone < 0.25, "{ours_bone}");
    assert!(ours_ct > 3.0 * ours_bone, "{ours_ct} vs {ours_bone}");
    // The paper's algorithm on the CT model: within a factor 2 of the paper's Table 2 (1°13').
    let paper = 1.0 + 13.0 / 60.0;
    assert!((0.5 * paper..2.0 * paper).contains(&paper_ct), "{paper_ct}");
    // The fiducial reference moves the scored error (by its own few tenths of a degree).
    assert!(paper_ct_reference != paper_ct, "{paper_ct_reference}");
}

#[test]
fn the_papers_table_1_finds_the_flexion_error_only_where_the_model_is_not_the_bone() {
    // The paper's Table 1: the error is mostly a rotation about x (mediolateral: flexion),
    // "the lack of data in the posterior compartment". On the exact bone our protocol leaves
    // arc minutes; on the CT model the model error, which the accessible surfaces cannot
    // average out in flexion, makes x the largest by far.
    use tka_lab::experiment::{Specimen, table1_errors};
    let femur = FemurExperiment::new("tka-table1");
    let ours = registration::Options::default();
    let (mut exact, mut world_errors) = (Vec::new(), Vec::new());
    for seed in 1..=3 {
        let (truth, ct, _) = femur.models(seed);
        let settings = paper_settings(&ours, 10, seed, false);
        for (model, into) in [(truth.clone(), &mut exact), (ct, &mut world_errors)] {
            let spec = Specimen::from_model(Bone::Femur, model, "model", true)
                .unwrap()
                .with_truth_surface(truth.clone(), "bone")
                .unwrap();
            into.extend(
                table1_errors(&spec, &settings)
                    .unwrap()
                    .into_iter()
                    .map(|(_, a)| a),
            );
        }
    }
    let component = |e: &[registration::evaluate::ErrorTransform], axis: usize| {
        registration::stats::rms(
            &e.iter()
                .map(|t| t.helical[axis].to_degrees())
                .collect::<Vec<_>>(),
        )
    };
    let (wx, wy, wz) = (
        component(&world_errors, 0),
        component(&world_errors, 1),
        component(&world_errors, 2),
    );
    let about_x = world_errors
        .iter()
        .filter(|e| e.helical.abs().imax() == 0)
        .count() as f64
        / world_errors.len() as f64;
    // By chance, a third; measured 0.63 (19 of 30).
    assert!(about_x >= 0.5, "about x in {about_x} of the data sets");
    // Measured: θx 0.72°, θy 0.20°, θz 0.29° RMS.
    assert!(wx > 1.5 * wy.max(wz), "θx {wx}° θy {wy}° θz {wz}°");
    let ex = component(&exact, 0);
    // Measured: 0.11°.
    assert!(ex < 0.25 * wx, "exact bone θx {ex}° vs {wx}°");
}

#[test]
fn the_robot_reads_its_own_error_so_a_cut_in_the_same_pose_lands_on_the_point() {
    use controller::kinematics::IkOptions;
    use sim::realism::arm::robot_reading;
    let nominal = Puma560::corke().with_tool(Isometry3::translation(0.0, 0.0, 0.15));
    let q = [0.1, 0.8, -2.6, 0.2, 0.7, 0.1];
    let truth = true_arm(&nominal, &WorldErrors::realistic().arm, &q, 3);
    let home = nominal.fk(&q);
    let mut misread = Vec::new();
    for k in 0..27 {
        let d = Vector3::new(
            f64::from(k % 3) - 1.0,
            f64::from((k / 3) % 3) - 1.0,
            f64::from(k / 9) - 1.0,
        ) * 0.03;
        let p = nalgebra::Point3::from(home.translation.vector + d);
        let read = robot_reading(&truth, &nominal, &q, &p).unwrap();
        misread.push((read - p).norm());
        // The controller cuts at the point it read, in the pose it read it in: the true arm
        // takes the burr back to the point touched (to a micrometre: the nominal model gives
        // the read joints a slightly different orientation than the true arm had).
        let target = Isometry3::from_parts(Translation3::from(read.coords), home.rotation);
        let q_cut = nominal
            .ik_nearest(&target, &q, &IkOptions::default())
            .unwrap()
            .q_rad;
        let cut = truth.kin.fk(&q_cut).translation.vector;
        assert!(
            (cut - p.coords).norm() < 1e-6,
            "{}",
            (cut - p.coords).norm()
        );
    }
    // What it reads is off by the arm's kinematic error (0.3 mm RMS over the workspace).
    let rms = registration::stats::rms(&misread);
    assert!((0.05e-3..1.0e-3).contains(&rms), "{rms}");
    // An arm that is its model reads the point itself.
    let exact = sim::arm::ArmTruth {
        kin: nominal,
        ..truth
    };
    let p = nalgebra::Point3::from(home.translation.vector);
    assert!((robot_reading(&exact, &nominal, &q, &p).unwrap() - p).norm() < 1e-9);
}
