//! The plan file (TOML, millimetres and degrees) and the registration result file (JSON), read
//! into SI types. Field-level checks live in `validate.rs`; this module maps the text to
//! values and keeps each field's line for messages.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use toml::Spanned;

use super::{Plan, PlanError, validate};

/// The plan file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct PlanToml {
    pub bone: Spanned<String>,
    pub model: Spanned<String>,
    #[serde(default)]
    pub registration_models: Vec<Spanned<String>>,
    pub default_robot_from_ct_mm: Option<Spanned<[[f64; 4]; 4]>>,
    pub tool: Spanned<ToolToml>,
    pub cutting: Option<Spanned<CuttingToml>>,
    #[serde(default)]
    pub planes: Vec<Spanned<PlaneToml>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ToolToml {
    pub kind: Option<Spanned<String>>,
    pub radius_mm: Spanned<f64>,
    pub length_mm: Option<Spanned<f64>>,
    pub tcp_offset_mm: Spanned<[f64; 3]>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CuttingToml {
    pub layer_thickness_mm: Option<Spanned<f64>>,
    #[serde(default)]
    pub force_layer_thickness: bool,
    pub rough_stepover_mm: Option<Spanned<f64>>,
    pub finish_stepover_mm: Option<Spanned<f64>>,
    pub feed_mm_s: Option<Spanned<f64>>,
    pub plunge_feed_mm_s: Option<Spanned<f64>>,
    pub rapid_mm_s: Option<Spanned<f64>>,
    pub acceleration_mm_s2: Option<Spanned<f64>>,
    pub clearance_mm: Option<Spanned<f64>>,
    pub approach_mm: Option<Spanned<f64>>,
    pub margin_mm: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct PlaneToml {
    pub name: Spanned<String>,
    pub kind: Option<Spanned<String>>,
    pub point_mm: Spanned<[f64; 3]>,
    pub normal: Spanned<[f64; 3]>,
    pub polygon_mm: Spanned<Vec<[f64; 3]>>,
    pub tool_axis: Option<Spanned<[f64; 3]>>,
    pub tool_spin_deg: Option<Spanned<f64>>,
    pub raster_angle_deg: Option<Spanned<f64>>,
    pub chamfer_angle_deg: Option<Spanned<f64>>,
}

pub(super) fn load(path: &Path) -> Result<Plan, PlanError> {
    let text = std::fs::read_to_string(path).map_err(|e| PlanError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    parse(&text, path)
}

pub(super) fn parse(text: &str, path: &Path) -> Result<Plan, PlanError> {
    let raw: PlanToml = toml::from_str(text).map_err(|e| PlanError::Syntax {
        path: path.to_path_buf(),
        line: e.span().map_or(0, |s| line_of(text, s.start)),
        message: e.message().to_string(),
    })?;
    validate::build(raw, &validate::Ctx { path, text })
}

/// 1-based line of a byte offset.
pub(super) fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// A 4×4 row-major rigid transform in millimetres → isometry in metres. Refuses matrices that
/// are not rigid (rotation orthonormal to 1e-6, determinant +1, last row `0 0 0 1`) or not
/// finite.
pub fn matrix_mm_to_isometry(m: &[[f64; 4]; 4]) -> Result<Isometry3<f64>, String> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err("non-finite entry".into());
    }
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    let e = (r.transpose() * r - Matrix3::identity()).abs().max();
    if e > 1e-6 || r.determinant() < 0.0 {
        return Err(format!(
            "rotation block is not a rotation (|RᵀR − I| = {e:.1e}, det = {:.6})",
            r.determinant()
        ));
    }
    let last = m[3];
    if last[0].abs() > 1e-9
        || last[1].abs() > 1e-9
        || last[2].abs() > 1e-9
        || (last[3] - 1.0).abs() > 1e-9
    {
        return Err(format!("last row must be [0, 0, 0, 1], found {last:?}"));
    }
    let rot = UnitQuaternion::from_matrix_eps(&r, 1e-15, 100, UnitQuaternion::identity());
    let t = Vector3::new(m[0][3], m[1][3], m[2][3]) / 1000.0;
    Ok(Isometry3::from_parts(Translation3::from(t), rot))
}

/// Reads `robot_from_ct` from a `tka-register` result: its `"robot_from_ct"` when present
/// (`tka-register --robot-from-data` composes the tracker's calibration into it), else its
/// `"data_from_model"` (4×4, row-major, mm), which maps the model (CT) into the data frame —
/// the robot frame when the digitizer is calibrated to the robot base.
pub fn read_registration(path: &Path) -> Result<Isometry3<f64>, PlanError> {
    let text = std::fs::read_to_string(path).map_err(|e| PlanError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| PlanError::Syntax {
        path: path.to_path_buf(),
        line: e.line(),
        message: e.to_string(),
    })?;
    // `robot_from_ct` carries the tracker's calibration when there is one; results written
    // before it existed have only `data_from_model` (the data frame is then the robot's).
    let name = if v.get("robot_from_ct").is_some() {
        "robot_from_ct"
    } else {
        "data_from_model"
    };
    let field = |message: String| PlanError::Field {
        path: path.to_path_buf(),
        line: 0,
        field: name.into(),
        message,
    };
    let m = v
        .get(name)
        .ok_or_else(|| field("missing (neither robot_from_ct nor data_from_model)".into()))?;
    let m: [[f64; 4]; 4] = serde_json::from_value(m.clone())
        .map_err(|e| field(format!("expected a 4×4 array of numbers: {e}")))?;
    matrix_mm_to_isometry(&m).map_err(field)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_result_with_a_tracker_calibration_is_read_as_robot_from_ct() {
        let dir = std::env::temp_dir().join(format!("tka-read-reg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("RESULT.json");
        // `tka-register --robot-from-data`: the data (tracker) frame is 500 mm from the robot's.
        let data = "[[1,0,0,10],[0,1,0,20],[0,0,1,30],[0,0,0,1]]";
        let robot = "[[1,0,0,510],[0,1,0,20],[0,0,1,30],[0,0,0,1]]";
        let both = format!(r#"{{"data_from_model": {data}, "robot_from_ct": {robot}}}"#);
        std::fs::write(&path, both).unwrap();
        let t = read_registration(&path).unwrap().translation.vector * 1000.0;
        assert!(
            (t.x - 510.0).abs() < 1e-9,
            "read {t:?}: the tracker frame, not the robot's"
        );
        // An older result without `robot_from_ct`: its data frame is the robot's.
        std::fs::write(&path, format!(r#"{{"data_from_model": {data}}}"#)).unwrap();
        let t = read_registration(&path).unwrap().translation.vector * 1000.0;
        assert!((t.x - 10.0).abs() < 1e-9);
        std::fs::write(&path, "{}").unwrap();
        assert!(read_registration(&path).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn matrix_round_trip_and_refusals() {
        let m = [
            [0.0, 0.0, 1.0, 500.0],
            [1.0, 0.0, 0.0, -20.0],
            [0.0, 1.0, 0.0, 300.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let iso = matrix_mm_to_isometry(&m).unwrap();
        let h = iso.to_homogeneous();
        for i in 0..3 {
            for j in 0..3 {
                assert!((h[(i, j)] - m[i][j]).abs() < 1e-12);
            }
            assert!((h[(i, 3)] * 1000.0 - m[i][3]).abs() < 1e-9);
        }
        let mut bad = m;
        bad[0][0] = 0.5;
        assert!(matrix_mm_to_isometry(&bad).is_err());
        let mut refl = m;
        refl[0][2] = -1.0;
        assert!(matrix_mm_to_isometry(&refl).is_err());
        let mut nan = m;
        nan[1][3] = f64::NAN;
        assert!(matrix_mm_to_isometry(&nan).is_err());
    }

    #[test]
    fn line_numbers() {
        assert_eq!(line_of("a\nb\nc", 0), 1);
        assert_eq!(line_of("a\nb\nc", 2), 2);
        assert_eq!(line_of("a\nb\nc", 4), 3);
    }
}
