//! `tka-sim campaign --runs N`: the surgery repeated with N seeds (true pose, digitizer noise
//! and outliers, landmark picking errors, restarts, sensor noise all change with the seed), and
//! the distribution of the registration and plane errors, with how well the registration's
//! predicted target registration error matched the actual one.

use registration::stats::{median, rms};
use serde::Serialize;

use super::surgery::{SurgeryOptions, SurgeryReport, run_surgery};
use crate::error::Error;

/// The campaign's tighter goal: 0.5 mm and 0.5° in at least 95% of runs.
pub const TIGHT_MM: f64 = 0.5;
/// See [`TIGHT_MM`].
pub const TIGHT_DEG: f64 = 0.5;

/// Summary statistics of one figure over the runs (`{mean, sd, p95, max}` in campaign.json).
pub use registration::stats::Stats;

/// One plane over the runs.
#[derive(Debug, Clone, Serialize)]
pub struct PlaneStats {
    /// Bone.
    pub bone: String,
    /// Plane.
    pub name: String,
    /// Position error, mm.
    pub position_error_mm: Stats,
    /// Orientation error, degrees.
    pub orientation_error_deg: Stats,
    /// Deepest overcut, mm.
    pub max_overcut_mm: Stats,
    /// Share of the runs within 1 mm and 1°.
    pub within_1mm_1deg: f64,
    /// Share of the runs within 0.5 mm and 0.5°.
    pub within_0_5mm_0_5deg: f64,
}

/// One bone's registration over the runs.
#[derive(Debug, Clone, Serialize)]
pub struct RegistrationStats {
    /// Bone.
    pub bone: String,
    /// Orientation error, degrees.
    pub angle_deg: Stats,
    /// RMS over the runs of each component of the error's helical vector in the model frame
    /// (about x mediolateral: flexion–extension, or the tibia's slope; about y
    /// anteroposterior: varus–valgus; about z proximodistal: internal–external rotation),
    /// degrees: which way the registration errs.
    pub helical_rms_deg: [f64; 3],
    /// Translation error at the fiducials' centroid, mm.
    pub translation_mm: Stats,
    /// Actual TRE at the plane centres (largest), mm.
    pub actual_tre_mm: Stats,
    /// Predicted TRE at the plane centres (largest), mm.
    pub predicted_tre_mm: Stats,
    /// Pearson correlation of predicted and actual TRE over the runs.
    pub tre_correlation: f64,
    /// Median of actual / predicted TRE.
    pub tre_ratio_median: f64,
    /// Share of the runs whose actual TRE stayed below 2× the predicted one.
    pub within_twice_predicted: f64,
}

/// What one run contributed.
#[derive(Debug, Clone, Serialize)]
pub struct RunLine {
    /// The seed.
    pub seed: u64,
    /// Every plane within 1 mm / 1° and the job done.
    pub passed: bool,
    /// Every plane within 0.5 mm / 0.5°.
    pub tight: bool,
    /// Worst plane position error, mm.
    pub worst_position_mm: f64,
    /// Worst plane orientation error, degrees.
    pub worst_orientation_deg: f64,
    /// Registration angle errors per bone, degrees.
    pub registration_angle_deg: Vec<f64>,
    /// Registration translation errors per bone, mm.
    pub registration_translation_mm: Vec<f64>,
    /// Predicted TRE per bone (largest at the plane centres; absent when the registration
    /// gave none), mm, in the order of `registration`.
    pub registration_predicted_tre_mm: Vec<Option<f64>>,
    /// Actual TRE per bone (largest at the plane centres), mm.
    pub registration_actual_tre_mm: Vec<f64>,
    /// Position error of every plane (absent: not measurable), mm, in the order of `planes`.
    pub plane_position_error_mm: Vec<Option<f64>>,
    /// Orientation error of every plane, degrees, in the order of `planes`.
    pub plane_orientation_error_deg: Vec<Option<f64>>,
    /// Simulated seconds, wall seconds.
    pub simulated_s: f64,
    /// Wall time of the run, s.
    pub wall_s: f64,
}

/// campaign.json.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignReport {
    /// Runs made.
    pub runs: usize,
    /// Runs with every plane within 1 mm and 1° (the goal: all of them).
    pub runs_within_1mm_1deg: usize,
    /// Runs with every plane within 0.5 mm and 0.5° (the goal: at least 95%).
    pub runs_within_0_5mm_0_5deg: usize,
    /// Share of plane cuts within 1 mm (MAKO reports 91.7% of its cuts).
    pub cuts_within_1mm: f64,
    /// Per plane.
    pub planes: Vec<PlaneStats>,
    /// Per bone.
    pub registration: Vec<RegistrationStats>,
    /// Per run.
    pub per_run: Vec<RunLine>,
    /// Both goals met.
    pub passed: bool,
    /// Wall time of the campaign, s.
    pub wall_s: f64,
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    if n < 3 {
        return f64::NAN;
    }
    let (ma, mb) = (
        a.iter().sum::<f64>() / n as f64,
        b.iter().sum::<f64>() / n as f64,
    );
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for i in 0..n {
        sab += (a[i] - ma) * (b[i] - mb);
        saa += (a[i] - ma).powi(2);
        sbb += (b[i] - mb).powi(2);
    }
    sab / (saa * sbb).sqrt()
}

/// Aggregates the runs.
pub fn summarise(reports: &[SurgeryReport], wall_s: f64) -> CampaignReport {
    let tight = |p: &crate::evaluate::PlaneReport, mm: f64, deg: f64| {
        p.position_error_mm.is_some_and(|e| e <= mm)
            && p.orientation_error_deg.is_some_and(|e| e <= deg)
    };
    let mut planes = Vec::new();
    if let Some(first) = reports.first() {
        for (k, line) in first.planes.iter().enumerate() {
            let pick = |f: &dyn Fn(&crate::evaluate::PlaneReport) -> Option<f64>| -> Vec<f64> {
                reports
                    .iter()
                    .filter_map(|r| r.planes.get(k).and_then(|p| f(&p.eval)))
                    .collect()
            };
            let n = reports.len().max(1) as f64;
            let count = |mm, deg| {
                reports
                    .iter()
                    .filter(|r| r.planes.get(k).is_some_and(|p| tight(&p.eval, mm, deg)))
                    .count() as f64
                    / n
            };
            planes.push(PlaneStats {
                bone: line.eval.bone.clone(),
                name: line.eval.name.clone(),
                position_error_mm: Stats::of(&pick(&|p| p.position_error_mm)),
                orientation_error_deg: Stats::of(&pick(&|p| p.orientation_error_deg)),
                max_overcut_mm: Stats::of(&pick(&|p| Some(p.max_overcut_mm))),
                within_1mm_1deg: count(1.0, 1.0),
                within_0_5mm_0_5deg: count(TIGHT_MM, TIGHT_DEG),
            });
        }
    }
    let mut registration = Vec::new();
    if let Some(first) = reports.first() {
        for (k, line) in first.registration.iter().enumerate() {
            let pick = |f: &dyn Fn(&super::surgery::RegistrationLine) -> Option<f64>| -> Vec<f64> {
                reports
                    .iter()
                    .filter_map(|r| r.registration.get(k).and_then(f))
                    .collect()
            };
            let actual = pick(&|r| Some(r.actual_tre_mm));
            let predicted = pick(&|r| r.predicted_tre_mm);
            let pairs: Vec<(f64, f64)> = reports
                .iter()
                .filter_map(|r| r.registration.get(k))
                .filter_map(|r| r.predicted_tre_mm.map(|p| (p, r.actual_tre_mm)))
                .collect();
            let (p, a): (Vec<f64>, Vec<f64>) = pairs.iter().copied().unzip();
            registration.push(RegistrationStats {
                bone: line.bone.clone(),
                angle_deg: Stats::of(&pick(&|r| Some(r.angle_deg))),
                helical_rms_deg: [0, 1, 2].map(|axis| rms(&pick(&|r| Some(r.helical_deg[axis])))),
                translation_mm: Stats::of(&pick(&|r| Some(r.translation_mm))),
                actual_tre_mm: Stats::of(&actual),
                predicted_tre_mm: Stats::of(&predicted),
                tre_correlation: pearson(&p, &a),
                tre_ratio_median: median(pairs.iter().map(|(p, a)| a / p).collect()),
                within_twice_predicted: pairs.iter().filter(|(p, a)| *a <= 2.0 * p).count() as f64
                    / pairs.len().max(1) as f64,
            });
        }
    }
    let per_run: Vec<RunLine> = reports
        .iter()
        .map(|r| RunLine {
            seed: r.seed,
            passed: r.passed,
            tight: r.planes.iter().all(|p| tight(&p.eval, TIGHT_MM, TIGHT_DEG)),
            worst_position_mm: r
                .planes
                .iter()
                .filter_map(|p| p.eval.position_error_mm)
                .fold(0.0, f64::max),
            worst_orientation_deg: r
                .planes
                .iter()
                .filter_map(|p| p.eval.orientation_error_deg)
                .fold(0.0, f64::max),
            registration_angle_deg: r.registration.iter().map(|g| g.angle_deg).collect(),
            registration_translation_mm: r.registration.iter().map(|g| g.translation_mm).collect(),
            registration_predicted_tre_mm: r
                .registration
                .iter()
                .map(|g| g.predicted_tre_mm)
                .collect(),
            registration_actual_tre_mm: r.registration.iter().map(|g| g.actual_tre_mm).collect(),
            plane_position_error_mm: r.planes.iter().map(|p| p.eval.position_error_mm).collect(),
            plane_orientation_error_deg: r
                .planes
                .iter()
                .map(|p| p.eval.orientation_error_deg)
                .collect(),
            simulated_s: r.simulated_s,
            wall_s: r.wall_s,
        })
        .collect();
    let runs = reports.len();
    let ok1 = per_run.iter().filter(|r| r.passed).count();
    let ok05 = per_run.iter().filter(|r| r.tight && r.passed).count();
    let cuts: Vec<bool> = reports
        .iter()
        .flat_map(|r| {
            r.planes
                .iter()
                .map(|p| p.eval.position_error_mm.is_some_and(|e| e <= 1.0))
        })
        .collect();
    CampaignReport {
        runs,
        runs_within_1mm_1deg: ok1,
        runs_within_0_5mm_0_5deg: ok05,
        cuts_within_1mm: cuts.iter().filter(|c| **c).count() as f64 / cuts.len().max(1) as f64,
        planes,
        registration,
        passed: runs > 0 && ok1 == runs && ok05 as f64 >= 0.95 * runs as f64,
        per_run,
        wall_s,
    }
}

/// One line about a finished run: its worst plane, whether it met the goal, the controller's
/// end.
pub fn describe_run(r: &SurgeryReport) -> String {
    let worst = r
        .planes
        .iter()
        .filter_map(|p| p.eval.position_error_mm)
        .fold(0.0, f64::max);
    let worst_deg = r
        .planes
        .iter()
        .filter_map(|p| p.eval.orientation_error_deg)
        .fold(0.0, f64::max);
    let pauses: Vec<String> = r
        .controller
        .pauses
        .iter()
        .map(|(w, n)| format!("{w}×{n}"))
        .collect();
    format!(
        "worst plane {worst:.3} mm {worst_deg:.3}°, {} ({:.1} s; controller {}{}{})",
        if r.passed { "ok" } else { "MISSED" },
        r.wall_s,
        r.controller.final_mode.name(),
        r.controller
            .stop_reason
            .map(|s| format!(", stop {s}"))
            .unwrap_or_default(),
        if pauses.is_empty() {
            String::new()
        } else {
            format!(", paused {}", pauses.join(" "))
        }
    )
}

/// Progress callback of [`run_seeds`]: the job's index and its report, as each one ends.
pub type OnRun<'a> = &'a (dyn Fn(usize, &SurgeryReport) + Sync);

/// Runs the surgeries `jobs` over rayon's worker pool (the one this is called in: the global
/// one, with a thread per core, or one [`rayon::ThreadPool::install`] chose) and returns their
/// reports in the jobs' order. Each run depends on its options alone (its seed, its own
/// output folder, its own iceoryx2 namespace), so the reports are the same whatever the
/// number of threads; only the wall times differ.
pub fn run_seeds(
    jobs: Vec<SurgeryOptions>,
    on_run: Option<OnRun<'_>>,
) -> Result<Vec<SurgeryReport>, Error> {
    use rayon::prelude::*;
    jobs.into_par_iter()
        .enumerate()
        .map(|(k, opts)| {
            let r = run_surgery(&opts)?;
            if let Some(f) = on_run {
                f(k, &r);
            }
            Ok(r)
        })
        .collect()
}

/// The options of the campaign's run of `seed`.
pub fn campaign_run(base: &SurgeryOptions, seed: u64, out: &std::path::Path) -> SurgeryOptions {
    SurgeryOptions {
        seed,
        out: out.join(format!("seed{seed}")),
        outputs: false,
        progress: false,
        // Transitions, notes and refusals in full, a cycle every 10 s: enough to tell
        // why a run missed, small enough for 50 runs.
        log_every: 10_000,
        ..base.clone()
    }
}

/// Runs the campaign: the surgery for seeds `first_seed ..`, `runs` of them, over the worker
/// pool ([`run_seeds`]).
pub fn run_campaign(
    base: &SurgeryOptions,
    runs: usize,
    first_seed: u64,
    out: &std::path::Path,
    progress: bool,
) -> Result<CampaignReport, Error> {
    let t0 = std::time::Instant::now();
    let jobs: Vec<SurgeryOptions> = (0..runs)
        .map(|k| campaign_run(base, first_seed + k as u64, out))
        .collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let print = |_: usize, r: &SurgeryReport| {
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        eprintln!(
            "campaign: run {n:>3}/{runs} seed {}: {}",
            r.seed,
            describe_run(r)
        );
    };
    let reports = run_seeds(jobs, progress.then_some(&print as OnRun<'_>))?;
    Ok(summarise(&reports, t0.elapsed().as_secs_f64()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pearson_of_a_line_is_one() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert!(
            (pearson(&v, &v.iter().map(|x| 2.0 * x + 1.0).collect::<Vec<_>>()) - 1.0).abs() < 1e-12
        );
    }
}
