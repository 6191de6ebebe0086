//! The operator's safety inputs — the emergency stop and the enabling device — and where they
//! come from.
//!
//! - [`InputSource::Operator`] (the emulated rig, the simulator, tests): the operator's
//!   commands (`enable on|off`, `estop`, `estop release`) are the inputs.
//! - [`InputSource::Hardware`] (`--backend serial`): the servo controller reads both as digital
//!   inputs and reports them in every state frame ([`RobotBackend::hardware_inputs`]). Software
//!   (stdin, the iceoryx2 operator service) may press the e-stop — a latch of its own, OR-ed
//!   with the button — but never release it nor enable motion: those commands are refused. A
//!   software e-stop is released by pressing and releasing the hardware button (a physical act
//!   at the robot), and a missing or stale report counts as the e-stop pressed and the enabling
//!   device released (fail-safe).
//!
//! Allocation-free; every change is reported so the loop can log it.
//!
//! [`RobotBackend::hardware_inputs`]: crate::hw::RobotBackend::hardware_inputs

use crate::hw::HardwareInputs;
use crate::modes::OperatorCommand;
use crate::telemetry::Note;

/// Where the e-stop and the enabling device come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InputSource {
    /// The operator's commands (no hardware inputs: emulated rig, simulator).
    #[default]
    Operator,
    /// The robot backend's digital inputs; software may only press the e-stop.
    Hardware,
}

/// A change of the inputs, for the log (`note` records).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputChange {
    /// The hardware e-stop was pressed (`true`) or released.
    HardwareEStop(bool),
    /// The hardware enabling device was taken (`true`) or let go.
    HardwareEnabling(bool),
    /// The software e-stop latch was released by cycling the hardware button.
    SoftwareEStopCleared,
    /// The backend stopped reporting its inputs (or its report went stale): counted as the
    /// e-stop pressed.
    HardwareInputsLost,
}

impl InputChange {
    /// `(what, detail)` of the log note.
    pub fn note(self) -> (Note, &'static str) {
        match self {
            InputChange::HardwareEStop(true) => (Note::HardwareEstop, "pressed"),
            InputChange::HardwareEStop(false) => (Note::HardwareEstop, "released"),
            InputChange::HardwareEnabling(true) => (Note::EnablingDevice, "held"),
            InputChange::HardwareEnabling(false) => (Note::EnablingDevice, "released"),
            InputChange::SoftwareEStopCleared => (
                Note::SoftwareEstopCleared,
                "hardware e-stop pressed and released",
            ),
            InputChange::HardwareInputsLost => (Note::HardwareInputsLost, "counted as e-stop"),
        }
    }
}

/// Refusal text of a software command that only the hardware may give.
pub const REFUSE_ENABLE: &str =
    "the enabling device is a hardware input on this backend: hold it at the robot";
/// Refusal text of a software e-stop release.
pub const REFUSE_ESTOP_RELEASE: &str =
    "software may press the e-stop but not release it: press and release the hardware e-stop";

/// The e-stop and enabling device the gate sees. See the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SafetyInputs {
    source: InputSource,
    /// Operator source: the enabling device; hardware source: unused.
    sw_enabling: bool,
    /// The software e-stop (a latch with the hardware source).
    sw_estop: bool,
    /// The hardware button was seen pressed since the software latch was set.
    sw_estop_cycled: bool,
    /// The newest hardware report, if it is fresh.
    hw: Option<HardwareInputs>,
}

impl SafetyInputs {
    /// Inputs from `source`: nothing held, nothing pressed — and with the hardware source the
    /// e-stop counts as pressed until the first report.
    pub fn new(source: InputSource) -> Self {
        Self {
            source,
            sw_enabling: false,
            sw_estop: false,
            sw_estop_cycled: false,
            hw: None,
        }
    }

    /// Where the inputs come from.
    pub fn source(&self) -> InputSource {
        self.source
    }

    /// The e-stop is pressed (software, hardware, or an unknown hardware state).
    pub fn estop_pressed(&self) -> bool {
        match self.source {
            InputSource::Operator => self.sw_estop,
            InputSource::Hardware => self.sw_estop || self.hw.is_none_or(|h| h.estop_pressed),
        }
    }

    /// The enabling device is held.
    pub fn enabling_held(&self) -> bool {
        match self.source {
            InputSource::Operator => self.sw_enabling,
            InputSource::Hardware => self.hw.is_some_and(|h| h.enabling_held),
        }
    }

    /// An operator command that sets an input: `Ok` when taken, the refusal's text when the
    /// hardware owns that input. Other commands are not inputs and are taken unchanged.
    pub fn command(&mut self, cmd: OperatorCommand) -> Result<(), &'static str> {
        match (self.source, cmd) {
            (_, OperatorCommand::EStop) => {
                if !self.sw_estop {
                    self.sw_estop = true;
                    self.sw_estop_cycled = false;
                }
                Ok(())
            }
            (InputSource::Operator, OperatorCommand::EStopReleased) => {
                self.sw_estop = false;
                Ok(())
            }
            (InputSource::Operator, OperatorCommand::EnableHeld) => {
                self.sw_enabling = true;
                Ok(())
            }
            (InputSource::Operator, OperatorCommand::EnableReleased) => {
                self.sw_enabling = false;
                Ok(())
            }
            (InputSource::Hardware, OperatorCommand::EStopReleased) => Err(REFUSE_ESTOP_RELEASE),
            (
                InputSource::Hardware,
                OperatorCommand::EnableHeld | OperatorCommand::EnableReleased,
            ) => Err(REFUSE_ENABLE),
            // Not an input: taken unchanged.
            (
                _,
                OperatorCommand::Start
                | OperatorCommand::Pause
                | OperatorCommand::Resume
                | OperatorCommand::Abort
                | OperatorCommand::JogOn(_)
                | OperatorCommand::JogOff
                | OperatorCommand::Reset
                | OperatorCommand::PowerOn
                | OperatorCommand::AcceptRegistration
                | OperatorCommand::Quit,
            ) => Ok(()),
        }
    }

    /// Takes the backend's report of this cycle (`None`: the backend has none, or the joint
    /// state it came with is stale); returns what changed. A no-op with the operator source.
    pub fn update(&mut self, report: Option<HardwareInputs>) -> heapless::Vec<InputChange, 4> {
        let mut changes = heapless::Vec::new();
        if self.source != InputSource::Hardware {
            return changes;
        }
        let before = self.hw;
        self.hw = report;
        match (before, report) {
            (Some(_), None) => {
                let _ = changes.push(InputChange::HardwareInputsLost);
            }
            (b, Some(now)) => {
                let was = b.unwrap_or(HardwareInputs {
                    estop_pressed: false,
                    enabling_held: false,
                });
                if b.is_none() || was.estop_pressed != now.estop_pressed {
                    // The first report says where the button stands only when pressed.
                    if b.is_some() || now.estop_pressed {
                        let _ = changes.push(InputChange::HardwareEStop(now.estop_pressed));
                    }
                }
                if was.enabling_held != now.enabling_held {
                    let _ = changes.push(InputChange::HardwareEnabling(now.enabling_held));
                }
                if self.sw_estop {
                    if now.estop_pressed {
                        self.sw_estop_cycled = true;
                    } else if self.sw_estop_cycled {
                        self.sw_estop = false;
                        self.sw_estop_cycled = false;
                        let _ = changes.push(InputChange::SoftwareEStopCleared);
                    }
                }
            }
            (None, None) => {}
        }
        changes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use OperatorCommand as Op;

    fn hw(estop: bool, enable: bool) -> Option<HardwareInputs> {
        Some(HardwareInputs {
            estop_pressed: estop,
            enabling_held: enable,
        })
    }

    #[test]
    fn the_operator_source_follows_the_commands() {
        let mut s = SafetyInputs::new(InputSource::Operator);
        assert!(!s.estop_pressed() && !s.enabling_held());
        s.command(Op::EnableHeld).unwrap();
        s.command(Op::EStop).unwrap();
        assert!(s.estop_pressed() && s.enabling_held());
        s.command(Op::EStopReleased).unwrap();
        assert!(!s.estop_pressed());
        // Hardware reports are ignored.
        assert!(s.update(hw(true, false)).is_empty());
        assert!(!s.estop_pressed() && s.enabling_held());
    }

    #[test]
    fn software_cannot_release_the_estop_nor_enable_motion_on_hardware() {
        let mut s = SafetyInputs::new(InputSource::Hardware);
        // Unknown until the first report: pressed, not enabled.
        assert!(s.estop_pressed() && !s.enabling_held());
        s.update(hw(false, false));
        assert!(!s.estop_pressed());
        assert_eq!(s.command(Op::EnableHeld), Err(REFUSE_ENABLE));
        assert_eq!(s.command(Op::EnableReleased), Err(REFUSE_ENABLE));
        assert!(!s.enabling_held());
        let c = s.update(hw(false, true));
        assert_eq!(c.as_slice(), &[InputChange::HardwareEnabling(true)]);
        assert!(s.enabling_held());
        // Software presses the e-stop; it stays pressed whatever software says next.
        s.command(Op::EStop).unwrap();
        assert_eq!(s.command(Op::EStopReleased), Err(REFUSE_ESTOP_RELEASE));
        for _ in 0..3 {
            s.update(hw(false, true));
            assert!(s.estop_pressed());
        }
        // Pressing and releasing the button releases the software latch too.
        let c = s.update(hw(true, true));
        assert_eq!(c.as_slice(), &[InputChange::HardwareEStop(true)]);
        assert!(s.estop_pressed());
        let c = s.update(hw(false, true));
        assert_eq!(
            c.as_slice(),
            &[
                InputChange::HardwareEStop(false),
                InputChange::SoftwareEStopCleared
            ]
        );
        assert!(!s.estop_pressed());
    }

    #[test]
    fn a_lost_report_is_an_estop_and_no_enabling() {
        let mut s = SafetyInputs::new(InputSource::Hardware);
        s.update(hw(false, true));
        assert!(!s.estop_pressed() && s.enabling_held());
        let c = s.update(None);
        assert_eq!(c.as_slice(), &[InputChange::HardwareInputsLost]);
        assert!(s.estop_pressed() && !s.enabling_held());
    }
}
