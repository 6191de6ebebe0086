//! What the 1 kHz loop calls allocates nothing: trajectory sampling with a cursor, the
//! nearest-solution IK (analytic and damped), FK, the Jacobian, all eight IK solutions and the
//! singularity measures — counted on this thread by the counting global allocator
//! (`alloc_count`) over many cycles.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use controller::kinematics::{IkOptions, Puma560};
use controller::path::{Cursor, JointMove, ReachOptions, plan_trajectory};
use controller::plan::Plan;
use controller::rt::alloc::{CountingAllocator, count_this_thread, thread_counts};
use safety::types::ToolKinematics;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn the_loop_path_allocates_nothing() {
    let plan = Plan::from_toml(common::TIBIA_PLAN, "tibia.toml").unwrap();
    let planned = plan_trajectory(
        &plan,
        &common::tibia(),
        &plan.default_robot_from_ct,
        &Puma560::corke(),
        &ReachOptions::default(),
    )
    .unwrap();
    let traj = &planned.trajectory;
    let arm = Puma560::corke().with_tool(plan.tool.flange_from_tool);
    let opts = IkOptions {
        config: Some(traj.config()),
        ..IkOptions::default()
    };
    let approach = JointMove::new(
        &[0.0, 0.8, -2.6, 0.0, 0.7, 0.0],
        &traj.start_joints(),
        arm.limits(),
        0.5,
    );
    let mut q = traj.start_joints();
    let mut cursor = Cursor::default();
    let (dt, mut s) = (0.001, 0.0);
    let mut checksum = 0.0;

    let before = thread_counts();
    count_this_thread(true);
    for cycle in 0..200_000u32 {
        // The gate's scale varies: monotone, variable steps.
        let scale = if cycle % 1000 < 300 { 0.5 } else { 1.0 };
        s += dt * scale;
        let sample = traj.sample(&mut cursor, s);
        let r = arm.ik_nearest(&sample.robot_from_tool, &q, &opts).unwrap();
        q = r.q_rad;
        let (t, j) = arm.fk_jacobian(&q);
        checksum += t.translation.x
            + j[(0, 0)]
            + arm.manipulability(&q)
            + arm.robot_from_tool(&q).translation.y;
        checksum += arm.ik_all(&sample.robot_from_tool).count() as f64;
        checksum += approach.sample(cycle as f64 * dt).0[0];
        if sample.finished {
            break;
        }
    }
    // The fixed-rate iterator.
    checksum += traj
        .samples(0.001)
        .take(50_000)
        .map(|x| x.robot_from_tool.translation.z)
        .sum::<f64>();
    // Damped least squares near the wrist singularity.
    let q0 = [0.4, 0.6, -2.2, 0.7, 0.01, -0.3];
    let target = arm.fk(&[0.4, 0.6, -2.2, 1.7, -0.01, -1.3]);
    let mut qd = q0;
    for _ in 0..1000 {
        qd = arm
            .ik_nearest(&target, &qd, &IkOptions::default())
            .unwrap()
            .q_rad;
    }
    count_this_thread(false);
    let counted = thread_counts().since(&before);
    assert!(checksum.is_finite() && qd[0].is_finite());
    assert_eq!(
        counted.allocating_calls(),
        0,
        "allocations on the loop path: {counted:?}"
    );
}
