//! `tka-sim surgery`: the whole simulated operation, end to end and across processes.
//!
//! 1. The synthetic femur and tibia are placed on the table in front of the arm at a true pose
//!    (each plan's default placement moved by a seeded few millimetres and degrees).
//! 2. The simulated digitizer touches the 4 landmarks and collects N points per bone over the
//!    accessible regions (noise, outliers, landmark picking error), written as the CSV files
//!    `tka-register` reads.
//! 3. One `tka-register register … --publish` **process** per bone registers the CT model to its
//!    points and publishes the result over iceoryx2, with heartbeats, until stopped.
//! 4. The controller (`controller::app::session`: its loop thread with the registration
//!    supervisor and planner, exactly as `tka-controller run` runs it) plans each bone when its
//!    registration arrives and mills the five femoral and the tibial planes, on the simulated arm
//!    and sensor, on simulated time.
//! 5. The simulator measures the cuts on the true bones; the registrations are scored in the
//!    paper's terms against the true poses.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use controller::app::session::{Rigging, SessionConfig, SessionReport, run_session_with};
use controller::app::{AppError, Controller, Io, LoopHooks, StepReport, plane_centres_ct};
use controller::hw::ForceSensor;
use controller::kinematics::Puma560;
use controller::rt::StepClock;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use registration::ipc::Isolation;
use registration::wire::Bone;
use serde::{Deserialize, Serialize};

use super::cut::PlaneLine;
use super::job::PlaneClock;
use super::recovery::{Recovery, RecoveryBone, RecoveryReport};
pub(crate) use super::registrars::{
    RegistrarSpec, Registrars, Reregistrars, start_registrar, write_points_csv,
};
use super::rig::{HardwareParams, Theatre};
use crate::arm::SimArm;
use crate::digitizer::{Digitizer, DigitizerConfig, write_case};
use crate::error::Error;
use crate::evaluate::{BoneReport, EvalParams, write_bone_outputs_with};
use crate::ft::SimForceSensor;
use crate::monitor::SimBoneMonitor;
use crate::realism::{Instrument, WorldErrors};

/// The goal a plane must meet, as the paper and the domain set it: 1 mm and 1°.
pub const GOAL_MM: f64 = 1.0;
/// See [`GOAL_MM`].
pub const GOAL_DEG: f64 = 1.0;

/// Which model file `tka-register` registers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelFile {
    /// The CT contour points on 1 mm slices (`data/bones/BONE.ply`), as the paper had them.
    Slices,
    /// The segmented surface (`data/bones/BONE.stl`): closest points on its triangles.
    Surface,
}

/// Options of the surgery.
#[derive(Debug, Clone)]
pub struct SurgeryOptions {
    /// Plans, cut in this order (femur then tibia in the bundled case).
    pub plans: Vec<PathBuf>,
    /// Seed of everything random: the true pose, the digitizer, the restarts, the noise.
    pub seed: u64,
    /// Digitized points per bone.
    pub points: usize,
    /// Digitizer noise, 95% of 3D errors below it, mm.
    pub noise_mm: f64,
    /// Share of outlier points.
    pub outliers: f64,
    /// Landmark picking error (RMS), mm.
    pub landmark_error_mm: f64,
    /// Largest offset of the true pose from the plan's default placement, mm.
    pub pose_offset_mm: f64,
    /// Largest rotation of the true pose from the plan's default placement, degrees.
    pub pose_rotation_deg: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Simulated hardware (voxel size…).
    pub hardware: HardwareParams,
    /// The model `tka-register` registers to.
    pub model: ModelFile,
    /// The `tka-register` executable.
    pub register_exe: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Images and meshes too.
    pub outputs: bool,
    /// Print progress lines on stderr.
    pub progress: bool,
    /// Log every Nth control cycle to DIR/telemetry.jsonl (0: no log).
    pub log_every: u32,
    /// The error sources of the operating room (docs/sim.md; [`WorldErrors::exact`]: none).
    pub world: WorldErrors,
    /// Where the digitizing protocol asks for points (every digitization of the run).
    pub pattern: crate::digitizer::Pattern,
}

/// One bone's registration, scored in the paper's terms.
#[derive(Debug, Clone, Serialize)]
pub struct RegistrationLine {
    /// The bone.
    pub bone: String,
    /// Orientation error: the angle of the error transformation, degrees.
    pub angle_deg: f64,
    /// Its helical vector (θx, θy, θz) in the model frame, degrees.
    pub helical_deg: [f64; 3],
    /// Translation error at the fiducials' centroid, mm.
    pub translation_mm: f64,
    /// Its components in the model frame, mm.
    pub translation_xyz_mm: [f64; 3],
    /// Largest predicted target registration error at the plane centres, mm.
    pub predicted_tre_mm: Option<f64>,
    /// Largest actual target registration error at the plane centres, mm.
    pub actual_tre_mm: f64,
    /// RMS residual of the registration, mm.
    pub rms_mm: f64,
    /// Points removed as outliers.
    pub outliers_removed: usize,
    /// Weakest-constraint figure.
    pub weakest_constraint: f64,
    /// The direction that is least constrained, in words.
    pub weakest_direction: String,
    /// Largest actual TRE at the plane centres against the hidden truth (equal to
    /// `actual_tre_mm` unless the reference is known only through fiducials), mm.
    pub actual_tre_truth_mm: f64,
    /// Orientation error against the hidden truth, degrees.
    pub angle_truth_deg: f64,
    /// Translation error at the fiducials' centroid against the hidden truth, mm.
    pub translation_truth_mm: f64,
    /// How far the true pose was from the plan's default placement: rotation, degrees.
    pub true_pose_rotation_deg: f64,
    /// … and translation, mm.
    pub true_pose_offset_mm: f64,
}

/// out/report.json (a public contract: `registration` with `bone`, `angle_deg`,
/// `translation_mm`; `planes` with `bone`, `name`, `position_error_mm`,
/// `orientation_error_deg`, `flatness_mm`, `max_overcut_mm`, `uncut_fraction`;
/// `simulated_s`, `wall_s`).
#[derive(Debug, Clone, Serialize)]
pub struct SurgeryReport {
    /// Per bone.
    pub registration: Vec<RegistrationLine>,
    /// Per plane.
    pub planes: Vec<PlaneLine>,
    /// Simulated time of the controller's run (waiting for the registrations included), s.
    pub simulated_s: f64,
    /// Wall time of the whole surgery (digitizing, registration processes, cutting), s.
    pub wall_s: f64,
    /// Every plane within 1 mm and 1°, and the job done.
    pub passed: bool,
    /// The seed.
    pub seed: u64,
    /// The controller's run (cycles, timing, allocations after start, stop reason).
    pub controller: SessionReport,
    /// Bone removed outside the allowed region, per bone, mm³ (voxel level).
    pub removed_outside_mm3: Vec<(String, f64)>,
    /// The error sources that were on (docs/sim.md).
    pub world_sources: Vec<String>,
    /// Where the points were digitized (`accessible`, `off-cartilage`).
    pub digitizing_pattern: crate::digitizer::Pattern,
    /// What digitized them (`faro`, `robot`; the robot reads through its own kinematic error
    /// only when the world's arm is on).
    pub digitizing_instrument: Instrument,
    /// The CT model error per bone, when it was on.
    pub ct_model_error: Vec<(String, crate::realism::ct::ModelErrorStats)>,
    /// With a bone-motion script (`tka-sim surgery --bone-motion`): each stop for bone motion
    /// and its recovery (detection, at rest, the re-registration's error, accept, resume).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub bone_motion: Vec<RecoveryReport>,
}

/// Progress shared by the loop thread (atomics only: the loop does not allocate) with the
/// thread that prints it.
#[derive(Debug, Default)]
pub struct Progress {
    sim_ms: AtomicU64,
    /// bone index + 1 (0: none), plane, layer packed.
    at: AtomicU64,
}

impl Progress {
    fn set(&self, now_ns: u64, at: Option<(Bone, usize, usize, usize)>) {
        self.sim_ms.store(now_ns / 1_000_000, Ordering::Relaxed);
        let packed = at.map_or(0, |(b, p, l, _)| {
            ((b as u64) << 32) | ((p as u64 & 0xffff) << 16) | (l as u64 & 0xffff)
        });
        self.at.store(packed, Ordering::Relaxed);
    }

    fn describe(&self, theatre: &Theatre) -> String {
        let t = self.sim_ms.load(Ordering::Relaxed) as f64 / 1000.0;
        let at = self.at.load(Ordering::Relaxed);
        let bone = Bone::from_u8((at >> 32) as u8);
        match bone.and_then(|b| theatre.bone(b)) {
            Some(tb) => {
                let plane = ((at >> 16) & 0xffff) as usize;
                let layer = (at & 0xffff) as usize;
                let name = tb
                    .plan
                    .plan
                    .planes
                    .get(plane)
                    .map_or("?", |p| p.name.as_str());
                format!(
                    "{:>7.0} s simulated: {} {} layer {}",
                    t,
                    tb.bone().name(),
                    name,
                    layer + 1
                )
            }
            None => format!("{t:>7.0} s simulated: waiting for the registrations"),
        }
    }
}

/// The loop-thread hooks of the surgery: progress and per-plane time.
struct SurgeryHooks {
    progress: Arc<Progress>,
    planes: PlaneClock,
    /// With a bone-motion script: the operating room's recovery from its stops.
    recovery: Option<(Recovery, Reregistrars)>,
}

impl<S> LoopHooks<SimArm<Puma560>, SimForceSensor, S, SimBoneMonitor> for SurgeryHooks {
    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut Io<'_, SimArm<Puma560>, SimForceSensor, S, SimBoneMonitor>,
        report: &StepReport,
        now_ns: u64,
    ) -> bool {
        self.planes.tick(ctl, report.mode, now_ns);
        if now_ns.is_multiple_of(100_000_000) {
            self.progress.set(now_ns, ctl.progress());
        }
        if let Some((recovery, reregistrars)) = self.recovery.as_mut() {
            recovery.after_cycle(ctl, io, report, now_ns, &mut |req, _| reregistrars.run(req));
            if recovery.is_registering() {
                // The new registration comes from a process on the wall clock.
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        true
    }
}

/// A bone's true pose: the plan's default placement moved by a random rotation of up to
/// `max_deg` about the CT origin and a random offset of up to `max_mm`.
pub fn true_pose(
    default: &Isometry3<f64>,
    rng: &mut ChaCha8Rng,
    max_mm: f64,
    max_deg: f64,
) -> Isometry3<f64> {
    let unit = |rng: &mut ChaCha8Rng| loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n: f64 = v.norm();
        if n > 1e-3 && n <= 1.0 {
            break v / n;
        }
    };
    let axis = unit(rng);
    let angle = rng.random_range(0.0..=1.0) * max_deg.to_radians();
    let offset = unit(rng) * rng.random_range(0.0..=1.0) * max_mm * 1e-3;
    let rot = UnitQuaternion::from_scaled_axis(axis * angle);
    Isometry3::from_parts(Translation3::from(offset), UnitQuaternion::identity())
        * default
        * Isometry3::from_parts(Translation3::identity(), rot)
}

/// What the registrar is told of the model's accuracy in `world`
/// ([`crate::realism::CtModelError::declared_mm`]); `None` without a CT error.
fn declared_model_error_mm(world: &crate::realism::WorldErrors) -> Option<(f64, f64)> {
    let ct = &world.ct_model;
    ct.enabled.then(|| ct.declared_mm())
}

/// The fields of a `tka-register` RESULT.json ([`registration::report::ResultReport`]) the
/// surgery's report takes; serde ignores the rest. A missing field or `null` (how a
/// non-finite number is written) reads as absent, as it did when these were looked up by path.
#[derive(Debug, Default, Deserialize)]
struct ResultFields {
    rms_mm: Option<f64>,
    #[serde(default)]
    outliers: Vec<usize>,
    #[serde(default)]
    diagnostics: DiagnosticsFields,
    /// Whether `tka-register` let the result be used to cut.
    valid: Option<bool>,
}

/// RESULT.json's `"diagnostics"` ([`registration::report::DiagnosticsReport`]), the part read.
#[derive(Debug, Default, Deserialize)]
struct DiagnosticsFields {
    weakest_constraint: Option<f64>,
    #[serde(default)]
    weakest_direction: String,
    #[serde(default)]
    predicted_tre_mm: TreFields,
}

/// `"predicted_tre_mm"` ([`registration::report::TreReport`]), the part read.
#[derive(Debug, Default, Deserialize)]
struct TreFields {
    max: Option<f64>,
}

/// How long a surgery whose registration was refused runs, simulated s: the controller's
/// start-up, the registrations received and refused, the arm still.
pub const REFUSED_RUN_S: f64 = 120.0;

/// RESULT.json says `"valid": false`.
fn marked_invalid(result: &Path) -> bool {
    std::fs::read_to_string(result)
        .ok()
        .and_then(|t| serde_json::from_str::<ResultFields>(&t).ok())
        .is_some_and(|v| v.valid == Some(false))
}

/// Scores a registration result against the truth.
fn score(
    bone: Bone,
    result: &Path,
    truth: &Isometry3<f64>,
    reference: &Isometry3<f64>,
    fiducials_ct: &[Point3<f64>],
    targets_ct: &[Point3<f64>],
    default_pose: &Isometry3<f64>,
) -> Result<RegistrationLine, Error> {
    let text = std::fs::read_to_string(result).map_err(|e| Error::io(result, e))?;
    let v: ResultFields = serde_json::from_str(&text)
        .map_err(|e| Error::Setup(format!("{}: {e}", result.display())))?;
    let stored =
        registration::report::read_result(result).map_err(|e| Error::Setup(e.to_string()))?;
    // Both model_from_data: the truth's is ct_from_robot. Scored against the reference (the
    // truth itself unless it is known only through fiducials), and against the truth.
    let truth_mfd = reference.inverse();
    let hidden_mfd = truth.inverse();
    let n = fiducials_ct.len().max(1) as f64;
    let centroid = Point3::from(fiducials_ct.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n);
    let e = registration::evaluate::error_transform(&stored.model_from_data, &truth_mfd, &centroid);
    let tre =
        registration::evaluate::target_errors(&stored.model_from_data, &truth_mfd, targets_ct);
    let e_hidden =
        registration::evaluate::error_transform(&stored.model_from_data, &hidden_mfd, &centroid);
    let tre_hidden =
        registration::evaluate::target_errors(&stored.model_from_data, &hidden_mfd, targets_ct);
    let deg = |r: f64| r.to_degrees();
    let pose_diff = default_pose.inverse() * truth;
    Ok(RegistrationLine {
        bone: bone.name().to_string(),
        angle_deg: deg(e.angle),
        helical_deg: [deg(e.helical.x), deg(e.helical.y), deg(e.helical.z)],
        translation_mm: e.position_error() * 1e3,
        translation_xyz_mm: [
            e.translation.x * 1e3,
            e.translation.y * 1e3,
            e.translation.z * 1e3,
        ],
        predicted_tre_mm: v.diagnostics.predicted_tre_mm.max,
        actual_tre_mm: tre.iter().fold(0.0, |a: f64, b| a.max(*b)) * 1e3,
        actual_tre_truth_mm: tre_hidden.iter().fold(0.0, |a: f64, b| a.max(*b)) * 1e3,
        angle_truth_deg: deg(e_hidden.angle),
        translation_truth_mm: e_hidden.position_error() * 1e3,
        rms_mm: v.rms_mm.unwrap_or(f64::NAN),
        outliers_removed: v.outliers.len(),
        weakest_constraint: v.diagnostics.weakest_constraint.unwrap_or(f64::NAN),
        weakest_direction: v.diagnostics.weakest_direction,
        true_pose_rotation_deg: deg(pose_diff.rotation.angle()),
        true_pose_offset_mm: (truth.translation.vector - default_pose.translation.vector).norm()
            * 1e3,
    })
}

/// Runs the surgery. See the module documentation.
pub fn run_surgery(opts: &SurgeryOptions) -> Result<SurgeryReport, Error> {
    let wall = Instant::now();
    let files: Vec<&Path> = opts.plans.iter().map(PathBuf::as_path).collect();
    let theatre = Theatre::load(&files, opts.rate_hz, opts.hardware.clone())?;
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    // The arm as it really is (the realistic world's `[arm]`), drawn around where the session
    // will wait: the arm that digitizes (when the robot is the instrument) and cuts.
    let arm_truth = if opts.world.arm.enabled {
        let q0 = controller::app::session::waiting_joints(&theatre.bones[0].plan)
            .map_err(|e| Error::Setup(e.to_string()))?;
        let truth = crate::realism::arm::true_arm(&theatre.arm, &opts.world.arm, &q0, opts.seed);
        Some((truth, q0))
    } else {
        None
    };
    // The robot reads what it touches through its own error (only when the arm has one).
    let robot_reader = arm_truth
        .as_ref()
        .filter(|_| opts.world.digitizer.instrument == Instrument::Robot)
        .map(|(truth, q0)| crate::realism::arm::RobotReader {
            truth: *truth,
            nominal: theatre.arm,
            q_ref: *q0,
        });

    // 1–2: true poses and digitizing.
    let mut true_poses = Vec::new();
    let mut cases = Vec::new();
    for (i, tb) in theatre.bones.iter().enumerate() {
        let default = tb.plan.plan.default_robot_from_ct;
        let pose = true_pose(
            &default,
            &mut rng,
            opts.pose_offset_mm,
            opts.pose_rotation_deg,
        );
        let dir = opts.out.join(tb.bone().name());
        let cfg = DigitizerConfig {
            points: opts.points,
            regions: Vec::new(),
            outlier_fraction: opts.outliers,
            landmark_error_m: opts.landmark_error_mm * 1e-3,
            ..digitizer(opts, opts.seed.wrapping_mul(31).wrapping_add(i as u64))
        };
        let mut case = Digitizer::new(&tb.shape)
            .digitize(&pose, &cfg)
            .map_err(|e| Error::Setup(format!("digitizing the {}: {e}", tb.bone().name())))?;
        if let Some(reader) = &robot_reader {
            reader
                .read_case(&mut case)
                .map_err(|e| Error::Setup(format!("digitizing the {}: {e}", tb.bone().name())))?;
        }
        write_case(&dir, &case, &cfg).map_err(|e| Error::Setup(e.to_string()))?;
        let targets = plane_centres_ct(&tb.plan.plan);
        write_points_csv(&dir.join("targets.csv"), &targets)?;
        true_poses.push(pose);
        cases.push((dir, case, targets));
    }

    // The CT model error: per bone, a perturbed surface model and a plan that names it.
    let mut plans = opts.plans.clone();
    let mut models = Vec::new();
    let mut ct_model_error = Vec::new();
    for ((tb, plan), (dir, _, _)) in theatre.bones.iter().zip(&mut plans).zip(&cases) {
        let model = tb.plan.plan.model.with_extension(match opts.model {
            ModelFile::Slices => "ply",
            ModelFile::Surface => "stl",
        });
        if !opts.world.ct_model.enabled {
            models.push(model);
            continue;
        }
        if opts.model == ModelFile::Slices {
            return Err(Error::Setup(
                "the CT model error perturbs the surface model: use --model surface, or switch ct_model off".into(),
            ));
        }
        let (p, stl, stats) = crate::realism::ct::perturb_plan(
            plan,
            &model,
            &tb.shape,
            &opts.world.ct_model,
            opts.seed,
            dir,
        )?;
        *plan = p;
        models.push(stl);
        ct_model_error.push((tb.bone().name().to_string(), stats));
    }

    // 3: the registration processes.
    let isolation = Isolation::unique(&format!("surgery-{}", opts.seed));
    let service = registration::wire::DEFAULT_SERVICE.to_string();
    let mut registrars = Registrars(Vec::new());
    let mut specs = Vec::new();
    for ((tb, (dir, _, _)), model) in theatre.bones.iter().zip(&cases).zip(&models) {
        if opts.progress {
            eprintln!(
                "surgery: registering the {} ({} points) in its own process",
                tb.bone().name(),
                opts.points
            );
        }
        let spec = RegistrarSpec {
            model_error_mm: declared_model_error_mm(&opts.world),
            ..RegistrarSpec::new(
                &opts.register_exe,
                tb.bone(),
                model,
                dir,
                &service,
                &isolation,
                opts.seed,
            )
        };
        let child = start_registrar(&spec)?;
        registrars.0.push((tb.bone(), child));
        specs.push(spec);
    }

    // 4: the controller, on the simulated arm, over iceoryx2. A registration its process
    // refused is never cut with (the controller refuses what is marked invalid) and nobody
    // digitizes again in a simulated run: the session then only shows that nothing moves,
    // instead of idling to the 6 h limit (40–50 s of wall time).
    let refused = specs.iter().any(|s| marked_invalid(&s.result()));
    if refused && opts.progress {
        eprintln!(
            "surgery: a registration was refused (its result says \"valid\": false): the run \
             ends after {REFUSED_RUN_S} s simulated"
        );
    }
    let registrars = Arc::new(Mutex::new(registrars));
    let recovery = opts.hardware.bone_motion.as_ref().map(|_| {
        let bones = theatre
            .bones
            .iter()
            .zip(&true_poses)
            .enumerate()
            .map(|(i, (tb, pose))| RecoveryBone::new(tb, i, *pose))
            .collect();
        let specs: Vec<RegistrarSpec> = specs.clone();
        (
            Recovery::new(
                bones,
                digitizer(opts, opts.seed.wrapping_mul(31).wrapping_add(0x5e)),
            )
            .reading_with(robot_reader),
            Reregistrars {
                last: specs.iter().map(RegistrarSpec::result).collect(),
                specs,
                running: registrars.clone(),
                count: 0,
            },
        )
    });
    let progress = Arc::new(Progress::default());
    let session = SessionConfig {
        read_model: registration::io::read_model_points,
        plans,
        rate_hz: opts.rate_hz,
        registration_service: service,
        operator_service: None,
        stdin: false,
        log: (opts.log_every > 0).then(|| opts.out.join("telemetry.jsonl")),
        // The run rewrites its output folder as a whole (points, results, report, log).
        overwrite_log: true,
        log_every: opts.log_every.max(1),
        auto_start: true,
        duration_s: Some(if refused { REFUSED_RUN_S } else { 6.0 * 3600.0 }),
        until_done: true,
        // With bone motion, a stop is recovered from (re-registration takes seconds).
        after_stop_s: Some(if recovery.is_some() { 600.0 } else { 1.0 }),
        realtime: false,
        realtime_cpu: None,
        isolation: Some(isolation.clone()),
        hardware_inputs: false,
        handle_signals: false,
    };
    let stage_theatre = theatre.clone();
    let stage_poses = true_poses.clone();
    let hook_progress = progress.clone();
    let seed = opts.seed;
    let truth = arm_truth.map(|(t, _)| t);
    let make = move |ctx: &controller::app::session::RigContext| {
        let mut stage = stage_theatre.instantiate_with(&stage_poses, ctx.q0_rad, seed, truth);
        stage
            .ft
            .tare()
            .map_err(|e| AppError::Config(format!("simulated sensor: {e}")))?;
        Ok(Rigging {
            robot: stage.arm,
            ft: stage.ft,
            hooks: SurgeryHooks {
                progress: hook_progress,
                planes: PlaneClock::default(),
                recovery,
            },
            bone_monitor: stage.monitor,
        })
    };
    let out_dir = opts.out.clone();
    let outputs = opts.outputs;
    let finish =
        move |rig: &mut Rigging<SimArm<Puma560>, SimForceSensor, SurgeryHooks, SimBoneMonitor>,
              _ctl: &Controller| {
            let world = rig.robot.world().clone();
            let reports = world.borrow_mut().evaluate(&EvalParams::default());
            let mut written = Ok(());
            if outputs {
                for (bone, report) in world.borrow().bones().iter().zip(&reports) {
                    if let Err(e) = write_bone_outputs_with(
                        bone,
                        &EvalParams::default(),
                        Some(report),
                        &out_dir,
                    ) {
                        written = Err(e.to_string());
                    }
                }
            }
            let recoveries = rig
                .hooks
                .recovery
                .as_ref()
                .map_or(Vec::new(), |(r, _)| r.reports.clone());
            (reports, rig.hooks.planes.clone(), written, recoveries)
        };
    let printer = opts.progress.then(|| {
        let p = progress.clone();
        let th = theatre.clone();
        let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let d = done.clone();
        let h = std::thread::spawn(move || {
            let t0 = Instant::now();
            while !d.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(200));
                if t0.elapsed().as_millis() % 2000 < 200 {
                    eprintln!(
                        "surgery: {:>5.1} s: {}",
                        t0.elapsed().as_secs_f64(),
                        p.describe(&th)
                    );
                }
            }
        });
        (done, h)
    });
    let run = run_session_with(&session, StepClock::new(0), make, finish);
    if let Some((done, h)) = printer {
        done.store(true, Ordering::Relaxed);
        let _ = h.join();
    }
    if let Ok(mut r) = registrars.lock() {
        r.stop();
    }
    isolation.cleanup();
    let (controller_report, (bones, planes_clock, written, recoveries)) =
        run.map_err(|e| Error::Setup(format!("controller: {e}")))?;
    written.map_err(Error::Setup)?;

    // 5: scores.
    let mut registration = Vec::new();
    let sigma = opts.noise_mm * 1e-3 / crate::digitizer::CHI3_95;
    for (i, ((tb, (dir, case, targets)), pose)) in theatre
        .bones
        .iter()
        .zip(&cases)
        .zip(&true_poses)
        .enumerate()
    {
        let reference = if opts.world.reference.enabled {
            crate::realism::reference::observed_reference(
                pose,
                &case.fiducials_ct_m,
                &opts.world.reference,
                sigma,
                opts.seed,
                0x7ef + i as u64,
            )
        } else {
            *pose
        };
        registration.push(score(
            tb.bone(),
            &dir.join("registration.json"),
            pose,
            &reference,
            &case.fiducials_ct_m,
            targets,
            &tb.plan.plan.default_robot_from_ct,
        )?);
    }
    let planes = plane_lines(&theatre, &bones, &planes_clock);
    let passed = controller_report.final_mode == controller::modes::Mode::Done
        && planes.iter().all(|p| within_goal(&p.eval));
    Ok(SurgeryReport {
        registration,
        planes,
        simulated_s: controller_report.elapsed_s,
        wall_s: wall.elapsed().as_secs_f64(),
        passed,
        seed: opts.seed,
        removed_outside_mm3: bones
            .iter()
            .map(|b| (b.bone.clone(), b.removed_outside_mm3))
            .collect(),
        controller: controller_report,
        bone_motion: recoveries,
        world_sources: opts
            .world
            .on_names()
            .into_iter()
            .map(String::from)
            .collect(),
        digitizing_pattern: opts.pattern,
        digitizing_instrument: opts.world.digitizer.instrument,
        ct_model_error,
    })
}

/// The surgery's digitizer, seeded `seed`: its instrument noise and the world's cartilage
/// layer (the first registration's and every re-registration's points).
fn digitizer(opts: &SurgeryOptions, seed: u64) -> DigitizerConfig {
    DigitizerConfig {
        noise_95_m: opts.noise_mm * 1e-3,
        seed,
        cartilage_layer: opts
            .world
            .cartilage
            .enabled
            .then_some(opts.world.cartilage.layer),
        pattern: opts.pattern,
        ..DigitizerConfig::default()
    }
}

/// True when a plane meets the 1 mm / 1° goal (a plane that was not measured does not).
pub fn within_goal(p: &crate::evaluate::PlaneReport) -> bool {
    p.position_error_mm.is_some_and(|e| e <= GOAL_MM)
        && p.orientation_error_deg.is_some_and(|e| e <= GOAL_DEG)
}

/// The per-plane lines, with their cutting time.
pub fn plane_lines(theatre: &Theatre, bones: &[BoneReport], clock: &PlaneClock) -> Vec<PlaneLine> {
    let mut out = Vec::new();
    for (tb, br) in theatre.bones.iter().zip(bones) {
        for (i, p) in br.planes.iter().enumerate() {
            out.push(PlaneLine {
                eval: p.clone(),
                time_s: clock.time_of(tb.bone(), i),
            });
        }
    }
    out
}
