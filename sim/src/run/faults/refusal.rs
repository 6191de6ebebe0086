//! The plan faults: refused before any motion, naming what is wrong.
//!
//! - **Unreachable plan.** The registration places the tibia 0.27 m and 25° away from the
//!   plan's default placement, where the arm cannot follow the toolpath. The planner (the same
//!   `plan_bone` the controller's planner thread runs for every new registration) refuses it
//!   naming the first failing waypoint — plane, layer, pass, segment, CT millimetres, and why —
//!   and hands the loop no trajectory; the controller, running with that registration, stays
//!   Idle and refuses Start. The arm never moves.
//! - **Bad plane.** A plan file whose plane normal is not a unit vector. The controller's
//!   session (`tka-controller run` in process) refuses to start, naming the file, the line and
//!   the field, before its loop thread or any backend exists.

use std::cell::Cell;
use std::path::Path;

use controller::app::session::{Rigging, SessionConfig, run_session};
use controller::app::{AppError, NoHooks, plan_bone};
use controller::kinematics::Puma560;
use controller::modes::{Mode, OperatorCommand};
use controller::registration_intake::FixedRegistrations;
use controller::rt::StepClock;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use registration::wire::Bone;

use super::probe::{BonePlanes, Probe, Script};
use super::verdict::{Check, FaultResult, Reaction, cut_figures};
use super::{Campaign, Fault};
use crate::error::Error;

/// Where the unreachable registration puts the tibia: moved (−153, 63, 217) mm in the robot
/// frame and turned 0.43 rad about an axis in its CT frame. Found by sampling placements; the
/// planner's answer is checked by the scenario, not assumed.
fn unreachable_pose(default: &Isometry3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(-0.153, 0.063, 0.217),
        UnitQuaternion::identity(),
    ) * default
        * Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.11, -0.09, 0.40)),
        )
}

/// A result for a refusal: the arm never moved, so the stop time is zero.
fn refusal_result(
    fault: Fault,
    injected: String,
    reason: String,
    checks: Vec<Check>,
    overcut: f64,
    outside: f64,
    simulated_s: f64,
) -> FaultResult {
    FaultResult {
        fault: fault.name(),
        passed: checks.iter().all(|c| c.ok),
        stop_ms: Some(0.0),
        max_overcut_mm: overcut,
        removed_outside_mm3: outside,
        reason,
        description: fault.describe(),
        injected,
        detected_ms: Some(0.0),
        expected_reaction: Reaction::Refusal,
        reaction: Reaction::Refusal.describe().into(),
        stop_bound_ms: Some(0.0),
        max_burr_beyond_plane_mm: 0.0,
        removed_beyond_plane_mm3: 0.0,
        speed_at_injection_mm_s: 0.0,
        checks,
        simulated_s,
        wall_s: 0.0,
        recovery: None,
    }
}

/// The unreachable registration: refused by the planner, and the controller never starts.
pub(super) fn unreachable_plan(c: &Campaign) -> Result<FaultResult, Error> {
    let tb = &c.theatre.bones[0];
    let pose = unreachable_pose(&c.true_pose);
    let refused = plan_bone(&tb.plan, &Puma560::corke(), &pose, 1);
    let message = match &refused {
        Ok(_) => String::new(),
        Err(f) => f.message.clone(),
    };
    let mut checks = vec![Check {
        check: "planner refuses",
        ok: refused.is_err(),
        detail: if refused.is_ok() {
            "the plan was planned at the unreachable placement".into()
        } else {
            format!("plan_bone: {message}")
        },
    }];
    let names_waypoint = message.contains("layer")
        && message.contains("pass")
        && message.contains("at CT (")
        && tb
            .plan
            .plan
            .planes
            .iter()
            .any(|p| message.contains(&format!("\"{}\"", p.name)));
    checks.push(Check {
        check: "names the failing waypoint",
        ok: names_waypoint,
        detail: "plane, layer, pass, segment and CT millimetres in the message".into(),
    });

    // The controller with that registration and, as the planner sends none, no trajectory.
    let wired = c.wire_controller(&pose, None)?;
    let q0 = c.nominal.trajectory.start_joints();
    let refusals = Cell::new(0u32);
    let executing = Cell::new(false);
    let script: Script<'_, FixedRegistrations> = Script::new(
        Box::new(|ctl, _, r, now| {
            executing.set(executing.get() || r.mode == Mode::Executing);
            // The operator presses Start every 100 ms.
            if matches!(r.mode, Mode::Idle | Mode::Ready) && now % 100_000_000 == 0 {
                if ctl.awaiting_power_on() {
                    ctl.command(now, OperatorCommand::PowerOn);
                }
                ctl.command(now, OperatorCommand::EnableHeld);
                if !ctl.command(now, OperatorCommand::Start).taken {
                    refusals.set(refusals.get() + 1);
                }
            }
            false
        }),
        Box::new(|_, _, _| {}),
        0.0,
        0.0,
    );
    let planes = vec![BonePlanes::new(Bone::Tibia, &tb.plan.plan, &c.true_pose)?];
    let mut probe = Probe::new(script, planes, &[]);
    let super::StageRun { report, log, bones } = wired.run_on_stage(c, q0, &mut probe, 2.0)?;
    let (overcut, _) = cut_figures(&bones);
    let outside = bones.iter().fold(0.0, |a, b| a + b.removed_outside_mm3);
    let refusal_logged = log.refusal("start").map(str::to_string);
    checks.push(Check {
        check: "controller refuses to start",
        ok: refusals.get() > 0 && !executing.get() && refusal_logged.is_some(),
        detail: format!(
            "{} start commands refused over {:.1} s, final mode {}; logged: {}",
            refusals.get(),
            report.elapsed_ns as f64 * 1e-9,
            report.final_mode.name(),
            refusal_logged.as_deref().unwrap_or("MISSING")
        ),
    });
    // The gate holds where the encoders say the arm is: within one count of where it stood.
    let count = c
        .theatre
        .hardware
        .arm
        .servo
        .encoder_resolution_rad
        .iter()
        .fold(0.0_f64, |a, r| a.max(*r));
    checks.push(Check {
        check: "arm never moved",
        ok: probe.m.max_travel_rad <= count && overcut == 0.0 && outside == 0.0,
        detail: format!(
            "largest joint travel {:.2e} rad (one encoder count {count:.2e}); nothing cut ({outside:.3} mm³ outside)",
            probe.m.max_travel_rad
        ),
    });
    Ok(refusal_result(
        Fault::UnreachablePlan,
        "registration, before the job".into(),
        message,
        checks,
        overcut,
        outside,
        report.elapsed_ns as f64 * 1e-9,
    ))
}

/// The 1-based line of the first line of `text` containing `needle`.
fn line_of(text: &str, needle: &str) -> Option<usize> {
    text.lines().position(|l| l.contains(needle)).map(|i| i + 1)
}

/// A plan file with a non-unit normal: the session refuses to start.
pub(super) fn bad_plane(c: &Campaign) -> Result<FaultResult, Error> {
    let src = &c.opts.tibia_plan;
    let text = std::fs::read_to_string(src).map_err(|e| Error::io(src, e))?;
    let model = src
        .parent()
        .unwrap_or(Path::new("."))
        .join("../bones/tibia.ply");
    let good = "normal = [0.0, -0.052335956243, 0.998629534755]";
    let bad = "normal = [0.0, -0.052335956243, 0.9]";
    if !text.contains(good) {
        return Err(Error::Setup(format!(
            "{}: the tibial plane's normal is not the bundled one",
            src.display()
        )));
    }
    let text = text.replacen(good, bad, 1).replacen(
        "model = \"../bones/tibia.ply\"",
        &format!("model = {:?}", model.display().to_string()),
        1,
    );
    std::fs::create_dir_all(&c.opts.work_dir).map_err(|e| Error::io(&c.opts.work_dir, e))?;
    let file = c.opts.work_dir.join("bad_plane.toml");
    registration::io::write_atomic(&file, text.as_bytes()).map_err(|e| Error::io(&file, e))?;
    let line = line_of(&text, bad).unwrap_or(0);

    let session = SessionConfig {
        read_model: registration::io::read_model_points,
        plans: vec![file.clone()],
        rate_hz: c.opts.rate_hz,
        registration_service: registration::wire::DEFAULT_SERVICE.into(),
        operator_service: None,
        stdin: false,
        log: None,
        overwrite_log: false,
        log_every: 10,
        auto_start: true,
        duration_s: Some(1.0),
        until_done: true,
        after_stop_s: Some(0.1),
        realtime: false,
        realtime_cpu: None,
        isolation: None,
        hardware_inputs: false,
        handle_signals: false,
    };
    let built = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = built.clone();
    let result = run_session(&session, StepClock::new(0), move |_ctx| {
        flag.store(true, std::sync::atomic::Ordering::SeqCst);
        Err::<Rigging<crate::arm::SimArm<Puma560>, crate::ft::SimForceSensor, NoHooks>, _>(
            AppError::Config("the fault campaign builds no rig for a bad plan".into()),
        )
    });
    let message = match &result {
        Err(AppError::Plan(m)) => m.clone(),
        Err(e) => e.to_string(),
        Ok(_) => String::new(),
    };
    let expected = format!("{}:{line}: planes[0].normal", file.display());
    let checks = vec![
        Check {
            check: "session refuses",
            ok: matches!(result, Err(AppError::Plan(_))),
            detail: if result.is_ok() {
                "the session ran".into()
            } else {
                message.clone()
            },
        },
        Check {
            check: "names the file, line and field",
            ok: message.starts_with(&expected),
            detail: format!("expected \"{expected}: …\""),
        },
        Check {
            check: "no backend was built",
            ok: !built.load(std::sync::atomic::Ordering::SeqCst),
            detail: "the loop thread never started (no arm, no sensor)".into(),
        },
    ];
    Ok(refusal_result(
        Fault::BadPlane,
        "plan file, at session start".into(),
        message,
        checks,
        0.0,
        0.0,
        0.0,
    ))
}
