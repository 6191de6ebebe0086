//! Speed targets of issue 3 on this machine: a 12,000-point model and 200 data points.
//! kd-tree build ≤ 3 ms; one ICP iteration ≤ 100 µs; the whole protocol (preregistration, ICP,
//! restarts, outlier pass, second registration) ≤ 10 ms median. Also the alternatives the
//! kd-tree was picked against, and triangle matching.
//!
//! `cargo bench -p tka-lab --bench registration`

// Benchmarks may unwrap: a failure is a broken benchmark, not input from outside.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use kiddo::{ImmutableKdTree, MutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use registration::icp::{IcpOptions, Metric, step};
use registration::io::Model;
use registration::protocol::{Init, Options, register};
use registration::surface::{Matching, Surface};
use std::hint::black_box;
use tka_lab::digitizer::{DigitizerOptions, Regions, digitize_mesh, sigma_from_95};
use tka_lab::synthetic;

/// Model points of the benchmark.
const MODEL_POINTS: usize = 12_000;

struct Setup {
    lattice: Model,
    mesh: Model,
    data: Vec<Point3<f64>>,
    model_landmarks: Vec<Point3<f64>>,
    data_landmarks: Vec<Point3<f64>>,
    truth: Isometry3<f64>,
}

fn setup() -> Setup {
    let b = synthetic::femur();
    // The first 12,000 vertices: the contours from the distal apex up (drops the top of the
    // shaft). The mesh keeps the triangles among them.
    let keep = MODEL_POINTS.min(b.model.points.len());
    let lattice = Model {
        points: b.model.points[..keep].to_vec(),
        normals: None,
        triangles: None,
        regions: b.model.regions.as_ref().map(|r| r[..keep].to_vec()),
    };
    let mesh = Model {
        points: lattice.points.clone(),
        normals: b.model.normals.as_ref().map(|n| n[..keep].to_vec()),
        triangles: b.model.triangles.as_ref().map(|t| {
            t.iter()
                .filter(|t| t.iter().all(|&i| (i as usize) < keep))
                .copied()
                .collect()
        }),
        regions: None,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(42);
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
    let robot_from_ct = Isometry3::new(Vector3::new(0.6, -0.1, 0.3), Vector3::new(0.1, 0.2, -0.3));
    let pick = Normal::new(0.0, 0.0015).unwrap();
    let data_landmarks = b
        .landmarks
        .iter()
        .map(|p| {
            robot_from_ct
                * (p + Vector3::new(
                    pick.sample(&mut rng),
                    pick.sample(&mut rng),
                    pick.sample(&mut rng),
                ))
        })
        .collect();
    Setup {
        lattice,
        mesh,
        data: d.points.iter().map(|p| robot_from_ct * p).collect(),
        model_landmarks: b.landmarks.clone(),
        data_landmarks,
        truth: robot_from_ct.inverse(),
    }
}

fn kdtree(c: &mut Criterion) {
    let s = setup();
    let pts: Vec<[f64; 3]> = s.lattice.points.iter().map(|p| [p.x, p.y, p.z]).collect();
    let pts32: Vec<[f32; 3]> = pts.iter().map(|p| p.map(|v| v as f32)).collect();
    let mut g = c.benchmark_group("kdtree");
    g.bench_function("build ImmutableKdTree f64 (12k)", |b| {
        b.iter(|| ImmutableKdTree::<f64, 3>::new_from_slice(black_box(&pts)).unwrap())
    });
    g.bench_function("build ImmutableKdTree f32 (12k)", |b| {
        b.iter(|| ImmutableKdTree::<f32, 3>::new_from_slice(black_box(&pts32)).unwrap())
    });
    g.bench_function("build MutableKdTree f64 (12k)", |b| {
        b.iter(|| MutableKdTree::<f64, 3>::new_from_slice(black_box(&pts)).unwrap())
    });
    // 200 queries at the data points, registered (near the surface).
    let queries: Vec<[f64; 3]> = s
        .data
        .iter()
        .map(|p| s.truth * p)
        .map(|p| [p.x, p.y, p.z])
        .collect();
    let imm = ImmutableKdTree::<f64, 3>::new_from_slice(&pts).unwrap();
    let mutable = MutableKdTree::<f64, 3>::new_from_slice(&pts).unwrap();
    g.bench_function("200 nearest ImmutableKdTree f64", |b| {
        b.iter(|| {
            queries
                .iter()
                .map(|q| {
                    imm.query(q)
                        .nearest_one::<SquaredEuclidean<f64>>()
                        .execute()
                        .item
                })
                .sum::<u32>()
        })
    });
    g.bench_function("200 nearest MutableKdTree f64", |b| {
        b.iter(|| {
            queries
                .iter()
                .map(|q| {
                    mutable
                        .query(q)
                        .nearest_one::<SquaredEuclidean<f64>>()
                        .execute()
                        .item
                })
                .sum::<u32>()
        })
    });
    g.bench_function("200 nearest brute force", |b| {
        b.iter(|| {
            queries
                .iter()
                .map(|q| {
                    pts.iter()
                        .enumerate()
                        .map(|(i, p)| {
                            (
                                (p[0] - q[0]).powi(2)
                                    + (p[1] - q[1]).powi(2)
                                    + (p[2] - q[2]).powi(2),
                                i,
                            )
                        })
                        .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
                        .1
                })
                .sum::<usize>()
        })
    });
    g.finish();
}

fn iteration(c: &mut Criterion) {
    let s = setup();
    let lattice = Surface::new(&s.lattice).unwrap();
    let mesh = Surface::new(&s.mesh).unwrap();
    // Near convergence: the truth moved by 0.5°/0.5 mm.
    let t = Isometry3::new(
        Vector3::new(0.0005, 0.0, 0.0),
        Vector3::new(0.0, 0.5f64.to_radians(), 0.0),
    ) * s.truth;
    let mut g = c.benchmark_group("icp iteration (200 points)");
    for (name, surface, metric, matching) in [
        (
            "point-to-plane, vertices",
            &lattice,
            Metric::PointToPlane,
            Matching::Vertices,
        ),
        (
            "point-to-point, vertices",
            &lattice,
            Metric::PointToPoint,
            Matching::Vertices,
        ),
        (
            "point-to-plane, triangles",
            &mesh,
            Metric::PointToPlane,
            Matching::Triangles,
        ),
    ] {
        let opts = IcpOptions {
            metric,
            matching,
            ..IcpOptions::default()
        };
        g.bench_function(name, |b| {
            b.iter(|| step(surface, black_box(&s.data), black_box(&t), &opts))
        });
    }
    g.finish();
}

fn protocol(c: &mut Criterion) {
    let s = setup();
    let lattice = Surface::new(&s.lattice).unwrap();
    let init = Init::Landmarks {
        model: s.model_landmarks.clone(),
        data: s.data_landmarks.clone(),
    };
    let mut g = c.benchmark_group("protocol (12k model, 200 points, 4 landmarks)");
    g.sample_size(30);
    g.bench_function("full protocol, point-to-plane, vertices", |b| {
        b.iter(|| register(&lattice, black_box(&s.data), &init, &Options::default()).unwrap())
    });
    let p2p = Options {
        icp: IcpOptions {
            metric: Metric::PointToPoint,
            ..IcpOptions::default()
        },
        ..Options::default()
    };
    g.bench_function("full protocol, point-to-point, vertices", |b| {
        b.iter(|| register(&lattice, black_box(&s.data), &init, &p2p).unwrap())
    });
    g.bench_function("surface build (kd-tree + estimated normals)", |b| {
        b.iter(|| Surface::new(black_box(&s.lattice)).unwrap())
    });
    g.finish();
}

criterion_group!(benches, kdtree, iteration, protocol);
criterion_main!(benches);
