//! The basin experiment's case set: simulated digitizations of the anatomical bones and far
//! starts around their true registration, written as files anyone can rerun (`scripts/peers`
//! does, with other libraries).
//!
//! Layout of `OUT/` (all lengths in millimetres, transforms 4×4 row-major nested arrays,
//! `model_from_data` mapping data (robot frame) coordinates into the model (CT) frame):
//!
//! - `models/BONE.stl` (or `.ply`): a copy of the model registered to, shared by the cases;
//! - `data/BONE-POINTS-dNN.csv`: one digitization, `x,y,z` with a header, robot frame;
//! - `cases.json`, [`CASES_FORMAT`]: `success` (the thresholds and how errors are measured),
//!   `models` (per bone: `file`, `targets_ct_mm`, `target_names`), `data_sets` (`id`, `bone`,
//!   `points`, `seed`, `file`, `truth_model_from_data`, `outlier_indices`,
//!   `cartilage_indices`) and `cases` (`id`, `bone`, `model`, `data`, `data_set`, `angle_deg`,
//!   `offset_mm`, `start_model_from_data`, `truth_model_from_data`, `success` — the same
//!   thresholds and targets per case, so that one case can be scored alone).
//!
//! A start is the truth rotated by `angle_deg` about a random axis through the data centroid
//! (model frame), then translated by `offset_mm` in a random direction. The axis and the
//! direction are drawn once per data set and start index and reused for every angle and offset,
//! so the success rate against the angle follows the same rays (a paired design).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, UnitSphere};
use serde::{Deserialize, Serialize};

use crate::bone::{Anatomy, Bone, Side};
use crate::digitizer::{Cartilage, Digitizer, DigitizerConfig, plan_placement};
use crate::error::Error;

/// `format` of `cases.json`.
pub const CASES_FORMAT: &str = "tka-basin-cases/1";

/// Which of the bundled model files the cases register to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ModelFile {
    /// The surface mesh (`data/bones/BONE.stl`).
    Stl,
    /// The CT slice model: contour points with normals (`data/bones/BONE.ply`).
    Ply,
}

impl ModelFile {
    fn ext(self) -> &'static str {
        match self {
            ModelFile::Stl => "stl",
            ModelFile::Ply => "ply",
        }
    }
}

/// What the case set holds.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseConfig {
    /// Bones.
    pub bones: Vec<Bone>,
    /// Points per digitization.
    pub points: Vec<usize>,
    /// Digitizations per bone and point count.
    pub data_sets: usize,
    /// Starts per digitization, angle and offset.
    pub starts: usize,
    /// Start angles, degrees.
    pub angles_deg: Vec<f64>,
    /// Start offsets, mm.
    pub offsets_mm: Vec<f64>,
    /// Digitizer noise (95% of 3D errors below it), mm.
    pub noise_mm: f64,
    /// Share of gross outliers.
    pub outliers: f64,
    /// Gross outliers' distance off the bone, mm (min, max).
    pub outlier_mm: (f64, f64),
    /// Share of the articular points that are cartilage-like outliers.
    pub cartilage: f64,
    /// Their offset, mm (min, max).
    pub cartilage_mm: (f64, f64),
    /// Seed of everything.
    pub seed: u64,
    /// Model file registered to.
    pub model: ModelFile,
    /// Where the bundled models are (`data/bones`).
    pub bones_dir: PathBuf,
    /// Where the plans are (`data/plans`): placement and targets.
    pub plans_dir: PathBuf,
}

impl Default for CaseConfig {
    /// Femur and tibia, 100 and 200 points, 20 digitizations with 2 starts each, angles
    /// 0–60°, offsets 5 and 15 mm, 0.3 mm noise, 10% outliers 2–6 mm, 30% of the articular
    /// points 0.2–1 mm off (cartilage), the STL models.
    fn default() -> Self {
        Self {
            bones: vec![Bone::Femur, Bone::Tibia],
            points: vec![100, 200],
            data_sets: 20,
            starts: 2,
            angles_deg: vec![0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0],
            offsets_mm: vec![5.0, 15.0],
            noise_mm: 0.3,
            outliers: 0.1,
            outlier_mm: (2.0, 6.0),
            cartilage: 0.3,
            cartilage_mm: (0.2, 1.0),
            seed: 1,
            model: ModelFile::Stl,
            bones_dir: PathBuf::from("data/bones"),
            plans_dir: PathBuf::from("data/plans"),
        }
    }
}

/// Success: within both of these of the truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Success {
    /// Largest rotation error (angle of `truth · estimate⁻¹`), degrees.
    pub rotation_deg: f64,
    /// Largest position error at any target, mm.
    pub position_mm: f64,
    /// How the position error is measured.
    pub position: String,
    /// The targets (CT frame, mm): the plan's resection-plane centres.
    pub targets_ct_mm: Vec<[f64; 3]>,
    /// Their names (the planes').
    pub target_names: Vec<String>,
}

/// The definition written into `cases.json`.
pub const POSITION_DEFINITION: &str = "max over targets_ct_mm x of |inverse(estimate) x - inverse(truth) x| (mm, robot frame): how far the robot would cut from each planned point";

/// One bone's model and targets.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelEntry {
    /// Which bone.
    pub bone: Bone,
    /// Path relative to the case folder.
    pub file: String,
    /// Success thresholds with this bone's targets.
    pub success: Success,
    /// The targets, CT frame, metres.
    pub targets_ct_m: Vec<Point3<f64>>,
}

/// One digitization.
#[derive(Debug, Clone, PartialEq)]
pub struct DataSet {
    /// e.g. `femur-200-d03`.
    pub id: String,
    /// Which bone.
    pub bone: Bone,
    /// Digitizer seed.
    pub seed: u64,
    /// Path relative to the case folder.
    pub file: String,
    /// The true `model_from_data`.
    pub truth: Isometry3<f64>,
    /// The digitized points as written (robot frame, metres).
    pub points_m: Vec<Point3<f64>>,
    /// Gross outliers (indices).
    pub outliers: Vec<usize>,
    /// Cartilage-like outliers (indices).
    pub cartilage: Vec<usize>,
}

/// One start of one digitization.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// e.g. `femur-200-d03-s1-a30-o15`.
    pub id: String,
    /// Index into [`CaseSet::data_sets`].
    pub data_set: usize,
    /// Start angle, degrees.
    pub angle_deg: f64,
    /// Start offset, mm.
    pub offset_mm: f64,
    /// The start `model_from_data`.
    pub start: Isometry3<f64>,
}

/// A written case set.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseSet {
    /// The folder holding `cases.json`.
    pub dir: PathBuf,
    /// One per bone.
    pub models: Vec<ModelEntry>,
    /// The digitizations.
    pub data_sets: Vec<DataSet>,
    /// The starts.
    pub cases: Vec<Case>,
}

impl CaseSet {
    /// The model entry of a bone.
    pub fn model(&self, bone: Bone) -> Option<&ModelEntry> {
        self.models.iter().find(|m| m.bone == bone)
    }
}

fn rows_mm(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    registration::geometry::to_rows_mm(t)
}

fn mm3(p: &Point3<f64>) -> [f64; 3] {
    [p.x * 1e3, p.y * 1e3, p.z * 1e3]
}

/// A start: `truth` rotated by `angle` about `axis` through `centre_model` (model frame), then
/// moved by `offset` (model frame, metres).
pub fn perturb(
    truth: &Isometry3<f64>,
    centre_model: &Point3<f64>,
    axis: &Unit<Vector3<f64>>,
    angle_rad: f64,
    offset: &Vector3<f64>,
) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_axis_angle(axis, angle_rad);
    let c = Translation3::from(centre_model.coords);
    let about = c * Isometry3::from_parts(Translation3::identity(), rot) * c.inverse();
    Translation3::from(*offset) * about * truth
}

fn validate(c: &CaseConfig) -> Result<(), Error> {
    if c.bones.is_empty() || c.points.is_empty() || c.data_sets == 0 || c.starts == 0 {
        return Err(Error::invalid(
            "basin",
            "need at least one bone, point count, data set and start",
        ));
    }
    if c.angles_deg.iter().any(|a| !(0.0..=180.0).contains(a)) || c.angles_deg.is_empty() {
        return Err(Error::invalid("--angles", "angles in 0..=180 degrees"));
    }
    if c.offsets_mm.iter().any(|o| !(0.0..=100.0).contains(o)) || c.offsets_mm.is_empty() {
        return Err(Error::invalid("--offsets", "offsets in 0..=100 mm"));
    }
    Ok(())
}

/// Digitizes, draws the starts and writes the case set into `dir`.
pub fn write_cases(config: &CaseConfig, dir: &Path) -> Result<CaseSet, Error> {
    validate(config)?;
    for sub in ["models", "data"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| Error::io(dir.join(sub), e))?;
    }
    let mut set = CaseSet {
        dir: dir.to_path_buf(),
        models: Vec::new(),
        data_sets: Vec::new(),
        cases: Vec::new(),
    };
    for &bone in &config.bones {
        let plan_path = config.plans_dir.join(format!("{}.toml", bone.name()));
        let plan = controller::plan::Plan::load(&plan_path)
            .map_err(|e| Error::Setup(format!("{}: {e}", plan_path.display())))?;
        let robot_from_ct = plan_placement(&plan_path).map_err(|e| Error::Setup(e.to_string()))?;
        let targets = controller::app::plane_centres_ct(&plan);
        let src = config
            .bones_dir
            .join(format!("{}.{}", bone.name(), config.model.ext()));
        let file = format!("models/{}.{}", bone.name(), config.model.ext());
        std::fs::copy(&src, dir.join(&file)).map_err(|e| Error::io(&src, e))?;
        set.models.push(ModelEntry {
            bone,
            file,
            success: Success {
                rotation_deg: 1.0,
                position_mm: 1.0,
                position: POSITION_DEFINITION.into(),
                targets_ct_mm: targets.iter().map(mm3).collect(),
                target_names: plan.planes.iter().map(|p| p.name.clone()).collect(),
            },
            targets_ct_m: targets,
        });
        let shape = Anatomy::with_size(bone, 75e-3, 80e-3, Side::Right);
        let digitizer = Digitizer::new(&shape);
        let truth = robot_from_ct.inverse();
        for &points in &config.points {
            for d in 0..config.data_sets {
                let seed = config
                    .seed
                    .wrapping_mul(1_000_003)
                    .wrapping_add((points as u64) * 1000 + d as u64);
                let dc = DigitizerConfig {
                    points,
                    regions: Vec::new(),
                    noise_95_m: config.noise_mm * 1e-3,
                    outlier_fraction: config.outliers,
                    outlier_offset_m: (config.outlier_mm.0 * 1e-3, config.outlier_mm.1 * 1e-3),
                    cartilage: Cartilage {
                        fraction: config.cartilage,
                        offset_m: (config.cartilage_mm.0 * 1e-3, config.cartilage_mm.1 * 1e-3),
                    },
                    seed,
                    ..DigitizerConfig::default()
                };
                let case = digitizer
                    .digitize(&robot_from_ct, &dc)
                    .map_err(|e| Error::Setup(e.to_string()))?;
                let id = format!("{}-{points}-d{d:02}", bone.name());
                let file = format!("data/{id}.csv");
                let path = dir.join(&file);
                registration::io::write_points_csv(&path, &case.points_robot_m)
                    .map_err(|e| Error::Setup(e.to_string()))?;
                // What every method reads: the file, as written (6 decimals of a millimetre).
                let points_m = registration::io::read_points(&path)
                    .map_err(|e| Error::Setup(e.to_string()))?;
                let index = set.data_sets.len();
                let centre = truth * registration::geometry::centroid(&points_m);
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_ba51);
                for s in 0..config.starts {
                    let axis: [f64; 3] = UnitSphere.sample(&mut rng);
                    let dir: [f64; 3] = UnitSphere.sample(&mut rng);
                    let axis = Unit::new_normalize(Vector3::from(axis));
                    let dir = Vector3::from(dir);
                    for &angle in &config.angles_deg {
                        for &offset in &config.offsets_mm {
                            set.cases.push(Case {
                                id: format!("{id}-s{s}-a{angle}-o{offset}"),
                                data_set: index,
                                angle_deg: angle,
                                offset_mm: offset,
                                start: perturb(
                                    &truth,
                                    &centre,
                                    &axis,
                                    angle.to_radians(),
                                    &(dir * offset * 1e-3),
                                ),
                            });
                        }
                    }
                }
                set.data_sets.push(DataSet {
                    id,
                    bone,
                    seed,
                    file,
                    truth,
                    points_m,
                    outliers: case.outliers,
                    cartilage: case.cartilage,
                });
            }
        }
    }
    write_index(&set, config)?;
    Ok(set)
}

#[derive(Serialize)]
struct ModelJson<'a> {
    bone: &'a str,
    file: &'a str,
    targets_ct_mm: &'a [[f64; 3]],
    target_names: &'a [String],
}

#[derive(Serialize)]
struct DataSetJson<'a> {
    id: &'a str,
    bone: &'a str,
    points: usize,
    seed: u64,
    file: &'a str,
    truth_model_from_data: [[f64; 4]; 4],
    outlier_indices: &'a [usize],
    cartilage_indices: &'a [usize],
}

#[derive(Serialize)]
struct CaseJson<'a> {
    id: &'a str,
    bone: &'a str,
    model: &'a str,
    data: &'a str,
    data_set: &'a str,
    angle_deg: f64,
    offset_mm: f64,
    start_model_from_data: [[f64; 4]; 4],
    truth_model_from_data: [[f64; 4]; 4],
    success: &'a Success,
}

#[derive(Serialize)]
struct Generator {
    noise_mm_95: f64,
    outliers: f64,
    outlier_mm: [f64; 2],
    cartilage: f64,
    cartilage_mm: [f64; 2],
    regions: &'static str,
    seed: u64,
    placement: &'static str,
}

#[derive(Serialize)]
struct IndexJson<'a> {
    format: &'static str,
    units: &'static str,
    success: &'a Success,
    generator: Generator,
    models: Vec<ModelJson<'a>>,
    data_sets: Vec<DataSetJson<'a>>,
    cases: Vec<CaseJson<'a>>,
}

fn write_index(set: &CaseSet, config: &CaseConfig) -> Result<(), Error> {
    let model = |b: Bone| set.model(b).ok_or_else(|| Error::Setup("no model".into()));
    let first = set
        .models
        .first()
        .ok_or_else(|| Error::Setup("no model".into()))?;
    let mut cases = Vec::with_capacity(set.cases.len());
    for c in &set.cases {
        let ds = &set.data_sets[c.data_set];
        let m = model(ds.bone)?;
        cases.push(CaseJson {
            id: &c.id,
            bone: ds.bone.name(),
            model: &m.file,
            data: &ds.file,
            data_set: &ds.id,
            angle_deg: c.angle_deg,
            offset_mm: c.offset_mm,
            start_model_from_data: rows_mm(&c.start),
            truth_model_from_data: rows_mm(&ds.truth),
            success: &m.success,
        });
    }
    let index = IndexJson {
        format: CASES_FORMAT,
        units: "millimetres and degrees; transforms are 4x4 row-major; model_from_data maps data (robot frame) coordinates into the model (CT) frame; paths are relative to this file",
        success: &first.success,
        generator: Generator {
            noise_mm_95: config.noise_mm,
            outliers: config.outliers,
            outlier_mm: [config.outlier_mm.0, config.outlier_mm.1],
            cartilage: config.cartilage,
            cartilage_mm: [config.cartilage_mm.0, config.cartilage_mm.1],
            regions: "accessible only (femur 1,2; tibia 1,2,3)",
            seed: config.seed,
            placement: "the plan's default_robot_from_ct_mm (data/plans/BONE.toml)",
        },
        models: set
            .models
            .iter()
            .map(|m| ModelJson {
                bone: m.bone.name(),
                file: &m.file,
                targets_ct_mm: &m.success.targets_ct_mm,
                target_names: &m.success.target_names,
            })
            .collect(),
        data_sets: set
            .data_sets
            .iter()
            .map(|d| DataSetJson {
                id: &d.id,
                bone: d.bone.name(),
                points: d.points_m.len(),
                seed: d.seed,
                file: &d.file,
                truth_model_from_data: rows_mm(&d.truth),
                outlier_indices: &d.outliers,
                cartilage_indices: &d.cartilage,
            })
            .collect(),
        cases,
    };
    let path = set.dir.join("cases.json");
    let text = serde_json::to_string(&index).map_err(|e| Error::Setup(e.to_string()))?;
    std::fs::write(&path, text + "\n").map_err(|e| Error::io(&path, e))
}

/// Rotation error (degrees) and position error (mm, largest over `targets_ct`) of `estimate`
/// against `truth` (both `model_from_data`), as [`POSITION_DEFINITION`] says.
pub fn errors(
    estimate: &Isometry3<f64>,
    truth: &Isometry3<f64>,
    targets_ct: &[Point3<f64>],
) -> (f64, f64) {
    let e = truth * estimate.inverse();
    let (ei, ti) = (estimate.inverse(), truth.inverse());
    let position = targets_ct
        .iter()
        .map(|x| (ei * x - ti * x).norm())
        .fold(0.0, f64::max);
    (e.rotation.angle().to_degrees(), position * 1e3)
}
