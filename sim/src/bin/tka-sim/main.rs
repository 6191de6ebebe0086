//! `tka-sim`: bone models, digitizing, simulated cutting runs and the simulated surgery.
//!
//! Each subcommand lives in its own file next to this one; `main` only parses and dispatches.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod basin;
mod bone;
mod budget;
mod campaign;
mod ct_model;
mod cut;
mod devices;
mod digitize;
mod faults;
mod jog;
mod surgery;
mod world;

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
    /// The registration's basin experiment: success rate against the start angle, and how
    /// often its verdict is right (writes the cases for scripts/peers).
    Basin(basin::Args),
    /// Write a bone's CT-derived model: contour points on 1 mm slices (PLY) and its surface (STL).
    Bone(bone::Args),
    /// The true bone's surface and its CT model (the world's model error), as labelled PLY
    /// meshes for `tka-register experiment --model … --truth-surface …`.
    CtModel(ct_model::Args),
    /// Digitize a bone placed at a true pose: points, landmarks, and the truth to score against.
    Digitize(digitize::Args),
    /// Cut the plan's planes with the exact registration and measure the machining error.
    Cut(cut::Args),
    /// The simulated TKA end to end: digitize, register (its own processes, over iceoryx2),
    /// mill every plane, measure.
    Surgery(surgery::Args),
    /// Repeat the surgery with different seeds: the distribution of the errors.
    Campaign(campaign::Args),
    /// The simulated F/T sensor and servo controller on pseudo-terminals, the physical
    /// simulator behind them in real time, for `tka-controller run --backend serial`.
    Devices(devices::Args),
    /// A line fault or a hardware input (e-stop, enabling device) for the running devices.
    Inject(devices::InjectArgs),
    /// The error budget: the surgery with no error source, each alone, and all together.
    Budget(budget::Args),
    /// Force-guided jog: scripted hand pushes in each constraint mode, and its safe edges.
    Jog(jog::Args),
    /// The fault campaign: inject every fault, check the reaction, stop time, cut and log.
    Faults(faults::Args),
}

fn main() -> ExitCode {
    // Output piped into `head` and the like: end quietly on a closed pipe, as Unix tools do,
    // instead of panicking in `println!`.
    // SAFETY: restores the default action of SIGPIPE before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inject(args) => return devices::inject(&args),
        Command::Devices(args) => devices::run(&args).map_err(Into::into),
        Command::Basin(args) => basin::run(&args),
        Command::Bone(args) => bone::run(&args),
        Command::Digitize(args) => digitize::run(&args),
        Command::CtModel(args) => ct_model::run(&args),
        Command::Cut(args) => cut::run(&args).map_err(Into::into),
        Command::Surgery(args) => surgery::run(&args).map_err(Into::into),
        Command::Campaign(args) => campaign::run(&args).map_err(Into::into),
        Command::Budget(args) => budget::run(&args).map_err(Into::into),
        Command::Jog(args) => jog::run(&args).map_err(Into::into),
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
