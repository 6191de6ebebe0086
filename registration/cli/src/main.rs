//! `tka-register`: registers a CT bone model to digitized points (the paper's protocol),
//! evaluates a result against the truth, reproduces the paper's Tables 1–5, prepares models
//! before surgery, and publishes the result to the controller over iceoryx2.
//!
//! Bad input ends the program with a one-line reason on stderr and exit code 2; a failure of
//! the machinery (iceoryx2, a degenerate computation) with exit code 1; a re-registration
//! refused (the bone moved beyond the bounds, or the verdict refused it) with exit code 3.

mod args;
mod evaluate_cmd;
mod experiment_cmd;
mod prepare_cmd;
mod register_cmd;
mod reregister_cmd;
mod synthetic_cmd;

use clap::Parser;
use registration::Error;
use std::process::ExitCode;

/// Exit code of a refused re-registration.
const REFUSED: u8 = 3;

/// Keeps the memory the program frees for its next allocations instead of returning it to the
/// kernel. glibc serves blocks of 128 KiB and more with a fresh `mmap` each and unmaps them on
/// `free`, so every large buffer (a file's bytes, a surface's arrays, their temporaries) is
/// paid again page by page: on this VM a page fault costs ~3–4.5 µs (a 1 MiB array ~1 ms). A
/// registration from `femur.stl` faulted ~1,900 pages; this alone took ~300 of them off
/// (docs/registration.md, *Speed*). A short-lived process loses nothing by keeping them.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only sets the allocator's parameters; it is called before any other
    // thread exists, and the values are in range (blocks above 32 MiB still get their own
    // mapping: none of a registration's arrays is that large).
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
    }
}

fn main() -> ExitCode {
    keep_freed_memory();
    // Output piped into `head` and the like: end quietly on a closed pipe, as Unix tools do,
    // instead of panicking in `println!`.
    // SAFETY: restores the default action of SIGPIPE before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = args::Cli::parse();
    let accepted = |r: Result<(), Error>| r.map(|()| true);
    let result = match cli.command {
        args::Command::Register(a) => accepted(register_cmd::run(&a)),
        args::Command::Reregister(a) => reregister_cmd::run(&a),
        args::Command::Evaluate(a) => accepted(evaluate_cmd::run(&a)),
        args::Command::Experiment(a) => accepted(experiment_cmd::run(&a)),
        args::Command::Synthetic(a) => accepted(synthetic_cmd::run(&a)),
        args::Command::Prepare(a) => accepted(prepare_cmd::run(&a)),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(REFUSED),
        Err(e) => {
            let line = e.to_string().replace('\n', " ");
            eprintln!("tka-register: error: {line}");
            match e {
                Error::Ipc(_)
                | Error::Wire(registration::wire::Error::Ipc(_))
                | Error::Degenerate(_) => ExitCode::from(1),
                Error::MovedTooFar { .. } => ExitCode::from(REFUSED),
                _ => ExitCode::from(2),
            }
        }
    }
}
