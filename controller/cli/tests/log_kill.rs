//! The telemetry log survives a `kill -9` of `tka-controller run`: every line but possibly the
//! last is complete, every transition before the kill is there, and at most the last 100 ms
//! (plus the sampling of cycle records and a scheduling margin) are missing. An existing log is
//! refused, not truncated.
//!
//! The run is short on purpose: what it logs stays below a `BufWriter`'s 8 KiB, so a logger
//! that only writes when its buffer fills leaves an empty file behind.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use controller::modes::OperatorCommand;
use controller::operator::{self, OperatorResponse};
use controller::telemetry::LogLine;
use wire::ipc::Isolation;

/// Cycle records are sampled every this many cycles (1 kHz): 200 ms between them.
const LOG_EVERY: u32 = 200;
/// What the log may lack at a kill: 100 ms, the sampling of cycle records, and a margin for a
/// loaded two-core machine.
const MAY_LACK_S: f64 = 0.100 + LOG_EVERY as f64 * 1e-3 + 0.100;

struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run_command(iso: &Isolation, log: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_tka-controller"));
    c.current_dir(repo_root())
        .envs(iso.env_vars())
        .args(["run", "--plan", "data/plans/tibia.toml", "--backend", "sim"])
        .args([
            "--clock",
            "wall",
            "--no-stdin",
            "--no-realtime",
            "--duration",
            "60",
        ])
        .args(["--log-every", &LOG_EVERY.to_string(), "--log"])
        .arg(log)
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    c
}

/// Sends `cmd` until the controller takes it (its service may not be up yet; a reset is
/// refused until the gate allows it); the instant of the answer.
fn until_taken(iso: &Isolation, cmd: OperatorCommand) -> Instant {
    let config = wire::ipc::config(Some(iso)).unwrap();
    let t0 = Instant::now();
    loop {
        // A long wait for the answer: a lost answer to a command that was carried out would
        // make the retries refused.
        let r: Result<OperatorResponse, String> = operator::send_over_ipc(
            &config,
            operator::DEFAULT_SERVICE,
            cmd,
            Duration::from_secs(10),
        );
        if matches!(&r, Ok(resp) if resp.status == 1) {
            return Instant::now();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "{cmd:?} not taken: {:?}",
            r.map(|resp| (resp.status, resp.text()))
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn the_log_survives_kill_9_and_an_existing_log_is_refused() {
    let iso = Isolation::unique("logkill");
    let dir = std::env::temp_dir().join(format!("tka-log-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("telemetry.jsonl");

    let mut child = Running(
        run_command(&iso, &log, &[])
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // Transitions that need no motion (a wall-clock loop on a loaded machine may overrun, and
    // motion would then end in a timing stop): the e-stop in Idle, its release and the reset.
    until_taken(&iso, OperatorCommand::EStop);
    std::thread::sleep(Duration::from_millis(200));
    until_taken(&iso, OperatorCommand::EStopReleased);
    let reset_answered = until_taken(&iso, OperatorCommand::Reset);
    std::thread::sleep(Duration::from_millis(1000));
    // SIGKILL: no destructor, no flush, no summary.
    child.0.kill().unwrap();
    let killed = Instant::now();
    child.0.wait().unwrap();

    let bytes = std::fs::read(&log).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    let mut lines: Vec<&str> = text.split('\n').collect();
    // After the last newline: empty, or one line cut by the kill.
    let tail = lines.pop().unwrap_or("");
    let records: Vec<LogLine> = lines
        .iter()
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("line {} is not a whole record ({e}): {l}", i + 1))
        })
        .collect();
    assert!(
        tail.is_empty() || serde_json::from_str::<LogLine>(tail).is_err(),
        "a whole record without its newline: {tail}"
    );

    // The transitions: a chain from Boot (a dropped one would break it), holding the ones
    // the answers vouch for — into the stop (the e-stop's, or an earlier timing stop of a
    // loaded machine's loop), then out of it by our reset. Timing stops may come on top.
    let transitions: Vec<(f64, &str, &str, String)> = records
        .iter()
        .filter_map(|v| match v {
            LogLine::Transition {
                t_s,
                from,
                to,
                cause,
            } => Some((*t_s, from.as_str(), to.as_str(), cause.to_string())),
            _ => None,
        })
        .collect();
    let summary = format!(
        "{} bytes in the log, transitions {transitions:?}",
        bytes.len()
    );
    assert_eq!(
        transitions.first().map(|t| (t.1, t.2)),
        Some(("boot", "idle")),
        "{summary}"
    );
    for w in transitions.windows(2) {
        assert_eq!(w[0].2, w[1].1, "a transition is missing: {summary}");
    }
    let resets: Vec<usize> = (0..transitions.len())
        .filter(|&k| transitions[k].3 == "\"reset_accepted\"")
        .collect();
    assert_eq!(resets.len(), 1, "{summary}");
    assert!(
        transitions[..resets[0]]
            .iter()
            .any(|t| t.2 == "protective_stop"),
        "{summary}"
    );
    let reset_t_s = transitions[resets[0]].0;
    // The loop time of the kill is at least this (the transition came before its answer).
    let kill_t_s = reset_t_s + killed.duration_since(reset_answered).as_secs_f64();
    let last_t_s = records
        .iter()
        .filter_map(LogLine::t_s)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        last_t_s >= kill_t_s - MAY_LACK_S,
        "the newest record is {:.0} ms older than the kill (at most {:.0} ms allowed)",
        (kill_t_s - last_t_s) * 1e3,
        MAY_LACK_S * 1e3
    );

    // A second run on the same log is refused, naming the file, and leaves it as it was.
    let out = run_command(&iso, &log, &[]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&log.display().to_string()) && stderr.contains("--overwrite-log"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&log).unwrap(), bytes);

    iso.cleanup();
    let _ = std::fs::remove_dir_all(&dir);
}
