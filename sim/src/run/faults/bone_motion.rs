//! Bone motion (issue 15 §4): the tibia slips (0.5, 1, 3 mm, with a 0.2° turn) during the
//! finishing pass and during a rapid, creeps (0.1 mm/s), and the monitor drops out or reports a
//! noise spike. The world moves the bone ([`crate::cutting::motion`]), the simulated monitor
//! ([`crate::monitor`]) sees it at 100 Hz with 5 ms of latency, and the controller's gate must
//! stop (`bone_motion`, `bone_motion_monitor_stale`: category 2, spindle off).
//!
//! The slips are the worst direction: along the plane's normal into the burr (with a lateral
//! half), so the bone itself carries kept bone into the spinning burr before any monitor can
//! see it. The cut is judged against the *moved* plane (the height maps live in the bone's CT
//! frame): deepest cut at most 0.1 mm beyond what the slip carried into the burr (the bone's
//! displacement along the plane's normal at the burr), and the burr at rest within 50 ms of a
//! slip in the finishing pass (the goal). A rapid runs at up to 0.9 of the joints'
//! speed limits: its category 2 ramp takes up to `v/a` (0.2 s), so its bound is the controlled
//! stop's, as for every other stop from a rapid; the spindle is off and the burr is in the air.

use nalgebra::{Point3, Vector3};
use safety::Reason;

use std::cell::RefCell;
use std::rc::Rc;

use super::cutting::{Run, gate_stop, horizon_s, mid_cut, run_probed_with_inbox};
use super::probe::{Measure, ReadyFn, Script};
use super::verdict::{AfterRecovery, Check, FaultResult, LogExpect, Reaction, assess, cut_figures};
use super::{Campaign, Fault};
use crate::cutting::motion::{EventKind, Trigger};
use crate::cutting::{MotionEvent, MotionScript};
use crate::digitizer::DigitizerConfig;
use crate::error::Error;
use crate::evaluate::{BoneReport, EvalParams};
use crate::run::recovery::{InProcess, Recovery, RecoveryBone};
use crate::run::rig::Theatre;
use controller::modes::Mode;
use controller::registration_intake::FixedRegistrations;

/// The goal: burr at rest within this of a slip in the finishing pass, s.
pub const SLIP_TO_REST_S: f64 = 0.050;

/// What the probe measured and the cut as it was once the arm stood still after the stop.
type AtStop = (Measure, Vec<BoneReport>);

/// The recovery gives up this long after the injection, s (simulated).
const RECOVERY_GIVE_UP_S: f64 = 600.0;

/// Where the scenario fires its event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Moment {
    /// Mid-cut on the tibia's finishing layer.
    Finishing,
    /// In a rapid (spindle off, the burr faster than 50 mm/s) on the finishing layer.
    Rapid,
}

/// The tibial plane's normal (into the material to remove) and in-plane u axis, robot frame.
fn plane_axes(c: &Campaign) -> (Vector3<f64>, Vector3<f64>) {
    let bone = &c.theatre.bones[0].voxels;
    match bone.maps().first() {
        Some(m) => (
            c.true_pose.rotation * m.plane().normal_ct.into_inner(),
            c.true_pose.rotation * m.plane().u_ct.into_inner(),
        ),
        None => (Vector3::z(), Vector3::x()),
    }
}

/// A slip of `mm` along the plane's normal into the burr with half as much along the plane, and
/// a 0.2° turn about the plane's u axis, over 5 ms.
fn slip(c: &Campaign, mm: f64) -> EventKind {
    let (n, u) = plane_axes(c);
    EventKind::Slip {
        translation_m: (n + 0.5 * u).normalize() * mm * 1e-3,
        rotation_rad: u * 0.2f64.to_radians(),
        duration_ns: 5_000_000,
    }
}

/// The campaign's theatre with a monitor fitted and the bone's one event, fired by the script.
fn theatre_with(c: &Campaign, kind: EventKind) -> Theatre {
    let mut th = c.theatre.clone();
    th.hardware.monitor.enabled = true;
    th.hardware.bone_motion = Some(MotionScript {
        seed: c.opts.seed,
        fixation: None,
        events: vec![MotionEvent {
            bone: "tibia".into(),
            trigger: Trigger::At(u64::MAX),
            kind,
        }],
    });
    th
}

fn ready<'a>(c: &'a Campaign, moment: Moment) -> ReadyFn<'a, FixedRegistrations> {
    match moment {
        Moment::Finishing => {
            let mut cutting = mid_cut(
                c.finishing_layer,
                4,
                c.feed_m_s,
                Some(&c.nominal.trajectory),
            );
            // Over bone, not over the air beyond the bone's outline the passes run out to: a
            // millimetre below the burr, on the planned plane's normal, there is bone.
            Box::new(move |ctl, io, r, now| {
                cutting(ctl, io, r, now) && {
                    let w = io.robot.world().borrow();
                    let (Some(tool), Some(bone)) = (w.robot_from_tool(), w.bones().first()) else {
                        return false;
                    };
                    let Some(plane) = bone.maps().first().map(|m| m.plane()) else {
                        return false;
                    };
                    let burr_ct = bone
                        .robot_from_ct()
                        .inverse_transform_point(&Point3::from(tool.translation.vector));
                    let below = burr_ct - plane.normal_ct.into_inner() * (w.burr_radius_m() + 1e-3);
                    bone.grid().initial_distance(&below) < -0.5e-3
                }
            })
        }
        Moment::Rapid => {
            let layer = c.finishing_layer;
            Box::new(move |ctl, io, r, _| {
                r.mode == Mode::Executing
                    && ctl.progress().is_some_and(|(_, _, l, _)| l == layer)
                    && {
                        let w = io.robot.world().borrow();
                        !w.spindle_on() && w.tool_velocity_robot_m_s().norm() > 0.05
                    }
            })
        }
    }
}

/// The monitor's timing as the gate sees it: a sample's period and latency, s.
fn monitor_delay_s(c: &Campaign) -> (f64, f64) {
    let m = &c.theatre.hardware.monitor;
    (m.period_ns as f64 * 1e-9, m.latency_ns as f64 * 1e-9)
}

/// The reasons that may stop a slip into the burr first: the bone monitor, or the force at the
/// burr a sample earlier (the bone pushed into the spinning burr: the cutting force past its
/// stop limit, or the feed's force control braking harder than the joints' acceleration
/// limit). Whichever stops first, `bone_motion` must follow: it is what asks for a new
/// registration.
const SLIP_STOPS: &[&str] = &[
    "bone_motion",
    "cutting_overload",
    "joint_acceleration_limit",
];

/// Volume a sphere of radius `r` removes from a half-space it stands `d` deep in, moving `l`
/// along the surface: the cap, and the circular segment swept, m³.
fn swept_cap_m3(r: f64, d: f64, l: f64) -> f64 {
    let d = d.clamp(0.0, 2.0 * r);
    let cap = std::f64::consts::PI * d * d * (3.0 * r - d) / 3.0;
    let h = r - d;
    let segment =
        r * r * (h / r).clamp(-1.0, 1.0).acos() - h * (2.0 * r * d - d * d).max(0.0).sqrt();
    cap + segment * l
}

/// Runs one bone-motion scenario: `kind` fired at `moment`, the gate expected to stop with
/// `code` (any of `codes` first, when given) within `detect_s` (burr at rest by `stop_s`).
fn run(
    c: &Campaign,
    fault: Fault,
    moment: Moment,
    kind: EventKind,
    code: &'static str,
    detect_s: f64,
    stop_s: f64,
) -> Result<FaultResult, Error> {
    let th = theatre_with(c, kind);
    let slip = matches!(kind, EventKind::Slip { .. });
    let reaction = if code == "bone_motion" {
        Reaction::StopCat1
    } else {
        Reaction::StopCat2
    };
    let mut e = gate_stop(c, fault, reaction, code, detect_s);
    e.stop_bound_s = stop_s;
    if slip {
        e.log = LogExpect::GateStopAnyOf(SLIP_STOPS);
    }
    let mut script = Script::new(
        ready(c, moment),
        Box::new(|_, io, now| {
            io.robot.world().borrow_mut().fire_bone_event(0, now);
        }),
        0.3,
        8.0,
    );
    // After the stop: the operating room's recovery (re-digitize, re-register from the
    // registration in use, accept, resume) until the job is done. What the stop did is judged
    // on a snapshot taken once the arm has stood still a quarter of a second, before anything
    // of the recovery moves it.
    let inbox = crossbeam_channel::bounded(8);
    let tb = &th.bones[0];
    let mut in_process = InProcess::new(tb, inbox.0.clone(), c.opts.seed)?;
    let recovery = Rc::new(RefCell::new(Recovery::new(
        vec![RecoveryBone::new(tb, 0, c.true_pose)],
        DigitizerConfig {
            seed: c.opts.seed,
            ..DigitizerConfig::default()
        },
    )));
    let stopped: Rc<RefCell<Option<AtStop>>> = Rc::default();
    let (rec, snap) = (recovery.clone(), stopped.clone());
    script.after = Box::new(move |ctl, io, r, m, now| {
        if snap.borrow().is_none() && m.settled_for(now, r.mode) >= 0.25 {
            let bones = io
                .robot
                .world()
                .borrow_mut()
                .evaluate(&EvalParams::default());
            *snap.borrow_mut() = Some((m.clone(), bones));
        }
        let mut rec = rec.borrow_mut();
        rec.after_cycle(ctl, io, r, now, &mut |req, regs| in_process.run(req, regs));
        let failed = rec.reports.last().is_some_and(|x| x.failure.is_some());
        !(r.mode == Mode::Done
            || (failed && m.settled_for(now, r.mode) >= 1.0)
            || m.since_injection_s(now) >= RECOVERY_GIVE_UP_S)
    });
    let run = run_probed_with_inbox(
        c,
        &th,
        true,
        true,
        horizon_s(c) + RECOVERY_GIVE_UP_S,
        script,
        &[Reason::BoneMotion, Reason::BoneMotionMonitorStale],
        inbox,
    )?;
    let finished = run.bones.clone();
    let done = run.m.end_mode == Mode::Done;
    let (at_stop, bones_at_stop) = stopped.take().unwrap_or((run.m.clone(), run.bones.clone()));
    let run = Run {
        m: at_stop,
        bones: bones_at_stop,
        ..run
    };
    // What the bone carried into the burr: its displacement along the plane's normal at the
    // burr (where the burr was when the event began), as the world has it at the end.
    let (n, _) = plane_axes(c);
    let burr = Point3::from(run.m.injected_burr.unwrap_or_default());
    let moved = run.final_displacement;
    let carried_mm = ((moved * burr - burr).dot(&n)).max(0.0) * 1e3;
    let mut r = assess(c, &e, &run.m, &run.bones, &run.log, vec![]);
    // Against the moved plane: the slip's own depth is no overcut of the controller's.
    let (overcut, beyond_plane) = cut_figures(&run.bones);
    let tol = super::verdict::PLANE_TOLERANCE_MM + carried_mm;
    let outside = run.bones.iter().fold(0.0, |a, b| a + b.removed_outside_mm3);
    r.checks.retain(|k| {
        k.check != "within 0.1 mm of the planes" && k.check != "nothing removed outside the prism"
    });
    r.checks.push(Check {
        check: "within 0.1 mm of the moved plane beyond what the bone carried",
        ok: overcut <= tol,
        detail: format!(
            "deepest cut {overcut:.4} mm below the moved plane; the bone carried {carried_mm:.4} mm \
             into the burr (bound {tol:.3} mm); {beyond_plane:.3} mm³ removed beyond it"
        ),
    });
    if slip {
        // What the slip carried in is removed below the moved plane (and, on the voxels,
        // outside the moved prism's allowed region): no more than the burr standing that deep
        // in the bone removes while it travels on at the feed until it is at rest.
        let radius = c.theatre.config.gate.burr_radius_m;
        let travel = run.m.injected_speed_m_s * run.m.stop_ms().unwrap_or(f64::INFINITY) * 1e-3;
        let bound = swept_cap_m3(radius, tol * 1e-3, travel) * 1e9;
        r.checks.push(Check {
            check: "bone motion latched",
            ok: run.m.reasons_after.contains(Reason::BoneMotion),
            detail: format!(
                "bone_motion {} after the slip (a new registration is asked for)",
                if run.m.reasons_after.contains(Reason::BoneMotion) {
                    "active"
                } else {
                    "NOT active"
                }
            ),
        });
        r.checks.push(Check {
            check: "removed no more than the slip carried into the burr",
            ok: beyond_plane <= bound && outside <= bound,
            detail: format!(
                "{beyond_plane:.3} mm³ below the moved plane, {outside:.3} mm³ outside the \
                 moved prism's allowed region (voxels); bound {bound:.3} mm³: a {:.1} mm burr \
                 {tol:.3} mm deep, travelling {:.2} mm",
                radius * 1e3,
                travel * 1e3
            ),
        });
    } else {
        r.checks.push(Check {
            check: "nothing removed outside the moved prism",
            ok: outside <= super::verdict::NOTHING_MM3,
            detail: format!("{outside:.3} mm³ outside the prism"),
        });
    }
    let report = recovery
        .borrow()
        .reports
        .last()
        .cloned()
        .unwrap_or_default();
    let after = AfterRecovery {
        planes: finished
            .iter()
            .flat_map(|b| &b.planes)
            .map(|p| (p.name.clone(), p.position_error_mm, p.orientation_error_deg))
            .collect(),
        max_overcut_mm: cut_figures(&finished).0,
        done,
        recovery: report,
    };
    r.checks.push(recovered_check(&after));
    r.checks.push(finished_planes_check(&after));
    r.recovery = Some(after);
    r.passed = r.checks.iter().all(|k| k.ok);
    Ok(r)
}

/// The recovery's check: re-registered (within 0.5 mm of the moved bone at the planes),
/// accepted, resumed, done.
fn recovered_check(a: &AfterRecovery) -> Check {
    let rec = &a.recovery;
    let ok = rec.failure.is_none()
        && rec.reregistration_error_mm.is_some_and(|e| e <= 0.5)
        && rec.accepted
        && rec.resumed_at_s.is_some()
        && a.done;
    Check {
        check: "re-registered, accepted, resumed, done",
        ok,
        detail: match &rec.failure {
            Some(f) => format!("recovery failed: {f}"),
            None => format!(
                "{} points; new registration {} mm from the moved bone at the planes (the \
                 bone moved {:.2} mm, {:.2}°); accept {}; resumed {}; job {}{}",
                rec.points,
                rec.reregistration_error_mm
                    .map_or("-".into(), |e| format!("{e:.3}")),
                rec.true_move_mm,
                rec.true_move_deg,
                if rec.accepted { "taken" } else { "NOT taken" },
                rec.resumed_at_s
                    .map_or("never".into(), |t| format!("at {t:.2} s")),
                if a.done { "done" } else { "NOT done" },
                if rec.refusals.is_empty() {
                    String::new()
                } else {
                    format!("; refused on the way: {}", rec.refusals.join(" | "))
                }
            ),
        },
    }
}

/// The finished planes within the implant's 1 mm / 1° against the moved bone, like an
/// undisturbed run.
fn finished_planes_check(a: &AfterRecovery) -> Check {
    let within = |p: &(String, Option<f64>, Option<f64>)| {
        p.1.is_some_and(|e| e <= crate::run::surgery::GOAL_MM)
            && p.2.is_some_and(|e| e <= crate::run::surgery::GOAL_DEG)
    };
    let fmt = |v: Option<f64>| v.map_or("not measured".into(), |v| format!("{v:.3}"));
    Check {
        check: "finished planes within 1 mm / 1° of the moved bone",
        ok: !a.planes.is_empty() && a.planes.iter().all(within),
        detail: a
            .planes
            .iter()
            .map(|p| format!("{}: {} mm, {}°", p.0, fmt(p.1), fmt(p.2)))
            .collect::<Vec<_>>()
            .join("; "),
    }
}

/// A slip of `mm` at `moment`.
pub(super) fn slip_scenario(
    c: &Campaign,
    fault: Fault,
    moment: Moment,
    mm: f64,
) -> Result<FaultResult, Error> {
    let (period, latency) = monitor_delay_s(c);
    // The slip's 5 ms, a sample's period and latency, one control cycle.
    let detect = 0.005 + period + latency + c.period_s();
    let stop = match moment {
        Moment::Finishing => SLIP_TO_REST_S,
        Moment::Rapid => detect + c.controlled_stop_s(),
    };
    run(c, fault, moment, slip(c, mm), "bone_motion", detect, stop)
}

/// The scenarios, by fault.
pub(super) fn scenario(c: &Campaign, fault: Fault) -> Result<FaultResult, Error> {
    use Moment::{Finishing, Rapid};
    let (period, latency) = monitor_delay_s(c);
    match fault {
        Fault::BoneSlip05Finishing => slip_scenario(c, fault, Finishing, 0.5),
        Fault::BoneSlip1Finishing => slip_scenario(c, fault, Finishing, 1.0),
        Fault::BoneSlip3Finishing => slip_scenario(c, fault, Finishing, 3.0),
        Fault::BoneSlip05Rapid => slip_scenario(c, fault, Rapid, 0.5),
        Fault::BoneSlip1Rapid => slip_scenario(c, fault, Rapid, 1.0),
        Fault::BoneSlip3Rapid => slip_scenario(c, fault, Rapid, 3.0),
        Fault::BoneCreep => {
            // 0.1 mm/s into the burr: the threshold is reached after 3 s.
            let (n, _) = plane_axes(c);
            let threshold = c.theatre.config.gate.bone_motion.max_displacement_m;
            let rate = 0.1e-3;
            let detect = threshold / rate + period + latency + c.period_s();
            run(
                c,
                fault,
                Finishing,
                EventKind::Creep {
                    velocity_m_s: n * rate,
                    duration_ns: 60_000_000_000,
                },
                "bone_motion",
                detect,
                detect + SLIP_TO_REST_S,
            )
        }
        Fault::BoneMonitorDropout => {
            let age = f64::from(c.theatre.config.gate.bone_motion.max_age_cycles);
            // The last sample may be a period old when the dropout begins.
            let detect = period + (age + 1.0) * c.period_s();
            run(
                c,
                fault,
                Finishing,
                EventKind::MonitorDropout {
                    duration_ns: 500_000_000,
                },
                "bone_motion_monitor_stale",
                detect,
                detect + SLIP_TO_REST_S,
            )
        }
        Fault::BoneMonitorNoiseSpike => {
            // A false 0.5 mm for 20 ms: the gate cannot tell it from a slip and stops.
            let (n, _) = plane_axes(c);
            let detect = period + latency + c.period_s();
            run(
                c,
                fault,
                Finishing,
                EventKind::MonitorNoiseSpike {
                    translation_m: n * 0.5e-3,
                    duration_ns: 20_000_000,
                },
                "bone_motion",
                detect,
                detect + SLIP_TO_REST_S,
            )
        }
        _ => Err(Error::Setup(format!(
            "{} is not a bone-motion scenario",
            fault.name()
        ))),
    }
}
