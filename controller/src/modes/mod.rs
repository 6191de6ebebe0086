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

#[cfg(test)]
mod tests;
mod types;

pub use wire::operator::{JogMode, OperatorCommand};

pub use types::{
    Cause, Event, HardwareFault, LoopPause, Mode, Outcome, PauseCause, Refusal, RegistrationHazard,
    ShutdownCause, StopReason, Transition,
};

use wire::Bone;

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

/// The mode a job may start from, as the mode machine decides `start` (the controller puts the
/// planned trajectories in use only for a start the machine will take: a refused command
/// changes nothing).
pub fn start_allowed_from(mode: Mode) -> bool {
    mode == Mode::Ready
}

/// The modes a jog may start from (the controller tares the force sensor only for a jog that
/// will start: a refused command changes nothing).
pub fn jog_allowed_from(mode: Mode) -> bool {
    matches!(mode, Mode::Idle | Mode::Ready | Mode::Paused | Mode::Done)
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
                    Mode::Executing => self.go(Mode::Paused, Cause::Registration(bone, hazard)),
                    Mode::Ready => self.go(Mode::Idle, Cause::Registration(bone, hazard)),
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
            // A pause in the job's last moments: its ramp carries the path to the end, and the
            // job is done (before, `Paused` swallowed the event and `resume` then held for
            // ever in `Executing`, nothing left to finish).
            Event::JobFinished if matches!(self.mode, Mode::Executing | Mode::Paused) => {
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
                // `start_allowed_from`'s rule.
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
                Mode::Jog => {
                    self.jog_mode = m;
                    Outcome::Noted
                }
                from if jog_allowed_from(from) => {
                    self.before_jog = self.mode;
                    self.jog_mode = m;
                    self.go(Mode::Jog, cause)
                }
                _ => self.refuse(cmd, "jog is allowed from Idle, Ready, Paused or Done"),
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
