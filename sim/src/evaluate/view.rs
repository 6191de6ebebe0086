//! A software-rendered picture of a resected bone (`BONE_resected.png`): the surface the STL
//! holds, seen from two sides, its planned cut faces coloured by their deviation from the plan
//! (the plane's height map under each face) and the rest in bone colour.

use std::path::Path;

use nalgebra::Vector3;
use tka_report::deviation::Cell;
use tka_report::render::{Mesh, View, render_views};

use super::image::classify;
use super::{BoneReport, EvalParams};
use crate::cutting::{CutPlane, DexelMap, VoxelBone};
use crate::error::Error;

/// A face within this of a plane (and facing along its normal) lies on that cut, m: the
/// marching-cubes surface of 0.5 mm voxels stays within about a voxel of the true surface.
const ON_CUT_M: f64 = 0.6e-3;

/// The colour of a surface triangle at `c_ct` with unit normal `n_ct`: the deviation colour of
/// the plane whose cut it lies on, if any.
fn face_colour(
    maps: &[DexelMap],
    params: &EvalParams,
    scale_mm: f64,
    c_ct: &Vector3<f64>,
    n_ct: &Vector3<f64>,
) -> Option<[u8; 3]> {
    let p = nalgebra::Point3::from(*c_ct);
    for (k, map) in maps.iter().enumerate() {
        let plane = map.plane();
        if plane.height(&p).abs() > ON_CUT_M || n_ct.dot(&plane.normal_ct) < 0.7 {
            continue;
        }
        let uv = plane.uv(&p);
        if !plane.contains_uv(&uv) {
            continue;
        }
        let o = map.cell_uv(0, 0);
        let (nu, nv) = map.dims();
        let i = ((uv.x - o.x) / map.spacing_m()).round();
        let j = ((uv.y - o.y) / map.spacing_m()).round();
        if i < 0.0 || j < 0.0 || i >= nu as f64 || j >= nv as f64 {
            continue;
        }
        let others: Vec<&CutPlane> = maps
            .iter()
            .enumerate()
            .filter(|(m, _)| *m != k)
            .map(|(_, m)| m.plane())
            .collect();
        return match classify(map, &others, params, i as usize, j as usize) {
            Cell::Cut { deviation_mm } => Some(tka_report::deviation::diverging(
                f64::from(deviation_mm) / scale_mm,
            )),
            Cell::Uncut => Some(tka_report::deviation::UNCUT_RGB),
            Cell::Outside | Cell::NoBone | Cell::OtherPlane => None,
        };
    }
    None
}

/// The views each bone is shown from (CT frame: x lateral, y anterior, z proximal).
fn views(bone: &str) -> Vec<View> {
    let v = |e: [f64; 3], label: &str| View {
        towards_eye: e,
        up: [0.0, 0.0, 1.0],
        label: label.to_owned(),
    };
    if bone.contains("tibia") {
        vec![
            v([0.35, 0.9, 0.9], "from anterior, above"),
            v([-0.5, -0.9, 0.7], "from posterior, above"),
        ]
    } else {
        vec![
            v([0.35, 0.9, -0.75], "from anterior, below (distal)"),
            v([-0.4, -0.9, -0.6], "from posterior, below"),
        ]
    }
}

/// Renders the resected `bone` to `path` (PNG, atomically).
pub fn write_bone_view(
    bone: &VoxelBone,
    params: &EvalParams,
    scale_mm: f64,
    report: Option<&BoneReport>,
    path: &Path,
) -> Result<(), Error> {
    let mut mesh = Mesh::default();
    let maps = bone.maps();
    super::mesh::for_each_triangle(bone.grid(), |t| {
        let n = (t[1] - t[0]).cross(&(t[2] - t[0]));
        let c = (t[0] + t[1] + t[2]) / 3.0;
        let colour = n
            .try_normalize(1e-18)
            .and_then(|n| face_colour(maps, params, scale_mm, &c, &n));
        let mm = |p: &Vector3<f64>| [(p.x * 1e3) as f32, (p.y * 1e3) as f32, (p.z * 1e3) as f32];
        mesh.triangles.push([mm(&t[0]), mm(&t[1]), mm(&t[2])]);
        mesh.colours.push(colour);
    });
    let headline = match report {
        Some(r) => vec![format!(
            "{:.0} mm³ removed, {:.0} mm³ outside the planned region; {} planes; cut faces \
             coloured by their deviation, dark grey: left uncut",
            r.removed_mm3,
            r.removed_outside_mm3,
            r.planes.len()
        )],
        None => Vec::new(),
    };
    let err = |e: tka_report::Error| Error::Report {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let img = render_views(
        &mesh,
        &views(bone.name()),
        480,
        &format!("{}: the resected bone (CT frame, true bone)", bone.name()),
        &headline,
        scale_mm,
    )
    .map_err(err)?;
    let bytes = img
        .to_png(
            &format!("{} resected", bone.name()),
            "software-rendered marching-cubes surface of the bone left, cut faces coloured by deviation",
        )
        .map_err(err)?;
    registration::io::write_atomic(path, &bytes).map_err(|e| Error::io(path, e))
}
