//! `tka-controller run --backend serial` refuses a servo link whose host watchdog is longer
//! than the documented bound (20 ms), naming the file and the field, before opening a port.

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

#[test]
fn a_host_watchdog_over_20_ms_is_refused_naming_the_file_and_the_field() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = std::env::temp_dir().join(format!("tka-serial-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = std::fs::read_to_string(root.join("data/hardware/serial.toml")).unwrap();
    assert!(
        good.contains("state_timeout_ms = 10"),
        "the bundled file changed"
    );
    let run = |text: &str| {
        let file = dir.join("serial.toml");
        std::fs::write(&file, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_tka-controller"))
            .current_dir(&root)
            .args([
                "run",
                "--plan",
                "data/plans/tibia.toml",
                "--backend",
                "serial",
            ])
            .args([
                "--ft-port",
                "/nonexistent/ft",
                "--robot-port",
                "/nonexistent/robot",
            ])
            .args(["--no-stdin", "--no-realtime", "--duration", "0.1"])
            .arg("--hardware")
            .arg(&file)
            .output()
            .unwrap();
        (
            file,
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (file, code, err) = run(&good.replace("state_timeout_ms = 10", "state_timeout_ms = 25"));
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(&file.display().to_string())
            && err.contains("`state_timeout_ms`")
            && err.contains("at most 20 ms"),
        "{err}"
    );
    // At the bound, the file is taken: what fails next is opening the (absent) port.
    let (_, _, err) = run(&good.replace("state_timeout_ms = 10", "state_timeout_ms = 20"));
    assert!(!err.contains("state_timeout_ms"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `[bone_monitor]` is checked when the file loads (naming the file, the table and the field),
/// and `--bone-monitor-port` is refused off the serial backend rather than silently ignored.
#[test]
fn the_bone_monitor_table_is_checked_and_its_port_needs_the_serial_backend() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = std::env::temp_dir().join(format!("tka-monitor-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = std::fs::read_to_string(root.join("data/hardware/serial.toml")).unwrap();
    let run = |text: &str, backend: &str| {
        let file = dir.join("serial.toml");
        std::fs::write(&file, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_tka-controller"))
            .current_dir(&root)
            .args([
                "run",
                "--plan",
                "data/plans/tibia.toml",
                "--backend",
                backend,
            ])
            .args([
                "--ft-port",
                "/nonexistent/ft",
                "--robot-port",
                "/nonexistent/robot",
                "--bone-monitor-port",
                "/nonexistent/monitor",
            ])
            .args(["--no-stdin", "--no-realtime", "--duration", "0.1"])
            .arg("--hardware")
            .arg(&file)
            .output()
            .unwrap();
        (
            file,
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let bad = format!("{good}\n[bone_monitor]\nbones = [\"tibia\"]\nrate_hz = 50\n");
    let (file, code, err) = run(&bad, "serial");
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(&file.display().to_string())
            && err.contains("[bone_monitor]")
            && err.contains("`rate_hz`"),
        "{err}"
    );
    let (_, code, err) = run(&good, "sim");
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--bone-monitor-port needs --backend serial"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
