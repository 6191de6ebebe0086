//! Accuracy of the protocol on the generated bones (the targets), the porcine-femur
//! case the diagnostics must catch, and determinism.

// Tests may unwrap: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use registration::evaluate::error_transform;
use registration::geometry::centroid;
use registration::io::Model;
use registration::protocol::{Init, Options, register};
use registration::surface::{Matching, Surface};
use tka_lab::digitizer::{DigitizerOptions, Regions, digitize_mesh, sigma_from_95};
use tka_lab::synthetic::{self, SyntheticBone};

fn robot_from_ct() -> Isometry3<f64> {
    Isometry3::new(Vector3::new(0.6, -0.1, 0.3), Vector3::new(0.1, 0.2, -0.3))
}

fn lattice(b: &SyntheticBone) -> Model {
    Model {
        triangles: None,
        normals: None,
        ..b.model.clone()
    }
}

struct Trial {
    angle_deg: f64,
    position_mm: f64,
    helical_deg: Vector3<f64>,
    registration: registration::protocol::Registration,
}

/// Digitizes, moves into the robot frame, perturbs the truth by exactly `deg`/`mm`, registers.
#[allow(clippy::too_many_arguments)]
fn trial(
    b: &SyntheticBone,
    surface: &Surface,
    regions: &[(u8, f64)],
    noise_95_mm: f64,
    outliers: f64,
    deg: f64,
    mm: f64,
    opts: &Options,
    seed: u64,
) -> Trial {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = digitize_mesh(
        &b.model,
        &b.triangle_regions,
        &DigitizerOptions {
            count: 200,
            regions: Regions::Shares(regions.to_vec()),
            noise_sigma: sigma_from_95(noise_95_mm / 1000.0),
            outlier_fraction: outliers,
            outlier_offset: (0.002, 0.006),
        },
        &mut rng,
    )
    .unwrap();
    let truth = robot_from_ct().inverse();
    let data: Vec<Point3<f64>> = d.points.iter().map(|p| robot_from_ct() * p).collect();
    let pert = synthetic::perturbation(
        &mut rng,
        &centroid(&d.points),
        deg.to_radians(),
        mm / 1000.0,
    );
    let r = register(surface, &data, &Init::Transform(pert * truth), opts).unwrap();
    let e = error_transform(&r.model_from_data, &truth, &centroid(&b.fiducials));
    Trial {
        angle_deg: e.angle.to_degrees(),
        position_mm: e.position_error() * 1000.0,
        helical_deg: e.helical.map(f64::to_degrees),
        registration: r,
    }
}

#[test]
fn noise_free_data_are_recovered_to_a_hundredth_from_15_degrees_15_mm() {
    // Mesh model, triangle matching, data on the surface: the truth is the exact minimum.
    for (b, regions) in [
        (synthetic::femur(), vec![(1u8, 0.75), (2, 0.25)]),
        (synthetic::tibia(), vec![(1u8, 0.6), (2, 0.25), (3, 0.15)]),
    ] {
        let surface = Surface::new(&b.model).unwrap();
        let opts = Options {
            icp: registration::icp::IcpOptions {
                matching: Matching::Triangles,
                ..Default::default()
            },
            ..Options::default()
        };
        for seed in 0..6 {
            let (deg, mm) = if seed < 4 { (15.0, 15.0) } else { (7.0, 12.0) };
            let t = trial(&b, &surface, &regions, 0.0, 0.0, deg, mm, &opts, seed);
            assert!(
                t.angle_deg < 0.01 && t.position_mm < 0.01,
                "{:?} seed {seed}: {:.4}° {:.4} mm",
                b.bone,
                t.angle_deg,
                t.position_mm
            );
            assert!(t.registration.outliers.is_empty());
        }
    }
}

#[test]
fn noise_free_data_on_the_lattice_points_are_recovered_exactly() {
    // The paper's setting: a point lattice, and data that are (a subset of) its points.
    let b = synthetic::femur();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let idx: Vec<usize> = (0..b.model.points.len())
        .filter(|&i| matches!(b.model.regions.as_ref().unwrap()[i], 1 | 2))
        .step_by(37)
        .take(200)
        .collect();
    let model_pts: Vec<Point3<f64>> = idx.iter().map(|&i| b.model.points[i]).collect();
    let data: Vec<Point3<f64>> = model_pts.iter().map(|p| robot_from_ct() * p).collect();
    let truth = robot_from_ct().inverse();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..4 {
        let pert =
            synthetic::perturbation(&mut rng, &centroid(&model_pts), 15f64.to_radians(), 0.015);
        let r = register(
            &surface,
            &data,
            &Init::Transform(pert * truth),
            &Options::default(),
        )
        .unwrap();
        let e = error_transform(&r.model_from_data, &truth, &centroid(&b.fiducials));
        assert!(
            e.angle.to_degrees() < 0.01 && e.position_error() < 1e-5,
            "{e:?}"
        );
    }
}

#[test]
fn noisy_data_with_outliers_over_40_percent_within_1_degree_1_mm_from_95_percent_of_starts() {
    // Tibia area A: 40% of the surface. 0.3 mm noise (95%), 10% outliers 2–6 mm off.
    let b = synthetic::tibia();
    let shares = synthetic::region_shares(&b.model, &b.triangle_regions);
    let a_share = shares.iter().find(|s| s.0 == 1).unwrap().1;
    assert!((a_share - 0.40).abs() < 0.03, "area A is {a_share}");
    let surface = Surface::new(&lattice(&b)).unwrap();
    let n = 24;
    let (mut full_ok, mut plain_ok) = (0, 0);
    for seed in 0..n {
        let ok = |t: &Trial| t.angle_deg < 1.0 && t.position_mm < 1.0;
        let t = trial(
            &b,
            &surface,
            &[(1, 1.0)],
            0.3,
            0.1,
            15.0,
            15.0,
            &Options::default(),
            1000 + seed,
        );
        full_ok += ok(&t) as u32;
        let t = trial(
            &b,
            &surface,
            &[(1, 1.0)],
            0.3,
            0.1,
            15.0,
            15.0,
            &Options::plain_icp(),
            1000 + seed,
        );
        plain_ok += ok(&t) as u32;
    }
    let (full, plain) = (full_ok as f64 / n as f64, plain_ok as f64 / n as f64);
    eprintln!("success within 1°/1 mm: full protocol {full:.2}, plain ICP {plain:.2}");
    assert!(full >= 0.95, "full protocol: {full}");
    assert!(plain <= 0.6, "plain ICP should fail often here: {plain}");
}

#[test]
fn porcine_femur_without_the_posterior_compartment_errs_about_the_mediolateral_axis() {
    // The paper's porcine femur: data over the accessible distal/anterior and side regions,
    // none on the posterior compartment, which the model still has.
    let b = synthetic::femur();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let trials = 16;
    let mut mean_abs = Vector3::zeros();
    let mut weakest = 0.0;
    for seed in 0..trials {
        let t = trial(
            &b,
            &surface,
            &[(1, 0.75), (2, 0.25)],
            0.3,
            0.05,
            10.0,
            10.0,
            &Options::default(),
            2000 + seed,
        );
        let d = &t.registration.diagnostics;
        // The diagnostics name the weak direction and warn.
        assert_eq!(d.weakest().unwrap().name, "rotation about x", "seed {seed}");
        assert!(d.is_weak());
        assert!(
            t.registration
                .warnings
                .iter()
                .any(|w| w.contains("rotation about x"))
        );
        let (rot_sd, _) = d.standard_deviations();
        assert!(rot_sd[0] > rot_sd[1] && rot_sd[0] > rot_sd[2], "{rot_sd:?}");
        mean_abs += t.helical_deg.abs() / trials as f64;
        weakest += d.weakest_constraint / trials as f64;
    }
    // The error itself is mostly a rotation about x.
    assert!(
        mean_abs.x > 1.5 * mean_abs.y.max(mean_abs.z),
        "mean |θ| = {mean_abs:?}"
    );
    // With the posterior compartment digitized, x is better constrained and the warning goes.
    let mut with_posterior = 0.0;
    let mut x_with = 0.0;
    for seed in 0..trials {
        let t = trial(
            &b,
            &surface,
            &[(1, 0.5), (2, 0.2), (4, 0.3)],
            0.3,
            0.05,
            10.0,
            10.0,
            &Options::default(),
            2000 + seed,
        );
        with_posterior += t.registration.diagnostics.weakest_constraint / trials as f64;
        x_with += t.helical_deg.x.abs() / trials as f64;
    }
    assert!(
        with_posterior > 2.0 * weakest,
        "{with_posterior} vs {weakest}"
    );
    assert!(x_with < mean_abs.x, "{x_with} vs {}", mean_abs.x);
}

#[test]
fn the_same_inputs_and_seed_give_bit_identical_output() {
    let b = synthetic::tibia();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let run = |seed: u64| {
        let opts = Options {
            seed,
            ..Options::default()
        };
        trial(
            &b,
            &surface,
            &[(1, 0.75), (2, 0.25)],
            0.3,
            0.1,
            10.0,
            10.0,
            &opts,
            77,
        )
        .registration
    };
    let (a, b2) = (run(3), run(3));
    assert_eq!(
        a.model_from_data.to_homogeneous(),
        b2.model_from_data.to_homogeneous()
    );
    assert_eq!(a.outliers, b2.outliers);
    assert_eq!((a.iterations, a.restarts), (b2.iterations, b2.restarts));
    assert_eq!(a.rms.to_bits(), b2.rms.to_bits());
}

#[test]
fn landmarks_with_picking_error_start_the_protocol() {
    use rand_distr::{Distribution, Normal};
    let b = synthetic::femur();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let d = digitize_mesh(
        &b.model,
        &b.triangle_regions,
        &DigitizerOptions {
            count: 200,
            regions: Regions::Shares(vec![(1, 0.75), (2, 0.25)]),
            noise_sigma: sigma_from_95(0.0003),
            outlier_fraction: 0.05,
            outlier_offset: (0.002, 0.006),
        },
        &mut rng,
    )
    .unwrap();
    let pick = Normal::new(0.0, 0.002).unwrap();
    let data_lm: Vec<Point3<f64>> = b
        .landmarks
        .iter()
        .map(|p| {
            robot_from_ct()
                * (p + Vector3::new(
                    pick.sample(&mut rng),
                    pick.sample(&mut rng),
                    pick.sample(&mut rng),
                ))
        })
        .collect();
    let data: Vec<Point3<f64>> = d.points.iter().map(|p| robot_from_ct() * p).collect();
    let init = Init::Landmarks {
        model: b.landmarks.clone(),
        data: data_lm,
    };
    let r = register(&surface, &data, &init, &Options::default()).unwrap();
    let p = r.preregistration.as_ref().unwrap();
    assert_eq!(p.residuals.len(), 4);
    assert!(p.three_dimensionality > 0.1);
    let e = error_transform(
        &r.model_from_data,
        &robot_from_ct().inverse(),
        &centroid(&b.fiducials),
    );
    assert!(
        e.angle.to_degrees() < 1.0 && e.position_error() < 1e-3,
        "{e:?}"
    );
    assert!(r.rms_initial > r.rms);
}

#[test]
fn bad_configurations_are_refused() {
    let b = synthetic::tibia();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let line: Vec<Point3<f64>> = (0..50)
        .map(|i| Point3::new(i as f64 * 0.001, 0.0, 0.0))
        .collect();
    let e = register(
        &surface,
        &line,
        &Init::Transform(Isometry3::identity()),
        &Options::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("line"), "{e}");
    let few = &b.model.points[..5];
    let e = register(
        &surface,
        few,
        &Init::Transform(Isometry3::identity()),
        &Options::default(),
    )
    .unwrap_err();
    assert!(matches!(e, registration::Error::TooFewDataPoints { .. }));
    let small = Surface::new(&Model {
        points: b.model.points[..300].to_vec(),
        ..Model::default()
    })
    .unwrap();
    let many: Vec<Point3<f64>> = b.model.points.iter().step_by(20).copied().collect();
    let e = register(
        &small,
        &many,
        &Init::Transform(Isometry3::identity()),
        &Options::default(),
    )
    .unwrap_err();
    assert!(
        matches!(e, registration::Error::ModelSmallerThanData { .. }),
        "{e}"
    );
}
