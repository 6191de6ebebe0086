//! The mode machine's vocabulary: the modes, the operator's commands, the events the loop
//! feeds in and the causes and outcomes it gets back, and the reasons the run's report counts
//! ([`PauseCause`], [`StopReason`]). Every enum has its stable code (`name()`/`code()`), the
//! string the log, STATS.json and the reports write; serialisation uses the same strings.

use safety::Reason;
use serde::Serialize;
use wire::Bone;
use wire::operator::OperatorCommand;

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
    Registration(Bone, RegistrationHazard),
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
