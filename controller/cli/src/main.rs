//! `tka-controller`: the controller executable. Subcommands: `run` (the real-time loop),
//! `op` (send an operator command to a running loop), `kin fk|ik` (Puma 560 kinematics over
//! JSON lines) and `plan` (resection plan → checked, timed milling passes). The dispatch stays
//! thin: each subcommand lives in its own module.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod kin;
mod op;
mod plan;
#[cfg(feature = "report")]
mod report;
mod run;

// Counts the loop thread's heap allocations after start-up (STATS.json
// `allocations_after_start`); other threads are not counted.
#[global_allocator]
static ALLOC: controller::rt::alloc::CountingAllocator = controller::rt::alloc::CountingAllocator;

#[derive(Debug, Parser)]
#[command(
    name = "tka-controller",
    version,
    about = "Robot-assisted TKA controller"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The real-time control loop.
    Run(run::RunArgs),
    /// Send an operator command to a running loop (over iceoryx2).
    Op(op::OpArgs),
    /// Puma 560 kinematics over JSON lines on stdin/stdout.
    #[command(subcommand)]
    Kin(kin::KinCommand),
    /// Turn a resection plan into checked, timed milling passes.
    Plan(plan::PlanArgs),
    /// Draw a run's report from its telemetry log: modes, timing, force, speed (HTML + PNG).
    #[cfg(feature = "report")]
    Report(report::ReportArgs),
}

fn main() -> ExitCode {
    // Output piped into `head` and the like: end quietly on a closed pipe, as Unix tools do,
    // instead of panicking in `println!`.
    // SAFETY: restores the default action of SIGPIPE before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    match cli.command {
        Command::Run(r) => run::run(&r),
        Command::Op(o) => op::run(&o),
        Command::Kin(k) => kin::run(k),
        Command::Plan(p) => plan::run(&p),
        #[cfg(feature = "report")]
        Command::Report(r) => report::run(&r),
    }
}
