//! Material removal and cut evaluation against analytic cases: a block of bone with a planned
//! plane 5 mm under its top, cut by a 6 mm ball burr along raster passes, the bone placed in
//! the robot frame by a non-trivial true pose.
#![allow(clippy::unwrap_used)] // a test or bench: a failed unwrap is a failed run

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use sim::cutting::{BoneParams, Bounds, CutPlane, Cutter, ForceParams, VoxelBone, World};
use sim::evaluate::{BoneReport, EvalParams, evaluate_bone};

const R: f64 = 3e-3;
const TOP: f64 = 0.13e-3;
const PLANE_Z: f64 = TOP - 5e-3;

fn box_sdf(lo: Vector3<f64>, hi: Vector3<f64>) -> impl Fn(&Point3<f64>) -> f64 + Clone {
    move |p: &Point3<f64>| {
        let c = (lo + hi) / 2.0;
        let half = (hi - lo) / 2.0;
        let q = (p.coords - c).abs() - half;
        q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
    }
}

fn robot_from_ct() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.62, -0.11, 0.18),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
    )
}

/// The block x ∈ ±20 mm, y ∈ ±15 mm, z ∈ [−20 mm, 0.13 mm] with one plane at z = −4.87 mm
/// whose boundary (±25 × ±20 mm) holds the whole block section.
fn block_world(top: f64) -> (World, CutPlane) {
    let lo = Vector3::new(-20e-3, -15e-3, -20e-3);
    let hi = Vector3::new(20e-3, 15e-3, top);
    let plane = CutPlane::new(
        "distal",
        Point3::new(0.0, 0.0, PLANE_Z),
        Vector3::z(),
        Vector3::x(),
        vec![
            Point2::new(-25e-3, -20e-3),
            Point2::new(25e-3, -20e-3),
            Point2::new(25e-3, 20e-3),
            Point2::new(-25e-3, 20e-3),
        ],
    )
    .unwrap();
    let bounds = Bounds {
        min_ct: Point3::from(lo),
        max_ct: Point3::from(hi),
    };
    let bone = VoxelBone::from_sdf(
        "femur",
        box_sdf(lo, hi),
        &bounds,
        vec![plane.clone()],
        robot_from_ct(),
        &BoneParams::default(),
    )
    .unwrap();
    let mut world = World::new(R, ForceParams::default());
    world.add_bone(bone);
    (world, plane)
}

/// Moves the burr centre along the polyline `path_ct` (CT frame) at `speed` m/s, one move
/// per 1 ms control step.
fn drive(world: &mut World, t_ns: &mut u64, path_ct: &[Point3<f64>], speed: f64) {
    let step = speed * 1e-3;
    let pose = |p: &Point3<f64>| {
        Isometry3::from_parts(
            Translation3::from((robot_from_ct() * p).coords),
            UnitQuaternion::identity(),
        )
    };
    for w in path_ct.windows(2) {
        let (a, b) = (w[0], w[1]);
        let n = ((b - a).norm() / step).ceil().max(1.0) as usize;
        for s in 1..=n {
            *t_ns += 1_000_000;
            world.move_tool(*t_ns, &pose(&(a + (b - a) * (s as f64 / n as f64))));
        }
    }
}

/// A boustrophedon over u ∈ [−24, 24] mm at the given pass positions v, ball centre at
/// `height(u, v)` above the plane.
fn raster(plane: &CutPlane, vs: &[f64], height: impl Fn(f64, f64) -> f64) -> Vec<Point3<f64>> {
    let mut path = Vec::new();
    for (k, &v) in vs.iter().enumerate() {
        let (u0, u1) = if k % 2 == 0 {
            (-24e-3, 24e-3)
        } else {
            (24e-3, -24e-3)
        };
        for u in [u0, u1] {
            path.push(plane.from_plane(&Vector3::new(u, v, height(u, v))));
        }
    }
    path
}

fn passes(from: f64, to: f64, stepover: f64) -> Vec<f64> {
    let n = ((to - from) / stepover).round() as usize;
    (0..=n).map(|k| from + k as f64 * stepover).collect()
}

fn cut_world(vs: &[f64], height: impl Fn(f64, f64) -> f64) -> World {
    let (mut world, plane) = block_world(TOP);
    let mut t = 0;
    let start = plane.from_plane(&Vector3::new(-24e-3, vs[0], 10e-3));
    let mut path = vec![start];
    path.extend(raster(&plane, vs, height));
    drive(&mut world, &mut t, &path, 0.05);
    world
}

fn cut(vs: &[f64], height: impl Fn(f64, f64) -> f64) -> BoneReport {
    let mut reports = cut_world(vs, height).evaluate(&EvalParams::default());
    reports.remove(0)
}

#[test]
fn a_cut_exactly_on_the_plane_has_no_error_but_its_scallops() {
    let report = cut(&passes(-16e-3, 16e-3, 1e-3), |_, _| R);
    let p = &report.planes[0];
    let scallop_mm = (R - (R * R - 0.25e-6_f64).sqrt()) * 1e3; // 1 mm stepover: 0.042 mm
    assert!(p.position_error_mm.unwrap() < 0.02, "{p:?}");
    assert!(p.orientation_error_deg.unwrap() < 0.01, "{p:?}");
    assert!(
        (p.flatness_mm.unwrap() - scallop_mm).abs() < 0.005,
        "{p:?} vs scallop {scallop_mm}"
    );
    assert!(p.max_overcut_mm < 1e-3, "{p:?}");
    assert!(p.uncut_fraction.unwrap() < 0.002, "{p:?}");
    assert_eq!(report.removed_outside_mm3, 0.0);
    // 40 × 30 mm of section with bone at the plane.
    assert!((p.planned_area_mm2 - 1200.0).abs() < 15.0, "{p:?}");
    // The 5 mm layer above the plane is gone (and nothing of the block below it).
    assert!(
        (report.removed_mm3 - 40.0 * 30.0 * 5.0).abs() / 6000.0 < 0.03,
        "{}",
        report.removed_mm3
    );
}

#[test]
fn reports_serialise_with_the_contract_fields_and_images_and_mesh_are_written() {
    // A tilted, partly cut plane: every colour of the image shows.
    let tilt = 0.3f64.to_radians();
    let mut vs = passes(-16e-3, 6e-3, 1.5e-3);
    vs.push(7e-3);
    let mut world = cut_world(&vs, |u, _| R - 0.1e-3 + u * tilt.tan());
    world.flush_records();
    let bone = &world.bones()[0];
    let report = evaluate_bone(bone, &EvalParams::default());
    let json = serde_json::to_value(&report.planes[0]).unwrap();
    for field in [
        "bone",
        "name",
        "position_error_mm",
        "orientation_error_deg",
        "flatness_mm",
        "max_overcut_mm",
        "uncut_fraction",
        "removed_outside_mm3",
    ] {
        assert!(json.get(field).is_some(), "{field} missing: {json}");
    }
    assert_eq!(json["bone"], "femur");
    assert_eq!(json["name"], "distal");
    let dir = std::env::temp_dir().join(format!("sim-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files = sim::evaluate::write_bone_outputs(bone, &EvalParams::default(), &dir).unwrap();
    // One deviation image per plane (here one), the STL, the rendered view.
    assert_eq!(files.len(), 3);
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&files[0]).unwrap(),
    ));
    let reader = decoder.read_info().unwrap();
    let info = reader.info();
    // Axes, colour bar and legend around the map; the title and legend in the text chunks.
    assert!(
        info.width > 700 && info.height > 400,
        "{}×{}",
        info.width,
        info.height
    );
    let text: String = info
        .utf8_text
        .iter()
        .map(|t| t.get_text().unwrap())
        .collect();
    assert!(text.contains("femur · distal"), "{text}");
    assert!(text.contains("removed by another planned plane"), "{text}");
    assert!(files[2].extension().is_some_and(|e| e == "png"));
    let stl = std::fs::read(&files[1]).unwrap();
    let tris = u32::from_le_bytes(stl[80..84].try_into().unwrap()) as usize;
    assert!(tris > 10_000 && stl.len() == 84 + 50 * tris);
    if std::env::var_os("SIM_KEEP_OUTPUT").is_none() {
        std::fs::remove_dir_all(&dir).unwrap();
    } else {
        eprintln!("outputs in {}", dir.display());
    }
}

#[test]
fn a_deliberate_overcut_of_0_3_mm_is_measured() {
    let report = cut(&passes(-16e-3, 16e-3, 1e-3), |_, _| R - 0.3e-3);
    let p = &report.planes[0];
    assert!((p.max_overcut_mm - 0.3).abs() < 0.05, "{p:?}");
    assert!((p.position_error_mm.unwrap() - 0.3).abs() < 0.05, "{p:?}");
    assert!(p.offset_mm.unwrap() < 0.0, "too deep is negative");
    // Beyond the 0.1 mm tolerance: 0.2 mm less the mean scallop (s²/24r = 0.014 mm) over the
    // 1200 mm² section, from the height map.
    let expect = 1200.0 * (0.2 - 1.0 / (24.0 * 3.0));
    assert!(
        (p.removed_outside_mm3 - expect).abs() / expect < 0.05,
        "{p:?} vs {expect}"
    );
    // The voxel record counts whole voxel layers: the layer at 0.13 mm below the plane.
    assert!(
        (report.removed_outside_mm3 - 600.0).abs() < 30.0,
        "{report:?}"
    );
}

#[test]
fn a_cut_left_proud_is_measured_where_it_is_not_called_unmeasured() {
    // A registration 0.8 mm off leaves the whole plane 0.8 mm proud: every cell is uncut, and
    // the plane's position error is 0.8 mm — a figure, not a blank.
    let report = cut(&passes(-16e-3, 16e-3, 1e-3), |_, _| R + 0.8e-3);
    let p = &report.planes[0];
    assert!(p.uncut_fraction.unwrap() > 0.99, "{p:?}");
    let pos = p.position_error_mm.expect("a proud cut is measured");
    assert!((pos - 0.8).abs() < 0.05, "{p:?}");
    assert!(p.offset_mm.unwrap() > 0.0, "proud is positive");
    assert!(p.orientation_error_deg.unwrap() < 0.05, "{p:?}");
}

#[test]
fn a_tilt_of_half_a_degree_is_measured() {
    let tilt = 0.5f64.to_radians();
    let report = cut(&passes(-16e-3, 16e-3, 1e-3), |u, _| {
        R / tilt.cos() + u * tilt.tan()
    });
    let p = &report.planes[0];
    assert!(
        (p.orientation_error_deg.unwrap() - 0.5).abs() < 0.05,
        "{p:?}"
    );
    // The tilted surface reaches 0.17 mm below the plan at the block's edge.
    assert!(
        (p.max_overcut_mm - 20e-3 * tilt.tan() * 1e3).abs() < 0.05,
        "{p:?}"
    );
}

#[test]
fn half_a_plane_cut_leaves_half_uncut() {
    // Passes up to v = −1.1 mm: the envelope stays within the 0.2 mm uncut tolerance up to
    // about v = 0.
    let mut vs = passes(-16e-3, -2e-3, 1e-3);
    vs.push(-1.1e-3);
    let report = cut(&vs, |_, _| R);
    let p = &report.planes[0];
    assert!((p.uncut_fraction.unwrap() - 0.5).abs() < 0.02, "{p:?}");
    assert!(p.position_error_mm.unwrap() < 0.05, "{p:?}");
}

#[test]
fn a_fast_burr_does_not_tunnel_through_a_thin_wall() {
    // A wall 0.8 mm thick (x ∈ [−0.43, 0.37] mm) between two passes of the burr 10 mm apart.
    let lo = Vector3::new(-0.43e-3, -10e-3, -10e-3);
    let hi = Vector3::new(0.37e-3, 10e-3, 10e-3);
    let bounds = Bounds {
        min_ct: Point3::from(lo),
        max_ct: Point3::from(hi),
    };
    let params = BoneParams::default();
    let bone = VoxelBone::from_sdf(
        "wall",
        box_sdf(lo, hi),
        &bounds,
        vec![],
        robot_from_ct(),
        &params,
    )
    .unwrap();
    let before = bone.grid().clone();
    let mut world = World::new(R, ForceParams::default());
    world.add_bone(bone);
    let a = Point3::new(-5e-3, 0.2e-3, 0.1e-3);
    let b = Point3::new(5e-3, 0.2e-3, 0.1e-3);
    let pose = |p: &Point3<f64>| {
        Isometry3::from_parts(
            Translation3::from((robot_from_ct() * p).coords),
            UnitQuaternion::identity(),
        )
    };
    // 10 m/s: one control step from one side to the other; neither end ball touches the wall.
    world.move_tool(0, &pose(&a));
    world.move_tool(1_000_000, &pose(&b));
    let after = world.bones()[0].grid();
    // Exactly the wall voxels within R of the segment are gone.
    let [nx, ny, nz] = before.dims();
    let mut expect = 0u64;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let c = before.centre_ct(i, j, k);
                let d2 = sim::cutting::geometry::segment_distance2(&c, &a.coords, &b.coords);
                let inside = d2 <= R * R;
                if before.is_bone(i, j, k) {
                    assert_eq!(
                        after.is_bone(i, j, k),
                        !inside || (d2 - R * R).abs() < 1e-12,
                        "voxel {i} {j} {k}"
                    );
                    expect += u64::from(inside);
                }
            }
        }
    }
    assert!(expect > 50, "the burr crossed the wall");
    let removed = before.remaining_voxels() - after.remaining_voxels();
    assert_eq!(removed, expect);
}

#[test]
fn a_straight_groove_removes_its_analytic_volume() {
    // Ball centre on the top face, 20 mm along x: a half-cylinder and two quarter spheres.
    // The top face lies on a voxel face (voxel centres every 0.5 mm from −21 mm), so the
    // voxelised block has the same top.
    let top = 0.25e-3;
    let (mut world, _) = block_world(top);
    let mut t = 0;
    // Oblique to the voxel rows, so that the lattice's sampling error averages out.
    let (c, s) = (27f64.to_radians().cos(), 27f64.to_radians().sin());
    let (x0, y0, x1, y1) = (
        -10e-3 * c,
        -10e-3 * s + 0.31e-3,
        10e-3 * c,
        10e-3 * s + 0.31e-3,
    );
    let path = [
        Point3::new(x0, y0, 20e-3),
        Point3::new(x0, y0, top),
        Point3::new(x1, y1, top),
        Point3::new(x1, y1, 20e-3),
    ];
    drive(&mut world, &mut t, &path, 0.02);
    let removed_mm3 = world.removed_m3() * 1e9;
    let l = 20.0;
    let r = R * 1e3;
    // The plunge and the retreat add nothing: the vertical legs lie above the top face except
    // for the ball itself.
    let exact =
        l * std::f64::consts::PI * r * r / 2.0 + 2.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    assert!(
        (removed_mm3 - exact).abs() / exact < 0.02,
        "{removed_mm3} vs {exact}"
    );
    assert!((world.bones()[0].grid().removed_m3() * 1e9 - removed_mm3).abs() < 1e-6);
}

/// Two planes meeting at an edge, both cut with a ball burr, chamfer B `b_too_deep_m` deeper
/// than planned. Plane A: z = PLANE_Z for x < 0 (normal +z); plane B: a 45° chamfer for
/// x > 0 (normal (1, 0, 1)/√2) through the same edge. A's boundary reaches 3 mm past the edge,
/// over B's region: there cutting B removes bone below A, which B allows.
fn cut_two_planes_meeting(b_too_deep_m: f64) -> (World, BoneReport) {
    let lo = Vector3::new(-20e-3, -15e-3, -20e-3);
    let hi = Vector3::new(20e-3, 15e-3, TOP);
    let edge = Point3::new(0.0, 0.0, PLANE_Z);
    let a = CutPlane::new(
        "a",
        edge,
        Vector3::z(),
        Vector3::x(),
        vec![
            Point2::new(-25e-3, -20e-3),
            Point2::new(3e-3, -20e-3),
            Point2::new(3e-3, 20e-3),
            Point2::new(-25e-3, 20e-3),
        ],
    )
    .unwrap();
    let n = Vector3::new(1.0, 0.0, 1.0).normalize();
    let b = CutPlane::new(
        "b",
        edge,
        n,
        Vector3::new(1.0, 0.0, -1.0),
        vec![
            Point2::new(-3e-3, -20e-3),
            Point2::new(30e-3, -20e-3),
            Point2::new(30e-3, 20e-3),
            Point2::new(-3e-3, 20e-3),
        ],
    )
    .unwrap();
    let bounds = Bounds {
        min_ct: Point3::from(lo),
        max_ct: Point3::from(hi),
    };
    let bone = VoxelBone::from_sdf(
        "femur",
        box_sdf(lo, hi),
        &bounds,
        vec![a.clone(), b.clone()],
        robot_from_ct(),
        &BoneParams::default(),
    )
    .unwrap();
    let mut world = World::new(R, ForceParams::default());
    world.add_bone(bone);
    // Passes along y: on A for x ∈ [−24, 0] mm, then on B for u ∈ [0, 28] mm, 1 mm apart.
    let mut path = vec![a.from_plane(&Vector3::new(-24e-3, -18e-3, 12e-3))];
    let mut pass = |plane: &CutPlane, u: f64, k: usize| {
        let (v0, v1) = if k.is_multiple_of(2) {
            (-18e-3, 18e-3)
        } else {
            (18e-3, -18e-3)
        };
        let deep = if plane.name == "b" { b_too_deep_m } else { 0.0 };
        path.push(plane.from_plane(&Vector3::new(u, v0, R - deep)));
        path.push(plane.from_plane(&Vector3::new(u, v1, R - deep)));
    };
    for k in 0..=24 {
        pass(&a, -24e-3 + k as f64 * 1e-3, k);
    }
    for k in 0..=28 {
        pass(&b, k as f64 * 1e-3, k + 1);
    }
    let mut t = 0;
    drive(&mut world, &mut t, &path, 0.05);
    let report = world.evaluate(&EvalParams::default()).remove(0);
    (world, report)
}

#[test]
fn where_two_planes_meet_each_allows_the_others_cut() {
    let (world, report) = cut_two_planes_meeting(0.0);
    for p in &report.planes {
        assert!(p.max_overcut_mm < 0.01, "{p:?}");
        assert!(p.removed_outside_mm3 < 1e-6, "{p:?}");
        assert!(p.orientation_error_deg.unwrap() < 0.05, "{p:?}");
    }
    assert_eq!(report.removed_outside_mm3, 0.0, "{report:?}");
    // Without the other plane, A would see B's cut as up to 3 mm too deep.
    let map_a = &world.bones()[0].maps()[0];
    let (nu, nv) = map_a.dims();
    let deepest = (0..nv)
        .flat_map(|j| (0..nu).map(move |i| (i, j)))
        .map(|(i, j)| map_a.lowest_m(i, j))
        .fold(0.0, f64::min);
    assert!(deepest < -2.5e-3, "{deepest}");
}

#[test]
fn the_deviation_image_shows_the_other_planes_cut_as_that_not_as_overcut() {
    use tka_report::deviation::Cell;
    let (world, report) = cut_two_planes_meeting(0.0);
    let bone = &world.bones()[0];
    let map = sim::evaluate::image::deviation_map(
        bone,
        &bone.maps()[0],
        &EvalParams::default(),
        0.5,
        Some(&report.planes[0]),
    );
    // A's boundary reaches 3 mm past the edge over B's cut, up to 3 mm below A: those cells
    // are B's cut, as planned (about 3 × 30 mm of bone), not a blue overcut of A.
    let other = map.cells.iter().filter(|c| **c == Cell::OtherPlane).count();
    let cell_mm2 = map.spacing_mm * map.spacing_mm;
    assert!(other as f64 * cell_mm2 > 60.0, "{other} cells");
    let deep = map
        .cells
        .iter()
        .filter(|c| matches!(c, Cell::Cut { deviation_mm } if *deviation_mm < -0.1))
        .count();
    assert_eq!(deep, 0, "cells drawn as cut more than 0.1 mm too deep");
    // The other plane's cells sit past the edge (u > 0 on A), and the picture shows them.
    for (k, c) in map.cells.iter().enumerate() {
        if *c == Cell::OtherPlane {
            let u = map.origin_mm[0] + (k % map.nu) as f64 * map.spacing_mm;
            assert!(u > -0.5, "u = {u} mm");
        }
    }
    let img = map.draw().unwrap();
    let green = img
        .pixels
        .chunks(3)
        .filter(|p| *p == tka_report::deviation::OTHER_PLANE_RGB)
        .count();
    assert!(green > 1000, "{green} green pixels");
}

#[test]
fn an_overcut_near_the_edge_is_measured_from_the_nearest_plane() {
    // As above, but the chamfer B is cut 0.2 mm too deep. The points removed beyond B near the
    // edge lie inside A's boundary, up to 3 mm below A: the overcut is their 0.2 mm beyond B.
    let (_, report) = cut_two_planes_meeting(0.2e-3);
    let a = &report.planes[0];
    let b = &report.planes[1];
    assert!((b.max_overcut_mm - 0.2).abs() < 0.03, "{b:?}");
    // A sees the same bone, and measures it beyond B, not up to 2 mm below itself; B's cut
    // does not tilt A's fitted plane (the ball does gouge A's edge by up to B's 0.2 mm).
    assert!(a.max_overcut_mm < 0.23, "{a:?}");
    assert!(a.orientation_error_deg.unwrap() < 0.05, "{a:?}");
    assert!(a.flatness_mm.unwrap() < 0.25, "{a:?}");
    assert!(b.orientation_error_deg.unwrap() < 0.05, "{b:?}");
    assert!((b.offset_mm.unwrap() + 0.2).abs() < 0.03, "{b:?}");
}

#[test]
fn the_distal_cut_of_the_synthetic_femur() {
    use sim::bone::{Anatomy as Shape, Bone};
    // The distal resection 9 mm above the most distal point (z = 0), normal distal (−z).
    let femur = Shape::adult(Bone::Femur);
    let z_cut = 9e-3;
    let plane = CutPlane::new(
        "distal",
        Point3::new(0.0, 0.0, z_cut),
        -Vector3::z(),
        Vector3::x(),
        vec![
            Point2::new(-46e-3, -42e-3),
            Point2::new(46e-3, -42e-3),
            Point2::new(46e-3, 40e-3),
            Point2::new(-46e-3, 40e-3),
        ],
    )
    .unwrap();
    let bone = VoxelBone::from_shape(
        &femur,
        vec![plane.clone()],
        robot_from_ct(),
        &BoneParams::default(),
    )
    .unwrap();
    assert_eq!(bone.name(), "femur");
    let mut world = World::new(R, ForceParams::default());
    world.add_bone(bone);
    // A roughing layer (ball centre 8 mm under the plane), then the finishing layer on it.
    let mut path = vec![plane.from_plane(&Vector3::new(-45e-3, -41e-3, 20e-3))];
    for (layer, h) in [R + 5e-3, R].into_iter().enumerate() {
        for k in 0..=80 {
            let v = -41e-3 + k as f64 * 1e-3;
            let (u0, u1) = if (k + layer).is_multiple_of(2) {
                (-45e-3, 45e-3)
            } else {
                (45e-3, -45e-3)
            };
            path.push(plane.from_plane(&Vector3::new(u0, v, h)));
            path.push(plane.from_plane(&Vector3::new(u1, v, h)));
        }
    }
    let mut t = 0;
    drive(&mut world, &mut t, &path, 0.05);
    let report = world.evaluate(&EvalParams::default()).remove(0);
    let p = &report.planes[0];
    assert!(p.planned_area_mm2 > 1000.0, "{p:?}");
    assert!(p.position_error_mm.unwrap() < 0.03, "{p:?}");
    assert!(p.orientation_error_deg.unwrap() < 0.02, "{p:?}");
    assert!(p.flatness_mm.unwrap() < 0.05, "{p:?}");
    assert!(p.max_overcut_mm < 1e-3, "{p:?}");
    assert!(p.uncut_fraction.unwrap() < 0.005, "{p:?}");
    assert_eq!(report.removed_outside_mm3, 0.0, "{report:?}");
    if let Some(dir) = std::env::var_os("SIM_KEEP_OUTPUT") {
        let files = sim::evaluate::write_bone_outputs(
            &world.bones()[0],
            &EvalParams::default(),
            std::path::Path::new(&dir),
        )
        .unwrap();
        eprintln!("{report:?}\n{files:?}");
    }
}

/// Drives a flat end mill (approach along −z of the CT frame, i.e. down onto the block) with
/// its end face centred on `path_ct`.
fn drive_mill(world: &mut World, path_ct: &[Point3<f64>], speed: f64) {
    let down = robot_from_ct().rotation
        * UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
    let step = speed * 1e-3;
    let pose = |p: &Point3<f64>| {
        Isometry3::from_parts(Translation3::from((robot_from_ct() * p).coords), down)
    };
    let mut t = 0;
    world.move_tool(t, &pose(&path_ct[0]));
    for w in path_ct.windows(2) {
        let n = ((w[1] - w[0]).norm() / step).ceil().max(1.0) as usize;
        for s in 1..=n {
            t += 1_000_000;
            world.move_tool(t, &pose(&(w[0] + (w[1] - w[0]) * (s as f64 / n as f64))));
        }
    }
}

fn mill() -> Cutter {
    Cutter::FlatEndMill {
        radius_m: R,
        length_m: 10e-3,
    }
}

#[test]
fn a_flat_end_mill_leaves_a_flat_floor() {
    let (block, plane) = block_world(TOP);
    let mut world = World::with_cutter(mill(), ForceParams::default());
    world.add_bone(block.bones()[0].clone());
    // End face on the plane, 4 mm stepover (passes overlap by 2 mm).
    let mut path = vec![plane.from_plane(&Vector3::new(-24e-3, -18e-3, 12e-3))];
    path.extend(raster(&plane, &passes(-18e-3, 18e-3, 4e-3), |_, _| 0.0));
    drive_mill(&mut world, &path, 0.05);
    let report = world.evaluate(&EvalParams::default()).remove(0);
    let p = &report.planes[0];
    assert!(p.flatness_mm.unwrap() < 0.002, "{p:?}");
    assert!(p.position_error_mm.unwrap() < 0.002, "{p:?}");
    assert!(p.orientation_error_deg.unwrap() < 0.005, "{p:?}");
    assert!(
        p.max_overcut_mm < 0.001 && p.uncut_fraction.unwrap() < 0.002,
        "{p:?}"
    );
    assert_eq!(report.removed_outside_mm3, 0.0);
    assert!(
        (report.removed_mm3 - 6000.0).abs() / 6000.0 < 0.03,
        "{}",
        report.removed_mm3
    );
}

#[test]
fn a_fast_end_mill_does_not_tunnel_through_a_thin_wall() {
    let lo = Vector3::new(-0.43e-3, -10e-3, -10e-3);
    let hi = Vector3::new(0.37e-3, 10e-3, 10e-3);
    let bounds = Bounds {
        min_ct: Point3::from(lo),
        max_ct: Point3::from(hi),
    };
    let bone = VoxelBone::from_sdf(
        "wall",
        box_sdf(lo, hi),
        &bounds,
        vec![],
        robot_from_ct(),
        &BoneParams::default(),
    )
    .unwrap();
    let before = bone.grid().remaining_voxels();
    let mut world = World::with_cutter(mill(), ForceParams::default());
    world.add_bone(bone);
    // One 10 mm step across the wall (neither end pose touches it), end face at z = 0, the
    // body above it: the slot is the mill's 6 × 10 mm side view through the wall's single
    // layer of 0.5 mm voxels.
    drive_mill(
        &mut world,
        &[Point3::new(-5e-3, 0.0, 0.0), Point3::new(5e-3, 0.0, 0.0)],
        10.0,
    );
    let removed = before - world.bones()[0].grid().remaining_voxels();
    let slot_mm3 = 6.0 * 10.0 * 0.5;
    let removed_mm3 = removed as f64 * 0.125;
    assert!(
        (removed_mm3 - slot_mm3).abs() / slot_mm3 < 0.15,
        "{removed_mm3} vs {slot_mm3}"
    );
}

#[test]
fn the_femur_plan_maps_onto_the_cutting_records() {
    use sim::bone::{Anatomy as Shape, Bone};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/plans/femur.toml");
    let plan = controller::plan::Plan::load(&path).unwrap();
    assert_eq!(Cutter::from(&plan.tool), Cutter::Ball { radius_m: 3e-3 });
    let femur = Shape::adult(Bone::Femur);
    let mut world = World::with_cutter(Cutter::from(&plan.tool), ForceParams::default());
    world.add_bone(
        VoxelBone::for_plan(
            &femur,
            &plan,
            plan.default_robot_from_ct,
            &BoneParams::default(),
        )
        .unwrap(),
    );
    // Nothing cut yet: every plane's planned area is there, all of it uncut.
    let report = world.evaluate(&EvalParams::default()).remove(0);
    let names: Vec<&str> = report.planes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "distal",
            "anterior",
            "posterior",
            "anterior_chamfer",
            "posterior_chamfer"
        ]
    );
    for (p, plane) in report.planes.iter().zip(&plan.planes) {
        assert!(p.planned_area_mm2 > 300.0, "{p:?}");
        assert_eq!(p.uncut_fraction, Some(1.0), "{p:?}");
        assert_eq!(p.position_error_mm, None);
        let map = world.bones()[0]
            .maps()
            .iter()
            .find(|m| m.plane().name == plane.name)
            .unwrap();
        assert_eq!(map.plane().normal_ct, plane.normal);
    }
}
