//! Telemetry: what the loop tells the rest of the world, and the logger thread that writes it.
//!
//! The loop hands `Copy` records to a bounded crossbeam channel with `try_send`; a full channel
//! counts a drop and never waits. Events (transitions, refusals, notes) have slots of their own
//! that cycle records never take. The logger thread, off the real-time path, polls the channel,
//! writes one JSON object per line (format in docs/controller.md), flushes within 50 ms and
//! syncs on every transition and stop, and writes a summary line at the end.
//!
//! - `record`: what the loop says ([`Telemetry`], [`CycleRecord`], [`Note`]) and the
//!   [`RunSummary`];
//! - `channel`: the loop's end of the channel ([`TelemetryTx`], [`channel`]);
//! - `logger`: the logger thread ([`spawn_logger`]);
//! - `read`: the log read back ([`LogLine`]).

mod channel;
mod logger;
mod read;
mod record;

pub use channel::{
    CHANNEL_CAPACITY, Dropped, EVENT_RESERVE, TelemetryTx, channel, channel_with_reserve,
};
pub use logger::{FLUSH_INTERVAL, LoggerCounts, POLL_INTERVAL, create_log, spawn_logger};
pub use read::{CycleLine, LogLine};
pub use record::{CycleRecord, Note, RunSummary, Telemetry};

/// Records and a scratch folder for the tests of the pieces.
#[cfg(test)]
mod fixtures {
    use super::*;
    use crate::modes::{Cause, Mode, OperatorCommand, Transition};

    pub(super) fn cycle(k: u64, gate: &'static str) -> Telemetry {
        Telemetry::Cycle(CycleRecord {
            cycle: k,
            t_s: k as f64 * 1e-3,
            mode: Mode::Executing,
            q_cmd_rad: [0.0; 6],
            q_meas_rad: [0.0; 6],
            tcp_robot_m: [0.0; 3],
            force_n: [0.0; 3],
            torque_nm: [0.0; 3],
            gate,
            reason: "",
            scale: 1.0,
            bone: "tibia",
            plane: 0,
            layer: 0,
            pass: 0,
            segment: "cut",
            lateness_us: 0.0,
            compute_us: 0.0,
        })
    }

    pub(super) fn start() -> Telemetry {
        Telemetry::Transition {
            t_s: 0.5,
            transition: Transition {
                from: Mode::Ready,
                to: Mode::Executing,
                cause: Cause::Operator(OperatorCommand::Start),
            },
        }
    }

    pub(super) fn scratch(tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("tka-telemetry-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }
}
