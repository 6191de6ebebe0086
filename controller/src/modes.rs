//! The controller's modes and their transitions, as a pure state machine.
//!
//! ```text
//! Boot ─► Idle ⇄ Ready ─start─► Executing ⇄ Paused ─► … ─► Done
//!          │       │               │  ▲        │
//!          └───────┴──── jog ──────┼──┼────────┘   Jog returns to where it came from
//!   any motion ── gate stop ──► ProtectiveStop ── reset (cause gone) ──► Paused | Idle
//!   any ── hardware fault ──► Fault ── reset (cause gone) ──► Idle
//!   any ── quit, SIGINT/SIGTERM, end of run ──► ShuttingDown (category 1 stop, drives off, exit)
//! ```
//!
//! Idle after Boot has the drives off: the gate's start-up latch stands until the operator's
//! `power on` (or `reset`); the controller, not this machine, checks it (`Start` and jog are
//! refused until then).
//!
//! The machine decides; it does not move anything. The loop feeds it one [`Event`] at a time
//! and logs every [`Transition`] with its [`Cause`]. Refused operator commands come back as
//! [`Refusal`]s so the operator hears why. Allocation-free and `Copy` throughout.

use registration::wire::Bone;
use safety::Reason;
use serde::Serialize;

/// The controller's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Start-up checks running.
    Boot,
    /// Running, no job can start (a registration is missing).
    Idle,
    /// Every bone of the job has a valid registration and its passes: start allowed.
    Ready,
    /// Milling the planned passes.
    Executing,
    /// Job interrupted, arm holding; resume continues where it stopped.
    Paused,
    /// Every pass of the job is done.
    Done,
    /// Force-guided jog.
    Jog,
    /// The safety gate stopped motion; latched until a reset once the cause is gone.
    ProtectiveStop,
    /// A hardware fault; latched until a reset once the cause is gone.
    Fault,
    /// The run is ending: a category 1 stop, the drives off, then the loop ends. Final.
    ShuttingDown,
}

impl Mode {
    /// Stable lower-case name for logs.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Boot => "boot",
            Mode::Idle => "idle",
            Mode::Ready => "ready",
            Mode::Executing => "executing",
            Mode::Paused => "paused",
            Mode::Done => "done",
            Mode::Jog => "jog",
            Mode::ProtectiveStop => "protective_stop",
            Mode::Fault => "fault",
            Mode::ShuttingDown => "shutting_down",
        }
    }
}

/// Constraint of the force-guided jog.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JogMode {
    /// Six degrees of freedom.
    Free,
    /// Translation only, orientation held.
    Translation,
    /// Within the current resection plane and its boundary.
    InPlane,
}

/// A command from the operator (stdin or the iceoryx2 operator service).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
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

/// Why the run is ending.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ShutdownCause {
    /// The operator's `quit`.
    Quit,
    /// SIGINT (Ctrl-C).
    Sigint,
    /// SIGTERM (a service manager, `kill`).
    Sigterm,
    /// The run's own end: its duration, the job done, a stop at rest for the time asked.
    EndOfRun,
}

impl ShutdownCause {
    /// Stable snake-case code for logs and STATS.json.
    pub fn code(self) -> &'static str {
        match self {
            ShutdownCause::Quit => "quit",
            ShutdownCause::Sigint => "sigint",
            ShutdownCause::Sigterm => "sigterm",
            ShutdownCause::EndOfRun => "end_of_run",
        }
    }
}

/// What a hardware fault was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HardwareFault {
    /// The joint servo link failed (timeout, bad frames, device fault).
    Robot,
    /// The force/torque sensor link failed.
    ForceSensor,
}

/// Why the registration stopped being usable mid-job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RegistrationHazard {
    /// The publisher process is gone or its heartbeat stopped.
    PublisherLost,
    /// A new registration (another identity than the one in use: another result, whichever
    /// publisher sent it) arrived.
    NewRegistration,
    /// A message failed validation (checksum, NaN, not rigid, wrong bone).
    Rejected,
}

/// One input to the machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Start-up checks passed.
    StartupComplete,
    /// Whether every bone of the job has a usable registration and passes right now.
    RegistrationsReady(bool),
    /// A registration became unusable while a bone of the job depends on it.
    Registration(Bone, RegistrationHazard),
    /// An operator command.
    Operator(OperatorCommand),
    /// The safety gate latched a stop, for this reason.
    GateStop(Reason),
    /// The gate accepted a reset: the cause is gone.
    GateReset,
    /// A hardware fault.
    Fault(HardwareFault),
    /// Hardware that faulted answers properly again (a reset may now clear the fault).
    FaultCleared,
    /// The job's last pass finished.
    JobFinished,
    /// The loop itself must pause the job (no IK solution): the [`LoopPause`] says why.
    Pause(LoopPause),
    /// The run is ending.
    Shutdown(ShutdownCause),
}

/// Why a transition happened, for the log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    /// Start-up checks passed.
    StartupComplete,
    /// Every bone has a valid registration.
    RegistrationsValid,
    /// A registration is missing or no longer valid.
    RegistrationMissing,
    /// A registration hazard on a bone.
    Registration(BoneName, RegistrationHazard),
    /// An operator command.
    Operator(OperatorCommand),
    /// A gate stop with its reason (serialised as the reason's code).
    GateStop(#[serde(serialize_with = "reason_code")] Reason),
    /// The reset was accepted.
    ResetAccepted,
    /// A hardware fault.
    Fault(HardwareFault),
    /// The job finished.
    JobFinished,
    /// The loop paused the job for this reason.
    Loop(LoopPause),
    /// The run is ending.
    Shutdown(ShutdownCause),
}

/// Serialises a gate [`Reason`] as its stable code (`"force_limit"`), as every log writes it.
fn reason_code<S: serde::Serializer>(r: &Reason, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(r.code())
}

/// Why the loop itself paused the job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LoopPause {
    /// The inverse kinematics found no solution for the path's next pose.
    IkNoSolution,
}

impl LoopPause {
    /// Stable snake-case code for logs and STATS.json (`ik_no_solution`).
    pub fn code(self) -> &'static str {
        match self {
            LoopPause::IkNoSolution => "ik_no_solution",
        }
    }
}

/// Why the job paused, as STATS.json `pauses` counts it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PauseCause {
    /// The operator's `pause` (or jog left back into Paused).
    Operator,
    /// A registration hazard: the publisher lost, a new registration, a rejected message.
    Registration(RegistrationHazard),
    /// A protective stop's or a fault's reset, back into the paused job.
    ResetAfterStop,
    /// The loop paused the job.
    Loop(LoopPause),
    /// A cause that does not pause a job (never seen on a transition into Paused).
    Other,
}

impl PauseCause {
    /// What paused the job, from the cause of a transition into `Paused`.
    pub fn of(cause: &Cause) -> PauseCause {
        match *cause {
            Cause::Operator(_) => PauseCause::Operator,
            Cause::Registration(_, h) => PauseCause::Registration(h),
            Cause::ResetAccepted => PauseCause::ResetAfterStop,
            Cause::Loop(why) => PauseCause::Loop(why),
            Cause::StartupComplete
            | Cause::RegistrationsValid
            | Cause::RegistrationMissing
            | Cause::GateStop(_)
            | Cause::Fault(_)
            | Cause::JobFinished
            | Cause::Shutdown(_) => PauseCause::Other,
        }
    }

    /// Stable code for STATS.json and reports (`operator`, `registration_publisher_lost`,
    /// `registration_new`, `registration_rejected`, `reset_after_stop`, a loop code, `other`).
    pub fn code(self) -> &'static str {
        match self {
            PauseCause::Operator => "operator",
            PauseCause::Registration(RegistrationHazard::PublisherLost) => {
                "registration_publisher_lost"
            }
            PauseCause::Registration(RegistrationHazard::NewRegistration) => "registration_new",
            PauseCause::Registration(RegistrationHazard::Rejected) => "registration_rejected",
            PauseCause::ResetAfterStop => "reset_after_stop",
            PauseCause::Loop(why) => why.code(),
            PauseCause::Other => "other",
        }
    }
}

/// Why motion stopped first in a run: a gate stop or a hardware fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The safety gate stopped the motion.
    Gate(Reason),
    /// A hardware link faulted.
    Fault(HardwareFault),
}

impl StopReason {
    /// Stable code for STATS.json, the log and the reports: the gate reason's code
    /// (`force_limit`, …), or `robot_link_fault` / `force_sensor_fault`.
    pub fn code(self) -> &'static str {
        match self {
            StopReason::Gate(r) => r.code(),
            StopReason::Fault(f) => f.stop_code(),
        }
    }
}

impl HardwareFault {
    /// The stop code of this fault (`robot_link_fault`, `force_sensor_fault`).
    pub fn stop_code(self) -> &'static str {
        match self {
            HardwareFault::Robot => "robot_link_fault",
            HardwareFault::ForceSensor => "force_sensor_fault",
        }
    }
}

/// A bone name that serialises as its lower-case name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoneName(pub Bone);

impl Serialize for BoneName {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.0.name())
    }
}

/// A mode change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Transition {
    /// Mode before.
    pub from: Mode,
    /// Mode after.
    pub to: Mode,
    /// Why.
    pub cause: Cause,
}

/// An operator command that was not carried out, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Refusal {
    /// The command.
    pub command: OperatorCommand,
    /// The mode it arrived in.
    pub mode: Mode,
    /// Why it was refused.
    pub why: &'static str,
}

/// What handling one event produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Nothing changed.
    None,
    /// The mode changed.
    Transition(Transition),
    /// An operator command was refused.
    Refused(Refusal),
    /// The command was taken without a mode change (enable, accept, reset request…).
    Noted,
}

/// The mode machine. See the module documentation.
#[derive(Debug, Clone)]
pub struct ModeMachine {
    mode: Mode,
    /// Where jog returns to.
    before_jog: Mode,
    /// A job was started and is not finished or aborted.
    job_active: bool,
    /// A new registration (during a job, or after the job was Ready) waits to be accepted.
    awaiting_acceptance: Option<Bone>,
    /// The fault that latched `Fault` still stands.
    fault_present: bool,
    jog_mode: JogMode,
}

impl Default for ModeMachine {
    fn default() -> Self {
        Self::new()
    }
}

impl ModeMachine {
    /// A machine in `Boot`.
    pub fn new() -> Self {
        Self {
            mode: Mode::Boot,
            before_jog: Mode::Idle,
            job_active: false,
            awaiting_acceptance: None,
            fault_present: false,
            jog_mode: JogMode::Free,
        }
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The jog constraint (meaningful in `Jog`).
    pub fn jog_mode(&self) -> JogMode {
        self.jog_mode
    }

    /// A job is under way (started, not finished or aborted).
    pub fn job_active(&self) -> bool {
        self.job_active
    }

    /// The bone whose new registration waits for the operator's acceptance (mid-job: the job
    /// stays paused; before Start: the job cannot become Ready).
    pub fn awaiting_acceptance(&self) -> Option<Bone> {
        self.awaiting_acceptance
    }

    /// True in the modes where the arm follows a trajectory or the surgeon's hand.
    pub fn in_motion_mode(&self) -> bool {
        matches!(self.mode, Mode::Executing | Mode::Jog)
    }

    fn go(&mut self, to: Mode, cause: Cause) -> Outcome {
        let from = self.mode;
        if from == to {
            return Outcome::None;
        }
        self.mode = to;
        Outcome::Transition(Transition { from, to, cause })
    }

    fn refuse(&self, command: OperatorCommand, why: &'static str) -> Outcome {
        Outcome::Refused(Refusal {
            command,
            mode: self.mode,
            why,
        })
    }

    /// Handles one event.
    pub fn handle(&mut self, event: Event) -> Outcome {
        if self.mode == Mode::ShuttingDown {
            // Final: nothing changes the mode any more; operators hear why.
            return match event {
                Event::Operator(OperatorCommand::EStop | OperatorCommand::Quit) => Outcome::Noted,
                Event::Operator(cmd) => self.refuse(cmd, "the run is shutting down"),
                Event::StartupComplete
                | Event::RegistrationsReady(_)
                | Event::Registration(..)
                | Event::GateStop(_)
                | Event::GateReset
                | Event::Fault(_)
                | Event::FaultCleared
                | Event::JobFinished
                | Event::Pause(_)
                | Event::Shutdown(_) => Outcome::None,
            };
        }
        match event {
            Event::Shutdown(cause) => {
                self.job_active = false;
                self.awaiting_acceptance = None;
                self.go(Mode::ShuttingDown, Cause::Shutdown(cause))
            }
            Event::StartupComplete if self.mode == Mode::Boot => {
                self.go(Mode::Idle, Cause::StartupComplete)
            }
            Event::StartupComplete => Outcome::None,
            Event::RegistrationsReady(ready) => match (self.mode, ready) {
                (Mode::Idle, true) if !self.job_active && self.awaiting_acceptance.is_none() => {
                    self.go(Mode::Ready, Cause::RegistrationsValid)
                }
                (Mode::Ready, false) => self.go(Mode::Idle, Cause::RegistrationMissing),
                (
                    Mode::Boot
                    | Mode::Idle
                    | Mode::Ready
                    | Mode::Executing
                    | Mode::Paused
                    | Mode::Done
                    | Mode::Jog
                    | Mode::ProtectiveStop
                    | Mode::Fault
                    | Mode::ShuttingDown,
                    _,
                ) => Outcome::None,
            },
            Event::Registration(bone, hazard) => {
                if hazard == RegistrationHazard::NewRegistration {
                    self.awaiting_acceptance = Some(bone);
                }
                match self.mode {
                    Mode::Executing => {
                        self.go(Mode::Paused, Cause::Registration(BoneName(bone), hazard))
                    }
                    Mode::Ready => self.go(Mode::Idle, Cause::Registration(BoneName(bone), hazard)),
                    Mode::Boot
                    | Mode::Idle
                    | Mode::Paused
                    | Mode::Done
                    | Mode::Jog
                    | Mode::ProtectiveStop
                    | Mode::Fault
                    | Mode::ShuttingDown => Outcome::None,
                }
            }
            Event::Operator(cmd) => self.operator(cmd),
            Event::GateStop(reason) => match self.mode {
                Mode::ProtectiveStop | Mode::Fault => Outcome::None,
                Mode::Boot
                | Mode::Idle
                | Mode::Ready
                | Mode::Executing
                | Mode::Paused
                | Mode::Done
                | Mode::Jog
                | Mode::ShuttingDown => self.go(Mode::ProtectiveStop, Cause::GateStop(reason)),
            },
            Event::GateReset => {
                if self.mode == Mode::ProtectiveStop {
                    let to = if self.job_active {
                        Mode::Paused
                    } else {
                        Mode::Idle
                    };
                    self.go(to, Cause::ResetAccepted)
                } else {
                    Outcome::None
                }
            }
            Event::Fault(kind) => {
                self.fault_present = true;
                self.go(Mode::Fault, Cause::Fault(kind))
            }
            Event::FaultCleared => {
                self.fault_present = false;
                Outcome::None
            }
            Event::JobFinished if self.mode == Mode::Executing => {
                self.job_active = false;
                self.go(Mode::Done, Cause::JobFinished)
            }
            Event::JobFinished => Outcome::None,
            Event::Pause(why) if self.mode == Mode::Executing => {
                self.go(Mode::Paused, Cause::Loop(why))
            }
            Event::Pause(_) => Outcome::None,
        }
    }

    fn operator(&mut self, cmd: OperatorCommand) -> Outcome {
        let cause = Cause::Operator(cmd);
        match cmd {
            OperatorCommand::Start => match (self.mode, self.awaiting_acceptance) {
                (Mode::Ready, None) => {
                    self.job_active = true;
                    self.go(Mode::Executing, cause)
                }
                (_, Some(_)) => self.refuse(cmd, "a new registration must be accepted first"),
                (
                    Mode::Boot
                    | Mode::Idle
                    | Mode::Executing
                    | Mode::Paused
                    | Mode::Done
                    | Mode::Jog
                    | Mode::ProtectiveStop
                    | Mode::Fault
                    | Mode::ShuttingDown,
                    None,
                ) => self.refuse(
                    cmd,
                    "start needs Ready: a valid registration and passes for every bone",
                ),
            },
            OperatorCommand::Pause => match self.mode {
                Mode::Executing => self.go(Mode::Paused, cause),
                Mode::Boot
                | Mode::Idle
                | Mode::Ready
                | Mode::Paused
                | Mode::Done
                | Mode::Jog
                | Mode::ProtectiveStop
                | Mode::Fault
                | Mode::ShuttingDown => self.refuse(cmd, "nothing is executing"),
            },
            OperatorCommand::Resume => match (self.mode, self.awaiting_acceptance) {
                (Mode::Paused, None) => self.go(Mode::Executing, cause),
                (Mode::Paused, Some(_)) => {
                    self.refuse(cmd, "a new registration must be accepted first")
                }
                (
                    Mode::Boot
                    | Mode::Idle
                    | Mode::Ready
                    | Mode::Executing
                    | Mode::Done
                    | Mode::Jog
                    | Mode::ProtectiveStop
                    | Mode::Fault
                    | Mode::ShuttingDown,
                    _,
                ) => self.refuse(cmd, "resume needs Paused"),
            },
            OperatorCommand::AcceptRegistration => match self.awaiting_acceptance {
                Some(_) => {
                    self.awaiting_acceptance = None;
                    Outcome::Noted
                }
                None => self.refuse(cmd, "no new registration is waiting"),
            },
            OperatorCommand::Abort => match self.mode {
                // A new registration waiting for acceptance still waits: the next job needs it
                // accepted too.
                Mode::Executing | Mode::Paused | Mode::Ready | Mode::Done => {
                    self.job_active = false;
                    self.go(Mode::Idle, cause)
                }
                Mode::ProtectiveStop | Mode::Fault => {
                    // The stop stays latched; the job is abandoned so the reset leads to Idle.
                    self.job_active = false;
                    Outcome::Noted
                }
                Mode::Boot | Mode::Idle | Mode::Jog | Mode::ShuttingDown => {
                    self.refuse(cmd, "no job to abort")
                }
            },
            OperatorCommand::JogOn(m) => match self.mode {
                Mode::Idle | Mode::Ready | Mode::Paused | Mode::Done => {
                    self.before_jog = self.mode;
                    self.jog_mode = m;
                    self.go(Mode::Jog, cause)
                }
                Mode::Jog => {
                    self.jog_mode = m;
                    Outcome::Noted
                }
                Mode::Boot
                | Mode::Executing
                | Mode::ProtectiveStop
                | Mode::Fault
                | Mode::ShuttingDown => {
                    self.refuse(cmd, "jog is allowed from Idle, Ready, Paused or Done")
                }
            },
            OperatorCommand::JogOff => match self.mode {
                Mode::Jog => {
                    let back = if self.before_jog == Mode::Ready {
                        Mode::Idle
                    } else {
                        self.before_jog
                    };
                    // Ready is re-earned from the registrations on the next cycle.
                    self.go(back, cause)
                }
                Mode::Boot
                | Mode::Idle
                | Mode::Ready
                | Mode::Executing
                | Mode::Paused
                | Mode::Done
                | Mode::ProtectiveStop
                | Mode::Fault
                | Mode::ShuttingDown => self.refuse(cmd, "not jogging"),
            },
            OperatorCommand::Reset => match self.mode {
                Mode::Fault if !self.fault_present => {
                    let to = if self.job_active {
                        Mode::Paused
                    } else {
                        Mode::Idle
                    };
                    self.go(to, Cause::ResetAccepted)
                }
                Mode::Fault => self.refuse(cmd, "the fault is still present"),
                // The gate decides whether a protective stop may be reset (Event::GateReset).
                Mode::ProtectiveStop => Outcome::Noted,
                Mode::Boot
                | Mode::Idle
                | Mode::Ready
                | Mode::Executing
                | Mode::Paused
                | Mode::Done
                | Mode::Jog
                | Mode::ShuttingDown => self.refuse(cmd, "nothing to reset"),
            },
            // The gate latches the category 0 stop and reports it as a GateStop event; enable
            // and the e-stop button are inputs of the gate, not modes.
            OperatorCommand::PowerOn => match self.mode {
                Mode::Boot => self.refuse(cmd, "the start-up checks are not done"),
                // Whether the drives may be powered is the gate's decision.
                Mode::Idle
                | Mode::Ready
                | Mode::Executing
                | Mode::Paused
                | Mode::Done
                | Mode::Jog
                | Mode::ProtectiveStop
                | Mode::Fault
                | Mode::ShuttingDown => Outcome::Noted,
            },
            OperatorCommand::EStop
            | OperatorCommand::EnableHeld
            | OperatorCommand::EnableReleased
            | OperatorCommand::EStopReleased
            | OperatorCommand::Quit => Outcome::Noted,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use OperatorCommand as Op;

    fn ready() -> ModeMachine {
        let mut m = ModeMachine::new();
        m.handle(Event::StartupComplete);
        m.handle(Event::RegistrationsReady(true));
        assert_eq!(m.mode(), Mode::Ready);
        m
    }

    fn to(outcome: Outcome) -> Mode {
        match outcome {
            Outcome::Transition(t) => t.to,
            other => panic!("expected a transition, got {other:?}"),
        }
    }

    #[test]
    fn nominal_job() {
        let mut m = ready();
        assert_eq!(to(m.handle(Event::Operator(Op::Start))), Mode::Executing);
        assert_eq!(to(m.handle(Event::Operator(Op::Pause))), Mode::Paused);
        assert_eq!(to(m.handle(Event::Operator(Op::Resume))), Mode::Executing);
        assert_eq!(to(m.handle(Event::JobFinished)), Mode::Done);
        assert!(!m.job_active());
    }

    #[test]
    fn no_start_without_registrations() {
        let mut m = ModeMachine::new();
        m.handle(Event::StartupComplete);
        assert!(matches!(
            m.handle(Event::Operator(Op::Start)),
            Outcome::Refused(_)
        ));
        assert_eq!(m.mode(), Mode::Idle);
        m.handle(Event::RegistrationsReady(true));
        m.handle(Event::RegistrationsReady(false));
        assert_eq!(m.mode(), Mode::Idle);
    }

    #[test]
    fn new_registration_mid_cut_needs_acceptance() {
        let mut m = ready();
        m.handle(Event::Operator(Op::Start));
        let t = m.handle(Event::Registration(
            Bone::Femur,
            RegistrationHazard::NewRegistration,
        ));
        assert_eq!(to(t), Mode::Paused);
        assert!(matches!(
            m.handle(Event::Operator(Op::Resume)),
            Outcome::Refused(_)
        ));
        assert_eq!(
            m.handle(Event::Operator(Op::AcceptRegistration)),
            Outcome::Noted
        );
        assert_eq!(to(m.handle(Event::Operator(Op::Resume))), Mode::Executing);
    }

    #[test]
    fn new_registration_before_start_leaves_ready_until_accepted() {
        let mut m = ready();
        let t = m.handle(Event::Registration(
            Bone::Tibia,
            RegistrationHazard::NewRegistration,
        ));
        assert_eq!(to(t), Mode::Idle);
        assert_eq!(m.awaiting_acceptance(), Some(Bone::Tibia));
        // Ready is not re-earned, and Start says why.
        assert_eq!(m.handle(Event::RegistrationsReady(true)), Outcome::None);
        match m.handle(Event::Operator(Op::Start)) {
            Outcome::Refused(r) => assert!(r.why.contains("accepted"), "{}", r.why),
            other => panic!("start taken: {other:?}"),
        }
        assert_eq!(
            m.handle(Event::Operator(Op::AcceptRegistration)),
            Outcome::Noted
        );
        assert_eq!(to(m.handle(Event::RegistrationsReady(true))), Mode::Ready);
        assert_eq!(to(m.handle(Event::Operator(Op::Start))), Mode::Executing);
    }

    #[test]
    fn abort_keeps_a_new_registration_waiting() {
        let mut m = ready();
        m.handle(Event::Operator(Op::Start));
        m.handle(Event::Registration(
            Bone::Femur,
            RegistrationHazard::NewRegistration,
        ));
        assert_eq!(to(m.handle(Event::Operator(Op::Abort))), Mode::Idle);
        assert_eq!(m.awaiting_acceptance(), Some(Bone::Femur));
        assert_eq!(m.handle(Event::RegistrationsReady(true)), Outcome::None);
    }

    #[test]
    fn publisher_loss_pauses() {
        let mut m = ready();
        m.handle(Event::Operator(Op::Start));
        let t = m.handle(Event::Registration(
            Bone::Tibia,
            RegistrationHazard::PublisherLost,
        ));
        assert_eq!(to(t), Mode::Paused);
        assert_eq!(m.awaiting_acceptance(), None);
    }

    #[test]
    fn gate_stops_latch_until_the_gate_resets() {
        let mut m = ready();
        m.handle(Event::Operator(Op::Start));
        assert_eq!(
            to(m.handle(Event::GateStop(Reason::CuttingOverload))),
            Mode::ProtectiveStop
        );
        // The operator's reset is only noted: the gate decides.
        assert_eq!(m.handle(Event::Operator(Op::Reset)), Outcome::Noted);
        assert_eq!(m.mode(), Mode::ProtectiveStop);
        assert!(matches!(
            m.handle(Event::Operator(Op::Resume)),
            Outcome::Refused(_)
        ));
        assert_eq!(to(m.handle(Event::GateReset)), Mode::Paused);
    }

    #[test]
    fn faults_latch_until_cleared_and_reset() {
        let mut m = ready();
        assert_eq!(
            to(m.handle(Event::Fault(HardwareFault::ForceSensor))),
            Mode::Fault
        );
        assert!(matches!(
            m.handle(Event::Operator(Op::Reset)),
            Outcome::Refused(_)
        ));
        m.handle(Event::FaultCleared);
        assert_eq!(to(m.handle(Event::Operator(Op::Reset))), Mode::Idle);
    }

    #[test]
    fn jog_returns_where_it_came_from() {
        let mut m = ready();
        m.handle(Event::Operator(Op::Start));
        m.handle(Event::Operator(Op::Pause));
        assert_eq!(
            to(m.handle(Event::Operator(Op::JogOn(JogMode::InPlane)))),
            Mode::Jog
        );
        assert_eq!(m.jog_mode(), JogMode::InPlane);
        assert_eq!(to(m.handle(Event::Operator(Op::JogOff))), Mode::Paused);
        // Not from Executing: the job must be paused first.
        m.handle(Event::Operator(Op::Resume));
        assert!(matches!(
            m.handle(Event::Operator(Op::JogOn(JogMode::Free))),
            Outcome::Refused(_)
        ));
    }

    #[test]
    fn shutting_down_is_final() {
        let mut m = ready();
        m.handle(Event::Operator(Op::Start));
        let t = m.handle(Event::Shutdown(ShutdownCause::Sigterm));
        assert_eq!(to(t), Mode::ShuttingDown);
        assert!(!m.job_active());
        for e in [
            Event::GateStop(Reason::Shutdown),
            Event::Fault(HardwareFault::Robot),
            Event::RegistrationsReady(true),
            Event::JobFinished,
            Event::GateReset,
        ] {
            assert_eq!(m.handle(e), Outcome::None, "{e:?}");
        }
        assert!(matches!(
            m.handle(Event::Operator(Op::Resume)),
            Outcome::Refused(_)
        ));
        assert_eq!(m.handle(Event::Operator(Op::EStop)), Outcome::Noted);
        assert_eq!(m.mode(), Mode::ShuttingDown);
    }

    #[test]
    fn abort_ends_the_job() {
        let mut m = ready();
        m.handle(Event::Operator(Op::Start));
        assert_eq!(to(m.handle(Event::Operator(Op::Abort))), Mode::Idle);
        assert!(!m.job_active());
        // Ready is earned again from the registrations.
        assert_eq!(to(m.handle(Event::RegistrationsReady(true))), Mode::Ready);
    }
}
