//! `tka-controller plan` on the bundled example plans: the summary fields of passes.json (a
//! public contract), the drawings, a registration file, and a refused placement.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;
use std::process::Command;

use serde::Deserialize;

/// passes.json as this test reads it: the public summary fields it checks (serde ignores the
/// rest).
#[derive(Debug, Deserialize)]
struct Passes {
    robot_from_ct_mm: [[f64; 4]; 4],
    total_estimated_s: f64,
    planes: Vec<PlaneSummary>,
    segments: Vec<Segment>,
}

/// One plane of passes.json.
#[derive(Debug, Deserialize)]
struct PlaneSummary {
    name: String,
    layers_mm: Vec<f64>,
    path_length_mm: f64,
    estimated_s: f64,
}

/// One segment of passes.json.
#[derive(Debug, Deserialize)]
struct Segment {
    kind: String,
    from_mm: [f64; 3],
}

fn read_passes(path: &std::path::Path) -> Passes {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn repo(p: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join(p)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tka-cli-plan-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn plan(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tka-controller"))
        .arg("plan")
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn femur_plan_writes_the_summary_and_drawings() {
    let dir = tmp("femur");
    let out = dir.join("passes.json");
    let svg = dir.join("svg");
    let femur = repo("data/plans/femur.toml");
    let (code, stdout, stderr) = plan(&[
        "--plan",
        femur.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("total"), "{stdout}");
    let j = read_passes(&out);
    let names: Vec<&str> = j.planes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "distal",
            "anterior",
            "posterior",
            "anterior_chamfer",
            "posterior_chamfer"
        ]
    );
    let mut total = 0.0;
    for p in &j.planes {
        let layers = &p.layers_mm;
        assert!(
            !layers.is_empty() && layers.iter().all(|l| (2.0..=3.0).contains(l)),
            "{p:?}"
        );
        assert!(p.path_length_mm > 100.0);
        total += p.estimated_s;
        assert!(svg.join(format!("{}.svg", p.name)).exists());
    }
    assert!((total - j.total_estimated_s).abs() < 1e-6);
    let segs = &j.segments;
    assert!(segs.iter().any(|s| s.kind == "cut") && segs.iter().any(|s| s.kind == "plunge"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn tibia_plan_follows_the_registration_and_refuses_an_unreachable_one() {
    let dir = tmp("tibia");
    let tibia = repo("data/plans/tibia.toml");
    // A registration 2 cm off the default placement: still planned, in that frame.
    let reg = dir.join("R.json");
    let m = [
        [0.0, 0.5, -0.866025403784, 560.0],
        [-1.0, 0.0, 0.0, -340.0],
        [0.0, 0.866025403784, 0.5, 215.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    std::fs::write(
        &reg,
        serde_json::json!({ "data_from_model": m, "rms_mm": 0.3 }).to_string(),
    )
    .unwrap();
    let out = dir.join("passes.json");
    let (code, _, stderr) = plan(&[
        "--plan",
        tibia.to_str().unwrap(),
        "--registration",
        reg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    let j = read_passes(&out);
    assert_eq!(j.robot_from_ct_mm[0][3], 560.0);
    assert_eq!(j.planes[0].name, "tibial");
    // The first segment starts near the bone as registered (within 0.3 m of its origin).
    let from = j.segments[0].from_mm;
    let d =
        ((from[0] - 560.0).powi(2) + (from[1] + 340.0).powi(2) + (from[2] - 215.0).powi(2)).sqrt();
    assert!(d < 300.0, "{d}");
    // Out of reach: refused, naming the plane; nothing written.
    let far = [
        [0.0, 0.5, -0.866025403784, 1500.0],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, 0.866025403784, 0.5, 200.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    std::fs::write(
        &reg,
        serde_json::json!({ "data_from_model": far }).to_string(),
    )
    .unwrap();
    let out2 = dir.join("none.json");
    let (code, _, stderr) = plan(&[
        "--plan",
        tibia.to_str().unwrap(),
        "--registration",
        reg.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    assert!(stderr.contains("tibial"), "{stderr}");
    assert!(!out2.exists());
    // A non-rigid registration names the field.
    let mut bad = m;
    bad[0][0] = 0.5;
    std::fs::write(
        &reg,
        serde_json::json!({ "data_from_model": bad }).to_string(),
    )
    .unwrap();
    let (code, _, stderr) = plan(&[
        "--plan",
        tibia.to_str().unwrap(),
        "--registration",
        reg.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    assert!(stderr.contains("data_from_model"), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}
