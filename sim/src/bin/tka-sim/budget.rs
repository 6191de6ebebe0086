//! `tka-sim budget [--runs N] [--out DIR]`: the error budget (docs/accuracy.md). The surgery
//! with no error source, each source of the world file alone, and all of them, N seeds each,
//! over every core; prints the table and writes DIR/budget.json, its plots and DIR/budget.html
//! (with one campaign page per source, DIR/SOURCE/campaign.html).

use std::path::PathBuf;

use sim::run::HardwareParams;
use sim::run::budget::{BudgetRow, run_budget};
use sim::run::surgery::{ModelFile, SurgeryOptions};

use crate::surgery::sibling_exe;

/// Options of `tka-sim budget`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Surgeries per row.
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// Seed of each row's first run (the others follow; every row uses the same seeds).
    #[arg(long, default_value_t = 1)]
    first_seed: u64,
    /// Resection plans.
    #[arg(long, default_values = ["data/plans/femur.toml", "data/plans/tibia.toml"])]
    plan: Vec<PathBuf>,
    /// Digitized points per bone.
    #[arg(long, default_value_t = 200)]
    points: usize,
    /// Worker threads [default: one per core].
    #[arg(long)]
    jobs: Option<usize>,
    /// Output folder.
    #[arg(long, default_value = "out/budget")]
    out: PathBuf,
    /// The world file whose sources (at their values there) make the rows; `--without`,
    /// `--only` and `--exact` do not apply.
    #[arg(long, default_value = sim::realism::REALISTIC_WORLD)]
    world: PathBuf,
    #[command(flatten)]
    pattern: crate::world::PatternArgs,
    #[command(flatten)]
    instrument: crate::world::InstrumentArgs,
}

fn s3(x: &sim::run::budget::Spread) -> String {
    format!("{:.3} {:.3} {:.3}", x.mean, x.p95, x.max)
}

/// Prints the budget's tables.
pub fn print(rows: &[BudgetRow]) {
    println!("\nError budget: planes over all runs (mean, p95, max)");
    println!(
        "{:<10} {:>4} {:>20} {:>20} {:>7} {:>8} {:>6}",
        "source", "runs", "position_mm", "orientation_deg", "≤1/1", "≤.5/.5", "TRE≤2×"
    );
    for r in rows {
        println!(
            "{:<10} {:>4} {:>20} {:>20} {:>6.1}% {:>7.1}% {:>5.0}%",
            r.source,
            r.runs,
            s3(&r.position_mm),
            s3(&r.orientation_deg),
            100.0 * r.planes_within_1mm_1deg,
            100.0 * r.planes_within_05mm_05deg,
            100.0 * r.tre_within_2x
        );
    }
    println!("\nPer plane: position mm (mean, p95, max), orientation ° (mean, p95, max), ≤1/1");
    for r in rows {
        for p in &r.detail.planes {
            let s =
                |x: &sim::run::campaign::Stats| format!("{:.3} {:.3} {:.3}", x.mean, x.p95, x.max);
            println!(
                "{:<10} {:<6} {:<18} {:>20} {:>20} {:>5.0}%",
                r.source,
                p.bone,
                p.name,
                s(&p.position_error_mm),
                s(&p.orientation_error_deg),
                100.0 * p.within_1mm_1deg
            );
        }
    }
    println!(
        "\nPer bone: registration angle ° and translation mm (mean, max), actual and predicted TRE mm (mean), actual ≤ 2× predicted; the angle's components (RMS °) about x, y, z"
    );
    for r in rows {
        for g in &r.detail.registration {
            let [x, y, z] = g.helical_rms_deg;
            println!(
                "{:<10} {:<6} {:>6.3} {:>6.3}  {:>6.3} {:>6.3}  {:>6.3} {:>6.3}  {:>4.0}%  {x:>6.3} {y:>6.3} {z:>6.3}",
                r.source,
                g.bone,
                g.angle_deg.mean,
                g.angle_deg.max,
                g.translation_mm.mean,
                g.translation_mm.max,
                g.actual_tre_mm.mean,
                g.predicted_tre_mm.mean,
                100.0 * g.within_twice_predicted
            );
        }
    }
    // Which way each bone errs where everything is on: the budget's "why".
    if let Some(all) = rows.iter().find(|r| r.source == "all") {
        for g in &all.detail.registration {
            let axis = nalgebra::Vector3::from(g.helical_rms_deg).imax();
            println!(
                "all: the {}'s registration errs most about {}: {:.2}° RMS",
                g.bone, ROTATIONS[axis], g.helical_rms_deg[axis]
            );
        }
    }
}

/// The rotations about the model frame's axes, in the surgeon's words.
const ROTATIONS: [&str; 3] = [
    "x (mediolateral axis: flexion–extension, the tibia's slope)",
    "y (anteroposterior axis: varus–valgus)",
    "z (proximodistal axis: internal–external rotation)",
];

pub fn run(a: &Args) -> Result<(), sim::Error> {
    let mut world = sim::realism::WorldErrors::load(&a.world)?;
    a.instrument.apply(&mut world);
    let base = SurgeryOptions {
        plans: a.plan.clone(),
        seed: a.first_seed,
        points: a.points,
        noise_mm: world.digitizer.noise_95_mm,
        outliers: 0.1,
        landmark_error_mm: 3.0,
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
        // One protocol for every row, so that the rows differ by the world alone.
        pattern: a
            .pattern
            .pattern
            .unwrap_or(sim::digitizer::Pattern::OffCartilage),
    };
    let go = || run_budget(&base, &world, a.runs, a.first_seed, &a.out, true);
    let rows = match a.jobs {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build()
            .map_err(|e| sim::Error::Setup(format!("--jobs: {e}")))?
            .install(go)?,
        None => go()?,
    };
    let path = a.out.join("budget.json");
    let text = serde_json::to_string_pretty(&rows).map_err(|e| sim::Error::Setup(e.to_string()))?;
    registration::io::write_atomic(&path, (text + "\n").as_bytes())
        .map_err(|e| sim::Error::Setup(format!("{}: {e}", path.display())))?;
    // The pictures and the pages, next to the JSON (docs/accuracy.md).
    let files = sim::run::budget_plots::write_budget_plots(&a.out, &rows)?;
    print(&rows);
    println!(
        "\n{} surgeries in {:.0} s ({:.1} per minute)",
        rows.iter().map(|r| r.runs).sum::<usize>(),
        rows.first().map_or(0.0, |r| r.detail.wall_s),
        rows.iter().map(|r| r.runs).sum::<usize>() as f64 * 60.0
            / rows.first().map_or(1.0, |r| r.detail.wall_s.max(1e-9))
    );
    let workers = a.jobs.map_or_else(rayon::current_num_threads, |n| n.max(1));
    println!("{}", sim::run::peak_memory(workers));
    println!("report: {}", path.display());
    if let Some(page) = files.last() {
        println!("page: {}", page.display());
    }
    Ok(())
}
