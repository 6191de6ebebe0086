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

/// How long a client waits for the loop's answer (stdin, the iceoryx2 server), and the age
/// beyond which the loop no longer carries out a command that could start motion: its sender
/// has stopped waiting and reported it "not answered" (commands queued while the loop was
/// still starting up, or stalled, ran later, when nobody expected them).
pub const ANSWER_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(500);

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
    commands: Receiver<Request>,
    /// One reply channel per client, by its index.
    replies: heapless::Vec<Sender<Reply>, MAX_CLIENTS>,
}

/// Clients one port serves at most (stdin and the iceoryx2 server, with room).
pub const MAX_CLIENTS: usize = 4;

/// A command and the client it came from (the one its answer goes back to).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    /// The command.
    pub command: OperatorCommand,
    /// The client's index.
    pub client: u8,
    /// When the client sent it.
    pub sent: std::time::Instant,
}

impl Request {
    /// Whether its sender has given up waiting for the answer ([`ANSWER_TIMEOUT`]).
    pub fn abandoned(&self) -> bool {
        self.sent.elapsed() > ANSWER_TIMEOUT
    }
}

/// The other end: what a stdin reader or the iceoryx2 server uses. Each has its own reply
/// channel (not `Clone`: two readers of one reply channel took each other's answers — an
/// `op resume` reported "not answered" while the arm resumed).
#[derive(Debug)]
pub struct OperatorClient {
    commands: Sender<Request>,
    replies: Receiver<Reply>,
    index: u8,
}

/// A connected pair: the port and one client.
pub fn channel() -> (OperatorPort, OperatorClient) {
    let (port, clients) = channels::<1>();
    let [client] = clients;
    (port, client)
}

/// The port and `N` clients (at most [`MAX_CLIENTS`]; more are not served: their commands
/// are refused as a full channel), each with its own reply channel.
pub fn channels<const N: usize>() -> (OperatorPort, [OperatorClient; N]) {
    let (ctx, crx) = bounded(CHANNEL_CAPACITY);
    let mut replies = heapless::Vec::new();
    let clients = core::array::from_fn(|i| {
        let (rtx, rrx) = bounded(CHANNEL_CAPACITY);
        let served = replies.push(rtx).is_ok();
        OperatorClient {
            // A client the port cannot answer gets no way to send either.
            commands: if served { ctx.clone() } else { bounded(0).0 },
            replies: rrx,
            index: i as u8,
        }
    });
    (
        OperatorPort {
            commands: crx,
            replies,
        },
        clients,
    )
}

impl OperatorPort {
    /// The next pending command, without waiting.
    pub fn try_next(&self) -> Option<Request> {
        self.commands.try_recv().ok()
    }

    /// Answers a command to the client it came from, without waiting (a full reply channel
    /// drops the answer).
    pub fn reply(&self, to: u8, reply: Reply) {
        if let Some(r) = self.replies.get(usize::from(to)) {
            let _ = r.try_send(reply);
        }
    }
}

impl OperatorClient {
    /// Sends a command to the loop; `false` when the channel is full or the loop is gone.
    pub fn send(&self, cmd: OperatorCommand) -> bool {
        let request = Request {
            command: cmd,
            client: self.index,
            sent: std::time::Instant::now(),
        };
        !matches!(
            self.commands.try_send(request),
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_))
        )
    }

    /// [`send`](Self::send), stamped as sent at `sent` (tests: a command that waited).
    #[cfg(test)]
    pub(crate) fn send_at(&self, cmd: OperatorCommand, sent: std::time::Instant) -> bool {
        let request = Request {
            command: cmd,
            client: self.index,
            sent,
        };
        self.commands.try_send(request).is_ok()
    }

    /// The next answer, without waiting (tests).
    #[cfg(test)]
    pub(crate) fn try_reply(&self) -> Option<Reply> {
        self.replies.try_recv().ok()
    }

    /// Sends a command and waits up to `timeout` for the loop's answer to it.
    pub fn request(&self, cmd: OperatorCommand, timeout: std::time::Duration) -> Option<Reply> {
        // Answers to this client's earlier commands that it gave up waiting for are stale.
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
                    Ok(cmd) => match client.request(cmd, ANSWER_TIMEOUT) {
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
///
/// If the service cannot be set up or fails, the remote operator — with the emulated or
/// simulated backends, whose e-stop is software, the remote e-stop — is gone: the failure is
/// said on stderr at once and the job is paused (`pause`, which only stops). Before, the
/// thread ended with its error unread and the run went on without anyone able to stop it
/// remotely.
pub fn spawn_ipc_server(
    config: iceoryx2::config::Config,
    service: String,
    client: OperatorClient,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::io::Result<std::thread::JoinHandle<Result<(), String>>> {
    let client = std::sync::Arc::new(client);
    let asking = client.clone();
    let answer = move |cmd| match asking.request(cmd, ANSWER_TIMEOUT) {
        Some(r) => OperatorResponse::new(u8::from(r.taken), r.text),
        None => OperatorResponse::new(3, "the loop did not answer"),
    };
    let failed = move |why: &str| {
        eprintln!("operator: the iceoryx2 operator service failed ({why}): pausing the job");
        client.send(OperatorCommand::Pause);
    };
    wire::operator::spawn_server(config, service, answer, stop, failed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_waits_for_the_matching_reply() {
        let (port, client) = channel();
        let loop_side = std::thread::spawn(move || {
            loop {
                if let Some(Request {
                    command: cmd,
                    client,
                    ..
                }) = port.try_next()
                {
                    port.reply(
                        client,
                        Reply {
                            command: cmd,
                            taken: cmd != OperatorCommand::Resume,
                            text: "answer",
                        },
                    );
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

    #[test]
    fn two_clients_each_get_their_own_answer() {
        // Stdin and the iceoryx2 server ask at once; the loop answers the second first. With
        // one shared reply channel either could take, or drain, the other's answer.
        let (port, [a, b]) = channels::<2>();
        let loop_side = std::thread::spawn(move || {
            for _ in 0..20 {
                let mut pending = Vec::new();
                while pending.len() < 2 {
                    if let Some(r) = port.try_next() {
                        pending.push(r);
                    }
                    std::thread::yield_now();
                }
                for r in pending.into_iter().rev() {
                    let reply = Reply {
                        command: r.command,
                        taken: true,
                        text: if r.client == 0 { "a" } else { "b" },
                    };
                    port.reply(r.client, reply);
                }
            }
        });
        let t = std::time::Duration::from_secs(5);
        let asker = std::thread::spawn(move || {
            (0..20)
                .map(|_| b.request(OperatorCommand::Pause, t).map(|r| r.text))
                .collect::<Vec<_>>()
        });
        let mine: Vec<_> = (0..20)
            .map(|_| a.request(OperatorCommand::Pause, t).map(|r| r.text))
            .collect();
        let theirs = asker.join().unwrap();
        loop_side.join().unwrap();
        assert!(mine.iter().all(|r| *r == Some("a")), "{mine:?}");
        assert!(theirs.iter().all(|r| *r == Some("b")), "{theirs:?}");
    }

    #[test]
    fn an_operator_service_that_cannot_run_pauses_the_job() {
        let (port, client) = channel();
        let iso = wire::ipc::Isolation::unique("op-fail");
        let config = wire::ipc::config(Some(&iso)).unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        // Not a service name iceoryx2 takes.
        let server = spawn_ipc_server(config, String::new(), client, stop).unwrap();
        let ended = server.join().unwrap();
        iso.cleanup();
        assert!(ended.is_err(), "{ended:?}");
        let asked = port.try_next().map(|r| r.command);
        assert_eq!(asked, Some(OperatorCommand::Pause));
    }
}
