//! The command line (a public contract: keep these names).

use clap::{Args, Parser, Subcommand, ValueEnum};
use registration::wire::Bone;
use std::path::PathBuf;

/// Registration of a CT bone model to digitized points (Marcacci et al.'s ICP protocol).
#[derive(Debug, Parser)]
#[command(name = "tka-register", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Register a model to digitized data; optionally publish the result to the controller.
    Register(Box<RegisterArgs>),
    /// Re-register quickly after the bone moved: from the previous RESULT.json and 10–30 new
    /// points; refused beyond --max-move-mm / --max-move-deg.
    Reregister(Box<ReregisterArgs>),
    /// Compare a result with the true registration (the paper's error transformation).
    Evaluate(EvaluateArgs),
    /// Reproduce the paper's Tables 1–5 and the plain-ICP vs protocol success rates.
    Experiment(Box<ExperimentArgs>),
    /// Write a generated bone and a simulated digitization (model, data, landmarks, truth).
    Synthetic(SyntheticArgs),
    /// Prepare a model before surgery: its surface (normals, triangles and their hierarchy)
    /// computed once and written to a `.tkam` file that `register --model` reads in a few
    /// milliseconds, bound to the source file's SHA-256.
    Prepare(PrepareArgs),
}

/// `tka-register prepare`.
#[derive(Debug, Clone, Args)]
pub struct PrepareArgs {
    /// The CT bone model: PLY, STL, CSV or XYZ, millimetres.
    #[arg(long)]
    pub model: PathBuf,
    /// The prepared model to write (`.tkam`).
    #[arg(long)]
    pub out: PathBuf,
}

/// `tka-register synthetic`.
#[derive(Debug, Clone, Args)]
pub struct SyntheticArgs {
    /// Which bone.
    #[arg(long, value_enum)]
    pub bone: Bone,
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the digitization.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Data points.
    #[arg(long, default_value_t = 200)]
    pub count: usize,
    /// Digitizer noise: 95% of the 3D errors below this, mm.
    #[arg(long, default_value_t = 0.3)]
    pub noise_mm: f64,
    /// Share of gross outliers (2–6 mm off the surface).
    #[arg(long, default_value_t = 0.05)]
    pub outliers: f64,
    /// Landmark picking error: σ per axis, mm.
    #[arg(long, default_value_t = 1.0)]
    pub landmark_sigma_mm: f64,
}

/// Step metric.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MetricArg {
    /// Besl & McKay (the paper).
    PointToPoint,
    /// Chen & Medioni (default: converges in a few iterations, no lock-in on a point lattice).
    PointToPlane,
}

/// What data points are matched to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MatchingArg {
    /// Triangles when the model is a mesh, else vertices.
    Auto,
    /// The nearest model point.
    Vertices,
    /// The nearest point on the mesh.
    Triangles,
}

/// Coordinate convention of the CT frame, for `--itk`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SpaceArg {
    /// Left-posterior-superior (as Slicer reads model files).
    Lps,
    /// Right-anterior-superior.
    Ras,
}

/// Restart scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RestartsArg {
    /// The paper's 0.5° perturbation restarts (--perturbation-deg, --stable-restarts, ...).
    Paper,
    /// Trimmed ICP and a growing schedule of rotations about the best (default).
    Schedule,
}

/// Protocol settings shared by `register` and `experiment`.
#[derive(Debug, Clone, Args)]
pub struct ProtocolArgs {
    /// How to escape wrong minima: the paper's 0.5° restarts or the schedule.
    #[arg(long, value_enum, default_value = "schedule")]
    pub restarts: RestartsArg,
    /// ICP step metric.
    #[arg(long, value_enum, default_value = "point-to-plane")]
    pub metric: MetricArg,
    /// Match to vertices or to the mesh triangles.
    #[arg(long, value_enum, default_value = "auto")]
    pub matching: MatchingArg,
    /// Outlier threshold: a point is an outlier beyond K × RMS.
    #[arg(long, default_value_t = 2.5)]
    pub outlier_k: f64,
    /// Points closer than this to the model are never outliers, mm.
    #[arg(long, default_value_t = 0.2)]
    pub outlier_floor_mm: f64,
    /// Outlier elimination rounds (0 disables the outlier pass).
    #[arg(long, default_value_t = 3)]
    pub outlier_rounds: usize,
    /// Thickest layer (cartilage, soft tissue) that can lift a digitized point off the bone,
    /// mm: the envelope stage fits the bone under such points (docs/registration.md); 0 ends
    /// with least squares, as the paper does.
    #[arg(long, default_value_t = 2.5)]
    pub layer_max_mm: f64,
    /// The model's own error, RMS, mm (CT segmentation: about 0.4 mm for a 1 mm CT): part of
    /// the covariance and the predicted TRE (docs/registration.md); 0 treats the model as the
    /// bone.
    #[arg(long, default_value_t = 0.4)]
    pub model_error_mm: f64,
    /// Correlation length of the model's error, mm.
    #[arg(long, default_value_t = 10.0)]
    pub model_error_correlation_mm: f64,
    /// Magnitude of the restart rotation, degrees.
    #[arg(long, default_value_t = 0.5)]
    pub perturbation_deg: f64,
    /// Stop restarting after this many consecutive restarts land near the best.
    #[arg(long, default_value_t = 3)]
    pub stable_restarts: usize,
    /// Restart budget per registration (0 disables restarts).
    #[arg(long, default_value_t = 20)]
    pub max_restarts: usize,
    /// "Near the best": rotation tolerance, degrees.
    #[arg(long, default_value_t = 0.1)]
    pub restart_rotation_tol_deg: f64,
    /// "Near the best": translation tolerance at the data centroid, mm.
    #[arg(long, default_value_t = 0.1)]
    pub restart_translation_tol_mm: f64,
    /// Iteration budget of one ICP run.
    #[arg(long, default_value_t = 100)]
    pub max_iterations: usize,
    /// ICP stops when the relative RMS change falls below this.
    #[arg(long, default_value_t = 1e-6)]
    pub tolerance: f64,
}

/// `tka-register register`.
#[derive(Debug, Clone, Args)]
pub struct RegisterArgs {
    /// The CT bone model: PLY, STL, CSV or XYZ, millimetres; or a model prepared by
    /// `tka-register prepare` (`.tkam`), which publishes its source file's identity.
    #[arg(long)]
    pub model: PathBuf,
    /// The digitized points: CSV or XYZ, millimetres.
    #[arg(long)]
    pub data: PathBuf,
    /// Register to the **reduced model**: only the model's points (and triangles) of these
    /// regions (comma-separated codes of the PLY vertex property `region`; the surgically
    /// accessible ones: femur 1,2, tibia 1,2,3). The paper's fix for a model that covers what
    /// no surgeon can digitize (docs/registration.md, Table 5).
    #[arg(long, value_delimiter = ',')]
    pub model_regions: Vec<u8>,
    /// Landmarks picked on the model (CSV/XYZ, mm), paired in order with --data-landmarks.
    #[arg(long, requires = "data_landmarks", conflicts_with = "init")]
    pub model_landmarks: Option<PathBuf>,
    /// The same landmarks digitized (CSV/XYZ, mm).
    #[arg(long, requires = "model_landmarks")]
    pub data_landmarks: Option<PathBuf>,
    /// Initial transform instead of landmarks: JSON with "model_from_data" (4×4, mm).
    #[arg(long, required_unless_present = "model_landmarks")]
    pub init: Option<PathBuf>,
    /// Write the result here (JSON).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write an ITK text transform (3D Slicer) here.
    #[arg(long)]
    pub itk: Option<PathBuf>,
    /// Coordinate convention of the CT frame for --itk.
    #[arg(long, value_enum, default_value = "lps")]
    pub itk_space: SpaceArg,
    /// Seed of the restart directions (same inputs and seed → identical output).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The verification, the targets and the frame of the result.
    #[command(flatten)]
    pub judge: JudgeArgs,
    /// Publishing to the controller.
    #[command(flatten)]
    pub publishing: PublishArgs,
    /// Protocol settings.
    #[command(flatten)]
    pub protocol: ProtocolArgs,
}

/// What a result is judged against and reported in: shared by `register` and `reregister`.
#[derive(Debug, Clone, Args)]
pub struct JudgeArgs {
    /// Verification points (CSV/XYZ, mm, data frame): their distance to the model is reported.
    #[arg(long)]
    pub check_points: Option<PathBuf>,
    /// Targets of the predicted TRE (CSV/XYZ, mm, CT frame), e.g. the resection-plane centres.
    /// Without it: every model vertex.
    #[arg(long)]
    pub targets: Option<PathBuf>,
    /// JSON with "robot_from_data" (4×4, mm) when the digitizer is a tracker; without it the
    /// data are in the robot frame and robot_from_ct = data_from_model.
    #[arg(long)]
    pub robot_from_data: Option<PathBuf>,
    /// The result is marked valid (usable to cut) only with an RMS at most this, mm.
    #[arg(long, default_value_t = 1.0)]
    pub max_rms_mm: f64,
    /// The result is marked valid only when every --check-points point lies within this of
    /// the model surface, mm.
    #[arg(long, default_value_t = 1.0)]
    pub check_point_tolerance_mm: f64,
    /// The result is marked valid only within this rotation of the landmarks' fit (when
    /// registered from landmarks), degrees.
    #[arg(long, default_value_t = 30.0)]
    pub landmark_tolerance_deg: f64,
    /// … and within this translation of it at the data centroid, mm.
    #[arg(long, default_value_t = 30.0)]
    pub landmark_tolerance_mm: f64,
}

/// `--publish` and its settings: shared by `register` and `reregister`.
#[derive(Debug, Clone, Args)]
pub struct PublishArgs {
    /// Publish the result over iceoryx2 and stay up, sending heartbeats, until SIGINT/SIGTERM.
    #[arg(long)]
    pub publish: bool,
    /// Service name; the bone is appended: NAME/femur, NAME/tibia.
    #[arg(long, default_value = registration::wire::DEFAULT_SERVICE)]
    pub service: String,
    /// Which bone (default: from the model's file name, which must then say femur or tibia).
    #[arg(long, value_enum)]
    pub bone: Option<Bone>,
    /// Heartbeat rate while publishing, Hz.
    #[arg(long, default_value_t = registration::ipc::DEFAULT_HEARTBEAT_HZ)]
    pub heartbeat_hz: f64,
    /// iceoryx2 root directory (test isolation; also TKA_IPC_ROOT).
    #[arg(long, requires = "ipc_prefix")]
    pub ipc_root: Option<PathBuf>,
    /// iceoryx2 file prefix (test isolation; also TKA_IPC_PREFIX).
    #[arg(long, requires = "ipc_root")]
    pub ipc_prefix: Option<String>,
}

/// `tka-register reregister`.
#[derive(Debug, Clone, Args)]
pub struct ReregisterArgs {
    /// The CT bone model the previous registration used (or its prepared `.tkam`).
    #[arg(long)]
    pub model: PathBuf,
    /// The previous RESULT.json (of `register` or `reregister`): its `robot_from_ct` is the
    /// start.
    #[arg(long)]
    pub previous: PathBuf,
    /// The new points (CSV/XYZ, mm): at least 10, on bone the cut has not removed.
    #[arg(long)]
    pub data: PathBuf,
    /// Write the result here (JSON, the schema of `register` plus `reregistration`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the restart directions.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Largest move followed, mm at the new points' centroid; beyond it: refused.
    #[arg(long, default_value_t = 10.0)]
    pub max_move_mm: f64,
    /// Largest rotation followed, degrees; beyond it: refused.
    #[arg(long, default_value_t = 5.0)]
    pub max_move_deg: f64,
    /// The bone monitor's displacement since the previous registration: JSON with
    /// "moved_from_registered" (4×4, mm, robot frame). The start is the previous registration
    /// moved by it, and the result must agree with it.
    #[arg(long)]
    pub monitor: Option<PathBuf>,
    /// The result must agree with --monitor within this, mm at the new points' centroid.
    #[arg(long, default_value_t = 1.0)]
    pub monitor_tolerance_mm: f64,
    /// …and within this angle, degrees.
    #[arg(long, default_value_t = 1.0)]
    pub monitor_tolerance_deg: f64,
    /// The verification, the targets and the frame of the result.
    #[command(flatten)]
    pub judge: JudgeArgs,
    /// Publishing to the controller.
    #[command(flatten)]
    pub publishing: PublishArgs,
    /// Protocol settings (the restart schedule is the quick one: its 20° level only).
    #[command(flatten)]
    pub protocol: ProtocolArgs,
}

/// `tka-register evaluate`.
#[derive(Debug, Clone, Args)]
pub struct EvaluateArgs {
    /// The RESULT.json of `register`.
    #[arg(long)]
    pub result: PathBuf,
    /// JSON with the true "model_from_data" (4×4, mm).
    #[arg(long, conflicts_with_all = ["model_fiducials", "data_fiducials"], required_unless_present = "model_fiducials")]
    pub truth: Option<PathBuf>,
    /// Fiducials in the CT frame (CSV/XYZ, mm); the truth is fitted to them.
    #[arg(long, requires = "data_fiducials")]
    pub model_fiducials: Option<PathBuf>,
    /// The same fiducials digitized (CSV/XYZ, mm).
    #[arg(long, requires = "model_fiducials")]
    pub data_fiducials: Option<PathBuf>,
    /// Points (CT frame, mm) at which to report the target registration error.
    #[arg(long)]
    pub targets: Option<PathBuf>,
    /// Write the evaluation here (JSON).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Which experiment tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TableArg {
    /// Table 1, the femur's error components in the model frame.
    #[value(name = "1")]
    T1,
    /// Table 2, femur multiple test.
    #[value(name = "2")]
    T2,
    /// Table 3, tibia test 1.
    #[value(name = "3")]
    T3,
    /// Table 4, tibia test 2.
    #[value(name = "4")]
    T4,
    /// Table 5, the porcine experiment: full model vs reduced model (needs --model).
    #[value(name = "5")]
    T5,
    /// Plain ICP vs the full protocol from 15°/15 mm.
    Success,
    /// Vertex-matching bias vs triangle matching (needs a mesh).
    Bias,
    /// All of them that fit the bone(s).
    All,
}

/// `tka-register experiment`.
#[derive(Debug, Clone, Args)]
pub struct ExperimentArgs {
    /// Which table.
    #[arg(long, value_enum, default_value = "all")]
    pub table: TableArg,
    /// A model with vertex property `region` (e.g. data/bones/femur.ply) instead of the
    /// generated bones.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The bone of --model (default: from its file name).
    #[arg(long, value_enum)]
    pub bone: Option<Bone>,
    /// Digitize the data on this surface instead of on --model: the true bone, of which
    /// --model is the CT-derived model with its error (a mesh with vertex property `region`
    /// in the model's frame; `tka-sim ct-model` writes the pair).
    #[arg(long, requires = "model")]
    pub truth_surface: Option<PathBuf>,
    /// Score against the paper's reference instead of the truth: the specimen's five
    /// fiducials located in the CT with this σ per axis, mm, touched with the digitizer (its
    /// noise) and fitted (the paper: "within 0.5° and 0.25 mm"); 0: the truth.
    #[arg(long, default_value_t = 0.0)]
    pub reference_ct_mm: f64,
    /// Trials per cell (0: the paper's 20 for Table 2, 10 for Tables 3–4, 40 for success).
    #[arg(long, default_value_t = 0)]
    pub trials: usize,
    /// Seed of the data sets and perturbations.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Digitizer noise: 95% of the 3D errors are below this, mm.
    #[arg(long, default_value_t = 0.3)]
    pub noise_mm: f64,
    /// Share of gross outliers in each data set.
    #[arg(long, default_value_t = 0.05)]
    pub outliers: f64,
    /// Share of gross outliers in the success-rate table (the 10%).
    #[arg(long, default_value_t = 0.1)]
    pub success_outliers: f64,
    /// Outliers lie at least this far off the surface, mm.
    #[arg(long, default_value_t = 2.0)]
    pub outlier_min_mm: f64,
    /// ... and at most this far, mm.
    #[arg(long, default_value_t = 6.0)]
    pub outlier_max_mm: f64,
    /// Also write the tables (markdown) here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Protocol settings.
    #[command(flatten)]
    pub protocol: ProtocolArgs,
}

impl ProtocolArgs {
    /// The protocol options these arguments describe; `mesh` says whether triangles exist.
    pub fn options(
        &self,
        mesh: bool,
        seed: u64,
    ) -> Result<registration::protocol::Options, registration::Error> {
        use registration::icp::{IcpOptions, Metric};
        use registration::surface::Matching;
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(registration::Error::Usage(format!(
                    "--{name} must be a non-negative number, got {v}"
                )))
            }
        };
        let matching = match self.matching {
            MatchingArg::Auto => {
                if mesh {
                    Matching::Triangles
                } else {
                    Matching::Vertices
                }
            }
            MatchingArg::Vertices => Matching::Vertices,
            MatchingArg::Triangles => {
                if !mesh {
                    return Err(registration::Error::Usage(
                        "--matching triangles needs a mesh model (STL, or PLY with faces)".into(),
                    ));
                }
                Matching::Triangles
            }
        };
        Ok(registration::protocol::Options {
            icp: IcpOptions {
                metric: match self.metric {
                    MetricArg::PointToPoint => Metric::PointToPoint,
                    MetricArg::PointToPlane => Metric::PointToPlane,
                },
                matching,
                max_iterations: self.max_iterations,
                relative_tolerance: positive("tolerance", self.tolerance)?,
            },
            perturbation: positive("perturbation-deg", self.perturbation_deg)?.to_radians(),
            stable_restarts: self.stable_restarts,
            max_restarts: self.max_restarts,
            rotation_tolerance: positive(
                "restart-rotation-tol-deg",
                self.restart_rotation_tol_deg,
            )?
            .to_radians(),
            translation_tolerance: positive(
                "restart-translation-tol-mm",
                self.restart_translation_tol_mm,
            )? / 1000.0,
            outlier_k: positive("outlier-k", self.outlier_k)?,
            outlier_floor: positive("outlier-floor-mm", self.outlier_floor_mm)? / 1000.0,
            outlier_rounds: self.outlier_rounds,
            seed,
            restarts: match self.restarts {
                RestartsArg::Paper => registration::restarts::Restarts::Paper,
                RestartsArg::Schedule => registration::restarts::Restarts::Schedule,
            },
            schedule: registration::restarts::Schedule::default(),
            envelope: match positive("layer-max-mm", self.layer_max_mm)? {
                0.0 => None,
                mm => Some(registration::envelope::Envelope {
                    layer_max: mm / 1000.0,
                    ..registration::envelope::Envelope::default()
                }),
            },
            model_error: match positive("model-error-mm", self.model_error_mm)? {
                0.0 => None,
                mm => Some(registration::diagnostics::ModelError {
                    rms: mm / 1000.0,
                    correlation: positive(
                        "model-error-correlation-mm",
                        self.model_error_correlation_mm,
                    )? / 1000.0,
                }),
            },
        })
    }
}

impl JudgeArgs {
    /// The verdict's thresholds these arguments describe.
    pub fn criteria(&self) -> Result<registration::verdict::Criteria, registration::Error> {
        for (name, v) in [
            ("max-rms-mm", self.max_rms_mm),
            ("check-point-tolerance-mm", self.check_point_tolerance_mm),
            ("landmark-tolerance-mm", self.landmark_tolerance_mm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(registration::Error::Usage(format!(
                    "--{name} must be a positive number of mm, got {v}"
                )));
            }
        }
        let deg = self.landmark_tolerance_deg;
        if !(deg.is_finite() && deg > 0.0 && deg <= 180.0) {
            return Err(registration::Error::Usage(format!(
                "--landmark-tolerance-deg must be a number of degrees in (0, 180], got {deg}"
            )));
        }
        Ok(registration::verdict::Criteria {
            max_rms: self.max_rms_mm / 1000.0,
            check_point_tolerance: self.check_point_tolerance_mm / 1000.0,
            max_landmark_angle: deg.to_radians(),
            max_landmark_distance: self.landmark_tolerance_mm / 1000.0,
            ..registration::verdict::Criteria::default()
        })
    }
}

/// The bone named by `arg`, or by the file name.
pub fn bone_of(arg: Option<Bone>, path: &std::path::Path) -> Result<Bone, registration::Error> {
    if let Some(b) = arg {
        return Ok(b);
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    match (name.contains("femur"), name.contains("tibia")) {
        (true, false) => Ok(Bone::Femur),
        (false, true) => Ok(Bone::Tibia),
        _ => Err(registration::Error::Usage(format!(
            "cannot tell the bone from '{}': give --bone femur|tibia",
            path.display()
        ))),
    }
}
