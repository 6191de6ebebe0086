//! Quick re-registration after the bone slipped on the table (`registration::reregister`), on
//! the simulator's bone models (`data/bones/*.ply`): registered from 200 points, the bone moved
//! by a slip, 15–30 new points digitized on one accessible patch, re-registered from the
//! previous registration. The re-registration must find the slip (TRE at the targets < 0.5 mm,
//! rotation < 0.3°) where keeping the previous registration errs by the slip itself; a move
//! beyond the bound, too few points and a patch that cannot constrain the pose are refused.

// Tests may unwrap: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use registration::Error;
use registration::geometry::{centroid, rotation_about};
use registration::icp::IcpOptions;
use registration::io::{Model, read_model};
use registration::protocol::{Init, Options, register};
use registration::reregister::{MonitorHint, QuickOptions, judge, reregister};
use registration::surface::{Matching, Surface};
use registration::verdict::Criteria;
use std::path::Path;
use tka_lab::digitizer::{DigitizerOptions, Regions, digitize_mesh};

/// One bone of `data/bones`: its mesh (`.stl`) and surface, each triangle's region (from the
/// nearest vertex of the `.ply`, which carries them), and the targets: the centroids of its
/// regions (where the planned cuts are, roughly).
struct Bone {
    mesh: Model,
    surface: Surface,
    regions: Vec<u8>,
    targets: Vec<Point3<f64>>,
}

fn bone(name: &str) -> Bone {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/bones");
    let ply = read_model(&dir.join(format!("{name}.ply"))).unwrap();
    let mesh = read_model(&dir.join(format!("{name}.stl"))).unwrap();
    let surface = Surface::new(&mesh).unwrap();
    let labelled = Surface::new(&Model {
        triangles: None,
        ..ply.clone()
    })
    .unwrap();
    let vertex_regions = ply.regions.clone().unwrap();
    let regions: Vec<u8> = mesh
        .triangles
        .as_ref()
        .unwrap()
        .iter()
        .map(|t| {
            let c = centroid(&t.map(|i| mesh.points[i as usize]));
            vertex_regions[labelled.closest_vertex(&c).vertex as usize]
        })
        .collect();
    let mut targets = Vec::new();
    for r in [1u8, 2, 3, 4] {
        let pts: Vec<Point3<f64>> = ply
            .points
            .iter()
            .zip(&vertex_regions)
            .filter(|(_, x)| **x == r)
            .map(|(p, _)| *p)
            .collect();
        if !pts.is_empty() {
            targets.push(centroid(&pts));
        }
    }
    Bone {
        mesh,
        surface,
        regions,
        targets,
    }
}

/// The bone in front of the robot (the experiments' pose).
fn robot_from_ct() -> Isometry3<f64> {
    Isometry3::new(Vector3::new(0.6, -0.1, 0.3), Vector3::new(0.1, 0.2, -0.3))
}

/// `count` points (CT frame) sampled by area on the triangles of `regions` whose centroid lies
/// within `radius` of `centre`, plus Gaussian noise σ per axis.
fn patch(
    b: &Bone,
    regions: &[u8],
    centre: &Point3<f64>,
    radius: f64,
    count: usize,
    sigma: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<Point3<f64>> {
    let tris = b.mesh.triangles.as_ref().unwrap();
    let chosen: Vec<u8> = tris
        .iter()
        .zip(&b.regions)
        .map(|(t, r)| {
            let c = centroid(&t.map(|i| b.mesh.points[i as usize]));
            u8::from(regions.contains(r) && (c - centre).norm() <= radius)
        })
        .collect();
    assert!(chosen.iter().filter(|&&c| c == 1).count() > count);
    let opts = DigitizerOptions {
        count,
        regions: Regions::Shares(vec![(1, 1.0)]),
        noise_sigma: sigma,
        outlier_fraction: 0.0,
        outlier_offset: (0.002, 0.006),
    };
    digitize_mesh(&b.mesh, &chosen, &opts, rng).unwrap().points
}

/// The protocol as `tka-register` runs it on a mesh: triangles.
fn protocol() -> Options {
    Options {
        icp: IcpOptions {
            matching: Matching::Triangles,
            ..IcpOptions::default()
        },
        ..Options::default()
    }
}

/// The first registration: 200 points over the accessible regions, from 3°/3 mm off.
fn first_registration(b: &Bone, truth_robot_from_ct: &Isometry3<f64>) -> Isometry3<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let all = centroid(&b.mesh.points);
    let mut pts = patch(b, &[1, 2, 3], &all, 1.0, 200, 0.1e-3, &mut rng);
    let data: Vec<Point3<f64>> = pts.drain(..).map(|p| truth_robot_from_ct * p).collect();
    let truth = truth_robot_from_ct.inverse();
    let start = Isometry3::new(
        Vector3::new(2e-3, -2e-3, 1e-3),
        Vector3::new(0.03, -0.03, 0.02),
    ) * truth;
    let r = register(&b.surface, &data, &Init::Transform(start), &protocol()).unwrap();
    r.model_from_data
}

/// A slip of `mm` along a fixed direction with `deg` about a fixed axis through the bone's
/// centroid (robot frame): `moved_from_registered`.
fn slip(b: &Bone, robot_from_ct: &Isometry3<f64>, mm: f64, deg: f64) -> Isometry3<f64> {
    let c = robot_from_ct * centroid(&b.mesh.points);
    let axis = Vector3::new(0.3, -0.8, 0.5).normalize();
    let dir = Vector3::new(0.6, 0.7, -0.4).normalize();
    Translation3::from(dir * mm * 1e-3)
        * rotation_about(
            &c,
            &UnitQuaternion::from_scaled_axis(axis * deg.to_radians()),
        )
}

/// Largest distance over the targets between two `model_from_data`, mm, and their angle, deg.
fn errors(b: &Bone, est: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let (e, t) = (est.inverse(), truth.inverse());
    let tre = b
        .targets
        .iter()
        .map(|p| (e * p - t * p).norm())
        .fold(0.0, f64::max);
    (
        tre * 1e3,
        (est * truth.inverse()).rotation.angle().to_degrees(),
    )
}

/// A bone registered, and what one slip does to it.
struct Case {
    b: Bone,
    /// The first registration's `model_from_data`.
    previous: Isometry3<f64>,
}

fn case(name: &str) -> Case {
    let b = bone(name);
    let previous = first_registration(&b, &robot_from_ct());
    Case { b, previous }
}

/// The bone moved by `slip`; `count` new points (robot frame) on a 50 mm patch of the
/// accessible regions around the centroid of region 1, σ 0.1 mm per axis; the new truth.
fn after(
    c: &Case,
    slip: &Isometry3<f64>,
    radius: f64,
    count: usize,
    seed: u64,
) -> (Vec<Point3<f64>>, Isometry3<f64>) {
    let now = slip * robot_from_ct();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pts = patch(
        &c.b,
        &[1, 2, 3],
        &c.b.targets[0],
        radius,
        count,
        0.1e-3,
        &mut rng,
    );
    (pts.iter().map(|p| now * p).collect(), now.inverse())
}

#[test]
fn slips_are_followed_where_the_previous_registration_misses_them() {
    let criteria = Criteria::default();
    let opts = QuickOptions::new(protocol());
    let (mut worst_tre, mut sum_deg, mut worst_deg, mut n) = (0.0f64, 0.0, 0.0f64, 0);
    for name in ["femur", "tibia"] {
        let c = case(name);
        for (mm, deg) in [(0.5, 0.2), (1.0, 0.5), (3.0, 1.0)] {
            for seed in 0..2 {
                let d = slip(&c.b, &robot_from_ct(), mm, deg);
                let (data, truth) = after(&c, &d, 50e-3, 30, seed + 10 * n as u64);
                let rr = reregister(&c.b.surface, &data, &c.previous, Some(&c.b.targets), &opts)
                    .unwrap();
                let v = judge(&rr, None, &criteria, &c.b.targets, &opts);
                let (tre, ang) = errors(&c.b, &rr.registration.model_from_data, &truth);
                let (stale, _) = errors(&c.b, &c.previous, &truth);
                eprintln!(
                    "{name} slip {mm} mm {deg}°: TRE {tre:.3} mm {ang:.3}°, previous {stale:.2} mm; moved {:.2} mm {:.2}°, {:.1} ms",
                    rr.moved.at_centroid * 1e3,
                    rr.moved.angle.to_degrees(),
                    rr.registration.timing.total * 1e3
                );
                assert!(v.valid, "{name} {mm} mm: {:?}", v.reasons);
                assert!(tre < 0.5, "{name} {mm} mm: TRE {tre} mm");
                // The test can fail: the previous registration is off by about the slip.
                assert!(stale > 0.8 * mm, "{name} {mm} mm: previous {stale} mm");
                assert!(
                    (rr.moved.at_centroid * 1e3 - mm).abs() < 0.5 * mm + 0.3,
                    "{:?}",
                    rr.moved
                );
                worst_tre = worst_tre.max(tre);
                worst_deg = worst_deg.max(ang);
                sum_deg += ang;
                n += 1;
            }
        }
    }
    let mean_deg = sum_deg / n as f64;
    eprintln!("worst TRE {worst_tre:.3} mm, rotation mean {mean_deg:.3}° worst {worst_deg:.3}°");
    assert!(
        mean_deg < 0.3 && worst_deg < 0.6,
        "{mean_deg}° {worst_deg}°"
    );
}

#[test]
fn the_monitors_displacement_starts_it_and_must_agree() {
    let c = case("femur");
    let d = slip(&c.b, &robot_from_ct(), 5.0, 2.0);
    let (data, truth) = after(&c, &d, 50e-3, 30, 3);
    // The data are in the robot frame here: the displacement is already in the data frame.
    let opts = QuickOptions {
        monitor: Some(MonitorHint::new(d)),
        ..QuickOptions::new(protocol())
    };
    let rr = reregister(&c.b.surface, &data, &c.previous, Some(&c.b.targets), &opts).unwrap();
    let m = rr.monitor.unwrap();
    assert!(m.agrees, "{m:?}");
    let v = judge(&rr, None, &Criteria::default(), &c.b.targets, &opts);
    assert!(v.valid, "{:?}", v.reasons);
    let (tre, _) = errors(&c.b, &rr.registration.model_from_data, &truth);
    assert!(tre < 0.5, "{tre}");
    // The start is the previous registration moved by the monitor: within the first
    // registration's error of the truth, where the previous one is 5 mm off.
    let (start_err, _) = errors(&c.b, &rr.start, &truth);
    assert!(start_err < 0.3, "{start_err}");
    // A monitor that says 3 mm more than the bone moved: the registration disagrees, refused.
    let wrong = Translation3::new(3e-3, 0.0, 0.0) * d;
    let opts = QuickOptions {
        monitor: Some(MonitorHint::new(wrong)),
        ..opts
    };
    let rr = reregister(&c.b.surface, &data, &c.previous, None, &opts).unwrap();
    let v = judge(&rr, None, &Criteria::default(), &c.b.targets, &opts);
    assert!(!rr.monitor.unwrap().agrees);
    assert!(
        v.reasons.iter().any(|r| r.contains("monitor")),
        "{:?}",
        v.reasons
    );
    assert!(!v.valid);
}

#[test]
fn a_move_beyond_the_bound_too_few_points_and_a_small_patch_are_refused() {
    let c = case("femur");
    let opts = QuickOptions::new(protocol());
    // 20 mm: refused, the move named.
    let d = slip(&c.b, &robot_from_ct(), 20.0, 1.0);
    let (data, _) = after(&c, &d, 50e-3, 30, 4);
    match reregister(&c.b.surface, &data, &c.previous, None, &opts) {
        Err(e @ Error::MovedTooFar { moved_mm, .. }) => {
            let text = e.to_string();
            eprintln!("{text}");
            assert!(
                moved_mm > 10.0 && text.contains("register again from landmarks"),
                "{text}"
            );
        }
        other => panic!("not refused: {other:?}"),
    }
    // 9 points: the error names the count.
    let d = slip(&c.b, &robot_from_ct(), 1.0, 0.5);
    let (data, _) = after(&c, &d, 50e-3, 9, 5);
    let e = reregister(&c.b.surface, &data, &c.previous, None, &opts).unwrap_err();
    assert!(
        matches!(e, Error::TooFewDataPoints { count: 9, min: 10 }),
        "{e}"
    );
    assert!(e.to_string().contains("9 data points"), "{e}");
    // 30 points on a 12 mm patch: a small RMS, but the verdict refuses it as poorly
    // constrained, whatever the RMS says.
    let (data, _) = after(&c, &d, 12e-3, 30, 6);
    let rr = reregister(&c.b.surface, &data, &c.previous, Some(&c.b.targets), &opts).unwrap();
    let v = judge(&rr, None, &Criteria::default(), &c.b.targets, &opts);
    eprintln!(
        "small patch: RMS {:.3} mm, {:?}",
        rr.registration.rms * 1e3,
        v.reasons
    );
    assert!(rr.registration.rms < 0.3e-3, "{}", rr.registration.rms);
    assert!(!v.valid);
    assert!(
        v.reasons
            .iter()
            .any(|r| r.contains("poorly constrained") || r.contains("predicted TRE")),
        "{:?}",
        v.reasons
    );
    // The same patch judged as a full registration would be: valid on its RMS alone.
    let plain = registration::verdict::judge(&rr.registration, None, &Criteria::default());
    eprintln!(
        "small patch, the full registration's verdict: {}",
        plain.valid
    );
}
