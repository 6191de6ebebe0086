//! `tka-controller report --log LOG.jsonl [--stats S.json] --out DIR`: the loop's own report
//! from its telemetry log (and its stats file): the mode timeline with the transitions'
//! causes, the lateness and compute histograms of the logged cycles, the measured force against
//! the gate's cutting limits and the burr-centre speed against its cutting and rapid limits, as
//! PNG plots and DIR/report.html. Built with the package's default `report` feature.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use controller::rt::Percentiles;
use serde::Deserialize;
use serde_json::Value;
use tka_report::html::{Page, Td};
use tka_report::plot::{Marker, Series, Span, curves, histogram, timeline};

/// Options of `tka-controller report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The telemetry log of a run (`tka-controller run --log`, `tka-sim surgery`'s
    /// OUT/telemetry.jsonl).
    #[arg(long)]
    log: PathBuf,
    /// The run's stats file (`tka-controller run --stats`), for the whole run's percentiles.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Output folder (report.html and the plots).
    #[arg(long)]
    out: PathBuf,
}

/// The fields of the stats file (STATS.json, `controller::app::session::SessionReport`) the
/// page shows; serde ignores the rest.
#[derive(Debug, Deserialize)]
struct StatsFile {
    cycles: u64,
    overruns: u64,
    allocations_after_start: u64,
    lateness_us: Percentiles,
    compute_us: Percentiles,
}

/// A line of the telemetry log (`controller::telemetry::Telemetry`), the fields the page plots:
/// every one optional, so that a partial or hand-made log draws what it has (a `null`, how a
/// non-finite number is written, reads as absent). `cause` stays JSON: it is drawn as its
/// structure (`gate_stop: force_limit`).
#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum Line {
    Transition {
        t_s: Option<f64>,
        from: Option<String>,
        to: Option<String>,
        #[serde(default)]
        cause: Value,
    },
    Cycle {
        t_s: Option<f64>,
        lateness_us: Option<f64>,
        compute_us: Option<f64>,
        force_n: Option<[Option<f64>; 3]>,
        tcp_robot_m: Option<[Option<f64>; 3]>,
    },
    /// Notes and refusals: their time only (the timeline ends at the last record).
    Note { t_s: Option<f64> },
    /// See `Note`.
    Refused { t_s: Option<f64> },
    #[serde(other)]
    Other,
}

impl Line {
    fn t_s(&self) -> Option<f64> {
        match self {
            Line::Transition { t_s, .. }
            | Line::Cycle { t_s, .. }
            | Line::Note { t_s }
            | Line::Refused { t_s } => *t_s,
            Line::Other => None,
        }
    }
}

/// What the log holds, in plotting units.
#[derive(Debug, Default)]
struct Log {
    spans: Vec<Span>,
    causes: Vec<(f64, String)>,
    lateness_us: Vec<f64>,
    compute_us: Vec<f64>,
    force: Vec<(f64, f64)>,
    speed: Vec<(f64, f64)>,
    end_s: f64,
}

fn cause_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Object(m) => m
            .iter()
            .map(|(k, v)| format!("{k}: {}", cause_text(v)))
            .collect::<Vec<_>>()
            .join(", "),
        other => other.to_string(),
    }
}

fn parse(path: &Path, text: &str) -> Result<Log, String> {
    let mut log = Log::default();
    let mut mode: Option<(f64, String)> = None;
    let mut last_tcp: Option<(f64, [f64; 3])> = None;
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: Line =
            serde_json::from_str(line).map_err(|e| format!("{}:{}: {e}", path.display(), n + 1))?;
        let t = v.t_s().unwrap_or(log.end_s);
        log.end_s = log.end_s.max(t);
        match v {
            Line::Transition {
                from, to, cause, ..
            } => {
                let to = to.unwrap_or_else(|| "?".into());
                let from = from.unwrap_or_else(|| "?".into());
                if let Some((t0, m)) = mode.take() {
                    log.spans.push(Span {
                        from_s: t0,
                        to_s: t,
                        state: m,
                    });
                } else if from != "?" {
                    log.spans.push(Span {
                        from_s: 0.0,
                        to_s: t,
                        state: from.clone(),
                    });
                }
                log.causes
                    .push((t, format!("{from} → {to} ({})", cause_text(&cause))));
                mode = Some((t, to));
            }
            Line::Cycle {
                lateness_us,
                compute_us,
                force_n,
                tcp_robot_m,
                ..
            } => {
                log.lateness_us.extend(lateness_us);
                log.compute_us.extend(compute_us);
                if let Some([Some(f0), Some(f1), Some(f2)]) = force_n {
                    log.force.push((t, (f0 * f0 + f1 * f1 + f2 * f2).sqrt()));
                }
                if let Some([Some(p0), Some(p1), Some(p2)]) = tcp_robot_m {
                    let p = [p0, p1, p2];
                    if let Some((t0, q)) = last_tcp
                        && t > t0
                    {
                        let d =
                            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                                .sqrt();
                        log.speed.push((t, 1e3 * d / (t - t0)));
                    }
                    last_tcp = Some((t, p));
                }
            }
            Line::Note { .. } | Line::Refused { .. } | Line::Other => {}
        }
    }
    if let Some((t0, m)) = mode {
        log.spans.push(Span {
            from_s: t0,
            to_s: log.end_s.max(t0),
            state: m,
        });
    }
    Ok(log)
}

fn save(
    dir: &Path,
    name: &str,
    img: Result<tka_report::image::Rgb, tka_report::Error>,
) -> Result<String, String> {
    let path = dir.join(name);
    let bytes = img
        .and_then(|i| i.to_png(name, ""))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    tka_report::image::write_atomic(&path, &bytes).map_err(|e| e.to_string())?;
    Ok(name.to_owned())
}

fn write(a: &ReportArgs) -> Result<PathBuf, String> {
    let text = std::fs::read_to_string(&a.log).map_err(|e| format!("{}: {e}", a.log.display()))?;
    let log = parse(&a.log, &text)?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let gate = safety::GateConfig::default();
    let mut page = Page::new(&format!("Controller run: {}", a.log.display()));
    page.p(&format!(
        "{:.1} s of loop time, {} transitions, {} logged cycles (the log samples one cycle in N; \
         the stats file has every cycle's percentiles).",
        log.end_s,
        log.causes.len(),
        log.compute_us.len()
    ));
    let mut figures = Vec::new();
    if !log.spans.is_empty() {
        figures.push((
            save(
                &a.out,
                "modes.png",
                timeline("modes over time", &log.spans, &log.causes),
            )?,
            "modes over time, transitions numbered with their causes",
        ));
    }
    if !log.lateness_us.is_empty() {
        figures.push((
            save(
                &a.out,
                "lateness.png",
                histogram(
                    "wake-up lateness of the logged cycles",
                    "lateness (µs)",
                    &log.lateness_us,
                    40,
                    &[],
                ),
            )?,
            "wake-up lateness",
        ));
        figures.push((
            save(
                &a.out,
                "compute.png",
                histogram(
                    "compute time of the logged cycles",
                    "compute (µs)",
                    &log.compute_us,
                    40,
                    &[Marker {
                        at: 1e6 / 1000.0,
                        label: "1 ms period".into(),
                    }],
                ),
            )?,
            "compute time per cycle against the 1 ms period",
        ));
    }
    if !log.force.is_empty() {
        figures.push((
            save(
                &a.out,
                "force.png",
                curves(
                    "measured force at the wrist sensor",
                    "time (s)",
                    "|force| (N)",
                    &[Series {
                        label: "|F| measured".into(),
                        points: log.force.clone(),
                    }],
                    &[
                        Marker {
                            at: gate.force.cutting_slowdown_n,
                            label: "cutting: feed slows".into(),
                        },
                        Marker {
                            at: gate.force.cutting_stop_n,
                            label: "cutting: protective stop".into(),
                        },
                    ],
                ),
            )?,
            "measured force against the gate's cutting limits",
        ));
    }
    if !log.speed.is_empty() {
        figures.push((
            save(
                &a.out,
                "speed.png",
                curves(
                    "burr-centre speed between logged cycles",
                    "time (s)",
                    "speed (mm/s)",
                    &[Series {
                        label: "mean speed between samples".into(),
                        points: log.speed.clone(),
                    }],
                    &[
                        Marker {
                            at: 1e3 * gate.tcp_speed.cutting_m_s,
                            label: "cutting limit".into(),
                        },
                        Marker {
                            at: 1e3 * gate.tcp_speed.rapid_m_s,
                            label: "rapid limit".into(),
                        },
                    ],
                ),
            )?,
            "burr-centre speed against the gate's limits (the default gate configuration)",
        ));
    }
    if let Some(stats) = &a.stats {
        let s = std::fs::read_to_string(stats).map_err(|e| format!("{}: {e}", stats.display()))?;
        let v: StatsFile =
            serde_json::from_str(&s).map_err(|e| format!("{}: {e}", stats.display()))?;
        page.h2("Timing of every cycle (stats file)");
        let row = |name: &str, p: &Percentiles| {
            let mut r = vec![Td::Text(name.into())];
            for q in [p.p50, p.p99, p.p999, p.max] {
                r.push(Td::num(Some(q), 1));
            }
            r
        };
        page.table(
            &["µs", "p50", "p99", "p99.9", "max"],
            &[
                row("wake-up lateness", &v.lateness_us),
                row("compute", &v.compute_us),
            ],
        );
        page.p(&format!(
            "cycles {}, deadlines missed {}, allocations after start {}",
            v.cycles, v.overruns, v.allocations_after_start
        ));
    }
    page.h2("Transitions");
    let rows: Vec<Vec<Td>> = log
        .causes
        .iter()
        .enumerate()
        .map(|(k, (t, c))| {
            vec![
                Td::Num((k + 1).to_string()),
                Td::num(Some(*t), 3),
                Td::Text(c.clone()),
            ]
        })
        .collect();
    page.table(&["#", "t s", "transition (cause)"], &rows);
    page.h2("Plots");
    for (file, caption) in &figures {
        page.figure(file, caption, Some(760));
    }
    let path = a.out.join("report.html");
    tka_report::image::write_atomic(&path, page.finish().as_bytes()).map_err(|e| e.to_string())?;
    Ok(path)
}

/// Runs the command.
pub fn run(a: &ReportArgs) -> ExitCode {
    match write(a) {
        Ok(path) => {
            println!("report: {}", path.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("tka-controller report: {e}");
            ExitCode::FAILURE
        }
    }
}
