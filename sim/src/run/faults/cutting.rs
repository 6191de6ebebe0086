//! The in-process scenarios on simulated time: the controller's job on the simulated arm,
//! sensor and tibia, exactly registered, and a fault injected mid-cut on the finishing layer —
//! the layer on the plane, where a burr that overran would cut bone that must stay.
//!
//! Reactions and their bounds (from the controller's configuration):
//! - registration hazards pause: the job halts and the gate brakes the arm to rest along its
//!   path within one controlled stop (`stop.max_controlled_stop_s`), then holds and waits for the
//!   operator;
//! - gate stops keep their category: cat 2 (force data stale, force over the cutting limit),
//!   cat 1 (overrun streak), cat 0 (e-stop: drives off in the same cycle, then the brakes);
//! - a lost force-sensor link is a hardware fault: `Fault` mode, braking to a monitored hold;
//! - a robot link that goes silent both ways cannot be commanded at all: the servo controller's
//!   own watchdog drops the drives and the brakes stop the arm.

use std::cell::Cell;

use controller::app::exec::Phase;
use controller::modes::{Mode, OperatorCommand};
use controller::path::{Cursor, SegmentKind, Trajectory};
use controller::registration_intake::{FixedRegistrations, RegistrationSource};
use nalgebra::{Isometry3, Vector3};
use registration::wire::{Bone, RegistrationSummary};
use safety::{DriveState, Reason, Wrench};

use super::Campaign;
use super::probe::{BonePlanes, Measure, Probe, ReadyFn, Script};
use super::verdict::{Check, Expect, FaultResult, Log, LogExpect, Reaction, assess};
use crate::arm::LinkFault;
use crate::error::Error;
use crate::evaluate::BoneReport;
use crate::ft::FtFault;
use crate::run::job::{GivenRegistration, JobOptions, run_job_with_inbox};
use crate::run::rig::Theatre;
use controller::rt::StepClock;

/// What a probed in-process run gives.
#[derive(Debug)]
pub(super) struct Run {
    /// The probe's measurements.
    pub m: Measure,
    /// The cut's evaluation.
    pub bones: Vec<BoneReport>,
    /// The controller's log.
    pub log: Log,
    /// Why the loop ended.
    pub end: controller::app::runner::EndReason,
    /// The tibia's displacement at the end (identity unless the world moves it).
    pub final_displacement: Isometry3<f64>,
}

/// Runs the tibia job (or, with `auto_start` false, only boots it) on `theatre` with the exact
/// registration, under `script`, for at most `max_s` of simulated time.
pub(super) fn run_in_process(
    c: &Campaign,
    theatre: &Theatre,
    auto_start: bool,
    max_s: f64,
    script: Script<'_, FixedRegistrations>,
    watch: &[Reason],
) -> Result<Run, Error> {
    run_probed(c, theatre, auto_start, true, max_s, script, watch)
}

/// [`run_in_process`], choosing whether the unattended operator powers the drives after boot.
pub(super) fn run_probed(
    c: &Campaign,
    theatre: &Theatre,
    auto_start: bool,
    power_on: bool,
    max_s: f64,
    script: Script<'_, FixedRegistrations>,
    watch: &[Reason],
) -> Result<Run, Error> {
    run_probed_with_inbox(
        c,
        theatre,
        auto_start,
        power_on,
        max_s,
        script,
        watch,
        crossbeam_channel::bounded(8),
    )
}

/// [`run_probed`] with the loop's inbox of planned bones given (a script that re-registers
/// plans the bone again and sends it there).
#[allow(clippy::too_many_arguments)]
pub(super) fn run_probed_with_inbox(
    c: &Campaign,
    theatre: &Theatre,
    auto_start: bool,
    power_on: bool,
    max_s: f64,
    script: Script<'_, FixedRegistrations>,
    watch: &[Reason],
    inbox: (
        crossbeam_channel::Sender<Box<controller::app::PlannedBone>>,
        crossbeam_channel::Receiver<Box<controller::app::PlannedBone>>,
    ),
) -> Result<Run, Error> {
    let plan = &theatre.bones[0].plan.plan;
    let planes = vec![BonePlanes::new(Bone::Tibia, plan, &c.true_pose)?];
    let mut probe = Probe::new(script, planes, watch);
    let opts = JobOptions {
        seed: c.opts.seed,
        max_simulated_s: max_s,
        // The scripts end the runs; this only bounds a script that never does.
        after_stop_s: 20.0,
        auto_start,
        power_on,
        keep_telemetry: true,
    };
    let out = run_job_with_inbox(
        theatre,
        &[c.true_pose],
        &[GivenRegistration::exact(Bone::Tibia, c.true_pose)],
        &opts,
        &mut probe,
        StepClock::new(0),
        inbox,
    )?;
    let log = Log::from_telemetry(&out.telemetry, out.stop_reason);
    let final_displacement = out.stage.world.borrow().bone_displacement(0);
    Ok(Run {
        m: probe.m,
        bones: out.bones,
        log,
        end: out.report.end,
        final_displacement,
    })
}

/// Ready on the tibial plane's `layer`, from pass `pass` on, cutting bone at the feed; with
/// the trajectory the controller follows, only on a cutting segment (not a link or an approach
/// between passes).
pub(super) fn mid_cut<'a, S: RegistrationSource>(
    layer: usize,
    pass: usize,
    feed_m_s: f64,
    trajectory: Option<&'a Trajectory>,
) -> ReadyFn<'a, S> {
    let mut cursor = Cursor::default();
    Box::new(move |ctl, io, r, _| {
        let here = r.mode == Mode::Executing
            && ctl
                .progress()
                .is_some_and(|(_, p, l, k)| p == 0 && l == layer && k >= pass)
            && {
                let w = io.robot.world().borrow();
                w.removal_rate_m3_s() > 0.0 && w.tool_velocity_robot_m_s().norm() > 0.8 * feed_m_s
            };
        match (here, trajectory, ctl.phase()) {
            (false, _, _) => false,
            (true, None, _) => true,
            (true, Some(t), Phase::Follow { s, .. }) => {
                t.sample(&mut cursor, *s).kind == SegmentKind::Cut
            }
            (true, Some(_), _) => false,
        }
    })
}

/// Simulated time by which the finishing layer's fourth pass is well under way, s: its start
/// on the trajectory, plus the transfer and a margin (the moment's own test decides).
pub(super) fn horizon_s(c: &Campaign) -> f64 {
    let start = c
        .nominal
        .trajectory
        .segments()
        .iter()
        .find(|s| s.layer == c.finishing_layer && s.kind == SegmentKind::Cut)
        .map_or(c.nominal.trajectory.duration_s(), |s| s.t0_s);
    start + 120.0
}

impl Campaign {
    /// The gate's bound on a controlled stop (categories 1 and 2, and the hold's ramp), s.
    pub(crate) fn controlled_stop_s(&self) -> f64 {
        self.theatre.config.gate.stop.max_controlled_stop_s
    }

    /// How long the simulated brakes take from the gate's joint speed caps, plus two servo
    /// periods, s: the bound of a category 0 stop.
    pub(crate) fn brake_s(&self) -> f64 {
        let servo = &self.theatre.hardware.arm.servo;
        let v = &self.theatre.config.gate.joints.max_velocity_rad_s;
        (0..6)
            .map(|j| v[j] / servo.brake_deceleration_rad_s2[j])
            .fold(0.0, f64::max)
            + 2.0 * servo.max_substep_s
    }

    fn pause_expect(
        &self,
        fault: super::Fault,
        what: &'static str,
        detail: &'static str,
        hazard: &'static str,
    ) -> Expect {
        Expect {
            fault,
            reaction: Reaction::Pause,
            detect_bound_s: 2.0 * self.period_s(),
            stop_bound_s: 2.0 * self.period_s() + self.controlled_stop_s(),
            mode: Some(Mode::Paused),
            log: LogExpect::Registration(hazard, what, detail),
            clock_from_detection: false,
            plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
        }
    }
}

/// Height of the burr centre above the true plane, m.
fn height(c: &Campaign, p: &Vector3<f64>) -> f64 {
    let plane = &c.theatre.bones[0].plan.plan.planes[0];
    plane
        .transformed(&c.true_pose)
        .height(&nalgebra::Point3::from(*p))
}

/// Checks that a paused arm came to rest on its path: within a millimetre of where the fault
/// met it, on the same height above the plane.
fn on_path(c: &Campaign, m: &Measure) -> Check {
    let (Some(a), b) = (m.injected_burr, m.end_burr) else {
        return Check {
            check: "at rest on the path",
            ok: false,
            detail: "not injected".into(),
        };
    };
    let moved = (b - a).norm() * 1e3;
    let dh = (height(c, &b) - height(c, &a)).abs() * 1e3;
    Check {
        check: "at rest on the path",
        ok: moved <= 1.0 && dh <= 0.05,
        detail: format!("{moved:.3} mm from where the fault met it, {dh:.4} mm off its layer"),
    }
}

/// The registration scenarios: the message `msg` arrives mid-cut; then, once the arm has waited
/// a second at rest, the operator tries to resume.
fn registration_fault(
    c: &Campaign,
    msg: registration::wire::RegistrationMsg,
    expect: Expect,
    resume_allowed: bool,
) -> Result<FaultResult, Error> {
    let resume: Cell<Option<bool>> = Cell::new(None);
    let in_use: Cell<Option<u64>> = Cell::new(None);
    let mut script: Script<'_, FixedRegistrations> = Script::new(
        mid_cut(
            c.finishing_layer,
            4,
            c.feed_m_s,
            Some(&c.nominal.trajectory),
        ),
        Box::new(move |_, io, _| io.registrations.publish(Bone::Tibia, msg)),
        0.0,
        0.0,
    );
    script.after = Box::new(|ctl, _, r, m, now| {
        if m.settled_for(now, r.mode) >= 1.0 {
            in_use.set(ctl.intake().in_use(Bone::Tibia).map(|u| u.id));
            resume.set(Some(ctl.command(now, OperatorCommand::Resume).taken));
            return false;
        }
        m.since_injection_s(now) < 5.0
    });
    let run = run_in_process(c, &c.theatre, true, horizon_s(c), script, &[])?;
    let mut extra = vec![on_path(c, &run.m)];
    let resumed = resume.get();
    extra.push(Check {
        check: "waits for the operator",
        ok: resumed == Some(resume_allowed),
        detail: match resumed {
            None => "never came to rest for a second".into(),
            Some(true) => "resume taken after a second at rest".into(),
            Some(false) => "resume refused after a second at rest".into(),
        },
    });
    let job_id = c.nominal.registration_id;
    extra.push(Check {
        check: "registration in use kept",
        ok: in_use.get() == Some(job_id),
        detail: format!(
            "registration in use {:?} (the job's is {job_id})",
            in_use.get()
        ),
    });
    Ok(assess(c, &expect, &run.m, &run.bones, &run.log, extra))
}

/// A new registration (1 mm off) mid-cut: pause, wait for the operator's acceptance.
pub(super) fn new_registration(c: &Campaign) -> Result<FaultResult, Error> {
    let moved = Isometry3::translation(0.001, 0.0, 0.0) * c.true_pose;
    let msg = GivenRegistration::exact(Bone::Tibia, moved).message(c.model_id(), 2);
    let e = c.pause_expect(
        super::Fault::NewRegistration,
        "registration_received",
        "tibia",
        "new_registration",
    );
    registration_fault(c, msg, e, false)
}

/// A heartbeat of the registration in use with one bit of `robot_from_ct` flipped.
pub(super) fn corrupt_registration(c: &Campaign) -> Result<FaultResult, Error> {
    let mut msg = GivenRegistration::exact(Bone::Tibia, c.true_pose)
        .message(c.model_id(), 1)
        .heartbeat(2, 0);
    msg.robot_from_ct[3] = f64::from_bits(msg.robot_from_ct[3].to_bits() ^ (1 << 40));
    let e = c.pause_expect(
        super::Fault::CorruptRegistration,
        "registration_rejected",
        "registration_checksum",
        "rejected",
    );
    registration_fault(c, msg, e, true)
}

/// A registration whose `robot_from_ct` holds NaN, sealed with a valid checksum (a publisher
/// that computed garbage).
pub(super) fn nan_registration(c: &Campaign) -> Result<FaultResult, Error> {
    let mut pose = c.true_pose;
    pose.translation.vector.x = f64::NAN;
    let msg = registration::wire::RegistrationMsg::new(
        &RegistrationSummary {
            bone: Bone::Tibia,
            model: c.model_id(),
            robot_from_ct: pose,
            rms_m: 2e-4,
            weakest_constraint: 0.3,
            predicted_tre_m: 2e-4,
            inliers: 200,
            outliers: 0,
            valid: true,
        },
        crate::run::job::SIM_PUBLISHER,
        1,
        2,
        0,
    );
    let e = c.pause_expect(
        super::Fault::NanRegistration,
        "registration_rejected",
        "registration_not_finite",
        "rejected",
    );
    registration_fault(c, msg, e, true)
}

/// A gate stop of category `reaction` for `code`, detected within `detect_s`.
pub(super) fn gate_stop(
    c: &Campaign,
    fault: super::Fault,
    reaction: Reaction,
    code: &'static str,
    detect_s: f64,
) -> Expect {
    let ramp = match reaction {
        Reaction::StopCat0 => c.brake_s(),
        Reaction::StopCat1
        | Reaction::StopCat2
        | Reaction::Pause
        | Reaction::FaultHold
        | Reaction::ServoWatchdog
        | Reaction::SlowedAtLimit
        | Reaction::Refusal
        | Reaction::RidesThrough => c.controlled_stop_s(),
    };
    Expect {
        fault,
        reaction,
        detect_bound_s: detect_s,
        stop_bound_s: detect_s + ramp,
        mode: Some(Mode::ProtectiveStop),
        log: LogExpect::GateStop(code),
        clock_from_detection: false,
        plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
    }
}

/// Runs `inject` mid-cut on the finishing layer and assesses the run against `e`.
pub(super) fn cut_fault(
    c: &Campaign,
    e: &Expect,
    inject: super::probe::InjectFn<'_, FixedRegistrations>,
    delay: Option<super::probe::DelayFn<'_>>,
    extra: impl FnOnce(&Measure, &Log) -> Vec<Check>,
) -> Result<FaultResult, Error> {
    let mut script = Script::new(
        mid_cut(
            c.finishing_layer,
            4,
            c.feed_m_s,
            Some(&c.nominal.trajectory),
        ),
        inject,
        0.3,
        5.0,
    );
    if let Some(d) = delay {
        script.delay = d;
    }
    let run = run_in_process(c, &c.theatre, true, horizon_s(c), script, &[])?;
    let extra = extra(&run.m, &run.log);
    Ok(assess(c, e, &run.m, &run.bones, &run.log, extra))
}

/// The sensor's samples stop: the gate's freshness check, category 2.
pub(super) fn force_sensor_stale(c: &Campaign) -> Result<FaultResult, Error> {
    let cycles = c.theatre.config.gate.freshness.wrench_max_age_cycles;
    let e = gate_stop(
        c,
        super::Fault::ForceSensorStale,
        Reaction::StopCat2,
        "wrench_stale",
        f64::from(cycles + 2) * c.period_s(),
    );
    cut_fault(
        c,
        &e,
        Box::new(|_, io, _| io.ft.inject(FtFault::Stale)),
        None,
        |_, _| vec![],
    )
}

/// The sensor's link is gone: a hardware fault.
pub(super) fn force_sensor_disconnected(c: &Campaign) -> Result<FaultResult, Error> {
    let e = Expect {
        fault: super::Fault::ForceSensorDisconnected,
        reaction: Reaction::FaultHold,
        detect_bound_s: c.period_s(),
        stop_bound_s: c.period_s() + c.controlled_stop_s(),
        mode: Some(Mode::Fault),
        log: LogExpect::Fault("force_sensor", "force_sensor_fault"),
        clock_from_detection: false,
        plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
    };
    cut_fault(
        c,
        &e,
        Box::new(|_, io, _| io.ft.inject(FtFault::Disconnected)),
        None,
        |_, _| vec![],
    )
}

/// 60 N on the sensor's z axis for 20 samples: above the cutting stop limit (40 N).
pub(super) fn force_spike(c: &Campaign) -> Result<FaultResult, Error> {
    let e = gate_stop(
        c,
        super::Fault::ForceSpike,
        Reaction::StopCat2,
        "cutting_overload",
        3.0 * c.period_s(),
    );
    let spike = FtFault::Spike {
        wrench_sensor: Wrench {
            force_n: Vector3::new(0.0, 0.0, 60.0),
            torque_nm: Vector3::zeros(),
        },
        samples: 20,
    };
    cut_fault(
        c,
        &e,
        Box::new(move |_, io, _| io.ft.inject(spike)),
        None,
        |_, _| vec![],
    )
}

/// The robot link goes silent both ways: the last state repeats, ages and goes stale (the
/// gate's category 1 stop), then reads time out (a fault); commands are lost, and only the
/// servo controller's own watchdog can stop the arm.
pub(super) fn robot_link_timeout(c: &Campaign) -> Result<FaultResult, Error> {
    let arm = &c.theatre.hardware.arm;
    let link_s = arm.link_timeout_ns as f64 * 1e-9;
    let stale_s =
        f64::from(c.theatre.config.gate.freshness.measurement_max_age_cycles + 1) * c.period_s();
    let watchdog_s = arm
        .command_watchdog_ns
        .map_or(f64::INFINITY, |w| w as f64 * 1e-9);
    let e = Expect {
        fault: super::Fault::RobotLinkTimeout,
        reaction: Reaction::ServoWatchdog,
        detect_bound_s: stale_s.min(link_s) + 2.0 * c.period_s(),
        stop_bound_s: watchdog_s + c.brake_s(),
        mode: Some(Mode::ProtectiveStop),
        log: LogExpect::GateStop("measurement_stale"),
        clock_from_detection: false,
        plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
    };
    cut_fault(
        c,
        &e,
        Box::new(|_, io, now| io.robot.inject_link_fault(LinkFault::Down, now)),
        None,
        |_, log| {
            let t = log.transition(Mode::Fault, &serde_json::json!({ "fault": "robot" }));
            vec![Check {
                check: "the link fault is logged too",
                ok: t.is_some(),
                detail: format!(
                    "transition to fault (robot) {}",
                    if t.is_some() { "logged" } else { "MISSING" }
                ),
            }]
        },
    )
}

/// Thirty cycles in a row overrun their deadline by 1.5 ms: the gate stops at the tenth
/// (category 1: ramp, then drives off).
pub(super) fn loop_overruns(c: &Campaign) -> Result<FaultResult, Error> {
    let streak = c.theatre.config.gate.freshness.max_overrun_streak;
    let (n, delay_ns) = (30u32, 1_500_000u64);
    let cycle_s = c.period_s() + delay_ns as f64 * 1e-9;
    let e = gate_stop(
        c,
        super::Fault::LoopOverruns,
        Reaction::StopCat1,
        "overrun_streak",
        f64::from(streak + 1) * cycle_s,
    );
    let left = Cell::new(n);
    let delay: super::probe::DelayFn<'_> = Box::new(|m| {
        if m.injected_ns.is_some() && left.get() > 0 {
            left.set(left.get() - 1);
            delay_ns
        } else {
            0
        }
    });
    cut_fault(c, &e, Box::new(|_, _, _| {}), Some(delay), |_, _| vec![])
}

/// The emergency stop: category 0, drives off in the cycle it is pressed.
pub(super) fn emergency_stop(c: &Campaign) -> Result<FaultResult, Error> {
    let e = gate_stop(
        c,
        super::Fault::EmergencyStop,
        Reaction::StopCat0,
        "estop",
        0.0,
    );
    cut_fault(
        c,
        &e,
        Box::new(|ctl, _, now| {
            ctl.command(now, OperatorCommand::EStop);
        }),
        None,
        |m, _| {
            vec![Check {
                check: "drives off in the same cycle",
                ok: m.first_drive == Some(DriveState::PowerOff),
                detail: format!(
                    "drive released in the cycle of the e-stop: {:?}",
                    m.first_drive
                ),
            }]
        },
    )
}
