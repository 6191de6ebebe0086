//! The JSON files of `tka-register` (public contracts: keep the field names): `INIT.json` and
//! the robot-from-data file it may be given, and `RESULT.json`. Matrices are 4×4, row-major
//! nested arrays, millimetres; angles in degrees; every length field says `_mm`.

use crate::Error;
use crate::geometry::{from_rows_mm, to_rows_mm};
use crate::protocol::{Registration, Timing};
use nalgebra::{Isometry3, Point3};
use serde::Serialize;
use std::path::Path;

/// Orthonormality tolerance for transforms read from files (they are typed or printed with
/// limited digits).
pub const FILE_RIGIDITY_TOLERANCE: f64 = 1e-5;

/// A 4×4 row-major matrix, millimetres.
pub type RowsMm = [[f64; 4]; 4];

fn read_json(path: &Path) -> Result<serde_json::Value, Error> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        source: e,
    })
}

/// Reads the rigid transform stored under `field` (4×4, row-major, mm) of a JSON file.
pub fn read_transform(path: &Path, field: &str) -> Result<Isometry3<f64>, Error> {
    let v = read_json(path)?;
    let m = v.get(field).ok_or_else(|| {
        Error::format(
            path,
            format!("no field \"{field}\" (a 4×4 row-major matrix in mm)"),
        )
    })?;
    let rows: RowsMm = serde_json::from_value(m.clone()).map_err(|e| Error::NotRigid {
        path: path.to_path_buf(),
        field: field.into(),
        reason: format!("not a 4×4 array of numbers ({e})"),
    })?;
    from_rows_mm(&rows, FILE_RIGIDITY_TOLERANCE).map_err(|reason| Error::NotRigid {
        path: path.to_path_buf(),
        field: field.into(),
        reason,
    })
}

/// `INIT.json`: `{"model_from_data": [[..4], ..4]}` (mm).
pub fn read_init(path: &Path) -> Result<Isometry3<f64>, Error> {
    read_transform(path, "model_from_data")
}

/// What [`read_result`] returns: the estimate and where its data sat in the model frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredResult {
    /// `model_from_data`.
    pub model_from_data: Isometry3<f64>,
    /// Data centroid in the model frame, when the file has it.
    pub data_centroid: Option<Point3<f64>>,
}

/// Reads a `RESULT.json` back (for `evaluate`).
pub fn read_result(path: &Path) -> Result<StoredResult, Error> {
    let model_from_data = read_transform(path, "model_from_data")?;
    let v = read_json(path)?;
    let data_centroid = v
        .get("data_centroid_mm")
        .and_then(|c| serde_json::from_value::<[f64; 3]>(c.clone()).ok())
        .map(|c| Point3::new(c[0], c[1], c[2]) / 1000.0);
    Ok(StoredResult {
        model_from_data,
        data_centroid,
    })
}

/// One principal direction of the constraint matrix.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DirectionReport {
    /// Normalised eigenvalue.
    pub eigenvalue: f64,
    /// e.g. `rotation about x`.
    pub name: String,
    /// e.g. `rotation about x 0.95, translation along z 0.23`.
    pub description: String,
    /// Rotation part of the unit eigenvector (rotations scaled by the data radius).
    pub rotation: [f64; 3],
    /// Translation part.
    pub translation: [f64; 3],
}

/// Predicted target registration error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TreReport {
    /// What the targets are: the `--targets` file, or `model vertices`.
    pub targets: String,
    /// Largest over the targets, mm (`null` when a direction is free).
    pub max: Option<f64>,
    /// At the data centroid, mm.
    pub at_data_centroid: Option<f64>,
    /// At each target, mm (only with `--targets`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub at_targets: Vec<Option<f64>>,
}

/// The `"diagnostics"` object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DiagnosticsReport {
    /// Smallest over largest normalised eigenvalue of the 6×6 constraint matrix.
    pub weakest_constraint: f64,
    /// The weakest direction's name.
    pub weakest_direction: String,
    /// Normalised eigenvalues, ascending.
    pub eigenvalues: [f64; 6],
    /// All six directions, weakest first.
    pub directions: Vec<DirectionReport>,
    /// Residual scale σ̂ (point-to-plane), mm.
    pub sigma_mm: Option<f64>,
    /// Standard deviation of the rotation about x, y, z (model frame), degrees.
    pub rotation_sd_deg: [Option<f64>; 3],
    /// Standard deviation of the translation along x, y, z at the data centroid, mm.
    pub translation_sd_mm: [Option<f64>; 3],
    /// Predicted TRE.
    pub predicted_tre_mm: TreReport,
    /// Warnings of this stage.
    pub warnings: Vec<String>,
}

/// The `"landmarks"` object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LandmarksReport {
    /// Residual of each landmark after the fit, mm.
    pub residuals_mm: Vec<f64>,
    /// RMS of the residuals (FRE), mm.
    pub fre_mm: f64,
    /// Smallest over largest principal spread (1 = regular tetrahedron, 0 = coplanar).
    pub three_dimensionality: f64,
    /// RMS spreads along the principal axes, mm.
    pub spreads_mm: [f64; 3],
    /// Localisation error estimated from the residuals, mm.
    pub fle_estimate_mm: f64,
    /// Fitzpatrick's predicted TRE of the landmark fit alone, mm.
    pub predicted_tre_mm: TreReport,
    /// Warnings of this stage.
    pub warnings: Vec<String>,
}

/// A verification point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckPointReport {
    /// Index in the `--check-points` file.
    pub index: usize,
    /// Distance to the model surface after registration, mm.
    pub distance_mm: f64,
}

/// `"timing_ms"`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimingReport {
    /// Everything from reading the files to the diagnostics.
    pub total: f64,
    /// Reading the files.
    pub load: f64,
    /// Building the kd-tree(s) and normals.
    pub surface: f64,
    /// Landmark fit.
    pub preregistration: f64,
    /// First ICP.
    pub icp: f64,
    /// Restarts.
    pub restarts: f64,
    /// Outlier elimination and registration again.
    pub outliers: f64,
    /// The envelope stage (points lifted by a layer).
    pub envelope: f64,
    /// Constraint analysis and predicted TRE.
    pub diagnostics: f64,
}

impl TimingReport {
    /// From the protocol's timing plus the file and surface times (seconds).
    pub fn new(t: &Timing, load_s: f64, surface_s: f64, tre_s: f64) -> Self {
        let ms = |s: f64| s * 1000.0;
        TimingReport {
            total: ms(t.total + load_s + surface_s + tre_s),
            load: ms(load_s),
            surface: ms(surface_s),
            preregistration: ms(t.preregistration),
            icp: ms(t.icp),
            restarts: ms(t.restarts),
            outliers: ms(t.outliers),
            envelope: ms(t.envelope),
            diagnostics: ms(t.diagnostics + tre_s),
        }
    }
}

/// `RESULT.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResultReport {
    /// Data coordinates → model coordinates, mm.
    pub model_from_data: RowsMm,
    /// Model coordinates → data coordinates, mm (the inverse).
    pub data_from_model: RowsMm,
    /// CT → robot, mm: `data_from_model`, or `robot_from_data · data_from_model` with
    /// `--robot-from-data`. What `--publish` sends.
    pub robot_from_ct: RowsMm,
    /// RMS distance of the inliers to the model, mm.
    pub rms_mm: f64,
    /// RMS residual of all data at the initial transform, matched to the nearest vertices, mm.
    pub rms_initial_mm: f64,
    /// RMS of all data after ICP and restarts, before outlier elimination, mm.
    pub rms_before_outliers_mm: f64,
    /// ICP iterations over all runs.
    pub iterations: usize,
    /// Perturbation restarts over all registrations.
    pub restarts: usize,
    /// Indices (0-based, in the data file) of the points removed as outliers.
    pub outliers: Vec<usize>,
    /// Number of data points in the final registration (the lifted ones included).
    pub inliers: usize,
    /// Indices (0-based) of the inliers the envelope stage judged lifted off the bone by a
    /// layer (cartilage, soft tissue): in the fit with a weight near zero, not in `rms_mm` nor
    /// in the diagnostics (docs/registration.md, "The envelope stage").
    pub lifted: Vec<usize>,
    /// The envelope stage's estimates (`null` when it was off).
    pub envelope: Option<crate::protocol::EnvelopeSummary>,
    /// Phase timings.
    pub timing_ms: TimingReport,
    /// Constraint analysis.
    pub diagnostics: DiagnosticsReport,
    /// The landmark stage, when used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub landmarks: Option<LandmarksReport>,
    /// Verification points, when given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub check_points: Option<Vec<CheckPointReport>>,
    /// Centroid of the inliers in the model frame, mm (the reference point of `evaluate`).
    pub data_centroid_mm: [f64; 3],
    /// Whether the result may be used to cut (see docs/registration.md).
    pub valid: bool,
    /// `point-to-point` or `point-to-plane`.
    pub metric: crate::icp::Metric,
    /// `vertices` or `triangles`.
    pub matching: crate::surface::Matching,
    /// Seed of the restart directions.
    pub seed: u64,
    /// Input files and sizes.
    pub model: String,
    /// Input data file.
    pub data: String,
    /// Model point count.
    pub model_points: usize,
    /// Data point count.
    pub data_points: usize,
    /// Where the model normals came from.
    pub normals: crate::surface::NormalSource,
    /// All warnings (the failed checks of the verdict among them, prefixed `invalid:`).
    pub warnings: Vec<String>,
    /// The verdict behind `valid`: its failed checks and the evidence (see
    /// [`crate::verdict`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub validity: Option<crate::verdict::Verdict>,
    /// The restart scheme (`paper` or `schedule`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub restart_scheme: Option<crate::restarts::Restarts>,
    /// A quick re-registration's move and bounds (`tka-register reregister`; absent from
    /// `register`'s results).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reregistration: Option<crate::reregister::ReregistrationReport>,
}

fn finite_mm(v: f64) -> Option<f64> {
    v.is_finite().then_some(v * 1000.0)
}

/// Everything `ResultReport::new` needs beyond the registration itself.
#[derive(Debug, Clone)]
pub struct ReportContext<'a> {
    /// Model file name.
    pub model: &'a str,
    /// Data file name.
    pub data: &'a str,
    /// Model points.
    pub model_points: usize,
    /// Where the normals came from.
    pub normals: crate::surface::NormalSource,
    /// Targets of the predicted TRE (model frame) and what they are.
    pub targets: &'a [Point3<f64>],
    /// `model vertices` or the file name.
    pub targets_label: String,
    /// Whether to list the TRE per target.
    pub list_targets: bool,
    /// `robot_from_data`, when a tracker is in between.
    pub robot_from_data: Option<Isometry3<f64>>,
    /// Verification point distances, metres.
    pub check_points: Option<Vec<f64>>,
    /// File and surface times, seconds.
    pub load_s: f64,
    /// Surface build time, seconds.
    pub surface_s: f64,
    /// Whether the result may be used.
    pub valid: bool,
    /// The protocol's options.
    pub options: &'a crate::protocol::Options,
}

impl ResultReport {
    /// Builds the report; also computes the predicted TREs (timed into `diagnostics`).
    pub fn new(r: &Registration, ctx: &ReportContext<'_>) -> ResultReport {
        let t0 = std::time::Instant::now();
        let diag = &r.diagnostics;
        let at_targets: Vec<f64> = match diag.tre_form() {
            Some(f) => ctx.targets.iter().map(|p| f.at(p)).collect(),
            None => vec![f64::INFINITY; ctx.targets.len()],
        };
        let max = at_targets.iter().copied().fold(0.0, f64::max);
        let (rot_sd, tr_sd) = diag.standard_deviations();
        let centre = diag.centre;
        let predicted = TreReport {
            targets: ctx.targets_label.clone(),
            max: finite_mm(max),
            at_data_centroid: finite_mm(diag.predicted_tre(&centre)),
            at_targets: if ctx.list_targets {
                at_targets.iter().map(|&v| finite_mm(v)).collect()
            } else {
                Vec::new()
            },
        };
        let mut eigenvalues = [0.0; 6];
        for (e, d) in eigenvalues.iter_mut().zip(&diag.directions) {
            *e = d.eigenvalue;
        }
        let diagnostics = DiagnosticsReport {
            weakest_constraint: diag.weakest_constraint,
            weakest_direction: diag.weakest().map(|d| d.name.clone()).unwrap_or_default(),
            eigenvalues,
            directions: diag
                .directions
                .iter()
                .map(|d| DirectionReport {
                    eigenvalue: d.eigenvalue,
                    name: d.name.clone(),
                    description: d.description.clone(),
                    rotation: d.rotation,
                    translation: d.translation,
                })
                .collect(),
            sigma_mm: finite_mm(diag.sigma),
            rotation_sd_deg: rot_sd.map(|v| v.is_finite().then_some(v.to_degrees())),
            translation_sd_mm: tr_sd.map(finite_mm),
            predicted_tre_mm: predicted,
            warnings: diag.warnings(),
        };
        let landmarks = r.preregistration.as_ref().map(|p| {
            let fle = p.fle_estimate();
            let lm_tre: Vec<f64> = ctx
                .targets
                .iter()
                .map(|t| p.predicted_tre(t, fle))
                .collect();
            LandmarksReport {
                residuals_mm: p.residuals.iter().map(|v| v * 1000.0).collect(),
                fre_mm: p.fre * 1000.0,
                three_dimensionality: p.three_dimensionality,
                spreads_mm: p.spreads.map(|v| v * 1000.0),
                fle_estimate_mm: fle * 1000.0,
                predicted_tre_mm: TreReport {
                    targets: ctx.targets_label.clone(),
                    max: finite_mm(lm_tre.iter().copied().fold(0.0, f64::max)),
                    at_data_centroid: finite_mm(p.predicted_tre(&centre, fle)),
                    at_targets: if ctx.list_targets {
                        lm_tre.iter().map(|&v| finite_mm(v)).collect()
                    } else {
                        Vec::new()
                    },
                },
                warnings: p.warnings.clone(),
            }
        });
        let data_from_model = r.model_from_data.inverse();
        let robot_from_ct = ctx
            .robot_from_data
            .map_or(data_from_model, |rd| rd * data_from_model);
        let tre_s = t0.elapsed().as_secs_f64();
        ResultReport {
            model_from_data: to_rows_mm(&r.model_from_data),
            data_from_model: to_rows_mm(&data_from_model),
            robot_from_ct: to_rows_mm(&robot_from_ct),
            rms_mm: r.rms * 1000.0,
            rms_initial_mm: r.rms_initial * 1000.0,
            rms_before_outliers_mm: r.rms_before_outliers * 1000.0,
            iterations: r.iterations,
            restarts: r.restarts,
            outliers: r.outliers.clone(),
            inliers: r.inliers,
            lifted: r.lifted.clone(),
            envelope: r.envelope,
            timing_ms: TimingReport::new(&r.timing, ctx.load_s, ctx.surface_s, tre_s),
            diagnostics,
            landmarks,
            check_points: ctx.check_points.as_ref().map(|d| {
                d.iter()
                    .enumerate()
                    .map(|(index, v)| CheckPointReport {
                        index,
                        distance_mm: v * 1000.0,
                    })
                    .collect()
            }),
            data_centroid_mm: (centre.coords * 1000.0).into(),
            valid: ctx.valid,
            metric: ctx.options.icp.metric,
            matching: ctx.options.icp.matching,
            seed: ctx.options.seed,
            model: ctx.model.to_string(),
            data: ctx.data.to_string(),
            model_points: ctx.model_points,
            data_points: r.distances.len(),
            normals: ctx.normals,
            warnings: r.warnings.clone(),
            validity: None,
            restart_scheme: Some(r.restart_scheme),
            reregistration: None,
        }
    }

    /// Adds the verdict behind `valid` (`validity`: reasons and evidence).
    pub fn with_verdict(mut self, verdict: &crate::verdict::Verdict) -> ResultReport {
        self.valid = verdict.valid;
        self.validity = Some(verdict.clone());
        self
    }

    /// Adds a quick re-registration's `reregistration` object.
    pub fn with_reregistration(
        mut self,
        r: crate::reregister::ReregistrationReport,
    ) -> ResultReport {
        self.reregistration = Some(r);
        self
    }

    /// Writes it, pretty-printed.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::Json {
            path: path.to_path_buf(),
            source: e,
        })?;
        crate::io::write_atomic(path, (text + "\n").as_bytes()).map_err(|e| Error::io(path, e))
    }
}

/// Writes `{"model_from_data": ...}` (an INIT.json).
pub fn write_init(path: &Path, model_from_data: &Isometry3<f64>) -> Result<(), Error> {
    let v = serde_json::json!({ "model_from_data": to_rows_mm(model_from_data) });
    crate::io::write_atomic(path, format!("{v:#}\n").as_bytes()).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("tka-report-{}-{name}", std::process::id()))
    }

    #[test]
    fn init_round_trip_and_refusals() {
        let t = Isometry3::new(Vector3::new(0.01, -0.02, 0.3), Vector3::new(0.1, 0.2, 0.3));
        let p = tmp("init.json");
        write_init(&p, &t).unwrap();
        let back = read_init(&p).unwrap();
        assert!((back.to_homogeneous() - t.to_homogeneous()).abs().max() < 1e-9);
        std::fs::write(
            &p,
            r#"{"model_from_data": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#,
        )
        .unwrap();
        let e = read_init(&p).unwrap_err().to_string();
        assert!(
            e.contains("model_from_data") && e.contains("orthonormal"),
            "{e}"
        );
        std::fs::write(&p, r#"{"model_from_data": [[1,0,0],[0,1,0]]}"#).unwrap();
        assert!(read_init(&p).unwrap_err().to_string().contains("4×4"));
        std::fs::write(&p, r#"{"model_from_data": [[1,0,0,0],"#).unwrap();
        assert!(matches!(read_init(&p), Err(Error::Json { .. })));
        std::fs::write(&p, r#"{"other": 1}"#).unwrap();
        assert!(read_init(&p).unwrap_err().to_string().contains("no field"));
        let _ = std::fs::remove_file(&p);
    }
}
