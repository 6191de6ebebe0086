//! Cost of the bone SDFs per evaluation (the cutting simulator voxelises them at start-up),
//! of the slice model, the surface mesh and a 0.5 mm voxel grid (dense, and exact only within
//! 1 mm of the surface). `cargo bench -p sim --bench bone_sdf`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Point3;
use sim::bone::mesh::{ScalarGrid, bone_surface};
use sim::bone::slices::{SliceParams, slice_model};
use sim::bone::{Anatomy, Bone, BoneShape};

/// The nodes of a 1.5 mm grid over the bone's bounds, in voxelisation order: the same mix of
/// near and far points as the cutting simulator's 0.5 mm voxelisation, 27 times fewer.
fn grid_points(bone: &Anatomy) -> Vec<Point3<f64>> {
    let (lo, hi) = bone.bounds_m();
    let h = 1.5e-3;
    let n = |a: f64, b: f64| ((b - a) / h) as usize + 1;
    let mut points = Vec::new();
    for k in 0..n(lo.z, hi.z) {
        for j in 0..n(lo.y, hi.y) {
            for i in 0..n(lo.x, hi.x) {
                points.push(lo + nalgebra::Vector3::new(i as f64, j as f64, k as f64) * h);
            }
        }
    }
    points
}

fn bench(c: &mut Criterion) {
    for kind in [Bone::Femur, Bone::Tibia] {
        let bone = Anatomy::adult(kind);
        let points = grid_points(&bone);
        let mut g = c.benchmark_group(format!("{}_sdf", kind.name()));
        g.throughput(Throughput::Elements(points.len() as u64));
        g.bench_function("grid_1_5mm", |b| {
            b.iter(|| points.iter().map(|p| bone.sdf_m(black_box(p))).sum::<f64>())
        });
        g.finish();
        let mut g = c.benchmark_group(format!("{}_model", kind.name()));
        g.sample_size(10);
        g.bench_function("slice_model", |b| {
            b.iter(|| slice_model(&bone, &SliceParams::default()))
        });
        g.bench_function("surface_1mm", |b| b.iter(|| bone_surface(&bone, 1e-3)));
        let (lo, hi) = bone.bounds_m();
        let f = |p: &Point3<f64>| bone.sdf_m(p);
        g.bench_function("voxels_0_5mm_dense", |b| {
            b.iter(|| ScalarGrid::sample(f, &lo, &hi, 0.5e-3))
        });
        g.bench_function("voxels_0_5mm_banded_1mm", |b| {
            b.iter(|| ScalarGrid::sample_banded(f, &lo, &hi, 0.5e-3, 1e-3))
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
