//! The registration link's faults across processes, as in the operating room: the registration
//! process killed mid-cut, replaced mid-cut by another process with another registration, and
//! the controller's own supervisor thread hanging.
//!
//! The tibia is digitized at its true pose and registered by a `tka-register register …
//! --publish` **process** (started as `tka-sim surgery` starts it, in its own iceoryx2
//! namespace); the controller's session (`controller::app::session`, the code of
//! `tka-controller run`, with its supervisor thread) plans the tibia for the published
//! registration and mills it on the simulated rig. Mid-cut, on a roughing layer:
//!
//! - **killed**: the process is killed with SIGKILL — no chance to say goodbye;
//! - **re-registration**: the process is stopped (SIGTERM) and a second `tka-register`
//!   process registers the same points through a tracker calibration 3 mm off and publishes
//!   that: a new publisher, starting again at sequence 1, with another registration;
//! - **supervisor hung**: the supervisor thread stops writing its verdicts
//!   (`LinkBoard::suspend_supervisor`), while the publisher is fine.
//!
//! The loop runs on simulated time, faster than real time, until the injection; from then on
//! it is paced to the wall clock, because the supervisor judges the publisher on the wall clock
//! (iceoryx2's dead-node check every 50 ms, a heartbeat older than 1 s, a verdict older than
//! 250 ms): detection and stop times are then real times. The controller must pause (the job
//! halts, the gate brakes the arm to rest on its path) with the reason in its log. Once the arm
//! has waited half a second, the operator presses Resume: after a kill or a hung supervisor the
//! gate's own check of the publisher must stop the arm again (category 2) before it moves; after
//! a re-registration the controller must have replanned for the new registration and refuse to
//! resume until the operator accepts it, keeping the old one in use meanwhile.

use std::cell::{Cell, RefCell};
use std::path::Path;
use std::process::Child;
use std::rc::Rc;
use std::time::{Duration, Instant};

use controller::app::ipc::{IpcRegistrations, SUPERVISOR_PERIOD};
use controller::app::session::{RigContext, Rigging, SessionConfig, run_session_with};
use controller::app::{AppError, Controller, LoopHooks, StepReport, plane_centres_ct};
use controller::hw::ForceSensor;
use controller::kinematics::Puma560;
use controller::modes::{Mode, OperatorCommand};
use controller::registration_intake::VERDICT_MAX_AGE_NS;
use controller::rt::StepClock;
use nalgebra::Vector3;
use registration::ipc::Isolation;
use registration::wire::Bone;
use rustix::process::{Pid, Signal, kill_process};
use serde_json::Value;

use super::cutting::mid_cut;
use super::probe::{BonePlanes, InjectFn, Measure, Probe, Script, StageIo};
use super::verdict::{Check, Expect, FaultResult, Log, LogExpect, Reaction, assess};
use super::{Campaign, Fault};
use crate::arm::SimArm;
use crate::digitizer::{Digitizer, DigitizerConfig, write_case};
use crate::error::Error;
use crate::evaluate::{BoneReport, EvalParams};
use crate::ft::SimForceSensor;
use crate::monitor::SimBoneMonitor;
use crate::run::registrars::{RegistrarSpec, Registrars, write_points_csv};

/// The roughing layer the fault comes on (the second from the top: bone all the way).
const KILL_LAYER: usize = 1;

/// How far the second process's registration is off the first's: issue 12's 3 mm.
pub const RE_REGISTRATION_OFFSET_MM: f64 = 3.0;

/// What goes in mid-cut.
#[derive(Debug, Clone)]
enum Injection {
    /// SIGKILL to the registration process.
    Kill(Pid),
    /// SIGTERM to the registration process, and a second one started that publishes another
    /// registration.
    Replace(Pid, Box<RegistrarSpec>),
    /// The supervisor thread stops writing its verdicts.
    HangSupervisor,
}

/// What the operator's resume after the pause did.
#[derive(Debug, Clone, Copy, Default)]
struct Resume {
    /// Resume was taken.
    taken: Option<bool>,
    /// The controller's answer.
    text: &'static str,
    /// Burr centre when it was pressed.
    burr: Option<Vector3<f64>>,
}

/// What the controller showed of the second registration (re-registration only).
#[derive(Debug, Clone, Copy, Default)]
struct Seen {
    /// The registration in use before the injection.
    first_id: Option<u64>,
    /// The newest registration, once it differed from the one in use.
    new_id: Option<u64>,
    /// The controller waited for the operator's acceptance.
    awaiting: bool,
    /// A trajectory planned for the new registration arrived.
    planned_new: bool,
    /// The registration in use at the end.
    in_use_end: Option<u64>,
}

/// What the script and the hooks share in the loop thread.
#[derive(Clone, Default)]
struct Shared {
    resume: Rc<Cell<Resume>>,
    seen: Rc<Cell<Seen>>,
    wall_at_injection: Rc<Cell<Option<Instant>>>,
    /// The second registration process (re-registration), for the campaign to reap.
    second: Rc<RefCell<Option<Result<Child, String>>>>,
}

/// The loop-thread hooks: the probe, what the resume did, and the reaction on the wall clock.
struct IpcHooks {
    probe: Probe<'static, IpcRegistrations>,
    shared: Shared,
    /// Injection → reaction on the wall clock (the supervisor's clock).
    detected_wall: Option<Duration>,
}

impl LoopHooks<SimArm<Puma560>, SimForceSensor, IpcRegistrations, SimBoneMonitor> for IpcHooks {
    fn before_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut StageIo<'_, IpcRegistrations>,
        now_ns: u64,
    ) -> bool {
        self.probe.before_cycle(ctl, io, now_ns)
    }

    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut StageIo<'_, IpcRegistrations>,
        report: &StepReport,
        now_ns: u64,
    ) -> bool {
        let go_on = self.probe.after_cycle(ctl, io, report, now_ns);
        if self.detected_wall.is_none() && self.probe.m.detected_ns.is_some() {
            self.detected_wall = self.shared.wall_at_injection.get().map(|w| w.elapsed());
        }
        go_on
    }
}

/// What the loop thread hands back.
type Finished = (
    Vec<BoneReport>,
    Measure,
    Resume,
    Seen,
    Option<Duration>,
    Option<Result<Child, String>>,
);

/// The registration case of the scenario `name`: the tibia digitized at its true pose, written
/// where `tka-register` reads it; and the executable.
fn case(c: &Campaign, name: &str) -> Result<(std::path::PathBuf, std::path::PathBuf), Error> {
    let exe = c
        .opts
        .register_exe
        .clone()
        .ok_or_else(|| Error::Setup("no tka-register executable given".into()))?;
    if !exe.exists() {
        return Err(Error::Setup(format!(
            "{}: no such executable (build it: cargo build -p tka-register-cli --bin tka-register)",
            exe.display()
        )));
    }
    let tb = &c.theatre.bones[0];
    let dir = c.opts.work_dir.join(name).join(tb.bone().name());
    let cfg = DigitizerConfig {
        seed: c.opts.seed,
        ..DigitizerConfig::default()
    };
    let digitized = Digitizer::new(&tb.shape)
        .digitize(&c.true_pose, &cfg)
        .map_err(|e| Error::Setup(format!("digitizing the tibia: {e}")))?;
    write_case(&dir, &digitized, &cfg).map_err(|e| Error::Setup(e.to_string()))?;
    write_points_csv(&dir.join("targets.csv"), &plane_centres_ct(&tb.plan.plan))?;
    Ok((exe, dir))
}

/// Runs one scenario: the first registrar publishing, the session cutting, `what` mid-cut.
fn scenario(
    c: &Campaign,
    name: &str,
    what: impl FnOnce(Pid, &RegistrarSpec) -> Result<Injection, Error>,
    judge: impl FnOnce(&Campaign, Outcome<'_>) -> FaultResult,
) -> Result<FaultResult, Error> {
    let (exe, dir) = case(c, name)?;
    let isolation = Isolation::unique(&format!("faults-{name}"));
    let service = registration::wire::DEFAULT_SERVICE.to_string();
    let tb = &c.theatre.bones[0];
    // The surface mesh of the same CT: a model the plan names (registration_models).
    let model = tb.plan.plan.model.with_extension("stl");
    let spec = RegistrarSpec::new(
        &exe,
        Bone::Tibia,
        &model,
        &dir,
        &service,
        &isolation,
        c.opts.seed,
    );
    let mut registrars = Registrars(Vec::new());
    let run = spec.spawn().and_then(|child| {
        let child = spec.wait_published(child)?;
        let pid = Pid::from_child(&child);
        registrars.0.push((Bone::Tibia, child));
        let injection = what(pid, &spec)?;
        run_session(
            c,
            injection,
            pid,
            &dir,
            service,
            &isolation,
            &mut registrars,
        )
    });
    // The processes are dead or stopped (or, when the moment never came, still publishing):
    // stop and reap them.
    registrars.stop();
    isolation.cleanup();
    let (outcome, log) = run?;
    Ok(judge(c, Outcome { run: &outcome, log }))
}

/// What a session run measured.
struct Run {
    bones: Vec<BoneReport>,
    m: Measure,
    resume: Resume,
    seen: Seen,
    pid: Pid,
}

/// A run and its log, for the scenario's verdict.
struct Outcome<'a> {
    run: &'a Run,
    log: Log,
}

fn run_session(
    c: &Campaign,
    injection: Injection,
    pid: Pid,
    dir: &Path,
    service: String,
    isolation: &Isolation,
    registrars: &mut Registrars,
) -> Result<(Run, Log), Error> {
    let log_path = dir.join("telemetry.jsonl");
    let session = SessionConfig {
        read_model: registration::io::read_model_points,
        plans: vec![c.opts.tibia_plan.clone()],
        rate_hz: c.opts.rate_hz,
        registration_service: service,
        operator_service: None,
        stdin: false,
        log: Some(log_path.clone()),
        // A scratch folder of this scenario: a re-run replaces it.
        overwrite_log: true,
        log_every: 100,
        auto_start: true,
        duration_s: Some(600.0),
        until_done: true,
        after_stop_s: Some(30.0),
        realtime: false,
        realtime_cpu: None,
        isolation: Some(isolation.clone()),
        hardware_inputs: false,
        handle_signals: false,
    };
    let theatre = c.theatre.clone();
    let (pose, seed, feed) = (c.true_pose, c.opts.seed, c.feed_m_s);
    let make = move |ctx: &RigContext| -> Result<
        Rigging<SimArm<Puma560>, SimForceSensor, IpcHooks, SimBoneMonitor>,
        AppError,
    > {
        let mut stage = theatre.instantiate(&[pose], ctx.q0_rad, seed);
        stage
            .ft
            .tare()
            .map_err(|e| AppError::Config(format!("simulated sensor: {e}")))?;
        let planes = vec![
            BonePlanes::new(Bone::Tibia, &theatre.bones[0].plan.plan, &pose)
                .map_err(|e| AppError::Config(e.to_string()))?,
        ];
        let shared = Shared::default();
        let script = ipc_script(injection, feed, &shared);
        let hooks = IpcHooks {
            probe: Probe::new(script, planes, &[]),
            shared,
            detected_wall: None,
        };
        Ok(Rigging {
            robot: stage.arm,
            ft: stage.ft,
            hooks,
            bone_monitor: stage.monitor,
        })
    };
    let finish = |rig: &mut Rigging<SimArm<Puma560>, SimForceSensor, IpcHooks, SimBoneMonitor>,
                  _ctl: &Controller|
     -> Finished {
        let world = rig.robot.world().clone();
        let bones = world.borrow_mut().evaluate(&EvalParams::default());
        let h = &rig.hooks;
        (
            bones,
            h.probe.m.clone(),
            h.shared.resume.get(),
            h.shared.seen.get(),
            h.detected_wall,
            h.shared.second.borrow_mut().take(),
        )
    };
    let session_run = run_session_with(&session, StepClock::new(0), make, finish);
    let (report, (bones, mut m, resume, seen, detected_wall, second)) =
        session_run.map_err(|e| Error::Setup(format!("controller session: {e}")))?;
    match second {
        Some(Ok(child)) => registrars.0.push((Bone::Tibia, child)),
        Some(Err(e)) => return Err(Error::Setup(e)),
        None => {}
    }
    // The loop is paced to the wall clock after the injection (it may fall behind, never run
    // ahead): when the reaction came later on the wall clock than on the loop's, count the wall
    // clock's latency, by placing the injection that much before the reaction.
    if let (Some(d), Some(wall)) = (m.detected_ns, detected_wall) {
        let wall_ns = wall.as_nanos().min(u128::from(u64::MAX)) as u64;
        if m.injected_ns.is_some_and(|i| d.saturating_sub(i) < wall_ns) {
            m.injected_ns = Some(d.saturating_sub(wall_ns));
        }
    }
    let text = std::fs::read_to_string(&log_path).map_err(|e| Error::io(&log_path, e))?;
    let log = Log::from_jsonl(&text, report.stop_reason);
    Ok((
        Run {
            bones,
            m,
            resume,
            seen,
            pid,
        },
        log,
    ))
}

/// The injection mid-cut, time paced to the wall clock from then on, the operator's resume
/// once the arm has waited half a second (after a re-registration: once the new registration
/// is planned too), and the end of the run 0.3 s after it.
fn ipc_script(
    injection: Injection,
    feed_m_s: f64,
    h: &Shared,
) -> Script<'static, IpcRegistrations> {
    let at = h.wall_at_injection.clone();
    let second = h.second.clone();
    let seen_at_injection = h.seen.clone();
    let replacing = matches!(injection, Injection::Replace(..));
    let inject: InjectFn<'static, IpcRegistrations> = Box::new(move |ctl, io, _| {
        let mut s = seen_at_injection.get();
        s.first_id = ctl.intake().in_use(Bone::Tibia).map(|r| r.id);
        seen_at_injection.set(s);
        match &injection {
            Injection::Kill(pid) => signal(*pid, Signal::KILL),
            Injection::Replace(pid, spec) => {
                signal(*pid, Signal::TERM);
                *second.borrow_mut() = Some(spec.spawn().map_err(|e| e.to_string()));
            }
            Injection::HangSupervisor => io.registrations.board().suspend_supervisor(),
        }
        at.set(Some(Instant::now()));
    });
    let mut script = Script::new(mid_cut(KILL_LAYER, 2, feed_m_s, None), inject, 0.0, 0.0);
    let wall_at_injection = h.wall_at_injection.clone();
    script.before = Box::new(move |m, now| {
        let (Some(t0), Some(w0)) = (m.injected_ns, wall_at_injection.get()) else {
            return;
        };
        let sim = Duration::from_nanos(now.saturating_sub(t0));
        let wall = w0.elapsed();
        if sim > wall {
            std::thread::sleep(sim - wall);
        }
    });
    let pressed_at: Cell<Option<u64>> = Cell::new(None);
    let resume = h.resume.clone();
    let seen = h.seen.clone();
    // A registration and its planning take a few seconds of wall time.
    let give_up_s = if replacing { 30.0 } else { 10.0 };
    script.after = Box::new(move |ctl: &mut Controller, io, r, m, now| {
        if m.injected_ns.is_none() {
            return true;
        }
        let mut s = seen.get();
        let latest = ctl.intake().slot(Bone::Tibia).latest.map(|l| l.id);
        if latest != s.first_id && latest.is_some() {
            s.new_id = latest;
        }
        s.awaiting |= ctl.awaiting_acceptance() == Some(Bone::Tibia);
        s.planned_new |= s.new_id.is_some() && ctl.planned_registration(Bone::Tibia) == s.new_id;
        s.in_use_end = ctl.intake().in_use(Bone::Tibia).map(|u| u.id);
        seen.set(s);
        let ready_to_press = r.mode == Mode::Paused
            && m.settled_for(now, r.mode) >= 0.5
            && (!replacing || (s.planned_new && ctl.registrations_usable()));
        if pressed_at.get().is_none() && ready_to_press {
            let reply = ctl.command(now, OperatorCommand::Resume);
            resume.set(Resume {
                taken: Some(reply.taken),
                text: reply.text,
                burr: Some(io.robot.robot_from_tool().translation.vector),
            });
            pressed_at.set(Some(now));
        }
        let done = pressed_at
            .get()
            .is_some_and(|t| now.saturating_sub(t) >= 300_000_000 && r.mode != Mode::Executing);
        !(done || m.since_injection_s(now) > give_up_s)
    });
    script
}

/// Sends `sig` to a child the campaign spawned and still owns (not yet waited for, so the pid
/// cannot have been reused); one already gone is not an error here.
fn signal(pid: Pid, sig: Signal) {
    let _ = kill_process(pid, sig);
}

/// The checks after a pause for a lost publisher: the operator's resume is taken by the mode
/// machine, and the gate's own publisher check stops the arm before it moves.
fn resume_stopped_by_the_gate(run: &Run, log: &Log) -> Check {
    let resume = run.resume;
    let moved = match (resume.burr, run.m.injected_ns) {
        (Some(b), Some(_)) => Some((run.m.end_burr - b).norm() * 1e3),
        _ => None,
    };
    let gate_stop = log.stop_reason.as_deref() == Some("registration_publisher_lost")
        && log
            .transition(
                Mode::ProtectiveStop,
                &serde_json::json!({ "gate_stop": "registration_publisher_lost" }),
            )
            .is_some();
    Check {
        check: "resume stopped by the gate",
        ok: resume.taken == Some(true) && gate_stop && moved.is_some_and(|d| d <= 0.1),
        detail: format!(
            "resume {}; gate stop registration_publisher_lost {}; burr moved {} mm after it",
            match resume.taken {
                Some(true) => "taken",
                Some(false) => "refused",
                None => "never pressed",
            },
            if gate_stop { "logged" } else { "MISSING" },
            moved.map_or("-".into(), |d| format!("{d:.4}"))
        ),
    }
}

/// The wall-clock bound on noticing a publisher that is gone: a heartbeat older than the limit
/// or the dead-node check, every supervisor period.
fn publisher_detect_s(c: &Campaign) -> f64 {
    c.theatre.config.heartbeat_timeout_ns as f64 * 1e-9 + 2.0 * SUPERVISOR_PERIOD.as_secs_f64()
}

/// The `tka-register` process killed with SIGKILL mid-cut.
pub(super) fn registration_process_killed(c: &Campaign) -> Result<FaultResult, Error> {
    scenario(
        c,
        "killed",
        |pid, _| Ok(Injection::Kill(pid)),
        |c, o| {
            let detect_s = publisher_detect_s(c);
            let e = Expect {
                fault: Fault::RegistrationProcessKilled,
                reaction: Reaction::Pause,
                detect_bound_s: detect_s,
                stop_bound_s: detect_s + c.controlled_stop_s(),
                mode: Some(Mode::Paused),
                log: LogExpect::Registration(
                    "publisher_lost",
                    "registration_publisher_lost",
                    "tibia",
                ),
                clock_from_detection: false,
                plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
            };
            let extra = vec![
                Check {
                    check: "process killed",
                    ok: o.run.m.injected_ns.is_some(),
                    detail: format!(
                        "SIGKILL to tka-register (pid {}) on roughing layer {KILL_LAYER}",
                        o.run.pid
                    ),
                },
                resume_stopped_by_the_gate(o.run, &o.log),
            ];
            let mut r = assess(c, &e, &o.run.m, &o.run.bones, &o.log, extra);
            r.reason = format!(
                "registration_publisher_lost (tibia): paused; on resume the gate: {}",
                o.log.stop_reason.as_deref().unwrap_or("no stop")
            );
            r
        },
    )
}

/// The supervisor thread hangs mid-cut (stops writing its verdicts); the publisher is fine.
pub(super) fn registration_supervisor_hung(c: &Campaign) -> Result<FaultResult, Error> {
    scenario(
        c,
        "supervisor-hung",
        |_, _| Ok(Injection::HangSupervisor),
        |c, o| {
            // The last verdict was written at most a period before the injection; it is
            // disbelieved once older than the bound.
            let detect_s = VERDICT_MAX_AGE_NS as f64 * 1e-9 + SUPERVISOR_PERIOD.as_secs_f64();
            let e = Expect {
                fault: Fault::RegistrationSupervisorHung,
                reaction: Reaction::Pause,
                detect_bound_s: detect_s,
                stop_bound_s: detect_s + c.controlled_stop_s(),
                mode: Some(Mode::Paused),
                log: LogExpect::Registration(
                    "publisher_lost",
                    "registration_supervisor_stale",
                    "tibia",
                ),
                clock_from_detection: false,
                plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
            };
            let lost = o.log.note("registration_publisher_lost", "tibia").is_some();
            let extra = vec![
                Check {
                    check: "supervisor suspended",
                    ok: o.run.m.injected_ns.is_some(),
                    detail: format!(
                        "LinkBoard::suspend_supervisor on roughing layer {KILL_LAYER}; the \
                         publisher (pid {}) keeps publishing",
                        o.run.pid
                    ),
                },
                Check {
                    check: "counted as a lost publisher",
                    ok: lost,
                    detail: format!(
                        "registration_publisher_lost (tibia) {}",
                        if lost { "logged" } else { "MISSING" }
                    ),
                },
                resume_stopped_by_the_gate(o.run, &o.log),
            ];
            let mut r = assess(c, &e, &o.run.m, &o.run.bones, &o.log, extra);
            r.reason = format!(
                "registration_supervisor_stale (tibia) → registration_publisher_lost: paused; \
                 on resume the gate: {}",
                o.log.stop_reason.as_deref().unwrap_or("no stop")
            );
            r
        },
    )
}

/// The notes `what` about the tibia, their values (a non-finite one is left out).
fn note_values(log: &Log, what: &str) -> Vec<f64> {
    let mut v = log.note_values(what, "tibia");
    v.retain(|x| !x.is_nan());
    v
}

/// The registration process stopped mid-cut and a second process publishing a registration
/// 3 mm off: a new publisher starting again at sequence 1.
pub(super) fn re_registration_new_publisher(c: &Campaign) -> Result<FaultResult, Error> {
    scenario(
        c,
        "re-registration",
        |pid, first| {
            let mut second = first.clone();
            second.name = "registration-2".into();
            let calib = first.dir.join("robot_from_tracker_3mm.json");
            write_offset_calibration(&calib)?;
            second.robot_from_data = Some(calib);
            Ok(Injection::Replace(pid, Box::new(second)))
        },
        re_registration_verdict,
    )
}

fn re_registration_verdict(c: &Campaign, o: Outcome<'_>) -> FaultResult {
    let detect_s = publisher_detect_s(c);
    let e = Expect {
        fault: Fault::ReRegistrationNewPublisher,
        reaction: Reaction::Pause,
        detect_bound_s: detect_s,
        stop_bound_s: detect_s + c.controlled_stop_s(),
        mode: Some(Mode::Paused),
        log: LogExpect::RegistrationAnyOf(
            &["publisher_lost", "new_registration"],
            "registration_publisher_changed",
            "tibia",
        ),
        clock_from_detection: false,
        plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
    };
    let s = o.run.seen;
    let received = note_values(&o.log, "registration_received");
    let planned = note_values(&o.log, "trajectory_planned");
    let new_id = s.new_id.map(|v| v as f64);
    let resume = o.run.resume;
    let extra = vec![
        Check {
            check: "new registration received",
            ok: s.new_id.is_some() && received.len() >= 2 && received.last().copied() == new_id,
            detail: format!(
                "registration_received values {received:?}; the second process's {:?}, the \
                 first's {:?}",
                s.new_id, s.first_id
            ),
        },
        Check {
            check: "replanned for it",
            ok: s.planned_new && new_id.is_some_and(|n| planned.contains(&n)),
            detail: format!("trajectory_planned values {planned:?}"),
        },
        Check {
            check: "resume refused until accepted",
            ok: s.awaiting && resume.taken == Some(false),
            detail: format!(
                "awaiting acceptance {}; resume {} ({})",
                s.awaiting,
                match resume.taken {
                    Some(true) => "taken",
                    Some(false) => "refused",
                    None => "never pressed",
                },
                resume.text
            ),
        },
        Check {
            check: "registration in use kept",
            ok: s.first_id.is_some() && s.in_use_end == s.first_id,
            detail: format!(
                "in use at the end {:?}, the job's {:?}",
                s.in_use_end, s.first_id
            ),
        },
    ];
    let mut r = assess(c, &e, &o.run.m, &o.run.bones, &o.log, extra);
    r.reason = format!(
        "registration_publisher_lost, registration_publisher_changed, registration_received \
         (tibia, {} mm off): paused; resume refused: {}",
        RE_REGISTRATION_OFFSET_MM, resume.text
    );
    r
}

/// Writes the second process's tracker calibration: `robot_from_data` a pure translation of
/// [`RE_REGISTRATION_OFFSET_MM`] along x.
fn write_offset_calibration(path: &Path) -> Result<(), Error> {
    let d = RE_REGISTRATION_OFFSET_MM;
    let v: Value = serde_json::json!({
        "robot_from_data": [[1.0, 0.0, 0.0, d], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    });
    std::fs::write(path, v.to_string()).map_err(|e| Error::io(path, e))
}
