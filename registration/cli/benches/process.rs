//! What a user waits for, as the user gets it (issue 14): `tka-register register` run as its
//! own process, once per registration, on the bundled models (`data/bones/{femur,tibia}.{ply,stl}`
//! and the same prepared by `tka-register prepare`) and digitizations (`data/cases/{bone}/`,
//! 200 points and their first 100). The figure is the result's own `timing_ms.total` (load,
//! surface, protocol, diagnostics: from the command's start to its report), so process start-up
//! and writing the result do not count, but everything a fresh process pays does: its pages
//! faulted in for the first time (~3.5 µs each on this VM), cold caches. The in-process bench
//! (`cargo bench -p registration --bench files`) repeats the library calls in one warm process
//! and reads 1.5–2× lower on the meshes. After each case the median of every `timing_ms` phase
//! is printed.
//!
//! `cargo bench -p tka-register-cli --bench process`

// Benchmarks may unwrap: a failure is a broken benchmark, not input from outside.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, SamplingMode, criterion_group, criterion_main};
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_tka-register");
const PHASES: [&str; 8] = [
    "load",
    "surface",
    "icp",
    "restarts",
    "outliers",
    "envelope",
    "diagnostics",
    "total",
];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs `cmd` (a `tka-register` command line) to its successful end, its output discarded.
fn run(cmd: &mut Command) {
    let status = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success(), "{cmd:?}: {status}");
}

/// One registration in a fresh process: its `timing_ms`, in the order of [`PHASES`].
fn register_once(model: &Path, data: &Path, case: &Path, out: &Path) -> [f64; 8] {
    run(Command::new(BIN)
        .args(["register", "--model"])
        .arg(model)
        .arg("--data")
        .arg(data)
        .arg("--model-landmarks")
        .arg(case.join("model_landmarks.csv"))
        .arg("--data-landmarks")
        .arg(case.join("data_landmarks.csv"))
        .arg("--out")
        .arg(out));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
    PHASES.map(|p| json["timing_ms"][p].as_f64().unwrap())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn process(c: &mut Criterion) {
    let scratch = tempfile::tempdir().unwrap();
    let mut g = c.benchmark_group("one process per registration");
    g.sampling_mode(SamplingMode::Flat);
    g.sample_size(15);
    g.measurement_time(Duration::from_secs(3));
    g.warm_up_time(Duration::from_millis(500));
    for bone in ["femur", "tibia"] {
        let case = root().join("data/cases").join(bone);
        let all = case.join("data.csv");
        let first_100 = scratch.path().join(format!("{bone}_100.csv"));
        let text = std::fs::read_to_string(&all).unwrap();
        let head: Vec<&str> = text.lines().take(101).collect();
        std::fs::write(&first_100, head.join("\n") + "\n").unwrap();
        let stl = root().join(format!("data/bones/{bone}.stl"));
        let prepared = scratch.path().join(format!("{bone}.tkam"));
        run(Command::new(BIN)
            .args(["prepare", "--model"])
            .arg(&stl)
            .arg("--out")
            .arg(&prepared));
        let models = [root().join(format!("data/bones/{bone}.ply")), stl, prepared];
        for model in &models {
            for (points, data) in [(100, &first_100), (200, &all)] {
                let out = scratch.path().join("result.json");
                let runs = RefCell::new(Vec::new());
                let name = format!(
                    "{}, {points} points: total",
                    model.file_name().unwrap().to_string_lossy()
                );
                g.bench_function(&name, |b| {
                    b.iter_custom(|iters| {
                        (0..iters)
                            .map(|_| {
                                let t = register_once(model, data, &case, &out);
                                runs.borrow_mut().push(t);
                                Duration::from_secs_f64(t[7] * 1e-3)
                            })
                            .sum()
                    })
                });
                let runs = runs.into_inner();
                if runs.is_empty() {
                    continue; // filtered out on the command line
                }
                let line: Vec<String> = PHASES
                    .iter()
                    .enumerate()
                    .map(|(k, p)| format!("{p} {:.2}", median(runs.iter().map(|t| t[k]).collect())))
                    .collect();
                eprintln!(
                    "  {name}: medians of {} runs, ms: {}",
                    runs.len(),
                    line.join(", ")
                );
            }
        }
    }
    g.finish();
}

criterion_group!(benches, process);
criterion_main!(benches);
