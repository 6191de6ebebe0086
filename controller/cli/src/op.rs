//! `tka-controller op COMMAND…`: sends one operator command (`start`, `pause`, `resume`,
//! `abort`, `accept`, `jog free|translation|plane|off`, `enable on|off`, `reset`, `estop`,
//! `estop release`, `quit`) to a running `tka-controller run` over iceoryx2, and prints its
//! answer. Exit code 0 when taken, 1 when refused, 2 when nobody answered.

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use controller::operator::{self, parse_command};
use wire::ipc::Isolation;

#[derive(Debug, Args)]
pub struct OpArgs {
    /// The command, e.g. `start` or `jog plane`.
    #[arg(required = true, num_args = 1..)]
    words: Vec<String>,
    /// Operator service name.
    #[arg(long, default_value = operator::DEFAULT_SERVICE)]
    service: String,
    /// How long to wait for the answer, ms.
    #[arg(long, default_value_t = 2000)]
    timeout_ms: u64,
}

pub fn run(a: &OpArgs) -> ExitCode {
    let cmd = match parse_command(&a.words.join(" ")) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("tka-controller op: {e}");
            return ExitCode::from(2);
        }
    };
    let config = match wire::ipc::config(Isolation::from_env().as_ref()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("tka-controller op: {e}");
            return ExitCode::from(2);
        }
    };
    match operator::send_over_ipc(
        &config,
        &a.service,
        cmd,
        Duration::from_millis(a.timeout_ms),
    ) {
        Ok(r) if r.status == 1 => {
            println!("taken: {}", r.text());
            ExitCode::SUCCESS
        }
        Ok(r) if r.status == 0 => {
            println!("refused: {}", r.text());
            ExitCode::from(1)
        }
        Ok(r) => {
            println!("not carried out: {}", r.text());
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("tka-controller op: {e}");
            ExitCode::from(2)
        }
    }
}
