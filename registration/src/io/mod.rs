//! Readers (and a few writers) for the files registration works on: bone models (PLY, STL,
//! XYZ/CSV) and point sets (digitized data, landmarks, check points, targets: CSV/XYZ).
//!
//! Files are in **millimetres**; everything returned is in **metres** (SI inside). The readers
//! refuse NaN/Inf, truncated files, non-numeric fields and coordinates whose extent is under one
//! unit (metres written where millimetres were expected), naming the file, line and field.
//!
//! Formats by extension (case-insensitive): `.ply`, `.stl`, `.csv`, and `.xyz`/`.txt`/`.pts`
//! (whitespace- or comma-separated). The PLY vertex property `region` (`uchar`) carries the
//! accessibility labels of the simulator's bones (see [`Model::regions`]).

mod ply;
mod ply_fast;
mod points;
mod stl;

use crate::Error;
use nalgebra::{Point3, Vector3};
use std::path::Path;

pub use ply::{PlyEncoding, write_ply};
pub use points::{write_points_csv, write_points_csv_mm};
/// Result files are written atomically by the wire crate's writer, which the controller uses too.
pub use wire::files::{write_atomic, write_atomic_with};

/// Millimetres per metre: the one conversion at the file boundary.
pub const MM_PER_M: f64 = 1000.0;

/// A bone model as read from a file, in metres.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Model {
    /// Vertex (or point) positions, metres, in the file's frame (the CT frame for a model).
    pub points: Vec<Point3<f64>>,
    /// Unit normals per point, when the file has them (PLY `nx ny nz`).
    pub normals: Option<Vec<Vector3<f64>>>,
    /// Triangles as indices into `points`, when the file is a mesh (STL, PLY faces; polygons
    /// are split into fans).
    pub triangles: Option<Vec<[u32; 3]>>,
    /// Per-point region label (PLY vertex property `region`). Tibia: 1 = area A (most
    /// accessible, ~39% of the surface), 2 = B, 3 = C, 4 = D (inaccessible). Femur:
    /// 1 = distal/anterior, 2 = medial/lateral sides and epicondyles (both accessible),
    /// 4 = posterior compartment (not accessible). 0 = unlabelled.
    pub regions: Option<Vec<u8>>,
}

impl Model {
    /// The model cut down to the points labelled with one of `regions` and the triangles all of
    /// whose corners are kept, renumbered: the paper's **reduced model** (section 4.2: the
    /// posterior compartment, which no surgeon can digitize, removed from the femur's model),
    /// so that data near its edge are not pulled onto a surface they were never taken on.
    /// `None` when the model has no region labels or none of its points is in `regions`.
    pub fn restricted_to(&self, regions: &[u8]) -> Option<Model> {
        let labels = self
            .regions
            .as_ref()
            .filter(|l| l.len() == self.points.len())?;
        let mut index = vec![u32::MAX; self.points.len()];
        let mut kept = Vec::new();
        for (i, r) in labels.iter().enumerate() {
            if regions.contains(r) {
                index[i] = kept.len() as u32;
                kept.push(i);
            }
        }
        if kept.is_empty() {
            return None;
        }
        let triangles = self.triangles.as_ref().map(|tris| {
            tris.iter()
                .filter_map(|t| {
                    let m = t.map(|v| index.get(v as usize).copied().unwrap_or(u32::MAX));
                    (!m.contains(&u32::MAX)).then_some(m)
                })
                .collect()
        });
        Some(Model {
            points: pick(&kept, &self.points),
            normals: self.normals.as_deref().map(|n| pick(&kept, n)),
            triangles,
            regions: Some(pick(&kept, labels)),
        })
    }
}

fn pick<T: Copy>(kept: &[usize], v: &[T]) -> Vec<T> {
    kept.iter().map(|&i| v[i]).collect()
}

/// Which reader a path goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Ply,
    Stl,
    Csv,
    Xyz,
}

fn kind_of(path: &Path) -> Result<Kind, Error> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "ply" => Ok(Kind::Ply),
        "stl" => Ok(Kind::Stl),
        "csv" => Ok(Kind::Csv),
        "xyz" | "txt" | "pts" => Ok(Kind::Xyz),
        _ => Err(Error::format(
            path,
            format!("unknown file type '.{ext}': expected .ply, .stl, .csv or .xyz (.txt, .pts)"),
        )),
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, Error> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// The model's points only, the error as its message: the reader the controller's sessions are
/// handed (`controller::app::ReadModel`), so that the loop's crate parses no file format.
pub fn read_model_points(path: &Path) -> Result<Vec<Point3<f64>>, String> {
    read_model(path)
        .map(|m| m.points)
        .map_err(|e| e.to_string())
}

/// Reads a bone model (PLY, STL, CSV or XYZ), millimetres in the file, metres out.
pub fn read_model(path: &Path) -> Result<Model, Error> {
    // A binary STL is welded as it is read, never whole in memory (`stl::read_binary`).
    if matches!(kind_of(path)?, Kind::Stl)
        && let Some(mut model) = stl::read_binary(path)?
    {
        finish_points(path, &mut model.points)?;
        return Ok(model);
    }
    parse_model(path, &read_bytes(path)?)
}

/// [`read_model`] of bytes already read: `path` chooses the format (its extension) and names
/// the file in errors.
pub fn parse_model(path: &Path, bytes: &[u8]) -> Result<Model, Error> {
    let mut model = match kind_of(path)? {
        Kind::Ply => ply::parse(path, bytes)?,
        Kind::Stl => stl::parse(path, bytes)?,
        Kind::Csv => Model {
            points: points::parse(path, bytes, points::Dialect::Csv)?,
            ..Model::default()
        },
        Kind::Xyz => Model {
            points: points::parse(path, bytes, points::Dialect::Xyz)?,
            ..Model::default()
        },
    };
    finish_points(path, &mut model.points)?;
    Ok(model)
}

/// Reads a point set (digitized data, landmarks, check points, targets): CSV or XYZ, or the
/// vertices of a PLY/STL. Millimetres in the file, metres out.
pub fn read_points(path: &Path) -> Result<Vec<Point3<f64>>, Error> {
    parse_points(path, &read_bytes(path)?)
}

/// [`read_points`] of bytes already read: `path` chooses the format and names the file.
pub fn parse_points(path: &Path, bytes: &[u8]) -> Result<Vec<Point3<f64>>, Error> {
    let mut pts = match kind_of(path)? {
        Kind::Csv => points::parse(path, bytes, points::Dialect::Csv)?,
        Kind::Xyz => points::parse(path, bytes, points::Dialect::Xyz)?,
        Kind::Ply => ply::parse(path, bytes)?.points,
        Kind::Stl => stl::parse(path, bytes)?.points,
    };
    finish_points(path, &mut pts)?;
    Ok(pts)
}

/// Refuses empty sets and metre-looking extents; converts millimetres to metres in place.
fn finish_points(path: &Path, pts: &mut [Point3<f64>]) -> Result<(), Error> {
    if pts.is_empty() {
        return Err(Error::format(path, "the file holds no points"));
    }
    let extent = extent(pts);
    let max_abs = pts
        .iter()
        .flat_map(|p| p.coords.iter().copied())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let looks_like_metres = if pts.len() >= 2 && extent > 0.0 {
        extent < 1.0
    } else {
        max_abs < 1.0 && max_abs > 0.0
    };
    if looks_like_metres {
        return Err(Error::LooksLikeMetres {
            path: path.to_path_buf(),
            extent: if pts.len() >= 2 { extent } else { max_abs },
        });
    }
    for p in pts.iter_mut() {
        *p = Point3::from(p.coords / MM_PER_M);
    }
    Ok(())
}

/// Largest side of the axis-aligned bounding box.
pub fn extent(pts: &[Point3<f64>]) -> f64 {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in pts {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    if pts.is_empty() { 0.0 } else { (hi - lo).max() }
}

/// Parses one number of a text format, refusing non-numeric and non-finite values.
pub(crate) fn parse_number(
    path: &Path,
    line: Option<usize>,
    field: &str,
    text: &str,
) -> Result<f64, Error> {
    let t = text.trim();
    let v: f64 = t
        .parse()
        .map_err(|_| Error::parse(path, line, field, format!("not a number: '{t}'")))?;
    if !v.is_finite() {
        return Err(Error::parse(
            path,
            line,
            field,
            format!("not finite: '{t}'"),
        ));
    }
    Ok(v)
}

#[cfg(test)]
mod tests;
