//! Point lists: CSV (through the `csv` crate: quoting, trimming, `#` comments) and XYZ
//! (whitespace- or comma-separated numbers, one point a line, `#` comments).
//!
//! Both take an optional header as the first non-comment line. With a header the columns named
//! `x`, `y`, `z` (also `x_mm`, `x (mm)`, `x [mm]`, any case) are used and other columns are
//! ignored; without one every line must hold exactly three numbers.

use super::parse_number;
use crate::Error;
use nalgebra::Point3;
use std::io::Write;
use std::path::Path;

/// The two text dialects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Dialect {
    /// Comma-separated, quoting allowed.
    Csv,
    /// Whitespace (or comma) separated.
    Xyz,
}

const AXES: [&str; 3] = ["x", "y", "z"];

/// Maps a header to the column indices of x, y, z, or `None` when the line is data.
fn header_columns(path: &Path, line: usize, fields: &[&str]) -> Result<Option<[usize; 3]>, Error> {
    let numeric = fields.iter().any(|f| f.trim().parse::<f64>().is_ok());
    if numeric {
        return Ok(None);
    }
    let norm = |s: &str| {
        let s = s.trim().trim_matches('"').to_ascii_lowercase();
        s.trim_end_matches("(mm)")
            .trim_end_matches("[mm]")
            .trim_end_matches("_mm")
            .trim()
            .to_string()
    };
    let names: Vec<String> = fields.iter().map(|f| norm(f)).collect();
    let mut cols = [0usize; 3];
    for (k, axis) in AXES.iter().enumerate() {
        cols[k] = names.iter().position(|n| n == axis).ok_or_else(|| {
            Error::parse(
                path,
                Some(line),
                "header",
                format!(
                    "no column named '{axis}' (header: {}); expected x,y,z",
                    fields.join(",")
                ),
            )
        })?;
    }
    Ok(Some(cols))
}

/// Turns one record into a point (millimetres, as in the file).
fn record_point(
    path: &Path,
    line: usize,
    fields: &[&str],
    cols: Option<[usize; 3]>,
) -> Result<Point3<f64>, Error> {
    let idx = match cols {
        Some(c) => c,
        None => {
            if fields.len() != 3 {
                return Err(Error::parse(
                    path,
                    Some(line),
                    "record",
                    format!(
                        "expected 3 fields (x, y, z), found {}: '{}'",
                        fields.len(),
                        fields.join(",")
                    ),
                ));
            }
            [0, 1, 2]
        }
    };
    let mut v = [0.0; 3];
    for k in 0..3 {
        let text = fields.get(idx[k]).ok_or_else(|| {
            Error::parse(
                path,
                Some(line),
                AXES[k],
                format!("missing (only {} fields)", fields.len()),
            )
        })?;
        v[k] = parse_number(path, Some(line), AXES[k], text)?;
    }
    Ok(Point3::new(v[0], v[1], v[2]))
}

/// Parses a point list; coordinates stay in file units (millimetres).
pub(super) fn parse(
    path: &Path,
    bytes: &[u8],
    dialect: Dialect,
) -> Result<Vec<Point3<f64>>, Error> {
    match dialect {
        Dialect::Csv => parse_csv(path, bytes),
        Dialect::Xyz => parse_xyz(path, bytes),
    }
}

fn parse_csv(path: &Path, bytes: &[u8]) -> Result<Vec<Point3<f64>>, Error> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .comment(Some(b'#'))
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let mut out = Vec::new();
    let mut cols = None;
    let mut first = true;
    let mut record = csv::StringRecord::new();
    loop {
        match rdr.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                let line = e.position().map(|p| p.line() as usize);
                return Err(Error::parse(path, line, "record", e.to_string()));
            }
        }
        let line = record.position().map_or(0, |p| p.line() as usize);
        // A trailing `# comment` ends the record.
        let mut fields: Vec<&str> = Vec::with_capacity(record.len());
        for f in record.iter() {
            if let Some(cut) = f.find('#') {
                let kept = f[..cut].trim();
                if !kept.is_empty() {
                    fields.push(kept);
                }
                break;
            }
            fields.push(f);
        }
        if fields.iter().all(|f| f.is_empty()) {
            continue;
        }
        if first {
            first = false;
            if let Some(c) = header_columns(path, line, &fields)? {
                cols = Some(c);
                continue;
            }
        }
        out.push(record_point(path, line, &fields, cols)?);
    }
    Ok(out)
}

fn parse_xyz(path: &Path, bytes: &[u8]) -> Result<Vec<Point3<f64>>, Error> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| Error::format(path, format!("not a text file ({e})")))?;
    let mut out = Vec::new();
    let mut cols = None;
    let mut first = true;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let content = raw.split('#').next().unwrap_or("");
        let fields: Vec<&str> = content
            .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        if fields.is_empty() {
            continue;
        }
        if first {
            first = false;
            if let Some(c) = header_columns(path, line, &fields)? {
                cols = Some(c);
                continue;
            }
        }
        out.push(record_point(path, line, &fields, cols)?);
    }
    Ok(out)
}

/// Writes points (metres in, millimetres out, six decimals: 1 nm) as `x,y,z` CSV with a
/// header, atomically: what `tka-register` and its synthetic and digitized cases read.
pub fn write_points_csv(path: &Path, points: &[Point3<f64>]) -> Result<(), Error> {
    write_points_csv_mm(path, points, 6).map_err(|e| Error::io(path, e))
}

/// The workspace's one point-list CSV writer: `x,y,z` with a header, then one point a line in
/// millimetres (metres in) with `decimals` places, written atomically
/// ([`super::write_atomic_with`]). The bare I/O error, so that each crate's caller wraps it
/// with the path in its own error type.
pub fn write_points_csv_mm<'p>(
    path: &Path,
    points: impl IntoIterator<Item = &'p Point3<f64>>,
    decimals: usize,
) -> std::io::Result<()> {
    super::write_atomic_with(path, |f| {
        writeln!(f, "x,y,z")?;
        for p in points {
            let mm = p.coords * super::MM_PER_M;
            writeln!(
                f,
                "{:.*},{:.*},{:.*}",
                decimals, mm.x, decimals, mm.y, decimals, mm.z
            )?;
        }
        Ok(())
    })
}
