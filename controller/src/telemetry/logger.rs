//! The logger thread, off the real-time path: it polls the channel, writes one JSON object per
//! line (format in docs/controller.md), flushes within [`FLUSH_INTERVAL`], syncs where a record
//! must survive a crash ([`SyncRule`]), and writes the summary line at the end.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, TryRecvError};

use super::{RunSummary, Telemetry};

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

/// Which records the log must hold before the logger goes on: a mode change, and the first
/// cycle record of a gate stop (the cycle records after it, while the stop lasts, do not).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct SyncRule {
    /// The last cycle record was of a gate stop.
    in_stop: bool,
}

impl SyncRule {
    /// The batch holding `record` must be synced to the disk.
    fn must_sync(&mut self, record: &Telemetry) -> bool {
        match record {
            Telemetry::Transition { .. } => true,
            Telemetry::Cycle(c) => {
                let stop = c.gate.starts_with("stop");
                let first = stop && !self.in_stop;
                self.in_stop = stop;
                first
            }
            Telemetry::Refused { .. } | Telemetry::Note { .. } => false,
        }
    }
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
    let mut rule = SyncRule::default();
    loop {
        let mut sync = false;
        let mut got = 0usize;
        let closed = loop {
            match rx.try_recv() {
                Ok(record) => {
                    if matches!(record, Telemetry::Transition { .. }) {
                        counts.transitions += 1;
                    }
                    sync |= rule.must_sync(&record);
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
    use crate::telemetry::LogLine;
    use crate::telemetry::channel;
    use crate::telemetry::fixtures::{cycle, scratch, start};

    #[test]
    fn a_transition_and_the_first_record_of_each_stop_are_synced() {
        let note = Telemetry::Note {
            t_s: 0.0,
            what: crate::telemetry::Note::DrivesOff,
            detail: "",
            value: 0.0,
        };
        let mut rule = SyncRule::default();
        let synced: Vec<bool> = [
            cycle(1, "pass"),
            cycle(2, "stop_cat1"),
            cycle(3, "stop_cat1"),
            note,
            start(),
            cycle(4, "scale"),
            cycle(5, "stop_cat2"),
        ]
        .iter()
        .map(|r| rule.must_sync(r))
        .collect();
        assert_eq!(synced, [false, true, false, false, true, false, true]);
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
