//! `tka-sim cut`: the machining error alone. The plan's bone is placed at its default pose in
//! front of the arm, the controller is given exactly that registration, its loop (simulated
//! clock) drives the simulated arm through every plane, and the cuts are measured against the
//! plan on the true bone.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use controller::rt::{LatenessTrace, TraceClock};

use super::job::{GivenRegistration, JobOptions, JobOutcome, run_job, run_job_on};
use super::rig::{HardwareParams, Theatre};
use crate::error::Error;
use crate::evaluate::{EvalParams, PlaneReport, write_bone_outputs};

/// Options of a cutting run.
#[derive(Debug, Clone)]
pub struct CutOptions {
    /// Plan files, cut in this order.
    pub plans: Vec<PathBuf>,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Seed of the arm's and sensor's noise.
    pub seed: u64,
    /// Simulated hardware.
    pub hardware: HardwareParams,
    /// Where report.json, the images and the meshes go.
    pub out: PathBuf,
    /// Also write the per-plane images and the resected bones' STL.
    pub outputs: bool,
    /// Replay this wake-up lateness trace on the simulated clock (`controller::rt::TraceClock`)
    /// instead of waking every cycle on its deadline.
    pub lateness_trace: Option<PathBuf>,
}

/// One plane's line in report.json (a public contract: `bone`, `name`,
/// `position_error_mm`, `orientation_error_deg`, `flatness_mm`, `max_overcut_mm`,
/// `uncut_fraction`), with its cutting time and the extra figures of the evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlaneLine {
    /// The evaluation.
    #[serde(flatten)]
    pub eval: PlaneReport,
    /// Simulated time spent on the plane, s.
    pub time_s: f64,
}

/// report.json of `tka-sim cut`.
#[derive(Debug, Clone, Serialize)]
pub struct CutReport {
    /// Per plane, in cutting order.
    pub planes: Vec<PlaneLine>,
    /// Simulated time, s.
    pub simulated_s: f64,
    /// Wall time of the loop, s.
    pub wall_s: f64,
    /// Simulated time over wall time.
    pub speedup: f64,
    /// Why motion stopped, if it did before the end.
    pub stop_reason: Option<&'static str>,
    /// The controller's mode at the end (`done` when every pass was cut).
    pub final_mode: &'static str,
    /// Control cycles run.
    pub cycles: u64,
    /// Compute time per cycle, p99, µs (controller and simulator together).
    pub compute_p99_us: f64,
    /// Bone removed outside the allowed region, per bone, mm³ (voxel level).
    pub removed_outside_mm3: Vec<(String, f64)>,
    /// What the gate measured of the arm (tracking error, measured clearance, joint speeds),
    /// per activity.
    pub measured: Vec<super::job::MeasuredRow>,
    /// Deadlines the loop skipped (late wake-ups of a replayed trace).
    pub overruns: u64,
    /// Longest streak of overrunning cycles.
    pub max_overrun_streak: u32,
    /// Wake-up lateness, µs (zero without a trace).
    pub lateness_us: controller::rt::Percentiles,
}

impl CutReport {
    /// Builds the report of a job.
    pub fn from_outcome(theatre: &Theatre, o: &JobOutcome) -> Self {
        let planes = super::surgery::plane_lines(theatre, &o.bones, &o.plane_times);
        CutReport {
            planes,
            simulated_s: o.simulated_s,
            wall_s: o.wall_s,
            speedup: if o.wall_s > 0.0 {
                o.simulated_s / o.wall_s
            } else {
                0.0
            },
            stop_reason: o.stop_reason,
            final_mode: o.report.final_mode.name(),
            cycles: o.report.stats.cycles,
            compute_p99_us: o.report.stats.compute.percentiles().p99,
            removed_outside_mm3: o
                .bones
                .iter()
                .map(|b| (b.bone.clone(), b.removed_outside_mm3))
                .collect(),
            measured: o.measured.rows(),
            overruns: o.report.stats.overruns,
            max_overrun_streak: o.report.stats.max_overrun_streak,
            lateness_us: o.report.stats.lateness.percentiles(),
        }
    }
}

/// Writes `report` as DIR/report.json and, when asked, the images and meshes.
pub fn write_outputs(
    dir: &Path,
    report: &impl Serialize,
    outcome: &JobOutcome,
    outputs: bool,
) -> Result<Vec<PathBuf>, Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let path = dir.join("report.json");
    let text = serde_json::to_string_pretty(report)
        .map_err(|e| Error::Setup(format!("report.json: {e}")))?;
    registration::io::write_atomic(&path, (text + "\n").as_bytes())
        .map_err(|e| Error::io(&path, e))?;
    let mut files = vec![path];
    if outputs {
        let world = outcome.stage.world.borrow();
        for bone in world.bones() {
            files.extend(write_bone_outputs(bone, &EvalParams::default(), dir)?);
        }
    }
    Ok(files)
}

/// Runs the cut: every bone at its plan's default pose, registered exactly.
pub fn run_cut(opts: &CutOptions) -> Result<(CutReport, JobOutcome, Theatre), Error> {
    run_cut_registered(opts, &[])
}

/// Runs the cut with every bone at its plan's default pose, the controller given
/// `registered[i]` as `robot_from_ct` of `opts.plans[i]` (a registration's result, so that a
/// cut over the serial links and this one start from the same registration), or the exact
/// pose for plans beyond the slice.
pub fn run_cut_registered(
    opts: &CutOptions,
    registered: &[Isometry3<f64>],
) -> Result<(CutReport, JobOutcome, Theatre), Error> {
    let files: Vec<&Path> = opts.plans.iter().map(PathBuf::as_path).collect();
    let theatre = Theatre::load(&files, opts.rate_hz, opts.hardware.clone())?;
    let poses: Vec<Isometry3<f64>> = theatre
        .bones
        .iter()
        .map(|b| b.plan.plan.default_robot_from_ct)
        .collect();
    let given: Vec<GivenRegistration> = theatre
        .bones
        .iter()
        .zip(&poses)
        .enumerate()
        .map(|(i, (b, p))| GivenRegistration::exact(b.bone(), *registered.get(i).unwrap_or(p)))
        .collect();
    let job = JobOptions {
        seed: opts.seed,
        ..JobOptions::default()
    };
    let outcome = match &opts.lateness_trace {
        None => run_job(
            &theatre,
            &poses,
            &given,
            &job,
            &mut controller::app::NoHooks,
        )?,
        Some(path) => {
            let trace = LatenessTrace::load(path).map_err(|e| Error::Setup(e.to_string()))?;
            let clock = TraceClock::new(0, &trace, 0);
            run_job_on(
                &theatre,
                &poses,
                &given,
                &job,
                &mut controller::app::NoHooks,
                clock,
            )?
        }
    };
    let report = CutReport::from_outcome(&theatre, &outcome);
    Ok((report, outcome, theatre))
}
