//! One control cycle, in the order the design fixes — [`Controller::step`] reads as that outline:
//! read the sensors → take the newest registrations and trajectories → operator commands and
//! the state machine → the next setpoint (trajectory or admittance) → the safety gate → command
//! the backend → push telemetry.
//!
//! Each step is a concern of its own module: `sensors` (freshness and link health), `handoff`
//! (registrations and trajectories handed to the job), `commands` (the operator), `setpoint`
//! (setpoint, gate and backend), `jog_shape` (the jog's joint step), `log` (telemetry and the
//! run's counts). This file holds the [`Controller`] they share and its read-only API.
//!
//! [`Controller::step`] allocates nothing, blocks on nothing, shares no lock, and does not
//! panic: every buffer is made in [`Controller::new`], trajectories arrive ready-made through a
//! channel (and leave through another, to be freed elsewhere), and errors of the hardware
//! become mode changes.

use crossbeam_channel::{Receiver, Sender};
use safety::{Decision, Gate, Jog, Reason};
use wire::Bone;

use super::bone_motion::BoneMotionTrack;
use super::exec::Exec;
use super::inputs::SafetyInputs;
use super::job::PlannedBone;
use super::jog_shape::JogWallEpisodes;
use super::log::{EventLog, PauseCounts};
use super::recycle::Recycler;
use super::sensors::{LinkHealth, Sensors};
use super::shutdown::{Shutdown, ShutdownReport};
use super::{AppError, ControllerConfig};
use crate::hw::{BoneMonitor, ForceSensor, NoBoneMonitor, RobotBackend};
use crate::kinematics::Puma560;
use crate::modes::{
    Cause, Event, Mode, ModeMachine, OperatorCommand, Outcome as ModeOutcome, PauseCause,
    ShutdownCause, StopReason,
};
use crate::operator::{OperatorPort, Reply};
use crate::registration_intake::{BoneBinding, RegistrationIntake, RegistrationSource};
use crate::telemetry::{Note, TelemetryTx};

/// The hardware and registration source one cycle talks to.
#[derive(Debug)]
pub struct Io<'a, R, F, S, M = NoBoneMonitor> {
    /// The arm.
    pub robot: &'a mut R,
    /// The wrist force/torque sensor.
    pub ft: &'a mut F,
    /// Registrations.
    pub registrations: &'a mut S,
    /// The bone-motion monitor ([`NoBoneMonitor`] on a rig without one).
    pub bone_monitor: &'a mut M,
}

/// What one cycle did, for the runner and the simulator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// The mode after the cycle.
    pub mode: Mode,
    /// The gate's decision.
    pub decision: Decision,
    /// The run may end now: a shutdown (quit, a signal, the run's end) has stopped the arm and
    /// the drives are off.
    pub quit: bool,
}

/// What a [`Controller`] is made of: its configuration, the arm, the job's bones and the
/// channels it talks through.
#[derive(Debug)]
pub struct ControllerParts<'a> {
    /// Rates, limits, the gate's and the jog's configuration.
    pub config: ControllerConfig,
    /// The arm model the controller commands with (its tool included).
    pub arm: Puma560,
    /// The job's bones, in the order they are cut, each taking only registrations of the
    /// models it is bound to ([`crate::app::BonePlan::binding`]).
    pub order: &'a [BoneBinding],
    /// Planned trajectories, from the planner thread.
    pub planned: Receiver<Box<PlannedBone>>,
    /// Replaced trajectories, back to the planner thread to be freed there.
    pub recycle: Sender<Box<PlannedBone>>,
    /// The loop's end of the telemetry channel.
    pub telemetry: TelemetryTx,
    /// Operator commands (stdin, the iceoryx2 operator service), if any.
    pub operator: Option<OperatorPort>,
}

/// The controller: modes, job execution, the gate and the jog, and the bookkeeping of the
/// hardware's data. See the module documentation.
#[derive(Debug)]
pub struct Controller {
    pub(super) cfg: ControllerConfig,
    pub(super) arm: Puma560,
    pub(super) gate: Gate,
    pub(super) jog: Jog,
    pub(super) modes: ModeMachine,
    pub(super) intake: RegistrationIntake,
    /// Bones in the order they are cut.
    pub(super) order: heapless::Vec<Bone, 2>,
    /// Per bone: the newest planned trajectory (for the newest registration).
    pub(super) planned: [Option<Box<PlannedBone>>; 2],
    /// Per bone: the trajectory the job runs on.
    pub(super) active: [Option<Box<PlannedBone>>; 2],
    pub(super) inbox: Receiver<Box<PlannedBone>>,
    pub(super) recycle: Recycler,
    pub(super) exec: Exec,
    /// The newest joint state and wrench, and their ages.
    pub(super) sensors: Sensors,
    /// Error counts of the links and what of them was logged.
    pub(super) links: LinkHealth,
    /// The bone-motion monitor's readings and the bones' registered references.
    pub(super) bone_motion: BoneMotionTrack,
    /// The e-stop and the enabling device (operator commands, or the backend's inputs).
    pub(super) inputs: SafetyInputs,
    /// The run is ending.
    pub(super) shutdown: Option<Shutdown>,
    /// The jog's `jog_wall_limited` episodes.
    pub(super) jog_wall: JogWallEpisodes,
    /// The bone the in-plane jog moves against, kept in the stop the jog ended in (until the
    /// reset): standing still there with no job, the gate still watches that bone.
    pub(super) jog_bone: Option<Bone>,
    pub(super) cycle: u64,
    /// Telemetry, with the loop time it counts from.
    pub(super) log: EventLog,
    pub(super) operator: Option<OperatorPort>,
    /// The first reason motion stopped.
    pub(super) stop_reason: Option<StopReason>,
    pub(super) quit: bool,
    pub(super) last_decision: Option<Decision>,
    /// How often the job paused, by cause.
    pub(super) pauses: PauseCounts,
}

impl Controller {
    /// A controller in `Boot`, cutting `parts.order`'s bones in that order. Fallible set-up
    /// and every allocation happen here.
    pub fn new(parts: ControllerParts<'_>) -> Result<Controller, AppError> {
        let ControllerParts {
            config: cfg,
            arm,
            order,
            planned,
            recycle,
            telemetry,
            operator,
        } = parts;
        let gate = Gate::new(cfg.gate.clone()).map_err(AppError::Safety)?;
        let jog = Jog::new(cfg.jog, &gate).map_err(AppError::Safety)?;
        let mut o = heapless::Vec::new();
        for b in order {
            if o.contains(&b.bone) {
                return Err(AppError::Config(format!(
                    "bone {} given twice",
                    b.bone.name()
                )));
            }
            if b.models.is_empty() {
                return Err(AppError::Config(format!(
                    "bone {}: no model to bind its registrations to",
                    b.bone.name()
                )));
            }
            o.push(b.bone)
                .map_err(|_| AppError::Config("at most two bones".into()))?;
        }
        let intake = RegistrationIntake::new(order, cfg.heartbeat_timeout_ns);
        let inputs = SafetyInputs::new(cfg.safety_inputs);
        let bone_motion = BoneMotionTrack::new(cfg.gate.bone_motion.max_age_cycles);
        Ok(Controller {
            cfg,
            arm,
            gate,
            jog,
            modes: ModeMachine::new(),
            intake,
            order: o,
            planned: [None, None],
            active: [None, None],
            inbox: planned,
            recycle: Recycler::new(recycle),
            exec: Exec::default(),
            sensors: Sensors::new(),
            links: LinkHealth::default(),
            bone_motion,
            inputs,
            shutdown: None,
            jog_wall: JogWallEpisodes::default(),
            jog_bone: None,
            cycle: 0,
            log: EventLog::new(telemetry),
            operator,
            stop_reason: None,
            quit: false,
            last_decision: None,
            pauses: PauseCounts::default(),
        })
    }

    /// One control cycle at `now_ns`, `dt_s` after the previous one; `overrun_streak` is the
    /// number of overrunning cycles in a row up to the last one.
    pub fn step<R: RobotBackend, F: ForceSensor, S: RegistrationSource, M: BoneMonitor>(
        &mut self,
        now_ns: u64,
        dt_s: f64,
        overrun_streak: u32,
        io: &mut Io<'_, R, F, S, M>,
    ) -> StepReport {
        if self.cycle == 0 {
            self.log.start(now_ns);
        }
        self.cycle += 1;
        // 1. Sensors: joint state, wrench, bone monitor, safety inputs (sensors.rs).
        self.read_sensors(now_ns, io);
        // 2. Registrations and their trajectories (handoff.rs).
        self.take_registrations(now_ns, io.registrations);
        self.register_bone_references(now_ns);
        self.take_planned(now_ns);
        // 3. The operator and the state machine (commands.rs, modes.rs).
        self.take_commands(now_ns);
        self.boot(now_ns);
        self.update_ready(now_ns);
        // 4–6. Setpoint, gate, backend (setpoint.rs).
        let decision = self.setpoint_gate_command(now_ns, dt_s, overrun_streak, io.robot);
        self.track_shutdown(now_ns, &decision);
        self.last_decision = Some(decision);
        // 7. Telemetry (log.rs).
        self.push_telemetry(now_ns, &decision);
        StepReport {
            mode: self.modes.mode(),
            decision,
            quit: self.quit,
        }
    }

    /// Feeds `event` to the mode machine and does what its outcome asks of the loop: a pause
    /// counted and (for a hazard) the trajectory clock halted, a fault's stop reason kept, the
    /// transition or refusal logged.
    pub(super) fn feed(&mut self, now_ns: u64, event: Event) -> ModeOutcome {
        if let Event::Registration(..) = event {
            // A hazard halts the job's clock in every mode, a pause still ramping down along
            // the path included: the gate then holds the arm where it is instead of finishing
            // the ramp along a path it can no longer trust.
            self.exec.halt();
        }
        let out = self.modes.handle(event);
        match out {
            ModeOutcome::Transition(t) => {
                if matches!(t.cause, Cause::ResetAccepted) {
                    // A protective stop's or a hardware fault's reset: the job waits for the
                    // operator's resume, which rejoins the path from where the gate left the
                    // arm and ramps up from rest. (A fault's reset used to leave the pause ramp
                    // as the fault found it: `Paused` then went on along the path from where
                    // its clock had stopped, behind the arm the gate had braked past it.)
                    self.exec.after_stop();
                }
                if t.to == Mode::Paused {
                    self.pauses.count(PauseCause::of(&t.cause));
                    if matches!(t.cause, Cause::Loop(_)) {
                        self.exec.halt();
                    }
                }
                if t.to == Mode::Jog {
                    // The job moves again only on `resume` (`jog` is refused while it still
                    // ramps down; this keeps that true whatever the ramp's state).
                    self.exec.halt();
                }
                if let Cause::Fault(f) = t.cause {
                    self.stop_reason.get_or_insert(StopReason::Fault(f));
                }
                self.log.transition(now_ns, t);
            }
            ModeOutcome::Refused(r) => self.log.refused(now_ns, r),
            ModeOutcome::None | ModeOutcome::Noted => {}
        }
        out
    }

    /// Ends the run with a category 1 stop: `ShuttingDown`, the gate brakes along the path and
    /// powers the drives off; [`StepReport::quit`] turns true once they report themselves off.
    /// The first request counts; later ones change nothing. Allocation-free.
    pub fn request_shutdown(&mut self, now_ns: u64, cause: ShutdownCause) {
        if self.shutdown.is_some() {
            return;
        }
        let speed = self
            .gate
            .released_qd()
            .iter()
            .fold(0.0_f64, |a, v| a.max(v.abs()));
        let mode = self.modes.mode();
        self.shutdown = Some(Shutdown::new(
            cause,
            mode,
            now_ns,
            self.log.t_s(now_ns),
            speed,
        ));
        self.log
            .note(now_ns, Note::ShutdownRequested, cause.code(), speed);
        self.exec.halt();
        self.feed(now_ns, Event::Shutdown(cause));
    }

    /// Tells the controller how the previous cycle's timing went (for its telemetry).
    pub fn note_timing(&mut self, lateness_ns: u64, compute_ns: u64) {
        self.log.note_timing(lateness_ns, compute_ns);
    }

    /// Handles an operator command now (the same path as the channel's commands), returning
    /// whether it was taken and why not. For in-process drivers (the simulator's scripts).
    pub fn command(&mut self, now_ns: u64, cmd: OperatorCommand) -> Reply {
        self.handle_command(now_ns, cmd)
    }

    /// Handles a command of the unattended operator (`--auto-start`, the simulator): as
    /// [`command`](Self::command), and the log says who gave it (`unattended_operator`).
    pub fn command_unattended(&mut self, now_ns: u64, cmd: OperatorCommand) -> Reply {
        let r = self.handle_command(now_ns, cmd);
        if r.taken {
            self.log
                .note(now_ns, Note::UnattendedOperator, cmd.name(), 0.0);
        }
        r
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.modes.mode()
    }

    /// The gate (read-only: its released state, configuration, stop).
    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// The arm model the controller commands with (its tool included).
    pub fn arm(&self) -> &Puma560 {
        &self.arm
    }

    /// The registration intake.
    pub fn intake(&self) -> &RegistrationIntake {
        &self.intake
    }

    /// The first reason motion stopped, as its code (a gate stop's reason code, or
    /// `robot_link_fault` / `force_sensor_fault`): the text STATS.json and the reports show.
    pub fn stop_reason(&self) -> Option<&'static str> {
        self.stop_reason.map(StopReason::code)
    }

    /// The first reason motion stopped.
    pub fn stop_cause(&self) -> Option<StopReason> {
        self.stop_reason
    }

    /// Telemetry records dropped because the channel was full.
    pub fn telemetry_dropped(&self) -> u64 {
        self.log.dropped().cycles + self.log.dropped().events
    }

    /// Telemetry records dropped, per class (cycle records, events).
    pub fn telemetry_dropped_by_class(&self) -> crate::telemetry::Dropped {
        self.log.dropped()
    }

    /// Replaced trajectories waiting for the planner to take them back (see `app::recycle`).
    pub fn recycling(&self) -> &Recycler {
        &self.recycle
    }

    /// Errors the backends reported (robot, force sensor).
    pub fn hardware_errors(&self) -> (u64, u64) {
        self.links.errors()
    }

    /// The last cycle's gate decision.
    pub fn last_decision(&self) -> Option<&Decision> {
        self.last_decision.as_ref()
    }

    /// Execution progress: `(bone, plane, layer, pass)` of the path being followed.
    pub fn progress(&self) -> Option<(Bone, usize, usize, usize)> {
        self.exec.progress()
    }

    /// Where the tool is along the job, with the segment kind (`transfer`, `rejoin`, `cut`, …).
    pub fn position(&self) -> Option<super::exec::Position> {
        self.exec.position()
    }

    /// The job's execution phase.
    pub fn phase(&self) -> &super::exec::Phase {
        self.exec.phase()
    }

    /// How often the job paused, by cause ([`PauseCause::code`] names them in STATS.json).
    pub fn pauses(&self) -> &[(PauseCause, u32)] {
        self.pauses.as_slice()
    }

    /// A new registration of the job's bones is waiting for the operator's acceptance.
    pub fn awaiting_acceptance(&self) -> Option<Bone> {
        self.modes.awaiting_acceptance()
    }

    /// The registration the newest planned, not yet used trajectory of `bone` was planned for
    /// (what an `accept` would put in use).
    pub fn planned_registration(&self, bone: Bone) -> Option<u64> {
        self.planned[bone.index()]
            .as_ref()
            .map(|p| p.registration_id)
    }

    /// Every bone of the job has a usable registration (valid, its publisher alive).
    pub fn registrations_usable(&self) -> bool {
        self.intake.all_usable()
    }

    /// The drives are off since start-up: the gate's start-up latch waits for the operator's
    /// `power on` (or `reset`). Boot ends in Idle with the drives off (docs/safety.md §1).
    pub fn awaiting_power_on(&self) -> bool {
        self.gate.stop_reason() == Some(Reason::StartUp)
    }

    /// The e-stop as the gate sees it (software, hardware, or unknown hardware state).
    pub fn estop_pressed(&self) -> bool {
        self.inputs.estop_pressed()
    }

    /// The enabling device as the gate sees it.
    pub fn enabling_held(&self) -> bool {
        self.inputs.enabling_held()
    }

    /// How the shutdown went, once one was requested.
    pub fn shutdown_report(&self) -> Option<ShutdownReport> {
        self.shutdown.map(|s| s.report)
    }
}
