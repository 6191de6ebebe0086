//! The hardware seen by the control loop: a clock, the arm's joint servos, the wrist
//! force/torque sensor and the bone-motion monitor. Small traits, so that the simulator, in-memory fakes and the serial
//! drivers are interchangeable implementations.
//!
//! Every method is called from the real-time loop: implementations must not allocate, block
//! or panic. Errors are `Copy` and carry no strings.

use core::fmt::{Debug, Display};

use nalgebra::Isometry3;

pub use safety::{DriveState, GatedCommand, Joints, Wrench};

/// Status bits the joint servo controller reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveStatus {
    /// Drive power is on.
    pub powered: bool,
    /// Brakes are engaged.
    pub brakes_engaged: bool,
    /// The servo controller reports a fault of its own (its watchdog, an amplifier fault).
    pub fault: bool,
}

/// The operator's safety inputs as hardware reports them: the emergency-stop circuit and the
/// enabling device, read by the servo controller as digital inputs (docs/serial.md, state
/// status bits 4 and 5). On a backend that has them the loop takes both from here and software
/// may only press the e-stop, never release it or enable motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HardwareInputs {
    /// The e-stop circuit is open: the button is pressed (or a wire is broken).
    pub estop_pressed: bool,
    /// The enabling device is held in its enabling (middle) position.
    pub enabling_held: bool,
}

/// The arm's measured joint state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointFeedback {
    /// Joint positions, rad.
    pub q_rad: Joints,
    /// Joint velocities, rad/s.
    pub qd_rad_s: Joints,
    /// When the state was measured, on the loop's clock, ns.
    pub stamp_ns: u64,
    /// The device's own stamp of the measurement: the servo controller's clock (µs, wrapping)
    /// on the serial link, the servo model's time in the simulator, a counter in the emulated
    /// rig. It changes with every new measurement and repeats when the device repeats a state,
    /// so that the loop counts the measurement's age from the last one that changed (a frozen
    /// state ages even when it keeps arriving).
    pub source_stamp: u64,
    /// Servo controller status.
    pub status: DriveStatus,
}

/// A wrench sample of the wrist force/torque sensor, in the sensor frame (bias already removed
/// when the sensor was tared).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WrenchSample {
    /// Force and torque in the sensor frame.
    pub sensor: Wrench,
    /// When it was measured, on the loop's clock, ns.
    pub stamp_ns: u64,
    /// The sensor's own sample counter (wraps).
    pub seq: u32,
}

/// The loop's time source: the wall clock on hardware, simulated time in the simulator.
pub trait Clock {
    /// Monotonic time, ns since an arbitrary epoch.
    fn now_ns(&self) -> u64;
    /// Returns once `now_ns() >= deadline_ns`. A simulated clock jumps there at once.
    fn wait_until(&mut self, deadline_ns: u64);
}

/// A stable snake-case code for an error, so that the loop can log which error it was
/// without formatting (allocating) its text: the driver's `Display` names the details, the
/// log names the kind (`timeout`, `crc_burst`, `disconnected`, …).
pub trait ErrorCode {
    /// The code.
    fn code(&self) -> &'static str;
}

/// The arm's joint servo controller.
pub trait RobotBackend {
    /// Link or device error. `Copy`, string-free.
    type Error: Copy + Debug + Display + ErrorCode;
    /// The newest measured joint state at `now_ns`. An error means the link is lost (no fresh
    /// state within the backend's own timeout), the frame was bad, or the device faulted.
    fn read(&mut self, now_ns: u64) -> Result<JointFeedback, Self::Error>;
    /// Sends a gated command. Only the safety gate makes these. The backend acts on all of
    /// it: the joint setpoint and feed-forward, the drive state, and the spindle
    /// ([`GatedCommand::spindle_on`]: stop the burr when false).
    fn command(&mut self, now_ns: u64, cmd: GatedCommand) -> Result<(), Self::Error>;
    /// The e-stop and enabling device as the hardware last reported them, on a backend that
    /// reads them (the serial servo link); `None` on one that does not (emulated rigs and the
    /// simulator, where the operator's commands stand in for them).
    fn hardware_inputs(&self) -> Option<HardwareInputs> {
        None
    }
}

/// The wrist force/torque sensor.
pub trait ForceSensor {
    /// Link or device error. `Copy`, string-free.
    type Error: Copy + Debug + Display + ErrorCode;
    /// The newest sample received since the last call, or `None` when none arrived.
    fn read(&mut self, now_ns: u64) -> Result<Option<WrenchSample>, Self::Error>;
    /// Re-zeroes the sensor at the present load (ATI `SB`). Not for the loop: at start-up and
    /// when entering jog, with the tool free.
    fn tare(&mut self) -> Result<(), Self::Error>;
}

/// A sample of the bone-motion monitor: the pose of the reference fixed to one bone (an optical
/// marker array read by a tracker, or a mechanical linkage), in the robot frame. The loop
/// compares it with the sample it held when the bone's registration arrived
/// (docs/bone-motion.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneReferenceSample {
    /// Which bone (0 femur, 1 tibia).
    pub bone: u8,
    /// The reference's pose, robot frame (m).
    pub robot_from_reference: Isometry3<f64>,
    /// When it was received, on the loop's clock, ns.
    pub stamp_ns: u64,
    /// The monitor's own sample counter (wraps).
    pub seq: u32,
}

/// The bone-motion monitor: the bones' references at ≥ 100 Hz.
pub trait BoneMonitor {
    /// Link or device error. `Copy`, string-free.
    type Error: Copy + Debug + Display + ErrorCode;
    /// A monitor watches bone `bone` (0 femur, 1 tibia).
    fn fitted(&self, bone: u8) -> bool;
    /// The next sample received since the last call (oldest first), or `None` when none is
    /// waiting. The loop calls it until `None`, a few times per cycle at most.
    fn read(&mut self, now_ns: u64) -> Result<Option<BoneReferenceSample>, Self::Error>;
}

/// No bone-motion monitor: watches no bone, reads nothing (a rig without one; the gate then
/// checks bone motion only where `safety::BoneMotionLimits::required` says so).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoBoneMonitor;

/// [`NoBoneMonitor`] has no errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoMonitorError {}

impl Display for NoMonitorError {
    fn fmt(&self, _: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {}
    }
}

impl ErrorCode for NoMonitorError {
    fn code(&self) -> &'static str {
        match *self {}
    }
}

impl BoneMonitor for NoBoneMonitor {
    type Error = NoMonitorError;
    fn fitted(&self, _: u8) -> bool {
        false
    }
    fn read(&mut self, _: u64) -> Result<Option<BoneReferenceSample>, NoMonitorError> {
        Ok(None)
    }
}
