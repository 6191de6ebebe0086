//! The operator's safety inputs on the serial backend (issue 12), with the controller's loop on
//! the wall clock as `tka-controller run --backend serial` runs it: `ServoLink` over a pty to
//! `ServoPeer` (the simulated servo controller, protocol version 2), whose e-stop circuit and
//! enabling device are wired inputs reported in every state. The controller takes both from
//! there (`InputSource::Hardware`); the enabling device is held at the robot throughout.
//!
//! - **Hardware e-stop.** 300 ms into the job (a rapid, in the air) the button is pressed: the
//!   servo cuts power itself and the gate stops (category 0). Released, a reset is accepted.
//! - **IPC cannot release the e-stop.** `tka-controller op`'s requests over the iceoryx2
//!   operator service (`send_over_ipc` → `spawn_ipc_server` → the loop): `estop` is taken (a
//!   category 0 stop); at rest, `estop release`, `enable on` and `reset` are refused; pressing
//!   and releasing the hardware button releases the software e-stop, and `reset` is taken.
//!
//! As in `serial.rs` the host and servo watchdogs are relaxed to 100 ms so that a loaded
//! machine cannot trip them first, and the arm's speed is measured from the servo's encoder
//! states over a 20-state window.

use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use controller::app::{
    Controller, InputSource, Io, LoopHooks, LoopLimits, StepReport, plan_bone, run_loop,
};
use controller::hw::{ForceSensor, GatedCommand, HardwareInputs, JointFeedback, RobotBackend};
use controller::kinematics::Puma560;
use controller::modes::{Mode, OperatorCommand};
use controller::operator::{self, OperatorPort};
use controller::registration_intake::FixedRegistrations;
use controller::rt::WallClock;
use controller::serial::{SerialError, ServoConfig, ServoLink};
use controller::telemetry::{self, Telemetry};
use registration::ipc::Isolation;
use registration::wire::Bone;

use super::probe::{BonePlanes, Measure, REST_RAD_S, beyond_plane_m};
use super::verdict::{Check, Expect, FaultResult, Log, LogExpect, Reaction, assess};
use super::{Campaign, Fault};
use crate::cutting::{Cutter, World};
use crate::error::Error;
use crate::ft::{FtParams, SimForceSensor};
use crate::peers::{ServoPeer, ServoPeerConfig, puma560_servo};

/// Relaxed host and servo watchdogs, ms.
const WATCHDOG_MS: u32 = 100;
/// Joint speeds are measured over this many fresh encoder states.
const WINDOW: usize = 20;

/// The servo link, keeping its newest state for the measurement.
struct Link {
    link: ServoLink,
    last: JointFeedback,
}

impl RobotBackend for Link {
    type Error = SerialError;

    fn read(&mut self, now_ns: u64) -> Result<JointFeedback, SerialError> {
        let r = self.link.read(now_ns);
        if let Ok(fb) = r {
            self.last = fb;
        }
        r
    }

    fn command(&mut self, now_ns: u64, cmd: GatedCommand) -> Result<(), SerialError> {
        self.link.command(now_ns, cmd)
    }

    fn hardware_inputs(&self) -> Option<HardwareInputs> {
        self.link.hardware_inputs()
    }
}

type PtyIo<'b> = Io<'b, Link, SimForceSensor, FixedRegistrations>;
/// What to do once the moment has come (the injection, then each cycle after it); false ends
/// the run.
type StepFn<'a> =
    Box<dyn FnMut(&mut Controller, &ServoPeer, &StepReport, &Measure, u64) -> bool + 'a>;

struct Hooks<'a> {
    peer: &'a ServoPeer,
    planes: &'a BonePlanes,
    arm: &'a Puma560,
    radius_m: f64,
    executing_since: Option<u64>,
    m: Measure,
    telemetry: &'a crossbeam_channel::Receiver<Telemetry>,
    records: Vec<Telemetry>,
    window: [(u64, safety::Joints); WINDOW],
    cycles: usize,
    recent_max: f64,
    step: StepFn<'a>,
}

impl LoopHooks<Link, SimForceSensor, FixedRegistrations> for Hooks<'_> {
    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut PtyIo<'_>,
        r: &StepReport,
        now: u64,
    ) -> bool {
        self.records.extend(self.telemetry.try_iter());
        let m = &mut self.m;
        m.start_ns.get_or_insert(now);
        m.now_ns = now;
        m.end_mode = r.mode;
        let fb = io.robot.last;
        let p = self.arm.fk(&fb.q_rad).translation.vector;
        m.end_burr = p;
        for c in &self.planes.truth {
            m.max_beyond_true_m = m
                .max_beyond_true_m
                .max(beyond_plane_m(c, &p, self.radius_m));
        }
        if self.window[(self.cycles + WINDOW - 1) % WINDOW].0 != fb.stamp_ns {
            self.window[self.cycles % WINDOW] = (fb.stamp_ns, fb.q_rad);
            self.cycles += 1;
        }
        let (t_old, q_old) = self.window[self.cycles % WINDOW];
        let span = fb.stamp_ns.saturating_sub(t_old) as f64 * 1e-9;
        let joint_speed = if self.cycles > WINDOW && span > 0.0 {
            (0..6).fold(0.0_f64, |a, j| a.max((fb.q_rad[j] - q_old[j]).abs() / span))
        } else {
            0.0
        };
        // The surgeon: power on after start-up, start when Ready (the enabling device is held
        // at the robot, on the servo controller's input).
        if matches!(r.mode, Mode::Idle | Mode::Ready) && ctl.awaiting_power_on() {
            ctl.command(now, OperatorCommand::PowerOn);
        }
        if r.mode == Mode::Ready && m.injected_ns.is_none() {
            ctl.command(now, OperatorCommand::Start);
        }
        let Some(_) = m.injected_ns else {
            if r.mode == Mode::Executing {
                let since = *self.executing_since.get_or_insert(now);
                if now.saturating_sub(since) >= 300_000_000 {
                    m.injected_ns = Some(now);
                    m.injected_mode = Some(r.mode);
                    m.injected_at = ctl.progress();
                    m.injected_speed_m_s = r.decision.tcp_speed_m_s;
                    m.injected_burr = Some(p);
                    self.recent_max = joint_speed;
                    return (self.step)(ctl, self.peer, r, &self.m, now);
                }
            } else if self.executing_since.is_some() {
                // Left Executing before the moment: the environment (reported by the checks).
                return false;
            }
            return m
                .start_ns
                .is_some_and(|s| now.saturating_sub(s) < 20_000_000_000);
        };
        if m.detected_ns.is_none() {
            self.recent_max = self.recent_max.max(joint_speed);
        }
        if m.detected_ns.is_some() {
            m.max_joint_speed_after_detection_rad_s =
                m.max_joint_speed_after_detection_rad_s.max(joint_speed);
        } else if r.mode != Mode::Executing || r.decision.outcome.is_stop() {
            m.detected_ns = Some(now);
            m.detected_mode = Some(r.mode);
            m.detected_outcome = Some(r.decision.outcome.code());
            m.detected_joint_speed_rad_s = self.recent_max.max(joint_speed);
        }
        if m.first_drive.is_none() && m.detected_ns.is_some() {
            m.first_drive = Some(r.decision.drive);
        }
        m.reasons_after = m.reasons_after.union(r.decision.active);
        if m.detected_ns.is_some() && matches!(r.mode, Mode::Executing | Mode::Jog) {
            m.restarted = true;
        }
        let at_rest = joint_speed <= REST_RAD_S && m.detected_ns.is_some();
        m.rest_since_ns = if at_rest {
            m.rest_since_ns.or(Some(now))
        } else {
            None
        };
        (self.step)(ctl, self.peer, r, &self.m, now)
    }
}

/// The rig and the run: the tibia's trajectory in the air over the pty, `step` from 300 ms
/// into the job on. Returns the measurement, the log and the peer (for its status).
fn run_over_pty<'a>(
    c: &'a Campaign,
    operator: Option<OperatorPort>,
    step: StepFn<'a>,
    rig: &'a PtyRig,
) -> Result<(Measure, Log, u64), Error> {
    let (peer, q0) = (&rig.peer, rig.q0);
    let planned = rig
        .planned
        .lock()
        .ok()
        .and_then(|mut p| p.take())
        .ok_or_else(|| Error::Setup("the trajectory was used already".into()))?;
    let mut link_cfg = ServoConfig::new(peer.path());
    link_cfg.state_timeout_ms = WATCHDOG_MS;
    let link = ServoLink::open(link_cfg).map_err(|e| Error::Setup(e.to_string()))?;
    // The driver has its own descriptor now: the pair's host end may close.
    drop(rig.host_end.lock().ok().and_then(|mut h| h.take()));
    let mut robot = Link {
        link,
        last: JointFeedback::default(),
    };
    let tb = &c.theatre.bones[0];
    let tool = tb.plan.plan.tool;
    let mut world = World::with_cutter(Cutter::from(&tool), c.theatre.hardware.force);
    world.move_tool(0, &c.theatre.arm.fk(&q0));
    let mut ft = SimForceSensor::new(
        FtParams {
            seed: c.opts.seed,
            ..c.theatre.hardware.ft.clone()
        }
        .with_tool_load(&c.theatre.config.gate.tool),
        world.into_shared(),
    );
    ft.tare()
        .map_err(|e| Error::Setup(format!("sensor tare: {e}")))?;
    let mut config = c.theatre.config.clone();
    config.safety_inputs = InputSource::Hardware;
    let super::Wired {
        mut ctl,
        registrations: mut regs,
        telemetry: trx,
        ..
    } = c.wire_controller_with(&c.true_pose, Some(planned), config, operator)?;
    let planes = BonePlanes::new(Bone::Tibia, &tb.plan.plan, &c.true_pose)?;
    let mut hooks = Hooks {
        peer,
        planes: &planes,
        arm: &c.theatre.arm,
        radius_m: tool.radius_m,
        executing_since: None,
        m: Measure::default(),
        telemetry: &trx,
        records: Vec::with_capacity(telemetry::CHANNEL_CAPACITY),
        window: [(0, q0); WINDOW],
        cycles: 0,
        recent_max: 0.0,
        step,
    };
    hooks.m.speed_resolution_rad_s = c
        .theatre
        .hardware
        .arm
        .servo
        .encoder_resolution_rad
        .iter()
        .fold(0.0_f64, |a, r| a.max(*r))
        / ((WINDOW - 1) as f64 * 1e-3);
    let report = {
        let mut io = Io {
            robot: &mut robot,
            ft: &mut ft,
            registrations: &mut regs,
            bone_monitor: &mut controller::hw::NoBoneMonitor,
        };
        let limits = LoopLimits {
            duration_ns: Some(30_000_000_000),
            ..LoopLimits::default()
        };
        run_loop(
            &mut ctl,
            &mut WallClock::default(),
            &mut io,
            limits,
            &mut hooks,
        )
    };
    hooks.records.extend(trx.try_iter());
    let m = hooks.m.clone();
    let records = std::mem::take(&mut hooks.records);
    drop(hooks);
    Ok((
        m,
        Log::from_telemetry(&records, ctl.stop_reason()),
        report.stats.cycles,
    ))
}

/// The simulated servo controller on its pty, the trajectory and where it starts.
struct PtyRig {
    peer: ServoPeer,
    /// The pair's host end, kept open until the driver has opened the device by path.
    host_end: Mutex<Option<controller::serial::serialport::TTYPort>>,
    q0: safety::Joints,
    planned: Mutex<Option<controller::app::PlannedBone>>,
}

fn peer_and_plan(c: &Campaign) -> Result<PtyRig, Error> {
    let tb = &c.theatre.bones[0];
    let planned = plan_bone(
        &tb.plan,
        &Puma560::corke(),
        &c.true_pose,
        c.nominal.registration_id,
    )
    .map_err(|f| Error::Setup(f.message))?;
    let q0 = planned.trajectory.start_joints();
    let (peer, host_end) = ServoPeer::spawn(
        ServoPeerConfig {
            watchdog_ms: WATCHDOG_MS,
            ..ServoPeerConfig::default()
        },
        puma560_servo(q0),
    )
    .map_err(|e| Error::Setup(format!("servo peer: {e}")))?;
    // The surgeon holds the enabling device at the robot.
    peer.hold_enabling(true);
    Ok(PtyRig {
        peer,
        host_end: Mutex::new(Some(host_end)),
        q0,
        planned: Mutex::new(Some(planned)),
    })
}

/// Detection bound of a hardware input: the servo samples it once a period and sends it with
/// its next state (two of its 1 ms periods, on its own clock), and the loop reads that state at
/// one of its next two cycles.
fn input_detect_s(c: &Campaign) -> f64 {
    2e-3 + 2.0 * c.period_s()
}

/// Wall-clock scenarios on a shared machine: a stall before the moment (a timing stop while
/// the controller boots or waits) is the environment, not the fault under test. Runs `once`
/// again, at most five times in all (each run takes well under a second), and says how many it
/// took.
fn with_retries(once: impl Fn() -> Result<FaultResult, Error>) -> Result<FaultResult, Error> {
    let mut run = 1;
    loop {
        let mut r = once()?;
        let injected = r.check("injected").is_some_and(|c| c.ok);
        if injected || run == 5 {
            r.checks.push(Check {
                check: "runs",
                ok: injected,
                detail: format!(
                    "{run} run(s); an earlier one stopped on the machine's timing before the moment"
                ),
            });
            r.passed = r.checks.iter().all(|c| c.ok);
            return Ok(r);
        }
        run += 1;
    }
}

/// The hardware e-stop pressed 300 ms into the job: category 0, and the servo's own cut.
pub(super) fn hardware_estop(c: &Campaign) -> Result<FaultResult, Error> {
    with_retries(|| hardware_estop_once(c))
}

/// `estop` over iceoryx2 mid-job; at rest `estop release`, `enable on`, `reset` (all
/// refused); the button's cycle at the robot; `reset` (taken).
pub(super) fn ipc_cannot_release_estop(c: &Campaign) -> Result<FaultResult, Error> {
    with_retries(|| ipc_once(c))
}

fn hardware_estop_once(c: &Campaign) -> Result<FaultResult, Error> {
    let rig = peer_and_plan(c)?;
    let reset: Arc<Mutex<Option<bool>>> = Arc::default();
    let released = std::cell::Cell::new(None::<u64>);
    let reset_in = reset.clone();
    let step: StepFn<'_> = Box::new(move |ctl, peer, r, m, now| {
        if m.detected_ns.is_none() && m.rest_since_ns.is_none() && now == m.injected_ns.unwrap_or(0)
        {
            peer.press_estop(true);
            return true;
        }
        // At rest for 200 ms: the surgeon releases the button, then resets.
        let settled = m
            .rest_since_ns
            .is_some_and(|t| now.saturating_sub(t) >= 200_000_000);
        match released.get() {
            None if settled => {
                peer.press_estop(false);
                released.set(Some(now));
                true
            }
            Some(t) if !ctl.estop_pressed() || now.saturating_sub(t) > 500_000_000 => {
                let taken = r.mode == Mode::ProtectiveStop
                    && ctl.command(now, OperatorCommand::Reset).taken;
                if let Ok(mut g) = reset_in.lock() {
                    *g = Some(taken);
                }
                false
            }
            _ => m.since_injection_s(now) < 5.0,
        }
    });
    let (m, log, cycles) = run_over_pty(c, None, step, &rig)?;
    let st = rig.peer.status();
    drop(rig);
    let detect = input_detect_s(c);
    let e = Expect {
        fault: Fault::HardwareEstop,
        reaction: Reaction::StopCat0,
        detect_bound_s: detect,
        stop_bound_s: detect + c.brake_s() + WINDOW as f64 * 1e-3,
        mode: Some(Mode::ProtectiveStop),
        log: LogExpect::GateStop("estop"),
        clock_from_detection: false,
        plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
    };
    let reset = reset.lock().ok().and_then(|g| *g);
    let extra = vec![
        Check {
            check: "the servo cut power itself",
            ok: st.estop_trips == 1,
            detail: format!(
                "{} e-stop trips in the servo controller; {cycles} cycles",
                st.estop_trips
            ),
        },
        Check {
            check: "drives off in the same cycle",
            ok: m.first_drive == Some(safety::DriveState::PowerOff),
            detail: format!("drive released when the gate reacted: {:?}", m.first_drive),
        },
        Check {
            check: "input logged",
            ok: log.note("hardware_estop", "pressed").is_some()
                && log.note("hardware_estop", "released").is_some(),
            detail: "notes hardware_estop pressed, released".into(),
        },
        Check {
            check: "reset after the release",
            ok: reset == Some(true),
            detail: format!("reset after the button's release: {reset:?}"),
        },
    ];
    Ok(assess(c, &e, &m, &[], &log, extra))
}

/// What the operator process asked over iceoryx2 and what it was told.
#[derive(Debug, Clone)]
struct Asked {
    command: OperatorCommand,
    status: u8,
    text: String,
}

fn ipc_once(c: &Campaign) -> Result<FaultResult, Error> {
    let rig = peer_and_plan(c)?;
    let iso = Isolation::unique("faults-op");
    let config = registration::ipc::config(Some(&iso)).map_err(|e| Error::Setup(e.to_string()))?;
    let service = "tka/operator".to_string();
    let (port, client) = operator::channel();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let server = operator::spawn_ipc_server(config.clone(), service.clone(), client, stop.clone())
        .map_err(|e| Error::Setup(format!("operator service: {e}")))?;
    // Let the service's node come up before the loop keeps wall-clock time beside it.
    std::thread::sleep(Duration::from_millis(300));
    // The operator process: waits for the loop's cue, sends, records.
    let phase = Arc::new(AtomicU8::new(0));
    let asked: Arc<Mutex<Vec<Asked>>> = Arc::default();
    let op = {
        let (phase, asked, config, service) = (
            phase.clone(),
            asked.clone(),
            config.clone(),
            service.clone(),
        );
        std::thread::spawn(move || {
            let send = |cmd| {
                let r = operator::send_over_ipc(&config, &service, cmd, Duration::from_secs(3));
                let (status, text) = match r {
                    Ok(resp) => (resp.status, resp.text()),
                    Err(e) => (3, e),
                };
                if let Ok(mut g) = asked.lock() {
                    g.push(Asked {
                        command: cmd,
                        status,
                        text,
                    });
                }
            };
            let wait = |p: u8| {
                for _ in 0..3000 {
                    if phase.load(Ordering::Acquire) >= p {
                        return true;
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                false
            };
            if !wait(1) {
                return;
            }
            send(OperatorCommand::EStop);
            if !wait(2) {
                return;
            }
            send(OperatorCommand::EStopReleased);
            send(OperatorCommand::EnableHeld);
            send(OperatorCommand::Reset);
            phase.store(3, Ordering::Release);
            if !wait(4) {
                return;
            }
            send(OperatorCommand::Reset);
            phase.store(5, Ordering::Release);
        })
    };
    let cycled = std::cell::Cell::new(None::<u64>);
    let cue = phase.clone();
    let step: StepFn<'_> = Box::new(move |ctl, peer, _r, m, now| {
        match cue.load(Ordering::Acquire) {
            0 => cue.store(1, Ordering::Release),
            1 => {
                let settled = m
                    .rest_since_ns
                    .is_some_and(|t| now.saturating_sub(t) >= 200_000_000);
                if settled {
                    cue.store(2, Ordering::Release);
                }
            }
            3 => match cycled.get() {
                // The surgeon presses and releases the button at the robot.
                None => {
                    peer.press_estop(true);
                    cycled.set(Some(now));
                }
                Some(t) if now.saturating_sub(t) >= 50_000_000 => {
                    peer.press_estop(false);
                    if !ctl.estop_pressed() {
                        cue.store(4, Ordering::Release);
                    }
                }
                Some(_) => {}
            },
            5 => return false,
            _ => {}
        }
        m.since_injection_s(now) < 15.0
    });
    let run = run_over_pty(c, Some(port), step, &rig);
    // A run that ended early leaves the operator process waiting: let it give up.
    phase.store(u8::MAX, Ordering::Release);
    let _ = op.join();
    stop.store(true, Ordering::Release);
    let _ = server.join();
    iso.cleanup();
    drop(rig);
    let (m, log, cycles) = run?;
    let asked = asked.lock().map(|g| g.clone()).unwrap_or_default();
    let answer = |k: usize| {
        asked
            .get(k)
            .map_or((9, "not asked".to_string()), |a| (a.status, a.text.clone()))
    };
    let is = |k: usize, cmd: OperatorCommand| asked.get(k).is_some_and(|a| a.command == cmd);
    let (estop, release, enable, reset1, reset2) =
        (answer(0), answer(1), answer(2), answer(3), answer(4));
    let e = Expect {
        fault: Fault::IpcCannotReleaseEstop,
        reaction: Reaction::StopCat0,
        // The request's round trip through the iceoryx2 service (it polls every 5 ms) and the
        // operator channel, on a loaded machine.
        detect_bound_s: 0.1,
        stop_bound_s: 0.1 + c.brake_s() + WINDOW as f64 * 1e-3,
        mode: Some(Mode::ProtectiveStop),
        log: LogExpect::GateStop("estop"),
        clock_from_detection: false,
        plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
    };
    let extra = vec![
        Check {
            check: "software presses the e-stop",
            ok: is(0, OperatorCommand::EStop) && estop.0 == 1,
            detail: format!(
                "estop over iceoryx2: status {} ({}); {cycles} cycles",
                estop.0, estop.1
            ),
        },
        Check {
            check: "software cannot release it",
            ok: is(1, OperatorCommand::EStopReleased)
                && release.0 == 0
                && log.refusal("e_stop_released").is_some(),
            detail: format!("estop release: status {} ({})", release.0, release.1),
        },
        Check {
            check: "software cannot enable",
            ok: is(2, OperatorCommand::EnableHeld)
                && enable.0 == 0
                && log.refusal("enable_held").is_some(),
            detail: format!("enable on: status {} ({})", enable.0, enable.1),
        },
        Check {
            check: "no reset while pressed",
            ok: is(3, OperatorCommand::Reset) && reset1.0 == 0,
            detail: format!("reset: status {} ({})", reset1.0, reset1.1),
        },
        Check {
            check: "the button's cycle releases it",
            ok: log
                .note(
                    "software_estop_cleared",
                    "hardware e-stop pressed and released",
                )
                .is_some()
                && is(4, OperatorCommand::Reset)
                && reset2.0 == 1,
            detail: format!(
                "software_estop_cleared {}; then reset: status {} ({})",
                if log
                    .note(
                        "software_estop_cleared",
                        "hardware e-stop pressed and released"
                    )
                    .is_some()
                {
                    "logged"
                } else {
                    "MISSING"
                },
                reset2.0,
                reset2.1
            ),
        },
    ];
    Ok(assess(c, &e, &m, &[], &log, extra))
}
