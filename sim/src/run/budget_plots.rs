//! The error budget's pictures, next to budget.json, and its page (`budget.html`): per error
//! source, the share of planes within 1 mm / 1° and 0.5 mm / 0.5°, the planes' position and
//! orientation errors (p95 and max) against the goals, and the predicted against the actual
//! TRE; and one campaign page per source (`SOURCE/campaign.html`, [`write_campaign_page`])
//! with that source's histograms.
//!
//! Drawn from the budget's rows alone, with the campaign's helpers ([`Pictures`],
//! [`tre_scatter`]): one drawing path for both.

use std::path::{Path, PathBuf};

use tka_report::html::{Page, Td};
use tka_report::plot::{Bars, Marker, Series, bars};

use super::budget::{BudgetRow, Spread};
use super::campaign::{TIGHT_DEG, TIGHT_MM};
use super::campaign_plots::{
    Pictures, goal_lines, link_report_and_basin, tre_points, tre_scatter, write_campaign_page,
};
use super::surgery::{GOAL_DEG, GOAL_MM};
use crate::error::Error;

/// The page's file name in the budget's folder.
pub const BUDGET_HTML: &str = "budget.html";

/// Planes measured and planes cut or meant to be, over the row's runs.
fn measured(r: &BudgetRow) -> (usize, usize) {
    let lines = &r.detail.per_run;
    let m = lines
        .iter()
        .map(|l| l.plane_position_error_mm.iter().flatten().count())
        .sum();
    (
        m,
        lines.iter().map(|l| l.plane_position_error_mm.len()).sum(),
    )
}

/// The sources' names, each with `(measured/planes)` when some of its planes were not
/// measured (a refused registration cuts nothing).
fn sources(rows: &[BudgetRow]) -> Vec<String> {
    rows.iter()
        .map(|r| match measured(r) {
            (m, n) if m < n => format!("{} ({m}/{n})", r.source),
            _ => r.source.clone(),
        })
        .collect()
}

/// Per source, the share of all planes within 1 mm / 1° and within 0.5 mm / 0.5°, percent.
pub fn within_bars(rows: &[BudgetRow]) -> Bars {
    Bars {
        categories: sources(rows),
        series: vec![
            (
                format!("≤ {GOAL_MM} mm / {GOAL_DEG}°"),
                rows.iter()
                    .map(|r| 100.0 * r.planes_within_1mm_1deg)
                    .collect(),
            ),
            (
                format!("≤ {TIGHT_MM} mm / {TIGHT_DEG}°"),
                rows.iter()
                    .map(|r| 100.0 * r.planes_within_05mm_05deg)
                    .collect(),
            ),
        ],
    }
}

/// Per source, the p95 and the largest of one plane error over its measured planes; no bar
/// for a source none of whose planes was measured (its spread reads 0 in budget.json).
pub fn spread_bars(rows: &[BudgetRow], of: fn(&BudgetRow) -> &Spread) -> Bars {
    let pick = |f: fn(&Spread) -> f64| -> Vec<f64> {
        rows.iter()
            .map(|r| {
                if measured(r).0 > 0 {
                    f(of(r))
                } else {
                    f64::NAN
                }
            })
            .collect()
    };
    Bars {
        categories: sources(rows),
        series: vec![
            ("p95".into(), pick(|s| s.p95)),
            ("max".into(), pick(|s| s.max)),
        ],
    }
}

/// Per source, every run's (predicted, actual) TRE of every bone.
pub fn tre_by_source(rows: &[BudgetRow]) -> Vec<Series> {
    rows.iter()
        .map(|r| Series {
            label: r.source.clone(),
            points: (0..r.detail.registration.len())
                .flat_map(|k| tre_points(&r.detail.per_run, k))
                .collect(),
        })
        .filter(|s| !s.points.is_empty())
        .collect()
}

/// Writes the budget's pictures, `budget.html` and each source's campaign page into `dir`;
/// returns the files.
pub fn write_budget_plots(dir: &Path, rows: &[BudgetRow]) -> Result<Vec<PathBuf>, Error> {
    let mut pics = Pictures::new(dir)?;
    let runs = rows.first().map_or(0, |r| r.runs);
    let mut source_pages = Vec::new();
    if !rows.is_empty() {
        pics.save(
            "budget_within.png",
            bars(
                &format!(
                    "planes within the goals, per error source ({runs} run{} each)",
                    if runs == 1 { "" } else { "s" }
                ),
                "planes within (%)",
                &within_bars(rows),
                &[Marker {
                    at: 95.0,
                    label: "95%".into(),
                }],
            ),
        )?;
        pics.save(
            "budget_position.png",
            bars(
                "plane position error per error source (all planes of all runs)",
                "position error (mm)",
                &spread_bars(rows, |r| &r.position_mm),
                &goal_lines(GOAL_MM, "mm"),
            ),
        )?;
        pics.save(
            "budget_orientation.png",
            bars(
                "plane orientation error per error source (all planes of all runs)",
                "orientation error (°)",
                &spread_bars(rows, |r| &r.orientation_deg),
                &goal_lines(GOAL_DEG, "°"),
            ),
        )?;
        let tre = tre_by_source(rows);
        if !tre.is_empty() {
            pics.save(
                "budget_tre.png",
                tre_scatter(
                    "predicted against actual TRE per error source (both bones)",
                    &tre,
                ),
            )?;
        }
        for r in rows {
            let stem = crate::evaluate::file_stem(&r.source);
            let title = format!("Error budget: {}, {} runs", r.source, r.runs);
            write_campaign_page(&dir.join(&stem), &r.detail, &title)?;
            source_pages.push(format!("{stem}/campaign.html"));
        }
    }
    let plural = if runs == 1 { "" } else { "s" };
    let mut page = Page::new(&format!("Error budget, {runs} run{plural} per source"));
    page.p(
        "The surgery with no error source (none), each source of the world file alone, and \
         all of them, over the same seeds. Plane errors are over all planes of all runs, \
         measured on the true bone against the plan (docs/accuracy.md, \"The error budget\").",
    );
    link_report_and_basin(&mut page, dir, "budget.json");
    // A spread of no measured plane reads 0 in budget.json: say so instead.
    let s3 = |r: &BudgetRow, x: &Spread| match measured(r) {
        (0, _) => Td::Text("— (no plane measured)".into()),
        (m, n) if m < n => Td::Text(format!(
            "{:.3} / {:.3} / {:.3} ({m} of {n} measured)",
            x.mean, x.p95, x.max
        )),
        _ => Td::Text(format!("{:.3} / {:.3} / {:.3}", x.mean, x.p95, x.max)),
    };
    let table: Vec<Vec<Td>> = rows
        .iter()
        .zip(&source_pages)
        .map(|(r, href)| {
            vec![
                Td::Link(href.clone(), r.source.clone()),
                Td::Num(r.runs.to_string()),
                Td::Verdict(
                    r.planes_within_1mm_1deg >= 1.0,
                    format!("{:.1}%", 100.0 * r.planes_within_1mm_1deg),
                ),
                Td::Verdict(
                    r.planes_within_05mm_05deg >= 0.95,
                    format!("{:.1}%", 100.0 * r.planes_within_05mm_05deg),
                ),
                s3(r, &r.position_mm),
                s3(r, &r.orientation_deg),
                Td::Verdict(
                    r.tre_within_2x >= 1.0,
                    format!("{:.0}%", 100.0 * r.tre_within_2x),
                ),
            ]
        })
        .collect();
    page.table(
        &[
            "source (its campaign page)",
            "runs",
            "planes ≤ 1 mm / 1°",
            "planes ≤ 0.5 mm / 0.5°",
            "position mm (mean / p95 / max)",
            "orientation ° (mean / p95 / max)",
            "runs with TRE ≤ 2× predicted",
        ],
        &table,
    );
    page.h2("Pictures");
    page.note(
        "A source named with (m/n) had only m of its n planes measured (a refused \
         registration cuts nothing; a plane too little cut cannot be fitted): the shares count \
         the others as missed, the error bars are over the measured ones, and a source with \
         none measured has no error bar.",
    );
    pics.show(&mut page, |name| {
        let what = match name {
            "budget_within.png" => "share of planes within the goals",
            "budget_position.png" => "plane position error, p95 and max",
            "budget_orientation.png" => "plane orientation error, p95 and max",
            _ => "predicted against actual TRE (below y = 2x: the prediction held)",
        };
        format!("{what} ({name})")
    });
    pics.finish(&page, BUDGET_HTML)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::campaign_plots::tests::synthetic;

    fn row(source: &str, scale: f64) -> BudgetRow {
        let spread = |v: f64| Spread {
            mean: 0.5 * v,
            p95: v,
            max: 1.5 * v,
        };
        BudgetRow {
            source: source.into(),
            runs: 3,
            planes_within_1mm_1deg: 1.0 / scale,
            planes_within_05mm_05deg: 0.5 / scale,
            position_mm: spread(0.4 * scale),
            orientation_deg: spread(0.2 * scale),
            tre_within_2x: 1.0,
            detail: synthetic(3, scale),
        }
    }

    #[test]
    fn the_budget_page_shows_every_source_and_every_reference_exists() {
        let dir = std::env::temp_dir().join(format!("budget-plots-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("budget.json"), "[]").unwrap();
        let rows = [row("none", 1.0), row("cartilage", 2.0), row("all", 4.0)];
        let files = write_budget_plots(&dir, &rows).unwrap();
        let page = dir.join(BUDGET_HTML);
        assert_eq!(files.last(), Some(&page));
        let refs = tka_report::html::check_references(&page).unwrap();
        for name in [
            "budget.json",
            "budget_within.png",
            "budget_position.png",
            "budget_orientation.png",
            "budget_tre.png",
            "none/campaign.html",
            "cartilage/campaign.html",
            "all/campaign.html",
        ] {
            assert!(refs.iter().any(|r| r == name), "{name} not in {refs:?}");
        }
        // Each source's page, with its own plots, all there.
        let refs = tka_report::html::check_references(&dir.join("all/campaign.html")).unwrap();
        assert!(refs.iter().any(|r| r == "campaign_tre.png"), "{refs:?}");
        let html = std::fs::read_to_string(&page).unwrap();
        assert!(
            html.contains("25.0%") && html.contains("cartilage"),
            "{html}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_bars_and_the_scatter_carry_each_sources_figures() {
        let rows = [row("none", 1.0), row("arm", 2.0)];
        let w = within_bars(&rows);
        assert_eq!(w.categories, ["none", "arm"]);
        assert_eq!(w.series[0].1, [100.0, 50.0]);
        assert_eq!(w.series[1].1, [50.0, 25.0]);
        let p = spread_bars(&rows, |r| &r.orientation_deg);
        assert_eq!(p.series[0].1, [0.2, 0.4]);
        assert_eq!(p.series[1].1, [0.2 * 1.5, 0.4 * 1.5]);
        // A source whose registrations were all refused: named with its count, no error bar
        // (its spread of no values reads 0).
        let mut refused = row("cartilage", 1.0);
        for l in &mut refused.detail.per_run {
            l.plane_position_error_mm = vec![None, None];
        }
        refused.detail.per_run[0].plane_position_error_mm[1] = Some(0.1);
        let rows = [row("none", 1.0), refused.clone()];
        assert_eq!(within_bars(&rows).categories, ["none", "cartilage (1/6)"]);
        for l in &mut refused.detail.per_run {
            l.plane_position_error_mm = vec![None, None];
        }
        let rows = [row("none", 1.0), refused];
        let p = spread_bars(&rows, |r| &r.position_mm);
        assert_eq!(p.categories, ["none", "cartilage (0/6)"]);
        assert!(
            p.series
                .iter()
                .all(|(_, v)| v[0].is_finite() && v[1].is_nan())
        );
        // Three runs each; only the femur predicted a TRE in the synthetic runs.
        let rows = [row("none", 1.0), row("arm", 2.0)];
        let tre = tre_by_source(&rows);
        assert_eq!(tre.len(), 2);
        assert_eq!(tre[1].label, "arm");
        assert_eq!(tre[1].points.len(), 3);
        let empty = write_budget_plots(
            &std::env::temp_dir().join(format!("budget-plots-empty-{}", std::process::id())),
            &[],
        )
        .unwrap();
        assert_eq!(empty.len(), 1);
        let _ = std::fs::remove_file(&empty[0]);
    }
}
