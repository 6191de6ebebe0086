//! The iceoryx2 side of the controller: the loop's registration source, and the two threads
//! that keep allocation and slow work out of the loop.
//!
//! - [`IpcRegistrations`] (loop thread): the messages the supervisor relays, one bounded
//!   crossbeam channel per bone drained each cycle (`try_recv`: non-blocking, allocation-free),
//!   and the supervisor's verdict read from atomics, with its age (`CLOCK_MONOTONIC` now minus
//!   when the supervisor wrote it).
//! - The **supervisor** (its own thread): every [`RELAY_PERIOD`] it receives each bone's
//!   iceoryx2 messages and relays them to the loop; every [`SUPERVISOR_PERIOD`] it asks iceoryx2
//!   whether each bone's publisher process is alive (`Node::state_of`, which allocates and takes
//!   ~0.3 ms), tracks the wall-clock age of its heartbeat, and writes both with a timestamp to the
//!   [`LinkBoard`]; it hands every valid registration with a new identity (of a model the plan
//!   names) to the planner. A supervisor that hangs or dies stops relaying and writing: its
//!   verdicts age, and the loop's intake counts a verdict older than
//!   `registration_intake::VERDICT_MAX_AGE_NS` as a lost publisher.
//!
//! The loop owns no iceoryx2 port: an iceoryx2 subscriber allocates when a *new* publisher
//! appears on its service (it connects to the publisher's data segment on its next receive:
//! 77 allocations measured, `registration/tests/allocations.rs`), which is exactly what a
//! restarted `tka-register` process is. The relay costs the loop at most [`RELAY_PERIOD`] of
//! latency on a registration message.
//! - The **planner** (its own thread): plans the bone's passes for that registration, sends the
//!   trajectory to the loop, and frees the trajectories the loop hands back.
//!
//! iceoryx2 `ipc` ports are not `Send`: each thread creates its own node and ports.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};
use iceoryx2::config::Config;
use nalgebra::Isometry3;
use wire::ipc::{Liveness, LivenessMonitor, Subscriber, monotonic_ns};
use wire::{Bone, ModelId, RegistrationMsg};

use super::AppError;
use super::job::{BonePlan, PlannedBone, plan_bone};
use crate::kinematics::Puma560;
use crate::registration_intake::{LinkStatus, RegistrationSource, VERDICT_MAX_AGE_NS};

/// Supervisor period: liveness checks and verdicts.
pub const SUPERVISOR_PERIOD: Duration = Duration::from_millis(50);

/// How often the supervisor relays the registration messages to the loop.
pub const RELAY_PERIOD: Duration = Duration::from_millis(5);

/// Messages the relay holds per bone for a loop that does not drain them (the loop keeps the
/// newest; a full channel keeps the supervisor's newest until there is room).
const RELAY_CAPACITY: usize = 8;

// A verdict must be allowed to be a few periods old before it counts as a hung supervisor.
const _: () = assert!(VERDICT_MAX_AGE_NS >= 3 * SUPERVISOR_PERIOD.as_nanos() as u64);

/// The supervisor's verdicts, shared with the loop through atomics (no lock), each with the
/// `CLOCK_MONOTONIC` time it was written at.
#[derive(Debug)]
pub struct LinkBoard {
    alive: [AtomicBool; 2],
    heartbeat_age_ns: [AtomicU64; 2],
    /// When each verdict was written, `CLOCK_MONOTONIC` ns; 0: never.
    written_ns: [AtomicU64; 2],
    /// Fault injection: the supervisor stops writing verdicts.
    suspended: AtomicBool,
}

impl Default for LinkBoard {
    fn default() -> Self {
        LinkBoard {
            alive: [AtomicBool::new(false), AtomicBool::new(false)],
            heartbeat_age_ns: [AtomicU64::new(u64::MAX), AtomicU64::new(u64::MAX)],
            written_ns: [AtomicU64::new(0), AtomicU64::new(0)],
            suspended: AtomicBool::new(false),
        }
    }
}

impl LinkBoard {
    /// The verdict on `bone`, aged at `CLOCK_MONOTONIC` now (allocation-free, no lock).
    pub fn link(&self, bone: Bone) -> LinkStatus {
        self.link_at(bone, monotonic_ns())
    }

    /// The verdict on `bone` as seen at `now_ns` (`CLOCK_MONOTONIC`).
    pub fn link_at(&self, bone: Bone, now_ns: u64) -> LinkStatus {
        let i = bone.index();
        let written = self.written_ns[i].load(Ordering::Acquire);
        LinkStatus {
            alive: self.alive[i].load(Ordering::Acquire),
            heartbeat_age_ns: self.heartbeat_age_ns[i].load(Ordering::Acquire),
            verdict_age_ns: if written == 0 {
                u64::MAX
            } else {
                now_ns.saturating_sub(written)
            },
        }
    }

    /// Writes a verdict on `bone`, stamped `written_ns` (`CLOCK_MONOTONIC`).
    pub fn set(&self, bone: Bone, alive: bool, heartbeat_age_ns: u64, written_ns: u64) {
        let i = bone.index();
        self.heartbeat_age_ns[i].store(heartbeat_age_ns, Ordering::Release);
        self.alive[i].store(alive, Ordering::Release);
        self.written_ns[i].store(written_ns.max(1), Ordering::Release);
    }

    /// Fault injection (the campaign's `registration_supervisor_hung`): from now on the
    /// supervisor thread writes no verdict, as a hung one would; it still stops when asked.
    pub fn suspend_supervisor(&self) {
        self.suspended.store(true, Ordering::Release);
    }

    /// The supervisor writes again.
    pub fn resume_supervisor(&self) {
        self.suspended.store(false, Ordering::Release);
    }

    fn supervisor_suspended(&self) -> bool {
        self.suspended.load(Ordering::Acquire)
    }
}

/// The loop's registration source over iceoryx2: what the supervisor relays, and its
/// verdicts. Made by [`spawn_background`]; `Send`, so it can be moved into the loop thread.
#[derive(Debug)]
pub struct IpcRegistrations {
    inbox: [Option<Receiver<RegistrationMsg>>; 2],
    board: Arc<LinkBoard>,
}

impl IpcRegistrations {
    /// A source reading the relayed messages of each bone from `inbox` and the verdicts from
    /// `board`.
    pub fn new(inbox: [Option<Receiver<RegistrationMsg>>; 2], board: Arc<LinkBoard>) -> Self {
        IpcRegistrations { inbox, board }
    }

    /// The supervisor's board (fault injection: [`LinkBoard::suspend_supervisor`]).
    pub fn board(&self) -> &LinkBoard {
        &self.board
    }
}

impl RegistrationSource for IpcRegistrations {
    fn poll(&mut self, bone: Bone) -> Option<RegistrationMsg> {
        let rx = self.inbox[bone.index()].as_ref()?;
        let mut latest = None;
        while let Ok(m) = rx.try_recv() {
            latest = Some(m);
        }
        latest
    }

    fn link(&self, bone: Bone) -> LinkStatus {
        self.board.link(bone)
    }
}

/// A planning request: this registration of this bone.
#[derive(Debug, Clone, Copy)]
struct PlanRequest {
    bone: Bone,
    registration_id: u64,
    robot_from_ct: Isometry3<f64>,
}

/// Handles of the supervisor and planner threads.
#[derive(Debug)]
pub struct Background {
    stop: Arc<AtomicBool>,
    supervisor: Option<JoinHandle<Result<(), String>>>,
    planner: Option<JoinHandle<()>>,
}

impl Background {
    /// Stops both threads and waits for them.
    pub fn stop(mut self) -> Result<(), String> {
        self.stop.store(true, Ordering::Release);
        let mut result = Ok(());
        if let Some(h) = self.supervisor.take() {
            result = h
                .join()
                .unwrap_or_else(|_| Err("supervisor thread panicked".into()));
        }
        if let Some(h) = self.planner.take() {
            let _ = h.join();
        }
        result
    }
}

/// Starts the supervisor and the planner, and returns the loop's registration source.
/// Trajectories go to `to_loop`; the loop's discarded ones come back on `from_loop` and are
/// freed here.
#[allow(clippy::too_many_arguments)]
pub fn spawn_background(
    config: Config,
    service: String,
    plans: Vec<BonePlan>,
    arm: Puma560,
    board: Arc<LinkBoard>,
    to_loop: Sender<Box<PlannedBone>>,
    from_loop: Receiver<Box<PlannedBone>>,
) -> Result<(Background, IpcRegistrations), AppError> {
    let stop = Arc::new(AtomicBool::new(false));
    let (req_tx, req_rx) = bounded::<PlanRequest>(16);
    let mut inbox = [None, None];
    let mut bones = Vec::new();
    for p in &plans {
        let (tx, rx) = bounded::<RegistrationMsg>(RELAY_CAPACITY);
        inbox[p.bone().index()] = Some(rx);
        bones.push((p.bone(), p.models.clone(), tx));
    }
    let source = IpcRegistrations::new(inbox, board.clone());
    let planner = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("tka-planner".into())
            .spawn(move || planner(plans, arm, req_rx, to_loop, from_loop, stop))
            .map_err(|e| AppError::Thread(e.to_string()))?
    };
    let supervisor = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("tka-supervisor".into())
            .spawn(move || supervisor(config, service, bones, board, req_tx, stop))
            .map_err(|e| AppError::Thread(e.to_string()))?
    };
    Ok((
        Background {
            stop,
            supervisor: Some(supervisor),
            planner: Some(planner),
        },
        source,
    ))
}

fn supervisor(
    config: Config,
    service: String,
    bones: Vec<(Bone, Vec<ModelId>, Sender<RegistrationMsg>)>,
    board: Arc<LinkBoard>,
    requests: Sender<PlanRequest>,
    stop: Arc<AtomicBool>,
) -> Result<(), String> {
    struct Watch {
        bone: Bone,
        models: Vec<ModelId>,
        monitor: LivenessMonitor,
        sub: Subscriber,
        /// To the loop.
        relay: Sender<RegistrationMsg>,
        /// The newest message the loop has not been handed yet (its channel was full).
        pending: Option<RegistrationMsg>,
        /// The last heartbeat seen (publisher, counter) and when it arrived.
        last_heartbeat: Option<((u64, u64), Instant)>,
        /// The publisher was seen gone and no message came since: a publisher that appears
        /// now is not alive before its first message, however recent its predecessor's last.
        gone: bool,
        planned_id: Option<u64>,
    }
    let mut watches = Vec::new();
    for (b, models, relay) in bones {
        watches.push(Watch {
            bone: b,
            models,
            monitor: LivenessMonitor::new(&config, &service, b).map_err(|e| e.to_string())?,
            sub: Subscriber::new(&config, &service, b).map_err(|e| e.to_string())?,
            relay,
            pending: None,
            last_heartbeat: None,
            gone: false,
            planned_id: None,
        });
    }
    let mut next_check = Instant::now();
    while !stop.load(Ordering::Acquire) {
        let t0 = Instant::now();
        if board.supervisor_suspended() {
            std::thread::sleep(RELAY_PERIOD);
            continue;
        }
        let check = t0 >= next_check;
        for w in &mut watches {
            if let Some(msg) = w.sub.receive_latest() {
                let beat = (msg.publisher_id, msg.heartbeat);
                if w.last_heartbeat.is_none_or(|(hb, _)| hb != beat) {
                    w.last_heartbeat = Some((beat, Instant::now()));
                }
                w.gone = false;
                // Plan every registration the intake will take: valid, of this bone and of
                // a model the plan names, and not the one planned last.
                if let Ok(v) = msg.validate()
                    && v.bone == w.bone
                    && w.models.contains(&v.model)
                    && w.planned_id != Some(v.id)
                {
                    w.planned_id = Some(v.id);
                    let _ = requests.try_send(PlanRequest {
                        bone: w.bone,
                        registration_id: v.id,
                        robot_from_ct: v.robot_from_ct,
                    });
                }
                // Every message goes to the loop, valid or not: the intake judges it.
                w.pending = Some(msg);
            }
            if let Some(m) = w.pending
                && !matches!(w.relay.try_send(m), Err(TrySendError::Full(_)))
            {
                w.pending = None;
            }
            if check {
                let node_alive = matches!(w.monitor.check(), Ok(Liveness::Alive));
                w.gone |= !node_alive;
                let age = w.last_heartbeat.map_or(u64::MAX, |(_, t)| {
                    t.elapsed().as_nanos().min(u128::from(u64::MAX)) as u64
                });
                board.set(w.bone, node_alive && !w.gone, age, monotonic_ns());
            }
        }
        if check {
            next_check += SUPERVISOR_PERIOD;
            if next_check < t0 {
                next_check = t0 + SUPERVISOR_PERIOD;
            }
        }
        std::thread::sleep(RELAY_PERIOD.saturating_sub(t0.elapsed()));
    }
    Ok(())
}

fn planner(
    plans: Vec<BonePlan>,
    arm: Puma560,
    requests: Receiver<PlanRequest>,
    to_loop: Sender<Box<PlannedBone>>,
    from_loop: Receiver<Box<PlannedBone>>,
    stop: Arc<AtomicBool>,
) {
    while !stop.load(Ordering::Acquire) {
        // Free what the loop discarded.
        while from_loop.try_recv().is_ok() {}
        let Ok(req) = requests.recv_timeout(Duration::from_millis(50)) else {
            continue;
        };
        let Some(plan) = plans.iter().find(|p| p.bone() == req.bone) else {
            continue;
        };
        let t0 = Instant::now();
        match plan_bone(plan, &arm, &req.robot_from_ct, req.registration_id) {
            Ok(p) => {
                eprintln!(
                    "planner: {} registration {}: {} planes, {:.0} s of motion, planned in {} ms",
                    req.bone.name(),
                    req.registration_id,
                    p.constraints.len(),
                    p.trajectory.duration_s(),
                    t0.elapsed().as_millis()
                );
                if to_loop
                    .send_timeout(Box::new(p), Duration::from_secs(1))
                    .is_err()
                {
                    eprintln!("planner: the loop did not take the trajectory");
                }
            }
            Err(f) => eprintln!(
                "planner: {} registration {}: cannot cut: {}",
                f.bone.name(),
                f.registration_id,
                f.message
            ),
        }
    }
    while from_loop.try_recv().is_ok() {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registration_intake::{
        BoneBinding, IntakeEvent, RegistrationIntake, VERDICT_MAX_AGE_NS,
    };

    #[test]
    fn a_verdict_ages_from_when_it_was_written() {
        let board = LinkBoard::default();
        let never = board.link_at(Bone::Tibia, 5_000_000_000);
        assert_eq!(never.verdict_age_ns, u64::MAX, "never written");
        board.set(Bone::Tibia, true, 20_000_000, 1_000_000_000);
        let l = board.link_at(Bone::Tibia, 1_040_000_000);
        assert!(l.alive);
        assert_eq!(l.heartbeat_age_ns, 20_000_000);
        assert_eq!(l.verdict_age_ns, 40_000_000);
        // Nobody writes again: the same verdict, older and older.
        let later = board.link_at(Bone::Tibia, 1_000_000_000 + VERDICT_MAX_AGE_NS + 1);
        assert!(later.alive && later.verdict_age_ns > VERDICT_MAX_AGE_NS);
        assert_eq!(board.link_at(Bone::Femur, 0).verdict_age_ns, u64::MAX);
    }

    /// A source whose verdicts come from a board, read at a chosen time.
    struct At<'a>(&'a LinkBoard, u64);

    impl RegistrationSource for At<'_> {
        fn poll(&mut self, _: Bone) -> Option<RegistrationMsg> {
            None
        }
        fn link(&self, bone: Bone) -> LinkStatus {
            self.0.link_at(bone, self.1)
        }
    }

    #[test]
    fn a_supervisor_that_stops_writing_loses_the_publisher() {
        use wire::{PublisherId, RegistrationSummary};
        let model = ModelId::of_bytes(b"tibia");
        let mut intake =
            RegistrationIntake::new(&[BoneBinding::new(Bone::Tibia, model)], 1_000_000_000);
        let msg = RegistrationMsg::new(
            &RegistrationSummary {
                bone: Bone::Tibia,
                model,
                robot_from_ct: Isometry3::translation(0.5, 0.0, 0.2),
                rms_m: 2e-4,
                weakest_constraint: 0.3,
                predicted_tre_m: 2e-4,
                inliers: 200,
                outliers: 0,
                valid: true,
            },
            PublisherId { id: 1, pid: 1 },
            1,
            1,
            0,
        );
        let mut fixed = crate::registration_intake::FixedRegistrations::new();
        fixed.publish(Bone::Tibia, msg);
        intake.update(&mut fixed, 0);
        let board = LinkBoard::default();
        let t0 = 10_000_000_000;
        board.set(Bone::Tibia, true, 0, t0);
        assert!(intake.update(&mut At(&board, t0 + 1), 1).is_empty());
        assert!(intake.all_usable());
        // The supervisor's last word was "alive"; it never speaks again.
        let ev = intake.update(&mut At(&board, t0 + VERDICT_MAX_AGE_NS + 1), 2);
        assert_eq!(
            ev.as_slice(),
            &[
                IntakeEvent::SupervisorStale(Bone::Tibia),
                IntakeEvent::PublisherLost(Bone::Tibia)
            ]
        );
        assert!(!intake.all_usable());
    }
}
