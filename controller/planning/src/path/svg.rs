//! Drawings of a plane's passes (`tka-controller plan --svg DIR`): on the left the boundary
//! polygon and each layer's raster in plane coordinates (roughing layers light, the finishing
//! layer dark), on the right the layer stack from the bone's top down to the plane. Plain SVG
//! text: a handful of polylines needs no plotting library.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::PlanePasses;
use crate::plan::Plane;

const COLOURS: [&str; 6] = [
    "#9ecae1", "#6baed6", "#4292c6", "#2171b5", "#08519c", "#08306b",
];

/// The SVG document of one plane.
pub fn plane_svg(plane: &Plane, passes: &PlanePasses) -> String {
    let mm = 1e3;
    let (mut lo_x, mut lo_y, mut hi_x, mut hi_y) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for p in &plane.polygon {
        lo_x = lo_x.min(p.x * mm);
        hi_x = hi_x.max(p.x * mm);
        lo_y = lo_y.min(p.y * mm);
        hi_y = hi_y.max(p.y * mm);
    }
    let (w, h) = ((hi_x - lo_x).max(1.0), (hi_y - lo_y).max(1.0));
    let scale = 400.0 / w.max(h);
    let pad = 30.0;
    // Plane coordinates → SVG (y up in the plane, down on screen).
    let x = |u: f64| pad + (u * mm - lo_x) * scale;
    let y = |v: f64| pad + (hi_y - v * mm) * scale;
    let width = 2.0 * pad + w * scale + 220.0;
    let height = (2.0 * pad + h * scale).max(300.0);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{pad}" y="18">{} — {} layers, plane coordinates (u, v) in mm</text>"#,
        plane.name,
        passes.layers_m.len()
    );
    let n = passes.rasters.len();
    for (k, lines) in passes.rasters.iter().enumerate() {
        let colour = if k + 1 == n {
            "#000000"
        } else {
            COLOURS[k % COLOURS.len()]
        };
        let width = if k + 1 == n { 0.6 } else { 1.5 };
        for (a, b) in lines {
            let _ = writeln!(
                s,
                r#"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="{colour}" stroke-width="{width}"/>"#,
                x(a.x),
                y(a.y),
                x(b.x),
                y(b.y)
            );
        }
    }
    let pts: Vec<String> = plane
        .polygon
        .iter()
        .map(|p| format!("{:.2},{:.2}", x(p.x), y(p.y)))
        .collect();
    let _ = writeln!(
        s,
        r##"<polygon points="{}" fill="none" stroke="#d62728" stroke-width="2"/>"##,
        pts.join(" ")
    );
    // Layer stack.
    let x0 = 2.0 * pad + w * scale + 40.0;
    let top = passes.top_m * mm;
    let bar = 220.0 / top.max(1.0);
    let _ = writeln!(
        s,
        r#"<text x="{x0}" y="{:.1}">layers (mm), top {top:.2}, bone {:.2}</text>"#,
        pad - 8.0,
        passes.bone_height_m * mm
    );
    let mut z = 0.0;
    for (k, t) in passes.layers_m.iter().enumerate() {
        let colour = if k + 1 == n {
            "#000000"
        } else {
            COLOURS[k % COLOURS.len()]
        };
        let _ = writeln!(
            s,
            r#"<rect x="{x0}" y="{:.2}" width="60" height="{:.2}" fill="{colour}" stroke="white"/><text x="{:.0}" y="{:.2}">{:.2}</text>"#,
            pad + z * bar,
            t * mm * bar,
            x0 + 70.0,
            pad + (z + t * mm / 2.0) * bar + 4.0,
            t * mm
        );
        z += t * mm;
    }
    let _ = writeln!(
        s,
        r##"<line x1="{x0}" y1="{:.2}" x2="{:.0}" y2="{:.2}" stroke="#d62728" stroke-width="2"/><text x="{:.0}" y="{:.2}">plane</text>"##,
        pad + z * bar,
        x0 + 60.0,
        pad + z * bar,
        x0 + 110.0,
        pad + z * bar + 4.0
    );
    s.push_str("</svg>\n");
    s
}

/// Writes `DIR/<plane>.svg` for every plane; returns the files.
pub fn write_svgs(
    planes: &[Plane],
    passes: &[PlanePasses],
    dir: &Path,
) -> std::io::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let mut out = Vec::new();
    for pp in passes {
        let Some(plane) = planes.get(pp.plane) else {
            continue;
        };
        let path = dir.join(format!("{}.svg", plane.name));
        wire::files::write_atomic(&path, plane_svg(plane, pp).as_bytes())?;
        out.push(path);
    }
    Ok(out)
}
