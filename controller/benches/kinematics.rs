//! Kinematics speed: all eight IK solutions (target ≤ 2 µs), FK + Jacobian (≤ 1 µs), the
//! loop's nearest-solution IK, and one loop step of sampling plus IK.
//! `cargo bench -p controller --bench kinematics`
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use controller::kinematics::{IkOptions, Puma560};
use controller::path::{Cursor, ReachOptions, plan_trajectory};
use controller::plan::Plan;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Isometry3;

fn kinematics(c: &mut Criterion) {
    let arm = Puma560::corke().with_tool(Isometry3::translation(0.0, 0.0, 0.15));
    let q = [0.4, 0.6, -2.2, 0.7, 0.8, -0.3];
    let t = arm.fk(&q);
    c.bench_function("ik_all_8_solutions", |b| {
        b.iter(|| black_box(arm.ik_all(black_box(&t))))
    });
    c.bench_function("fk_plus_jacobian", |b| {
        b.iter(|| black_box(arm.fk_jacobian(black_box(&q))))
    });
    c.bench_function("fk", |b| b.iter(|| black_box(arm.fk(black_box(&q)))));
    let opts = IkOptions::default();
    let t2 = t * Isometry3::translation(0.0, 0.0, 1e-5);
    c.bench_function("ik_nearest", |b| {
        b.iter(|| black_box(arm.ik_nearest(black_box(&t2), black_box(&q), &opts)))
    });
    // As a planned path asks: its one configuration.
    let pinned = IkOptions {
        config: arm.ik_nearest(&t2, &q, &opts).ok().and_then(|r| r.config),
        ..opts
    };
    c.bench_function("ik_nearest_one_configuration", |b| {
        b.iter(|| black_box(arm.ik_nearest(black_box(&t2), black_box(&q), &pinned)))
    });

    let plan = Plan::from_toml(common::TIBIA_PLAN, "tibia.toml").unwrap();
    let traj = plan_trajectory(
        &plan,
        &common::tibia(),
        &plan.default_robot_from_ct,
        &Puma560::corke(),
        &ReachOptions::default(),
    )
    .unwrap()
    .trajectory;
    let arm = Puma560::corke().with_tool(plan.tool.flange_from_tool);
    let opts = IkOptions {
        config: Some(traj.config()),
        ..IkOptions::default()
    };
    let mut cursor = Cursor::default();
    let mut s = 0.0;
    let mut q = traj.start_joints();
    let end = traj.duration_s();
    c.bench_function("loop_step_sample_plus_ik", |b| {
        b.iter(|| {
            s += 0.001;
            if s > end {
                s = 0.0;
                cursor = Cursor::default();
                q = traj.start_joints();
            }
            let sample = traj.sample(&mut cursor, s);
            if let Ok(r) = arm.ik_nearest(&sample.robot_from_tool, &q, &opts) {
                q = r.q_rad;
            }
            black_box(q)
        })
    });
}

criterion_group!(benches, kinematics);
criterion_main!(benches);
