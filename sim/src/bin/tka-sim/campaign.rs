//! `tka-sim campaign --runs 50`: the surgery repeated with different seeds; the distribution
//! of plane and registration errors and how well the predicted TRE matched the actual error.
//! Writes OUT/campaign.json; exits non-zero unless every plane of every run is within
//! 1 mm / 1° and at least 95% of the runs within 0.5 mm / 0.5°.

use std::path::PathBuf;

use sim::run::HardwareParams;
use sim::run::campaign::run_campaign;
use sim::run::surgery::{ModelFile, SurgeryOptions};

use crate::surgery::sibling_exe;

/// Options of `tka-sim campaign`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Number of surgeries.
    #[arg(long, default_value_t = 50)]
    runs: usize,
    /// Seed of the first run (the others follow).
    #[arg(long, default_value_t = 1)]
    first_seed: u64,
    /// Resection plans.
    #[arg(long, default_values = ["data/plans/femur.toml", "data/plans/tibia.toml"])]
    plan: Vec<PathBuf>,
    /// Digitized points per bone.
    #[arg(long, default_value_t = 200)]
    points: usize,
    /// Digitizer noise (95%), mm [default: the world file's, 0.30].
    #[arg(long)]
    noise_mm: Option<f64>,
    /// Share of outliers.
    #[arg(long, default_value_t = 0.1)]
    outliers: f64,
    /// Landmark picking error, RMS, mm.
    #[arg(long, default_value_t = 3.0)]
    landmark_error_mm: f64,
    /// Output folder.
    #[arg(long, default_value = "out/campaign")]
    out: PathBuf,
    /// The error sources.
    #[command(flatten)]
    world: crate::world::WorldArgs,
    #[command(flatten)]
    pattern: crate::world::PatternArgs,
}

pub fn run(a: &Args) -> Result<(), sim::Error> {
    let world = a.world.load()?;
    let base = SurgeryOptions {
        plans: a.plan.clone(),
        seed: a.first_seed,
        points: a.points,
        noise_mm: a.noise_mm.unwrap_or(world.digitizer.noise_95_mm),
        outliers: a.outliers,
        landmark_error_mm: a.landmark_error_mm,
        pose_offset_mm: 5.0,
        pose_rotation_deg: 3.0,
        rate_hz: 1000.0,
        hardware: HardwareParams::default(),
        model: ModelFile::Surface,
        register_exe: sibling_exe("tka-register"),
        out: a.out.clone(),
        outputs: false,
        progress: false,
        log_every: 0,
        world,
        pattern: a.pattern.for_world(&world),
    };
    let r = run_campaign(&base, a.runs, a.first_seed, &a.out, true)?;
    let path = a.out.join("campaign.json");
    let text = serde_json::to_string_pretty(&r).map_err(|e| sim::Error::Setup(e.to_string()))?;
    registration::io::write_atomic(&path, (text + "\n").as_bytes())
        .map_err(|e| sim::Error::Setup(format!("{}: {e}", path.display())))?;
    // The pictures and the page, next to the JSON (docs/accuracy.md).
    sim::run::campaign_plots::write_campaign_plots(&a.out, &r)?;
    println!("\nPlanes over {} runs (mean ± sd, p95, max)", r.runs);
    println!(
        "{:<7} {:<18} {:>24} {:>24} {:>8} {:>8}",
        "bone", "plane", "position_mm", "orientation_deg", "≤1/1", "≤.5/.5"
    );
    for p in &r.planes {
        let s = |x: &sim::run::campaign::Stats| {
            format!("{:.3}±{:.3} {:.3} {:.3}", x.mean, x.sd, x.p95, x.max)
        };
        println!(
            "{:<7} {:<18} {:>24} {:>24} {:>7.0}% {:>7.0}%",
            p.bone,
            p.name,
            s(&p.position_error_mm),
            s(&p.orientation_error_deg),
            100.0 * p.within_1mm_1deg,
            100.0 * p.within_0_5mm_0_5deg
        );
    }
    println!("\nRegistration (mean ± sd, max) and the predicted TRE");
    println!(
        "{:<7} {:>20} {:>20} {:>18} {:>18} {:>6} {:>7} {:>6}  {:>20}",
        "bone",
        "angle_deg",
        "translation_mm",
        "actual_TRE_mm",
        "predicted_mm",
        "r",
        "ratio",
        "≤2×",
        "RMS° about x y z"
    );
    for g in &r.registration {
        let [x, y, z] = g.helical_rms_deg;
        println!(
            "{:<7} {:>20} {:>20} {:>18} {:>18} {:>6.2} {:>7.2} {:>5.0}%  {x:>6.3} {y:>6.3} {z:>6.3}",
            g.bone,
            format!(
                "{:.3}±{:.3} {:.3}",
                g.angle_deg.mean, g.angle_deg.sd, g.angle_deg.max
            ),
            format!(
                "{:.3}±{:.3} {:.3}",
                g.translation_mm.mean, g.translation_mm.sd, g.translation_mm.max
            ),
            format!("{:.3}±{:.3}", g.actual_tre_mm.mean, g.actual_tre_mm.sd),
            format!(
                "{:.3}±{:.3}",
                g.predicted_tre_mm.mean, g.predicted_tre_mm.sd
            ),
            g.tre_correlation,
            g.tre_ratio_median,
            100.0 * g.within_twice_predicted
        );
    }
    println!(
        "\nruns within 1 mm / 1°: {}/{}; within 0.5 mm / 0.5°: {}/{}; cuts within 1 mm: {:.1}%; {:.0} s",
        r.runs_within_1mm_1deg,
        r.runs,
        r.runs_within_0_5mm_0_5deg,
        r.runs,
        100.0 * r.cuts_within_1mm,
        r.wall_s
    );
    println!("{}", sim::run::peak_memory(rayon::current_num_threads()));
    println!("report: {}", path.display());
    if !r.passed {
        return Err(sim::Error::Setup("the campaign missed its goals".into()));
    }
    Ok(())
}
