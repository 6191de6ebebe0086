//! `tka-sim`: bone models, digitizing, simulated cutting runs and the simulated surgery.
//!
//! Each subcommand lives in its own file next to this one; `main` only parses and dispatches.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bone;
mod cut;
mod digitize;
mod faults;
mod surgery;

/// The TKA simulator's command line.
#[derive(Debug, Parser)]
#[command(
    name = "tka-sim",
    version,
    about = "Simulated bones, digitizer, cutting and surgery"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Write a bone's CT-derived model: contour points on 1 mm slices (PLY) and its surface (STL).
    Bone(bone::Args),
    /// Digitize a bone placed at a true pose: points, landmarks, and the truth to score against.
    Digitize(digitize::Args),
    /// Cut the plan's planes with the exact registration and measure the machining error.
    Cut(cut::Args),
    /// The simulated TKA end to end: digitize, register (its own processes, over iceoryx2),
    /// mill every plane, measure.
    Surgery(surgery::Args),
    /// The fault campaign: inject every fault, check the reaction, stop time, cut and log.
    Faults(faults::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bone(args) => bone::run(&args),
        Command::Digitize(args) => digitize::run(&args),
        Command::Cut(args) => cut::run(&args).map_err(Into::into),
        Command::Surgery(args) => surgery::run(&args).map_err(Into::into),
        Command::Faults(args) => faults::run(&args).map_err(Into::into),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tka-sim: {e}");
            ExitCode::FAILURE
        }
    }
}
