//! One control cycle, in the order the design fixes: read the sensors → take the newest
//! registration → step the state machine → the next setpoint (trajectory or admittance) → the
//! safety gate → command the backend → push telemetry.
//!
//! [`Controller::step`] allocates nothing, blocks on nothing, shares no lock, and does not
//! panic: every buffer is made in [`Controller::new`], trajectories arrive ready-made through a
//! channel (and leave through another, to be freed elsewhere), and errors of the hardware
//! become mode changes.

use crossbeam_channel::{Receiver, Sender};
use safety::{
    CutConstraint, Decision, Gate, GateInput, Jog, JogInput, JogStatus, MotionContext, Outcome,
    Reason, RegistrationStatus,
};
use wire::Bone;

use super::bone_motion::BoneMotionTrack;
use super::exec::Exec;
use super::inputs::SafetyInputs;
use super::job::PlannedBone;
use super::recycle::Recycler;
use super::shutdown::{Progress, Shutdown, ShutdownReport};
use super::{AppError, ControllerConfig};
use crate::hw::{
    BoneMonitor, ErrorCode, ForceSensor, JointFeedback, NoBoneMonitor, RobotBackend, WrenchSample,
};
use crate::kinematics::Puma560;
use crate::modes::{
    Event, HardwareFault, JogMode, Mode, ModeMachine, OperatorCommand, Outcome as ModeOutcome,
    RegistrationHazard, ShutdownCause,
};
use crate::operator::{OperatorPort, Reply};
use crate::registration_intake::{
    BoneBinding, IntakeEvent, RegistrationIntake, RegistrationSource,
};
use crate::telemetry::{CycleRecord, Telemetry, TelemetryTx};

/// Operator commands handled per cycle at most (the rest wait for the next cycle).
const COMMANDS_PER_CYCLE: usize = 4;
/// Error-free cycles after which a hardware fault counts as cleared.
const FAULT_CLEAR_CYCLES: u32 = 100;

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

/// Index of a bone in per-bone arrays.
pub(crate) fn bone_index(bone: Bone) -> usize {
    match bone {
        Bone::Femur => 0,
        Bone::Tibia => 1,
    }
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
    inbox: Receiver<Box<PlannedBone>>,
    recycle: Recycler,
    pub(super) exec: Exec,
    fb: JointFeedback,
    fb_age: u32,
    have_fb: bool,
    wrench: WrenchSample,
    wrench_age: u32,
    have_wrench: bool,
    /// The bone-motion monitor's readings and the bones' registered references.
    bone_motion: BoneMotionTrack,
    /// The last bone-monitor error logged, until the monitor reads cleanly.
    bone_monitor_logged: Option<&'static str>,
    /// The e-stop and the enabling device (operator commands, or the backend's inputs).
    inputs: SafetyInputs,
    /// The run is ending.
    shutdown: Option<Shutdown>,
    /// The last wall that shaped a jog step's approach, and when (loop time, ns).
    jog_wall: Option<(safety::WallKind, u64)>,
    cycle: u64,
    telemetry: TelemetryTx,
    operator: Option<OperatorPort>,
    stop_reason: Option<&'static str>,
    quit: bool,
    hw_errors_robot: u64,
    hw_errors_ft: u64,
    /// The last link error logged per link (robot, force sensor), until the links are clean.
    hw_error_logged: [Option<&'static str>; 2],
    clean_cycles: u32,
    last_decision: Option<Decision>,
    last_lateness_ns: u64,
    last_compute_ns: u64,
    /// Loop time of the first cycle: telemetry times count from it.
    t0_ns: u64,
    /// How often the job paused, by cause code (registration hazards, loop pauses, operator).
    pauses: heapless::Vec<(&'static str, u32), 8>,
}

impl Controller {
    /// A controller in `Boot`, cutting `order`'s bones in that order, each taking only
    /// registrations of the models it is bound to ([`crate::app::BonePlan::binding`]).
    /// Fallible set-up and every allocation happen here.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        cfg: ControllerConfig,
        arm: Puma560,
        order: &[BoneBinding],
        inbox: Receiver<Box<PlannedBone>>,
        recycle: Sender<Box<PlannedBone>>,
        telemetry: TelemetryTx,
        operator: Option<OperatorPort>,
    ) -> Result<Controller, AppError> {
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
            inbox,
            recycle: Recycler::new(recycle),
            exec: Exec::default(),
            fb: JointFeedback::default(),
            fb_age: u32::MAX,
            have_fb: false,
            wrench: WrenchSample::default(),
            wrench_age: u32::MAX,
            have_wrench: false,
            bone_motion,
            bone_monitor_logged: None,
            inputs,
            shutdown: None,
            jog_wall: None,
            cycle: 0,
            telemetry,
            operator,
            stop_reason: None,
            quit: false,
            hw_errors_robot: 0,
            hw_errors_ft: 0,
            hw_error_logged: [None; 2],
            clean_cycles: 0,
            last_decision: None,
            last_lateness_ns: 0,
            last_compute_ns: 0,
            t0_ns: 0,
            pauses: heapless::Vec::new(),
        })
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

    /// The first reason motion stopped (a gate stop's reason code or a hardware fault).
    pub fn stop_reason(&self) -> Option<&'static str> {
        self.stop_reason
    }

    /// Telemetry records dropped because the channel was full.
    pub fn telemetry_dropped(&self) -> u64 {
        self.telemetry.dropped()
    }

    /// Telemetry records dropped, per class (cycle records, events).
    pub fn telemetry_dropped_by_class(&self) -> crate::telemetry::Dropped {
        self.telemetry.dropped_by_class()
    }

    /// Replaced trajectories waiting for the planner to take them back (see `app::recycle`).
    pub fn recycling(&self) -> &Recycler {
        &self.recycle
    }

    /// Errors the backends reported (robot, force sensor).
    pub fn hardware_errors(&self) -> (u64, u64) {
        (self.hw_errors_robot, self.hw_errors_ft)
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

    /// How often the job paused, by cause (`operator`, `registration_publisher_lost`,
    /// `registration_new`, `registration_rejected`, `reset_after_stop`, or a loop code).
    pub fn pauses(&self) -> &[(&'static str, u32)] {
        &self.pauses
    }

    /// A new registration of the job's bones is waiting for the operator's acceptance.
    pub fn awaiting_acceptance(&self) -> Option<Bone> {
        self.modes.awaiting_acceptance()
    }

    /// The registration the newest planned, not yet used trajectory of `bone` was planned for
    /// (what an `accept` would put in use).
    pub fn planned_registration(&self, bone: Bone) -> Option<u64> {
        self.planned[bone_index(bone)]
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
        self.shutdown = Some(Shutdown::new(cause, mode, now_ns, self.t_s(now_ns), speed));
        self.note(now_ns, "shutdown_requested", cause.code(), speed);
        self.exec.halt();
        self.feed(now_ns, Event::Shutdown(cause));
    }

    /// Handles a command of the unattended operator (`--auto-start`, the simulator): as
    /// [`command`](Self::command), and the log says who gave it (`unattended_operator`).
    pub fn command_unattended(&mut self, now_ns: u64, cmd: OperatorCommand) -> Reply {
        let r = self.handle_command(now_ns, cmd);
        if r.taken {
            self.note(now_ns, "unattended_operator", cmd.name(), 0.0);
        }
        r
    }

    fn count_pause(&mut self, code: &'static str) {
        match self.pauses.iter_mut().find(|(c, _)| *c == code) {
            Some(e) => e.1 += 1,
            None => {
                let _ = self.pauses.push((code, 1));
            }
        }
    }

    /// The job's execution phase.
    pub fn phase(&self) -> &super::exec::Phase {
        self.exec.phase()
    }

    /// Tells the controller how the previous cycle's timing went (for its telemetry).
    pub fn note_timing(&mut self, lateness_ns: u64, compute_ns: u64) {
        self.last_lateness_ns = lateness_ns;
        self.last_compute_ns = compute_ns;
    }

    /// Handles an operator command now (the same path as the channel's commands), returning
    /// whether it was taken and why not. For in-process drivers (the simulator's scripts).
    pub fn command(&mut self, now_ns: u64, cmd: OperatorCommand) -> Reply {
        self.handle_command(now_ns, cmd)
    }

    fn t_s(&self, now_ns: u64) -> f64 {
        now_ns.saturating_sub(self.t0_ns) as f64 * 1e-9
    }

    fn note(&mut self, now_ns: u64, what: &'static str, detail: &'static str, value: f64) {
        self.telemetry.send(Telemetry::Note {
            t_s: self.t_s(now_ns),
            what,
            detail,
            value,
        });
    }

    fn feed(&mut self, now_ns: u64, event: Event) -> ModeOutcome {
        let out = self.modes.handle(event);
        match out {
            ModeOutcome::Transition(t) => {
                if t.to == Mode::Paused {
                    self.count_pause(pause_code(&t.cause));
                    if matches!(
                        t.cause,
                        crate::modes::Cause::Registration(..) | crate::modes::Cause::Loop(_)
                    ) {
                        self.exec.halt();
                    }
                }
                if let crate::modes::Cause::Fault(f) = t.cause {
                    self.stop_reason.get_or_insert(match f {
                        HardwareFault::Robot => "robot_link_fault",
                        HardwareFault::ForceSensor => "force_sensor_fault",
                    });
                }
                self.telemetry.send(Telemetry::Transition {
                    t_s: self.t_s(now_ns),
                    transition: t,
                });
            }
            ModeOutcome::Refused(r) => self.telemetry.send(Telemetry::Refused {
                t_s: self.t_s(now_ns),
                refusal: r,
            }),
            ModeOutcome::None | ModeOutcome::Noted => {}
        }
        out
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
            self.t0_ns = now_ns;
        }
        self.cycle += 1;
        self.read_sensors(now_ns, io);
        self.take_registrations(now_ns, io);
        self.register_bone_references(now_ns);
        self.take_planned(now_ns);
        self.take_commands(now_ns);
        self.boot(now_ns);
        let ready = self.ready();
        if let ModeOutcome::Transition(t) = self.feed(now_ns, Event::RegistrationsReady(ready))
            && t.to == Mode::Ready
        {
            // What Ready shows the operator is what Start cuts with: from now on any other
            // registration waits for acceptance.
            self.intake.take_all_into_use();
        }

        let decision = self.setpoint_gate_command(now_ns, dt_s, overrun_streak, io);
        self.track_shutdown(now_ns, &decision);
        self.last_decision = Some(decision);
        self.push_telemetry(now_ns, &decision);
        StepReport {
            mode: self.modes.mode(),
            decision,
            quit: self.quit,
        }
    }

    fn read_sensors<R: RobotBackend, F: ForceSensor, S, M: BoneMonitor>(
        &mut self,
        now_ns: u64,
        io: &mut Io<'_, R, F, S, M>,
    ) {
        let read = self.bone_motion.read(now_ns, io.bone_monitor);
        if read.error != self.bone_monitor_logged {
            self.bone_monitor_logged = read.error;
            if let Some(code) = read.error {
                let n = self.bone_motion.errors() as f64;
                self.note(now_ns, "bone_monitor_error", code, n);
            }
        }
        let mut clean = true;
        match io.robot.read(now_ns) {
            Ok(fb) => {
                // The measurement's age counts from the last state whose source stamp changed:
                // a state repeated unchanged (a frozen servo controller) ages and goes stale.
                let new = !self.have_fb || fb.source_stamp != self.fb.source_stamp;
                self.fb_age = if new {
                    0
                } else {
                    self.fb_age.saturating_add(1)
                };
                self.fb = fb;
                self.have_fb = true;
                if fb.status.fault {
                    clean = false;
                    self.hw_errors_robot += 1;
                    self.feed(now_ns, Event::Fault(HardwareFault::Robot));
                }
            }
            Err(e) => {
                clean = false;
                self.fb_age = self.fb_age.saturating_add(1);
                self.hw_errors_robot += 1;
                self.note_hw_error(now_ns, HardwareFault::Robot, e.code());
                self.feed(now_ns, Event::Fault(HardwareFault::Robot));
            }
        }
        match io.ft.read(now_ns) {
            Ok(Some(s)) => {
                self.wrench = s;
                self.wrench_age = 0;
                self.have_wrench = true;
            }
            Ok(None) => self.wrench_age = self.wrench_age.saturating_add(1),
            Err(e) => {
                clean = false;
                self.wrench_age = self.wrench_age.saturating_add(1);
                self.hw_errors_ft += 1;
                self.note_hw_error(now_ns, HardwareFault::ForceSensor, e.code());
                self.feed(now_ns, Event::Fault(HardwareFault::ForceSensor));
            }
        }
        // The e-stop and the enabling device, from a report as fresh as the joint state the
        // gate accepts (a stale one counts as the e-stop pressed).
        let fresh =
            self.have_fb && self.fb_age <= self.cfg.gate.freshness.measurement_max_age_cycles;
        let report = if fresh {
            io.robot.hardware_inputs()
        } else {
            None
        };
        for change in self.inputs.update(report) {
            let (what, detail) = change.note();
            self.note(now_ns, what, detail, 0.0);
        }
        if clean {
            self.clean_cycles = self.clean_cycles.saturating_add(1);
            if self.clean_cycles == FAULT_CLEAR_CYCLES {
                self.hw_error_logged = [None; 2];
                self.feed(now_ns, Event::FaultCleared);
            }
        } else {
            self.clean_cycles = 0;
        }
    }

    /// Logs a link error (`robot_link_error` / `force_sensor_error`, the error's code, the
    /// link's error count) when it differs from the last one logged for that link, so a run
    /// of the same error is one line; the memory clears with the fault (links clean for
    /// `FAULT_CLEAR_CYCLES`).
    fn note_hw_error(&mut self, now_ns: u64, link: HardwareFault, code: &'static str) {
        let (i, what, count) = match link {
            HardwareFault::Robot => (0, "robot_link_error", self.hw_errors_robot),
            HardwareFault::ForceSensor => (1, "force_sensor_error", self.hw_errors_ft),
        };
        if self.hw_error_logged[i] != Some(code) {
            self.hw_error_logged[i] = Some(code);
            self.note(now_ns, what, code, count as f64);
        }
    }

    /// Each bone's newest registration takes the monitor's reading of the bone as its
    /// reference (once, when it arrives and the monitor is fresh).
    fn register_bone_references(&mut self, now_ns: u64) {
        for i in 0..self.order.len() {
            let bone = self.order[i];
            let id = self.intake.slot(bone).latest.map(|r| r.id);
            if self.bone_motion.register(bone_index(bone), id) {
                self.note(
                    now_ns,
                    "bone_monitor_reference",
                    bone.name(),
                    id.unwrap_or(0) as f64,
                );
            }
        }
    }

    fn take_registrations<R, F, S: RegistrationSource, M>(
        &mut self,
        now_ns: u64,
        io: &mut Io<'_, R, F, S, M>,
    ) {
        let events = self.intake.update(io.registrations, now_ns);
        let job = self.modes.job_active();
        for ev in events {
            match ev {
                IntakeEvent::Received { bone, id, .. } => {
                    self.note(now_ns, "registration_received", bone.name(), id as f64);
                    // Another registration than the one in use (the job's, or the one the job
                    // became Ready with): the operator must accept it before it is cut with.
                    let in_use = self.intake.in_use(bone).map(|r| r.id);
                    if in_use.is_some_and(|u| u != id) {
                        self.feed(
                            now_ns,
                            Event::Registration(bone, RegistrationHazard::NewRegistration),
                        );
                    }
                }
                IntakeEvent::PublisherChanged { bone, publisher } => {
                    self.note(
                        now_ns,
                        "registration_publisher_changed",
                        bone.name(),
                        f64::from(publisher.pid),
                    );
                }
                IntakeEvent::Rejected { bone, why } => {
                    self.note(
                        now_ns,
                        "registration_rejected",
                        why.code(),
                        bone_index(bone) as f64,
                    );
                    if job {
                        self.feed(
                            now_ns,
                            Event::Registration(bone, RegistrationHazard::Rejected),
                        );
                    }
                }
                IntakeEvent::SupervisorStale(bone) => {
                    self.note(now_ns, "registration_supervisor_stale", bone.name(), 0.0);
                }
                IntakeEvent::PublisherLost(bone) => {
                    self.note(now_ns, "registration_publisher_lost", bone.name(), 0.0);
                    self.feed(
                        now_ns,
                        Event::Registration(bone, RegistrationHazard::PublisherLost),
                    );
                }
                IntakeEvent::PublisherBack(bone) => {
                    self.note(now_ns, "registration_publisher_back", bone.name(), 0.0);
                }
            }
        }
    }

    fn take_planned(&mut self, now_ns: u64) {
        self.recycle.send_waiting();
        while self.recycle.room_for_planned()
            && let Ok(p) = self.inbox.try_recv()
        {
            let i = bone_index(p.bone);
            self.note(
                now_ns,
                "trajectory_planned",
                p.bone.name(),
                p.registration_id as f64,
            );
            if let Some(old) = self.planned[i].replace(p) {
                self.recycle.hand_back(old);
            }
        }
    }

    /// Ready: every bone has a usable registration and a trajectory planned for it, and no
    /// registration other than the one in use (the one the job was Ready with, or accepted
    /// since) waits for the operator.
    fn ready(&self) -> bool {
        let motion = &self.cfg.gate.bone_motion;
        self.intake.all_usable()
            && self.modes.awaiting_acceptance().is_none()
            && self.order.iter().all(|b| {
                let i = bone_index(*b);
                let slot = self.intake.slot(*b);
                let latest = slot.latest.map(|r| r.id);
                // A monitor that watches the bone must be delivering (the first rapid would
                // stop on `bone_motion_monitor_stale`), and one the gate requires must be there.
                let m = self.bone_motion.status(i);
                let watched = if m.fitted {
                    m.age_cycles <= motion.max_age_cycles
                } else {
                    !motion.required
                };
                latest.is_some()
                    && self.planned[i].as_ref().map(|p| p.registration_id) == latest
                    && slot.in_use.is_none_or(|u| Some(u.id) == latest)
                    && watched
            })
    }

    fn boot(&mut self, now_ns: u64) {
        if self.modes.mode() != Mode::Boot || !self.have_fb || !self.have_wrench {
            return;
        }
        // The gate needs one valid measurement (it has it after the first check); then take
        // the sensor's bias with the tool free. The start-up latch stays: the drives are off
        // until the operator powers them (`power on` or `reset`, docs/safety.md §1).
        if self.cycle < 3 {
            return;
        }
        if self.gate.tare(&self.wrench.sensor).is_ok() {
            self.feed(now_ns, Event::StartupComplete);
            if self.awaiting_power_on() {
                self.note(now_ns, "drives_off", "awaiting power on", 0.0);
            }
        }
    }

    /// Powers the drives after start-up (clears the gate's start-up latch).
    fn power_on(&mut self, now_ns: u64, cmd: OperatorCommand) -> Reply {
        match self.modes.mode() {
            Mode::Boot => return self.refuse(now_ns, cmd, "the start-up checks are not done"),
            Mode::Fault => {
                return self.refuse(now_ns, cmd, "a hardware fault is latched: reset it first");
            }
            _ => {}
        }
        match self.gate.reset() {
            Ok(()) => {
                self.note(now_ns, "drives_powered", cmd.name(), 0.0);
                Reply {
                    command: cmd,
                    taken: true,
                    text: "drives powered",
                }
            }
            Err(e) => self.refuse(now_ns, cmd, safety_error_text(e)),
        }
    }

    /// A shutdown's progress: at rest, drives off, and the drives' own word (a fresh joint
    /// state without the powered bit); ends the run once complete.
    fn track_shutdown(&mut self, now_ns: u64, d: &Decision) {
        let Some(s) = self.shutdown.as_mut() else {
            return;
        };
        let at_rest = d.stop_phase == Some(safety::StopPhase::AtRest);
        let off = d.drive == safety::DriveState::PowerOff;
        let reported_off = self.have_fb && self.fb_age == 0 && !self.fb.status.powered;
        match s.track(now_ns, at_rest, off, reported_off) {
            Progress::Running => {}
            Progress::Confirmed | Progress::Unconfirmed => {
                let r = s.report;
                let what = if r.confirmed_off {
                    "shutdown_complete"
                } else {
                    "shutdown_unconfirmed"
                };
                self.note(now_ns, what, r.cause, r.drives_off_ms.unwrap_or(f64::NAN));
                self.quit = true;
            }
        }
    }

    fn take_commands(&mut self, now_ns: u64) {
        for _ in 0..COMMANDS_PER_CYCLE {
            let Some(cmd) = self.operator.as_ref().and_then(OperatorPort::try_next) else {
                break;
            };
            let reply = self.handle_command(now_ns, cmd);
            if let Some(op) = &self.operator {
                op.reply(reply);
            }
        }
    }

    /// Refuses `cmd` for `why`, in the log as the mode machine's refusals are.
    fn refuse(&mut self, now_ns: u64, cmd: OperatorCommand, why: &'static str) -> Reply {
        self.telemetry.send(Telemetry::Refused {
            t_s: self.t_s(now_ns),
            refusal: crate::modes::Refusal {
                command: cmd,
                mode: self.modes.mode(),
                why,
            },
        });
        Reply {
            command: cmd,
            taken: false,
            text: why,
        }
    }

    fn handle_command(&mut self, now_ns: u64, cmd: OperatorCommand) -> Reply {
        // Refusals of the controller's own preconditions are logged here; the mode machine's
        // are logged by `feed`.
        let refuse = |text| Reply {
            command: cmd,
            taken: false,
            text,
        };
        match cmd {
            OperatorCommand::EnableHeld
            | OperatorCommand::EnableReleased
            | OperatorCommand::EStop
            | OperatorCommand::EStopReleased => {
                if let Err(why) = self.inputs.command(cmd) {
                    return self.refuse(now_ns, cmd, why);
                }
            }
            OperatorCommand::Quit => {
                self.request_shutdown(now_ns, ShutdownCause::Quit);
                return self.reply_mode(cmd);
            }
            _ if self.modes.mode() == Mode::ShuttingDown => {}
            OperatorCommand::PowerOn => {
                return if self.awaiting_power_on() {
                    self.power_on(now_ns, cmd)
                } else {
                    self.refuse(now_ns, cmd, "the drives are already powered")
                };
            }
            OperatorCommand::Reset
                if self.awaiting_power_on()
                    && !matches!(self.modes.mode(), Mode::ProtectiveStop | Mode::Fault) =>
            {
                return self.power_on(now_ns, cmd);
            }
            OperatorCommand::JogOn(_) if self.awaiting_power_on() => {
                return self.refuse(now_ns, cmd, DRIVES_OFF);
            }
            OperatorCommand::Reset if self.modes.mode() == Mode::ProtectiveStop => {
                let was_off = self.awaiting_power_on();
                return match self.gate.reset() {
                    Ok(()) => {
                        if was_off {
                            // A stop while the drives were off since start-up (an e-stop in
                            // Idle): its reset is the explicit power-on too.
                            self.note(now_ns, "drives_powered", cmd.name(), 0.0);
                        }
                        self.feed(now_ns, Event::GateReset);
                        self.exec.after_stop();
                        self.reply_mode(cmd)
                    }
                    Err(e) => self.refuse(now_ns, cmd, safety_error_text(e)),
                };
            }
            OperatorCommand::Start => {
                if self.modes.awaiting_acceptance().is_some() {
                    return self.refuse(
                        now_ns,
                        cmd,
                        "a new registration must be accepted first (accept)",
                    );
                }
                if !self.ready() {
                    return self.refuse(
                        now_ns,
                        cmd,
                        "not ready: a registration or its trajectory is missing",
                    );
                }
                if self.awaiting_power_on() {
                    return self.refuse(now_ns, cmd, DRIVES_OFF);
                }
                if !self.start_job() {
                    return self.refuse(now_ns, cmd, "no trajectory to start");
                }
            }
            OperatorCommand::AcceptRegistration if self.modes.awaiting_acceptance().is_some() => {
                // Every bone whose newest registration is not the one in use: each needs
                // its trajectory planned for that registration first.
                let mut waiting = heapless::Vec::<Bone, 2>::new();
                for b in self.intake.superseded() {
                    let _ = waiting.push(b);
                }
                for b in &waiting {
                    let latest = self.intake.slot(*b).latest.map(|r| r.id);
                    let planned = self.planned[bone_index(*b)]
                        .as_ref()
                        .map(|p| p.registration_id);
                    if planned != latest {
                        return self.refuse(
                            now_ns,
                            cmd,
                            "the new registration's trajectory is not planned yet",
                        );
                    }
                }
                let job = self.modes.job_active();
                for b in waiting {
                    self.intake.accept(b);
                    let id = self.intake.in_use(b).map_or(0, |r| r.id);
                    self.note(now_ns, "registration_accepted", b.name(), id as f64);
                    // Mid-job the new trajectory goes in now (rejoining its layer);
                    // before Start, `start_job` takes it.
                    if job {
                        self.swap_in(b);
                    }
                }
            }
            OperatorCommand::JogOn(JogMode::InPlane) if self.jog_plane().is_none() => {
                return self.refuse(now_ns, cmd, "in-plane jog needs a registered plane");
            }
            OperatorCommand::JogOn(_) if self.modes.mode() != Mode::Jog => {
                // The bias is taken with the tool free, before the surgeon pushes.
                if let Err(e) = self.gate.tare(&self.wrench.sensor) {
                    return self.refuse(now_ns, cmd, safety_error_text(e));
                }
            }
            OperatorCommand::Resume if self.gate.released_qd().iter().any(|v| *v != 0.0) => {
                return self.refuse(now_ns, cmd, "the arm is still coming to rest");
            }
            OperatorCommand::Resume
                if self.modes.mode() == Mode::Paused
                    && self.modes.awaiting_acceptance().is_none() =>
            {
                self.exec
                    .resume(&self.gate, &self.active, &self.arm, &self.cfg);
            }
            _ => {}
        }
        match self.feed(now_ns, Event::Operator(cmd)) {
            ModeOutcome::Refused(r) => refuse(r.why),
            _ => self.reply_mode(cmd),
        }
    }

    fn reply_mode(&self, cmd: OperatorCommand) -> Reply {
        Reply {
            command: cmd,
            taken: true,
            text: self.modes.mode().name(),
        }
    }

    /// Moves the planned trajectories of every bone into use and starts with the first bone
    /// (`ready()` holds: each is planned for the registration in use).
    fn start_job(&mut self) -> bool {
        self.intake.take_all_into_use();
        for b in self.order.clone() {
            self.swap_in(b);
        }
        let Some(first) = self.order.first().copied() else {
            return false;
        };
        let Some(p) = self.active[bone_index(first)].as_deref() else {
            return false;
        };
        self.exec
            .start(first, p, self.gate.released_q(), &self.arm, &self.cfg);
        true
    }

    /// Puts the planned trajectory of `bone` in use; if the job is on that bone, rejoins the
    /// new trajectory at the start of the layer it was cutting.
    fn swap_in(&mut self, bone: Bone) {
        let i = bone_index(bone);
        let Some(new) = self.planned[i].take() else {
            return;
        };
        if let Some(old) = self.active[i].replace(new) {
            self.recycle.hand_back(old);
        }
        if let Some(p) = self.active[i].as_deref() {
            let (pose, q) = (*self.gate.released_pose(), *self.gate.released_q());
            self.exec.retarget(bone, p, &pose, &q, &self.arm, &self.cfg);
        }
    }

    /// The plane in-plane jog is confined to: the one being cut, else the first planned one.
    fn jog_plane(&self) -> Option<&CutConstraint> {
        if let Some((bone, plane, _, _)) = self.exec.progress() {
            return self.active[bone_index(bone)]
                .as_deref()
                .and_then(|p| p.constraints.get(plane));
        }
        self.order.iter().find_map(|b| {
            let i = bone_index(*b);
            self.active[i]
                .as_deref()
                .or(self.planned[i].as_deref())
                .and_then(|p| p.constraints.first())
        })
    }

    fn registration_status(&self, bone: Option<Bone>) -> RegistrationStatus {
        let Some(bone) = bone else {
            return RegistrationStatus::absent();
        };
        let slot = self.intake.slot(bone);
        let Some(r) = slot.latest else {
            return RegistrationStatus::absent();
        };
        let period_ns = (1e9 / self.cfg.rate_hz) as u64;
        RegistrationStatus {
            present: true,
            age_cycles: (slot.heartbeat_age_ns / period_ns.max(1)).min(u64::from(u32::MAX)) as u32,
            publisher_alive: slot.alive,
            id: r.id,
            bone: bone_index(bone) as u8,
            robot_from_ct: r.robot_from_ct.to_homogeneous(),
            rms_m: r.rms_m,
            weakest_constraint: r.weakest_constraint,
            predicted_tre_m: r.predicted_tre_m,
        }
    }

    fn setpoint_gate_command<R: RobotBackend, F, S, M>(
        &mut self,
        now_ns: u64,
        dt_s: f64,
        overrun_streak: u32,
        io: &mut Io<'_, R, F, S, M>,
    ) -> Decision {
        let mode = self.modes.mode();
        let q_released = *self.gate.released_q();
        let mut q_req = q_released;
        let mut qd_req = [0.0; 6];
        let mut reg_bone = None;
        let mut ik_failed = false;
        // In-plane jog's constraint: a copy (heapless, no allocation) that `context` borrows.
        let jog_constraint: Option<CutConstraint> = if mode == Mode::Jog {
            self.jog_plane().cloned()
        } else {
            None
        };
        let mut context = MotionContext::Idle;
        if matches!(mode, Mode::Executing | Mode::Paused) && self.exec.moving(mode) {
            match self
                .exec
                .request(mode, dt_s, &self.active, &self.arm, &q_released, &self.cfg)
            {
                Some(r) => {
                    q_req = r.q_rad;
                    qd_req = r.qd_rad_s;
                    reg_bone = Some(r.bone);
                    let constraint = r.plane.filter(|_| r.in_material).and_then(|k| {
                        self.active[bone_index(r.bone)]
                            .as_deref()
                            .and_then(|p| p.constraints.get(k))
                    });
                    // Fail closed: a move through material without its constraint is not a
                    // rapid; the gate stops it (`constraint_missing`).
                    context = match (r.in_material, constraint) {
                        (true, Some(c)) => MotionContext::Cutting(c),
                        (true, None) => MotionContext::CuttingUnconstrained,
                        (false, _) => MotionContext::Rapid,
                    };
                }
                None => ik_failed = true,
            }
        } else if mode == Mode::Jog {
            let jog_mode = match (self.modes.jog_mode(), jog_constraint.as_ref()) {
                (JogMode::Free, _) => safety::JogMode::Free,
                (JogMode::Translation, _) | (JogMode::InPlane, None) => {
                    safety::JogMode::TranslationOnly
                }
                (JogMode::InPlane, Some(c)) => safety::JogMode::InPlane(c),
            };
            let out = self.jog.step(
                &self.gate,
                &JogInput {
                    dt_s,
                    mode: jog_mode,
                    wrench_sensor: self.wrench.sensor,
                    wrench_age_cycles: self.wrench_age,
                    enabling_held: self.inputs.enabling_held(),
                },
            );
            // The jog slows itself before a wall, so the gate seldom has to: say so in the
            // log once per episode (`jog_wall_limited`, the wall, the clearance in mm), an
            // episode ending when another wall takes over or none acts for half a second.
            if let Some(w) = out.wall_limited {
                let new = self.jog_wall.is_none_or(|(last, t)| {
                    last != w || now_ns.saturating_sub(t) > JOG_WALL_EPISODE_GAP_NS
                });
                if new {
                    let mm = out.nearest_wall_m.map_or(f64::NAN, |c| c * 1e3);
                    self.note(now_ns, "jog_wall_limited", w.code(), mm);
                }
                self.jog_wall = Some((w, now_ns));
            }
            if let safety::JogMode::InPlane(_) = jog_mode {
                reg_bone = self
                    .exec
                    .progress()
                    .map(|p| p.0)
                    .or(self.order.first().copied());
            }
            if matches!(out.status, JogStatus::Active)
                && let Ok(r) =
                    self.arm
                        .ik_nearest(&out.robot_from_tool_target, &q_released, &self.cfg.ik)
            {
                (q_req, qd_req) = shape_jog_step(
                    &r.q_rad,
                    &q_released,
                    self.gate.released_qd(),
                    dt_s,
                    self.gate.released_step_s(),
                    &self.cfg.gate.joints,
                );
            }
            context = MotionContext::Jog(jog_mode);
        }
        let moving = context.is_motion();
        // Standing still (paused, stopped, ready), the gate still watches the bone of the job
        // in progress: a bone that moved while the arm stood is a moved bone, and a stop
        // raised first by another sensor must also know it (bone motion asks for a new
        // registration).
        if !moving && reg_bone.is_none() {
            reg_bone = self.exec.progress().map(|p| p.0);
        }
        // The bones' volumes, placed by the registrations in use (before the job, the newest):
        // the gate keeps the burr out of them outside their planned cuts.
        let mut bone_volumes = [None; safety::MAX_BONES];
        for (slot, b) in bone_volumes.iter_mut().zip(self.order.iter()) {
            let i = bone_index(*b);
            *slot = self.active[i]
                .as_deref()
                .or(self.planned[i].as_deref())
                .map(|p| &p.volume);
        }
        let input = GateInput {
            cycle: self.cycle,
            now_ns,
            dt_s,
            context,
            q_request_rad: q_req,
            qd_request_rad_s: qd_req,
            q_measured_rad: self.fb.q_rad,
            qd_measured_rad_s: self.fb.qd_rad_s,
            measured_age_cycles: self.fb_age,
            wrench_sensor: self.wrench.sensor,
            wrench_age_cycles: self.wrench_age,
            registration: self.registration_status(reg_bone),
            bone_volumes,
            bone_motion: self.bone_motion.statuses(),
            overrun_streak,
            enabling_held: self.inputs.enabling_held(),
            estop_pressed: self.inputs.estop_pressed(),
            shutdown: self.shutdown.is_some(),
        };
        let out = self.gate.check(&input, &self.arm);
        let decision = out.decision;
        if let Err(e) = io.robot.command(now_ns, out.command) {
            self.hw_errors_robot += 1;
            self.note_hw_error(now_ns, HardwareFault::Robot, e.code());
            self.clean_cycles = 0;
            self.feed(now_ns, Event::Fault(HardwareFault::Robot));
        }
        if let Outcome::Stop(_) = decision.outcome {
            // The start-up latch (drives off until powered) and the shutdown's own stop are
            // not protective stops; anything else that trips meanwhile (an e-stop while the
            // drives are off) is, under its own reason.
            let cause = match decision.first {
                Some(Reason::StartUp | Reason::Shutdown) => decision
                    .active
                    .iter()
                    .find(|r| !matches!(r, Reason::StartUp | Reason::Shutdown)),
                first => first,
            };
            let code = cause.map_or("stop", |r| r.code());
            if cause.is_some()
                && !matches!(
                    self.modes.mode(),
                    Mode::ProtectiveStop | Mode::Boot | Mode::ShuttingDown
                )
            {
                self.stop_reason.get_or_insert(code);
                self.feed(now_ns, Event::GateStop(code));
            }
        } else if ik_failed {
            self.feed(now_ns, Event::Pause("ik_no_solution"));
        } else if moving && mode != Mode::Jog {
            let q_now = *self.gate.released_q();
            if self.exec.advance(
                decision.scale,
                &q_now,
                &self.active,
                &self.order,
                &self.arm,
                &self.cfg,
            ) {
                self.feed(now_ns, Event::JobFinished);
            }
        }
        decision
    }

    fn push_telemetry(&mut self, now_ns: u64, d: &Decision) {
        // Every cycle of a stop is notable, but the drives-off wait for the power-on is not.
        let notable =
            !matches!(d.outcome, Outcome::Pass | Outcome::Hold) && d.first != Some(Reason::StartUp);
        let every = u64::from(self.cfg.telemetry_every.max(1));
        if !(notable || self.cycle.is_multiple_of(every)) {
            return;
        }
        let (bone, plane, layer, pass, segment) = match self.exec.position() {
            Some(p) => (
                p.bone.name(),
                p.plane as u16,
                p.layer as u16,
                p.pass as u32,
                p.segment,
            ),
            None => ("", 0, 0, 0, ""),
        };
        let t = d.robot_from_tool.translation.vector;
        let w = self.wrench.sensor;
        self.telemetry.send(Telemetry::Cycle(CycleRecord {
            cycle: self.cycle,
            t_s: self.t_s(now_ns),
            mode: self.modes.mode(),
            q_cmd_rad: d.q_rad,
            q_meas_rad: self.fb.q_rad,
            tcp_robot_m: [t.x, t.y, t.z],
            force_n: [w.force_n.x, w.force_n.y, w.force_n.z],
            torque_nm: [w.torque_nm.x, w.torque_nm.y, w.torque_nm.z],
            gate: d.outcome.code(),
            reason: d.first.map_or("", |r| r.code()),
            scale: d.scale,
            bone,
            plane,
            layer,
            pass,
            segment,
            lateness_us: self.last_lateness_ns as f64 * 1e-3,
            compute_us: self.last_compute_ns as f64 * 1e-3,
        }));
    }
}

/// Why Start and jog are refused before the operator powers the drives.
const DRIVES_OFF: &str =
    "the drives are off since start-up: power on (`power on` or `reset`) first";

/// A wall that has not shaped the jog for this long starts a new `jog_wall_limited` episode.
const JOG_WALL_EPISODE_GAP_NS: u64 = 500_000_000;

/// Share of a joint's acceleration limit a jog step may use (the gate's own check has the
/// rest as margin).
const JOG_JOINT_ACCELERATION_SHARE: f64 = 0.9;
/// Share of a joint's velocity limit a jog step may use (so that rounding does not make the
/// gate scale a step that is at the limit).
const JOG_JOINT_VELOCITY_SHARE: f64 = 0.999;

/// The jog's IK target `q_target` as a step the gate can release: a joint velocity within the
/// velocity limits (scaled down together) that changes from the released `v_prev` (over a step
/// of `prev_dt_s`) by at most what the acceleration limits allow between the two steps'
/// midpoints, `(dt_s + prev_dt_s) / 2` (the change scaled down together), and that velocity as
/// the feed-forward.
///
/// The jog limits the burr's Cartesian acceleration, but the Jacobian can turn that into more
/// joint acceleration than a joint has (a wrist joint turning twice as fast as the tool): the
/// gate stops a request that would decelerate a joint beyond its limit, so without shaping
/// letting go of the tool would end in a protective stop. The feed-forward matters as much:
/// without it the servos lag by qd/kp, and a stop's braking ramp, which feeds its velocity
/// forward, would add that lag to the arm's speed. Both velocity sets are convex, so the result
/// respects the velocity limits too; allocation-free.
pub(crate) fn shape_jog_step(
    q_target: &safety::Joints,
    q_released: &safety::Joints,
    v_prev: &safety::Joints,
    dt_s: f64,
    prev_dt_s: f64,
    lim: &safety::JointLimits,
) -> (safety::Joints, safety::Joints) {
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return (*q_target, [0.0; 6]);
    }
    let mut v: safety::Joints = core::array::from_fn(|j| (q_target[j] - q_released[j]) / dt_s);
    let mut f = 1.0f64;
    for (j, vj) in v.iter().enumerate() {
        let v_max = lim.max_velocity_rad_s[j] * JOG_JOINT_VELOCITY_SHARE;
        if vj.abs() > v_max {
            f = f.min(v_max / vj.abs());
        }
    }
    let span = 0.5 * (dt_s + if prev_dt_s > 0.0 { prev_dt_s } else { dt_s });
    let mut k = 1.0f64;
    for j in 0..6 {
        v[j] *= f;
        let dv = (v[j] - v_prev[j]).abs();
        let a_dt = lim.max_acceleration_rad_s2[j] * JOG_JOINT_ACCELERATION_SHARE * span;
        if dv > a_dt {
            k = k.min(a_dt / dv);
        }
    }
    let mut q = *q_released;
    for j in 0..6 {
        v[j] = v_prev[j] + k * (v[j] - v_prev[j]);
        q[j] += v[j] * dt_s;
    }
    (q, v)
}

/// A `'static` text for a safety error (for operator replies, which must not allocate).
fn safety_error_text(e: safety::SafetyError) -> &'static str {
    match e {
        safety::SafetyError::ResetRefused(r) => r.code(),
        safety::SafetyError::StopInProgress => "the stopping motion is still in progress",
        safety::SafetyError::TareRefused { problem } => problem,
        safety::SafetyError::InvalidConfig { field, .. } => field,
        safety::SafetyError::InvalidConstraint { problem } => problem,
        _ => "refused by the safety gate",
    }
}

/// The stable code of why the job paused.
fn pause_code(cause: &crate::modes::Cause) -> &'static str {
    use crate::modes::{Cause, RegistrationHazard};
    match cause {
        Cause::Operator(_) => "operator",
        Cause::Registration(_, RegistrationHazard::PublisherLost) => "registration_publisher_lost",
        Cause::Registration(_, RegistrationHazard::NewRegistration) => "registration_new",
        Cause::Registration(_, RegistrationHazard::Rejected) => "registration_rejected",
        Cause::ResetAccepted => "reset_after_stop",
        Cause::Loop(code) => code,
        _ => "other",
    }
}
