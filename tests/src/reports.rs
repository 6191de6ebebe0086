//! The processes' report files as the end-to-end tests read them: small typed structs of the
//! fields the tests check (serde ignores the rest), or the writer's own type where it can be
//! read back (`tka-sim devices`' devices.json and report.json). The telemetry log is read with
//! [`controller::telemetry::LogLine`].
//!
//! The writers of STATS.json (`controller::app::session::SessionReport`) and of `tka-sim cut`'s
//! report.json hold `&'static str` codes on the loop's side, so they cannot be deserialised
//! themselves: these mirror their fields, with the same names (public contracts).

use serde::Deserialize;
use sim::run::cut::PlaneLine;

/// `tka-controller run --stats STATS.json`: the fields the tests check.
#[derive(Debug, Clone, Deserialize)]
pub struct RunStats {
    /// Cycles run.
    pub cycles: u64,
    /// Deadlines missed.
    pub overruns: u64,
    /// Heap allocations on the loop thread after its first cycle began.
    pub allocations_after_start: u64,
    /// Telemetry records dropped.
    pub telemetry_dropped: u64,
    /// Why motion stopped (absent when it did not).
    #[serde(default)]
    pub stop_reason: Option<String>,
    /// Mode at the end.
    pub final_mode: String,
    /// Why the run ended.
    pub end: String,
    /// How often the job paused, by cause.
    pub pauses: Vec<(String, u32)>,
    /// How the shutdown went.
    pub shutdown: Option<ShutdownStats>,
}

/// STATS.json `shutdown`.
#[derive(Debug, Clone, Deserialize)]
pub struct ShutdownStats {
    /// `quit`, `sigint`, `sigterm`, `end_of_run`.
    pub cause: String,
    /// The mode it was requested in.
    pub requested_in: String,
    /// The fastest released joint speed at the request, rad/s.
    pub joint_speed_rad_s: f64,
    /// From the request to the first power-off command at rest, ms.
    pub drives_off_ms: Option<f64>,
    /// The drives reported themselves off before the run ended.
    pub confirmed_off: bool,
}

/// A `tka-register` RESULT.json: the field the tests check.
#[derive(Debug, Clone, Deserialize)]
pub struct RegistrationResult {
    /// Whether the result may be used to cut.
    pub valid: bool,
}

/// `tka-sim cut`'s report.json: the fields the tests check.
#[derive(Debug, Clone, Deserialize)]
pub struct CutReport {
    /// Per plane (public contract).
    pub planes: Vec<PlaneLine>,
    /// Simulated seconds.
    pub simulated_s: f64,
}
