//! The fixed-rate loop around [`Controller::step`]: absolute deadlines from a [`Schedule`],
//! the injected [`Clock`], timing statistics, and the conditions that end a run.
//!
//! Wake-up lateness is measured on the loop's clock (zero on a simulated clock); compute time
//! always on the wall clock, so a simulated run still reports what a cycle costs. A cycle that
//! ends past the next deadline counts the skipped deadlines as overruns; the loop continues at
//! the first deadline ahead, and a streak of overrunning cycles reaches the gate, which stops
//! the arm (its limit is `GateConfig::freshness.max_overrun_streak`, 10 by default: libfranka
//! stops after 20 in a row; we stop at half that — 10 ms of degraded timing at 1 kHz).
//!
//! The operator's `quit` and SIGINT/SIGTERM end a run only once the controller's shutdown has
//! stopped the arm and the drives report themselves off ([`StepReport::quit`]). With
//! [`LoopLimits::shutdown_at_end`] (every session: `tka-controller run`, `tka-sim surgery`) the
//! limits end a run the same way: the loop requests a shutdown
//! ([`Controller::request_shutdown`]) and keeps cycling until it completes, so a run never ends
//! with the arm moving or the drives powered. Without it a limit ends the run at once, and a
//! harness may go on with the same controller in a later call (tests that script a run in
//! parts); a hook returning false always ends at once (the simulator's scripts).

use crate::hw::{BoneMonitor, Clock, ForceSensor, NoBoneMonitor, RobotBackend};
use crate::modes::{Mode, ShutdownCause};
use crate::registration_intake::RegistrationSource;
use crate::rt::clock::monotonic_ns;
use crate::rt::{CycleStats, Schedule};

use super::cycle::{Controller, Io, StepReport};

/// What ends a run (any that is set).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopLimits {
    /// Loop-clock time after which the run ends, ns.
    pub duration_ns: Option<u64>,
    /// Number of cycles after which the run ends.
    pub max_cycles: Option<u64>,
    /// End when the job is done (`Mode::Done`).
    pub until_done: bool,
    /// End this long after the arm came to rest in a protective stop or a fault, ns.
    pub after_stop_ns: Option<u64>,
    /// End through a shutdown (a category 1 stop, the drives off and confirmed) when a limit
    /// is reached, instead of at once.
    pub shutdown_at_end: bool,
}

/// Called around each cycle: the simulator's fault injection and scripting, or nothing. The
/// hooks see the controller and the same backends and registration source the loop uses.
pub trait LoopHooks<R, F, S, M = NoBoneMonitor> {
    /// Before the cycle at `now_ns` (after the wait). Return false to end the run.
    fn before_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut Io<'_, R, F, S, M>,
        now_ns: u64,
    ) -> bool {
        let _ = (ctl, io, now_ns);
        true
    }
    /// After the cycle. Return false to end the run.
    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut Io<'_, R, F, S, M>,
        report: &StepReport,
        now_ns: u64,
    ) -> bool {
        let _ = (ctl, io, report, now_ns);
        true
    }
    /// Extra time the cycle took, ns (an injected delay; a simulated clock advances by it).
    fn injected_delay_ns(&mut self) -> u64 {
        0
    }
}

/// No hooks.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoHooks;

impl<R, F, S, M> LoopHooks<R, F, S, M> for NoHooks {}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndReason {
    /// The duration or cycle limit was reached.
    Limit,
    /// The job is done.
    Done,
    /// The arm is at rest in a protective stop or a fault.
    Stopped,
    /// The operator quit, or a hook ended the run.
    Quit,
}

/// How a run went.
#[derive(Debug, Clone)]
pub struct LoopReport {
    /// Timing statistics.
    pub stats: CycleStats,
    /// Why it ended.
    pub end: EndReason,
    /// Loop-clock time from the first to the last cycle, ns.
    pub elapsed_ns: u64,
    /// Mode when the run's end was decided (before the shutdown that ended it: `done` for a
    /// finished job, `executing` for a quit mid-job).
    pub final_mode: Mode,
}

/// Longest a shutdown may take before the loop ends anyway, ns: the gate's stop is bounded by
/// `stop.max_controlled_stop_s` and the confirmation by
/// [`CONFIRM_TIMEOUT_NS`](super::shutdown::CONFIRM_TIMEOUT_NS); this only bounds a fault in
/// that logic.
const SHUTDOWN_LIMIT_NS: u64 = 5_000_000_000;

/// A clock whose waits can be stretched by an injected delay (simulated overruns).
pub trait DelayableClock: Clock {
    /// Makes the present cycle take `ns` longer.
    fn delay(&mut self, ns: u64);
}

impl DelayableClock for crate::rt::StepClock {
    fn delay(&mut self, ns: u64) {
        self.advance(ns);
    }
}

impl DelayableClock for crate::rt::TraceClock {
    fn delay(&mut self, ns: u64) {
        self.advance(ns);
    }
}

impl DelayableClock for crate::rt::WallClock {
    fn delay(&mut self, ns: u64) {
        let until = monotonic_ns() + ns;
        self.wait_until(until);
    }
}

/// Runs `ctl` at its rate on `clock` until a limit is reached.
pub fn run_loop<C, R, F, S, M, H>(
    ctl: &mut Controller,
    clock: &mut C,
    io: &mut Io<'_, R, F, S, M>,
    limits: LoopLimits,
    hooks: &mut H,
) -> LoopReport
where
    C: DelayableClock,
    R: RobotBackend,
    F: ForceSensor,
    S: RegistrationSource,
    M: BoneMonitor,
    H: LoopHooks<R, F, S, M>,
{
    let period_ns = ctl.cfg.period_ns();
    let start_ns = clock.now_ns() + period_ns;
    let mut schedule = Schedule::new(start_ns, period_ns);
    let mut tick = schedule.first();
    let mut stats = CycleStats::default();
    let mut prev_index: Option<u64> = None;
    let mut at_rest_since: Option<u64> = None;
    // The end decided by a limit, with the mode then; the loop runs on through the shutdown it
    // requested.
    let mut ending: Option<(EndReason, Mode)> = None;
    let mut shutdown_since: Option<u64> = None;
    let mut last_now;
    let end = loop {
        clock.wait_until(tick.deadline_ns);
        let now = clock.now_ns();
        last_now = now;
        let wall0 = monotonic_ns();
        let lateness = now.saturating_sub(tick.deadline_ns);
        let skipped = prev_index.map_or(1, |p| tick.index - p);
        prev_index = Some(tick.index);
        let dt_s = (skipped * period_ns) as f64 * 1e-9;
        if !hooks.before_cycle(ctl, io, now) {
            break EndReason::Quit;
        }
        let report = ctl.step(now, dt_s, stats.overrun_streak, io);
        let go_on = hooks.after_cycle(ctl, io, &report, now);
        let delay = hooks.injected_delay_ns();
        if delay > 0 {
            clock.delay(delay);
        }
        let compute = monotonic_ns().saturating_sub(wall0);
        // On the wall clock the cycle's own time counts; a simulated clock moves only by
        // injected delays.
        tick = schedule.advance(clock.now_ns());
        stats.record(lateness, compute, tick.missed);
        ctl.note_timing(lateness, compute);
        if !go_on {
            break EndReason::Quit;
        }
        if report.quit {
            break ending.map_or(EndReason::Quit, |e| e.0);
        }
        if ctl.shutdown_report().is_some() {
            // A shutdown runs (asked for by a limit below, the operator or a signal).
            let since = *shutdown_since.get_or_insert(now);
            if now.saturating_sub(since) >= SHUTDOWN_LIMIT_NS {
                break ending.map_or(EndReason::Quit, |e| e.0);
            }
            continue;
        }
        let stopped = matches!(report.mode, Mode::ProtectiveStop | Mode::Fault)
            && report.decision.stop_phase == Some(safety::StopPhase::AtRest);
        at_rest_since = if stopped {
            at_rest_since.or(Some(now))
        } else {
            None
        };
        let end = if limits.until_done && report.mode == Mode::Done {
            Some(EndReason::Done)
        } else if let (Some(t0), Some(after)) = (at_rest_since, limits.after_stop_ns)
            && now.saturating_sub(t0) >= after
        {
            Some(EndReason::Stopped)
        } else if limits
            .duration_ns
            .is_some_and(|d| now.saturating_sub(start_ns) >= d)
            || limits.max_cycles.is_some_and(|m| stats.cycles >= m)
        {
            Some(EndReason::Limit)
        } else {
            None
        };
        if let Some(e) = end {
            if !limits.shutdown_at_end {
                break e;
            }
            ending = Some((e, report.mode));
            ctl.request_shutdown(now, ShutdownCause::EndOfRun);
        }
    };
    let final_mode = match (ending, ctl.shutdown_report()) {
        (Some((_, mode)), _) => mode,
        (None, Some(s)) => s.requested_in,
        (None, None) => ctl.mode(),
    };
    LoopReport {
        stats,
        end,
        elapsed_ns: last_now.saturating_sub(start_ns),
        final_mode,
    }
}
