//! `tka-sim basin`: the registration's basin experiment. Writes the cases (`OUT/cases.json`,
//! the models, the digitized points), registers each with our restart schemes, writes
//! `OUT/basin.json` and `OUT/basin.md`, and prints the success rate against the start angle
//! and the verdict's confusion table (docs/registration.md, "Far starts").

use std::path::PathBuf;

use registration::restarts::Restarts;
use registration::verdict::Criteria;
use sim::basin::{CaseConfig, ModelFile, run_ours, summarise, tables, write_cases, write_results};
use sim::bone::Bone;

/// Restart schemes to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SchemeArg {
    /// Ours: trimmed ICP and a growing schedule of rotations (the default of tka-register).
    Schedule,
    /// The paper's 0.5° restarts.
    Paper,
}

/// Options of `tka-sim basin`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Bones.
    #[arg(long, value_delimiter = ',', default_values = ["femur", "tibia"])]
    bone: Vec<Bone>,
    /// Points per digitization.
    #[arg(long, value_delimiter = ',', default_values_t = [100, 200])]
    points: Vec<usize>,
    /// Digitizations per bone and point count.
    #[arg(long, default_value_t = 20)]
    data_sets: usize,
    /// Starts per digitization, angle and offset.
    #[arg(long, default_value_t = 2)]
    starts: usize,
    /// Start angles, degrees.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0])]
    angles: Vec<f64>,
    /// Start offsets, mm.
    #[arg(long, value_delimiter = ',', default_values_t = [5.0, 15.0])]
    offsets: Vec<f64>,
    /// Digitizer noise, mm (95% of 3D errors below it).
    #[arg(long, default_value_t = 0.3)]
    noise_mm: f64,
    /// Share of gross outliers (2–6 mm off the bone).
    #[arg(long, default_value_t = 0.1)]
    outliers: f64,
    /// Share of the articular points offset like cartilage (0.2–1 mm).
    #[arg(long, default_value_t = 0.3)]
    cartilage: f64,
    /// Which bundled model file the cases register to.
    #[arg(long, value_enum, default_value = "stl")]
    model: ModelFile,
    /// Restart schemes, comma separated.
    #[arg(long, value_enum, value_delimiter = ',', default_values = ["schedule", "paper"])]
    restarts: Vec<SchemeArg>,
    /// Seed of the digitizations and starts.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where the bundled models are.
    #[arg(long, default_value = "data/bones")]
    bones_dir: PathBuf,
    /// Where the plans are (placement and targets).
    #[arg(long, default_value = "data/plans")]
    plans_dir: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out/basin")]
    out: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let config = CaseConfig {
        bones: args.bone.clone(),
        points: args.points.clone(),
        data_sets: args.data_sets,
        starts: args.starts,
        angles_deg: args.angles.clone(),
        offsets_mm: args.offsets.clone(),
        noise_mm: args.noise_mm,
        outliers: args.outliers,
        cartilage: args.cartilage,
        seed: args.seed,
        model: args.model,
        bones_dir: args.bones_dir.clone(),
        plans_dir: args.plans_dir.clone(),
        ..CaseConfig::default()
    };
    let set = write_cases(&config, &args.out)?;
    println!(
        "tka-sim basin: {} cases ({} digitizations) in {}",
        set.cases.len(),
        set.data_sets.len(),
        args.out.join("cases.json").display()
    );
    let schemes: Vec<Restarts> = args
        .restarts
        .iter()
        .map(|s| match s {
            SchemeArg::Schedule => Restarts::Schedule,
            SchemeArg::Paper => Restarts::Paper,
        })
        .collect();
    let outcomes = run_ours(&set, &schemes, &Criteria::default(), |done, total| {
        eprint!("\r  registered {done}/{total} digitizations");
    })?;
    eprintln!();
    let summaries = summarise(&set, &outcomes);
    let text = tables(&set, &outcomes, &summaries);
    write_results(&args.out, &outcomes, &summaries, &text)?;
    println!("{text}");
    println!(
        "wrote {} and {}",
        args.out.join("basin.json").display(),
        args.out.join("basin.md").display()
    );
    Ok(())
}
