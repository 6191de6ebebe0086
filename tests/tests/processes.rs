//! The shipped executables talking to each other as they do on the robot: `tka-register`
//! publishing over iceoryx2, `tka-controller run` subscribing, planning and cutting, and
//! `tka-controller op` commanding it from a third process. Each test runs in its own iceoryx2
//! namespace (`TKA_IPC_ROOT`/`TKA_IPC_PREFIX`), so the tests run in parallel with each other
//! and with anything else on the machine.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use controller::telemetry::LogLine;
use rustix::process::{Pid, Signal, kill_process};
use tests::process::{Running, Scene, json};
use tests::reports::{RegistrationResult, RunStats};

/// Every line of a telemetry log, typed; a line that does not parse fails the test.
fn log_lines(path: &Path) -> Vec<LogLine> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<LogLine>(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

/// Every non-cycle line of a telemetry log.
fn events(path: &Path) -> Vec<LogLine> {
    log_lines(path)
        .into_iter()
        .filter(|v| !matches!(v, LogLine::Cycle(_)))
        .collect()
}

/// (from, to, cause as JSON text) of each transition.
fn transitions(ev: &[LogLine]) -> Vec<(String, String, String)> {
    ev.iter()
        .filter_map(|v| match v {
            LogLine::Transition {
                from, to, cause, ..
            } => Some((from.clone(), to.clone(), cause.to_string())),
            _ => None,
        })
        .collect()
}

/// The commands refused, as their JSON strings (`start`, `reset`, …).
fn refused(ev: &[LogLine]) -> Vec<&str> {
    ev.iter()
        .filter_map(|v| match v {
            LogLine::Refused { command, .. } => Some(command.as_str().unwrap()),
            _ => None,
        })
        .collect()
}

/// The (from, to) modes of each transition.
fn steps(t: &[(String, String, String)]) -> Vec<(&str, &str)> {
    t.iter()
        .map(|(f, to, _)| (f.as_str(), to.as_str()))
        .collect()
}

fn notes(ev: &[LogLine]) -> Vec<String> {
    ev.iter()
        .filter_map(|v| match v {
            LogLine::Note { what, .. } => Some(what.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn a_published_registration_lets_the_controller_process_cut_the_tibia() {
    let s = Scene::new("proc-cut");
    let _register = register(&s, "register", Path::new("data/bones/tibia.ply"), &[]);

    let mut controller = s.command("tka-controller", "controller");
    controller
        .args(["run", "--plan", "data/plans/tibia.toml", "--backend", "sim"])
        .args(["--clock", "sim", "--no-stdin", "--no-realtime"])
        .args(["--auto-start", "--until-done", "--log-every", "1000"])
        .arg("--stats")
        .arg(s.file("stats.json"))
        .arg("--log")
        .arg(s.file("log.jsonl"));
    let status = Running(controller.spawn().unwrap()).wait_for(Duration::from_secs(300));
    let err = std::fs::read_to_string(s.file("controller.err")).unwrap_or_default();
    assert!(status.success(), "tka-controller run: {status}\n{err}");

    let stats: RunStats = json(&s.file("stats.json"));
    assert_eq!(stats.final_mode, "done", "{stats:?}");
    assert_eq!(stats.end, "done", "{stats:?}");
    assert_eq!(stats.stop_reason, None, "{stats:?}");
    assert_eq!(stats.allocations_after_start, 0, "{stats:?}");
    assert_eq!(stats.telemetry_dropped, 0, "{stats:?}");
    // The tibia's plan is some 770 s of motion at 1 kHz.
    assert!(stats.cycles > 500_000, "{stats:?}");

    let ev = events(&s.file("log.jsonl"));
    let t = transitions(&ev);
    assert_eq!(
        steps(&t),
        [
            ("boot", "idle"),
            ("idle", "ready"),
            ("ready", "executing"),
            ("executing", "done"),
            // The run's end: the drives off (and confirmed) before the exit.
            ("done", "shutting_down")
        ],
        "{t:?}"
    );
    assert_eq!(t[1].2, "\"registrations_valid\"");
    assert_eq!(t[3].2, "\"job_finished\"");
    let sd = stats.shutdown.as_ref().unwrap();
    assert_eq!(sd.cause, "end_of_run", "{stats:?}");
    assert!(sd.confirmed_off, "{stats:?}");
    let n = notes(&ev);
    // Boot left the drives off; the unattended operator of --auto-start powered them.
    for want in ["drives_off", "unattended_operator", "drives_powered"] {
        assert!(n.iter().any(|w| w == want), "{want} not in {n:?}");
    }
    for want in ["registration_received", "trajectory_planned"] {
        assert!(n.iter().any(|w| w == want), "{want} not in {n:?}");
    }
    // The publisher stayed up the whole time: no loss reported, no pause.
    assert!(
        !n.iter().any(|w| w.starts_with("registration_publisher")),
        "{n:?}"
    );
    assert_eq!(stats.pauses.len(), 0, "{stats:?}");

    // The registration the controller cut with is the one tka-register wrote.
    let reg: RegistrationResult = json(&s.file("register.json"));
    assert!(reg.valid, "{reg:?}");
}

#[test]
fn an_operator_process_commands_a_running_controller_over_iceoryx2() {
    let s = Scene::new("proc-op");
    let mut controller = s.command("tka-controller", "controller");
    // Simulated time: on the wall clock a loaded machine (the other tests of this file run
    // their processes beside it) stalls the loop past `dt_max`, a timing stop that is right
    // but not what this test is about. The operator's requests reach the loop the same way.
    controller
        .args(["run", "--plan", "data/plans/tibia.toml", "--backend", "sim"])
        .args(["--clock", "sim", "--no-stdin", "--no-realtime"])
        .args(["--log-every", "1000"])
        .arg("--stats")
        .arg(s.file("stats.json"))
        .arg("--log")
        .arg(s.file("log.jsonl"));
    let mut run = Running(controller.spawn().unwrap());

    // The loop answers once its operator service is up.
    let t0 = Instant::now();
    let (code, answer) = loop {
        let (code, answer) = s.op("start");
        if code != 2 || t0.elapsed() > Duration::from_secs(20) {
            break (code, answer);
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    // No registration has been published: nothing may start.
    assert_eq!(code, 1, "start: {answer}");
    assert!(answer.contains("not ready"), "{answer}");

    let (code, answer) = s.op("estop");
    assert_eq!(code, 0, "estop: {answer}");
    // A protective stop is left only once its cause is gone.
    let (code, answer) = s.op("reset");
    assert_eq!(code, 1, "reset with the e-stop pressed: {answer}");
    assert!(answer.contains("estop"), "{answer}");
    assert_eq!(s.op("estop release").0, 0);
    let (code, answer) = s.op("reset");
    assert_eq!(code, 0, "reset: {answer}");
    assert_eq!(s.op("quit").0, 0);

    // A run that went through a protective stop ends with exit code 1 and says which.
    let status = run.wait_for(Duration::from_secs(20));
    assert_eq!(status.code(), Some(1), "tka-controller run: {status}");
    let stats: RunStats = json(&s.file("stats.json"));
    assert_eq!(stats.stop_reason.as_deref(), Some("estop"), "{stats:?}");
    assert_eq!(stats.end, "quit", "{stats:?}");
    assert_eq!(stats.final_mode, "idle", "{stats:?}");
    assert_eq!(stats.allocations_after_start, 0, "{stats:?}");

    let ev = events(&s.file("log.jsonl"));
    let t = transitions(&ev);
    assert_eq!(
        steps(&t),
        [
            ("boot", "idle"),
            ("idle", "protective_stop"),
            ("protective_stop", "idle"),
            // `quit`: a category 1 stop, the drives off, then the exit.
            ("idle", "shutting_down")
        ],
        "{t:?}"
    );
    assert!(t[1].2.contains("estop"), "{:?}", t[1]);
    assert_eq!(refused(&ev), ["start", "reset"]);
}

/// `tka-register register` on the bundled tibia case, publishing, with `extra` arguments.
fn register(s: &Scene, log: &str, model: &Path, extra: &[&std::ffi::OsStr]) -> Running {
    let case = tests::repo_root().join("data/cases/tibia");
    let mut register = s.command("tka-register", log);
    register
        .arg("register")
        .arg("--model")
        .arg(model)
        .arg("--data")
        .arg(case.join("data.csv"))
        .arg("--model-landmarks")
        .arg(case.join("model_landmarks.csv"))
        .arg("--data-landmarks")
        .arg(case.join("data_landmarks.csv"))
        .arg("--out")
        .arg(s.file(&format!("{log}.json")))
        .args(["--seed", "1", "--publish", "--bone", "tibia"])
        .args(extra);
    Running(register.spawn().unwrap())
}

/// Waits until the file holds a line containing `needle`; returns that line.
fn wait_line(path: &Path, needle: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        if let Some(l) = text.lines().find(|l| l.contains(needle)) {
            return l.to_string();
        }
        assert!(
            t0.elapsed() < limit,
            "{}: no line with {needle:?} after {limit:?}:\n{text}",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The registration identity `tka-register` printed when it published (its stdout `log`).
fn published_id(s: &Scene, log: &str) -> u64 {
    let line = wait_line(
        &s.file(&format!("{log}.out")),
        "registration id",
        Duration::from_secs(60),
    );
    let id = line
        .split_whitespace()
        .skip_while(|w| *w != "id")
        .nth(1)
        .unwrap()
        .trim_end_matches(',');
    id.parse().unwrap()
}

/// Waits until the controller's mode is `mode` (the answer to `enable on`, which the
/// unattended operator holds anyway).
fn wait_mode(s: &Scene, mode: &str, limit: Duration) {
    let t0 = Instant::now();
    loop {
        let (code, answer) = s.op("enable on");
        if code == 0 && answer.contains(mode) {
            return;
        }
        assert!(t0.elapsed() < limit, "never {mode}: last answer {answer:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Stops a process as Ctrl-C does (SIGTERM) and waits for it.
fn terminate(p: &mut Running) {
    kill_process(Pid::from_child(&p.0), Signal::TERM).unwrap();
    p.wait_for(Duration::from_secs(10));
}

/// The values of the notes `what`.
fn note_values(ev: &[LogLine], what: &str) -> Vec<f64> {
    ev.iter()
        .filter_map(|v| match v {
            LogLine::Note { what: w, value, .. } if w == what => Some(*value),
            _ => None,
        })
        .collect()
}

/// `tka-controller run` on the tibia, simulated time, unattended, until done.
fn controller_until_done(s: &Scene) -> Running {
    let mut controller = s.command("tka-controller", "controller");
    controller
        .args(["run", "--plan", "data/plans/tibia.toml", "--backend", "sim"])
        .args(["--clock", "sim", "--no-stdin", "--no-realtime"])
        .args(["--auto-start", "--until-done", "--log-every", "1000"])
        .args(["--exit-after-stop", "1"])
        .arg("--stats")
        .arg(s.file("stats.json"))
        .arg("--log")
        .arg(s.file("log.jsonl"));
    Running(controller.spawn().unwrap())
}

/// The first registration process publishes and the controller cuts with it; mid-cut that
/// process is stopped and a second one publishes, registering the same points with `extra`
/// arguments. Returns the scene, both registration identities, the controller and the second
/// process (both running; dropping them ends them).
fn second_process_mid_cut(
    tag: &str,
    extra: &[&std::ffi::OsStr],
) -> (Scene, u64, u64, Running, Running) {
    let s = Scene::new(tag);
    let model = tests::repo_root().join("data/bones/tibia.ply");
    let mut first = register(&s, "register1", &model, &[]);
    let first_id = published_id(&s, "register1");
    let controller = controller_until_done(&s);
    wait_mode(&s, "executing", Duration::from_secs(120));
    terminate(&mut first);
    let second = register(&s, "register2", &model, extra);
    let second_id = published_id(&s, "register2");
    (s, first_id, second_id, controller, second)
}

#[test]
fn a_second_registration_process_publishing_3_mm_off_pauses_replans_and_waits_for_accept() {
    // Issue 12: the second process starts again at sequence 1 with a registration 3 mm off
    // (the same points through a tracker calibration 3 mm off).
    let tag = "proc-rereg";
    let calib = tests::scratch_dir(tag).join("robot_from_tracker.json");
    std::fs::create_dir_all(calib.parent().unwrap()).unwrap();
    std::fs::write(
        &calib,
        r#"{"robot_from_data": [[1, 0, 0, 3], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#,
    )
    .unwrap();
    let (s, first_id, second_id, mut controller, _second) =
        second_process_mid_cut(tag, &["--robot-from-data".as_ref(), calib.as_os_str()]);
    assert_ne!(first_id, second_id);
    // Published: the controller has it (it polls every cycle) and refuses to resume.
    let (code, answer) = s.op("resume");
    assert_eq!(code, 1, "resume before accept: {answer}");
    assert!(answer.contains("accepted"), "{answer}");
    // Accept once the new trajectory is planned.
    let t0 = Instant::now();
    loop {
        let (code, answer) = s.op("accept");
        if code == 0 {
            break;
        }
        assert!(answer.contains("not planned yet"), "{answer}");
        assert!(t0.elapsed() < Duration::from_secs(30), "never planned");
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = controller.wait_for(Duration::from_secs(300));
    let err = std::fs::read_to_string(s.file("controller.err")).unwrap_or_default();
    assert!(status.success(), "tka-controller run: {status}\n{err}");

    let stats: RunStats = json(&s.file("stats.json"));
    assert_eq!(stats.final_mode, "done", "{stats:?}");
    assert_eq!(stats.stop_reason, None, "{stats:?}");
    assert_eq!(stats.allocations_after_start, 0, "{stats:?}");
    let ev = events(&s.file("log.jsonl"));
    let (a, b) = (first_id as f64, second_id as f64);
    assert_eq!(note_values(&ev, "registration_received"), [a, b]);
    assert!(note_values(&ev, "trajectory_planned").contains(&b));
    assert_eq!(note_values(&ev, "registration_accepted"), [b]);
    let n = notes(&ev);
    assert!(
        n.iter().any(|w| w == "registration_publisher_changed"),
        "{n:?}"
    );
    // The old publisher seen lost (and the link back) only when its heartbeat aged out before
    // the new process published: a race of the wall clock.
    let lost = n.iter().any(|w| w == "registration_publisher_lost");
    assert_eq!(
        lost,
        n.iter().any(|w| w == "registration_publisher_back"),
        "{n:?}"
    );
    let refused = refused(&ev);
    assert!(refused.contains(&"resume"), "{refused:?}");
    let t = transitions(&ev);
    let st = steps(&t);
    let paused = st
        .iter()
        .position(|m| *m == ("executing", "paused"))
        .unwrap();
    // Which the controller sees first, the old process gone or the new one's registration, is
    // a race of the wall clock; either pauses the job.
    assert!(
        t[paused].2.contains("publisher_lost") || t[paused].2.contains("new_registration"),
        "{t:?}"
    );
    assert_eq!(st[paused + 1], ("paused", "executing"), "{t:?}");
    assert_eq!(
        st[st.len() - 2..],
        [("executing", "done"), ("done", "shutting_down")],
        "{t:?}"
    );
}

#[test]
fn a_second_registration_process_publishing_the_same_registration_resumes_without_accept() {
    let (s, first_id, second_id, mut controller, _second) =
        second_process_mid_cut("proc-rereg-same", &[]);
    assert_eq!(
        first_id, second_id,
        "same points, same seed: the same registration"
    );
    controller.wait_for(Duration::from_secs(300));
    let ev = events(&s.file("log.jsonl"));
    assert_eq!(note_values(&ev, "registration_received"), [first_id as f64]);
    assert!(note_values(&ev, "registration_accepted").is_empty());
    let n = notes(&ev);
    for want in [
        "registration_publisher_lost",
        "registration_publisher_changed",
        "registration_publisher_back",
    ] {
        assert!(n.iter().any(|w| w == want), "{want} not in {n:?}");
    }
    // The unattended operator resumed once the publisher was back: no acceptance needed.
    // (Whether the job then runs to its end is the resume's business, not the registration's:
    // on some segments the resume after a halt ends in a joint_acceleration_limit stop.)
    let t = transitions(&ev);
    let back = ev
        .iter()
        .find_map(|v| match v {
            LogLine::Note { what, t_s, .. } if what == "registration_publisher_back" => Some(*t_s),
            _ => None,
        })
        .unwrap();
    let resumed = ev.iter().any(|v| {
        matches!(v, LogLine::Transition { t_s, from, to, cause }
            if from == "paused"
                && to == "executing"
                && *cause == serde_json::json!({ "operator": "resume" })
                && *t_s >= back)
    });
    assert!(resumed, "{t:?}");
}

#[test]
fn a_registration_of_another_model_file_is_refused() {
    let s = Scene::new("proc-wrong-model");
    // The same bone re-exported: other bytes, so another model as far as the plan knows.
    let bundled = std::fs::read(tests::repo_root().join("data/bones/tibia.ply")).unwrap();
    let mut other = b"ply\ncomment re-exported\n".to_vec();
    other.extend_from_slice(&bundled[4..]);
    let model = s.file("tibia-reexported.ply");
    std::fs::write(&model, other).unwrap();
    let _register = register(&s, "register", &model, &[]);
    published_id(&s, "register");

    let mut controller = s.command("tka-controller", "controller");
    controller
        .args(["run", "--plan", "data/plans/tibia.toml", "--backend", "sim"])
        .args(["--clock", "sim", "--no-stdin", "--no-realtime"])
        .arg("--auto-start")
        .arg("--stats")
        .arg(s.file("stats.json"))
        .arg("--log")
        .arg(s.file("log.jsonl"));
    let mut run = Running(controller.spawn().unwrap());
    let t0 = Instant::now();
    let (code, answer) = loop {
        let (code, answer) = s.op("start");
        if code != 2 || t0.elapsed() > Duration::from_secs(20) {
            break (code, answer);
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(code, 1, "start: {answer}");
    assert!(answer.contains("not ready"), "{answer}");
    // Give the supervisor a few periods: nothing is planned for a model the plan does not name.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(s.op("quit").0, 0);
    let status = run.wait_for(Duration::from_secs(20));
    assert!(status.success(), "tka-controller run: {status}");
    let ev = events(&s.file("log.jsonl"));
    let rejected: Vec<&str> = ev
        .iter()
        .filter_map(|v| match v {
            LogLine::Note { what, detail, .. } if what == "registration_rejected" => {
                Some(detail.as_str())
            }
            _ => None,
        })
        .collect();
    assert_eq!(rejected, ["registration_wrong_model"], "{ev:?}");
    let n = notes(&ev);
    assert!(
        !n.iter()
            .any(|w| w == "registration_received" || w == "trajectory_planned"),
        "{n:?}"
    );
    // Never Ready; the timed run ends through the shutdown.
    assert_eq!(
        steps(&transitions(&ev)),
        [("boot", "idle"), ("idle", "shutting_down")]
    );
}

#[test]
fn sigterm_mid_job_stops_the_arm_and_powers_it_off_before_the_process_exits() {
    // Issue 12: SIGTERM (and SIGINT, and `quit`) used to end the process with the arm moving.
    let s = Scene::new("proc-sigterm");
    let _register = register(&s, "register", Path::new("data/bones/tibia.ply"), &[]);
    let mut controller = s.command("tka-controller", "controller");
    controller
        .args(["run", "--plan", "data/plans/tibia.toml", "--backend", "sim"])
        .args(["--clock", "sim", "--no-stdin", "--no-realtime"])
        .args(["--auto-start", "--log-every", "100"])
        .arg("--stats")
        .arg(s.file("stats.json"))
        .arg("--log")
        .arg(s.file("log.jsonl"));
    let mut run = Running(controller.spawn().unwrap());
    let log = s.file("log.jsonl");
    wait_line(&log, r#""to":"executing""#, Duration::from_secs(120));
    // Some way into the job (simulated time runs ~300 times faster than this wait).
    std::thread::sleep(Duration::from_millis(200));
    // Our child, still running (it has not been waited for).
    kill_process(Pid::from_child(&run.0), Signal::TERM).unwrap();
    let status = run.wait_for(Duration::from_secs(30));
    let err = std::fs::read_to_string(s.file("controller.err")).unwrap_or_default();
    // Handled, not killed: a clean exit once the arm was at rest and the drives off.
    assert!(status.success(), "tka-controller run: {status}\n{err}");
    assert!(err.contains("shutdown (sigterm) in executing"), "{err}");

    let stats: RunStats = json(&s.file("stats.json"));
    assert_eq!(stats.end, "quit", "{stats:?}");
    assert_eq!(stats.final_mode, "executing", "{stats:?}");
    assert_eq!(stats.stop_reason, None, "{stats:?}");
    assert_eq!(stats.allocations_after_start, 0, "{stats:?}");
    let sd = stats.shutdown.as_ref().unwrap();
    assert_eq!(sd.cause, "sigterm", "{stats:?}");
    assert_eq!(sd.requested_in, "executing", "{stats:?}");
    assert!(sd.joint_speed_rad_s > 1e-3, "moving: {stats:?}");
    assert!(sd.confirmed_off, "{stats:?}");
    let off_ms = sd.drives_off_ms.unwrap();
    assert!(off_ms > 1.0 && off_ms <= 600.0, "{stats:?}");

    // The log says the same: the transition, the stop at rest with the drives off, last.
    let ev = events(&log);
    let t = transitions(&ev);
    assert_eq!(
        t.last()
            .map(|(f, to, c)| (f.as_str(), to.as_str(), c.as_str())),
        Some(("executing", "shutting_down", r#"{"shutdown":"sigterm"}"#)),
        "{t:?}"
    );
    assert!(
        notes(&ev).iter().any(|w| w == "shutdown_complete"),
        "{ev:?}"
    );
    let cycles: Vec<_> = log_lines(&log)
        .into_iter()
        .filter_map(|v| match v {
            LogLine::Cycle(c) if c.mode == "shutting_down" => Some(c),
            _ => None,
        })
        .collect();
    assert!(
        cycles.len() > 5,
        "the stop's cycles are logged: {}",
        cycles.len()
    );
    assert!(
        cycles
            .iter()
            .all(|c| c.gate == "stop_cat1" && c.reason == "shutdown")
    );
    let last = cycles.last().unwrap();
    // At rest: the last released setpoint is where the arm stands.
    assert_eq!(last.q_cmd_rad, last.q_meas_rad, "{last:?}");
}

#[test]
fn auto_start_is_refused_with_the_serial_backend() {
    // Issue 12: with the serial backend the enabling device is the surgeon's, at the robot.
    let out = Command::new(tests::workspace_exe("tka-controller").unwrap())
        .current_dir(tests::repo_root())
        .args([
            "run",
            "--plan",
            "data/plans/tibia.toml",
            "--backend",
            "serial",
        ])
        .args(["--ft-port", "/dev/null", "--robot-port", "/dev/null"])
        .args(["--auto-start", "--no-stdin", "--no-realtime"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--auto-start is refused with --backend serial"),
        "{err}"
    );
}
