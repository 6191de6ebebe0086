//! `basin.json` and the tables `tka-sim basin` prints: success rate against the start angle
//! per method (and per bone, point count and offset), the wrong-minimum detector's confusion
//! table, and the time per registration; the success rate drawn against the start angle
//! (`basin_success.png`) and a page with it and the tables (`basin.html`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use registration::stats::percentile;
use serde::Serialize;

use super::cases::{CASES_FORMAT, CaseSet};
use super::run::Outcome;
use crate::error::Error;

/// `format` of `basin.json`.
pub const RESULTS_FORMAT: &str = "tka-basin-results/1";

/// The detector's confusion table of one method.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Confusion {
    /// Within 1°/1 mm and marked valid.
    pub success_valid: usize,
    /// Within, but marked invalid (a false alarm).
    pub success_invalid: usize,
    /// Beyond 1°/1 mm but marked valid (a miss: the dangerous cell).
    pub failure_valid: usize,
    /// Beyond, and marked invalid.
    pub failure_invalid: usize,
}

impl Confusion {
    /// Of the runs beyond 1°/1 mm, the share marked invalid (1 when there are none).
    pub fn failures_caught(&self) -> f64 {
        let n = self.failure_valid + self.failure_invalid;
        if n == 0 {
            1.0
        } else {
            self.failure_invalid as f64 / n as f64
        }
    }

    /// Of the runs within, the share marked invalid.
    pub fn false_alarms(&self) -> f64 {
        let n = self.success_valid + self.success_invalid;
        if n == 0 {
            0.0
        } else {
            self.success_invalid as f64 / n as f64
        }
    }
}

/// Per method: the success rate at each angle (all cases), the confusion table, times.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodSummary {
    /// The method.
    pub method: String,
    /// Start angle (as text, degrees) → success rate.
    pub success_by_angle: BTreeMap<String, f64>,
    /// Runs.
    pub runs: usize,
    /// Detector.
    pub confusion: Confusion,
    /// Median time per registration, ms.
    pub median_ms: f64,
    /// 95th percentile, ms.
    pub p95_ms: f64,
}

struct Row<'a> {
    outcome: &'a Outcome,
    bone: &'static str,
    points: usize,
    angle: f64,
    offset: f64,
}

fn rows<'a>(set: &CaseSet, outcomes: &'a [Outcome]) -> Vec<Row<'a>> {
    let by_id: BTreeMap<&str, &super::cases::Case> =
        set.cases.iter().map(|c| (c.id.as_str(), c)).collect();
    outcomes
        .iter()
        .filter_map(|o| {
            let c = by_id.get(o.case.as_str())?;
            let ds = &set.data_sets[c.data_set];
            Some(Row {
                outcome: o,
                bone: ds.bone.name(),
                points: ds.points_m.len(),
                angle: c.angle_deg,
                offset: c.offset_mm,
            })
        })
        .collect()
}

fn rate(rows: &[&Row<'_>]) -> f64 {
    if rows.is_empty() {
        return f64::NAN;
    }
    rows.iter().filter(|r| r.outcome.success).count() as f64 / rows.len() as f64
}

/// The summaries, one per method in order of appearance.
pub fn summarise(set: &CaseSet, outcomes: &[Outcome]) -> Vec<MethodSummary> {
    let rows = rows(set, outcomes);
    let mut methods: Vec<&str> = Vec::new();
    for r in &rows {
        if !methods.contains(&r.outcome.method.as_str()) {
            methods.push(&r.outcome.method);
        }
    }
    let angles = angles(set);
    methods
        .iter()
        .map(|m| {
            let mine: Vec<&Row<'_>> = rows.iter().filter(|r| r.outcome.method == *m).collect();
            let mut confusion = Confusion::default();
            for r in &mine {
                match (r.outcome.success, r.outcome.valid) {
                    (true, true) => confusion.success_valid += 1,
                    (true, false) => confusion.success_invalid += 1,
                    (false, true) => confusion.failure_valid += 1,
                    (false, false) => confusion.failure_invalid += 1,
                }
            }
            let times: Vec<f64> = mine.iter().map(|r| r.outcome.time_ms).collect();
            MethodSummary {
                method: m.to_string(),
                success_by_angle: angles
                    .iter()
                    .map(|&a| {
                        let at: Vec<&Row<'_>> =
                            mine.iter().copied().filter(|r| r.angle == a).collect();
                        (format!("{a}"), rate(&at))
                    })
                    .collect(),
                runs: mine.len(),
                confusion,
                median_ms: percentile(times.clone(), 0.5),
                p95_ms: percentile(times, 0.95),
            }
        })
        .collect()
}

fn angles(set: &CaseSet) -> Vec<f64> {
    let mut a: Vec<f64> = set.cases.iter().map(|c| c.angle_deg).collect();
    a.sort_by(f64::total_cmp);
    a.dedup();
    a
}

/// The printed tables (markdown).
pub fn tables(set: &CaseSet, outcomes: &[Outcome], summaries: &[MethodSummary]) -> String {
    let mut s = String::new();
    let angles = angles(set);
    let head = |s: &mut String, first: &str| {
        let _ = write!(s, "| {first} |");
        for a in &angles {
            let _ = write!(s, " {a}° |");
        }
        let _ = writeln!(s);
        let _ = write!(s, "|---|");
        for _ in &angles {
            let _ = write!(s, "---|");
        }
        let _ = writeln!(s);
    };
    let _ = writeln!(
        s,
        "Success rate (within 1° and 1 mm) against the start angle:\n"
    );
    head(&mut s, "method");
    for m in summaries {
        let _ = write!(s, "| {} |", m.method);
        for a in &angles {
            let v = m.success_by_angle.get(&format!("{a}")).copied();
            let _ = write!(s, " {:.0}% |", v.unwrap_or(f64::NAN) * 100.0);
        }
        let _ = writeln!(s);
    }
    let rows = rows(set, outcomes);
    let mut groups: Vec<(String, &'static str, usize, f64)> = Vec::new();
    for r in &rows {
        let g = (r.outcome.method.clone(), r.bone, r.points, r.offset);
        if !groups.contains(&g) {
            groups.push(g);
        }
    }
    let _ = writeln!(s, "\nBy bone, points and start offset:\n");
    head(&mut s, "method, bone, points, offset");
    for (m, bone, points, offset) in &groups {
        let _ = write!(s, "| {m}, {bone}, {points}, {offset} mm |");
        for a in &angles {
            let at: Vec<&Row<'_>> = rows
                .iter()
                .filter(|r| {
                    &r.outcome.method == m
                        && r.bone == *bone
                        && r.points == *points
                        && r.offset == *offset
                        && r.angle == *a
                })
                .collect();
            let _ = write!(s, " {:.0}% |", rate(&at) * 100.0);
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(
        s,
        "\nThe verdict (`valid`) against the truth:\n\n| method | runs | within, valid | within, invalid | beyond, valid | beyond, invalid | beyond marked invalid | within marked invalid | median ms | p95 ms |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for m in summaries {
        let c = &m.confusion;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.1}% | {:.1}% | {:.2} | {:.2} |",
            m.method,
            m.runs,
            c.success_valid,
            c.success_invalid,
            c.failure_valid,
            c.failure_invalid,
            c.failures_caught() * 100.0,
            c.false_alarms() * 100.0,
            m.median_ms,
            m.p95_ms
        );
    }
    s
}

#[derive(Serialize)]
struct ResultsJson<'a> {
    format: &'static str,
    cases_format: &'static str,
    cases: &'a str,
    summaries: &'a [MethodSummary],
    results: &'a [Outcome],
}

/// The page's file name in the output folder.
pub const BASIN_HTML: &str = "basin.html";
/// The success rate against the start angle, in the output folder.
pub const BASIN_PNG: &str = "basin_success.png";

/// The goal of the experiment: at least 95% within 1°/1 mm at every start angle up to 30°.
pub const GOAL_RATE: f64 = 0.95;

/// Per method, its success rate (%) at each start angle (°), in the angles' order.
pub fn success_curves(summaries: &[MethodSummary]) -> Vec<tka_report::plot::Series> {
    summaries
        .iter()
        .map(|m| {
            let mut points: Vec<(f64, f64)> = m
                .success_by_angle
                .iter()
                .filter_map(|(a, r)| Some((a.parse::<f64>().ok()?, 100.0 * r)))
                .filter(|(_, r)| r.is_finite())
                .collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            tka_report::plot::Series {
                label: m.method.clone(),
                points,
            }
        })
        .collect()
}

/// Writes `dir/basin_success.png` and `dir/basin.html` (the plot, the success and verdict
/// tables, links to the JSON and the cases); returns the page's path.
pub fn write_page(dir: &Path, summaries: &[MethodSummary]) -> Result<std::path::PathBuf, Error> {
    use tka_report::html::{Page, Td};
    let mut page = Page::new("Registration from far starts: the basin experiment");
    page.p(
        "Success: the registration ends within 1° and 1 mm of the truth. Starts are drawn at \
         each angle and offset from the true pose (docs/registration.md, \"Far starts\").",
    );
    let mut links = Vec::new();
    for (f, text) in [
        ("basin.json", "basin.json (every run)"),
        ("basin.md", "basin.md (every table)"),
        ("cases.json", "cases.json (the cases, for other programs)"),
    ] {
        if dir.join(f).is_file() {
            links.push((f.to_owned(), text.to_owned()));
        }
    }
    if !links.is_empty() {
        page.links(&links);
    }
    let curves = success_curves(summaries);
    if curves.iter().any(|c| !c.points.is_empty()) {
        let img = tka_report::plot::curves(
            "success rate against the start angle",
            "start angle from the truth (°)",
            "within 1° and 1 mm (%)",
            &curves,
            &[tka_report::plot::Marker {
                at: 100.0 * GOAL_RATE,
                label: format!("goal {:.0}% (up to 30°)", 100.0 * GOAL_RATE),
            }],
        );
        let path = dir.join(BASIN_PNG);
        let bytes = img
            .and_then(|i| i.to_png(BASIN_PNG, "success rate against the start angle"))
            .map_err(|e| Error::Setup(format!("{}: {e}", path.display())))?;
        std::fs::write(&path, bytes).map_err(|e| Error::io(&path, e))?;
        page.figure(
            BASIN_PNG,
            "success rate against the start angle, per restart scheme",
            Some(700),
        );
    }
    let angles: Vec<String> = summaries
        .first()
        .map(|m| {
            let mut a: Vec<(f64, String)> = m
                .success_by_angle
                .keys()
                .filter_map(|k| Some((k.parse::<f64>().ok()?, k.clone())))
                .collect();
            a.sort_by(|x, y| x.0.total_cmp(&y.0));
            a.into_iter().map(|(_, k)| k).collect()
        })
        .unwrap_or_default();
    let header: Vec<String> = std::iter::once("method".to_owned())
        .chain(angles.iter().map(|a| format!("{a}°")))
        .collect();
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let rows: Vec<Vec<Td>> = summaries
        .iter()
        .map(|m| {
            std::iter::once(Td::Text(m.method.clone()))
                .chain(angles.iter().map(|a| {
                    let r = m.success_by_angle.get(a).copied().unwrap_or(f64::NAN);
                    let within_goal_range = a.parse::<f64>().is_ok_and(|a| a <= 30.0);
                    let text = format!("{:.0}%", 100.0 * r);
                    if within_goal_range {
                        Td::Verdict(r >= GOAL_RATE, text)
                    } else {
                        Td::Num(text)
                    }
                }))
                .collect()
        })
        .collect();
    page.h2("Success rate against the start angle");
    page.table(&header, &rows);
    page.h2("The verdict against the truth");
    let rows: Vec<Vec<Td>> = summaries
        .iter()
        .map(|m| {
            let c = &m.confusion;
            vec![
                Td::Text(m.method.clone()),
                Td::Num(m.runs.to_string()),
                Td::Num(c.success_valid.to_string()),
                Td::Num(c.success_invalid.to_string()),
                Td::Verdict(c.failure_valid == 0, c.failure_valid.to_string()),
                Td::Num(c.failure_invalid.to_string()),
                Td::num(Some(m.median_ms), 2),
                Td::num(Some(m.p95_ms), 2),
            ]
        })
        .collect();
    page.table(
        &[
            "method",
            "runs",
            "within, valid",
            "within, invalid",
            "beyond, valid (missed)",
            "beyond, invalid",
            "median ms",
            "p95 ms",
        ],
        &rows,
    );
    let path = dir.join(BASIN_HTML);
    std::fs::write(&path, page.finish()).map_err(|e| Error::io(&path, e))?;
    Ok(path)
}

/// Writes `dir/basin.json` and `dir/basin.md`, then the plot and the page ([`write_page`]).
pub fn write_results(
    dir: &Path,
    outcomes: &[Outcome],
    summaries: &[MethodSummary],
    tables: &str,
) -> Result<(), Error> {
    let json = ResultsJson {
        format: RESULTS_FORMAT,
        cases_format: CASES_FORMAT,
        cases: "cases.json",
        summaries,
        results: outcomes,
    };
    let path = dir.join("basin.json");
    let text = serde_json::to_string(&json).map_err(|e| Error::Setup(e.to_string()))?;
    std::fs::write(&path, text + "\n").map_err(|e| Error::io(&path, e))?;
    let path = dir.join("basin.md");
    std::fs::write(&path, tables).map_err(|e| Error::io(&path, e))?;
    write_page(dir, summaries).map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(method: &str, rates: &[(f64, f64)]) -> MethodSummary {
        MethodSummary {
            method: method.into(),
            success_by_angle: rates.iter().map(|(a, r)| (format!("{a}"), *r)).collect(),
            runs: 40,
            confusion: Confusion {
                success_valid: 30,
                failure_valid: 1,
                ..Confusion::default()
            },
            median_ms: 4.0,
            p95_ms: 9.0,
        }
    }

    #[test]
    fn the_page_draws_the_success_rate_against_the_angle_and_its_files_exist() {
        let dir = std::env::temp_dir().join(format!("basin-page-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("basin.json"), "{}").unwrap();
        // Angles as BTreeMap keys sort as text ("10" before "5"); the curve sorts them.
        let s = [
            summary(
                "schedule",
                &[(0.0, 1.0), (5.0, 1.0), (10.0, 1.0), (60.0, 0.9)],
            ),
            summary("paper", &[(0.0, 1.0), (5.0, 0.9), (10.0, 0.5), (60.0, 0.1)]),
        ];
        let curves = success_curves(&s);
        let xs: Vec<f64> = curves[1].points.iter().map(|p| p.0).collect();
        assert_eq!(xs, [0.0, 5.0, 10.0, 60.0]);
        assert_eq!(curves[1].points[2].1, 50.0);
        let page = write_page(&dir, &s).unwrap();
        let refs = tka_report::html::check_references(&page).unwrap();
        assert!(refs.iter().any(|r| r == BASIN_PNG), "{refs:?}");
        assert!(refs.iter().any(|r| r == "basin.json"), "{refs:?}");
        let html = std::fs::read_to_string(&page).unwrap();
        // The paper's 50% at 10° is a failed cell (within the goal's 30°); 10% at 60° is not
        // judged.
        assert!(html.contains("<td class=\"fail\">50%</td>"), "{html}");
        assert!(html.contains("<td class=\"num\">10%</td>"), "{html}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
