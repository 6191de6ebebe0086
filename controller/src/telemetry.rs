//! Telemetry: what the loop tells the rest of the world, and the logger thread that writes it.
//!
//! The loop hands `Copy` records to a bounded crossbeam channel with `try_send`; a full channel
//! counts a drop and never waits. Events (transitions, refusals, notes) have slots of their own
//! that cycle records never take. The logger thread, off the real-time path, polls the channel,
//! writes one JSON object per line (format in docs/controller.md), flushes within 50 ms and
//! syncs on every transition and stop, and writes a summary line at the end.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError, bounded};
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

macro_rules! notes {
    ($( $(#[$doc:meta])* $name:ident = $code:literal, )*) => {
        /// What a `note` record says happened: one variant per line kind of the log, its
        /// [`code`](Note::code) the `what` field every log, JSON and report writes.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Note {
            $( $(#[$doc])* $name, )*
        }

        impl Note {
            /// Every note kind.
            pub const ALL: &'static [Note] = &[ $( Note::$name, )* ];

            /// Stable snake-case code (the log's `what`).
            pub fn code(self) -> &'static str {
                match self { $( Note::$name => $code, )* }
            }
        }
    };
}

notes! {
    /// A registration message was taken (detail: the bone; value: its identity).
    RegistrationReceived = "registration_received",
    /// Another publisher process sends a bone's registrations (value: its pid).
    RegistrationPublisherChanged = "registration_publisher_changed",
    /// A registration message was refused (detail: why; value: the bone's index).
    RegistrationRejected = "registration_rejected",
    /// The supervisor's verdict on the publisher is stale.
    RegistrationSupervisorStale = "registration_supervisor_stale",
    /// The registration publisher is gone or silent.
    RegistrationPublisherLost = "registration_publisher_lost",
    /// The registration publisher is alive again.
    RegistrationPublisherBack = "registration_publisher_back",
    /// The operator accepted a new registration (value: its identity).
    RegistrationAccepted = "registration_accepted",
    /// A trajectory was planned for a registration (value: its identity).
    TrajectoryPlanned = "trajectory_planned",
    /// A registration took the bone monitor's reading as its reference.
    BoneMonitorReference = "bone_monitor_reference",
    /// The bone monitor's link reported an error (detail: its code; value: errors so far).
    BoneMonitorError = "bone_monitor_error",
    /// The robot link reported an error (detail: its code; value: errors so far).
    RobotLinkError = "robot_link_error",
    /// The force sensor link reported an error (detail: its code; value: errors so far).
    ForceSensorError = "force_sensor_error",
    /// Start-up done, the drives stay off until the operator powers them.
    DrivesOff = "drives_off",
    /// The operator powered the drives (detail: the command).
    DrivesPowered = "drives_powered",
    /// The unattended operator gave a command (detail: the command).
    UnattendedOperator = "unattended_operator",
    /// The jog slowed itself before a wall (detail: the wall; value: clearance, mm).
    JogWallLimited = "jog_wall_limited",
    /// The hardware e-stop was pressed or released.
    HardwareEstop = "hardware_estop",
    /// The hardware enabling device was held or released.
    EnablingDevice = "enabling_device",
    /// The software e-stop latch was released by cycling the hardware button.
    SoftwareEstopCleared = "software_estop_cleared",
    /// The backend stopped reporting its safety inputs (counted as the e-stop pressed).
    HardwareInputsLost = "hardware_inputs_lost",
    /// A shutdown was requested (detail: its cause; value: the fastest joint speed, rad/s).
    ShutdownRequested = "shutdown_requested",
    /// The shutdown ended with the drives reporting themselves off (value: ms to power-off).
    ShutdownComplete = "shutdown_complete",
    /// The shutdown ended without the drives' word (the confirmation timed out).
    ShutdownUnconfirmed = "shutdown_unconfirmed",
}

impl Serialize for Note {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.code())
    }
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
        /// What happened (serialised as its code).
        what: Note,
        /// Context: the bone, the reason code, …
        detail: &'static str,
        /// A number that goes with it (sequence, cycles, …).
        value: f64,
    },
}

/// The loop's end of the telemetry channel.
///
/// One FIFO channel carries every record, so the log keeps the loop's order; the last
/// [`EVENT_RESERVE`] slots are kept for events (transitions, refusals, notes): a cycle record
/// is sent only while fewer than the cycle capacity are queued, so a flood of cycle records
/// can fill the channel up to its cycle capacity and never further. Drops are counted per
/// class.
#[derive(Debug, Clone)]
pub struct TelemetryTx {
    /// `None`: nobody asked for a log, and records are discarded (not dropped).
    tx: Option<Sender<Telemetry>>,
    /// Queued records beyond which cycle records are dropped.
    cycle_capacity: usize,
    dropped: Dropped,
}

/// Records dropped, per class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Dropped {
    /// Cycle records (channel at its cycle capacity, or the logger gone).
    pub cycles: u64,
    /// Transitions, refusals and notes (the reserve full too, or the logger gone).
    pub events: u64,
}

impl TelemetryTx {
    /// A sender for a run without a log: every record is discarded, none counts as dropped.
    pub fn discard() -> TelemetryTx {
        TelemetryTx {
            tx: None,
            cycle_capacity: 0,
            dropped: Dropped::default(),
        }
    }

    /// Hands a record over without waiting: a lock-free length check and `try_send`, which
    /// takes no lock as long as no receiver blocks on the channel (the logger polls). A cycle
    /// record finding the cycle capacity used, an event finding the reserve used too (or a
    /// logger that has gone), counts a drop of its class.
    pub fn send(&mut self, record: Telemetry) {
        let Some(tx) = &self.tx else { return };
        let is_cycle = matches!(record, Telemetry::Cycle(_));
        let sent = if is_cycle && tx.len() >= self.cycle_capacity {
            false
        } else {
            match tx.try_send(record) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => false,
            }
        };
        if !sent {
            if is_cycle {
                self.dropped.cycles += 1;
            } else {
                self.dropped.events += 1;
            }
        }
    }

    /// Records dropped because the channel was full (or the logger gone), both classes.
    pub fn dropped(&self) -> u64 {
        self.dropped.cycles + self.dropped.events
    }

    /// Records dropped, per class.
    pub fn dropped_by_class(&self) -> Dropped {
        self.dropped
    }
}

/// Slots of the telemetry channel kept for events (transitions, refusals, notes).
pub const EVENT_RESERVE: usize = 1024;

/// A telemetry channel for up to `capacity` cycle records plus [`EVENT_RESERVE`] events: the
/// loop's sender and the receiver for a logger.
pub fn channel(capacity: usize) -> (TelemetryTx, Receiver<Telemetry>) {
    channel_with_reserve(capacity, EVENT_RESERVE)
}

/// [`channel`] with a reserve of `events` slots for events.
pub fn channel_with_reserve(capacity: usize, events: usize) -> (TelemetryTx, Receiver<Telemetry>) {
    let (tx, rx) = bounded(capacity + events.max(1));
    (
        TelemetryTx {
            tx: Some(tx),
            cycle_capacity: capacity,
            dropped: Dropped::default(),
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
    /// Telemetry records dropped (both classes).
    pub telemetry_dropped: u64,
    /// Cycle records dropped.
    pub telemetry_dropped_cycles: u64,
    /// Events (transitions, refusals, notes) dropped.
    pub telemetry_dropped_events: u64,
    /// Mode at the end.
    pub final_mode: Mode,
    /// Why the loop stopped moving, if it did.
    pub stop_reason: Option<&'static str>,
}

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

/// What the logger counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoggerCounts {
    /// Lines written.
    pub lines: u64,
    /// Mode transitions seen.
    pub transitions: u64,
    /// `sync_data` calls (one per batch holding a transition or the first record of a stop,
    /// and one at the end).
    pub syncs: u64,
}

/// How long the logger sleeps when it finds the channel empty. It polls instead of blocking:
/// a receiver blocked in `recv` registers in the channel's waker list, which every `try_send`
/// of the loop must then lock to wake it.
pub const POLL_INTERVAL: Duration = Duration::from_millis(5);

/// Records written are flushed to the file within this time (so a `kill -9` loses at most
/// this much of the log, plus one poll).
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(50);

/// Opens a telemetry log for writing. An existing file is refused (`AlreadyExists`) unless
/// `overwrite`: a log is the record of a run and is never truncated silently.
pub fn create_log(path: &Path, overwrite: bool) -> std::io::Result<File> {
    let mut o = OpenOptions::new();
    o.write(true);
    if overwrite {
        o.create(true).truncate(true);
    } else {
        o.create_new(true);
    }
    o.open(path)
}

/// Writes telemetry as JSON lines to `path` (opened by [`create_log`]) until every sender is
/// gone, then the summary that `summary` yields (called once, after the channel closed).
///
/// The logger polls the channel every [`POLL_INTERVAL`], flushes what it wrote within
/// [`FLUSH_INTERVAL`], and `sync_data`s the file after every batch that holds a transition or
/// the first record of a gate stop, and at the end.
pub fn spawn_logger<F>(
    path: &Path,
    overwrite: bool,
    rx: Receiver<Telemetry>,
    summary: F,
) -> std::io::Result<JoinHandle<std::io::Result<LoggerCounts>>>
where
    F: FnOnce() -> Option<RunSummary> + Send + 'static,
{
    let file = create_log(path, overwrite)?;
    std::thread::Builder::new()
        .name("tka-telemetry".into())
        .spawn(move || log_until_closed(file, &rx, summary))
}

fn log_until_closed<F>(
    file: File,
    rx: &Receiver<Telemetry>,
    summary: F,
) -> std::io::Result<LoggerCounts>
where
    F: FnOnce() -> Option<RunSummary>,
{
    let mut out = BufWriter::with_capacity(1 << 16, file);
    let mut counts = LoggerCounts::default();
    let mut last_flush = Instant::now();
    let mut unflushed = false;
    let mut in_stop = false;
    loop {
        let mut sync = false;
        let mut got = 0usize;
        let closed = loop {
            match rx.try_recv() {
                Ok(record) => {
                    match &record {
                        Telemetry::Transition { .. } => {
                            counts.transitions += 1;
                            sync = true;
                        }
                        Telemetry::Cycle(c) => {
                            let stop = c.gate.starts_with("stop");
                            sync |= stop && !in_stop;
                            in_stop = stop;
                        }
                        Telemetry::Refused { .. } | Telemetry::Note { .. } => {}
                    }
                    serde_json::to_writer(&mut out, &record)?;
                    out.write_all(b"\n")?;
                    counts.lines += 1;
                    got += 1;
                    unflushed = true;
                    // A channel that never empties must not hold back the flush.
                    if got.is_multiple_of(256) && last_flush.elapsed() >= FLUSH_INTERVAL {
                        break false;
                    }
                }
                Err(TryRecvError::Empty) => break false,
                Err(TryRecvError::Disconnected) => break true,
            }
        };
        if sync {
            out.flush()?;
            out.get_ref().sync_data()?;
            counts.syncs += 1;
            last_flush = Instant::now();
            unflushed = false;
        } else if unflushed && last_flush.elapsed() >= FLUSH_INTERVAL {
            out.flush()?;
            last_flush = Instant::now();
            unflushed = false;
        }
        if closed {
            break;
        }
        if got == 0 {
            std::thread::sleep(POLL_INTERVAL);
        }
    }
    if let Some(s) = summary() {
        serde_json::to_writer(&mut out, &s)?;
        out.write_all(b"\n")?;
        counts.lines += 1;
    }
    out.flush()?;
    out.get_ref().sync_data()?;
    counts.syncs += 1;
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::modes::{Cause, OperatorCommand};

    fn cycle(k: u64, gate: &'static str) -> Telemetry {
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

    fn start() -> Telemetry {
        Telemetry::Transition {
            t_s: 0.5,
            transition: Transition {
                from: Mode::Ready,
                to: Mode::Executing,
                cause: Cause::Operator(OperatorCommand::Start),
            },
        }
    }

    fn scratch(tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("tka-telemetry-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn note_codes_are_distinct_snake_case_and_are_what_the_log_writes() {
        let mut seen = std::collections::HashSet::new();
        for n in Note::ALL {
            let c = n.code();
            assert!(seen.insert(c), "{c} twice");
            assert!(
                c.bytes().all(|b| b.is_ascii_lowercase() || b == b'_'),
                "{c}"
            );
            let record = Telemetry::Note {
                t_s: 0.0,
                what: *n,
                detail: "d",
                value: 1.0,
            };
            let v = serde_json::to_value(record).unwrap();
            assert_eq!(v["what"], c);
            assert_eq!(v["kind"], "note");
        }
    }

    #[test]
    fn a_full_channel_drops_instead_of_waiting() {
        let (mut tx, rx) = channel_with_reserve(2, 1);
        for k in 0..5 {
            tx.send(cycle(k, "pass"));
        }
        for _ in 0..3 {
            tx.send(Telemetry::Note {
                t_s: 0.0,
                what: Note::DrivesOff,
                detail: "",
                value: 0.0,
            });
        }
        assert_eq!(
            tx.dropped_by_class(),
            Dropped {
                cycles: 3,
                events: 2
            }
        );
        assert_eq!(tx.dropped(), 5);
        assert_eq!(rx.try_iter().count(), 3);
    }

    /// A logger that falls behind fills the channel with cycle records; the transition that
    /// explains the run still gets through, in order.
    #[test]
    fn a_flood_of_cycle_records_never_drops_a_transition() {
        let (mut tx, rx) = channel(2);
        for k in 0..100 {
            tx.send(cycle(k, "pass"));
        }
        tx.send(start());
        tx.send(cycle(100, "pass"));
        let got: Vec<Telemetry> = rx.try_iter().collect();
        assert!(got.contains(&start()), "the transition was dropped");
        assert_eq!(got.len(), 3);
        assert_eq!(got[2], start());
        assert_eq!(tx.dropped(), 99);
    }

    #[test]
    fn logger_writes_json_lines_and_the_summary() {
        let dir = scratch("lines");
        let path = dir.join("log.jsonl");
        let (mut tx, rx) = channel(16);
        let handle = spawn_logger(&path, false, rx, || None).unwrap();
        tx.send(start());
        drop(tx);
        let counts = handle.join().unwrap().unwrap();
        assert_eq!(
            counts,
            LoggerCounts {
                lines: 1,
                transitions: 1,
                syncs: 2,
            }
        );
        let text = std::fs::read_to_string(&path).unwrap();
        // The raw shape is the contract (docs/controller.md): checked as JSON.
        let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
        assert_eq!(v["kind"], "transition");
        assert_eq!(v["from"], "ready");
        assert_eq!(v["to"], "executing");
        assert_eq!(v["cause"]["operator"], "start");
        // And the typed reader reads it back.
        assert_eq!(
            LogLine::read_all(&path).unwrap(),
            [LogLine::Transition {
                t_s: 0.5,
                from: "ready".into(),
                to: "executing".into(),
                cause: serde_json::json!({ "operator": "start" }),
            }]
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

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

    /// While the run goes on, what was sent is in the file within the flush interval (plus a
    /// poll): a killed controller loses at most that much.
    #[test]
    fn records_reach_the_file_while_the_run_goes_on() {
        let dir = scratch("flush");
        let path = dir.join("log.jsonl");
        let (mut tx, rx) = channel(16);
        let handle = spawn_logger(&path, false, rx, || None).unwrap();
        tx.send(cycle(1, "pass"));
        let t0 = Instant::now();
        let limit = FLUSH_INTERVAL + POLL_INTERVAL + Duration::from_millis(500);
        let mut lines = 0;
        while t0.elapsed() < limit {
            lines = std::fs::read_to_string(&path).unwrap().lines().count();
            if lines == 1 {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(lines, 1, "the record did not reach the file in {limit:?}");
        drop(tx);
        handle.join().unwrap().unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_first_stop_record_and_every_transition_are_synced() {
        let dir = scratch("sync");
        let path = dir.join("log.jsonl");
        let (mut tx, rx) = channel(64);
        // Everything is queued before the logger starts: one batch.
        tx.send(cycle(1, "pass"));
        tx.send(cycle(2, "stop_cat1"));
        tx.send(cycle(3, "stop_cat1"));
        let handle = spawn_logger(&path, false, rx, || None).unwrap();
        std::thread::sleep(FLUSH_INTERVAL * 3);
        tx.send(start());
        std::thread::sleep(FLUSH_INTERVAL * 3);
        drop(tx);
        let counts = handle.join().unwrap().unwrap();
        // The batch with the stop, the one with the transition, the end.
        assert_eq!(counts.syncs, 3);
        assert_eq!(counts.lines, 4);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_existing_log_is_refused_unless_overwriting_is_asked_for() {
        let dir = scratch("exists");
        let path = dir.join("log.jsonl");
        std::fs::write(&path, "the record of an earlier run\n").unwrap();
        let (_tx, rx) = channel(16);
        let err = spawn_logger(&path, false, rx.clone(), || None).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::AlreadyExists);
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "the record of an earlier run\n"
        );
        drop(_tx);
        let handle = spawn_logger(&path, true, rx, || None).unwrap();
        handle.join().unwrap().unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
