//! Far starts and knowing when it is wrong (issue 14), on the generated bones, small and
//! seeded so that they run in CI: the schedule of restarts beats the paper's 0.5° restarts
//! from far starts; the verdict flags a wrong minimum and passes the right one; a check point
//! off the surface invalidates; outliers beyond a cropped model's edge are removed. The full
//! experiment is `tka-sim basin` (docs/registration.md).

// Tests may unwrap: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use registration::evaluate::error_transform;
use registration::geometry::centroid;
use registration::io::Model;
use registration::protocol::{Init, Options, Registration, register};
use registration::restarts::Restarts;
use registration::surface::Surface;
use registration::verdict::{Criteria, judge};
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

struct Case {
    data: Vec<Point3<f64>>,
    start: Isometry3<f64>,
    truth: Isometry3<f64>,
}

/// 100 points over `regions`, 0.3 mm noise, 10% outliers 2–6 mm off; the truth perturbed by
/// exactly `deg` and 10 mm.
fn case(b: &SyntheticBone, regions: &[(u8, f64)], deg: f64, seed: u64) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = digitize_mesh(
        &b.model,
        &b.triangle_regions,
        &DigitizerOptions {
            count: 100,
            regions: Regions::Shares(regions.to_vec()),
            noise_sigma: sigma_from_95(0.3e-3),
            outlier_fraction: 0.1,
            outlier_offset: (0.002, 0.006),
        },
        &mut rng,
    )
    .unwrap();
    let truth = robot_from_ct().inverse();
    let pert = synthetic::perturbation(&mut rng, &centroid(&d.points), deg.to_radians(), 0.01);
    Case {
        data: d.points.iter().map(|p| robot_from_ct() * p).collect(),
        start: pert * truth,
        truth,
    }
}

fn within(b: &SyntheticBone, r: &Registration, truth: &Isometry3<f64>) -> bool {
    let e = error_transform(&r.model_from_data, truth, &centroid(&b.fiducials));
    e.angle.to_degrees() <= 1.0 && e.position_error() <= 1e-3
}

fn with(restarts: Restarts) -> Options {
    Options {
        restarts,
        ..Options::default()
    }
}

/// ICP and the outlier pass, no restarts: the wrong minimum of a far start, as it is.
fn no_restarts() -> Options {
    Options {
        max_restarts: 0,
        ..with(Restarts::Paper)
    }
}

/// The verdict's detector alone: the RMS limit out of the way (residuals grow with cartilage
/// and model error; the detector must not lean on them).
fn detector_only() -> Criteria {
    Criteria {
        max_rms: 5e-3,
        ..Criteria::default()
    }
}

/// The tibia's plateau and what surrounds it, as a surgeon reaches them.
const PLATEAU: [(u8, f64); 3] = [(1, 0.6), (2, 0.25), (3, 0.15)];

#[test]
fn the_schedule_escapes_far_starts_that_the_papers_restarts_cannot() {
    let b = synthetic::tibia();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let (mut ours, mut paper, mut n) = (0, 0, 0);
    for seed in 0..12 {
        let c = case(&b, &PLATEAU, 90.0, 500 + seed);
        let init = Init::Transform(c.start);
        let s = register(&surface, &c.data, &init, &with(Restarts::Schedule)).unwrap();
        let p = register(&surface, &c.data, &init, &with(Restarts::Paper)).unwrap();
        ours += within(&b, &s, &c.truth) as u32;
        paper += within(&b, &p, &c.truth) as u32;
        n += 1;
    }
    eprintln!("from 90°/10 mm: schedule {ours}/{n}, paper {paper}/{n}");
    assert!(ours >= 11, "schedule: {ours}/{n}");
    assert!(ours >= paper + 3, "schedule {ours} vs paper {paper} of {n}");
}

#[test]
fn the_verdict_flags_a_wrong_minimum_and_passes_the_right_one() {
    let b = synthetic::tibia();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let criteria = detector_only();
    // Plain ICP from far starts ends in wrong minima; the schedule from the same starts does not.
    let (mut wrong, mut wrong_flagged, mut right, mut right_flagged) = (0, 0, 0, 0);
    // Wrong minima the verdict passed, (seed, restarts): none. Until the half turns
    // (`Schedule::half_turns`), this set held a tibia turned 180° about its shaft (seeds 701 and
    // 706; see `the_half_turns_expose_a_tibia_turned_about_its_shaft`).
    let mut missed = Vec::new();
    for seed in 0..8 {
        let c = case(&b, &PLATEAU, 90.0, 700 + seed);
        let init = Init::Transform(c.start);
        for opts in [no_restarts(), with(Restarts::Schedule)] {
            let r = register(&surface, &c.data, &init, &opts).unwrap();
            let v = judge(&r, None, &criteria);
            if within(&b, &r, &c.truth) {
                right += 1;
                right_flagged += !v.valid as u32;
                if !v.valid {
                    eprintln!(
                        "right flagged: {:?} {:?} {:?}",
                        v.reasons, r.envelope, v.evidence
                    );
                }
            } else {
                let e = error_transform(&r.model_from_data, &c.truth, &centroid(&b.fiducials));
                eprintln!(
                    "wrong: {:.2}° {:.2} mm lifted {} env {:?} {:?}",
                    e.angle.to_degrees(),
                    e.position_error() * 1e3,
                    r.lifted.len(),
                    r.envelope,
                    v.evidence
                );
                wrong += 1;
                let flagged = v
                    .reasons
                    .iter()
                    .any(|w| w.contains("wrong minimum") || w.contains("ambiguous"));
                if flagged {
                    wrong_flagged += !v.valid as u32;
                } else {
                    missed.push((700 + seed, opts.max_restarts));
                }
            }
        }
    }
    eprintln!("wrong {wrong_flagged}/{wrong} flagged, right {right_flagged}/{right} flagged");
    assert!(wrong >= 4, "the set must hold wrong minima: {wrong}");
    assert_eq!(missed, [], "wrong minima the verdict passed");
    assert_eq!(wrong_flagged as usize + missed.len(), wrong);
    assert!(right >= 4 && right_flagged == 0, "{right_flagged}/{right}");
}

/// A proximal tibia turned half a turn about its shaft fits a plateau digitization nearly as
/// well as the truth (83–87% of the points within 1 mm, RMS 0.14–0.21 mm): plain ICP from a far
/// start ends there (seed 701) and so, without the half turns, does the schedule (701 and 706).
/// With them, the schedule turns back to the truth, and the verdict on plain ICP's answer sees
/// the truth as a better-scoring rival.
#[test]
fn the_half_turns_expose_a_tibia_turned_about_its_shaft() {
    let b = synthetic::tibia();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let criteria = detector_only();
    let half_turned = |r: &Registration, c: &Case| {
        let e = error_transform(&r.model_from_data, &c.truth, &centroid(&b.fiducials));
        e.angle.to_degrees() > 179.0
    };
    for (seed, restarts) in [(701, 0), (701, 20), (706, 20)] {
        let c = case(&b, &PLATEAU, 90.0, seed);
        let init = Init::Transform(c.start);
        let base = if restarts == 0 {
            no_restarts()
        } else {
            with(Restarts::Schedule)
        };
        let mut without = base.clone();
        without.schedule.half_turns = false;
        let r = register(&surface, &c.data, &init, &without).unwrap();
        assert!(half_turned(&r, &c), "seed {seed}: no half turn to find");
        assert!(
            judge(&r, None, &criteria).valid,
            "seed {seed}: flagged without"
        );
        let r = register(&surface, &c.data, &init, &base).unwrap();
        if restarts == 0 {
            let v = judge(&r, None, &criteria);
            assert!(
                half_turned(&r, &c) && !v.valid,
                "seed {seed}: {:?}",
                v.evidence
            );
            assert!(
                v.reasons.iter().any(|w| w.contains("ambiguous")),
                "{:?}",
                v.reasons
            );
            // The advice is what a surgeon can do: the accessible surface, the direction the
            // points constrain least, or the reduced model.
            assert!(
                v.reasons.iter().any(|w| w.contains("accessible surface")
                    && w.contains("the weakest direction: ")
                    && w.contains("--model-regions")),
                "{:?}",
                v.reasons
            );
            assert!(v.evidence.rival_angle_deg.is_some_and(|a| a > 170.0));
        } else {
            assert!(within(&b, &r, &c.truth), "seed {seed}: still half-turned");
            assert!(judge(&r, None, &criteria).valid);
        }
    }
}

#[test]
fn a_check_point_off_the_surface_invalidates() {
    let b = synthetic::femur();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let c = case(&b, &[(1, 0.75), (2, 0.25)], 5.0, 11);
    let r = register(
        &surface,
        &c.data,
        &Init::Transform(c.start),
        &Options::default(),
    )
    .unwrap();
    let criteria = Criteria::default();
    assert!(judge(&r, Some(&[0.2e-3, 0.4e-3]), &criteria).valid);
    let v = judge(&r, Some(&[0.2e-3, 1.5e-3]), &criteria);
    assert!(!v.valid);
    assert!(
        v.reasons.iter().any(|w| w.contains("check point")),
        "{:?}",
        v.reasons
    );
    let loose = Criteria {
        check_point_tolerance: 2e-3,
        ..criteria
    };
    assert!(judge(&r, Some(&[0.2e-3, 1.5e-3]), &loose).valid);
}

/// A curved sheet z = h(x, y) as a mesh over x in [0, 30] mm, y in [0, 40] mm, 1 mm cells.
fn sheet(h: impl Fn(f64, f64) -> f64) -> Model {
    let (nx, ny) = (31usize, 41usize);
    let mut points = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let (x, y) = (i as f64 * 1e-3, j as f64 * 1e-3);
            points.push(Point3::new(x, y, h(x, y)));
        }
    }
    let mut tris = Vec::new();
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let v = (j * nx + i) as u32;
            tris.push([v, v + 1, v + nx as u32]);
            tris.push([v + 1, v + nx as u32 + 1, v + nx as u32]);
        }
    }
    Model {
        points,
        triangles: Some(tris),
        ..Model::default()
    }
}

#[test]
fn outliers_beyond_a_cropped_edge_are_removed() {
    // A bowl; the data cover it and go on 3–8 mm past its edge at x = 30 mm along the bowl's
    // tangent plane there: close to that plane, but 1.5–5 mm from the model's surface.
    let h = |x: f64, y: f64| 8.0 * ((x - 0.015).powi(2) + (y - 0.02).powi(2));
    let model = sheet(h);
    let surface = Surface::new(&model).unwrap();
    let mut data = Vec::new();
    for j in 0..12 {
        for i in 0..10 {
            let (x, y) = (0.002 + i as f64 * 0.0029, 0.003 + j as f64 * 0.0031);
            data.push(Point3::new(x, y, h(x, y)));
        }
    }
    let beyond: Vec<usize> = (0..12)
        .map(|k| {
            let (x, y) = (0.033 + (k % 6) as f64 * 0.001, 0.005 + k as f64 * 0.0025);
            // The tangent plane at the edge (x = 30 mm), continued.
            let dzdx = 16.0 * (0.030 - 0.015);
            data.push(Point3::new(x, y, h(0.030, y) + dzdx * (x - 0.030)));
            data.len() - 1
        })
        .collect();
    let opts = Options::default();
    let r = register(
        &surface,
        &data,
        &Init::Transform(Isometry3::identity()),
        &opts,
    )
    .unwrap();
    for i in &beyond {
        assert!(
            r.outliers.contains(i),
            "point {i} past the edge kept: {:?}",
            r.outliers
        );
    }
    assert!(r.outliers.len() <= beyond.len() + 2, "{:?}", r.outliers);
    // The tangent plane alone would call them on the surface.
    for i in &beyond {
        let p = r.model_from_data * data[*i];
        let c = surface.closest(&p, registration::surface::Matching::Vertices);
        assert!((p - c.point).dot(&c.normal).abs() < 0.5e-3);
        assert!(surface.distance_to_surface(&p) > 1e-3);
    }
}

#[test]
fn the_verdict_refuses_an_answer_far_from_the_landmarks() {
    let b = synthetic::tibia();
    let surface = Surface::new(&lattice(&b)).unwrap();
    let c = case(&b, &PLATEAU, 0.0, 31);
    // Four landmarks on the model, digitized 1.5 mm off: a fit a few degrees from the truth.
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    let model: Vec<Point3<f64>> = [0, 2000, 5000, 9000]
        .iter()
        .map(|&i| b.model.points[i])
        .collect();
    let digitized: Vec<Point3<f64>> = model
        .iter()
        .map(|p| c.truth.inverse() * (synthetic::perturbation(&mut rng, p, 0.0, 1.5e-3) * p))
        .collect();
    let criteria = Criteria::default();
    let init = Init::Landmarks {
        model: model.clone(),
        data: digitized,
    };
    let r = register(&surface, &c.data, &init, &Options::default()).unwrap();
    let v = judge(&r, None, &criteria);
    assert!(within(&b, &r, &c.truth) && v.valid, "{:?}", v.reasons);
    assert!(
        v.evidence.landmark_angle_deg.is_some_and(|a| a < 10.0),
        "{:?}",
        v.evidence
    );
    // The same answer against landmarks picked 60° round the model's z axis: refused.
    let mut far = r.clone();
    let p = far.preregistration.as_mut().unwrap();
    p.model_from_data = Isometry3::rotation(Vector3::z() * 60f64.to_radians()) * p.model_from_data;
    let v = judge(&far, None, &criteria);
    assert!(!v.valid, "{:?}", v.evidence);
    assert!(
        v.reasons.iter().any(|w| w.contains("landmarks' fit")),
        "{:?}",
        v.reasons
    );
    // Without landmarks there is nothing to compare with.
    let mut none = r;
    none.preregistration = None;
    let v = judge(&none, None, &criteria);
    assert!(v.valid && v.evidence.landmark_angle_deg.is_none());
}
