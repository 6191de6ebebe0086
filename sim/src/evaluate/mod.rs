//! How well the bone was cut, on the true bone, per planned plane: a plane fitted to the cut
//! surface inside the boundary, its position and orientation error against the plan, flatness,
//! the deepest overcut, the share of the planned area left uncut and the bone removed outside
//! the allowed region; as JSON, per-plane deviation images ([`image`]) and the resected bone as
//! STL ([`mesh`]).
//!
//! The surface measures come from each plane's height map ([`DexelMap`]), so they are not
//! limited by the voxel size; the removed-outside volume comes from the voxel grid.

pub mod image;
pub mod mesh;
pub mod view;

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::cutting::dexel::{BONE, INSIDE};
use crate::cutting::{CutPlane, DexelMap, VoxelBone};
use crate::error::Error;

/// Colour scale of the deviation images, ± mm.
pub const IMAGE_SCALE_MM: f64 = 0.5;

/// A name made safe for a file name: ASCII letters, digits and `-`, the rest `_`.
pub fn file_stem(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The deviation image's file name of a bone's plane: `BONE_PLANE.png`.
pub fn deviation_file(bone: &str, plane: &str) -> String {
    format!("{}_{}.png", file_stem(bone), file_stem(plane))
}

/// The rendered view's file name of a resected bone: `BONE_resected.png`.
pub fn bone_view_file(bone: &str) -> String {
    format!("{}_resected.png", file_stem(bone))
}

/// Writes, into `dir`, one deviation image per plane (`BONE_PLANE.png`), the resected
/// bone (`BONE_resected.stl`, CT frame, mm) and a rendered view of it (`BONE_resected.png`). Returns the files written. Evaluates the bone for
/// the images' headline figures; [`write_bone_outputs_with`] takes an evaluation already made.
pub fn write_bone_outputs(
    bone: &VoxelBone,
    params: &EvalParams,
    dir: &Path,
) -> Result<Vec<PathBuf>, Error> {
    let report = evaluate_bone(bone, params);
    write_bone_outputs_with(bone, params, Some(&report), dir)
}

/// [`write_bone_outputs`] with the bone's evaluation (its planes titled with their figures).
pub fn write_bone_outputs_with(
    bone: &VoxelBone,
    params: &EvalParams,
    report: Option<&BoneReport>,
    dir: &Path,
) -> Result<Vec<PathBuf>, Error> {
    let mut files = Vec::new();
    for map in bone.maps() {
        let path = dir.join(deviation_file(bone.name(), &map.plane().name));
        let plane_report =
            report.and_then(|r| r.planes.iter().find(|p| p.name == map.plane().name));
        image::write_deviation_png(bone, map, params, IMAGE_SCALE_MM, plane_report, &path)?;
        files.push(path);
    }
    let path = dir.join(format!("{}_resected.stl", file_stem(bone.name())));
    mesh::write_stl_mm(bone.grid(), &path)?;
    files.push(path);
    let path = dir.join(bone_view_file(bone.name()));
    view::write_bone_view(bone, params, IMAGE_SCALE_MM, report, &path)?;
    files.push(path);
    Ok(files)
}

/// Thresholds of the evaluation. SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalParams {
    /// A planned cell (bone at the plane, inside the boundary) whose lowest tool point stayed
    /// more than this above the plane counts as uncut, m.
    pub uncut_tolerance_m: f64,
    /// Removed bone up to this far beyond a plane (or outside its boundary) is still allowed, m.
    pub outside_tolerance_m: f64,
}

impl Default for EvalParams {
    fn default() -> Self {
        Self {
            uncut_tolerance_m: 0.2e-3,
            outside_tolerance_m: 0.1e-3,
        }
    }
}

/// The evaluation of one planned plane. JSON field names are a public contract.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaneReport {
    /// The bone's name.
    pub bone: String,
    /// The plane's name.
    pub name: String,
    /// |offset| of the fitted plane from the plan at the planned area's centroid, mm.
    pub position_error_mm: Option<f64>,
    /// Angle between the fitted and the planned normal, degrees.
    pub orientation_error_deg: Option<f64>,
    /// Peak to valley of the cut surface about the fitted plane, mm.
    pub flatness_mm: Option<f64>,
    /// Deepest overcut of bone removed inside this plane's boundary and outside every plane's
    /// allowed region: how far such a point lies beyond the nearest plane whose prism holds it
    /// (this one or a neighbour where planes meet), mm (≥ 0; recorded to 5 mm deep by default).
    pub max_overcut_mm: f64,
    /// Share of the planned area (inside the boundary, bone at the plane) left uncut.
    pub uncut_fraction: Option<f64>,
    /// Bone removed more than the tolerance beyond this plane within its boundary prism, mm³,
    /// from the height map (exact, not limited by the voxel size).
    pub removed_outside_mm3: f64,
    /// Signed offset of the fitted plane: + material left above the plan, − cut too deep, mm.
    pub offset_mm: Option<f64>,
    /// RMS distance of the cut surface from the planned plane, mm.
    pub rms_deviation_mm: Option<f64>,
    /// Planned area (inside the boundary, bone at the plane), mm².
    pub planned_area_mm2: f64,
    /// Height-map cells the fit used.
    pub samples: usize,
}

/// The evaluation of one bone.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoneReport {
    /// The bone's name.
    pub bone: String,
    /// Bone removed, mm³.
    pub removed_mm3: f64,
    /// Bone removed outside the allowed region (the union over planes of the half-space
    /// beyond the plane within its boundary prism, widened by the tolerance), mm³, from the
    /// voxel grid: whole voxels, so it includes material beside the prisms but counts a
    /// shallow overcut by the voxel layers it reaches.
    pub removed_outside_mm3: f64,
    /// Per plane.
    pub planes: Vec<PlaneReport>,
}

/// The allowed region test: `p_ct` lies beyond (or within the tolerance below) one of the
/// planes, inside its boundary widened by the tolerance.
fn allowed(planes: &[&CutPlane], p_ct: &Point3<f64>, tol: f64) -> bool {
    planes.iter().any(|pl| in_prism_beyond(pl, p_ct, tol))
}

fn in_prism_beyond(pl: &CutPlane, p_ct: &Point3<f64>, tol: f64) -> bool {
    pl.height(p_ct) >= -tol && in_prism(pl, p_ct, tol)
}

/// Where planes meet, a cut-surface point at height `h` above this plane is another plane's
/// cut when that plane allows bone removal there, or when the point lies nearer to that plane
/// (inside its prism) than to this one: each point of the surface is fitted to its own plane.
pub(crate) fn belongs_to_another(
    others: &[&CutPlane],
    p_ct: &Point3<f64>,
    h: f64,
    tol: f64,
) -> bool {
    others.iter().any(|q| {
        in_prism(q, p_ct, tol) && {
            let hq = q.height(p_ct);
            hq >= -tol || hq.abs() < h.abs()
        }
    })
}

/// `p_ct` lies in the prism over the plane's boundary, widened by the tolerance.
fn in_prism(pl: &CutPlane, p_ct: &Point3<f64>, tol: f64) -> bool {
    let uv = pl.uv(p_ct);
    pl.contains_uv(&uv) || pl.distance_to_boundary(&uv) <= tol
}

/// Evaluates every plane of `bone`.
pub fn evaluate_bone(bone: &VoxelBone, params: &EvalParams) -> BoneReport {
    let planes: Vec<&CutPlane> = bone.maps().iter().map(DexelMap::plane).collect();
    let grid = bone.grid();
    let voxel_mm3 = (grid.voxel_m() * 1e3).powi(3);
    let tol = params.outside_tolerance_m;
    let mut outside_total = 0u64;
    let mut removed = 0u64;
    grid.for_each_removed(|i, j, k| {
        removed += 1;
        let p = Point3::from(grid.centre_ct(i, j, k));
        if allowed(&planes, &p, tol) {
            return;
        }
        outside_total += 1;
    });
    let planes = bone
        .maps()
        .iter()
        .map(|map| evaluate_plane(bone, map, params))
        .collect();
    BoneReport {
        bone: bone.name().to_owned(),
        removed_mm3: removed as f64 * voxel_mm3,
        removed_outside_mm3: outside_total as f64 * voxel_mm3,
        planes,
    }
}

/// Evaluates one plane's height map on `bone`.
pub fn evaluate_plane(bone: &VoxelBone, map: &DexelMap, params: &EvalParams) -> PlaneReport {
    let (nu, nv) = map.dims();
    let plane = map.plane();
    let cell_mm2 = (map.spacing_m() * 1e3).powi(2);
    let cell_m2 = map.spacing_m().powi(2);
    let mut beyond_m3 = 0.0;
    let mut planned = 0usize;
    let mut uncut = 0usize;
    let mut centroid_uv = Vector3::zeros();
    let mut pts: Vec<Vector3<f64>> = Vec::new();
    let mut max_overcut: f64 = 0.0;
    let step = 0.5 * bone.grid().voxel_m();
    // Bone beyond this plane is still allowed where another plane allows it (near the edges
    // the planes meet at).
    let others: Vec<&CutPlane> = bone
        .maps()
        .iter()
        .filter(|m| !std::ptr::eq(*m, map))
        .map(DexelMap::plane)
        .collect();
    // Below the top of the map's band: the tool was there.
    let reached = map.band_m() * (1.0 - 1e-6);
    let forbidden = |p: &Point3<f64>| {
        bone.grid().initial_distance(p) < 0.0 && !allowed(&others, p, params.outside_tolerance_m)
    };
    for j in 0..nv {
        for i in 0..nu {
            let f = map.flags(i, j);
            if f & INSIDE == 0 {
                continue;
            }
            let uv = map.cell_uv(i, j);
            let low = map.lowest_m(i, j);
            if low < -params.outside_tolerance_m.min(max_overcut)
                && let Some(depth) = deepest_removed_bone(&forbidden, plane, uv.x, uv.y, low, step)
            {
                // Near an edge where planes meet, bone removed beyond this plane may lie just
                // beyond the neighbour's allowed region: the overcut is how far the point is
                // beyond the nearest plane whose prism holds it, not its depth below this one.
                let p = plane.from_plane(&Vector3::new(uv.x, uv.y, -depth));
                let depth = others
                    .iter()
                    .filter(|q| in_prism(q, &p, params.outside_tolerance_m))
                    .map(|q| -q.height(&p))
                    .fold(depth, f64::min)
                    .max(0.0);
                max_overcut = max_overcut.max(depth);
                beyond_m3 += (depth - params.outside_tolerance_m).max(0.0) * cell_m2;
            }
            if f & BONE == 0 {
                continue;
            }
            planned += 1;
            centroid_uv += Vector3::new(uv.x, uv.y, 0.0);
            let surface = Vector3::new(uv.x, uv.y, low);
            if low > params.uncut_tolerance_m {
                uncut += 1;
            }
            // Every cell the tool reached is a sample of the cut surface, however far from the
            // plan: a cut 0.8 mm proud is measured as 0.8 mm, not "not measured". The robust
            // fit below drops the cells the tool only grazed (corners it could not reach).
            if low < reached
                && !belongs_to_another(
                    &others,
                    &plane.from_plane(&surface),
                    low,
                    params.outside_tolerance_m,
                )
            {
                pts.push(surface);
            }
        }
    }
    let mut report = PlaneReport {
        bone: bone.name().to_owned(),
        name: plane.name.clone(),
        position_error_mm: None,
        orientation_error_deg: None,
        flatness_mm: None,
        max_overcut_mm: max_overcut * 1e3,
        uncut_fraction: (planned > 0).then(|| uncut as f64 / planned as f64),
        removed_outside_mm3: beyond_m3 * 1e9,
        offset_mm: None,
        rms_deviation_mm: None,
        planned_area_mm2: planned as f64 * cell_mm2,
        samples: pts.len(),
    };
    let pts = trim_to_plane(pts);
    if let Some(fit) = fit_plane(&pts) {
        let c = centroid_uv / planned as f64;
        // Height of the fitted plane over the planned area's centroid.
        let offset = fit.centroid.z
            - (fit.normal.x * (c.x - fit.centroid.x) + fit.normal.y * (c.y - fit.centroid.y))
                / fit.normal.z;
        let (mut lo, mut hi, mut ss) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for p in &pts {
            let r = fit.normal.dot(&(p - fit.centroid));
            lo = lo.min(r);
            hi = hi.max(r);
            ss += p.z * p.z;
        }
        report.offset_mm = Some(offset * 1e3);
        report.position_error_mm = Some(offset.abs() * 1e3);
        report.orientation_error_deg = Some(fit.normal.z.clamp(-1.0, 1.0).acos().to_degrees());
        report.flatness_mm = Some((hi - lo) * 1e3);
        report.rms_deviation_mm = Some((ss / pts.len() as f64).sqrt() * 1e3);
    }
    report
}

/// Depth below the plane of the deepest bone the tool removed that no plane allowed, on the
/// line at (u, v) whose lowest tool point was `low` (< 0): the first such point met going up
/// from `low`, found in steps of `step` and refined by bisection.
fn deepest_removed_bone(
    forbidden: &impl Fn(&Point3<f64>) -> bool,
    plane: &CutPlane,
    u: f64,
    v: f64,
    low: f64,
    step: f64,
) -> Option<f64> {
    let bone_at = |h: f64| forbidden(&plane.from_plane(&Vector3::new(u, v, h)));
    if bone_at(low) {
        return Some(-low);
    }
    let mut below = low;
    let mut h = low;
    while h < 0.0 {
        h = (h + step).min(0.0);
        if bone_at(h) {
            let mut above = h;
            for _ in 0..12 {
                let mid = 0.5 * (below + above);
                if bone_at(mid) {
                    above = mid;
                } else {
                    below = mid;
                }
            }
            return Some(-above);
        }
        below = h;
    }
    None
}

/// The samples of one flat cut: a least-squares plane, then the samples farther from it than
/// three robust σ (1.4826 × the median absolute residual, at least 0.1 mm) dropped and the
/// plane fitted again, three times. What goes: the cells the tool only grazed (corners and
/// edges the burr cannot reach, a neighbour's surface), which would tilt the fit; what stays:
/// the machined floor, wherever it is.
fn trim_to_plane(mut pts: Vec<Vector3<f64>>) -> Vec<Vector3<f64>> {
    for _ in 0..3 {
        let Some(fit) = fit_plane(&pts) else {
            return pts;
        };
        let mut r: Vec<f64> = pts
            .iter()
            .map(|p| fit.normal.dot(&(p - fit.centroid)).abs())
            .collect();
        let mid = r.len() / 2;
        let (_, median, _) = r.select_nth_unstable_by(mid, f64::total_cmp);
        let limit = (3.0 * 1.4826 * *median).max(0.1e-3);
        let before = pts.len();
        pts.retain(|p| fit.normal.dot(&(p - fit.centroid)).abs() <= limit);
        if pts.len() == before {
            break;
        }
    }
    pts
}

/// A least-squares plane in plane coordinates (u, v, height).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFit {
    /// Centroid of the points.
    pub centroid: Vector3<f64>,
    /// Unit normal, oriented like the planned normal (positive height component).
    pub normal: Vector3<f64>,
}

/// Total least-squares plane through `pts`; `None` for fewer than 3 points or a degenerate set.
pub fn fit_plane(pts: &[Vector3<f64>]) -> Option<PlaneFit> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let centroid = pts.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in pts {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let (imin, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut normal: Vector3<f64> = eig.eigenvectors.column(imin).into_owned();
    if normal.z < 0.0 {
        normal = -normal;
    }
    (normal.z > 1e-6 && normal.iter().all(|v| v.is_finite()))
        .then_some(PlaneFit { centroid, normal })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_a_tilted_plane() {
        let tilt = 0.5f64.to_radians();
        let pts: Vec<_> = (0..400)
            .map(|k| {
                let (u, v) = (f64::from(k % 20) * 1e-3, f64::from(k / 20) * 1e-3);
                Vector3::new(u, v, 0.3e-3 + u * tilt.tan())
            })
            .collect();
        let fit = fit_plane(&pts).unwrap();
        assert!((fit.normal.z.acos() - tilt).abs() < 1e-9);
        assert!(fit_plane(&pts[..2]).is_none());
    }
}
