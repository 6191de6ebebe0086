//! Reading a telemetry log back: each JSON line as a typed [`LogLine`] with owned strings
//! (tests, `tka-controller report`, the simulator's fault verdicts).

use std::path::Path;

#[cfg(doc)]
use super::{CycleRecord, RunSummary, Telemetry};

/// One line of the telemetry log read back (tests, `tka-controller report`, the simulator's
/// fault verdicts): the typed reading of [`Telemetry`] and [`RunSummary`], with owned strings.
/// Fields a reader does not need are ignored; a `kind` this reader does not know is
/// [`LogLine::Other`].
///
/// `cause` and `command` stay JSON values: their shape is the mode machine's
/// ([`crate::modes::Cause`], [`crate::modes::OperatorCommand`]: a string, or an object such as
/// `{"operator": "start"}` or `{"registration": ["tibia", "publisher_lost"]}`), which readers
/// compare whole.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LogLine {
    /// A sampled cycle.
    Cycle(CycleLine),
    /// A mode change.
    Transition {
        /// Loop time, s.
        t_s: f64,
        /// Mode before.
        from: String,
        /// Mode after.
        to: String,
        /// Why (see the type's documentation).
        cause: serde_json::Value,
    },
    /// A refused operator command.
    Refused {
        /// Loop time, s.
        t_s: f64,
        /// The command (see the type's documentation).
        command: serde_json::Value,
        /// The mode it arrived in.
        mode: String,
        /// Why it was refused.
        why: String,
    },
    /// A note.
    Note {
        /// Loop time, s.
        t_s: f64,
        /// Stable code of what happened.
        what: String,
        /// Context.
        detail: String,
        /// The number that goes with it (`null`, a non-finite number, reads as NaN).
        #[serde(deserialize_with = "nan_if_null")]
        value: f64,
    },
    /// The end-of-run summary.
    Summary {
        /// Cycles run.
        cycles: u64,
        /// Deadlines missed.
        overruns: u64,
        /// Mode at the end.
        final_mode: String,
        /// Why the loop stopped moving, if it did.
        #[serde(default)]
        stop_reason: Option<String>,
    },
    /// A kind this reader does not know.
    #[serde(other)]
    Other,
}

/// A [`CycleRecord`] read back (the fields readers use). A non-finite number (written as
/// `null`: a sensor fault's NaN) reads back as NaN.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct CycleLine {
    /// Cycle index.
    pub cycle: u64,
    /// Loop time, s.
    #[serde(deserialize_with = "nan_if_null")]
    pub t_s: f64,
    /// Mode.
    pub mode: String,
    /// Joint setpoint released by the gate, rad.
    #[serde(deserialize_with = "nan_if_null_in")]
    pub q_cmd_rad: [f64; 6],
    /// Measured joints, rad.
    #[serde(deserialize_with = "nan_if_null_in")]
    pub q_meas_rad: [f64; 6],
    /// Tool-centre point of the released setpoint in the robot frame, m.
    #[serde(deserialize_with = "nan_if_null_in")]
    pub tcp_robot_m: [f64; 3],
    /// Measured force in the sensor frame, N.
    #[serde(deserialize_with = "nan_if_null_in")]
    pub force_n: [f64; 3],
    /// Gate outcome code.
    pub gate: String,
    /// First reason of a non-pass outcome (`""` on pass).
    pub reason: String,
    /// Wake-up lateness, µs.
    #[serde(deserialize_with = "nan_if_null")]
    pub lateness_us: f64,
    /// Compute time of the previous cycle, µs.
    #[serde(deserialize_with = "nan_if_null")]
    pub compute_us: f64,
}

impl LogLine {
    /// Parses one line of the log; `None` for a line that is not a record (a line being
    /// written, a blank line).
    pub fn parse(line: &str) -> Option<LogLine> {
        serde_json::from_str(line).ok()
    }

    /// Reads every record of a log file (lines that do not parse are skipped: the last one
    /// may be half-written while the run goes on).
    pub fn read_all(path: &Path) -> std::io::Result<Vec<LogLine>> {
        Ok(std::fs::read_to_string(path)?
            .lines()
            .filter_map(LogLine::parse)
            .collect())
    }

    /// Loop time of the record (`None` for the summary and unknown kinds).
    pub fn t_s(&self) -> Option<f64> {
        match self {
            LogLine::Cycle(c) => Some(c.t_s),
            LogLine::Transition { t_s, .. }
            | LogLine::Refused { t_s, .. }
            | LogLine::Note { t_s, .. } => Some(*t_s),
            LogLine::Summary { .. } | LogLine::Other => None,
        }
    }
}

fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn nan_if_null_in<'de, D, const N: usize>(d: D) -> Result<[f64; N], D::Error>
where
    D: serde::Deserializer<'de>,
    [Option<f64>; N]: serde::Deserialize<'de>,
{
    let a = <[Option<f64>; N] as serde::Deserialize>::deserialize(d)?;
    Ok(a.map(|x| x.unwrap_or(f64::NAN)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::fixtures::cycle;
    use crate::telemetry::{Note, Telemetry};

    /// What the loop writes, the typed reader reads: a cycle, a note (with a NaN value, written
    /// as `null`) and an unknown kind.
    #[test]
    fn records_read_back_typed() {
        let mut record = cycle(7, "scale");
        if let Telemetry::Cycle(c) = &mut record {
            c.force_n[1] = f64::NAN;
        }
        let line = serde_json::to_string(&record).unwrap();
        match LogLine::parse(&line) {
            Some(LogLine::Cycle(c)) => {
                assert!(c.force_n[1].is_nan() && c.force_n[0] == 0.0, "{line}");
                assert_eq!(
                    (c.cycle, c.mode.as_str(), c.gate.as_str()),
                    (7, "executing", "scale")
                );
                assert_eq!(c.t_s, 7e-3);
            }
            other => panic!("{other:?} from {line}"),
        }
        let note = Telemetry::Note {
            t_s: 1.5,
            what: Note::RegistrationReceived,
            detail: "tibia",
            value: f64::NAN,
        };
        let line = serde_json::to_string(&note).unwrap();
        match LogLine::parse(&line) {
            Some(LogLine::Note {
                t_s,
                what,
                detail,
                value,
            }) => {
                assert_eq!(
                    (t_s, what.as_str(), detail.as_str()),
                    (1.5, "registration_received", "tibia")
                );
                assert!(value.is_nan());
            }
            other => panic!("{other:?} from {line}"),
        }
        assert_eq!(
            LogLine::parse(r#"{"kind":"new_kind","x":1}"#),
            Some(LogLine::Other)
        );
        assert_eq!(LogLine::parse(r#"{"kind":"transition","t_s""#), None);
    }
}
