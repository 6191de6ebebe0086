//! The plan → passes → trajectory pipeline on synthetic bones: layering, the finishing layer
//! on the plane, the tool inside the boundary, coverage and scallops, reachability failures
//! reported in CT, joint limits along the sampled trajectory, and the sampler.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::sync::OnceLock;

use controller::kinematics::Config;
use controller::kinematics::{IkOptions, Puma560};
use controller::path::{
    Cursor, PathError, Planned, ReachOptions, SegmentKind, passes, plan_trajectory, reach, toolpath,
};
use controller::plan::{Plan, Plane};
use nalgebra::{Isometry3, Point2, Vector3};

fn femur() -> &'static (Plan, Planned) {
    static F: OnceLock<(Plan, Planned)> = OnceLock::new();
    F.get_or_init(|| {
        let plan = Plan::from_toml(common::FEMUR_PLAN, "femur.toml").unwrap();
        let out = plan_trajectory(
            &plan,
            &common::femur(),
            &plan.default_robot_from_ct,
            &Puma560::corke(),
            &ReachOptions::default(),
        )
        .unwrap();
        (plan, out)
    })
}

fn boundary_distance(poly: &[Point2<f64>], p: &Point2<f64>) -> f64 {
    (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let d = b - a;
            let t = ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
            (p - (a + d * t)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn layers_are_equal_within_2_to_3_mm_and_the_last_is_on_the_plane() {
    let (plan, out) = femur();
    let r = plan.tool.radius_m;
    for pp in &out.passes {
        let plane = &plan.planes[pp.plane];
        assert!(!pp.layers_m.is_empty());
        for t in &pp.layers_m {
            assert!(
                (2e-3 - 1e-12..=3e-3 + 1e-12).contains(t),
                "{}: {t}",
                plane.name
            );
            assert!((t - pp.layers_m[0]).abs() < 1e-12);
        }
        let total: f64 = pp.layers_m.iter().sum();
        assert!((total - pp.top_m).abs() < 1e-12);
        assert!(pp.top_m >= pp.bone_height_m + plan.cutting.margin_m - 1e-12);
        // Cut heights: one per layer, the last exactly a ball radius above the plane.
        let last = pp.layers_m.len() - 1;
        for m in pp.moves.iter().filter(|m| m.kind == SegmentKind::Cut) {
            let h = plane.height(&m.from);
            let want = if m.layer == last {
                r
            } else {
                pp.top_m - (m.layer + 1) as f64 * pp.layers_m[0] + r
            };
            assert!(
                (h - want).abs() < 1e-12,
                "{} layer {}: {h} vs {want}",
                plane.name,
                m.layer
            );
            assert!((plane.height(&m.to) - h).abs() < 1e-12);
        }
        // Nothing goes deeper than the finishing height.
        for m in &pp.moves {
            assert!(plane.height(&m.from) >= r - 1e-12 && plane.height(&m.to) >= r - 1e-12);
        }
    }
}

#[test]
fn the_burr_stays_inside_the_boundary_prism() {
    let (plan, out) = femur();
    let r = plan.tool.radius_m;
    for pp in &out.passes {
        let plane = &plan.planes[pp.plane];
        for m in pp
            .moves
            .iter()
            .filter(|m| m.kind.in_material() || m.kind == SegmentKind::Approach)
        {
            for k in 0..=10 {
                let p = m.from + (m.to - m.from) * (k as f64 / 10.0);
                let uv = plane.to_plane(&p);
                assert!(plane.contains(&p), "{} {:?}", plane.name, m.kind);
                assert!(
                    boundary_distance(&plane.polygon, &uv) >= r - 1e-9,
                    "{} {:?} {uv:?}",
                    plane.name,
                    m.kind
                );
            }
        }
    }
}

#[test]
fn finishing_rasters_cover_the_bone_with_small_scallops() {
    let (plan, out) = femur();
    let bone = common::femur();
    let r = plan.tool.radius_m;
    for pp in &out.passes {
        let plane: &Plane = &plan.planes[pp.plane];
        let last = pp.layers_m.len() - 1;
        let lines = &pp.rasters[last];
        let mut vs: Vec<f64> = lines.iter().map(|(a, _)| a.y).collect();
        vs.sort_by(f64::total_cmp);
        vs.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
        let spacing = vs.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
        assert!(
            spacing <= plan.cutting.finish_stepover_m + 1e-12,
            "{}: {spacing}",
            plane.name
        );
        assert!(plan.tool.scallop_m(spacing) < 0.05e-3, "{}", plane.name);
        // Every bone point above the plane, inside the eroded boundary, is passed over.
        let mut checked = 0;
        for p in &bone {
            let uv = plane.to_plane(p);
            if plane.height(p) <= 0.0
                || !plane.contains(p)
                || boundary_distance(&plane.polygon, &uv) < r + spacing
            {
                continue;
            }
            checked += 1;
            let covered = lines.iter().any(|(a, b)| {
                (uv.y - a.y).abs() <= spacing / 2.0 + 1e-9
                    && uv.x >= a.x.min(b.x) - 1e-9
                    && uv.x <= a.x.max(b.x) + 1e-9
            });
            assert!(covered, "{}: bone at {uv:?} not covered", plane.name);
        }
        assert!(checked > 10, "{}: {checked}", plane.name);
    }
}

#[test]
fn joint_limits_hold_along_the_sampled_trajectory() {
    let (plan, out) = femur();
    let traj = &out.trajectory;
    let arm = Puma560::corke().with_tool(plan.tool.flange_from_tool);
    let l = *arm.limits();
    let opts = IkOptions {
        config: Some(traj.config()),
        ..IkOptions::default()
    };
    let dt = 0.005;
    let mut cursor = Cursor::default();
    let mut q = traj.start_joints();
    let first = traj.sample(&mut cursor, 0.0);
    assert!(
        (arm.fk(&q).translation.vector - first.robot_from_tool.translation.vector).norm() < 1e-9
    );
    let mut prev_qd = [0.0; 6];
    let (mut max_v, mut max_a) = ([0.0f64; 6], [0.0f64; 6]);
    let n = (traj.duration_s() / dt).ceil() as usize;
    for i in 1..=n {
        let s = traj.sample(&mut cursor, i as f64 * dt);
        let r = arm.ik_nearest(&s.robot_from_tool, &q, &opts).unwrap();
        assert!(l.contains(&r.q_rad, 0.0));
        // The planned path keeps out of the damping zone: exact solutions all along.
        assert_eq!(
            r.method,
            controller::kinematics::IkMethod::Analytic,
            "at s = {}",
            s.s
        );
        for j in 0..6 {
            let qd = (r.q_rad[j] - q[j]) / dt;
            max_v[j] = max_v[j].max(qd.abs() / l.max_velocity_rad_s[j]);
            max_a[j] = max_a[j].max(((qd - prev_qd[j]) / dt).abs() / l.max_acceleration_rad_s2[j]);
            prev_qd[j] = qd;
        }
        q = r.q_rad;
    }
    eprintln!("peak share of the velocity limits {max_v:.3?}, acceleration {max_a:.3?}");
    for j in 0..6 {
        assert!(
            max_v[j] <= 1.0,
            "joint {} velocity at {:.2} of its limit",
            j + 1,
            max_v[j]
        );
        // Differences over 5 ms smear the trapezoids' steps; a 10% allowance.
        assert!(
            max_a[j] <= 1.1,
            "joint {} acceleration at {:.2} of its limit",
            j + 1,
            max_a[j]
        );
    }
    // The tool moves at the feed when cutting.
    let cut = traj
        .segments()
        .iter()
        .find(|s| s.kind == SegmentKind::Cut && s.length_m() > 0.02)
        .unwrap();
    let mid = traj.sample(&mut Cursor::default(), cut.t0_s + cut.duration_s() / 2.0);
    assert!((mid.velocity_m_s.norm() - plan.cutting.feed_m_s).abs() < 1e-9);
    assert_eq!(mid.kind, SegmentKind::Cut);
}

#[test]
fn sampler_cursor_agrees_with_a_fresh_search_and_ends_cleanly() {
    let (_, out) = femur();
    let traj = &out.trajectory;
    let d = traj.duration_s();
    let mut c = Cursor::default();
    let mut s = 0.0;
    let mut k = 0u64;
    while s < d {
        // Variable monotone steps, as the gate's scale changes.
        s += 0.37 * (1.0 + (k % 7) as f64 * 0.3);
        k += 1;
        let a = traj.sample(&mut c, s);
        let b = traj.sample(&mut Cursor::default(), s);
        assert_eq!(a, b);
    }
    let end = traj.sample(&mut c, d + 10.0);
    assert!(end.finished && end.velocity_m_s.norm() == 0.0);
    let last = traj.segments().last().unwrap();
    assert!((end.robot_from_tool.translation.vector - last.to.coords).norm() < 1e-12);
    // Back in time and a NaN do not panic.
    let back = traj.sample(&mut c, 1.0);
    assert_eq!(back, traj.sample(&mut Cursor::default(), 1.0));
    let _ = traj.sample(&mut c, f64::NAN);
    // The fixed-rate iterator: same samples, ends with the final one.
    let dt = 0.25;
    let mut n = 0usize;
    let mut last = None;
    for (k, x) in traj.samples(dt).enumerate() {
        assert_eq!(x, traj.sample(&mut Cursor::default(), k as f64 * dt));
        n += 1;
        last = Some(x);
    }
    assert_eq!(n, (d / dt).ceil() as usize + 1);
    assert!(last.unwrap().finished);
    assert_eq!(traj.samples(f64::NAN).count(), 1);
    // Segments are contiguous in time and space.
    for w in traj.segments().windows(2) {
        assert!((w[0].t0_s + w[0].duration_s() - w[1].t0_s).abs() < 1e-9);
        assert!((w[0].to - w[1].from).norm() < 1e-9);
    }
}

#[test]
fn per_plane_summary_adds_up() {
    let (plan, out) = femur();
    let t = &out.trajectory;
    assert_eq!(t.planes().len(), plan.planes.len());
    let total: f64 = t.planes().iter().map(|p| p.estimated_s).sum();
    assert!((total - t.duration_s()).abs() < 1e-6);
    let len: f64 = t.planes().iter().map(|p| p.path_length_m).sum();
    assert!((len - t.path_length_m()).abs() < 1e-9);
    for p in t.planes() {
        assert!(
            p.min_singularity_closeness >= 1.0
                && p.min_limit_distance_rad >= 5f64.to_radians() - 1e-9,
            "{p:?}"
        );
    }
    // The robot-frame planes are the plan's through the registration, and make the gate's
    // active constraint as they are.
    let rp = &t.planes_robot()[0];
    let cp = &plan.planes[0];
    assert!((rp.point - plan.default_robot_from_ct * cp.point).norm() < 1e-12);
    let c = rp.cut_constraint(7).unwrap();
    assert!(
        (c.u_axis - rp.u.into_inner()).norm() < 1e-12
            && (c.v_axis - rp.v.into_inner()).norm() < 1e-12
    );
    assert_eq!(c.boundary_m.len(), rp.polygon.len());
}

#[test]
fn an_unreachable_placement_is_refused_naming_the_plane() {
    let plan = Plan::from_toml(common::TIBIA_PLAN, "tibia.toml").unwrap();
    let bone = common::tibia();
    let arm = Puma560::corke();
    assert!(
        plan_trajectory(
            &plan,
            &bone,
            &plan.default_robot_from_ct,
            &arm,
            &ReachOptions::default()
        )
        .is_ok()
    );
    let far = Isometry3::from_parts(
        Vector3::new(1.5, 0.0, 0.3).into(),
        plan.default_robot_from_ct.rotation,
    );
    let e = plan_trajectory(&plan, &bone, &far, &arm, &ReachOptions::default()).unwrap_err();
    match &e {
        PathError::NoConfiguration { plane, .. } => assert_eq!(plane, "tibial"),
        other => panic!("{other:?}"),
    }
    assert!(format!("{e}").contains("tibial"));
}

#[test]
fn the_first_failing_waypoint_is_reported_in_ct_millimetres() {
    // Check the femur's toolpath in every configuration: those that cannot follow it fail at
    // a waypoint, reported on a plane, in CT mm, near the bone.
    let plan = Plan::from_toml(common::FEMUR_PLAN, "femur.toml").unwrap();
    let bone = common::femur();
    let arm = Puma560::corke().with_tool(plan.tool.flange_from_tool);
    let opts = ReachOptions::default();
    let passes: Vec<_> = plan
        .planes
        .iter()
        .enumerate()
        .map(|(i, p)| passes::plane_passes(i, p, &plan.tool, &plan.cutting, &bone).unwrap())
        .collect();
    let choice = reach::choose(&plan, &passes, &plan.default_robot_from_ct, &arm, &opts).unwrap();
    let moves = toolpath::assemble(&plan, &passes, &choice.rotations, &bone);
    let mut failures = 0;
    for c in Config::ALL {
        match reach::check_and_time(&plan, &moves, &plan.default_robot_from_ct, &arm, c, &opts) {
            Ok(_) => {}
            Err(PathError::Unreachable {
                plane, point_ct_mm, ..
            }) => {
                failures += 1;
                assert!(plan.plane(&plane).is_some());
                let p = nalgebra::Vector3::from(point_ct_mm);
                assert!(p.norm() < 200.0, "{p:?}");
                // The point is on the toolpath.
                let on_path = moves.iter().any(|m| {
                    let (a, b) = (m.from.coords * 1e3, m.to.coords * 1e3);
                    let t =
                        ((p - a).dot(&(b - a)) / (b - a).norm_squared().max(1e-30)).clamp(0.0, 1.0);
                    (p - (a + (b - a) * t)).norm() < 1e-6
                });
                assert!(on_path, "{p:?}");
            }
            Err(other) => panic!("{other:?}"),
        }
    }
    assert!(failures >= 4, "{failures}");
}

#[test]
fn a_plane_without_bone_is_refused() {
    let text = common::TIBIA_PLAN
        .replace("point_mm = [0.0, 0.0, -9.0]", "point_mm = [0.0, 0.0, 9.0]")
        .replace("-9.0]", "9.0]");
    let plan = Plan::from_toml(&text, "tibia.toml").unwrap();
    let e = plan_trajectory(
        &plan,
        &common::tibia(),
        &plan.default_robot_from_ct,
        &Puma560::corke(),
        &ReachOptions::default(),
    )
    .unwrap_err();
    assert_eq!(
        e,
        PathError::NoBone {
            plane: "tibial".into()
        }
    );
}
