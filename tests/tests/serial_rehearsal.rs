//! The serial backend rehearsed end to end: `tka-sim devices` (the simulated F/T sensor and
//! joint-servo controller on pseudo-terminals, the physical simulator behind them in real
//! time), `tka-register --publish`, and the production controller `tka-controller run
//! --backend serial --ft-port … --robot-port …` cutting data/plans/tibia_short.toml (one plane,
//! two layers) to the end. `--auto-start` is refused on this backend, so the test is the
//! operator: `tka-controller op power on`, the enabling device held at the servo controller's
//! input (`tka-sim inject enable hold`), `op start`, and — should the loaded machine stall a
//! thread into a stop — `op reset` and `op resume`, as the surgeon's assistant would. Then
//! SIGINT to the devices, which measure the cut; and the same plan is cut on the simulated
//! backend (`tka-sim cut --registration`, the same registration): the two cuts must agree to
//! what the timing can explain.
//!
//! No tight wall-clock bound: the run takes about 35 s; the limits are minutes.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use controller::telemetry::LogLine;
use rustix::process::{Pid, Signal, kill_process};
use sim::run::cut::PlaneLine;
use sim::run::devices::{DevicesInfo, DevicesReport};
use tests::process::{Running, Scene, json};
use tests::reports::{CutReport, RunStats};

const PLAN: &str = "data/plans/tibia_short.toml";

/// The stops a loaded machine causes by stalling a thread (the causes as the log writes them):
/// a link's host watchdog or the servo's own (`{"fault":"robot"}`, `{"fault":"force_sensor"}`),
/// a missed 10 ms deadline, a streak of late cycles, a stale joint measurement, wrench or
/// hardware input report (the last counts as the e-stop pressed and the enabling device let go).
const TIMING_STOPS: [&str; 9] = [
    "\"robot\"",
    "\"force_sensor\"",
    "timing_invalid",
    "overrun_streak",
    "measurement_stale",
    "wrench_stale",
    "\"estop\"",
    "enabling_released",
    "registration_stale",
];
/// With the servo controller's thread starved too, the measured arm falls behind the released
/// path (`tracking_error`), or the first cycle after a stall finds the hold setpoint far from the
/// arm (`setpoint_jump`); both are accepted only in a run that overran deadlines.
const STARVED_STOPS: [&str; 2] = ["tracking_error", "setpoint_jump"];

/// The transitions of a telemetry log so far: (t_s, from, to, cause). A line being written
/// may be incomplete: it is skipped.
fn transitions(path: &Path) -> Vec<(f64, String, String, String)> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter(|l| l.contains("\"kind\":\"transition\""))
        .filter_map(LogLine::parse)
        .filter_map(|v| match v {
            LogLine::Transition {
                t_s,
                from,
                to,
                cause,
            } => Some((t_s, from, to, cause.to_string())),
            _ => None,
        })
        .collect()
}

/// A plane's figure that must be there (`None` only for a plane that was not measured).
fn f(v: Option<f64>, k: &str, plane: &PlaneLine) -> f64 {
    v.unwrap_or_else(|| panic!("no number {k} in {plane:?}"))
}

#[test]
fn the_production_controller_cuts_the_tibia_over_the_serial_links_as_the_simulator_does() {
    let tag = "serial-rehearsal";
    let _ = std::fs::remove_dir_all(tests::scratch_dir(tag));
    let s = Scene::new(tag);

    let mut devices = s.command("tka-sim", "devices");
    devices
        .args([
            "devices",
            "--plan",
            PLAN,
            "--seed",
            "1",
            "--no-images",
            "--out",
        ])
        .arg(s.file("devices"));
    let mut devices = Running(devices.spawn().unwrap());
    let t0 = Instant::now();
    while !s.file("devices/devices.json").is_file() {
        assert!(devices.exited().is_none(), "tka-sim devices ended early");
        assert!(t0.elapsed() < Duration::from_secs(60), "no devices.json");
        std::thread::sleep(Duration::from_millis(50));
    }
    let info: DevicesInfo = json(&s.file("devices/devices.json"));
    let (ft, robot) = (info.ft_port, info.robot_port);

    let case = tests::repo_root().join("data/cases/tibia");
    let mut register = s.command("tka-register", "register");
    register
        .arg("register")
        .args(["--model", "data/bones/tibia.ply", "--data"])
        .arg(case.join("data.csv"))
        .arg("--model-landmarks")
        .arg(case.join("model_landmarks.csv"))
        .arg("--data-landmarks")
        .arg(case.join("data_landmarks.csv"))
        .arg("--out")
        .arg(s.file("registration.json"))
        .args(["--seed", "1", "--publish", "--bone", "tibia"]);
    let _register = Running(register.spawn().unwrap());

    let mut controller = s.command("tka-controller", "controller");
    controller
        .args(["run", "--plan", PLAN, "--backend", "serial"])
        .args(["--ft-port", &ft, "--robot-port", &robot])
        .args(["--no-stdin", "--until-done", "--log-every", "100"])
        .arg("--stats")
        .arg(s.file("stats.json"))
        .arg("--log")
        .arg(s.file("log.jsonl"));
    let mut controller = Running(controller.spawn().unwrap());

    // The operator. Power on once the controller answers; the enabling device at the robot.
    let t0 = Instant::now();
    loop {
        let (code, answer) = s.op("power on");
        if code == 0 {
            break;
        }
        assert!(controller.exited().is_none(), "tka-controller run ended");
        assert!(t0.elapsed() < Duration::from_secs(60), "power on: {answer}");
        std::thread::sleep(Duration::from_millis(100));
    }
    let (code, answer) = s.inject("enable hold");
    assert_eq!(code, 0, "enable hold: {answer}");
    // Software may not hold the enabling device for the surgeon on this backend.
    let (code, answer) = s.op("enable on");
    assert_eq!(code, 1, "enable on over software: {answer}");
    // Start when Ready; after a stop the machine's load caused, reset and resume.
    let mut recoveries = Vec::new();
    let status = loop {
        if let Some(st) = controller.exited() {
            break st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(240),
            "the job did not finish: {:?}",
            transitions(&s.file("log.jsonl"))
        );
        let t = transitions(&s.file("log.jsonl"));
        match t.last().map(|x| x.2.as_str()) {
            Some("idle") => {
                s.op("power on");
            }
            Some("ready") => {
                s.op("start");
            }
            Some("protective_stop") | Some("fault") => {
                let (code, _) = s.op("reset");
                if code == 0 {
                    recoveries.push(t.last().unwrap().3.clone());
                }
            }
            Some("paused") => {
                s.op("resume");
            }
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let err = std::fs::read_to_string(s.file("controller.err")).unwrap_or_default();
    let stats: RunStats = json(&s.file("stats.json"));
    // Every stop on the way must be one that a starved thread explains: a link's or the
    // servo's watchdog, a stale measurement or input, a late cycle. Anything else — a limit,
    // a force, the constraint — is a failure of the cut, not of the machine's load.
    let stops: Vec<String> = transitions(&s.file("log.jsonl"))
        .into_iter()
        .filter(|x| x.2 == "protective_stop" || x.2 == "fault")
        .map(|x| x.3)
        .collect();
    let overran = stats.overruns > 0;
    for cause in &stops {
        let starved = overran && STARVED_STOPS.iter().any(|c| cause.contains(c));
        assert!(
            starved || TIMING_STOPS.iter().any(|c| cause.contains(c)),
            "a stop not explained by timing: {cause}\n{err}"
        );
    }
    // Exit code 0, or 1 ("motion stopped") when the operator had to recover from such a stop.
    assert!(
        status.success() || (status.code() == Some(1) && !recoveries.is_empty()),
        "tka-controller run: {status}, recoveries {recoveries:?}\n{err}"
    );
    assert_eq!(stats.final_mode, "done", "{stats:?}");
    assert_eq!(stats.allocations_after_start, 0, "{stats:?}");
    assert!(
        stats.shutdown.as_ref().is_some_and(|s| s.confirmed_off),
        "{stats:?}"
    );

    // Ctrl-C to the devices: they measure the cut.
    assert_eq!(s.inject("enable release").0, 0);
    // Our own child, still running (not waited for yet).
    kill_process(Pid::from_child(&devices.0), Signal::INT).unwrap();
    let st = devices.wait_for(Duration::from_secs(60));
    let out = std::fs::read_to_string(s.file("devices.out")).unwrap_or_default();
    assert!(st.success(), "tka-sim devices: {st}\n{out}");
    let serial: DevicesReport = json(&s.file("devices/report.json"));

    // The same plan and registration on the simulated backend, on simulated time.
    let cut = Command::new(tests::workspace_exe("tka-sim").unwrap())
        .current_dir(tests::repo_root())
        .args([
            "cut",
            "--plan",
            PLAN,
            "--seed",
            "1",
            "--no-images",
            "--registration",
        ])
        .arg(s.file("registration.json"))
        .arg("--out")
        .arg(s.file("cut"))
        .output()
        .unwrap();
    assert!(
        cut.status.success(),
        "{}",
        String::from_utf8_lossy(&cut.stderr)
    );
    let sim: CutReport = json(&s.file("cut/report.json"));

    let (a, b) = (&serial.planes[0], &sim.planes[0]);
    let report = format!("serial {a:?}\nsim {b:?}\nrecoveries {recoveries:?}\ndevices:\n{out}");
    let pos = |p: &PlaneLine| f(p.eval.position_error_mm, "position_error_mm", p);
    let ori = |p: &PlaneLine| f(p.eval.orientation_error_deg, "orientation_error_deg", p);
    let flat = |p: &PlaneLine| f(p.eval.flatness_mm, "flatness_mm", p);
    let over = |p: &PlaneLine| p.eval.max_overcut_mm;
    let uncut = |p: &PlaneLine| f(p.eval.uncut_fraction, "uncut_fraction", p);
    // The plane over the serial links: within the domain's 1 mm / 1°, and not overcut.
    assert!(pos(a) < 1.0, "{report}");
    assert!(ori(a) < 1.0, "{report}");
    assert!(over(a) < 0.2, "{report}");
    // Bone was cut: the same share of the plane as on the simulated backend.
    assert!(uncut(a) < 0.7, "{report}");
    // The same trajectory through the same servo model: the cuts agree to a tenth of a
    // millimetre and degree. What differs is timing only — real time with late wake-ups and
    // a 1 ms servo state period against simulated time, and the stops a stall caused.
    type Figure<'a> = (&'a str, &'a dyn Fn(&PlaneLine) -> f64, f64);
    let figures: [Figure<'_>; 5] = [
        ("position_error_mm", &pos, 0.1),
        ("orientation_error_deg", &ori, 0.1),
        ("flatness_mm", &flat, 0.1),
        ("max_overcut_mm", &over, 0.1),
        ("uncut_fraction", &uncut, 0.05),
    ];
    for (k, get, tol) in figures {
        assert!(
            (get(a) - get(b)).abs() <= tol,
            "{k} differs by more than {tol}: {report}"
        );
    }
    let removed = serial.removed_mm3[0].1;
    let outside = serial.removed_outside_mm3[0].1;
    // About 180 mm³ of bone (two 2.4 mm layers over the patch the burr reaches).
    assert!(removed > 100.0, "{removed} mm³: {report}");
    assert!(outside < 0.02 * removed, "{report}");
    // Timing: the job's motion on the wall clock lasts as long as on simulated time (the
    // trajectory clock advances with each cycle's dt, late or not) unless a stop interrupted it.
    let t = transitions(&s.file("log.jsonl"));
    let start = t.iter().find(|x| x.2 == "executing").unwrap().0;
    let end = t.iter().find(|x| x.2 == "done").unwrap().0;
    let sim_s = sim.simulated_s;
    assert!(
        end - start > 0.9 * sim_s,
        "{} s against {sim_s} s: {report}",
        end - start
    );
    if recoveries.is_empty() {
        assert!(
            end - start < 1.2 * sim_s + 2.0,
            "{} s against {sim_s} s",
            end - start
        );
    }
    // Every setpoint reached the servo controller intact, and it never tripped its watchdog.
    let servo = serial.servo.as_ref().unwrap();
    assert!(servo.setpoints > 25_000, "{servo:?}");
    assert_eq!(servo.rx_errors, 0, "{servo:?}");
    if recoveries.is_empty() {
        assert_eq!(servo.watchdog_trips, 0, "{servo:?}");
    }
    eprintln!(
        "serial: {:.3} mm {:.3}° flat {:.3}; sim: {:.3} mm {:.3}° flat {:.3}; motion {:.1} s (sim {:.1} s); recoveries {:?}",
        pos(a),
        ori(a),
        flat(a),
        pos(b),
        ori(b),
        flat(b),
        end - start,
        sim_s,
        recoveries
    );
}
