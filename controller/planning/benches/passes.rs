//! Planning speed on the bundled example plans and bones (data/plans, data/bones): the passes
//! of all six planes of a TKA (five femoral, one tibial; target ≤ 50 ms), and the whole plan
//! → checked, timed trajectory for both bones.
//! `cargo bench -p planning --bench passes`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use kinematics::Puma560;
use planning::path::{ReachOptions, passes::plane_passes, plan_trajectory};
use planning::plan::Plan;

fn load(name: &str) -> (Plan, Vec<nalgebra::Point3<f64>>) {
    let path = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/plans"))
        .join(format!("{name}.toml"));
    let plan = Plan::load(path).unwrap();
    let bone = registration::io::read_model(&plan.model).unwrap().points;
    (plan, bone)
}

fn passes(c: &mut Criterion) {
    let (femur, fb) = load("femur");
    let (tibia, tb) = load("tibia");
    eprintln!("bone points: femur {}, tibia {}", fb.len(), tb.len());
    let mut g = c.benchmark_group("tka");
    g.sample_size(20);
    g.bench_function("passes_all_six_planes", |b| {
        b.iter(|| {
            let mut n = 0;
            for (plan, bone) in [(&femur, &fb), (&tibia, &tb)] {
                for (i, p) in plan.planes.iter().enumerate() {
                    n += plane_passes(i, p, &plan.tool, &plan.cutting, bone)
                        .unwrap()
                        .moves
                        .len();
                }
            }
            black_box(n)
        })
    });
    let arm = Puma560::corke();
    let opts = ReachOptions::default();
    g.bench_function("plan_trajectory_both_bones", |b| {
        b.iter(|| {
            let f =
                plan_trajectory(&femur, &fb, &femur.default_robot_from_ct, &arm, &opts).unwrap();
            let t =
                plan_trajectory(&tibia, &tb, &tibia.default_robot_from_ct, &arm, &opts).unwrap();
            black_box((f.trajectory.duration_s(), t.trajectory.duration_s()))
        })
    });
    g.finish();
}

criterion_group!(benches, passes);
criterion_main!(benches);
