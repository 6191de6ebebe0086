//! The campaign's pictures, next to campaign.json, and a page (`campaign.html`) that shows
//! them with the summary tables: the worst plane of each run and every plane of every run
//! (stacked by plane) against the 1 mm / 1° goal, the registration's angle error per bone, and
//! the predicted against the actual TRE with the y = x and y = 2x lines.
//!
//! Drawn from the campaign's report alone (its per-run lines), so that any campaign that writes
//! the report can draw them; the error budget ([`super::budget_plots`]) draws its own pages
//! with the same helpers ([`Pictures`], [`tre_scatter`]) and one campaign page per source.

use std::path::{Path, PathBuf};

use tka_report::html::{Page, Td};
use tka_report::image::Rgb;
use tka_report::plot::{Group, Marker, Series, histogram_stacked, scatter};

use super::campaign::{CampaignReport, RunLine, Stats, TIGHT_DEG, TIGHT_MM};
use super::surgery::{GOAL_DEG, GOAL_MM};
use crate::error::Error;

/// The basin experiment's page relative to a campaign's or budget's folder when both are in
/// their default places (`out/campaign`, `out/budget`, `out/basin`); linked when it exists.
pub const BASIN_HTML: &str = "../basin/basin.html";

/// Links `report` (the page's JSON) and the basin page, those of them that exist in `dir`.
pub(crate) fn link_report_and_basin(page: &mut Page, dir: &Path, report: &str) {
    let mut links = Vec::new();
    if dir.join(report).is_file() {
        links.push((report.to_owned(), report.to_owned()));
    }
    if dir.join(BASIN_HTML).is_file() {
        links.push((
            BASIN_HTML.into(),
            "the registration's success rate against the start angle (basin)".into(),
        ));
    }
    if !links.is_empty() {
        page.links(&links);
    }
}

/// PNG files written into one folder, in order.
#[derive(Debug)]
pub struct Pictures {
    dir: PathBuf,
    /// The files written.
    pub files: Vec<PathBuf>,
}

impl Pictures {
    /// Pictures into `dir` (created if missing).
    pub fn new(dir: &Path) -> Result<Self, Error> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        Ok(Self {
            dir: dir.to_owned(),
            files: Vec::new(),
        })
    }

    /// Encodes `img` as `dir/name` (the name as the PNG's title).
    pub fn save(&mut self, name: &str, img: Result<Rgb, tka_report::Error>) -> Result<(), Error> {
        let path = self.dir.join(name);
        let err = |e: tka_report::Error| Error::Report {
            path: path.clone(),
            message: e.to_string(),
        };
        let bytes = img.and_then(|i| i.to_png(name, "")).map_err(err)?;
        registration::io::write_atomic(&path, &bytes).map_err(|e| Error::io(&path, e))?;
        self.files.push(path);
        Ok(())
    }

    /// Every picture as a figure of `page`, captioned by `caption(file name)`.
    pub fn show(&self, page: &mut Page, caption: impl Fn(&str) -> String) {
        for f in &self.files {
            if let Some(name) = f.file_name().and_then(|n| n.to_str()) {
                page.figure(name, &caption(name), Some(600));
            }
        }
    }

    /// Writes `page` as `dir/name`; returns every file written.
    pub fn finish(mut self, page: &Page, name: &str) -> Result<Vec<PathBuf>, Error> {
        let path = self.dir.join(name);
        registration::io::write_atomic(&path, page.finish().as_bytes())
            .map_err(|e| Error::io(&path, e))?;
        self.files.push(path);
        Ok(self.files)
    }
}

/// The goal line at `at` and the tighter one at half of it.
pub fn goal_lines(at: f64, unit: &str) -> [Marker; 2] {
    [
        Marker {
            at,
            label: format!("goal {at} {unit}"),
        },
        Marker {
            at: 0.5 * at,
            label: format!("{} {unit}", 0.5 * at),
        },
    ]
}

/// The (predicted, actual) TRE of bone `k` of every run that predicted one.
pub fn tre_points(runs: &[RunLine], k: usize) -> Vec<(f64, f64)> {
    runs.iter()
        .filter_map(|l| {
            let p = l.registration_predicted_tre_mm.get(k).copied().flatten()?;
            let a = l.registration_actual_tre_mm.get(k).copied()?;
            Some((p, a))
        })
        .collect()
}

/// Predicted against actual TRE, one colour per series, with the y = x and y = 2x lines (the
/// prediction holds below the 2× line).
pub fn tre_scatter(title: &str, series: &[Series]) -> Result<Rgb, tka_report::Error> {
    scatter(
        title,
        "predicted TRE (mm)",
        "actual TRE (mm)",
        series,
        &[(1.0, "y = x".into()), (2.0, "y = 2x".into())],
    )
}

/// Writes the campaign's pictures (PNG) and `campaign.html` into `dir`; returns the files.
pub fn write_campaign_plots(dir: &Path, r: &CampaignReport) -> Result<Vec<PathBuf>, Error> {
    write_campaign_page(dir, r, &format!("Accuracy campaign, {} runs", r.runs))
}

/// [`write_campaign_plots`] with the page's title.
pub fn write_campaign_page(
    dir: &Path,
    r: &CampaignReport,
    title: &str,
) -> Result<Vec<PathBuf>, Error> {
    let mut pics = Pictures::new(dir)?;
    let runs = r.runs;
    // A run whose registration was refused cuts nothing: its planes are not measured
    // (`None`), and its worst-plane figures in the JSON are 0. The pictures leave such
    // planes and runs out and say how many they drew, rather than show them as perfect.
    let worst = |f: fn(&RunLine) -> &Vec<Option<f64>>| -> Vec<f64> {
        r.per_run
            .iter()
            .filter_map(|l| f(l).iter().flatten().copied().reduce(f64::max))
            .collect()
    };
    let (worst_pos, worst_ori) = (
        worst(|l| &l.plane_position_error_mm),
        worst(|l| &l.plane_orientation_error_deg),
    );
    let per_plane = |f: fn(&RunLine) -> &Vec<Option<f64>>| -> Vec<Group> {
        r.planes
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let values: Vec<f64> = r
                    .per_run
                    .iter()
                    .filter_map(|l| f(l).get(k).copied().flatten())
                    .collect();
                Group {
                    label: format!("{} {} ({} runs)", p.bone, p.name, values.len()),
                    values,
                }
            })
            .collect()
    };
    let (planes_pos, planes_ori) = (
        per_plane(|l| &l.plane_position_error_mm),
        per_plane(|l| &l.plane_orientation_error_deg),
    );
    let measured = planes_pos.iter().map(|g| g.values.len()).sum::<usize>();
    let planes = r.planes.len();
    let one = |label: String, values: Vec<f64>| [Group { label, values }];
    if !worst_pos.is_empty() {
        let n = worst_pos.len();
        pics.save(
            "campaign_position.png",
            histogram_stacked(
                &format!("worst measured plane per run: position error ({n} of {runs} runs)"),
                "position error (mm)",
                "runs",
                &one(format!("{n} runs"), worst_pos),
                40,
                &goal_lines(GOAL_MM, "mm"),
            ),
        )?;
    }
    if !worst_ori.is_empty() {
        let n = worst_ori.len();
        pics.save(
            "campaign_orientation.png",
            histogram_stacked(
                &format!("worst measured plane per run: orientation error ({n} of {runs} runs)"),
                "orientation error (°)",
                "runs",
                &one(format!("{n} runs"), worst_ori),
                40,
                &goal_lines(GOAL_DEG, "°"),
            ),
        )?;
    }
    if measured > 0 {
        pics.save(
            "campaign_planes_position.png",
            histogram_stacked(
                &format!(
                    "every plane's position error: {measured} of {} measured",
                    planes * runs
                ),
                "position error (mm)",
                "planes",
                &planes_pos,
                40,
                &goal_lines(GOAL_MM, "mm"),
            ),
        )?;
    }
    if planes_ori.iter().any(|g| !g.values.is_empty()) {
        let n = planes_ori.iter().map(|g| g.values.len()).sum::<usize>();
        pics.save(
            "campaign_planes_orientation.png",
            histogram_stacked(
                &format!(
                    "every plane's orientation error: {n} of {} measured",
                    planes * runs
                ),
                "orientation error (°)",
                "planes",
                &planes_ori,
                40,
                &goal_lines(GOAL_DEG, "°"),
            ),
        )?;
    }
    if !r.per_run.is_empty() {
        for (k, bone) in r.registration.iter().enumerate() {
            let angles: Vec<f64> = r
                .per_run
                .iter()
                .filter_map(|l| l.registration_angle_deg.get(k).copied())
                .collect();
            pics.save(
                &format!(
                    "campaign_registration_{}.png",
                    crate::evaluate::file_stem(&bone.bone)
                ),
                histogram_stacked(
                    &format!("{}: registration angle error per run", bone.bone),
                    "angle of the error transformation (°)",
                    "runs",
                    &one(format!("{runs} runs"), angles),
                    30,
                    &goal_lines(GOAL_DEG, "°")[..1],
                ),
            )?;
        }
        let series: Vec<Series> = r
            .registration
            .iter()
            .enumerate()
            .map(|(k, g)| Series {
                label: g.bone.clone(),
                points: tre_points(&r.per_run, k),
            })
            .filter(|s| !s.points.is_empty())
            .collect();
        if !series.is_empty() {
            pics.save(
                "campaign_tre.png",
                tre_scatter(
                    &format!("predicted against actual TRE per bone ({runs} runs)"),
                    &series,
                ),
            )?;
        }
    }
    let mut page = Page::new(title);
    page.banner(
        r.passed,
        &format!(
            "{} of {runs} runs within {GOAL_MM} mm / {GOAL_DEG}°; {} within {TIGHT_MM} mm / \
             {TIGHT_DEG}°; {:.1}% of the cuts within 1 mm",
            r.runs_within_1mm_1deg,
            r.runs_within_0_5mm_0_5deg,
            100.0 * r.cuts_within_1mm
        ),
    );
    link_report_and_basin(&mut page, dir, "campaign.json");
    page.h2("Planes");
    page.table(
        &[
            "bone",
            "plane",
            "position mm",
            "orientation °",
            "overcut mm",
            "≤ 1 mm / 1°",
            "≤ 0.5 mm / 0.5°",
        ],
        &plane_rows(r),
    );
    page.h2("Registration and its predicted TRE");
    page.table(
        &[
            "bone",
            "angle °",
            "translation mm",
            "actual TRE mm",
            "predicted TRE mm",
            "r",
            "median actual / predicted",
            "actual ≤ 2× predicted",
        ],
        &registration_rows(r),
    );
    page.note(
        "Figures are mean ± sd (max) over the runs. Position and orientation are measured on \
         the true bone against the plan; the TRE at the plane centres, actual and as the \
         registration predicted it (docs/accuracy.md).",
    );
    page.h2("Pictures");
    if measured < planes * r.per_run.len() {
        page.note(&format!(
            "{} of {} planes were not measured (not cut: the registration refused, the job \
             stopped, or too little of the plane was cut to fit it); the plane histograms \
             leave them out, the tables count them as missed.",
            planes * r.per_run.len() - measured,
            planes * r.per_run.len()
        ));
    }
    pics.show(&mut page, caption);
    pics.finish(&page, "campaign.html")
}

fn stats(x: &Stats) -> Td {
    Td::Text(format!("{:.3} ± {:.3} (max {:.3})", x.mean, x.sd, x.max))
}

fn share(v: f64, goal: f64) -> Td {
    Td::Verdict(v >= goal, format!("{:.0}%", 100.0 * v))
}

fn plane_rows(r: &CampaignReport) -> Vec<Vec<Td>> {
    let runs = r.per_run.len();
    r.planes
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let m = r
                .per_run
                .iter()
                .filter(|l| {
                    l.plane_position_error_mm
                        .get(k)
                        .is_some_and(Option::is_some)
                })
                .count();
            // Statistics of no measured run read 0 in campaign.json: say so instead.
            let of = |x: &Stats| match m {
                0 if runs > 0 => Td::Text("— (not measured)".into()),
                m if m < runs => Td::Text(format!(
                    "{:.3} ± {:.3} (max {:.3}; {m} of {runs} runs)",
                    x.mean, x.sd, x.max
                )),
                _ => stats(x),
            };
            vec![
                Td::Text(p.bone.clone()),
                Td::Text(p.name.clone()),
                of(&p.position_error_mm),
                of(&p.orientation_error_deg),
                of(&p.max_overcut_mm),
                share(p.within_1mm_1deg, 1.0),
                share(p.within_0_5mm_0_5deg, 0.95),
            ]
        })
        .collect()
}

fn registration_rows(r: &CampaignReport) -> Vec<Vec<Td>> {
    r.registration
        .iter()
        .map(|g| {
            vec![
                Td::Text(g.bone.clone()),
                stats(&g.angle_deg),
                stats(&g.translation_mm),
                stats(&g.actual_tre_mm),
                stats(&g.predicted_tre_mm),
                Td::num(Some(g.tre_correlation).filter(|v| v.is_finite()), 2),
                Td::num(Some(g.tre_ratio_median).filter(|v| v.is_finite()), 2),
                share(g.within_twice_predicted, 1.0),
            ]
        })
        .collect()
}

fn caption(name: &str) -> String {
    let what = match name {
        "campaign_position.png" => "worst measured plane of each run: position error",
        "campaign_orientation.png" => "worst measured plane of each run: orientation error",
        "campaign_planes_position.png" => "every plane of every run: position error",
        "campaign_planes_orientation.png" => "every plane of every run: orientation error",
        "campaign_tre.png" => "predicted against actual TRE (below y = 2x: the prediction held)",
        _ => "registration angle error",
    };
    format!("{what} ({name})")
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::run::campaign::{PlaneStats, RegistrationStats};

    /// A campaign of `runs` made-up runs over the femur's distal and the tibia's plane, the
    /// errors growing with the run and with `scale`.
    pub(crate) fn synthetic(runs: usize, scale: f64) -> CampaignReport {
        let s = |v: f64| Stats {
            mean: v,
            sd: 0.1 * v,
            p95: 1.5 * v,
            max: 2.0 * v,
        };
        let plane = |bone: &str, name: &str| PlaneStats {
            bone: bone.into(),
            name: name.into(),
            position_error_mm: s(0.2 * scale),
            orientation_error_deg: s(0.1 * scale),
            max_overcut_mm: s(0.3),
            within_1mm_1deg: 1.0,
            within_0_5mm_0_5deg: 0.9,
        };
        let reg = |bone: &str| RegistrationStats {
            bone: bone.into(),
            angle_deg: s(0.2),
            helical_rms_deg: [0.15, 0.1, 0.05],
            translation_mm: s(0.3),
            actual_tre_mm: s(0.3),
            predicted_tre_mm: s(0.2),
            tre_correlation: 0.5,
            tre_ratio_median: 1.2,
            within_twice_predicted: 0.9,
        };
        let per_run = (0..runs)
            .map(|k| {
                let x = scale * (1.0 + k as f64) / runs as f64;
                RunLine {
                    seed: k as u64 + 1,
                    passed: x < 1.0,
                    tight: x < 0.5,
                    worst_position_mm: 0.8 * x,
                    worst_orientation_deg: 0.5 * x,
                    registration_angle_deg: vec![0.3 * x, 0.2 * x],
                    registration_translation_mm: vec![0.3 * x, 0.4 * x],
                    registration_predicted_tre_mm: vec![Some(0.2 * x), None],
                    registration_actual_tre_mm: vec![0.3 * x, 0.25 * x],
                    plane_position_error_mm: vec![Some(0.8 * x), Some(0.3 * x)],
                    plane_orientation_error_deg: vec![Some(0.2 * x), None],
                    simulated_s: 100.0,
                    wall_s: 10.0,
                }
            })
            .collect();
        CampaignReport {
            runs,
            runs_within_1mm_1deg: runs,
            runs_within_0_5mm_0_5deg: runs / 2,
            cuts_within_1mm: 1.0,
            planes: vec![plane("femur", "distal"), plane("tibia", "tibial")],
            registration: vec![reg("femur"), reg("tibia")],
            per_run,
            passed: false,
            wall_s: 20.0,
        }
    }

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn an_empty_campaign_writes_its_page_and_no_plot() {
        let dir = temp("campaign-plots-empty");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("campaign.json"), "{}").unwrap();
        let r = super::super::campaign::summarise(&[], 0.0);
        let files = write_campaign_plots(&dir, &r).unwrap();
        assert_eq!(files.len(), 1, "{files:?}");
        let html = std::fs::read_to_string(&files[0]).unwrap();
        assert!(html.contains("0 of 0 runs"));
        tka_report::html::check_references(&files[0]).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_campaign_page_shows_every_plot_and_each_exists() {
        let top = temp("campaign-plots");
        let dir = top.join("campaign");
        // Written by the command before the plots; the page links it.
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("campaign.json"), "{}").unwrap();
        let files = write_campaign_plots(&dir, &synthetic(8, 1.0)).unwrap();
        let page = files.last().unwrap();
        let refs = tka_report::html::check_references(page).unwrap();
        for name in [
            "campaign.json",
            "campaign_position.png",
            "campaign_orientation.png",
            "campaign_planes_position.png",
            "campaign_planes_orientation.png",
            "campaign_registration_femur.png",
            "campaign_registration_tibia.png",
            "campaign_tre.png",
        ] {
            assert!(refs.iter().any(|r| r == name), "{name} not in {refs:?}");
        }
        // No basin page next to it: no link to one; once there is, the page links it.
        assert!(!refs.iter().any(|r| r == BASIN_HTML));
        std::fs::create_dir_all(top.join("basin")).unwrap();
        std::fs::write(top.join("basin/basin.html"), "").unwrap();
        let files = write_campaign_plots(&dir, &synthetic(8, 1.0)).unwrap();
        let refs = tka_report::html::check_references(files.last().unwrap()).unwrap();
        assert!(refs.iter().any(|r| r == BASIN_HTML));
        let _ = std::fs::remove_dir_all(&top);
    }

    #[test]
    fn unmeasured_planes_are_left_out_of_the_pictures_and_counted_on_the_page() {
        let dir = temp("campaign-plots-refused");
        let mut r = synthetic(3, 1.0);
        for l in &mut r.per_run[1..] {
            // Refused: nothing cut, the JSON's worst-plane figures 0.
            l.plane_position_error_mm = vec![None, None];
            l.plane_orientation_error_deg = vec![None, None];
            l.worst_position_mm = 0.0;
        }
        let files = write_campaign_plots(&dir, &r).unwrap();
        let html = std::fs::read_to_string(files.last().unwrap()).unwrap();
        assert!(html.contains("4 of 6 planes were not measured"), "{html}");
        assert!(html.contains("(max 0.400; 1 of 3 runs)"), "{html}");
        assert!(html.contains("campaign_planes_position.png"));
        // Nothing measured at all: no plane picture, the page still written.
        for l in &mut r.per_run {
            l.plane_position_error_mm = vec![None, None];
            l.plane_orientation_error_deg = vec![None, None];
        }
        let files = write_campaign_plots(&dir, &r).unwrap();
        let refs = tka_report::html::check_references(files.last().unwrap()).unwrap();
        assert!(
            !refs.iter().any(|f| f.starts_with("campaign_planes_")),
            "{refs:?}"
        );
        assert!(
            !refs.iter().any(|f| f == "campaign_position.png"),
            "{refs:?}"
        );
        assert!(refs.iter().any(|f| f == "campaign_tre.png"), "{refs:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_tre_points_pair_each_runs_prediction_with_its_actual_error() {
        let r = synthetic(4, 1.0);
        let femur = tre_points(&r.per_run, 0);
        assert_eq!(femur.len(), 4);
        for (p, a) in &femur {
            assert!((a / p - 1.5).abs() < 1e-12);
        }
        assert!(tre_points(&r.per_run, 1).is_empty());
        assert!(tre_points(&r.per_run, 2).is_empty());
    }
}
