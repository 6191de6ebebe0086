//! The operator's vocabulary and its iceoryx2 request–response service (`tka/operator`), both
//! ends: [`OperatorCommand`] and the text commands that name them ([`parse_command`]), their
//! one-byte codes ([`command_code`]), the payloads ([`OperatorRequest`], [`OperatorResponse`]),
//! the client ([`send_over_ipc`], what `tka-controller op` and the simulator's operator use) and
//! the server ([`spawn_server`], which the controller answers from its loop).
//!
//! Commands (one per line; case-insensitive):
//! `start`, `pause`, `resume`, `abort`, `accept`, `jog free|translation|plane`, `jog off`,
//! `enable on|off` (the enabling device held or released), `power on`, `reset`, `estop`,
//! `estop release`, `quit`.

use iceoryx2::prelude::*;

/// Default iceoryx2 service name of the operator interface.
pub const DEFAULT_SERVICE: &str = "tka/operator";

/// Constraint of the force-guided jog.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum JogMode {
    /// Six degrees of freedom.
    Free,
    /// Translation only, orientation held.
    Translation,
    /// Within the current resection plane and its boundary.
    InPlane,
}

/// A command from the operator (stdin or the iceoryx2 operator service).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum OperatorCommand {
    /// Start the job (from Ready).
    Start,
    /// Pause the job (from Executing).
    Pause,
    /// Resume the job (from Paused).
    Resume,
    /// Abandon the job.
    Abort,
    /// Enter force-guided jog.
    JogOn(JogMode),
    /// Leave force-guided jog.
    JogOff,
    /// The enabling device is held.
    EnableHeld,
    /// The enabling device is released.
    EnableReleased,
    /// Reset a latched stop or fault (accepted only once the cause is gone); after start-up,
    /// the same as [`OperatorCommand::PowerOn`].
    Reset,
    /// Power the drives after start-up: clears the gate's start-up latch (the drives are off
    /// from boot until this, or a `Reset`). Motion still needs the enabling device and a
    /// command.
    PowerOn,
    /// Emergency stop (category 0).
    EStop,
    /// Release the emergency stop button (motion still needs a reset).
    EStopReleased,
    /// Accept the new registration that paused the job.
    AcceptRegistration,
    /// End the run: a category 1 stop, the drives off, then exit.
    Quit,
}

impl OperatorCommand {
    /// Whether the command only ever stops or holds motion (an e-stop, a pause, leaving jog,
    /// releasing the enabling device, ending the job or the run): one carried out late is
    /// still safe, where a late `start` or `resume` would move the arm when nobody expects it.
    pub fn only_stops(self) -> bool {
        match self {
            OperatorCommand::Pause
            | OperatorCommand::Abort
            | OperatorCommand::JogOff
            | OperatorCommand::EnableReleased
            | OperatorCommand::EStop
            | OperatorCommand::Quit => true,
            OperatorCommand::Start
            | OperatorCommand::Resume
            | OperatorCommand::JogOn(_)
            | OperatorCommand::EnableHeld
            | OperatorCommand::Reset
            | OperatorCommand::PowerOn
            | OperatorCommand::EStopReleased
            | OperatorCommand::AcceptRegistration => false,
        }
    }

    /// Stable snake-case name for logs (`power_on`, `start`, `enable_on`, …).
    pub fn name(self) -> &'static str {
        match self {
            OperatorCommand::Start => "start",
            OperatorCommand::Pause => "pause",
            OperatorCommand::Resume => "resume",
            OperatorCommand::Abort => "abort",
            OperatorCommand::JogOn(JogMode::Free) => "jog_free",
            OperatorCommand::JogOn(JogMode::Translation) => "jog_translation",
            OperatorCommand::JogOn(JogMode::InPlane) => "jog_plane",
            OperatorCommand::JogOff => "jog_off",
            OperatorCommand::EnableHeld => "enable_on",
            OperatorCommand::EnableReleased => "enable_off",
            OperatorCommand::Reset => "reset",
            OperatorCommand::PowerOn => "power_on",
            OperatorCommand::EStop => "estop",
            OperatorCommand::EStopReleased => "estop_release",
            OperatorCommand::AcceptRegistration => "accept",
            OperatorCommand::Quit => "quit",
        }
    }
}

/// Why a line is not a command.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown operator command {0:?}: expected start, pause, resume, abort, accept, jog free|translation|plane|off, enable on|off, power on, reset, estop, estop release, quit"
)]
pub struct ParseCommandError(pub String);

/// Parses one command line.
pub fn parse_command(line: &str) -> Result<OperatorCommand, ParseCommandError> {
    let words: Vec<String> = line
        .split_whitespace()
        .map(str::to_ascii_lowercase)
        .collect();
    let words: Vec<&str> = words.iter().map(String::as_str).collect();
    let cmd = match words.as_slice() {
        ["start"] => OperatorCommand::Start,
        ["pause"] => OperatorCommand::Pause,
        ["resume"] => OperatorCommand::Resume,
        ["abort"] => OperatorCommand::Abort,
        ["accept"] => OperatorCommand::AcceptRegistration,
        ["jog", "free"] => OperatorCommand::JogOn(JogMode::Free),
        ["jog", "translation"] => OperatorCommand::JogOn(JogMode::Translation),
        ["jog", "plane"] | ["jog", "in-plane"] => OperatorCommand::JogOn(JogMode::InPlane),
        ["jog", "off"] => OperatorCommand::JogOff,
        ["enable", "on"] | ["enable", "held"] => OperatorCommand::EnableHeld,
        ["enable", "off"] | ["enable", "released"] => OperatorCommand::EnableReleased,
        ["reset"] => OperatorCommand::Reset,
        ["power", "on"] | ["power-on"] => OperatorCommand::PowerOn,
        ["estop"] | ["e-stop"] => OperatorCommand::EStop,
        ["estop", "release"] => OperatorCommand::EStopReleased,
        ["quit"] | ["exit"] => OperatorCommand::Quit,
        _ => return Err(ParseCommandError(line.trim().to_string())),
    };
    Ok(cmd)
}

/// Wire code of a command (for the iceoryx2 service).
pub fn command_code(cmd: OperatorCommand) -> u8 {
    match cmd {
        OperatorCommand::Start => 1,
        OperatorCommand::Pause => 2,
        OperatorCommand::Resume => 3,
        OperatorCommand::Abort => 4,
        OperatorCommand::JogOn(JogMode::Free) => 5,
        OperatorCommand::JogOn(JogMode::Translation) => 6,
        OperatorCommand::JogOn(JogMode::InPlane) => 7,
        OperatorCommand::JogOff => 8,
        OperatorCommand::EnableHeld => 9,
        OperatorCommand::EnableReleased => 10,
        OperatorCommand::Reset => 11,
        OperatorCommand::EStop => 12,
        OperatorCommand::EStopReleased => 13,
        OperatorCommand::AcceptRegistration => 14,
        OperatorCommand::Quit => 15,
        OperatorCommand::PowerOn => 16,
    }
}

/// The command of a wire code.
pub fn command_from_code(code: u8) -> Option<OperatorCommand> {
    const ALL: [OperatorCommand; 16] = [
        OperatorCommand::Start,
        OperatorCommand::Pause,
        OperatorCommand::Resume,
        OperatorCommand::Abort,
        OperatorCommand::JogOn(JogMode::Free),
        OperatorCommand::JogOn(JogMode::Translation),
        OperatorCommand::JogOn(JogMode::InPlane),
        OperatorCommand::JogOff,
        OperatorCommand::EnableHeld,
        OperatorCommand::EnableReleased,
        OperatorCommand::Reset,
        OperatorCommand::EStop,
        OperatorCommand::EStopReleased,
        OperatorCommand::AcceptRegistration,
        OperatorCommand::Quit,
        OperatorCommand::PowerOn,
    ];
    ALL.into_iter().find(|c| command_code(*c) == code)
}

/// An operator request on the iceoryx2 service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("tka_operator_request_v1")]
#[repr(C)]
pub struct OperatorRequest {
    /// See [`command_code`].
    pub code: u8,
}

/// The loop's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("tka_operator_response_v1")]
#[repr(C)]
pub struct OperatorResponse {
    /// 1 = taken, 0 = refused, 2 = unknown command, 3 = the loop did not answer in time.
    pub status: u8,
    /// Why, as UTF-8, zero-padded (the refusal's reason or the resulting mode).
    pub text: [u8; 95],
}

impl OperatorResponse {
    /// A response with `status` and `text` (truncated to fit).
    pub fn new(status: u8, text: &str) -> Self {
        let mut buf = [0u8; 95];
        let n = text.len().min(buf.len());
        buf[..n].copy_from_slice(&text.as_bytes()[..n]);
        Self { status, text: buf }
    }

    /// The text, up to the first zero.
    pub fn text(&self) -> String {
        let end = self
            .text
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(self.text.len());
        String::from_utf8_lossy(&self.text[..end]).into_owned()
    }
}

/// Serves the iceoryx2 operator service on `service` until `stop` is set, answering each
/// request with `answer(command)` (the controller forwards it to its loop). Creates its node in its own thread
/// (iceoryx2 ports are not `Send`). If the service cannot be set up or fails later, the
/// thread calls `failed` with why before it ends with that error: the remote operator is gone,
/// and the caller must not learn of it only when the thread is joined.
pub fn spawn_server<F, G>(
    config: iceoryx2::config::Config,
    service: String,
    answer: F,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    failed: G,
) -> std::io::Result<std::thread::JoinHandle<Result<(), String>>>
where
    F: FnMut(OperatorCommand) -> OperatorResponse + Send + 'static,
    G: FnOnce(&str) + Send + 'static,
{
    std::thread::Builder::new()
        .name("tka-operator-ipc".into())
        .spawn(move || {
            let served = serve(&config, &service, answer, &stop);
            if let Err(why) = &served {
                failed(why);
            }
            served
        })
}

fn serve<F>(
    config: &iceoryx2::config::Config,
    service: &str,
    mut answer: F,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<(), String>
where
    F: FnMut(OperatorCommand) -> OperatorResponse,
{
    // The session handles SIGINT/SIGTERM itself (a controlled stop): iceoryx2 must not.
    let node = NodeBuilder::new()
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| format!("operator service node: {e:?}"))?;
    let name: ServiceName = service
        .try_into()
        .map_err(|e| format!("operator service name {service:?}: {e:?}"))?;
    let svc = node
        .service_builder(&name)
        .request_response::<OperatorRequest, OperatorResponse>()
        .open_or_create()
        .map_err(|e| format!("operator service {service:?}: {e:?}"))?;
    let server = svc
        .server_builder()
        .create()
        .map_err(|e| format!("operator server: {e:?}"))?;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        match server.receive() {
            Ok(Some(active)) => {
                let resp = match command_from_code(active.code) {
                    None => OperatorResponse::new(2, "unknown command code"),
                    Some(cmd) => answer(cmd),
                };
                let _ = active.send_copy(resp);
            }
            Ok(None) => std::thread::sleep(std::time::Duration::from_millis(5)),
            Err(e) => return Err(format!("operator service receive: {e:?}")),
        }
    }
    Ok(())
}

/// Sends one command to a running controller over iceoryx2 and waits for its answer.
pub fn send_over_ipc(
    config: &iceoryx2::config::Config,
    service: &str,
    cmd: OperatorCommand,
    timeout: std::time::Duration,
) -> Result<OperatorResponse, String> {
    let node = NodeBuilder::new()
        .config(config)
        .create::<ipc::Service>()
        .map_err(|e| format!("node: {e:?}"))?;
    let name: ServiceName = service
        .try_into()
        .map_err(|e| format!("service name {service:?}: {e:?}"))?;
    let svc = node
        .service_builder(&name)
        .request_response::<OperatorRequest, OperatorResponse>()
        .open()
        .map_err(|e| format!("no controller serves {service:?}: {e:?}"))?;
    let client = svc
        .client_builder()
        .create()
        .map_err(|e| format!("client: {e:?}"))?;
    let pending = client
        .send_copy(OperatorRequest {
            code: command_code(cmd),
        })
        .map_err(|e| format!("send: {e:?}"))?;
    let deadline = std::time::Instant::now() + timeout;
    while std::time::Instant::now() < deadline {
        if let Some(resp) = pending.receive().map_err(|e| format!("receive: {e:?}"))? {
            return Ok(*resp);
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    Err(format!("no answer within {} ms", timeout.as_millis()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_command_parses_and_round_trips_its_code() {
        for line in [
            "start",
            "pause",
            "resume",
            "abort",
            "accept",
            "jog free",
            "jog translation",
            "JOG PLANE",
            "jog off",
            "enable on",
            "enable off",
            "reset",
            "power on",
            "estop",
            "estop release",
            "quit",
        ] {
            let cmd = parse_command(line).unwrap();
            assert_eq!(command_from_code(command_code(cmd)), Some(cmd), "{line}");
        }
        assert!(parse_command("jog sideways").is_err());
        assert!(parse_command("").is_err());
        assert_eq!(command_from_code(0), None);
    }

    #[test]
    fn response_text_is_truncated_not_overflowed() {
        let long = "x".repeat(300);
        assert_eq!(OperatorResponse::new(1, &long).text().len(), 95);
        assert_eq!(OperatorResponse::new(0, "refused").text(), "refused");
    }
}
