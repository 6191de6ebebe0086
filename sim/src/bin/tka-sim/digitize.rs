//! `tka-sim digitize`: places a bone at a true pose in the robot frame and digitizes it as the
//! surgeon would — points over the chosen regions, the four landmarks — writing the CSV files
//! `tka-register` reads and `truth.json` to score the registration against.

use std::path::PathBuf;

use sim::bone::{Bone, BoneShape};
use sim::digitizer::{
    Digitizer, DigitizerConfig, describe_regions, plan_placement, read_pose, write_case,
};

use crate::bone::BoneSize;

/// Options of `tka-sim digitize`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("pose_source").required(true).args(["pose", "pose_default"])))]
pub struct Args {
    /// Which bone: femur or tibia.
    #[arg(long)]
    bone: Bone,
    #[command(flatten)]
    size: BoneSize,
    /// The true pose: JSON with "robot_from_ct", a 4×4 row-major matrix in mm.
    #[arg(long)]
    pose: Option<PathBuf>,
    /// Use the default pose: the bone on the table in front of the arm, as its plan places it
    /// (`default_robot_from_ct_mm` of `--plan`).
    #[arg(long)]
    pose_default: bool,
    /// The plan whose default placement `--pose-default` uses [default: data/plans/BONE.toml].
    #[arg(long)]
    plan: Option<PathBuf>,
    /// Number of surface points.
    #[arg(long, default_value_t = 200)]
    points: usize,
    /// Regions to sample, comma separated [default: the accessible ones].
    #[arg(long, value_delimiter = ',')]
    regions: Vec<u8>,
    /// Instrument noise, mm: 95% of 3D errors below it (σ per axis = noise / 2.7955).
    #[arg(long, default_value_t = 0.3)]
    noise_mm: f64,
    /// Share of the points that are outliers (off the bone: cartilage, soft tissue).
    #[arg(long, default_value_t = 0.1)]
    outliers: f64,
    /// Nearest an outlier lies outside the bone, along its normal, mm.
    #[arg(long, default_value_t = 2.0)]
    outlier_min_mm: f64,
    /// Farthest an outlier lies outside the bone, mm.
    #[arg(long, default_value_t = 6.0)]
    outlier_max_mm: f64,
    /// RMS distance along the surface between a touched landmark and the planned one, mm.
    #[arg(long, default_value_t = 2.0)]
    landmark_error_mm: f64,
    /// Share of the articular points (femur condyles and trochlea, tibial plateau) offset
    /// outward like cartilage (sub-millimetre outliers; 0 = off).
    #[arg(long, default_value_t = 0.0)]
    cartilage: f64,
    /// Smallest cartilage offset, mm.
    #[arg(long, default_value_t = 0.2)]
    cartilage_min_mm: f64,
    /// Largest cartilage offset, mm.
    #[arg(long, default_value_t = 1.0)]
    cartilage_max_mm: f64,
    /// `accessible`: uniformly over the regions; `off-cartilage`: the same, off the articular
    /// surfaces (the femur's condyles and trochlea, the tibial plateau).
    #[arg(long, value_enum, default_value = "accessible")]
    pattern: sim::digitizer::Pattern,
    /// Seed of the random stream: the same seed gives the same files.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for data.csv, data_landmarks.csv, model_landmarks.csv, fiducials.csv, truth.json.
    #[arg(long)]
    out: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let bone = args.size.bone(args.bone)?;
    let robot_from_ct =
        match &args.pose {
            Some(path) => read_pose(path)?,
            None => plan_placement(&args.plan.clone().unwrap_or_else(|| {
                PathBuf::from(format!("data/plans/{}.toml", args.bone.name()))
            }))?,
        };
    let config = DigitizerConfig {
        points: args.points,
        regions: args.regions.clone(),
        noise_95_m: args.noise_mm * 1e-3,
        outlier_fraction: args.outliers,
        outlier_offset_m: (args.outlier_min_mm * 1e-3, args.outlier_max_mm * 1e-3),
        landmark_error_m: args.landmark_error_mm * 1e-3,
        cartilage: sim::digitizer::Cartilage {
            fraction: args.cartilage,
            offset_m: (args.cartilage_min_mm * 1e-3, args.cartilage_max_mm * 1e-3),
        },
        cartilage_layer: None,
        pattern: args.pattern,
        seed: args.seed,
    };
    config.validate(args.bone)?;
    let case = Digitizer::new(&bone).digitize(&robot_from_ct, &config)?;
    write_case(&args.out, &case, &config)?;

    let kind = bone.kind();
    println!(
        "{kind}: {} points from regions {} ({} outliers {}–{} mm off the bone), σ {:.4} mm per axis, seed {}",
        case.points_robot_m.len(),
        describe_regions(kind, &config.regions_for(kind)),
        case.outliers.len(),
        args.outlier_min_mm,
        args.outlier_max_mm,
        config.sigma_m() * 1e3,
        config.seed
    );
    if config.cartilage.is_on() {
        println!(
            "  {} cartilage-like points {}–{} mm off the articular surface",
            case.cartilage.len(),
            args.cartilage_min_mm,
            args.cartilage_max_mm
        );
    }
    for l in &case.landmarks {
        println!(
            "  landmark {:<32} picked {:.2} mm from the plan",
            l.name,
            (l.touched_ct_m - l.model_ct_m).norm() * 1e3
        );
    }
    println!(
        "wrote data.csv, data_landmarks.csv, model_landmarks.csv, fiducials.csv, truth.json in {}",
        args.out.display()
    );
    Ok(())
}
