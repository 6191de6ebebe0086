//! The iceoryx2 publish–subscribe link between `tka-register --publish` and the controller.
//!
//! One service per bone, `{service}/{bone}` (default `tka/registration/femur`,
//! `tka/registration/tibia`), carrying [`RegistrationMsg`] with history 1 and subscriber buffer 1:
//! the latest message of each bone wins and a late subscriber still gets it. At most one
//! publisher per bone: a second `tka-register` for the same bone is refused while the first runs.
//!
//! - [`Publisher`]: draws its [`PublisherId`] when created (a new identity per process and per
//!   publisher: its `sequence` starts at 1), publishes a result (next `sequence`), re-sends it
//!   as a heartbeat (default
//!   10 Hz, absolute deadlines, fresh `CLOCK_MONOTONIC` stamp, increasing `heartbeat`), and stops
//!   cleanly on SIGINT/SIGTERM (its node registers iceoryx2's termination handler).
//! - [`Subscriber`]: [`Subscriber::receive_latest`] is non-blocking and allocation-free while
//!   the publisher stays the same; the first receive after a new publisher appeared (a
//!   restarted `tka-register`) connects to it and allocates. The controller's loop therefore
//!   owns none: its supervisor thread receives and relays. Its node does not touch the
//!   process's signal handling.
//! - [`LivenessMonitor`]: is the publisher's process still alive? `Node::state_of` on the
//!   publishers' node ids, and cleanup of dead nodes. It allocates (~330 µs a check): run it in a
//!   supervisor thread at 5–20 Hz and hand the verdict to the loop through an atomic; in the loop,
//!   judge freshness by `heartbeat` and `stamp_ns`.
//!
//! `ipc::Service` ports are not `Send`: create each of these in the thread that uses it.
//! Tests isolate themselves with [`Isolation`] (own root path and file prefix), which child
//! processes inherit through `TKA_IPC_ROOT` / `TKA_IPC_PREFIX`.

use crate::Error;
use crate::msg::{Bone, PublisherId, RegistrationMsg, RegistrationSummary};
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::cell::Cell;
use std::path::PathBuf;
use std::time::Duration;

/// Default heartbeat rate of a publisher, Hz.
pub const DEFAULT_HEARTBEAT_HZ: f64 = 10.0;
/// Environment variable naming the iceoryx2 root path (test isolation).
pub const ENV_ROOT: &str = "TKA_IPC_ROOT";
/// Environment variable naming the iceoryx2 file prefix (test isolation).
pub const ENV_PREFIX: &str = "TKA_IPC_PREFIX";

type Port = PubSubFactory<ipc::Service, RegistrationMsg, ()>;

fn ipc_err(what: &str, e: impl std::fmt::Debug) -> Error {
    Error::Ipc(format!("{what}: {e:?}"))
}

/// A private iceoryx2 namespace: its own root directory and shared-memory file prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Isolation {
    /// Root directory for iceoryx2's node and service files.
    pub root: PathBuf,
    /// Prefix of every file iceoryx2 creates (also those in `/dev/shm`).
    pub prefix: String,
}

impl Isolation {
    /// A namespace unique to this process and call: root under the temp directory, prefix
    /// `tka_{tag}_{pid}_{n}_`.
    pub fn unique(tag: &str) -> Isolation {
        use std::sync::atomic::{AtomicU32, Ordering};
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let tag: String = tag
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .take(16)
            .collect();
        Isolation {
            root: std::env::temp_dir().join(format!("tka-iox-{tag}-{pid}-{n}")),
            prefix: format!("tka_{tag}_{pid}_{n}_"),
        }
    }

    /// The namespace named by `TKA_IPC_ROOT` and `TKA_IPC_PREFIX`, when both are set.
    pub fn from_env() -> Option<Isolation> {
        let root = std::env::var_os(ENV_ROOT)?;
        let prefix = std::env::var(ENV_PREFIX).ok()?;
        Some(Isolation {
            root: PathBuf::from(root),
            prefix,
        })
    }

    /// The environment a child process needs to join this namespace.
    pub fn env_vars(&self) -> [(&'static str, String); 2] {
        [
            (ENV_ROOT, self.root.to_string_lossy().into_owned()),
            (ENV_PREFIX, self.prefix.clone()),
        ]
    }

    /// Removes the root directory and every `/dev/shm` file with this prefix (iceoryx2 leaves a
    /// small management file behind per prefix). Best effort; for test teardown.
    pub fn cleanup(&self) {
        let _ = std::fs::remove_dir_all(&self.root);
        if let Ok(dir) = std::fs::read_dir("/dev/shm") {
            for entry in dir.flatten() {
                if entry
                    .file_name()
                    .to_string_lossy()
                    .starts_with(&self.prefix)
                {
                    let _ = std::fs::remove_file(entry.path());
                }
            }
        }
    }
}

/// The iceoryx2 configuration: iceoryx2's built-in defaults, or those in an isolated namespace.
///
/// Built in, not read from a config file (`Config::global_config()` looks for one and warns on
/// every start when there is none): the registration tool and the controller must agree on
/// the same settings, and a file that one process found and the other did not would split
/// them.
pub fn config(isolation: Option<&Isolation>) -> Result<Config, Error> {
    let mut config = Config::default();
    if let Some(iso) = isolation {
        std::fs::create_dir_all(&iso.root).map_err(|e| Error::io(&iso.root, e))?;
        let mut root = iso.root.to_string_lossy().into_owned();
        if !root.ends_with('/') {
            root.push('/');
        }
        let path = Path::new(root.as_bytes()).map_err(|e| ipc_err("root path", e))?;
        config.global.set_root_path(&path);
        config.global.prefix =
            FileName::new(iso.prefix.as_bytes()).map_err(|e| ipc_err("prefix", e))?;
    }
    Ok(config)
}

/// The service of one bone: `{service}/{bone}`, e.g. `tka/registration/femur`.
pub fn service_name(service: &str, bone: Bone) -> String {
    format!("{}/{}", service.trim_end_matches('/'), bone.name())
}

/// `CLOCK_MONOTONIC` in nanoseconds.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn node(
    config: &Config,
    name: &str,
    signals: SignalHandlingMode,
) -> Result<Node<ipc::Service>, Error> {
    let node_name = NodeName::new(name).map_err(|e| ipc_err("node name", e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(signals)
        .create::<ipc::Service>()
        .map_err(|e| ipc_err("node", e))
}

/// Opens (or creates) the service of one bone, with the settings both sides must agree on.
fn open_service(node: &Node<ipc::Service>, service: &str, bone: Bone) -> Result<Port, Error> {
    let full = service_name(service, bone);
    let name = ServiceName::new(&full).map_err(|e| ipc_err("service name", e))?;
    node.service_builder(&name)
        .publish_subscribe::<RegistrationMsg>()
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .max_publishers(1)
        .open_or_create()
        .map_err(|e| ipc_err(&format!("service {full}"), e))
}

/// How a [`Publisher::run`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// SIGINT or SIGTERM arrived (iceoryx2's sleep reports both as an interruption, so the two
    /// are not told apart).
    TerminationSignal,
}

/// Publishes registrations of one bone and keeps them alive with heartbeats.
#[derive(Debug)]
pub struct Publisher {
    // Field order is drop order: the port before its service before its node.
    publisher: IoxPublisher<ipc::Service, RegistrationMsg, ()>,
    service: Port,
    node: Node<ipc::Service>,
    last: Option<RegistrationMsg>,
    identity: PublisherId,
    sequence: u64,
    heartbeat: u64,
    bone: Bone,
}

impl Publisher {
    /// Creates the node (with SIGINT/SIGTERM handling), opens the bone's service and its only
    /// publisher port.
    pub fn new(config: &Config, service: &str, bone: Bone) -> Result<Publisher, Error> {
        let node = node(
            config,
            "tka-register",
            SignalHandlingMode::HandleTerminationRequests,
        )?;
        let port = open_service(&node, service, bone)?;
        let publisher = port.publisher_builder().create().map_err(|e| {
            ipc_err(
                &format!(
                    "publisher on {} (is another tka-register publishing this bone?)",
                    service_name(service, bone)
                ),
                e,
            )
        })?;
        Ok(Publisher {
            publisher,
            service: port,
            node,
            last: None,
            identity: PublisherId::random(),
            sequence: 0,
            heartbeat: 0,
            bone,
        })
    }

    /// The bone this publisher serves.
    pub fn bone(&self) -> Bone {
        self.bone
    }

    /// The identity this publisher drew when it was created (in every message it sends).
    pub fn identity(&self) -> PublisherId {
        self.identity
    }

    /// Publishes a new result: the next sequence number, a fresh stamp. Returns what was sent.
    pub fn publish(&mut self, summary: &RegistrationSummary) -> Result<RegistrationMsg, Error> {
        if summary.bone != self.bone {
            return Err(Error::Usage(format!(
                "a {} result on the {} publisher",
                summary.bone.name(),
                self.bone.name()
            )));
        }
        self.sequence += 1;
        self.heartbeat += 1;
        let msg = RegistrationMsg::new(
            summary,
            self.identity,
            self.sequence,
            self.heartbeat,
            monotonic_ns(),
        );
        self.send(msg)?;
        self.last = Some(msg);
        Ok(msg)
    }

    /// Re-sends the last result with the next heartbeat count and a fresh stamp (nothing before
    /// the first [`Publisher::publish`]).
    pub fn heartbeat(&mut self) -> Result<Option<RegistrationMsg>, Error> {
        let Some(last) = self.last else {
            return Ok(None);
        };
        self.heartbeat += 1;
        let msg = last.heartbeat(self.heartbeat, monotonic_ns());
        self.send(msg)?;
        self.last = Some(msg);
        Ok(Some(msg))
    }

    fn send(&self, msg: RegistrationMsg) -> Result<(), Error> {
        self.publisher
            .send_copy(msg)
            .map(|_| ())
            .map_err(|e| ipc_err("send", e))
    }

    /// Connects subscribers that appeared since the last send and hands them the history.
    pub fn update_connections(&self) -> Result<(), Error> {
        self.publisher
            .update_connections()
            .map_err(|e| ipc_err("update connections", e))
    }

    /// Sends heartbeats at `heartbeat_hz` on absolute deadlines (no drift) until SIGINT or
    /// SIGTERM; new subscribers are connected every 10 ms. `on_beat` sees every heartbeat.
    pub fn run(
        &mut self,
        heartbeat_hz: f64,
        mut on_beat: impl FnMut(&RegistrationMsg),
    ) -> Result<Stop, Error> {
        if !(heartbeat_hz > 0.0 && heartbeat_hz.is_finite()) {
            return Err(Error::Usage(format!(
                "--heartbeat-hz must be positive, got {heartbeat_hz}"
            )));
        }
        let period = (1e9 / heartbeat_hz) as u64;
        let tick = 10_000_000u64.min(period);
        let mut next_beat = monotonic_ns() + period;
        loop {
            let now = monotonic_ns();
            if now >= next_beat {
                if let Some(m) = self.heartbeat()? {
                    on_beat(&m);
                }
                next_beat += period;
                if next_beat <= now {
                    // Asleep for more than a period (suspended): skip, do not burst.
                    next_beat = now + period;
                }
            }
            self.update_connections()?;
            let wake = next_beat.min(monotonic_ns() + tick);
            let sleep = wake.saturating_sub(monotonic_ns());
            match self.node.wait(Duration::from_nanos(sleep)) {
                Ok(()) => {}
                Err(NodeWaitFailure::Interrupt | NodeWaitFailure::TerminationRequest) => {
                    return Ok(Stop::TerminationSignal);
                }
            }
        }
    }

    /// Number of subscribers connected to this bone's service.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

/// Receives the latest registration of one bone. For the control loop: non-blocking and
/// allocation-free.
#[derive(Debug)]
pub struct Subscriber {
    subscriber: IoxSubscriber<ipc::Service, RegistrationMsg, ()>,
    _service: Port,
    _node: Node<ipc::Service>,
    errors: Cell<u64>,
}

impl Subscriber {
    /// Creates a node (leaving signal handling to the process), opens the bone's service and a
    /// subscriber that asks for the history (the last message).
    pub fn new(config: &Config, service: &str, bone: Bone) -> Result<Subscriber, Error> {
        let node = node(
            config,
            "tka-registration-subscriber",
            SignalHandlingMode::Disabled,
        )?;
        let port = open_service(&node, service, bone)?;
        let subscriber = port
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|e| ipc_err("subscriber", e))?;
        Ok(Subscriber {
            subscriber,
            _service: port,
            _node: node,
            errors: Cell::new(0),
        })
    }

    /// The newest message received since the last call, if any. Never blocks; allocates only
    /// when it connects to a publisher that appeared since the last call. The message is not
    /// validated (call [`RegistrationMsg::validate`]).
    pub fn receive_latest(&self) -> Option<RegistrationMsg> {
        let mut latest = None;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => latest = Some(*sample.payload()),
                Ok(None) => return latest,
                Err(_) => {
                    self.errors.set(self.errors.get() + 1);
                    return latest;
                }
            }
        }
    }

    /// Receive errors seen so far (a corrupted or vanished connection).
    pub fn receive_errors(&self) -> u64 {
        self.errors.get()
    }
}

/// Whether the publisher of a bone is alive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    /// A publisher exists and its process is alive.
    Alive,
    /// No publisher is connected to the service.
    NoPublisher,
    /// The publisher's process died; its resources were cleaned up.
    Dead,
}

/// Checks the publisher of one bone for a supervisor thread (allocates; not for the loop).
#[derive(Debug)]
pub struct LivenessMonitor {
    config: Config,
    service: Port,
    node: Node<ipc::Service>,
}

impl LivenessMonitor {
    /// Creates its own node and opens the bone's service.
    pub fn new(config: &Config, service: &str, bone: Bone) -> Result<LivenessMonitor, Error> {
        let node = node(
            config,
            "tka-registration-monitor",
            SignalHandlingMode::Disabled,
        )?;
        let port = open_service(&node, service, bone)?;
        Ok(LivenessMonitor {
            config: config.clone(),
            service: port,
            node,
        })
    }

    /// Looks the publishers' nodes up; a dead one is cleaned up (so the service no longer
    /// counts it) and reported [`Liveness::Dead`].
    ///
    /// Only a node iceoryx2 positively identifies as dead counts, and only then are stale
    /// resources removed: a node it cannot find or judge (`None`, `Inaccessible`,
    /// `Undefined`) is left alone, since cleaning up after a node that is in fact alive would
    /// cut a working publisher off the service for good. A publisher that stops without dying
    /// is caught by its heartbeat's age instead.
    pub fn check(&self) -> Result<Liveness, Error> {
        let mut ids = Vec::new();
        self.service.dynamic_config().list_publishers(|d| {
            ids.push(d.node_id);
            CallbackProgression::Continue
        });
        if ids.is_empty() {
            return Ok(Liveness::NoPublisher);
        }
        let mut dead = false;
        for id in ids {
            if let Some(NodeState::Dead(_)) = Node::<ipc::Service>::state_of(&self.config, id)
                .map_err(|e| ipc_err("node state", e))?
            {
                dead = true;
            }
        }
        if dead {
            self.node.try_cleanup_dead_nodes();
            return Ok(Liveness::Dead);
        }
        Ok(Liveness::Alive)
    }

    /// Publishers currently registered on the service (a dead one counts until cleaned up).
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::ModelId;
    use nalgebra::{Isometry3, Vector3};

    fn summary(bone: Bone) -> RegistrationSummary {
        RegistrationSummary {
            bone,
            model: ModelId::of_bytes(b"model"),
            robot_from_ct: Isometry3::new(Vector3::new(0.6, 0.0, 0.2), Vector3::new(0.0, 0.1, 0.0)),
            rms_m: 2e-4,
            weakest_constraint: 0.03,
            predicted_tre_m: 1e-4,
            inliers: 190,
            outliers: 10,
            valid: true,
        }
    }

    #[test]
    fn latest_wins_and_late_subscribers_get_history_in_process() {
        let iso = Isolation::unique("unit");
        let config = config(Some(&iso)).unwrap();
        {
            let mut p = Publisher::new(&config, "tka/registration", Bone::Tibia).unwrap();
            let first = p.publish(&summary(Bone::Tibia)).unwrap();
            assert_eq!(first.sequence, 1);
            assert_eq!(first.publisher_id, p.identity().id);
            assert_eq!(first.publisher_pid, std::process::id());
            // A second publisher for the same bone is refused.
            assert!(Publisher::new(&config, "tka/registration", Bone::Tibia).is_err());
            let s = Subscriber::new(&config, "tka/registration", Bone::Tibia).unwrap();
            p.update_connections().unwrap();
            let got = s.receive_latest().unwrap();
            assert_eq!(got, first, "history delivered to the late subscriber");
            assert!(got.validate().is_ok());
            p.heartbeat().unwrap();
            p.heartbeat().unwrap();
            let hb = s.receive_latest().unwrap();
            assert_eq!(hb.heartbeat, 3, "buffer 1: only the newest survives");
            assert_eq!(hb.sequence, 1);
            assert!(hb.stamp_ns >= got.stamp_ns);
            assert!(s.receive_latest().is_none());
            assert!(
                p.publish(&summary(Bone::Femur)).is_err(),
                "bone mismatch refused"
            );
            let m = LivenessMonitor::new(&config, "tka/registration", Bone::Tibia).unwrap();
            assert_eq!(m.check().unwrap(), Liveness::Alive);
            assert_eq!(s.receive_errors(), 0);
        }
        iso.cleanup();
        let left: Vec<_> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&iso.prefix))
            .collect();
        assert!(left.is_empty());
    }

    #[test]
    fn service_names_are_per_bone() {
        assert_eq!(
            service_name("tka/registration", Bone::Femur),
            "tka/registration/femur"
        );
        assert_eq!(service_name("x/", Bone::Tibia), "x/tibia");
    }
}
