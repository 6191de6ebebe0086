//! The simulator's hot path: one control step of material removal (burr sweep through the
//! voxel grid, the planes' height maps, the removal rate behind the cutting force) on a
//! bone-sized block (80 × 70 × 60 mm, 0.5 mm voxels) with five planned planes, as
//! `World::move_tool` does it every 1 ms.
//!
//! `cargo bench -p sim --bench cutting` (criterion). The set-up prints the memory the grid
//! and the height maps hold.
#![allow(clippy::unwrap_used)] // a test or bench: a failed unwrap is a failed run

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use sim::cutting::{BoneParams, Bounds, CutPlane, ForceParams, VoxelBone, World};

const R: f64 = 3e-3;
const HALF: [f64; 3] = [40e-3, 35e-3, 30e-3];

fn robot_from_ct() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.6, 0.05, 0.15),
        UnitQuaternion::from_euler_angles(0.2, -0.1, 0.7),
    )
}

fn square(half: f64) -> Vec<Point2<f64>> {
    vec![
        Point2::new(-half, -half),
        Point2::new(half, -half),
        Point2::new(half, half),
        Point2::new(-half, half),
    ]
}

/// The block and five planes: the top one 6 mm under the top face (the one the raster cuts),
/// four on the sides (tested and rejected every step, as a femur's other planes are).
fn world() -> World {
    let half = Vector3::from(HALF);
    let sdf = move |p: &Point3<f64>| {
        let q = p.coords.abs() - half;
        q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
    };
    let bounds = Bounds {
        min_ct: Point3::from(-half),
        max_ct: Point3::from(half),
    };
    let top = HALF[2] - 6e-3;
    let mut planes = vec![
        CutPlane::new(
            "top",
            Point3::new(0.0, 0.0, top),
            Vector3::z(),
            Vector3::x(),
            square(38e-3),
        )
        .unwrap(),
    ];
    for (n, normal) in [Vector3::x(), -Vector3::x(), Vector3::y(), -Vector3::y()]
        .into_iter()
        .enumerate()
    {
        let p = Point3::from(normal.component_mul(&half) * 0.9);
        let u = if normal.x != 0.0 {
            Vector3::y()
        } else {
            Vector3::x()
        };
        planes.push(CutPlane::new(format!("side{n}"), p, normal, u, square(25e-3)).unwrap());
    }
    let bone = VoxelBone::from_sdf(
        "block",
        sdf,
        &bounds,
        planes,
        robot_from_ct(),
        &BoneParams::default(),
    )
    .unwrap();
    eprintln!(
        "bone: grid {:?} voxels, {:.1} MiB; five height maps {:.1} MiB",
        bone.grid().dims(),
        bone.grid().memory_bytes() as f64 / 1048576.0,
        bone.maps().iter().map(|m| m.memory_bytes()).sum::<usize>() as f64 / 1048576.0
    );
    let mut w = World::new(R, ForceParams::default());
    w.add_bone(bone);
    w
}

/// Raster passes (1 mm stepover) over the top plane with the ball on it, robot frame, one
/// pose per 1 ms step at `speed` m/s.
fn raster(speed: f64, height_above_plane: f64) -> Vec<Isometry3<f64>> {
    let z = HALF[2] - 6e-3 + height_above_plane;
    let step = speed * 1e-3;
    let mut out = Vec::new();
    let mut v = -HALF[1] + 1e-3;
    let mut dir = 1.0;
    while v < HALF[1] {
        let n = (2.0 * HALF[0] / step) as usize;
        for k in 0..=n {
            let u = dir * (-HALF[0] + k as f64 * step);
            let p = robot_from_ct() * Point3::new(u, v, z);
            out.push(Isometry3::from_parts(
                Translation3::from(p.coords),
                UnitQuaternion::identity(),
            ));
        }
        v += 1e-3;
        dir = -dir;
    }
    out
}

/// Times `iters` steps along `path`, starting over on a fresh copy of the bone whenever the
/// path runs out (the copy is not timed).
fn time_steps(pristine: &World, path: &[Isometry3<f64>], iters: u64) -> Duration {
    let mut total = Duration::ZERO;
    let mut left = iters;
    while left > 0 {
        let mut w = pristine.clone();
        w.move_tool(0, &path[0]);
        let n = (left as usize).min(path.len() - 1);
        let start = Instant::now();
        for (k, pose) in path[1..=n].iter().enumerate() {
            w.move_tool((k as u64 + 1) * 1_000_000, black_box(pose));
        }
        total += start.elapsed();
        black_box(w.removal_rate_m3_s());
        left -= n as u64;
    }
    total
}

fn bench(c: &mut Criterion) {
    let pristine = world();
    let mut g = c.benchmark_group("cut_step");
    // Finishing: the ball on the plane at 20 mm/s, cutting the 6 mm layer's front and stamping
    // the plane's height map every step.
    let finishing = raster(0.02, R);
    g.bench_function("feed_20mm_s_on_plane", |b| {
        b.iter_custom(|n| time_steps(&pristine, &finishing, n))
    });
    // Roughing: 3 mm above the plane at 50 mm/s (outside the height map's band).
    let roughing = raster(0.05, R + 3e-3);
    g.bench_function("feed_50mm_s_roughing", |b| {
        b.iter_custom(|n| time_steps(&pristine, &roughing, n))
    });
    // A rapid through bone at 500 mm/s: 0.5 mm per step, exact capsule sweeps.
    let rapid = raster(0.5, R);
    g.bench_function("rapid_500mm_s_through_bone", |b| {
        b.iter_custom(|n| time_steps(&pristine, &rapid, n))
    });
    // In air above the block, inside its bounding box.
    let air = raster(0.05, R + 20e-3);
    g.bench_function("air_50mm_s", |b| {
        b.iter_custom(|n| time_steps(&pristine, &air, n))
    });
    // A flat end mill (6 mm, 10 mm long) with its face on the plane, 20 mm/s.
    let mut mill_world = World::with_cutter(
        sim::cutting::Cutter::FlatEndMill {
            radius_m: R,
            length_m: 10e-3,
        },
        ForceParams::default(),
    );
    mill_world.add_bone(pristine.bones()[0].clone());
    let down = robot_from_ct().rotation
        * UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
    let mill_path: Vec<Isometry3<f64>> = raster(0.02, 0.0)
        .into_iter()
        .map(|p| Isometry3::from_parts(p.translation, down))
        .collect();
    g.bench_function("end_mill_20mm_s_on_plane", |b| {
        b.iter_custom(|n| time_steps(&mill_world, &mill_path, n))
    });
    g.finish();

    // The whole resection of the block's top plane: two roughing layers at 50 mm/s, then the
    // finishing layer on the plane at 20 mm/s: about 500 s of simulated cutting.
    let mut whole: Vec<Isometry3<f64>> = raster(0.05, R + 4e-3);
    whole.extend(raster(0.05, R + 2e-3));
    whole.extend(raster(0.02, R));
    let simulated_s = whole.len() as f64 * 1e-3;
    let mut g = c.benchmark_group("resection");
    g.sample_size(10);
    g.bench_function(format!("block_plane_{simulated_s:.0}s_simulated"), |b| {
        b.iter_custom(|n| {
            let mut total = Duration::ZERO;
            for _ in 0..n {
                total += time_steps(&pristine, &whole, whole.len() as u64 - 1);
            }
            total
        })
    });
    g.finish();
    let wall = time_steps(&pristine, &whole, whole.len() as u64 - 1).as_secs_f64();
    eprintln!(
        "resection: {simulated_s:.0} s simulated in {wall:.2} s: {:.0}x real time",
        simulated_s / wall
    );

    // The arm backend's own share of a step: servo model, the controller's Puma 560 forward
    // kinematics and the world move (tool in air), per simulated 1 ms read.
    let mut g = c.benchmark_group("arm_step");
    let world_arm = pristine.clone().into_shared();
    let mut arm = sim::arm::SimArm::new(
        sim::arm::SimArmParams::default(),
        [0.0, -0.6, 0.9, 0.0, 0.7, 0.0],
        controller::kinematics::Puma560::default(),
        world_arm,
    );
    let mut now = 0u64;
    g.bench_function("puma560_read_1ms", |b| {
        b.iter(|| {
            now += 1_000_000;
            controller::hw::RobotBackend::read(&mut arm, now).map(|f| f.q_rad[0])
        })
    });
    g.finish();

    let mut g = c.benchmark_group("build");
    g.sample_size(10);
    let half = Vector3::from(HALF);
    let sdf = move |p: &Point3<f64>| {
        let q = p.coords.abs() - half;
        q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
    };
    let bounds = Bounds {
        min_ct: Point3::from(-half),
        max_ct: Point3::from(half),
    };
    g.bench_function("voxel_grid_80x70x60mm", |b| {
        b.iter(|| sim::cutting::VoxelGrid::from_sdf(sdf, &bounds, 0.5e-3).map(|g| g.dims()))
    });
    g.bench_function("clone_bone", |b| b.iter(|| pristine.bones()[0].clone()));
    // The synthetic femur at 0.5 mm (its SDF is a smooth union of some 40 primitives).
    let femur = sim::bone::Anatomy::adult(sim::bone::Bone::Femur);
    let (min_ct, max_ct) = sim::bone::BoneShape::bounds_m(&femur);
    let femur_bounds = Bounds { min_ct, max_ct };
    let femur_sdf = |p: &Point3<f64>| sim::bone::BoneShape::sdf_m(&femur, p);
    if let Ok(grid) = sim::cutting::VoxelGrid::from_sdf(femur_sdf, &femur_bounds, 0.5e-3) {
        eprintln!(
            "femur: grid {:?} voxels, {:.1} MiB",
            grid.dims(),
            grid.memory_bytes() as f64 / 1048576.0
        );
    }
    g.bench_function("voxel_grid_femur", |b| {
        b.iter(|| {
            sim::cutting::VoxelGrid::from_sdf(femur_sdf, &femur_bounds, 0.5e-3).map(|g| g.dims())
        })
    });
    g.finish();
}

criterion_group!(benches, bench, tka);
criterion_main!(benches);

/// Raster paths for every plane of `plan` (robot frame, one pose per 1 ms at the plan's feed):
/// roughing layers `layer_thickness` apart from 10 mm above the plane at the rough stepover,
/// then the finishing layer on the plane at the finish stepover, over the boundary's box.
/// A stand-in for the controller's passes (which also skip air and respect access).
fn plan_paths(plan: &controller::plan::Plan) -> Vec<Isometry3<f64>> {
    let c = &plan.cutting;
    let step = c.feed_m_s * 1e-3;
    let mut out = Vec::new();
    for p in &plan.planes {
        let (mut lo, mut hi) = (
            Point2::new(f64::INFINITY, f64::INFINITY),
            Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for q in &p.polygon {
            lo = lo.inf(q);
            hi = hi.sup(q);
        }
        let layers = (10e-3 / c.layer_thickness_m).ceil() as usize;
        for layer in (0..=layers).rev() {
            let h = R + layer as f64 * c.layer_thickness_m;
            let stepover = if layer == 0 {
                c.finish_stepover_m
            } else {
                c.rough_stepover_m
            };
            let mut v = lo.y;
            let mut dir = 1.0;
            while v <= hi.y {
                let n = ((hi.x - lo.x) / step) as usize;
                for k in 0..=n {
                    let u = if dir > 0.0 {
                        lo.x + k as f64 * step
                    } else {
                        hi.x - k as f64 * step
                    };
                    let pt = plan.default_robot_from_ct * p.from_plane(&Point2::new(u, v), h);
                    out.push(Isometry3::from_parts(
                        Translation3::from(pt.coords),
                        UnitQuaternion::identity(),
                    ));
                }
                v += stepover;
                dir = -dir;
            }
        }
    }
    out
}

fn tka(c: &mut Criterion) {
    use sim::bone::{Anatomy as Shape, Bone};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/plans");
    let mut runs = Vec::new();
    for (file, kind) in [("femur.toml", Bone::Femur), ("tibia.toml", Bone::Tibia)] {
        let plan = controller::plan::Plan::load(root.join(file)).unwrap();
        let bone = VoxelBone::for_plan(
            &Shape::adult(kind),
            &plan,
            plan.default_robot_from_ct,
            &BoneParams::default(),
        )
        .unwrap();
        let mut w = World::with_cutter(
            sim::cutting::Cutter::from(&plan.tool),
            ForceParams::default(),
        );
        eprintln!(
            "{file}: {} planes, {:.1} MiB",
            plan.planes.len(),
            bone.memory_bytes() as f64 / 1048576.0
        );
        w.add_bone(bone);
        runs.push((w, plan_paths(&plan)));
    }
    let steps: usize = runs.iter().map(|(_, p)| p.len()).sum();
    let simulated_s = steps as f64 * 1e-3;
    let run_all = || {
        runs.iter()
            .map(|(w, p)| time_steps(w, p, p.len() as u64 - 1))
            .sum::<Duration>()
    };
    let wall = run_all().as_secs_f64();
    eprintln!(
        "tka: six planes, {simulated_s:.0} s simulated at 1 kHz in {wall:.2} s: {:.0}x real time, {:.2} us per step",
        simulated_s / wall,
        wall / steps as f64 * 1e6
    );
    let mut g = c.benchmark_group("tka");
    g.sample_size(10);
    g.bench_function(
        format!("femur_5_tibia_1_planes_{simulated_s:.0}s_simulated"),
        |b| b.iter_custom(|n| (0..n).map(|_| run_all()).sum()),
    );
    g.finish();
}
