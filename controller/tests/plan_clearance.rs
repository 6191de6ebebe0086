//! The bundled plans' moves outside the material keep the burr out of the bones' volumes:
//! every rapid, approach and retract of data/plans/femur.toml and tibia.toml, sampled every
//! millisecond at their default placement, clears the gate's volume of both bones (their
//! planned prisms excepted) by a margin, so the gate's bone check never stops a planned job.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod rig;

use controller::app::{BonePlan, PlannedBone, plan_bone};
use controller::kinematics::Puma560;

/// The smallest clearance of the planned non-cutting moves of `p` from the volumes, m.
fn clearance(p: &PlannedBone, volumes: &[&PlannedBone], radius_m: f64) -> (f64, String) {
    let mut worst = (f64::INFINITY, String::new());
    for s in p.trajectory.samples(0.001) {
        if s.kind.in_material() {
            continue;
        }
        let at = s.robot_from_tool.translation.vector;
        for v in volumes {
            let m = v.volume.margin(&at, radius_m, 0.0);
            if m < worst.0 {
                worst = (
                    m,
                    format!(
                        "{} {} plane {} layer {} pass {} against the {}",
                        p.bone.name(),
                        s.kind.name(),
                        s.plane,
                        s.layer,
                        s.pass,
                        v.bone.name()
                    ),
                );
            }
        }
    }
    worst
}

#[test]
fn the_planned_moves_outside_the_material_clear_both_bones() {
    let plans: Vec<BonePlan> = ["femur.toml", "tibia.toml"]
        .iter()
        .map(|f| {
            BonePlan::load(
                &rig::data(&format!("plans/{f}")),
                registration::io::read_model_points,
            )
            .unwrap()
        })
        .collect();
    let planned: Vec<PlannedBone> = plans
        .iter()
        .map(|b| plan_bone(b, &Puma560::corke(), &b.plan.default_robot_from_ct, 1).unwrap())
        .collect();
    let all: Vec<&PlannedBone> = planned.iter().collect();
    let r = plans[0].plan.tool.radius_m;
    for p in &planned {
        let (m, at) = clearance(p, &all, r);
        eprintln!("{}: {:.3} mm ({at})", p.bone.name(), m * 1e3);
        assert!(m >= 0.5e-3, "{:.3} mm at {at}", m * 1e3);
    }
}
