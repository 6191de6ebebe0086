//! Points a cartilage layer lifted off the bone (the realistic world's `[cartilage]`, docs/sim.md):
//! least squares sits half a layer above the bone and misses the domain's 1 mm / 1°; the
//! envelope stage (`registration::envelope`) finds the bone under the points, and the verdict
//! passes it. On the generated femur, small and seeded so that it runs in CI.

// Tests may unwrap: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use registration::evaluate::error_transform;
use registration::geometry::centroid;
use registration::protocol::{Init, Options, register};
use registration::surface::{Matching, Surface};
use registration::verdict::{Criteria, judge};
use tka_lab::digitizer::{DigitizerOptions, Regions, digitize_mesh, sigma_from_95};
use tka_lab::synthetic;

/// 200 points: 120 on the distal/anterior region (1), 80 on the sides (2); of region 1's, 70 %
/// lifted along the outward normal by U(0.8, 1.8) mm (a 2 mm layer partly pierced), then 0.3 mm
/// (95 %) noise; the truth a rigid move, the start 3° / 3 mm off it.
fn case(surface: &Surface, seed: u64) -> (Vec<Point3<f64>>, Isometry3<f64>, Isometry3<f64>) {
    let b = synthetic::femur();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut points = Vec::new();
    for (region, count, lifted) in [(1u8, 120, 0.7), (2, 80, 0.0)] {
        let d = digitize_mesh(
            &b.model,
            &b.triangle_regions,
            &DigitizerOptions {
                count,
                regions: Regions::Shares(vec![(region, 1.0)]),
                noise_sigma: sigma_from_95(0.3e-3),
                outlier_fraction: 0.0,
                outlier_offset: (0.002, 0.006),
            },
            &mut rng,
        )
        .unwrap();
        for p in d.points {
            let lift = if rng.random_range(0.0..1.0) < lifted {
                rng.random_range(0.8e-3..1.8e-3)
            } else {
                0.0
            };
            points.push(p + surface.closest(&p, Matching::Triangles).normal * lift);
        }
    }
    let robot_from_ct = Isometry3::new(Vector3::new(0.6, -0.1, 0.3), Vector3::new(0.1, 0.2, -0.3));
    let truth = robot_from_ct.inverse();
    let pert = synthetic::perturbation(&mut rng, &centroid(&points), 3f64.to_radians(), 3e-3);
    let data = points.iter().map(|p| robot_from_ct * p).collect();
    (data, truth, pert * truth)
}

#[test]
fn the_bone_under_a_cartilage_layer_is_found_and_least_squares_misses_it() {
    let b = synthetic::femur();
    let surface = Surface::new(&b.model).unwrap();
    let at = centroid(&b.fiducials);
    let (mut ls_worst, mut env_worst) = (0.0f64, 0.0f64);
    for seed in 0..3 {
        let (data, truth, start) = case(&surface, 40 + seed);
        let init = Init::Transform(start);
        // The model is the bone here: declared so (a declared CT error widens the surface σ).
        let opts = Options {
            model_error: None,
            ..Options::default()
        };
        let ls = register(
            &surface,
            &data,
            &init,
            &Options {
                envelope: None,
                ..opts.clone()
            },
        )
        .unwrap();
        let env = register(&surface, &data, &init, &opts).unwrap();
        let err = |r: &registration::protocol::Registration| {
            let e = error_transform(&r.model_from_data, &truth, &at);
            (e.angle.to_degrees(), e.position_error() * 1e3)
        };
        let (ls_deg, ls_mm) = err(&ls);
        let (env_deg, env_mm) = err(&env);
        eprintln!(
            "seed {seed}: least squares {ls_deg:.3}° {ls_mm:.3} mm, envelope {env_deg:.3}° {env_mm:.3} mm, {} lifted",
            env.lifted.len()
        );
        ls_worst = ls_worst.max(ls_mm);
        env_worst = env_worst.max(env_mm.max(env_deg));
        // Over seeds 40..64 the envelope's worst is 0.61° / 0.10 mm (docs/registration.md);
        // least squares' 0.5–4.2° / 0.6–1.6 mm.
        assert!(
            env_deg < 0.75 && env_mm < 0.35,
            "seed {seed}: {env_deg}° {env_mm} mm"
        );
        let v = judge(&env, None, &Criteria::default());
        assert!(v.valid, "seed {seed}: {:?}", v.reasons);
        // About the 84 lifted points (70 % of 120), not the bare ones.
        assert!(
            (60..=100).contains(&env.lifted.len()),
            "{}",
            env.lifted.len()
        );
    }
    // The world can make least squares fail: half a layer, about the domain's whole budget.
    assert!(ls_worst > 0.6, "least squares worst {ls_worst:.3} mm");
    eprintln!("worst: least squares {ls_worst:.3} mm, envelope {env_worst:.3}");
}
