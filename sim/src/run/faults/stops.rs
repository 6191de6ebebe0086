//! Issue 12's stops, in process on simulated time:
//!
//! - **SIGTERM mid-cut.** On the finishing layer, the signal's flag is raised as the handler
//!   would and polled as the session polls it (`SignalWatch`): a category 1 stop along the
//!   path, the drives off, the drives' own word on it, then the loop ends by itself.
//! - **Boot stays powered off.** The controller boots with the registration and its trajectory
//!   ready and the enabling device held; the operator presses Start and jog without powering
//!   the drives: both refused, and for a second not one command powers them; then `power on`
//!   does.
//! - **Jitter trace.** The whole tibial job through this machine's recorded wake-up lateness
//!   (`TraceClock`): no stop, within 0.1 mm.

use std::cell::Cell;

use controller::app::SignalWatch;
use controller::app::runner::EndReason;
use controller::modes::{JogMode, Mode, OperatorCommand};
use controller::rt::{LatenessTrace, TraceClock};
use registration::wire::Bone;
use safety::DriveState;

use super::cutting::{mid_cut, run_probed};
use super::probe::Script;
use super::verdict::{Check, Expect, FaultResult, LogExpect, Reaction, assess, cut_figures};
use super::{Campaign, Fault};
use crate::error::Error;
use crate::run::job::{GivenRegistration, JobOptions, run_job_on};

/// SIGTERM on the finishing layer: a controlled stop (category 1), the drives off, the end.
pub(super) fn sigterm_mid_cut(c: &Campaign) -> Result<FaultResult, Error> {
    let signals = SignalWatch::new();
    let powered_at_end = Cell::new(true);
    let mut script = Script::new(
        mid_cut(
            c.finishing_layer,
            4,
            c.feed_m_s,
            Some(&c.nominal.trajectory),
        ),
        Box::new(|ctl, _, now| {
            // What the handler and the session's hook do, in that order.
            signals.raise(true);
            if let Some(cause) = signals.poll() {
                ctl.request_shutdown(now, cause);
            }
        }),
        0.0,
        0.0,
    );
    // The loop must end by itself once the drives are off; 5 s bounds a shutdown that never
    // completes (a failure).
    script.after = Box::new(|_, io, _, m, now| {
        powered_at_end.set(io.robot.servo().status().powered);
        m.since_injection_s(now) < 5.0
    });
    let run = run_probed(
        c,
        &c.theatre,
        true,
        true,
        super::cutting::horizon_s(c),
        script,
        &[],
    )?;
    let e = Expect {
        fault: Fault::SigtermMidCut,
        reaction: Reaction::StopCat1,
        detect_bound_s: c.period_s(),
        stop_bound_s: c.period_s() + c.controlled_stop_s(),
        mode: Some(Mode::ShuttingDown),
        log: LogExpect::Shutdown("sigterm"),
        clock_from_detection: false,
        plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
    };
    let extra = vec![Check {
        check: "drives off before the end",
        ok: run.end == EndReason::Quit && !powered_at_end.get(),
        detail: format!(
            "the loop ended by {:?}; the servos {} at the last cycle",
            run.end,
            if powered_at_end.get() {
                "still POWERED"
            } else {
                "unpowered, brakes on"
            }
        ),
    }];
    Ok(assess(c, &e, &run.m, &run.bones, &run.log, extra))
}

/// Boot with everything ready and the enabling device held; Start and jog without power on.
pub(super) fn boot_stays_powered_off(c: &Campaign) -> Result<FaultResult, Error> {
    let ready_since: Cell<Option<u64>> = Cell::new(None);
    let replies: Cell<(bool, bool)> = Cell::new((true, true));
    let powered_before = Cell::new(false);
    let power_on: Cell<Option<(bool, u64)>> = Cell::new(None);
    let held_after = Cell::new(false);
    // The measurement up to the power on: what the boot did (the servos settling under power
    // afterwards is not part of it).
    let before_power_on: std::cell::RefCell<Option<super::probe::Measure>> = Default::default();
    let mut script: Script<'_, controller::registration_intake::FixedRegistrations> = Script::new(
        Box::new(|_, _, r, now| {
            if r.mode != Mode::Ready {
                return false;
            }
            let since = ready_since.get().unwrap_or(now);
            ready_since.set(Some(since));
            now.saturating_sub(since) >= 500_000_000
        }),
        Box::new(|ctl, _, now| {
            ctl.command(now, OperatorCommand::EnableHeld);
            let start = ctl.command(now, OperatorCommand::Start).taken;
            let jog = ctl
                .command(now, OperatorCommand::JogOn(JogMode::Free))
                .taken;
            replies.set((start, jog));
        }),
        0.0,
        0.0,
    );
    script.after = Box::new(|ctl, io, r, m, now| {
        let powered = io.robot.servo().status().powered || r.decision.drive != DriveState::PowerOff;
        match power_on.get() {
            None if m.since_injection_s(now) >= 1.0 => {
                *before_power_on.borrow_mut() = Some(m.clone());
                let taken = ctl.command(now, OperatorCommand::PowerOn).taken;
                power_on.set(Some((taken, now)));
                powered_before.set(powered_before.get() || powered);
                true
            }
            None => {
                powered_before.set(powered_before.get() || powered);
                true
            }
            Some((_, at)) => {
                if now.saturating_sub(at) >= 100_000_000 {
                    held_after.set(r.decision.drive == DriveState::Hold);
                    return false;
                }
                true
            }
        }
    });
    let run = run_probed(c, &c.theatre, false, false, 60.0, script, &[])?;
    let e = Expect {
        fault: Fault::BootStaysPoweredOff,
        reaction: Reaction::Refusal,
        detect_bound_s: 0.0,
        stop_bound_s: 0.0,
        mode: Some(Mode::Ready),
        log: LogExpect::Refused("start", "drives are off"),
        clock_from_detection: false,
        plane_tolerance_mm: super::verdict::PLANE_TOLERANCE_MM,
    };
    let (start, jog) = replies.get();
    let extra = vec![
        Check {
            check: "start and jog refused",
            ok: !start && !jog,
            detail: format!(
                "start {}, jog {}",
                if start { "TAKEN" } else { "refused" },
                if jog { "TAKEN" } else { "refused" }
            ),
        },
        Check {
            check: "drives off until power on",
            ok: !powered_before.get(),
            detail: if powered_before.get() {
                "a command or the servos were POWERED before the operator's power on".into()
            } else {
                "every command power-off and the servos unpowered for a second after start".into()
            },
        },
        Check {
            check: "power on powers them",
            ok: power_on.get().is_some_and(|(t, _)| t) && held_after.get(),
            detail: format!(
                "power on {:?}; holding with power 100 ms later: {}",
                power_on
                    .get()
                    .map(|(t, _)| if t { "taken" } else { "refused" }),
                held_after.get()
            ),
        },
    ];
    // The refusal is immediate and nothing moves: detected and at rest at 0 ms.
    let m = before_power_on.borrow().clone().unwrap_or(run.m);
    Ok(assess(c, &e, &m, &run.bones, &run.log, extra))
}

/// The whole tibial job replaying the recorded lateness trace.
pub(super) fn jitter_trace(c: &Campaign) -> Result<FaultResult, Error> {
    let trace =
        LatenessTrace::load(&c.opts.lateness_trace).map_err(|e| Error::Setup(e.to_string()))?;
    let opts = JobOptions {
        seed: c.opts.seed,
        ..JobOptions::default()
    };
    let out = run_job_on(
        &c.theatre,
        &[c.true_pose],
        &[GivenRegistration::exact(Bone::Tibia, c.true_pose)],
        &opts,
        &mut controller::app::NoHooks,
        TraceClock::new(0, &trace, 0),
    )?;
    let stats = &out.report.stats;
    let (overcut, beyond) = cut_figures(&out.bones);
    let outside = out.bones.iter().fold(0.0, |a, b| a + b.removed_outside_mm3);
    let done = out.report.final_mode == Mode::Done && out.stop_reason.is_none();
    let checks = vec![
        Check {
            check: "the trace skips deadlines",
            ok: stats.overruns > 0,
            detail: format!(
                "{} of {} wake-ups over 1 ms late, longest {} µs; the loop skipped {} deadlines (longest streak {})",
                trace.count_over_us(1000),
                trace.len(),
                trace.max_us(),
                stats.overruns,
                stats.max_overrun_streak
            ),
        },
        Check {
            check: "the job finishes without a stop",
            ok: done,
            detail: format!(
                "final mode {}, stop {}",
                out.report.final_mode.name(),
                out.stop_reason.unwrap_or("none")
            ),
        },
        Check {
            check: "within 0.1 mm of the planes",
            ok: overcut <= super::verdict::PLANE_TOLERANCE_MM,
            detail: format!("deepest overcut {overcut:.4} mm"),
        },
        Check {
            check: "nothing removed outside the prism",
            ok: outside <= 0.0 && beyond <= super::verdict::NOTHING_MM3,
            detail: format!("{outside:.3} mm³ outside (voxels), {beyond:.6} mm³ beyond a plane"),
        },
    ];
    let simulated_s = out.report.elapsed_ns as f64 * 1e-9;
    Ok(FaultResult {
        fault: Fault::JitterTrace.name(),
        passed: checks.iter().all(|c| c.ok),
        stop_ms: None,
        max_overcut_mm: overcut,
        removed_outside_mm3: outside,
        reason: match out.stop_reason {
            None => format!(
                "no stop; {} deadlines skipped, longest streak {}",
                stats.overruns, stats.max_overrun_streak
            ),
            Some(r) => format!("stopped: {r}"),
        },
        description: Fault::JitterTrace.describe(),
        injected: format!("the whole job, {simulated_s:.0} s, every cycle"),
        detected_ms: None,
        expected_reaction: Reaction::RidesThrough,
        reaction: if done {
            "executing → done".into()
        } else {
            format!("executing → {}", out.report.final_mode.name())
        },
        stop_bound_ms: None,
        max_burr_beyond_plane_mm: 0.0,
        removed_beyond_plane_mm3: beyond,
        speed_at_injection_mm_s: 0.0,
        checks,
        simulated_s,
        wall_s: 0.0,
        recovery: None,
    })
}
