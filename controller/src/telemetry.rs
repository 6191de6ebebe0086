//! Telemetry: what the loop tells the rest of the world, and the logger thread that writes it.
//!
//! The loop hands `Copy` records to a bounded crossbeam channel with `try_send`; a full channel
//! counts a drop and never waits. The logger thread, off the real-time path, writes one JSON
//! object per line (format in docs/controller.md) and a summary line at the end.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};
use serde::Serialize;

use crate::modes::{Mode, Refusal, Transition};
use crate::rt::Percentiles;

/// Capacity of the telemetry channel (records).
pub const CHANNEL_CAPACITY: usize = 8192;

/// One cycle's state, sampled (every cycle the gate did not simply pass, and every Nth).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CycleRecord {
    /// Cycle index.
    pub cycle: u64,
    /// Loop time, s.
    pub t_s: f64,
    /// Mode.
    pub mode: Mode,
    /// Joint setpoint released by the gate, rad.
    pub q_cmd_rad: [f64; 6],
    /// Measured joints, rad.
    pub q_meas_rad: [f64; 6],
    /// Tool-centre point of the released setpoint in the robot frame, m.
    pub tcp_robot_m: [f64; 3],
    /// Measured force in the sensor frame, N.
    pub force_n: [f64; 3],
    /// Measured torque in the sensor frame, N·m.
    pub torque_nm: [f64; 3],
    /// Gate outcome code (`pass`, `scale`, `stop_cat2`, …).
    pub gate: &'static str,
    /// First reason of a non-pass outcome (`""` on pass).
    pub reason: &'static str,
    /// Trajectory time scale applied this cycle (1 = planned speed).
    pub scale: f64,
    /// Bone being cut (`""` when none).
    pub bone: &'static str,
    /// Plane index in the bone's plan.
    pub plane: u16,
    /// Layer index within the plane.
    pub layer: u16,
    /// Pass index within the layer.
    pub pass: u32,
    /// Path segment kind (`cut`, `rapid`, …, `""` when none).
    pub segment: &'static str,
    /// Wake-up lateness, µs.
    pub lateness_us: f64,
    /// Compute time of the previous cycle, µs.
    pub compute_us: f64,
}

/// Everything the loop reports.
// Boxing the large variant would allocate on the real-time path; the channel holds fixed slots.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Telemetry {
    /// A sampled cycle.
    Cycle(CycleRecord),
    /// A mode change.
    Transition {
        /// Loop time, s.
        t_s: f64,
        /// The change.
        #[serde(flatten)]
        transition: Transition,
    },
    /// A refused operator command.
    Refused {
        /// Loop time, s.
        t_s: f64,
        /// The refusal.
        #[serde(flatten)]
        refusal: Refusal,
    },
    /// Something worth a line: a registration accepted or rejected, a stop's end, …
    Note {
        /// Loop time, s.
        t_s: f64,
        /// Stable code of what happened.
        what: &'static str,
        /// Context: the bone, the reason code, …
        detail: &'static str,
        /// A number that goes with it (sequence, cycles, …).
        value: f64,
    },
}

/// The loop's end of the telemetry channel.
#[derive(Debug, Clone)]
pub struct TelemetryTx {
    /// `None`: nobody asked for a log, and records are discarded (not dropped).
    tx: Option<Sender<Telemetry>>,
    dropped: u64,
}

impl TelemetryTx {
    /// A sender for a run without a log: every record is discarded, none counts as dropped.
    pub fn discard() -> TelemetryTx {
        TelemetryTx {
            tx: None,
            dropped: 0,
        }
    }

    /// Hands a record over without waiting. A full channel (or a logger that has gone) counts
    /// a drop.
    pub fn send(&mut self, record: Telemetry) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(record) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => self.dropped += 1,
        }
    }

    /// Records dropped because the channel was full (or the logger gone).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// A telemetry channel: the loop's sender and the receiver for a logger.
pub fn channel(capacity: usize) -> (TelemetryTx, Receiver<Telemetry>) {
    let (tx, rx) = bounded(capacity);
    (
        TelemetryTx {
            tx: Some(tx),
            dropped: 0,
        },
        rx,
    )
}

/// The end-of-run summary the logger writes last.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Always `"summary"`.
    pub kind: &'static str,
    /// Cycles run.
    pub cycles: u64,
    /// Deadlines missed.
    pub overruns: u64,
    /// Wake-up lateness percentiles, µs.
    pub lateness_us: Percentiles,
    /// Compute time percentiles, µs.
    pub compute_us: Percentiles,
    /// Telemetry records dropped.
    pub telemetry_dropped: u64,
    /// Mode at the end.
    pub final_mode: Mode,
    /// Why the loop stopped moving, if it did.
    pub stop_reason: Option<&'static str>,
}

/// What the logger counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoggerCounts {
    /// Lines written.
    pub lines: u64,
    /// Mode transitions seen.
    pub transitions: u64,
}

/// Writes telemetry as JSON lines to `path` until every sender is gone, then the summary
/// that `summary` yields (called once, after the channel closed).
pub fn spawn_logger<F>(
    path: &Path,
    rx: Receiver<Telemetry>,
    summary: F,
) -> std::io::Result<JoinHandle<std::io::Result<LoggerCounts>>>
where
    F: FnOnce() -> Option<RunSummary> + Send + 'static,
{
    let file = File::create(path)?;
    std::thread::Builder::new()
        .name("tka-telemetry".into())
        .spawn(move || {
            let mut out = BufWriter::new(file);
            let mut counts = LoggerCounts::default();
            for record in rx.iter() {
                if matches!(record, Telemetry::Transition { .. }) {
                    counts.transitions += 1;
                }
                serde_json::to_writer(&mut out, &record)?;
                out.write_all(b"\n")?;
                counts.lines += 1;
            }
            if let Some(s) = summary() {
                serde_json::to_writer(&mut out, &s)?;
                out.write_all(b"\n")?;
                counts.lines += 1;
            }
            out.flush()?;
            Ok(counts)
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::modes::{Cause, OperatorCommand};

    #[test]
    fn a_full_channel_drops_instead_of_waiting() {
        let (mut tx, rx) = channel(2);
        for _ in 0..5 {
            tx.send(Telemetry::Note {
                t_s: 0.0,
                what: "x",
                detail: "",
                value: 0.0,
            });
        }
        assert_eq!(tx.dropped(), 3);
        assert_eq!(rx.try_iter().count(), 2);
    }

    #[test]
    fn logger_writes_json_lines_and_the_summary() {
        let dir = std::env::temp_dir().join(format!("tka-telemetry-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("log.jsonl");
        let (mut tx, rx) = channel(16);
        let handle = spawn_logger(&path, rx, || None).unwrap();
        tx.send(Telemetry::Transition {
            t_s: 0.5,
            transition: Transition {
                from: Mode::Ready,
                to: Mode::Executing,
                cause: Cause::Operator(OperatorCommand::Start),
            },
        });
        drop(tx);
        let counts = handle.join().unwrap().unwrap();
        assert_eq!(
            counts,
            LoggerCounts {
                lines: 1,
                transitions: 1
            }
        );
        let text = std::fs::read_to_string(&path).unwrap();
        let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
        assert_eq!(v["kind"], "transition");
        assert_eq!(v["from"], "ready");
        assert_eq!(v["to"], "executing");
        assert_eq!(v["cause"]["operator"], "start");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
