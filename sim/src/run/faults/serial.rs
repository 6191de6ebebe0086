//! A burst of corrupted frames on the joint-servo serial link, with the controller's loop on the
//! wall clock, as `tka-controller run --backend serial` runs it.
//!
//! The arm is `controller::serial::ServoLink` over a pseudo-terminal to `sim::peers::ServoPeer`
//! (the simulated servo controller running the simulator's Puma 560 servo model, at 1 kHz on
//! its own clock). The wrist sensor is the simulator's, without bone (this scenario is about the
//! servo link). The job runs the tibia's trajectory in the air; 300 ms after it starts, while
//! the arm moves at rapid speed, the servo's next 5 state frames get one bit flipped each. The
//! driver drops each and reports `CrcBurst` at the third in a row: the controller must go to
//! `Fault` (the gate brakes the arm to a monitored hold) with the reason in its log.
//!
//! The host and servo watchdogs are relaxed to 100 ms (from 10 and 20), and the gate's
//! measurement age to 20 ms (from 5), so that a loaded test machine cannot trip them first: the
//! burst is detected by count, not by time. (The age counts from the last state whose servo
//! clock advanced: a peer thread starved for 5 ms is a stale measurement.)

use std::cell::Cell;

use controller::app::{Controller, Io, LoopHooks, LoopLimits, StepReport, plan_bone, run_loop};
use controller::hw::{ForceSensor, GatedCommand, JointFeedback, RobotBackend};
use controller::kinematics::Puma560;
use controller::modes::Mode;
use controller::registration_intake::FixedRegistrations;
use controller::rt::WallClock;
use controller::serial::{SerialError, ServoConfig, ServoLink};
use controller::telemetry::{self, Telemetry};
use registration::wire::Bone;

use super::probe::{BonePlanes, REST_RAD_S, beyond_plane_m};
use super::verdict::{Check, Expect, FaultResult, Log, LogExpect, Reaction, assess};
use super::{Campaign, Fault};
use crate::cutting::{Cutter, World};
use crate::error::Error;
use crate::ft::{FtParams, SimForceSensor};
use crate::peers::{ServoPeer, ServoPeerConfig, puma560_servo};

/// State frames corrupted in a row.
const BURST: u32 = 5;
/// Relaxed host and servo watchdogs, ms.
const WATCHDOG_MS: u32 = 100;
/// Joint speeds are measured over this many cycles of encoder positions.
const WINDOW: usize = 20;

/// The link, remembering the first error it reported after the burst went in.
struct Recording {
    link: ServoLink,
    first_error: Option<(u64, SerialError)>,
    armed: bool,
    last: JointFeedback,
}

impl RobotBackend for Recording {
    type Error = SerialError;

    fn read(&mut self, now_ns: u64) -> Result<JointFeedback, SerialError> {
        let r = self.link.read(now_ns);
        match r {
            Ok(fb) => self.last = fb,
            Err(e) if self.armed && self.first_error.is_none() => {
                self.first_error = Some((now_ns, e));
            }
            Err(_) => {}
        }
        r
    }

    fn command(&mut self, now_ns: u64, cmd: GatedCommand) -> Result<(), SerialError> {
        self.link.command(now_ns, cmd)
    }
}

/// The loop hooks: auto-start, the burst, and the measurements (from the servo's own reports).
struct Hooks<'a> {
    peer: &'a ServoPeer,
    planes: &'a BonePlanes,
    arm: &'a Puma560,
    radius_m: f64,
    executing_since: Option<u64>,
    m: super::probe::Measure,
    telemetry: &'a crossbeam_channel::Receiver<Telemetry>,
    records: Vec<Telemetry>,
    stopped_early: Cell<Option<Mode>>,
    /// The last `WINDOW` fresh joint states, with their stamps (a ring).
    window: [(u64, safety::Joints); WINDOW],
    cycles: usize,
    /// Fastest windowed speed from the burst to the reaction.
    recent_max: f64,
}

type SerialIo<'b> = Io<'b, Recording, SimForceSensor, FixedRegistrations>;

impl LoopHooks<Recording, SimForceSensor, FixedRegistrations> for Hooks<'_> {
    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut SerialIo<'_>,
        r: &StepReport,
        now: u64,
    ) -> bool {
        self.records.extend(self.telemetry.try_iter());
        let m = &mut self.m;
        m.start_ns.get_or_insert(now);
        m.now_ns = now;
        m.end_mode = r.mode;
        let fb = io.robot.last;
        let pose = self.arm.fk(&fb.q_rad);
        let p = pose.translation.vector;
        m.end_burr = p;
        for c in &self.planes.truth {
            m.max_beyond_true_m = m
                .max_beyond_true_m
                .max(beyond_plane_m(c, &p, self.radius_m));
        }
        // Speed over a window of fresh states (the servo's own estimate is one encoder count
        // per cycle coarse; states lost in the burst are skipped, not repeated).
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
        controller::app::session::unattended_operator(true, ctl, r.mode, now);
        let Some(t_inj) = m.injected_ns else {
            if r.mode == Mode::Executing {
                let since = *self.executing_since.get_or_insert(now);
                if now.saturating_sub(since) >= 300_000_000 {
                    self.peer.corrupt_states(BURST);
                    io.robot.armed = true;
                    m.injected_ns = Some(now);
                    m.injected_mode = Some(r.mode);
                    m.injected_at = ctl.progress();
                    m.injected_speed_m_s = r.decision.tcp_speed_m_s;
                    m.injected_burr = Some(p);
                    self.recent_max = joint_speed;
                }
            } else if self.executing_since.is_some()
                || (r.decision.outcome.is_stop()
                    && r.mode != Mode::Boot
                    && r.decision.first != Some(safety::Reason::StartUp))
            {
                // Stopped before the burst: the environment, not the fault (reported).
                self.stopped_early.set(Some(r.mode));
                return false;
            }
            return true;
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
            // The fastest since the burst began: states during it were lost.
            m.detected_joint_speed_rad_s = self.recent_max.max(joint_speed);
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
        let settled = m
            .rest_since_ns
            .is_some_and(|t| now.saturating_sub(t) >= 200_000_000);
        !(settled || now.saturating_sub(t_inj) >= 3_000_000_000)
    }
}

/// A burst of corrupted servo state frames while the arm moves.
pub(super) fn crc_burst(c: &Campaign) -> Result<FaultResult, Error> {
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
    let mut link_cfg = ServoConfig::new(peer.path());
    link_cfg.state_timeout_ms = WATCHDOG_MS;
    let link = ServoLink::open(link_cfg).map_err(|e| Error::Setup(e.to_string()))?;
    drop(host_end);
    let crc_burst = 3;
    let mut robot = Recording {
        link,
        first_error: None,
        armed: false,
        last: JointFeedback::default(),
    };

    let tool = tb.plan.plan.tool;
    let mut world = World::with_cutter(Cutter::from(&tool), c.theatre.hardware.force);
    world.move_tool(0, &c.theatre.arm.fk(&q0));
    let world = world.into_shared();
    let mut ft = SimForceSensor::new(
        FtParams {
            seed: c.opts.seed,
            ..c.theatre.hardware.ft.clone()
        }
        .with_tool_load(&c.theatre.config.gate.tool),
        world,
    );
    ft.tare()
        .map_err(|e| Error::Setup(format!("sensor tare: {e}")))?;

    let super::Wired {
        mut ctl,
        registrations: mut regs,
        telemetry: trx,
        ..
    } = {
        let mut cfg = c.theatre.config.clone();
        cfg.gate.freshness.measurement_max_age_cycles =
            ((0.02 * cfg.rate_hz) as u32).max(cfg.gate.freshness.measurement_max_age_cycles);
        c.wire_controller_with(&c.true_pose, Some(planned), cfg, None)?
    };
    let planes = BonePlanes::new(Bone::Tibia, &tb.plan.plan, &c.true_pose)?;
    let mut hooks = Hooks {
        peer: &peer,
        planes: &planes,
        arm: &c.theatre.arm,
        radius_m: tool.radius_m,
        executing_since: None,
        m: super::probe::Measure::default(),
        telemetry: &trx,
        records: Vec::with_capacity(telemetry::CHANNEL_CAPACITY),
        stopped_early: Cell::new(None),
        window: [(0, q0); WINDOW],
        cycles: 0,
        recent_max: 0.0,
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
            duration_ns: Some(10_000_000_000),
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
    let stopped_early = hooks.stopped_early.get();
    drop(hooks);
    let stats = robot.link.stats();
    drop(peer);

    let log = Log::from_telemetry(&records, ctl.stop_reason());
    let period = c.period_s();
    let detect_s = f64::from(crc_burst) * 1e-3 + 2.0 * period;
    let e = Expect {
        fault: Fault::SerialCrcBurst,
        reaction: Reaction::FaultHold,
        detect_bound_s: detect_s,
        stop_bound_s: detect_s + c.controlled_stop_s(),
        mode: Some(Mode::Fault),
        log: LogExpect::Fault("robot", "robot_link_fault"),
        clock_from_detection: false,
        plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
    };
    let link_error = robot.first_error.map(|(_, e)| e.to_string());
    let is_burst = matches!(robot.first_error, Some((_, SerialError::CrcBurst { .. })));
    let extra = vec![
        Check {
            check: "ran until the burst",
            ok: stopped_early.is_none(),
            detail: match stopped_early {
                Some(mode) => format!(
                    "the loop left Executing for {} before the burst (loaded machine?)",
                    mode.name()
                ),
                None => format!(
                    "{} cycles, {} overruns, {} corrupted frames dropped",
                    report.stats.cycles, report.stats.overruns, stats.crc_errors
                ),
            },
        },
        Check {
            check: "link reports the burst",
            ok: is_burst,
            detail: link_error.clone().unwrap_or_else(|| "no link error".into()),
        },
    ];
    let mut r = assess(c, &e, &m, &[], &log, extra);
    r.reason = format!(
        "{} ({})",
        log.stop_reason.as_deref().unwrap_or("none"),
        link_error.as_deref().unwrap_or("no link error")
    );
    Ok(r)
}
