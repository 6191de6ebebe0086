//! Running the controller's job on a simulated stage, in process, on simulated time, with the
//! registrations handed in directly (the exact pose in `tka-sim cut`; an in-process
//! registration in the accuracy campaign; faults injected by the fault campaign).
//!
//! The loop is the controller's own ([`controller::app::run_loop`] over
//! [`controller::app::Controller`]): only the clock, the backends and the registration source
//! differ from `tka-controller run`.

use std::time::Instant;

use controller::app::runner::DelayableClock;
use controller::app::{
    Controller, Io, LoopHooks, LoopLimits, LoopReport, PlannedBone, StepReport, Wired, Wiring,
    plan_bone, run_loop,
};
use controller::kinematics::Puma560;
use controller::modes::{Mode, OperatorCommand};
use controller::registration_intake::FixedRegistrations;
use controller::rt::StepClock;
use controller::telemetry::Telemetry;
use crossbeam_channel::{Receiver, Sender, bounded};
use nalgebra::Isometry3;
use registration::wire::{Bone, ModelId, PublisherId, RegistrationMsg, RegistrationSummary};
use serde::Serialize;

use super::rig::{Stage, Theatre};
use crate::arm::SimArm;
use crate::error::Error;
use crate::evaluate::{BoneReport, EvalParams};
use crate::ft::SimForceSensor;
use crate::monitor::SimBoneMonitor;

/// What the controller is told about one bone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GivenRegistration {
    /// The bone.
    pub bone: Bone,
    /// `robot_from_ct` as registered.
    pub robot_from_ct: Isometry3<f64>,
    /// RMS residual, m.
    pub rms_m: f64,
    /// Weakest-constraint figure.
    pub weakest_constraint: f64,
    /// Predicted TRE, m.
    pub predicted_tre_m: f64,
    /// Inliers.
    pub inliers: u32,
}

/// The in-process publisher the simulator's fixed registrations come from.
pub const SIM_PUBLISHER: PublisherId = PublisherId { id: 1, pid: 0 };

impl GivenRegistration {
    /// The exact pose, with the quality figures of a good registration.
    pub fn exact(bone: Bone, robot_from_ct: Isometry3<f64>) -> Self {
        Self {
            bone,
            robot_from_ct,
            rms_m: 2e-4,
            weakest_constraint: 0.3,
            predicted_tre_m: 2e-4,
            inliers: 200,
        }
    }

    /// As a wire message of a registration of `model` (the plan's: `BonePlan::model_id`),
    /// from [`SIM_PUBLISHER`].
    pub fn message(&self, model: ModelId, sequence: u64) -> RegistrationMsg {
        RegistrationMsg::new(
            &RegistrationSummary {
                bone: self.bone,
                model,
                robot_from_ct: self.robot_from_ct,
                rms_m: self.rms_m,
                weakest_constraint: self.weakest_constraint,
                predicted_tre_m: self.predicted_tre_m,
                inliers: self.inliers,
                outliers: 0,
                valid: true,
            },
            SIM_PUBLISHER,
            sequence,
            1,
            0,
        )
    }

    /// The registration's identity as a message of `model` (what the controller's
    /// trajectory must be planned for).
    pub fn id(&self, model: ModelId) -> u64 {
        self.message(model, 1).registration_id()
    }
}

/// How the run went.
#[derive(Debug)]
pub struct JobOutcome {
    /// Per bone, the cut's evaluation.
    pub bones: Vec<BoneReport>,
    /// The loop's statistics.
    pub report: LoopReport,
    /// Why motion stopped, when it did.
    pub stop_reason: Option<&'static str>,
    /// Simulated time, s.
    pub simulated_s: f64,
    /// Wall time of the loop, s.
    pub wall_s: f64,
    /// Simulated time spent on each plane.
    pub plane_times: PlaneClock,
    /// The world, for images and meshes.
    pub stage: Stage,
    /// The telemetry records, when kept.
    pub telemetry: Vec<Telemetry>,
    /// What the gate measured of the arm, per what it was doing.
    pub measured: MeasuredStats,
}

/// What the arm was doing, for [`MeasuredStats`]: the path's segment kinds, the transfer and
/// rejoin moves, jog, a stop (protective stop or fault, braking and at rest), and holding
/// (everything else: boot, ready, paused at rest).
pub const ACTIVITIES: [&str; 11] = [
    "rapid", "approach", "plunge", "cut", "lift", "retract", "transfer", "rejoin", "jog",
    "stopping", "holding",
];

/// The gate's measurements of the real arm during one activity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeasuredRow {
    /// One of [`ACTIVITIES`].
    pub activity: &'static str,
    /// Control cycles.
    pub cycles: u64,
    /// Largest distance of the measured burr from the released path (the gate's tracking
    /// error, `Decision::tracking_error_m`), mm.
    pub max_tracking_error_mm: f64,
    /// Smallest clearance of the measured burr to the context's geometric limits
    /// (`Decision::measured_clearance_m`; negative beyond a limit), mm.
    pub min_measured_clearance_mm: Option<f64>,
    /// Largest measured joint speed over its gate limit.
    pub max_joint_speed_ratio: f64,
}

/// [`MeasuredRow`]s of a run, in the order of [`ACTIVITIES`] (allocation-free while running).
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredStats {
    rows: [MeasuredRow; ACTIVITIES.len()],
}

impl Default for MeasuredStats {
    fn default() -> Self {
        MeasuredStats {
            rows: ACTIVITIES.map(|activity| MeasuredRow {
                activity,
                cycles: 0,
                max_tracking_error_mm: 0.0,
                min_measured_clearance_mm: None,
                max_joint_speed_ratio: 0.0,
            }),
        }
    }
}

impl MeasuredStats {
    /// Counts one cycle.
    pub fn record(&mut self, ctl: &Controller, report: &StepReport, qd_measured: &safety::Joints) {
        let activity = match report.mode {
            Mode::ProtectiveStop | Mode::Fault => "stopping",
            Mode::Jog => "jog",
            _ if report.decision.outcome.is_stop() => "stopping",
            Mode::Executing | Mode::Paused if report.decision.outcome != safety::Outcome::Hold => {
                ctl.position().map_or("holding", |p| p.segment)
            }
            Mode::Executing
            | Mode::Paused
            | Mode::Boot
            | Mode::Idle
            | Mode::Ready
            | Mode::Done
            | Mode::ShuttingDown => "holding",
        };
        let Some(row) = self.rows.iter_mut().find(|r| r.activity == activity) else {
            return;
        };
        let d = &report.decision;
        row.cycles += 1;
        if let Some(e) = d.tracking_error_m {
            row.max_tracking_error_mm = row.max_tracking_error_mm.max(e * 1e3);
        }
        if let Some(c) = d.measured_clearance_m {
            let c = c * 1e3;
            row.min_measured_clearance_mm =
                Some(row.min_measured_clearance_mm.map_or(c, |m| m.min(c)));
        }
        let lim = &ctl.gate().config().joints.max_velocity_rad_s;
        for (v, l) in qd_measured.iter().zip(lim) {
            row.max_joint_speed_ratio = row.max_joint_speed_ratio.max(v.abs() / l);
        }
    }

    /// The activities seen.
    pub fn rows(&self) -> Vec<MeasuredRow> {
        self.rows.iter().filter(|r| r.cycles > 0).copied().collect()
    }

    /// Adds another run's figures.
    pub fn merge(&mut self, other: &MeasuredStats) {
        for (a, b) in self.rows.iter_mut().zip(&other.rows) {
            a.cycles += b.cycles;
            a.max_tracking_error_mm = a.max_tracking_error_mm.max(b.max_tracking_error_mm);
            a.min_measured_clearance_mm =
                match (a.min_measured_clearance_mm, b.min_measured_clearance_mm) {
                    (Some(x), Some(y)) => Some(x.min(y)),
                    (x, y) => x.or(y),
                };
            a.max_joint_speed_ratio = a.max_joint_speed_ratio.max(b.max_joint_speed_ratio);
        }
    }

    /// The rows as a table (activity, cycles, tracking mm, measured clearance mm, speed ratio).
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<10} {:>9} {:>12} {:>14} {:>11}\n",
            "activity", "cycles", "tracking_mm", "meas_clear_mm", "speed/limit"
        );
        for r in self.rows.iter().filter(|r| r.cycles > 0) {
            out.push_str(&format!(
                "{:<10} {:>9} {:>12.4} {:>14} {:>11.3}\n",
                r.activity,
                r.cycles,
                r.max_tracking_error_mm,
                r.min_measured_clearance_mm
                    .map_or("-".to_string(), |c| format!("{c:.4}")),
                r.max_joint_speed_ratio
            ));
        }
        out
    }
}

/// The loop's view of a simulated job: the arm, the sensor and the fixed registrations.
pub type SimIo<'a> = Io<'a, SimArm<Puma560>, SimForceSensor, FixedRegistrations, SimBoneMonitor>;

/// Hooks of a simulated job: [`LoopHooks`] over the simulated backends (scripts, fault
/// injection through `io.robot`, `io.ft`, `io.registrations` and the world behind
/// `io.robot.world()`, progress).
pub trait JobHooks:
    LoopHooks<SimArm<Puma560>, SimForceSensor, FixedRegistrations, SimBoneMonitor>
{
}

impl<T: LoopHooks<SimArm<Puma560>, SimForceSensor, FixedRegistrations, SimBoneMonitor>> JobHooks
    for T
{
}

/// Options of a job run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JobOptions {
    /// Seed of the arm's and sensor's noise.
    pub seed: u64,
    /// The longest simulated time, s.
    pub max_simulated_s: f64,
    /// End this long after the arm came to rest in a protective stop, s.
    pub after_stop_s: f64,
    /// Start the job as soon as it is Ready (with the enabling device held).
    pub auto_start: bool,
    /// Power the drives once start-up is done (the unattended operator's `power on`, in the
    /// log); off only for runs about the drives staying off after boot.
    pub power_on: bool,
    /// Keep the telemetry records in the outcome.
    pub keep_telemetry: bool,
}

impl Default for JobOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            max_simulated_s: 6.0 * 3600.0,
            after_stop_s: 1.0,
            auto_start: true,
            power_on: true,
            keep_telemetry: false,
        }
    }
}

/// Adds up the simulated time the job spends on each plane (bone, plane index).
#[derive(Debug, Clone, Default)]
pub struct PlaneClock {
    times: Vec<(Bone, usize, f64)>,
    last_now: Option<u64>,
}

impl PlaneClock {
    /// Counts the time since the last call toward the plane being executed, if any.
    /// Allocates only on the first cycle of a new plane (a dozen times a job).
    pub fn tick(&mut self, ctl: &Controller, mode: Mode, now_ns: u64) {
        let dt = self
            .last_now
            .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9);
        self.last_now = Some(now_ns);
        if let (Mode::Executing, Some((bone, plane, _, _))) = (mode, ctl.progress()) {
            match self
                .times
                .iter_mut()
                .find(|(b, p, _)| *b == bone && *p == plane)
            {
                Some(e) => e.2 += dt,
                None => self.times.push((bone, plane, dt)),
            }
        }
    }

    /// Simulated time per (bone, plane), s.
    pub fn times(&self) -> &[(Bone, usize, f64)] {
        &self.times
    }

    /// Time on plane `plane` of `bone`, s.
    pub fn time_of(&self, bone: Bone, plane: usize) -> f64 {
        self.times
            .iter()
            .find(|(b, p, _)| *b == bone && *p == plane)
            .map_or(0.0, |e| e.2)
    }
}

struct Bridge<'a, H> {
    hooks: &'a mut H,
    auto_start: bool,
    power_on: bool,
    planes: PlaneClock,
    measured: MeasuredStats,
    telemetry: Option<(&'a Receiver<Telemetry>, &'a mut Vec<Telemetry>)>,
}

impl<H: JobHooks> LoopHooks<SimArm<Puma560>, SimForceSensor, FixedRegistrations, SimBoneMonitor>
    for Bridge<'_, H>
{
    fn before_cycle(&mut self, ctl: &mut Controller, io: &mut SimIo<'_>, now_ns: u64) -> bool {
        self.hooks.before_cycle(ctl, io, now_ns)
    }

    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut SimIo<'_>,
        report: &StepReport,
        now_ns: u64,
    ) -> bool {
        if self.power_on
            && matches!(report.mode, Mode::Idle | Mode::Ready)
            && ctl.awaiting_power_on()
        {
            ctl.command_unattended(now_ns, OperatorCommand::PowerOn);
        }
        controller::app::session::unattended_operator(self.auto_start, ctl, report.mode, now_ns);
        self.planes.tick(ctl, report.mode, now_ns);
        self.measured
            .record(ctl, report, &io.robot.servo().measured().qd_rad_s);
        if let Some((rx, out)) = self.telemetry.as_mut() {
            out.extend(rx.try_iter());
        }
        self.hooks.after_cycle(ctl, io, report, now_ns)
    }

    fn injected_delay_ns(&mut self) -> u64 {
        self.hooks.injected_delay_ns()
    }
}

/// Plans every bone for the registration the controller is given, puts the stage's arm at the
/// first trajectory's start, and runs the job until done, stopped, or out of time; then
/// evaluates the cuts. Simulated time that wakes every cycle on its deadline.
pub fn run_job<H: JobHooks>(
    theatre: &Theatre,
    true_poses: &[Isometry3<f64>],
    given: &[GivenRegistration],
    opts: &JobOptions,
    hooks: &mut H,
) -> Result<JobOutcome, Error> {
    run_job_on(theatre, true_poses, given, opts, hooks, StepClock::new(0))
}

/// [`run_job`] on a given simulated clock: a [`controller::rt::TraceClock`] replays the late
/// and skipped wake-ups of a recorded machine (the simulated arm moves on the same time).
pub fn run_job_on<H: JobHooks, C: DelayableClock>(
    theatre: &Theatre,
    true_poses: &[Isometry3<f64>],
    given: &[GivenRegistration],
    opts: &JobOptions,
    hooks: &mut H,
    clock: C,
) -> Result<JobOutcome, Error> {
    run_job_with_inbox(
        theatre,
        true_poses,
        given,
        opts,
        hooks,
        clock,
        bounded(controller::app::INBOX_CAPACITY),
    )
}

/// [`run_job_on`] with the loop's inbox of planned bones given: the hooks keep a sender to
/// hand the loop a bone planned for a new registration, as the session's planner does
/// ([`crate::run::recovery::InProcess`]).
pub fn run_job_with_inbox<H: JobHooks, C: DelayableClock>(
    theatre: &Theatre,
    true_poses: &[Isometry3<f64>],
    given: &[GivenRegistration],
    opts: &JobOptions,
    hooks: &mut H,
    mut clock: C,
    (planned_tx, inbox): (Sender<Box<PlannedBone>>, Receiver<Box<PlannedBone>>),
) -> Result<JobOutcome, Error> {
    let mut regs = FixedRegistrations::new();
    let mut q0 = None;
    for g in given {
        let tb = theatre
            .bone(g.bone)
            .ok_or_else(|| Error::Setup(format!("no plan for the {}", g.bone.name())))?;
        let msg = g.message(tb.plan.model_id(), 1);
        let id = msg.registration_id();
        let planned =
            plan_bone(&tb.plan, &Puma560::corke(), &g.robot_from_ct, id).map_err(|f| {
                Error::Setup(format!(
                    "{}: cannot cut: {}",
                    tb.plan.plan.source.display(),
                    f.message
                ))
            })?;
        q0.get_or_insert(planned.trajectory.start_joints());
        planned_tx
            .send(Box::new(planned))
            .map_err(|_| Error::Setup("planned channel closed".into()))?;
        regs.publish(g.bone, msg);
    }
    let q0 = q0.ok_or_else(|| Error::Setup("no registration given".into()))?;
    let order: Vec<_> = theatre.bones.iter().map(|b| b.plan.binding()).collect();
    let Wired {
        mut ctl,
        // Open until the run ends (the hooks may hold a clone to hand in replanned bones).
        planned: _planned_tx,
        recycled,
        telemetry: trx,
    } = Wiring::new(theatre.config.clone(), theatre.arm, order)
        .inbox((planned_tx, inbox))
        .build()
        .map_err(|e| Error::Setup(e.to_string()))?;
    let mut stage = theatre.instantiate(true_poses, q0, opts.seed);
    {
        use controller::hw::ForceSensor;
        stage
            .ft
            .tare()
            .map_err(|e| Error::Setup(format!("sensor tare: {e}")))?;
    }
    let limits = LoopLimits {
        duration_ns: Some((opts.max_simulated_s * 1e9) as u64),
        max_cycles: None,
        until_done: true,
        after_stop_ns: Some((opts.after_stop_s * 1e9) as u64),
        // The simulated world is evaluated as the limit leaves it (sessions shut down).
        shutdown_at_end: false,
    };
    let mut kept = Vec::new();
    let wall = Instant::now();
    let (report, plane_times, measured) = {
        let mut bridge = Bridge {
            hooks,
            auto_start: opts.auto_start,
            power_on: opts.power_on,
            planes: PlaneClock::default(),
            measured: MeasuredStats::default(),
            telemetry: opts.keep_telemetry.then_some((&trx, &mut kept)),
        };
        let mut io = Io {
            robot: &mut stage.arm,
            ft: &mut stage.ft,
            registrations: &mut regs,
            bone_monitor: &mut stage.monitor,
        };
        let r = run_loop(&mut ctl, &mut clock, &mut io, limits, &mut bridge);
        (r, bridge.planes, bridge.measured)
    };
    let wall_s = wall.elapsed().as_secs_f64();
    if opts.keep_telemetry {
        kept.extend(trx.try_iter());
    }
    drop(recycled);
    let bones = stage.world.borrow_mut().evaluate(&EvalParams::default());
    Ok(JobOutcome {
        bones,
        simulated_s: report.elapsed_ns as f64 * 1e-9,
        stop_reason: ctl.stop_reason(),
        report,
        wall_s,
        plane_times,
        stage,
        telemetry: kept,
        measured,
    })
}
