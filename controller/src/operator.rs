//! The operator's interface: text commands on stdin, or the same commands over an iceoryx2
//! request–response service (`tka/operator`), both forwarded to the loop through one bounded
//! channel. Each request gets an answer: what the loop did with it (taken, refused and why).
//!
//! Commands (one per line; case-insensitive):
//! `start`, `pause`, `resume`, `abort`, `accept`, `jog free|translation|plane`, `jog off`,
//! `enable on|off` (the enabling device held or released), `power on`, `reset`, `estop`,
//! `estop release`, `quit`.
//!
//! With `--backend serial` the e-stop and the enabling device are hardware inputs: `estop` is
//! taken, `estop release` and `enable on|off` are refused (`controller::app::inputs`).

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};

pub use wire::operator::{
    DEFAULT_SERVICE, OperatorRequest, OperatorResponse, ParseCommandError, command_code,
    command_from_code, parse_command, send_over_ipc,
};

use crate::modes::OperatorCommand;

/// Capacity of the operator → loop channel.
pub const CHANNEL_CAPACITY: usize = 64;

/// What the loop did with a command; sent back on the reply channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reply {
    /// The command.
    pub command: OperatorCommand,
    /// It was carried out (or noted).
    pub taken: bool,
    /// The refusal's reason, or the mode after the command.
    pub text: &'static str,
}

/// The loop's end of the operator interface.
#[derive(Debug)]
pub struct OperatorPort {
    commands: Receiver<OperatorCommand>,
    replies: Sender<Reply>,
}

/// The other end: what stdin readers and the iceoryx2 server use.
#[derive(Debug, Clone)]
pub struct OperatorClient {
    commands: Sender<OperatorCommand>,
    replies: Receiver<Reply>,
}

/// A connected pair.
pub fn channel() -> (OperatorPort, OperatorClient) {
    let (ctx, crx) = bounded(CHANNEL_CAPACITY);
    let (rtx, rrx) = bounded(CHANNEL_CAPACITY);
    (
        OperatorPort {
            commands: crx,
            replies: rtx,
        },
        OperatorClient {
            commands: ctx,
            replies: rrx,
        },
    )
}

impl OperatorPort {
    /// The next pending command, without waiting.
    pub fn try_next(&self) -> Option<OperatorCommand> {
        self.commands.try_recv().ok()
    }

    /// Answers a command, without waiting (a full reply channel drops the answer).
    pub fn reply(&self, reply: Reply) {
        let _ = self.replies.try_send(reply);
    }
}

impl OperatorClient {
    /// Sends a command to the loop; `false` when the channel is full or the loop is gone.
    pub fn send(&self, cmd: OperatorCommand) -> bool {
        !matches!(
            self.commands.try_send(cmd),
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_))
        )
    }

    /// Sends a command and waits up to `timeout` for the loop's answer to it.
    pub fn request(&self, cmd: OperatorCommand, timeout: std::time::Duration) -> Option<Reply> {
        // Answers to earlier commands that nobody waited for are stale.
        while self.replies.try_recv().is_ok() {}
        if !self.send(cmd) {
            return None;
        }
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.checked_duration_since(std::time::Instant::now())?;
            match self.replies.recv_timeout(left) {
                Ok(r) if r.command == cmd => return Some(r),
                Ok(_) => continue,
                Err(_) => return None,
            }
        }
    }
}

/// Reads commands from stdin until EOF or `quit`, forwarding them and printing the answers.
pub fn spawn_stdin_reader(client: OperatorClient) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("tka-operator-stdin".into())
        .spawn(move || {
            let stdin = std::io::stdin();
            let mut line = String::new();
            loop {
                line.clear();
                match stdin.read_line(&mut line) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
                if line.trim().is_empty() || line.trim_start().starts_with('#') {
                    continue;
                }
                match parse_command(&line) {
                    Ok(cmd) => match client.request(cmd, std::time::Duration::from_millis(500)) {
                        Some(r) if r.taken => eprintln!("operator: {} → {}", line.trim(), r.text),
                        Some(r) => eprintln!("operator: {} refused: {}", line.trim(), r.text),
                        None => {
                            eprintln!("operator: {} not answered (loop busy or gone)", line.trim())
                        }
                    },
                    Err(e) => eprintln!("operator: {e}"),
                }
                if matches!(parse_command(&line), Ok(OperatorCommand::Quit)) {
                    break;
                }
            }
        })
}

/// Serves the iceoryx2 operator service on `service` until `stop` is set, forwarding each
/// request to the loop and answering with the loop's reply ([`wire::operator::spawn_server`]).
pub fn spawn_ipc_server(
    config: iceoryx2::config::Config,
    service: String,
    client: OperatorClient,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::io::Result<std::thread::JoinHandle<Result<(), String>>> {
    let answer = move |cmd| match client.request(cmd, std::time::Duration::from_millis(500)) {
        Some(r) => OperatorResponse::new(u8::from(r.taken), r.text),
        None => OperatorResponse::new(3, "the loop did not answer"),
    };
    wire::operator::spawn_server(config, service, answer, stop)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_waits_for_the_matching_reply() {
        let (port, client) = channel();
        let loop_side = std::thread::spawn(move || {
            loop {
                if let Some(cmd) = port.try_next() {
                    port.reply(Reply {
                        command: cmd,
                        taken: cmd != OperatorCommand::Resume,
                        text: "answer",
                    });
                    if cmd == OperatorCommand::Resume {
                        break;
                    }
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        });
        let t = std::time::Duration::from_secs(2);
        assert!(client.request(OperatorCommand::Start, t).unwrap().taken);
        assert!(!client.request(OperatorCommand::Resume, t).unwrap().taken);
        loop_side.join().unwrap();
        // Nobody answers any more.
        assert_eq!(
            client.request(OperatorCommand::Pause, std::time::Duration::from_millis(20)),
            None
        );
    }
}
