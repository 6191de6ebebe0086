//! The digitizer's files: the pose it is given (`POSE.json`) and the case it writes — the CSV
//! files `tka-register` reads (millimetres, `x,y,z` with a header) and `truth.json`.

use std::io::Write;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{CHI3_95, DigitizedCase, DigitizerConfig};
use crate::bone::BoneError;

const MM: f64 = 1e3;

#[derive(Deserialize)]
struct PoseFile {
    robot_from_ct: [[f64; 4]; 4],
}

/// Reads `{"robot_from_ct": [[4×4, row-major, millimetres]]}` (other fields are ignored, so a
/// `truth.json` serves too) and checks that it is a rigid transform.
pub fn read_pose(path: &Path) -> Result<Isometry3<f64>, BoneError> {
    let text = std::fs::read_to_string(path).map_err(|e| BoneError::io(path, e))?;
    let parse = |message: String| BoneError::Parse {
        path: path.to_path_buf(),
        message,
    };
    let pose: PoseFile = serde_json::from_str(&text).map_err(|e| parse(e.to_string()))?;
    let m = pose.robot_from_ct;
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err(parse(
            "field robot_from_ct: a value is not a finite number".into(),
        ));
    }
    let last = m[3];
    if last[0].abs() > 1e-9
        || last[1].abs() > 1e-9
        || last[2].abs() > 1e-9
        || (last[3] - 1.0).abs() > 1e-9
    {
        return Err(parse(format!(
            "field robot_from_ct: the last row is {last:?}, not [0, 0, 0, 1]"
        )));
    }
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > 1e-6 || r.determinant() < 0.0 {
        return Err(parse(format!(
            "field robot_from_ct: the 3×3 block is not a rotation (|RᵀR − I| = {err:.1e}, det = {:.6})",
            r.determinant()
        )));
    }
    let t = Vector3::new(m[0][3], m[1][3], m[2][3]) / MM;
    Ok(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_matrix(&r),
    ))
}

/// A transform as the 4×4 row-major matrix in millimetres used by the JSON files.
pub fn matrix_mm(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let mut h: Matrix4<f64> = t.to_homogeneous();
    for i in 0..3 {
        h[(i, 3)] *= MM;
    }
    std::array::from_fn(|i| std::array::from_fn(|j| h[(i, j)]))
}

fn mm(p: &Point3<f64>) -> [f64; 3] {
    [p.x * MM, p.y * MM, p.z * MM]
}

#[derive(Serialize)]
struct Landmark<'a> {
    name: &'a str,
    model_ct_mm: [f64; 3],
    touched_ct_mm: [f64; 3],
    data_robot_mm: [f64; 3],
    picking_error_mm: f64,
}

#[derive(Serialize)]
struct Digitizer {
    seed: u64,
    points: usize,
    regions: Vec<u8>,
    noise_mm_95: f64,
    sigma_mm: f64,
    outlier_fraction: f64,
    outlier_offset_mm: [f64; 2],
    landmark_error_mm: f64,
    pattern: super::Pattern,
    #[serde(skip_serializing_if = "Option::is_none")]
    cartilage_fraction: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    cartilage_offset_mm: Option<[f64; 2]>,
}

#[derive(Serialize)]
struct Truth<'a> {
    bone: &'a str,
    units: &'a str,
    robot_from_ct: [[f64; 4]; 4],
    /// The registration's names for the same pair of transforms.
    data_from_model: [[f64; 4]; 4],
    model_from_data: [[f64; 4]; 4],
    fiducials_ct_mm: Vec<[f64; 3]>,
    fiducials_robot_mm: Vec<[f64; 3]>,
    fiducial_centroid_ct_mm: [f64; 3],
    fiducial_centroid_robot_mm: [f64; 3],
    landmarks: Vec<Landmark<'a>>,
    outlier_indices: &'a [usize],
    /// Only with cartilage on (files without it stay as they were).
    #[serde(skip_serializing_if = "Option::is_none")]
    cartilage_indices: Option<&'a [usize]>,
    point_regions: &'a [u8],
    surface_ct_mm: Vec<[f64; 3]>,
    digitizer: Digitizer,
}

/// `x,y,z` millimetres with six decimals, as `tka-register synthetic` writes them.
fn write_csv<'p>(
    path: &Path,
    points: impl Iterator<Item = &'p Point3<f64>>,
) -> Result<(), BoneError> {
    registration::io::write_points_csv_mm(path, points, 6).map_err(|e| BoneError::io(path, e))
}

/// Writes `dir/data.csv` (the points, robot frame), `dir/data_landmarks.csv` (the touched
/// landmarks, robot frame), `dir/model_landmarks.csv` (the planned landmarks, CT frame) — all
/// millimetres, `x,y,z` with a header, as `tka-register register --model M --data D
/// --model-landmarks LM --data-landmarks LD` reads them —, `dir/fiducials.csv` (the fiducials,
/// CT frame: targets for `tka-register evaluate --targets`) and `dir/truth.json`.
pub fn write_case(
    dir: &Path,
    case: &DigitizedCase,
    config: &DigitizerConfig,
) -> Result<(), BoneError> {
    std::fs::create_dir_all(dir).map_err(|e| BoneError::io(dir, e))?;
    write_csv(&dir.join("data.csv"), case.points_robot_m.iter())?;
    write_csv(
        &dir.join("data_landmarks.csv"),
        case.landmarks.iter().map(|l| &l.data_robot_m),
    )?;
    write_csv(
        &dir.join("model_landmarks.csv"),
        case.landmarks.iter().map(|l| &l.model_ct_m),
    )?;
    write_csv(&dir.join("fiducials.csv"), case.fiducials_ct_m.iter())?;

    let fid_robot = case.fiducials_robot_m();
    let centroid =
        |f: &[Point3<f64>; 5]| Point3::from(f.iter().map(|p| p.coords).sum::<Vector3<f64>>() / 5.0);
    let truth = Truth {
        bone: case.bone.name(),
        units: "mm",
        robot_from_ct: matrix_mm(&case.robot_from_ct),
        data_from_model: matrix_mm(&case.robot_from_ct),
        model_from_data: matrix_mm(&case.robot_from_ct.inverse()),
        fiducials_ct_mm: case.fiducials_ct_m.iter().map(mm).collect(),
        fiducials_robot_mm: fid_robot.iter().map(mm).collect(),
        fiducial_centroid_ct_mm: mm(&centroid(&case.fiducials_ct_m)),
        fiducial_centroid_robot_mm: mm(&centroid(&fid_robot)),
        landmarks: case
            .landmarks
            .iter()
            .map(|l| Landmark {
                name: l.name,
                model_ct_mm: mm(&l.model_ct_m),
                touched_ct_mm: mm(&l.touched_ct_m),
                data_robot_mm: mm(&l.data_robot_m),
                picking_error_mm: (l.touched_ct_m - l.model_ct_m).norm() * MM,
            })
            .collect(),
        outlier_indices: &case.outliers,
        cartilage_indices: config.cartilage.is_on().then_some(&case.cartilage[..]),
        point_regions: &case.point_regions,
        surface_ct_mm: case.surface_ct_m.iter().map(mm).collect(),
        digitizer: Digitizer {
            seed: config.seed,
            points: config.points,
            regions: config.regions_for(case.bone),
            noise_mm_95: config.noise_95_m * MM,
            sigma_mm: config.noise_95_m * MM / CHI3_95,
            outlier_fraction: config.outlier_fraction,
            outlier_offset_mm: [
                config.outlier_offset_m.0 * MM,
                config.outlier_offset_m.1 * MM,
            ],
            landmark_error_mm: config.landmark_error_m * MM,
            pattern: config.pattern,
            cartilage_fraction: config
                .cartilage
                .is_on()
                .then_some(config.cartilage.fraction),
            cartilage_offset_mm: config.cartilage.is_on().then_some([
                config.cartilage.offset_m.0 * MM,
                config.cartilage.offset_m.1 * MM,
            ]),
        },
    };
    let path = dir.join("truth.json");
    registration::io::write_atomic_with(&path, |out| {
        serde_json::to_writer_pretty(&mut *out, &truth)?;
        writeln!(out)
    })
    .map_err(|e| BoneError::io(&path, e))
}
