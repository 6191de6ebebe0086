//! `tka-sim devices` in process (`sim::run::devices::run_devices`): the production drivers open
//! its ports by path; a fault script and the control socket reach the running devices (the
//! enabling device, the e-stop, a CRC burst, a stalled sensor); a refused command says why;
//! the stop writes report.json with the commands carried out.

// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use controller::hw::{ErrorCode, ForceSensor, HardwareInputs, RobotBackend};
use controller::rt::clock::monotonic_ns;
use controller::serial::{AtiConfig, Calibration, ServoConfig, ServoLink};
use sim::run::HardwareParams;
use sim::run::devices::{DevicesInfo, DevicesOptions, control, run_devices};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Reads the link every millisecond until `f` says yes; panics with `what` after 5 s.
fn until<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "{what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn scripted_and_socket_faults_reach_the_running_devices_and_the_report_lists_them() {
    let out = std::env::temp_dir().join(format!("tka-sim-devices-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let script = out.join("faults.txt");
    std::fs::write(
        &script,
        "# the assistant holds the enabling device\n0.2 enable hold\n",
    )
    .unwrap();
    let opts = DevicesOptions {
        plans: vec![repo().join("data/plans/tibia_short.toml")],
        seed: 1,
        hardware_file: repo().join("data/hardware/serial.toml"),
        hardware: HardwareParams::default(),
        out: out.join("devices"),
        script: Some(script),
        outputs: false,
        fifo_priority: None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let flag = Arc::clone(&stop);
    let devices = std::thread::spawn(move || {
        run_devices(&opts, &flag, |info| tx.send(info.clone()).unwrap()).unwrap()
    });
    let info = rx.recv_timeout(Duration::from_secs(60)).unwrap();
    // devices.json reads back as what the devices announced.
    let file: DevicesInfo =
        serde_json::from_str(&std::fs::read_to_string(out.join("devices/devices.json")).unwrap())
            .unwrap();
    assert_eq!(
        (&file.robot_port, &file.ft_port, &file.control, file.pid),
        (&info.robot_port, &info.ft_port, &info.control, info.pid)
    );

    // The production drivers, by path (watchdogs relaxed for a loaded test machine).
    let mut cfg = ServoConfig::new(info.robot_port.clone());
    cfg.state_timeout_ms = 200;
    let mut link = ServoLink::open(cfg).unwrap();
    let cal = Calibration {
        counts_per_n: 100.0,
        counts_per_nm: 1000.0,
        force_range_n: 130.0,
        torque_range_nm: 10.0,
    };
    let mut ft_cfg = AtiConfig::new(info.ft_port.clone(), cal);
    ft_cfg.timeout_ms = 50;
    let mut ft = controller::serial::AtiSensor::open(ft_cfg).unwrap();
    // The sensor feels the tool's weight (1.2 kg here, before any bias is taken).
    let w = until("an F/T sample", || ft.read(monotonic_ns()).ok().flatten());
    assert!(
        (w.sensor.force_n.norm() - 1.2 * 9.81).abs() < 3.0,
        "{:?}",
        w.sensor
    );

    let inputs = |estop_pressed, enabling_held| HardwareInputs {
        estop_pressed,
        enabling_held,
    };
    // The script holds the enabling device 0.2 s after the start.
    until("the script's `enable hold`", || {
        let _ = link.read(monotonic_ns());
        (link.hardware_inputs() == Some(inputs(false, true))).then_some(())
    });
    // The operator presses the e-stop through the socket.
    let a = control::send(&info.control, "estop press").unwrap();
    assert!(a.starts_with("ok: e-stop pressed"), "{a}");
    until("the e-stop pressed", || {
        let _ = link.read(monotonic_ns());
        (link.hardware_inputs() == Some(inputs(true, true))).then_some(())
    });
    // A burst of three corrupted states: the driver's CrcBurst.
    assert!(
        control::send(&info.control, "servo crc 3")
            .unwrap()
            .starts_with("ok")
    );
    let e = until("a CRC burst", || link.read(monotonic_ns()).err());
    assert_eq!(e.code(), "crc_burst", "{e}");
    // A stalled F/T controller: the sensor link's timeout.
    assert!(
        control::send(&info.control, "ft stall on")
            .unwrap()
            .starts_with("ok")
    );
    let e = until("an F/T timeout", || ft.read(monotonic_ns()).err());
    assert_eq!(e.code(), "timeout", "{e}");
    // Nonsense is refused, saying why; nothing is applied.
    let a = control::send(&info.control, "servo jump").unwrap();
    assert!(
        a.starts_with("error:") && a.contains("unknown command"),
        "{a}"
    );
    let status = control::send(&info.control, "status").unwrap();
    assert!(status.contains("\"estop_pressed\":true"), "{status}");

    stop.store(true, Ordering::Relaxed);
    let (report, files) = devices.join().unwrap();
    assert_eq!(files, [out.join("devices/report.json")]);
    let done: Vec<(&str, &str)> = report
        .injected
        .iter()
        .map(|i| (i.source.as_str(), i.command.as_str()))
        .collect();
    assert_eq!(
        done,
        [
            ("script:2", "enable hold"),
            ("socket", "estop press"),
            ("socket", "servo crc 3"),
            ("socket", "ft stall on"),
            ("socket", "status"),
        ][..4],
        "{done:?}"
    );
    // No bone was cut: the arm never moved.
    assert_eq!(report.removed_mm3[0].1, 0.0);
    assert!(report.servo.unwrap().states_sent > 100);
    // The socket is gone with the devices.
    assert!(!info.control.exists());
    let _ = std::fs::remove_dir_all(&out);
}
