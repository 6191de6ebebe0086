//! Ending a run without leaving the arm moving or powered: the operator's `quit`, SIGINT,
//! SIGTERM and the run's own end (its duration, the job done) all become one controlled stop.
//!
//! [`Controller::request_shutdown`](super::Controller::request_shutdown) puts the controller in
//! `ShuttingDown` and tells the gate (`GateInput::shutdown`): a category 1 stop — braking along
//! the path at the joint limits, then the drives off. The run ends only once the gate has
//! powered off at rest **and** the drives report themselves off (a fresh joint state without
//! the powered bit), or, when the hardware cannot say (the link is gone), after
//! [`CONFIRM_TIMEOUT_NS`]. [`ShutdownReport`] says what happened, for STATS.json and the log.
//!
//! Signals: [`SignalFlags`] registers SIGINT and SIGTERM with `signal-hook` (a handler that
//! only stores to an atomic flag) and the loop polls them through a [`SignalWatch`] once a
//! cycle (two atomic loads, allocation-free). A second signal while the stop runs changes nothing; SIGKILL leaves
//! the arm to the servo controller's own watchdog (20 ms, docs/serial.md).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

use super::Controller;
use crate::modes::{Mode, ShutdownCause};
use crate::telemetry::Note;

/// After the gate powered off, how long the run waits for the drives to report themselves off
/// before it ends anyway (the link may be the reason for the shutdown), ns.
pub const CONFIRM_TIMEOUT_NS: u64 = 200_000_000;

/// How a shutdown went (STATS.json `shutdown`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ShutdownReport {
    /// Why (`quit`, `sigint`, `sigterm`, `end_of_run`).
    pub cause: &'static str,
    /// The mode it was requested in.
    pub requested_in: Mode,
    /// Loop time of the request, s (from the first cycle).
    pub requested_t_s: f64,
    /// The fastest released joint speed when it was requested, rad/s (0: at rest).
    pub joint_speed_rad_s: f64,
    /// From the request to the gate's stop at rest, ms.
    pub at_rest_ms: Option<f64>,
    /// From the request to the first power-off command at rest, ms.
    pub drives_off_ms: Option<f64>,
    /// The drives reported themselves off before the run ended.
    pub confirmed_off: bool,
    /// The run ended (off and confirmed, or the confirmation timed out).
    pub complete: bool,
}

impl Controller {
    /// A shutdown's progress: at rest, drives off, and the drives' own word (a fresh joint
    /// state without the powered bit); ends the run once complete.
    pub(super) fn track_shutdown(&mut self, now_ns: u64, d: &safety::Decision) {
        let Some(s) = self.shutdown.as_mut() else {
            return;
        };
        let at_rest = d.stop_phase == Some(safety::StopPhase::AtRest);
        let off = d.drive == safety::DriveState::PowerOff;
        match s.track(now_ns, at_rest, off, self.sensors.drives_report_off()) {
            Progress::Running => {}
            Progress::Confirmed | Progress::Unconfirmed => {
                let r = s.report;
                let what = if r.confirmed_off {
                    Note::ShutdownComplete
                } else {
                    Note::ShutdownUnconfirmed
                };
                let ms = r.drives_off_ms.unwrap_or(f64::NAN);
                self.log.note(now_ns, what, r.cause, ms);
                self.quit = true;
            }
        }
    }
}

/// The controller's bookkeeping of a shutdown under way.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Shutdown {
    pub report: ShutdownReport,
    pub requested_ns: u64,
    pub off_ns: Option<u64>,
}

/// What [`Shutdown::track`] found this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Progress {
    /// Still stopping or waiting for the drives.
    Running,
    /// Done: the drives reported off.
    Confirmed,
    /// Done without the drives' word (timeout).
    Unconfirmed,
}

impl Shutdown {
    pub fn new(
        cause: ShutdownCause,
        mode: Mode,
        now_ns: u64,
        t_s: f64,
        joint_speed_rad_s: f64,
    ) -> Self {
        Self {
            report: ShutdownReport {
                cause: cause.code(),
                requested_in: mode,
                requested_t_s: t_s,
                joint_speed_rad_s,
                at_rest_ms: None,
                drives_off_ms: None,
                confirmed_off: false,
                complete: false,
            },
            requested_ns: now_ns,
            off_ns: None,
        }
    }

    /// One cycle: the gate's stop phase and drive, and whether a fresh joint state read after
    /// the power-off says the drives are off.
    pub fn track(
        &mut self,
        now_ns: u64,
        at_rest: bool,
        powered_off: bool,
        drives_report_off: bool,
    ) -> Progress {
        if self.report.complete {
            return Progress::Running;
        }
        let ms = now_ns.saturating_sub(self.requested_ns) as f64 * 1e-6;
        if at_rest && self.report.at_rest_ms.is_none() {
            self.report.at_rest_ms = Some(ms);
        }
        let Some(off) = self.off_ns else {
            if at_rest && powered_off {
                self.off_ns = Some(now_ns);
                self.report.drives_off_ms = Some(ms);
            }
            return Progress::Running;
        };
        // The state read at the start of this cycle came after the power-off command.
        if now_ns > off && drives_report_off {
            self.report.confirmed_off = true;
            self.report.complete = true;
            return Progress::Confirmed;
        }
        if now_ns.saturating_sub(off) >= CONFIRM_TIMEOUT_NS {
            self.report.complete = true;
            return Progress::Unconfirmed;
        }
        Progress::Running
    }
}

/// The flags SIGINT and SIGTERM set, as the loop polls them. Cloning shares the flags.
#[derive(Debug, Clone, Default)]
pub struct SignalWatch {
    sigint: Arc<AtomicBool>,
    sigterm: Arc<AtomicBool>,
}

impl SignalWatch {
    /// Flags that no signal sets yet ([`SignalFlags::register`] connects them; the simulator
    /// sets them itself with [`raise`](Self::raise), as a handler would).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the flag as the signal's handler would (`SIGTERM` when `terminate`, else `SIGINT`).
    pub fn raise(&self, terminate: bool) {
        let flag = if terminate {
            &self.sigterm
        } else {
            &self.sigint
        };
        flag.store(true, Ordering::SeqCst);
    }

    /// The cause, once a signal arrived (SIGTERM first when both did). Allocation-free.
    pub fn poll(&self) -> Option<ShutdownCause> {
        if self.sigterm.load(Ordering::Relaxed) {
            Some(ShutdownCause::Sigterm)
        } else if self.sigint.load(Ordering::Relaxed) {
            Some(ShutdownCause::Sigint)
        } else {
            None
        }
    }
}

/// SIGINT and SIGTERM registered to set a [`SignalWatch`] instead of ending the process.
/// Dropping it removes the actions (signal-hook then ignores the two signals: drop it only when
/// the process is about to exit).
#[derive(Debug)]
pub struct SignalFlags {
    watch: SignalWatch,
    ids: Vec<signal_hook::SigId>,
}

impl SignalFlags {
    /// Registers SIGINT and SIGTERM. Start-up only (registration allocates).
    pub fn register() -> std::io::Result<Self> {
        let watch = SignalWatch::new();
        let ids = vec![
            signal_hook::flag::register(signal_hook::consts::SIGINT, watch.sigint.clone())?,
            signal_hook::flag::register(signal_hook::consts::SIGTERM, watch.sigterm.clone())?,
        ];
        Ok(Self { watch, ids })
    }

    /// The flags, for the loop to poll.
    pub fn watch(&self) -> SignalWatch {
        self.watch.clone()
    }
}

impl Drop for SignalFlags {
    fn drop(&mut self) {
        for id in self.ids.drain(..) {
            signal_hook::low_level::unregister(id);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_once_off_and_confirmed_or_after_the_timeout() {
        let mut s = Shutdown::new(ShutdownCause::Quit, Mode::Executing, 0, 0.0, 0.3);
        assert_eq!(s.track(1_000_000, false, false, false), Progress::Running);
        assert_eq!(s.track(2_000_000, true, true, false), Progress::Running);
        assert_eq!(s.report.drives_off_ms, Some(2.0));
        // The drives' report from before the power-off does not count.
        assert_eq!(s.track(2_000_000, true, true, true), Progress::Running);
        assert_eq!(s.track(3_000_000, true, true, true), Progress::Confirmed);
        assert!(s.report.confirmed_off && s.report.complete);

        let mut s = Shutdown::new(ShutdownCause::Sigterm, Mode::Executing, 0, 0.0, 0.3);
        s.track(5_000_000, true, true, false);
        assert_eq!(s.track(100_000_000, true, true, false), Progress::Running);
        assert_eq!(
            s.track(5_000_000 + CONFIRM_TIMEOUT_NS, true, true, false),
            Progress::Unconfirmed
        );
        assert!(!s.report.confirmed_off && s.report.complete);
    }

    #[test]
    fn a_raised_signal_is_seen_once_polled() {
        let f = SignalWatch::new();
        assert_eq!(f.poll(), None);
        f.raise(false);
        assert_eq!(f.poll(), Some(ShutdownCause::Sigint));
        f.raise(true);
        assert_eq!(f.poll(), Some(ShutdownCause::Sigterm));
    }
}
