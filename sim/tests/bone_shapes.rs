//! The synthetic bones: size, a sound distance field, the slice model the paper had, the
//! accessibility regions, landmarks and fiducials, and the model files.

use nalgebra::{Point3, Vector3};
use sim::bone::BoneRegions;
use sim::bone::mesh::{TriMesh, bone_surface, region_areas};
use sim::bone::slices::{SliceModel, SliceParams, slice_model};
use sim::bone::{
    Anatomy, Bone, BoneShape, Femur, FemurParams, Side, Tibia, TibiaParams, io, region,
    tetrahedrality,
};

const KINDS: [Bone; 2] = [Bone::Femur, Bone::Tibia];

/// A small deterministic generator for test points (xorshift64, uniform in [0, 1)).
struct Xorshift(u64);

impl Xorshift {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn in_box(&mut self, lo: &Point3<f64>, hi: &Point3<f64>) -> Point3<f64> {
        Point3::new(
            lo.x + (hi.x - lo.x) * self.next(),
            lo.y + (hi.y - lo.y) * self.next(),
            lo.z + (hi.z - lo.z) * self.next(),
        )
    }
}

fn extent_mm(mesh: &TriMesh) -> (Vector3<f64>, Vector3<f64>) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for v in &mesh.vertices {
        lo = lo.inf(&v.coords);
        hi = hi.sup(&v.coords);
    }
    (lo * 1e3, hi * 1e3)
}

#[test]
fn adult_bones_have_adult_size_in_the_ct_frame() {
    let femur = bone_surface(&Femur::adult(), 1e-3);
    let (lo, hi) = extent_mm(&femur);
    let width = hi.x - lo.x;
    assert!(
        (width - 75.0).abs() < 0.5,
        "femur epicondylar width {width:.2} mm"
    );
    let ap = hi.y - lo.y;
    assert!((55.0..65.0).contains(&ap), "femur AP {ap:.2} mm");
    assert!(
        lo.z.abs() < 0.05,
        "femur's most distal point at z = {:.3} mm",
        lo.z
    );
    assert!(
        (hi.z - 80.0).abs() < 0.5,
        "femur model length {:.2} mm",
        hi.z
    );
    assert!(
        lo.x < -30.0 && hi.x > 30.0 && lo.y < -25.0 && hi.y > 25.0,
        "joint centre near x = y = 0"
    );

    let tibia = bone_surface(&Tibia::adult(), 1e-3);
    let (lo, hi) = extent_mm(&tibia);
    let width = hi.x - lo.x;
    assert!(
        (width - 75.0).abs() < 0.5,
        "tibia plateau width {width:.2} mm"
    );
    let ap = hi.y - lo.y;
    assert!((45.0..56.0).contains(&ap), "tibia AP {ap:.2} mm");
    assert!(
        (lo.z + 80.0).abs() < 0.5,
        "tibia model length {:.2} mm",
        lo.z
    );
    assert!(
        (3.0..10.0).contains(&hi.z),
        "intercondylar eminence top at {:.2} mm",
        hi.z
    );
}

#[test]
fn sdf_signs_bounds_and_lipschitz() {
    let mut rng = Xorshift(0x1234_5678_9abc_def1);
    for kind in KINDS {
        let bone = Anatomy::adult(kind);
        let (lo, hi) = bone.bounds_m();
        // Inside points: the middle of the joint surface and of the shaft.
        let inside = match kind {
            Bone::Femur => [
                Point3::new(-0.022, -0.005, 0.015),
                Point3::new(0.0, 0.0, 0.07),
            ],
            Bone::Tibia => [Point3::new(-0.02, 0.0, -0.01), Point3::new(0.0, 0.0, -0.07)],
        };
        for p in inside {
            assert!(
                bone.sdf_m(&p) < -0.005,
                "{kind}: {p:?} should be well inside"
            );
        }
        // The box faces are outside by at least 1.5 mm (the bone is inside its bounds).
        for _ in 0..20_000 {
            let mut p = rng.in_box(&lo, &hi);
            match (rng.next() * 6.0) as usize {
                0 => p.x = lo.x,
                1 => p.x = hi.x,
                2 => p.y = lo.y,
                3 => p.y = hi.y,
                4 => p.z = lo.z,
                _ => p.z = hi.z,
            }
            assert!(
                bone.sdf_m(&p) > 1.5e-3,
                "{kind}: bounds face point {p:?} too close"
            );
        }
        // 1-Lipschitz: sphere tracing and voxelisation never step through the surface.
        let mut worst: f64 = 0.0;
        for _ in 0..100_000 {
            let a = rng.in_box(&lo, &hi);
            let b = a + Vector3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * 0.01;
            let ratio = (bone.sdf_m(&a) - bone.sdf_m(&b)).abs() / (a - b).norm();
            worst = worst.max(ratio);
        }
        assert!(worst <= 1.0 + 1e-9, "{kind}: Lipschitz constant {worst}");
    }
}

/// Percentiles of |∇sdf| over the bone surface (the mesh vertices outside the scan's end).
fn gradient_norms(bone: &Anatomy) -> Vec<f64> {
    let mesh = bone_surface(bone, 1e-3);
    let mut norms: Vec<f64> = mesh
        .vertices
        .iter()
        .filter(|v| bone.region(v) != region::NONE)
        .map(|v| bone.gradient(v).norm())
        .collect();
    norms.sort_by(f64::total_cmp);
    norms
}

#[test]
fn gradient_is_unit_on_the_surface_away_from_blends() {
    // The field is exact (|∇| = 1) away from the smooth blends; in a blend its gradient is a
    // convex combination of two unit gradients, shorter where they part most (a concave crease
    // of ~90° gives 0.7). The figures are in docs/bones.md.
    for kind in KINDS {
        let norms = gradient_norms(&Anatomy::adult(kind));
        let at = |q: f64| norms[((norms.len() - 1) as f64 * q) as usize];
        // (Central differences of 1 µm overstate |∇| by up to ~h²/r² on tight curvature.)
        let max = norms[norms.len() - 1];
        assert!(max <= 1.0 + 1e-4, "{kind}: |grad| up to {max}");
        assert!(norms[0] >= 0.55, "{kind}: |grad| down to {}", norms[0]);
        assert!(
            at(0.05) >= 0.7,
            "{kind}: 5th percentile of |grad| {}",
            at(0.05)
        );
        assert!(at(0.5) >= 0.95, "{kind}: median |grad| {}", at(0.5));
        // Near the surface too: 1 mm inside and outside.
        let bone = Anatomy::adult(kind);
        for v in bone_surface(&bone, 2e-3)
            .vertices
            .iter()
            .filter(|v| bone.region(v) != region::NONE)
        {
            let n = bone.normal(v);
            for o in [-1e-3, 1e-3] {
                let g = bone.gradient(&(v + n * o)).norm();
                assert!(
                    (0.5..=1.0 + 1e-6).contains(&g),
                    "{kind}: |grad| {g} at {o} m from {v:?}"
                );
            }
        }
    }
}

#[test]
fn surface_mesh_is_watertight_and_on_the_surface() {
    for kind in KINDS {
        let bone = Anatomy::adult(kind);
        let mesh = bone_surface(&bone, 1e-3);
        assert!(mesh.is_watertight(), "{kind}: mesh not watertight");
        assert!(
            mesh.volume() > 1e-4,
            "{kind}: volume {} m³ (inward normals?)",
            mesh.volume()
        );
        let off = mesh
            .vertices
            .iter()
            .map(|v| bone.sdf_m(v).abs())
            .fold(0.0, f64::max);
        assert!(off < 1e-9, "{kind}: a vertex is {off} m off the surface");
        // Outward: triangle normals agree with the SDF gradient.
        let agree = mesh
            .triangles
            .iter()
            .filter(|t| {
                mesh.triangle_cross(t)
                    .dot(&bone.gradient(&mesh.centroid(t)))
                    > 0.0
            })
            .count();
        assert!(
            agree as f64 > 0.999 * mesh.triangles.len() as f64,
            "{kind}: normals disagree"
        );
    }
}

fn check_slice_model(kind: Bone, bone: &Anatomy, model: &SliceModel) {
    let n = model.points.len();
    assert!(
        (8_000..20_000).contains(&n),
        "{kind}: {n} model points (paper: ~10^4)"
    );
    assert!(
        model.slice_z_m.len() >= 70,
        "{kind}: {} slices",
        model.slice_z_m.len()
    );
    for m in &model.points {
        let z_mm = m.p_m.z * 1e3;
        assert!(
            (z_mm - z_mm.round()).abs() < 1e-9,
            "{kind}: point off its 1 mm slice: z = {z_mm}"
        );
        assert!(
            bone.sdf_m(&m.p_m).abs() < 1e-9,
            "{kind}: point off the surface"
        );
        assert!((m.normal.norm() - 1.0).abs() < 1e-9);
        assert!(
            kind.region_codes().contains(&m.region),
            "{kind}: region {}",
            m.region
        );
    }
    // Neighbours along each contour about 1 mm apart.
    let mut gaps: Vec<f64> = model
        .points
        .windows(2)
        .filter(|w| w[0].p_m.z == w[1].p_m.z)
        .map(|w| (w[1].p_m - w[0].p_m).norm() * 1e3)
        .filter(|&g| g < 5.0)
        .collect();
    gaps.sort_by(f64::total_cmp);
    let median = gaps[gaps.len() / 2];
    assert!(
        (0.9..1.1).contains(&median),
        "{kind}: median point spacing {median:.3} mm"
    );
}

#[test]
fn slice_model_is_the_papers_ct_model() {
    for kind in KINDS {
        let bone = Anatomy::adult(kind);
        let model = slice_model(&bone, &SliceParams::default());
        check_slice_model(kind, &bone, &model);
        if kind == Bone::Femur {
            // Slices from 1 mm to 78 mm, as the paper's 78 slices of the distal femur.
            assert_eq!(model.slice_z_m.len(), 78);
            assert!((model.slice_z_m[0] - 1e-3).abs() < 1e-12);
        }
    }
}

#[test]
fn tibia_regions_match_the_papers_areas() {
    let tibia = Tibia::adult();
    let mesh = bone_surface(&tibia, 0.7e-3);
    let areas = region_areas(&mesh, &tibia);
    let total: f64 = areas[1..].iter().sum();
    let share = |code: u8| areas[usize::from(code)] / total;
    for (code, paper) in [
        (region::TIBIA_A, 0.39),
        (region::TIBIA_B, 0.12),
        (region::TIBIA_C, 0.12),
        (region::TIBIA_D, 0.37),
    ] {
        let s = share(code);
        assert!(
            (s - paper).abs() < 0.02,
            "tibia area {code}: {s:.3} of the surface, paper {paper}"
        );
    }
}

#[test]
fn femur_regions_split_accessible_from_posterior() {
    let femur = Femur::adult();
    let mesh = bone_surface(&femur, 1e-3);
    let areas = region_areas(&mesh, &femur);
    let total: f64 = areas[1..].iter().sum();
    assert!(areas[3] == 0.0, "femur has no region 3");
    let accessible = (areas[1] + areas[2]) / total;
    assert!(
        (0.45..0.7).contains(&accessible),
        "accessible share {accessible:.3}"
    );
    assert!(
        areas[2] / total > 0.1,
        "sides share {:.3}",
        areas[2] / total
    );
    // The posterior condyles are posterior; the distal condyle surfaces and trochlea are not.
    assert_eq!(
        femur.region(&femur.project_to_surface(&Point3::new(-0.022, -0.05, 0.02))),
        4
    );
    assert_eq!(
        femur.region(&femur.project_to_surface(&Point3::new(0.02, 0.05, 0.025))),
        1
    );
    assert_eq!(
        femur.region(&femur.project_to_surface(&Point3::new(-0.022, -0.005, -0.02))),
        1
    );
    assert_eq!(
        femur.region(&femur.project_to_surface(&Point3::new(0.06, -0.003, 0.024))),
        2
    );
}

#[test]
fn landmarks_are_accessible_on_the_surface_and_three_dimensional() {
    for kind in KINDS {
        let bone = Anatomy::adult(kind);
        let lm = bone.landmarks();
        for l in lm {
            assert!(
                bone.sdf_m(&l.point_m).abs() < 1e-9,
                "{kind} {} off the surface",
                l.name
            );
            let r = bone.region(&l.point_m);
            assert!(
                kind.accessible_regions().contains(&r),
                "{kind} {} in region {r}",
                l.name
            );
        }
        let t = tetrahedrality(&[lm[0].point_m, lm[1].point_m, lm[2].point_m, lm[3].point_m]);
        assert!(
            t.volume_ratio > 0.5,
            "{kind}: landmark volume ratio {:.2}",
            t.volume_ratio
        );
        for f in bone.fiducials_m() {
            let s = bone.project_to_surface(f);
            let depth = (s - f).norm();
            assert!(
                bone.sdf_m(f) < 0.0 && (depth - 1e-3).abs() < 5e-5,
                "{kind}: fiducial {f:?} {depth} m deep"
            );
            let r = bone.region(&s);
            assert!(
                kind.accessible_regions().contains(&r),
                "{kind}: fiducial under region {r}"
            );
        }
    }
}

#[test]
fn size_and_side_parameters_make_consistent_variants() {
    let small = Femur::new(FemurParams {
        epicondylar_width_m: 0.064,
        ..FemurParams::default()
    });
    let (lo, hi) = extent_mm(&bone_surface(&small, 1e-3));
    assert!(
        (hi.x - lo.x - 64.0).abs() < 0.5,
        "small femur width {:.2}",
        hi.x - lo.x
    );
    assert!((hi.z - 80.0).abs() < 0.5, "length stays 80 mm: {:.2}", hi.z);
    let large = Tibia::new(TibiaParams {
        plateau_width_m: 0.085,
        length_m: 0.1,
        ..TibiaParams::default()
    });
    let (lo, hi) = extent_mm(&bone_surface(&large, 1e-3));
    assert!(
        (hi.x - lo.x - 85.0).abs() < 0.5,
        "large tibia width {:.2}",
        hi.x - lo.x
    );
    assert!((lo.z + 100.0).abs() < 0.5, "large tibia length {:.2}", lo.z);

    let right = Femur::adult();
    let left = Femur::new(FemurParams {
        side: Side::Left,
        ..FemurParams::default()
    });
    let mut rng = Xorshift(7);
    let (lo, hi) = right.bounds_m();
    for _ in 0..10_000 {
        let p = rng.in_box(&lo, &hi);
        let m = Point3::new(-p.x, p.y, p.z);
        assert_eq!(right.sdf_m(&p).to_bits(), left.sdf_m(&m).to_bits());
        assert_eq!(right.region(&p), left.region(&m));
    }
    for (a, b) in right.landmarks().iter().zip(left.landmarks()) {
        assert!((a.point_m.x + b.point_m.x).abs() < 1e-12 && a.name == b.name);
    }
}

#[test]
fn model_files_round_trip_and_are_deterministic() {
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::{DefaultElement, Property};

    let dir = std::env::temp_dir().join(format!("tka-sim-bone-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bone = Anatomy::adult(Bone::Tibia);
    let model = slice_model(&bone, &SliceParams::default());
    let mesh = bone_surface(&bone, 1.5e-3);
    let comments = vec!["test".to_string()];
    let (a, b, stl) = (dir.join("a.ply"), dir.join("b.ply"), dir.join("a.stl"));
    io::write_slice_model(&a, &model, &comments).unwrap();
    let again = slice_model(&bone, &SliceParams::default());
    io::write_slice_model(&b, &again, &comments).unwrap();
    io::write_stl(&stl, &mesh).unwrap();
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "same model, same bytes"
    );

    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut std::fs::File::open(&a).unwrap())
        .unwrap();
    assert!(ply.header.encoding == ply_rs_bw::ply::Encoding::BinaryLittleEndian);
    let vertices = &ply.payload["vertex"];
    assert_eq!(vertices.len(), model.points.len());
    for (v, m) in vertices.iter().zip(&model.points) {
        let (Property::Float(x), Property::Float(z), Property::UChar(r)) =
            (&v["x"], &v["z"], &v["region"])
        else {
            panic!("unexpected property types");
        };
        assert!(
            (f64::from(*x) - m.p_m.x * 1e3).abs() < 1e-3
                && (f64::from(*z) - m.p_m.z * 1e3).abs() < 1e-3
        );
        assert_eq!(*r, m.region);
        assert!(matches!(v["nx"], Property::Float(_)));
    }
    let read = stl_io::read_stl(&mut std::fs::File::open(&stl).unwrap()).unwrap();
    assert_eq!(read.faces.len(), mesh.triangles.len());
    std::fs::remove_dir_all(&dir).unwrap();
}
