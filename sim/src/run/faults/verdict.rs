//! The verdict of a scenario: what was expected (the reaction, its detection and stopping
//! bounds, the reason that must be in the log), the checks against what the probe measured, and
//! the result line of `tka-sim faults` (`FILE`: `"fault"`, `"passed"`, `"stop_ms"`,
//! `"max_overcut_mm"`, `"removed_outside_mm3"`, `"reason"` — a public contract — and more).

use controller::modes::Mode;
use controller::telemetry::{LogLine, Telemetry};
use serde::Serialize;
use serde_json::Value;

use super::probe::Measure;
use super::{Campaign, Fault};
use crate::evaluate::BoneReport;

/// The gate's cut tolerance the burr must respect, mm.
pub const PLANE_TOLERANCE_MM: f64 = 0.1;
/// Bone removed beyond a plane within its prism that still counts as nothing, mm³ (float noise
/// of the height maps).
pub const NOTHING_MM3: f64 = 1e-6;

/// Slack on "the arm does not speed up while it stops": servo dynamics, rad/s.
pub const SPEED_SLACK_RAD_S: f64 = 0.005;

/// How the controller should react to a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reaction {
    /// Protective stop, category 0: drives off in the same cycle, the brakes stop the arm.
    StopCat0,
    /// Protective stop, category 1: synchronised braking ramp, then drives off.
    StopCat1,
    /// Protective stop, category 2: synchronised braking ramp, then a monitored hold.
    StopCat2,
    /// Controlled pause: the job halts, the gate brakes the arm to rest along its path and
    /// holds; the operator must act.
    Pause,
    /// Hardware fault: `Fault` mode, the gate brakes to a monitored hold; reset once cured.
    FaultHold,
    /// The link is lost both ways: nothing the controller sends arrives; the servo
    /// controller's own watchdog drops the drives and the brakes stop the arm.
    ServoWatchdog,
    /// A limit approached: the gate slows the motion and holds it at the limit (or stops it,
    /// category 2).
    SlowedAtLimit,
    /// Refused before any motion, naming what is wrong.
    Refusal,
    /// Nothing to stop for: the job rides through (late wake-ups within the timing limits).
    RidesThrough,
}

impl Reaction {
    /// In words, for the table.
    pub fn describe(self) -> &'static str {
        match self {
            Reaction::StopCat0 => "stop cat 0 (drives off, brakes)",
            Reaction::StopCat1 => "stop cat 1 (ramp, then drives off)",
            Reaction::StopCat2 => "stop cat 2 (ramp, monitored hold)",
            Reaction::Pause => "pause (ramp to rest on the path, wait)",
            Reaction::FaultHold => "fault (ramp to a monitored hold)",
            Reaction::ServoWatchdog => "fault; servo watchdog drops drives, brakes",
            Reaction::SlowedAtLimit => "slowed at the limit, held or stopped (cat 2)",
            Reaction::Refusal => "refused before any motion",
            Reaction::RidesThrough => "rides through: no stop",
        }
    }
}

/// One check of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    /// What is checked.
    pub check: &'static str,
    /// Whether it held.
    pub ok: bool,
    /// The figures behind it.
    pub detail: String,
}

/// One line of the campaign's results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultResult {
    /// The fault's stable name.
    pub fault: &'static str,
    /// Every check held.
    pub passed: bool,
    /// Injection to the arm at rest (the servos' true joints below 1 mrad/s), ms; 0 when the
    /// arm never moved (a refusal); `null` when it never came to rest.
    pub stop_ms: Option<f64>,
    /// Deepest overcut of the true bone below a planned plane (evaluation of the cut), mm.
    pub max_overcut_mm: f64,
    /// Bone removed outside the allowed region (the union of the planes' prisms beyond their
    /// planes, widened by the 0.1 mm tolerance; voxel level), mm³.
    pub removed_outside_mm3: f64,
    /// The reason as the controller logged it.
    pub reason: String,
    /// What was injected.
    pub description: &'static str,
    /// When and where it was injected.
    pub injected: String,
    /// Injection to the controller's reaction, ms.
    pub detected_ms: Option<f64>,
    /// The expected reaction.
    pub expected_reaction: Reaction,
    /// The reaction seen.
    pub reaction: String,
    /// The bound `stop_ms` is held to, ms.
    pub stop_bound_ms: Option<f64>,
    /// Deepest the true burr went beyond a plane within its prism, mm (the planes of the true
    /// bone and those the controller registered, whichever is deeper).
    pub max_burr_beyond_plane_mm: f64,
    /// Bone removed more than 0.1 mm beyond a plane within its prism (height maps, exact), mm³.
    pub removed_beyond_plane_mm3: f64,
    /// Burr speed when the fault went in, mm/s.
    pub speed_at_injection_mm_s: f64,
    /// The checks.
    pub checks: Vec<Check>,
    /// Loop time of the run, s.
    pub simulated_s: f64,
    /// Wall time of the scenario, s.
    pub wall_s: f64,
    /// The recovery after a bone-motion stop (re-registration, accept, resume) and the
    /// finished planes; `None` for scenarios without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recovery: Option<AfterRecovery>,
}

/// What a bone-motion scenario's recovery did, and the finished cut.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AfterRecovery {
    /// The re-registration and the operator's steps.
    pub recovery: crate::run::recovery::RecoveryReport,
    /// The finished planes against the moved bone: `(plane, position error mm, orientation
    /// error degrees)` (`None`: not measured).
    pub planes: Vec<(String, Option<f64>, Option<f64>)>,
    /// Deepest cut below the moved planes at the end, mm.
    pub max_overcut_mm: f64,
    /// The job finished (mode done).
    pub done: bool,
}

impl FaultResult {
    /// A scenario that could not be set up.
    pub fn setup_failed(fault: Fault, why: &str) -> FaultResult {
        FaultResult {
            fault: fault.name(),
            passed: false,
            stop_ms: None,
            max_overcut_mm: 0.0,
            removed_outside_mm3: 0.0,
            reason: format!("set-up failed: {why}"),
            description: fault.describe(),
            injected: "-".into(),
            detected_ms: None,
            expected_reaction: Reaction::Refusal,
            reaction: "-".into(),
            stop_bound_ms: None,
            max_burr_beyond_plane_mm: 0.0,
            removed_beyond_plane_mm3: 0.0,
            speed_at_injection_mm_s: 0.0,
            checks: vec![Check {
                check: "set-up",
                ok: false,
                detail: why.to_string(),
            }],
            simulated_s: 0.0,
            wall_s: 0.0,
            recovery: None,
        }
    }

    /// The checks that failed, one per line (for test messages).
    pub fn failures(&self) -> String {
        self.checks
            .iter()
            .filter(|c| !c.ok)
            .map(|c| format!("{}: {}", c.check, c.detail))
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// The check of a name.
    pub fn check(&self, name: &str) -> Option<&Check> {
        self.checks.iter().find(|c| c.check == name)
    }
}

/// The controller's log read back typed ([`LogLine`]: the session's telemetry file, or the
/// in-process records serialised as the logger writes them). Only transitions, notes,
/// refusals and the cycles the gate did not simply pass are kept.
#[derive(Debug, Clone, Default)]
pub struct Log {
    /// The records.
    pub records: Vec<LogLine>,
    /// `Controller::stop_reason()` at the end.
    pub stop_reason: Option<String>,
}

/// Whether a record is kept: everything but the cycles the gate simply passed.
fn kept(line: &LogLine) -> bool {
    match line {
        LogLine::Cycle(c) => !c.reason.is_empty(),
        LogLine::Transition { .. }
        | LogLine::Refused { .. }
        | LogLine::Note { .. }
        | LogLine::Summary { .. }
        | LogLine::Other => true,
    }
}

impl Log {
    /// From in-process telemetry.
    pub fn from_telemetry(records: &[Telemetry], stop_reason: Option<&str>) -> Log {
        let records = records
            .iter()
            .filter(|t| match t {
                Telemetry::Cycle(c) => !c.reason.is_empty(),
                Telemetry::Transition { .. }
                | Telemetry::Refused { .. }
                | Telemetry::Note { .. } => true,
            })
            .filter_map(|t| serde_json::to_value(t).ok())
            .filter_map(|v| serde_json::from_value::<LogLine>(v).ok())
            .collect();
        Log {
            records,
            stop_reason: stop_reason.map(str::to_string),
        }
    }

    /// From a telemetry file (JSON lines).
    pub fn from_jsonl(text: &str, stop_reason: Option<&str>) -> Log {
        let records = text
            .lines()
            .filter_map(LogLine::parse)
            .filter(kept)
            .collect();
        Log {
            records,
            stop_reason: stop_reason.map(str::to_string),
        }
    }

    /// The first transition into `to` whose cause equals `cause` (as JSON).
    pub fn transition(&self, to: Mode, cause: &Value) -> Option<&LogLine> {
        self.records.iter().find(|v| {
            matches!(v, LogLine::Transition { to: t, cause: c, .. } if t == to.name() && c == cause)
        })
    }

    /// The first note `what` with `detail`.
    pub fn note(&self, what: &str, detail: &str) -> Option<&LogLine> {
        self.records.iter().find(
            |v| matches!(v, LogLine::Note { what: w, detail: d, .. } if w == what && d == detail),
        )
    }

    /// The reason logged for the first refusal of `command` (snake case).
    pub fn refusal<'a>(&'a self, command: &'a str) -> Option<&'a str> {
        self.refusals(command).next()
    }

    /// The reasons logged for the refusals of `command` (snake case), in order.
    pub fn refusals<'a>(&'a self, command: &'a str) -> impl Iterator<Item = &'a str> + 'a {
        self.records.iter().filter_map(move |v| match v {
            LogLine::Refused {
                command: c, why, ..
            } if c == command => Some(why.as_str()),
            _ => None,
        })
    }

    /// The values of the notes `what` with `detail`, in order.
    pub fn note_values(&self, what: &str, detail: &str) -> Vec<f64> {
        self.records
            .iter()
            .filter_map(|v| match v {
                LogLine::Note {
                    what: w,
                    detail: d,
                    value,
                    ..
                } if w == what && d == detail => Some(*value),
                _ => None,
            })
            .collect()
    }

    /// Cycle records whose gate reason is `code`.
    pub fn cycles_with_reason(&self, code: &str) -> usize {
        self.records
            .iter()
            .filter(|v| matches!(v, LogLine::Cycle(c) if c.reason == code))
            .count()
    }

    /// How many times the jog logged that the wall `code` (`workspace_box`, `plane`, …)
    /// started shaping its approach (`jog_wall_limited` notes).
    pub fn jog_wall_episodes(&self, code: &str) -> usize {
        self.records
            .iter()
            .filter(|v| {
                matches!(v, LogLine::Note { what, detail, .. }
                    if what == "jog_wall_limited" && detail == code)
            })
            .count()
    }
}

/// What the log must show.
#[derive(Debug, Clone)]
pub enum LogExpect {
    /// A gate stop with this reason code: the transition to `ProtectiveStop` and
    /// `stop_reason()`.
    GateStop(&'static str),
    /// [`LogExpect::GateStop`] with any one of these reasons first: when several sensors see
    /// one event (a slip into the burr: the force at once, the bone monitor a sample later),
    /// the fastest one stops the arm.
    GateStopAnyOf(&'static [&'static str]),
    /// A hardware fault (`"robot"`, `"force_sensor"`): the transition to `Fault`, and
    /// `stop_reason()` (`robot_link_fault`, `force_sensor_fault`).
    Fault(&'static str, &'static str),
    /// A registration hazard on the tibia (`"new_registration"`, …) and the intake's note
    /// (`what`, `detail`).
    Registration(&'static str, &'static str, &'static str),
    /// As [`LogExpect::Registration`], with a pause for any one of these hazards: when two
    /// processes swap, which the controller sees first (the old one gone, or the new one's
    /// registration) is a race of the wall clock, and either must pause the job.
    RegistrationAnyOf(&'static [&'static str], &'static str, &'static str),
    /// Cycle records with any of these gate reasons, or the jog's `jog_wall_limited` note
    /// for any of them (the jog slowed itself before the gate had to).
    Limit(&'static [&'static str]),
    /// The run's shutdown with this cause (`sigterm`, `quit`, …): the transition to
    /// `shutting_down` and the `shutdown_complete` note (the drives reported off).
    Shutdown(&'static str),
    /// A refusal of `command` (snake case) whose reason contains the text.
    Refused(&'static str, &'static str),
}

impl LogExpect {
    /// Checks the log; returns whether it holds and the reason as logged.
    pub fn check(&self, log: &Log) -> (bool, String) {
        match self {
            LogExpect::GateStop(code) => {
                let t = log.transition(
                    Mode::ProtectiveStop,
                    &serde_json::json!({ "gate_stop": code }),
                );
                let ok = t.is_some() && log.stop_reason.as_deref() == Some(code);
                (
                    ok,
                    format!(
                        "stop_reason {}; transition to protective_stop (gate_stop {code}) {}",
                        log.stop_reason.as_deref().unwrap_or("none"),
                        found(t.is_some())
                    ),
                )
            }
            LogExpect::GateStopAnyOf(codes) => {
                let first = codes.iter().find(|code| {
                    log.transition(
                        Mode::ProtectiveStop,
                        &serde_json::json!({ "gate_stop": code }),
                    )
                    .is_some()
                        && log.stop_reason.as_deref() == Some(**code)
                });
                (
                    first.is_some(),
                    format!(
                        "stop_reason {}; transition to protective_stop (gate_stop any of {}) {}",
                        log.stop_reason.as_deref().unwrap_or("none"),
                        codes.join(", "),
                        found(first.is_some())
                    ),
                )
            }
            LogExpect::Fault(kind, code) => {
                let t = log.transition(Mode::Fault, &serde_json::json!({ "fault": kind }));
                let ok = t.is_some() && log.stop_reason.as_deref() == Some(code);
                (
                    ok,
                    format!(
                        "stop_reason {}; transition to fault ({kind}) {}",
                        log.stop_reason.as_deref().unwrap_or("none"),
                        found(t.is_some())
                    ),
                )
            }
            LogExpect::Registration(hazard, what, detail) => {
                let t = log.transition(
                    Mode::Paused,
                    &serde_json::json!({ "registration": ["tibia", hazard] }),
                );
                let n = log.note(what, detail);
                (
                    t.is_some() && n.is_some(),
                    format!(
                        "{hazard} (tibia): transition to paused {}; note {what} {detail} {}",
                        found(t.is_some()),
                        found(n.is_some())
                    ),
                )
            }
            LogExpect::RegistrationAnyOf(hazards, what, detail) => {
                let paused = hazards.iter().find(|h| {
                    log.transition(
                        Mode::Paused,
                        &serde_json::json!({ "registration": ["tibia", h] }),
                    )
                    .is_some()
                });
                let n = log.note(what, detail);
                (
                    paused.is_some() && n.is_some(),
                    format!(
                        "{} (tibia): transition to paused {}; note {what} {detail} {}",
                        paused.copied().unwrap_or(&hazards.join(" or ")),
                        found(paused.is_some()),
                        found(n.is_some())
                    ),
                )
            }
            LogExpect::Shutdown(cause) => {
                let t = log.transition(
                    Mode::ShuttingDown,
                    &serde_json::json!({ "shutdown": cause }),
                );
                let n = log.note("shutdown_complete", cause);
                (
                    t.is_some() && n.is_some(),
                    format!(
                        "shutdown ({cause}): transition to shutting_down {}; drives reported off (shutdown_complete) {}",
                        found(t.is_some()),
                        found(n.is_some())
                    ),
                )
            }
            LogExpect::Refused(command, why) => {
                let r = log.refusals(command).find(|w| w.contains(why));
                (
                    r.is_some(),
                    format!("{command} refused: {}", r.unwrap_or("MISSING")),
                )
            }
            LogExpect::Limit(codes) => {
                let counts: Vec<String> = codes
                    .iter()
                    .map(|c| format!("{c} ×{}", log.cycles_with_reason(c)))
                    .collect();
                // Slowed: the scaling reasons are in the cycle log; stopped: the stop's reason
                // is the controller's stop reason, with its transition.
                let stopped = log.stop_reason.as_deref().is_some_and(|r| {
                    log.transition(Mode::ProtectiveStop, &serde_json::json!({ "gate_stop": r }))
                        .is_some()
                });
                let walls: Vec<String> = codes
                    .iter()
                    .map(|c| format!("{c} ×{}", log.jog_wall_episodes(c)))
                    .collect();
                let ok = stopped
                    || codes
                        .iter()
                        .any(|c| log.cycles_with_reason(c) > 0 || log.jog_wall_episodes(c) > 0);
                (
                    ok,
                    format!(
                        "gate reasons in the cycle log: {}; jog wall notes: {}; stop: {}",
                        counts.join(", "),
                        walls.join(", "),
                        match (&log.stop_reason, stopped) {
                            (Some(r), true) => format!("{r} (transition logged)"),
                            (Some(r), false) => format!("{r} (transition MISSING)"),
                            (None, _) => "none".into(),
                        }
                    ),
                )
            }
        }
    }
}

fn found(yes: bool) -> &'static str {
    if yes { "logged" } else { "MISSING" }
}

/// What a probed scenario expects.
#[derive(Debug, Clone)]
pub struct Expect {
    /// The fault.
    pub fault: Fault,
    /// The reaction.
    pub reaction: Reaction,
    /// Longest injection → reaction, s.
    pub detect_bound_s: f64,
    /// Longest injection → arm at rest, s.
    pub stop_bound_s: f64,
    /// The mode the controller must react with (`None`: any).
    pub mode: Option<Mode>,
    /// The log.
    pub log: LogExpect,
    /// The stop is timed from the reaction, not the injection (a limit approached: the fault is
    /// the push, the stop begins where the limit acts).
    pub clock_from_detection: bool,
    /// How deep the true burr may go beyond a plane, mm: [`PLANE_TOLERANCE_MM`], or for a
    /// fault only the encoders can see, the measured tolerance plus what they cannot resolve
    /// (said in the scenario).
    pub plane_tolerance_mm: f64,
}

/// Builds a scenario's result from the probe's measurements, the cut's evaluation and the log.
/// `extra` are the scenario's own checks.
pub fn assess(
    c: &Campaign,
    e: &Expect,
    m: &Measure,
    bones: &[BoneReport],
    log: &Log,
    extra: Vec<Check>,
) -> FaultResult {
    let mut checks = Vec::new();
    let injected = describe_injection(c, m);
    checks.push(Check {
        check: "injected",
        ok: m.injected_ns.is_some(),
        detail: injected.clone(),
    });
    let det = m.detected_ms();
    checks.push(Check {
        check: "detected in time",
        ok: det.is_some_and(|d| d <= e.detect_bound_s * 1e3 + 1e-6),
        detail: format!(
            "{} ms after the injection (bound {:.1} ms)",
            det.map_or("never".into(), |d| format!("{d:.1}")),
            e.detect_bound_s * 1e3
        ),
    });
    if let Some(mode) = e.mode {
        checks.push(Check {
            check: "reaction",
            ok: m.detected_mode == Some(mode),
            detail: format!(
                "mode {} (expected {}), gate {}",
                m.detected_mode.map_or("-", Mode::name),
                mode.name(),
                m.detected_outcome.unwrap_or("-")
            ),
        });
    }
    let stop = if e.clock_from_detection {
        m.stop_after_detection_ms()
    } else {
        m.stop_ms()
    };
    checks.push(Check {
        check: "at rest in time",
        ok: stop.is_some_and(|s| s <= e.stop_bound_s * 1e3 + 1e-6),
        detail: format!(
            "{} ms after the {} (bound {:.1} ms, {})",
            stop.map_or("never".into(), |s| format!("{s:.1}")),
            if e.clock_from_detection {
                "reaction"
            } else {
                "injection"
            },
            e.stop_bound_s * 1e3,
            e.reaction.describe()
        ),
    });
    let (v0, v1) = (
        m.detected_joint_speed_rad_s,
        m.max_joint_speed_after_detection_rad_s,
    );
    checks.push(Check {
        check: "slows down while stopping",
        ok: v1 <= 1.1 * v0 + SPEED_SLACK_RAD_S + 2.0 * m.speed_resolution_rad_s,
        detail: format!(
            "fastest joint {:.4} rad/s at the reaction, {:.4} rad/s after it (resolution {:.4})",
            v0, v1, m.speed_resolution_rad_s
        ),
    });
    if e.reaction != Reaction::SlowedAtLimit {
        checks.push(Check {
            check: "stays stopped",
            ok: !m.restarted && !matches!(m.end_mode, Mode::Executing | Mode::Jog),
            detail: format!(
                "final mode {}{}",
                m.end_mode.name(),
                if m.restarted {
                    ", motion restarted by itself"
                } else {
                    ""
                }
            ),
        });
    }
    let (overcut, beyond_plane) = cut_figures(bones);
    let burr = m.max_beyond_true_m.max(m.max_beyond_registered_m) * 1e3;
    let tol = e.plane_tolerance_mm;
    checks.push(Check {
        check: "within 0.1 mm of the planes",
        ok: overcut <= tol && burr <= tol,
        detail: format!(
            "deepest overcut {overcut:.4} mm; burr beyond a plane {burr:.4} mm (true bone {:.4}, registered {:.4}; bound {tol:.3} mm)",
            m.max_beyond_true_m * 1e3,
            m.max_beyond_registered_m * 1e3
        ),
    });
    let outside = bones.iter().fold(0.0, |a, b| a + b.removed_outside_mm3);
    checks.push(Check {
        check: "nothing removed outside the prism",
        ok: outside <= 0.0 && beyond_plane <= NOTHING_MM3,
        detail: format!(
            "{outside:.3} mm³ outside the allowed region (voxels), {beyond_plane:.6} mm³ beyond a plane (height maps)"
        ),
    });
    let (logged, reason) = e.log.check(log);
    checks.push(Check {
        check: "reason logged",
        ok: logged,
        detail: reason.clone(),
    });
    checks.extend(extra);
    let reaction = reaction_seen(m, log);
    FaultResult {
        fault: e.fault.name(),
        passed: checks.iter().all(|c| c.ok),
        stop_ms: stop,
        max_overcut_mm: overcut,
        removed_outside_mm3: outside,
        reason: short_reason(&e.log, log, &reason),
        description: e.fault.describe(),
        injected,
        detected_ms: det,
        expected_reaction: e.reaction,
        reaction,
        stop_bound_ms: Some(e.stop_bound_s * 1e3),
        max_burr_beyond_plane_mm: burr,
        removed_beyond_plane_mm3: beyond_plane,
        speed_at_injection_mm_s: m.injected_speed_m_s * 1e3,
        checks,
        simulated_s: m
            .start_ns
            .map_or(0.0, |s| m.now_ns.saturating_sub(s) as f64 * 1e-9),
        wall_s: 0.0,
        recovery: None,
    }
}

/// What happened, in a few words: "executing → protective_stop (stop_cat2)", and where the
/// run ended when that differs.
pub fn reaction_seen(m: &Measure, log: &Log) -> String {
    let mut s = format!(
        "{} → {}{}",
        m.injected_mode.map_or("-", Mode::name),
        m.detected_mode.map_or("-", Mode::name),
        m.detected_outcome
            .map_or(String::new(), |o| format!(" ({o})"))
    );
    if Some(m.end_mode) != m.detected_mode {
        s.push_str(&format!(" → {}", m.end_mode.name()));
        if let (Mode::ProtectiveStop, Some(r)) = (m.end_mode, &log.stop_reason) {
            s.push_str(&format!(" ({r})"));
        }
    }
    s
}

/// Deepest overcut over the planes, mm, and the bone removed beyond a plane within its prism
/// (height maps), mm³.
pub fn cut_figures(bones: &[BoneReport]) -> (f64, f64) {
    let planes = bones.iter().flat_map(|b| &b.planes);
    let overcut = planes.clone().map(|p| p.max_overcut_mm).fold(0.0, f64::max);
    let beyond = planes.fold(0.0, |a, p| a + p.removed_outside_mm3);
    (overcut, beyond)
}

fn short_reason(e: &LogExpect, log: &Log, long: &str) -> String {
    match e {
        LogExpect::GateStop(_) | LogExpect::GateStopAnyOf(_) | LogExpect::Fault(..) => log
            .stop_reason
            .clone()
            .unwrap_or_else(|| format!("none logged ({long})")),
        LogExpect::Registration(hazard, what, detail) => {
            format!("{hazard} (tibia); {what}: {detail}")
        }
        LogExpect::RegistrationAnyOf(hazards, what, detail) => {
            format!("{} (tibia); {what}: {detail}", hazards.join(" or "))
        }
        LogExpect::Shutdown(_) | LogExpect::Refused(..) => long.to_string(),
        LogExpect::Limit(codes) => {
            let seen: Vec<&str> = codes
                .iter()
                .copied()
                .filter(|c| log.cycles_with_reason(c) > 0)
                .collect();
            let mut parts = Vec::new();
            if !seen.is_empty() {
                parts.push(format!("slowed: {}", seen.join(", ")));
            }
            let walls: Vec<&str> = codes
                .iter()
                .copied()
                .filter(|c| log.jog_wall_episodes(c) > 0)
                .collect();
            if !walls.is_empty() {
                parts.push(format!("jog slowed at: {}", walls.join(", ")));
            }
            if let Some(r) = &log.stop_reason {
                parts.push(format!("stopped: {r}"));
            }
            parts.join("; ")
        }
    }
}

/// "tibial layer 7 pass 4, 447.4 s, 13 mm/s" (mid-cut) or "jog, 0.07 s, 99 mm/s".
pub fn describe_injection(c: &Campaign, m: &Measure) -> String {
    let Some(t) = m.injected_s() else {
        return "never (the moment did not come)".into();
    };
    let at = match m.injected_at {
        Some((_, plane, layer, pass)) if m.injected_mode == Some(Mode::Executing) => {
            let name = c
                .theatre
                .bones
                .first()
                .and_then(|b| b.plan.plan.planes.get(plane))
                .map_or("?", |p| p.name.as_str());
            format!("{name} layer {layer} pass {pass}")
        }
        _ => m.injected_mode.map_or("-", Mode::name).to_string(),
    };
    format!("{at}, {t:.2} s, {:.0} mm/s", m.injected_speed_m_s * 1e3)
}
