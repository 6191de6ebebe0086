//! The bundled example plans (data/plans) on the bundled bones (data/bones): they load, and
//! they plan — reachable, in one configuration — at the default placement and at placements
//! off it by 10 mm along and 3° about each robot axis, as a registration of the real knee may
//! land.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;

use kinematics::Puma560;
use nalgebra::{Isometry3, Vector3};
use planning::path::{ReachOptions, plan_trajectory};
use planning::plan::Plan;

fn repo(p: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join(p)
}

fn check(name: &str) {
    let plan = Plan::load(repo(&format!("data/plans/{name}.toml"))).unwrap();
    let bone = registration::io::read_model(&plan.model).unwrap().points;
    let arm = Puma560::corke();
    let opts = ReachOptions::default();
    let base = plan.default_robot_from_ct;
    let mut offsets = vec![Isometry3::identity()];
    for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
        for sign in [-1.0, 1.0] {
            offsets.push(Isometry3::new(axis * 0.01 * sign, Vector3::zeros()));
            offsets.push(Isometry3::new(
                Vector3::zeros(),
                axis * 3f64.to_radians() * sign,
            ));
        }
    }
    let mut failed = 0;
    for off in offsets {
        // Perturb in the robot frame about the bone's origin.
        let t = base.translation * off * base.translation.inverse() * base;
        let r = plan_trajectory(&plan, &bone, &t, &arm, &opts);
        if let Err(e) = &r {
            eprintln!(
                "{name} at t {:?} r {:?}: {e}",
                off.translation.vector.as_slice(),
                off.rotation.scaled_axis().as_slice()
            );
        }
        failed += r.is_err() as usize;
    }
    assert_eq!(failed, 0);
}

#[test]
fn femur_plan_is_reachable_around_its_default_placement() {
    check("femur");
}

#[test]
fn tibia_plan_is_reachable_around_its_default_placement() {
    check("tibia");
}
