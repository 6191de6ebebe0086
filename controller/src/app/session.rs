//! A controller session: everything around the loop that `tka-controller run` (and the
//! simulated surgery) needs — the plans, the telemetry logger, the operator's stdin and
//! iceoryx2 interfaces, the registration supervisor and planner, the real-time set-up, and the
//! loop thread itself — started in order and stopped in reverse.
//!
//! The controller is wired ([`super::Wiring`]) before any thread starts, its channels' far ends
//! handed to the planner and the logger, and moved into the loop thread. The backends are built
//! by a factory *inside* the loop thread, because serial drivers and the simulator's world are
//! not `Send` (and iceoryx2 ports must live in the thread that uses them).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde::Serialize;
use wire::ipc::Isolation;

use super::ipc::{IpcRegistrations, LinkBoard, spawn_background};
use super::runner::{DelayableClock, EndReason, LoopHooks, LoopLimits, run_loop};
use super::{
    AppError, BonePlan, Controller, ControllerConfig, Io, LoopReport, ShutdownReport, SignalFlags,
    SignalWatch, Wired, Wiring, plan_bone,
};
use crate::hw::{ForceSensor, RobotBackend};
use crate::kinematics::Puma560;
use crate::modes::Mode;
use crate::operator;
use crate::rt::sched::{self, RtSetup};
use crate::rt::{Percentiles, alloc};
use crate::telemetry::{self, RunSummary};

/// How to run a session.
#[derive(Debug, Clone)]
pub struct SessionConfig {
    /// Plan files, in the order their bones are cut.
    pub plans: Vec<PathBuf>,
    /// Reads the plans' model files (the executable's mesh reader).
    pub read_model: super::ReadModel,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Registration service name (`tka-register --publish --service`).
    pub registration_service: String,
    /// Operator service name; `None` disables the iceoryx2 operator interface.
    pub operator_service: Option<String>,
    /// Read operator commands from stdin.
    pub stdin: bool,
    /// Telemetry log (JSON lines). An existing file is refused unless `overwrite_log`.
    pub log: Option<PathBuf>,
    /// Replace an existing telemetry log (`--overwrite-log`).
    pub overwrite_log: bool,
    /// Log every Nth cycle (and every notable one).
    pub log_every: u32,
    /// Hold the enabling device and start the job as soon as it is Ready.
    pub auto_start: bool,
    /// End after this long (loop time), s.
    pub duration_s: Option<f64>,
    /// End when the job is done.
    pub until_done: bool,
    /// End this long after the arm came to rest in a protective stop or a fault, s.
    pub after_stop_s: Option<f64>,
    /// Try SCHED_FIFO and mlockall for the loop thread.
    pub realtime: bool,
    /// Pin the loop thread to this CPU (with `realtime`).
    pub realtime_cpu: Option<usize>,
    /// iceoryx2 isolation (tests); `None` uses the environment or the defaults.
    pub isolation: Option<Isolation>,
    /// The e-stop and the enabling device are hardware inputs of the robot backend (the serial
    /// servo link): software may press the e-stop but never release it nor enable motion, and
    /// `auto_start` is refused.
    pub hardware_inputs: bool,
    /// SIGINT and SIGTERM end the run with a controlled stop instead of ending the process
    /// (`tka-controller run`; off for sessions inside other programs and tests).
    pub handle_signals: bool,
}

/// What a session reports at the end (the STATS.json of `tka-controller run`).
#[derive(Debug, Clone, Serialize)]
pub struct SessionReport {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Cycles run.
    pub cycles: u64,
    /// Deadlines missed.
    pub overruns: u64,
    /// Longest streak of overrunning cycles.
    pub max_overrun_streak: u32,
    /// Wake-up lateness, µs.
    pub lateness_us: Percentiles,
    /// Compute time per cycle, µs.
    pub compute_us: Percentiles,
    /// Heap allocations (and reallocations) on the loop thread after its first cycle began.
    pub allocations_after_start: u64,
    /// Heap frees on the loop thread after its first cycle began.
    pub frees_after_start: u64,
    /// Telemetry records dropped (channel full), both classes.
    pub telemetry_dropped: u64,
    /// Cycle records dropped.
    pub telemetry_dropped_cycles: u64,
    /// Events (transitions, refusals, notes) dropped: 0 unless the logger stalled for
    /// longer than its reserve of 1024 events lasts.
    pub telemetry_dropped_events: u64,
    /// Why motion stopped, when it did (a gate reason code or a hardware fault).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop_reason: Option<&'static str>,
    /// Mode at the end.
    pub final_mode: Mode,
    /// Why the run ended: `limit`, `done`, `stopped` or `quit`.
    pub end: &'static str,
    /// Loop time from the first to the last cycle, s.
    pub elapsed_s: f64,
    /// Errors the robot and force-sensor backends reported.
    pub robot_errors: u64,
    /// See `robot_errors`.
    pub force_sensor_errors: u64,
    /// What the real-time set-up achieved (`None` when not asked for).
    pub realtime: Option<RtSetup>,
    /// How often the job paused, by cause.
    pub pauses: Vec<(&'static str, u32)>,
    /// How the run's shutdown went: cause, the arm at rest and the drives off (ms after the
    /// request), confirmed by the drives.
    pub shutdown: Option<ShutdownReport>,
}

/// The backends and hooks a factory builds in the loop thread.
#[derive(Debug)]
pub struct Rigging<R, F, H, B = crate::hw::NoBoneMonitor> {
    /// The arm.
    pub robot: R,
    /// The force sensor.
    pub ft: F,
    /// Hooks around each cycle.
    pub hooks: H,
    /// The bone-motion monitor ([`crate::hw::NoBoneMonitor`] on a rig without one).
    pub bone_monitor: B,
}

/// What a backend factory is given.
#[derive(Debug, Clone)]
pub struct RigContext {
    /// The arm model (tool included).
    pub arm: Puma560,
    /// The controller configuration.
    pub config: ControllerConfig,
    /// Joints to start from: the start of the first bone's trajectory at its default placement.
    pub q0_rad: safety::Joints,
    /// The plans.
    pub plans: Vec<BonePlan>,
}

/// The unattended operator of `--auto-start`: powers the drives after start-up, holds the
/// enabling device, starts the job once Ready, and resumes a pause once its cause is gone (the
/// registrations usable again, no new registration waiting for acceptance, the arm at rest) —
/// it never accepts a registration nor resets a protective stop. Its commands are in the log
/// (`unattended_operator` notes). The same hook polls the signal flags.
#[derive(Debug)]
struct AutoStart<H> {
    inner: H,
    enabled: bool,
    counting: bool,
    paused_since: Option<u64>,
    signals: Option<SignalWatch>,
}

/// How long the unattended operator waits in a pause before resuming, ns.
const AUTO_RESUME_AFTER_NS: u64 = 500_000_000;

impl<R, F, S, M, H: LoopHooks<R, F, S, M>> LoopHooks<R, F, S, M> for AutoStart<H> {
    fn before_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut Io<'_, R, F, S, M>,
        now_ns: u64,
    ) -> bool {
        if !self.counting {
            // Set-up is over: from the first cycle on, every allocation on this thread counts.
            alloc::count_this_thread(true);
            self.counting = true;
        }
        if let Some(cause) = self.signals.as_ref().and_then(SignalWatch::poll) {
            ctl.request_shutdown(now_ns, cause);
        }
        self.inner.before_cycle(ctl, io, now_ns)
    }

    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut Io<'_, R, F, S, M>,
        report: &super::StepReport,
        now_ns: u64,
    ) -> bool {
        unattended_operator(self.enabled, ctl, report.mode, now_ns);
        if self.enabled && report.mode == Mode::Paused {
            let since = *self.paused_since.get_or_insert(now_ns);
            if now_ns.saturating_sub(since) >= AUTO_RESUME_AFTER_NS
                && ctl.registrations_usable()
                && ctl.awaiting_acceptance().is_none()
                && ctl
                    .command_unattended(now_ns, crate::modes::OperatorCommand::Resume)
                    .taken
            {
                self.paused_since = None;
            }
        } else {
            self.paused_since = None;
        }
        self.inner.after_cycle(ctl, io, report, now_ns)
    }

    fn injected_delay_ns(&mut self) -> u64 {
        self.inner.injected_delay_ns()
    }
}

/// Where the arm waits at the start of a session: where the first bone's trajectory would start
/// at its default placement (a simulated operating room draws its arm's errors around it).
pub fn waiting_joints(first: &BonePlan) -> Result<safety::Joints, AppError> {
    Ok(plan_bone(
        first,
        &Puma560::corke(),
        &first.plan.default_robot_from_ct,
        0,
    )
    .map_err(|f| AppError::Plan(format!("{}: {}", first.plan.source.display(), f.message)))?
    .trajectory
    .start_joints())
}

/// What the unattended operator does after a cycle in `mode` (when `enabled`): powers the
/// drives once start-up is done, then holds the enabling device and starts the job once Ready.
/// Shared by `--auto-start` and the simulator's unattended runs; every command it gives is
/// logged as an `unattended_operator` note.
pub fn unattended_operator(enabled: bool, ctl: &mut Controller, mode: Mode, now_ns: u64) {
    use crate::modes::OperatorCommand as Op;
    if !enabled {
        return;
    }
    if matches!(mode, Mode::Idle | Mode::Ready) && ctl.awaiting_power_on() {
        ctl.command_unattended(now_ns, Op::PowerOn);
    }
    if mode == Mode::Ready && !ctl.awaiting_power_on() {
        if !ctl.enabling_held() {
            ctl.command_unattended(now_ns, Op::EnableHeld);
        }
        ctl.command_unattended(now_ns, Op::Start);
    }
}

/// Runs a session: the loop on `clock` with the backends `make` builds, until a limit.
pub fn run_session<C, R, F, H, M>(
    cfg: &SessionConfig,
    clock: C,
    make: M,
) -> Result<SessionReport, AppError>
where
    C: DelayableClock + Send + 'static,
    R: RobotBackend,
    F: ForceSensor,
    H: LoopHooks<R, F, IpcRegistrations>,
    M: FnOnce(&RigContext) -> Result<Rigging<R, F, H>, AppError> + Send + 'static,
{
    run_session_with(cfg, clock, make, |_, _| ()).map(|(r, ())| r)
}

/// [`run_session`], then `finish` in the loop thread with the backends and the controller as
/// the loop left them (the simulator evaluates its bones there: its world is not `Send`).
pub fn run_session_with<C, R, F, H, B, M, T, Fin>(
    cfg: &SessionConfig,
    clock: C,
    make: M,
    finish: Fin,
) -> Result<(SessionReport, T), AppError>
where
    C: DelayableClock + Send + 'static,
    R: RobotBackend,
    F: ForceSensor,
    H: LoopHooks<R, F, IpcRegistrations, B>,
    B: crate::hw::BoneMonitor,
    M: FnOnce(&RigContext) -> Result<Rigging<R, F, H, B>, AppError> + Send + 'static,
    T: Send + 'static,
    Fin: FnOnce(&mut Rigging<R, F, H, B>, &Controller) -> T + Send + 'static,
{
    if cfg.plans.is_empty() {
        return Err(AppError::Config("at least one --plan is needed".into()));
    }
    if cfg.auto_start && cfg.hardware_inputs {
        return Err(AppError::Config(
            "--auto-start is refused with hardware safety inputs (--backend serial): the \
             enabling device and the e-stop are the surgeon's, at the robot; no software holds \
             them"
                .into(),
        ));
    }
    let plans = cfg
        .plans
        .iter()
        .map(|p| BonePlan::load(p, cfg.read_model))
        .collect::<Result<Vec<_>, _>>()?;
    // One tool for every plan; each bone takes registrations of its plan's model files only
    // (hashed once, here).
    let mut wiring = Wiring::for_plans(&plans, cfg.rate_hz)?.inbox_capacity(4);
    wiring.config.telemetry_every = cfg.log_every.max(1);
    if cfg.hardware_inputs {
        wiring.config.safety_inputs = super::InputSource::Hardware;
    }
    let (arm, config) = (wiring.arm, wiring.config.clone());
    let q0_rad = waiting_joints(&plans[0])?;

    let isolation = cfg.isolation.clone().or_else(Isolation::from_env);
    let ipc_config =
        wire::ipc::config(isolation.as_ref()).map_err(|e| AppError::Ipc(e.to_string()))?;

    // The controller and its channels: the operator's port, the planner's ends (inbox and
    // recycling) and the logger's.
    // Each client with its own reply channel: stdin's answers are not the server's.
    let (port, [stdin_client, ipc_client]) = operator::channels::<2>();
    let wiring = wiring.operator(port);
    let wiring = match cfg.log {
        Some(_) => wiring,
        None => wiring.discard_telemetry(),
    };
    let Wired {
        ctl,
        planned: planned_tx,
        recycled: recycle_rx,
        telemetry: telemetry_rx,
    } = wiring.build()?;

    // Telemetry and its logger.
    let summary_slot: Arc<std::sync::Mutex<Option<RunSummary>>> = Arc::default();
    let logger = match &cfg.log {
        Some(path) => {
            let slot = summary_slot.clone();
            let logger =
                telemetry::spawn_logger(path, cfg.overwrite_log, telemetry_rx, move || {
                    slot.lock().ok().and_then(|mut s| s.take())
                })
                .map_err(|e| {
                    if e.kind() == std::io::ErrorKind::AlreadyExists {
                        AppError::Config(format!(
                            "{}: the telemetry log exists; refusing to overwrite the record of an \
                         earlier run (choose another --log, remove it, or pass --overwrite-log)",
                            path.display()
                        ))
                    } else {
                        AppError::Config(format!("{}: {e}", path.display()))
                    }
                })?;
            Some(logger)
        }
        None => None,
    };

    // SIGINT and SIGTERM: from here on they end the run with a controlled stop.
    let signal_flags = if cfg.handle_signals {
        Some(SignalFlags::register().map_err(|e| AppError::Thread(format!("signals: {e}")))?)
    } else {
        None
    };
    let signals = signal_flags.as_ref().map(SignalFlags::watch);

    // Operator interfaces.
    let stop_flag = Arc::new(AtomicBool::new(false));
    if cfg.stdin {
        operator::spawn_stdin_reader(stdin_client).map_err(|e| AppError::Thread(e.to_string()))?;
    }
    let op_server = match &cfg.operator_service {
        Some(name) => Some(
            operator::spawn_ipc_server(
                ipc_config.clone(),
                name.clone(),
                ipc_client,
                stop_flag.clone(),
            )
            .map_err(|e| AppError::Thread(e.to_string()))?,
        ),
        None => None,
    };

    // Registration supervisor and planner.
    let board = Arc::new(LinkBoard::default());
    let (background, regs) = spawn_background(
        ipc_config.clone(),
        cfg.registration_service.clone(),
        plans.clone(),
        Puma560::corke(),
        board.clone(),
        planned_tx,
        recycle_rx,
    )?;

    let ctx = RigContext {
        arm,
        config: config.clone(),
        q0_rad,
        plans,
    };
    let limits = LoopLimits {
        duration_ns: cfg.duration_s.map(|s| (s * 1e9) as u64),
        max_cycles: None,
        until_done: cfg.until_done,
        after_stop_ns: cfg.after_stop_s.map(|s| (s * 1e9) as u64),
        // A session never ends with the arm moving or the drives on.
        shutdown_at_end: true,
    };
    let realtime = cfg.realtime;
    let realtime_cpu = cfg.realtime_cpu;
    let auto_start = cfg.auto_start;
    let loop_thread = std::thread::Builder::new()
        .name("tka-loop".into())
        .spawn(
            move || -> Result<(LoopReport, Controller, Option<RtSetup>, alloc::AllocCounts, T), AppError> {
                let rt =
                    realtime.then(|| sched::setup(sched::DEFAULT_PRIORITY, true, realtime_cpu));
                if let Some(r) = &rt {
                    eprintln!("tka-controller: {}", r.describe());
                }
                let rigging = make(&ctx)?;
                let mut regs = regs;
                let mut ctl = ctl;
                let mut clock = clock;
                let before = alloc::counts();
                let Rigging {
                    robot,
                    ft,
                    hooks,
                    bone_monitor,
                } = rigging;
                let (mut robot, mut ft, mut bone_monitor) = (robot, ft, bone_monitor);
                let mut hooks = AutoStart {
                    inner: hooks,
                    enabled: auto_start,
                    counting: false,
                    paused_since: None,
                    signals,
                };
                let report = {
                    let mut io = Io {
                        robot: &mut robot,
                        ft: &mut ft,
                        registrations: &mut regs,
                        bone_monitor: &mut bone_monitor,
                    };
                    run_loop(&mut ctl, &mut clock, &mut io, limits, &mut hooks)
                };
                alloc::count_this_thread(false);
                let allocations = alloc::counts().since(&before);
                let mut rigging = Rigging {
                    robot,
                    ft,
                    hooks: hooks.inner,
                    bone_monitor,
                };
                let finished = finish(&mut rigging, &ctl);
                Ok((report, ctl, rt, allocations, finished))
            },
        )
        .map_err(|e| AppError::Thread(e.to_string()))?;
    let joined = loop_thread
        .join()
        .map_err(|_| AppError::Thread("the loop thread panicked".into()))?;
    stop_flag.store(true, std::sync::atomic::Ordering::Release);
    let bg = background.stop();
    if let Some(h) = op_server {
        let _ = h.join();
    }
    let (report, ctl, rt, allocations, finished) = joined?;
    bg.map_err(AppError::Ipc)?;

    let stats = &report.stats;
    let (robot_errors, force_sensor_errors) = ctl.hardware_errors();
    let out = SessionReport {
        rate_hz: cfg.rate_hz,
        cycles: stats.cycles,
        overruns: stats.overruns,
        max_overrun_streak: stats.max_overrun_streak,
        lateness_us: stats.lateness.percentiles(),
        compute_us: stats.compute.percentiles(),
        allocations_after_start: allocations.allocations + allocations.reallocations,
        frees_after_start: allocations.frees,
        telemetry_dropped: ctl.telemetry_dropped(),
        telemetry_dropped_cycles: ctl.telemetry_dropped_by_class().cycles,
        telemetry_dropped_events: ctl.telemetry_dropped_by_class().events,
        stop_reason: ctl.stop_reason(),
        final_mode: report.final_mode,
        end: match report.end {
            EndReason::Limit => "limit",
            EndReason::Done => "done",
            EndReason::Stopped => "stopped",
            EndReason::Quit => "quit",
        },
        elapsed_s: report.elapsed_ns as f64 * 1e-9,
        robot_errors,
        force_sensor_errors,
        realtime: rt,
        pauses: ctl.pauses().iter().map(|(c, n)| (c.code(), *n)).collect(),
        shutdown: ctl.shutdown_report(),
    };
    if let Ok(mut s) = summary_slot.lock() {
        *s = Some(RunSummary {
            kind: "summary",
            cycles: out.cycles,
            overruns: out.overruns,
            lateness_us: out.lateness_us,
            compute_us: out.compute_us,
            telemetry_dropped: out.telemetry_dropped,
            telemetry_dropped_cycles: out.telemetry_dropped_cycles,
            telemetry_dropped_events: out.telemetry_dropped_events,
            final_mode: out.final_mode,
            stop_reason: out.stop_reason,
        });
    }
    // The controller holds the last telemetry sender: dropping it lets the logger finish.
    drop(ctl);
    if let Some(h) = logger {
        h.join()
            .map_err(|_| AppError::Thread("the logger thread panicked".into()))?
            .map_err(|e| AppError::Config(format!("telemetry log: {e}")))?;
    }
    Ok((out, finished))
}
