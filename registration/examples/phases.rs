//! Where the protocol's time goes, phase by phase, on the bundled models and digitizations
//! (`data/bones/{femur,tibia}.{ply,stl}`, `data/cases/{bone}/`, 100 and 200 points): the median
//! of `Registration::timing` over repeated runs, in ms of wall time. The criterion bench
//! (`cargo bench -p registration --bench files`) is the measurement of record; this is the
//! profile behind it.
//!
//! `cargo run --release -p registration --example phases [RUNS]`

// An example may unwrap: a failure here is a broken example, not input from outside.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use registration::io::{read_model, read_points};
use registration::protocol::{Init, Options, Timing, register};
use registration::surface::{Matching, Surface};
use std::path::Path;

/// The calling thread's CPU time, seconds (what a loaded machine's neighbours do not inflate).
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant Linux supports.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let runs: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(30);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    println!(
        "{:<24} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6}  iterations restarts",
        "case (ms, median)", "prereg", "icp", "restar", "outl", "envel", "diagn", "total", "cpu"
    );
    for bone in ["femur", "tibia"] {
        for ext in ["ply", "stl"] {
            let model = read_model(&root.join(format!("data/bones/{bone}.{ext}"))).unwrap();
            let surface = Surface::new(&model).unwrap();
            let build: Vec<f64> = (0..runs)
                .map(|_| {
                    let c0 = thread_cpu_s();
                    std::hint::black_box(Surface::new(&model).unwrap());
                    (thread_cpu_s() - c0) * 1e3
                })
                .collect();
            println!(
                "{bone}.{ext}: surface {:.2} ms (CPU, median)",
                median(build)
            );
            let case = root.join("data/cases").join(bone);
            let all = read_points(&case.join("data.csv")).unwrap();
            let init = Init::Landmarks {
                model: read_points(&case.join("model_landmarks.csv")).unwrap(),
                data: read_points(&case.join("data_landmarks.csv")).unwrap(),
            };
            let mut opts = Options::default();
            if surface.has_mesh() {
                opts.icp.matching = Matching::Triangles;
            }
            for points in [100, 200] {
                let data = &all[..points.min(all.len())];
                let mut t: Vec<Timing> = Vec::new();
                let mut cpu = Vec::new();
                let mut last = None;
                for _ in 0..runs {
                    let c0 = thread_cpu_s();
                    let r = register(&surface, data, &init, &opts).unwrap();
                    cpu.push((thread_cpu_s() - c0) * 1e3);
                    t.push(r.timing);
                    last = Some(r);
                }
                let r = last.unwrap();
                let m = |f: fn(&Timing) -> f64| median(t.iter().map(|x| f(x) * 1e3).collect());
                println!(
                    "{:<24} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.2}  {:>10} {:>8}",
                    format!("{bone}.{ext}, {points}"),
                    m(|x| x.preregistration),
                    m(|x| x.icp),
                    m(|x| x.restarts),
                    m(|x| x.outliers),
                    m(|x| x.envelope),
                    m(|x| x.diagnostics),
                    m(|x| x.total),
                    median(cpu),
                    r.iterations,
                    r.restarts
                );
            }
        }
    }
}
