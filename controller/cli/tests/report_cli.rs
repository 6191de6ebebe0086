//! `tka-controller report`: from a small telemetry log (the format `tka-controller run --log`
//! writes) and a stats file, the page and its plots; every image and link the page names
//! exists.
#![cfg(feature = "report")]
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test: a failed unwrap is a failed run

use std::process::Command;

fn log_text() -> String {
    let mut lines = vec![
        r#"{"kind":"transition","t_s":0.002,"from":"boot","to":"idle","cause":"startup_complete"}"#.to_owned(),
        r#"{"kind":"transition","t_s":1.0,"from":"idle","to":"executing","cause":{"operator":"start"}}"#.to_owned(),
    ];
    for k in 0..200 {
        let t = 1.0 + 0.01 * f64::from(k);
        let x = 0.4 + 0.0002 * f64::from(k); // 20 mm/s
        lines.push(format!(
            r#"{{"kind":"cycle","cycle":{k},"t_s":{t},"mode":"executing","tcp_robot_m":[{x},0.0,0.4],"force_n":[3.0,4.0,0.0],"lateness_us":{},"compute_us":{}}}"#,
            k % 7,
            5 + k % 11
        ));
    }
    lines.push(
        r#"{"kind":"transition","t_s":3.0,"from":"executing","to":"protective_stop","cause":{"gate_stop":"force_limit"}}"#
            .to_owned(),
    );
    lines.join("\n") + "\n"
}

#[test]
fn the_report_draws_every_plot_and_its_page_refers_only_to_files_that_exist() {
    let dir = std::env::temp_dir().join(format!("tka-controller-report-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("telemetry.jsonl");
    std::fs::write(&log, log_text()).unwrap();
    let stats = dir.join("stats.json");
    std::fs::write(
        &stats,
        r#"{"cycles":2000,"overruns":0,"allocations_after_start":0,
            "lateness_us":{"p50":1.0,"p99":5.0,"p999":6.0,"max":7.0},
            "compute_us":{"p50":6.0,"p99":11.0,"p999":15.0,"max":16.0}}"#,
    )
    .unwrap();
    let out = dir.join("report");
    let st = Command::new(env!("CARGO_BIN_EXE_tka-controller"))
        .args(["report", "--log"])
        .arg(&log)
        .arg("--stats")
        .arg(&stats)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let refs = tka_report::html::references(&html);
    for name in [
        "modes.png",
        "lateness.png",
        "compute.png",
        "force.png",
        "speed.png",
    ] {
        assert!(refs.iter().any(|r| r == name), "{name} not in {refs:?}");
    }
    for r in &refs {
        assert!(out.join(r).is_file(), "{r} does not exist");
    }
    // The causes are in the page, the stop's among them.
    assert!(html.contains("gate_stop: force_limit"), "{html}");
    assert!(!html.contains("<script"));
    // A broken log names its file and line.
    std::fs::write(&log, "{\"kind\":\"cycle\"\nnot json\n").unwrap();
    let st = Command::new(env!("CARGO_BIN_EXE_tka-controller"))
        .args(["report", "--log"])
        .arg(&log)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!st.status.success());
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(err.contains("telemetry.jsonl:1"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
