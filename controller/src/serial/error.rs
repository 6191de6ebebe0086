//! Errors of the serial links: [`SerialError`] on the real-time path (`Copy`, no strings, a
//! `Display` that says which link failed and why, so the loop's stop reason is readable), and
//! [`OpenError`] for opening and configuring a port at start-up (names the device).

use core::fmt;

use super::monitor_wire::MonitorFault;
use super::servo_wire::FaultCode;

/// Which serial link an error comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// The wrist force/torque sensor (ATI serial F/T controller).
    ForceSensor,
    /// The joint-servo controller.
    Servo,
    /// The bone-motion monitor (a bone-reference tracker or linkage).
    BoneMonitor,
}

impl fmt::Display for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Link::ForceSensor => "F/T sensor link",
            Link::Servo => "servo link",
            Link::BoneMonitor => "bone monitor link",
        })
    }
}

/// What was wrong with a frame or record that was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameFault {
    /// Servo or bone-monitor frame: the CRC did not match.
    Crc,
    /// Servo or bone-monitor frame: sync found but the version, type or length field is
    /// impossible.
    Header,
    /// Servo or bone-monitor frame: CRC good but a field is out of its range (unknown drive
    /// state, bone id, reserved bit, a quaternion not of unit norm).
    Content,
    /// F/T record: non-zero status byte while streaming (a device error or lost alignment).
    Status(u8),
    /// F/T record: a count beyond the sensor's overload range (axis 0–5: Fx Fy Fz Tx Ty Tz).
    Range(u8),
    /// F/T record: a jump from the previous record larger than physics allows (axis 0–5).
    Jump(u8),
}

impl fmt::Display for FrameFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const AXES: [&str; 6] = ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz"];
        let axis = |a: u8| AXES.get(usize::from(a)).copied().unwrap_or("?");
        match *self {
            FrameFault::Crc => f.write_str("CRC mismatch"),
            FrameFault::Header => f.write_str("impossible header"),
            FrameFault::Content => f.write_str("field out of range"),
            FrameFault::Status(s) => write!(f, "status byte {s:#04x}"),
            FrameFault::Range(a) => write!(f, "{} beyond overload range", axis(a)),
            FrameFault::Jump(a) => write!(f, "implausible jump in {}", axis(a)),
        }
    }
}

/// A fault the device itself reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceFault {
    /// The F/T controller's status byte was non-zero on a record known to be aligned (the
    /// first after a restart of the stream): a genuine sensor error (saturation, gauge fault).
    FtStatus(u8),
    /// The servo controller reports a fault (its watchdog included) and has powered off.
    Servo(FaultCode),
    /// The bone-motion monitor reports itself not OK (its status bit 1 cleared).
    BoneMonitor(MonitorFault),
}

impl fmt::Display for DeviceFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceFault::FtStatus(s) => write!(f, "F/T controller status {s:#04x}"),
            DeviceFault::Servo(code) => write!(f, "servo controller: {code}"),
            DeviceFault::BoneMonitor(code) => write!(f, "bone monitor: {code}"),
        }
    }
}

/// A link failure on the real-time path. Any of these means the loop must stop safely; the
/// `Display` text is the stop reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SerialError {
    /// No valid data for longer than the link's timeout (the peer stalled or the line is dead).
    #[error("{link}: no valid data for {silent_ms} ms (limit {limit_ms} ms)")]
    Timeout {
        /// The link.
        link: Link,
        /// How long the link has been silent, ms.
        silent_ms: u32,
        /// The configured limit, ms.
        limit_ms: u32,
    },
    /// Too many corrupted frames in a row: the line is noisy or mis-configured.
    #[error("{link}: {count} corrupted frames in a row (last: {last})")]
    CrcBurst {
        /// The link.
        link: Link,
        /// Corrupted frames since the last good one.
        count: u16,
        /// What was wrong with the last one.
        last: FrameFault,
    },
    /// Too many bad frames or records within the link's window (F/T: stream restarts).
    #[error("{link}: {count} bad frames within {window_ms} ms (last: {last})")]
    BadFrames {
        /// The link.
        link: Link,
        /// Bad frames or restarts counted in the window.
        count: u16,
        /// The window, ms.
        window_ms: u32,
        /// What was wrong with the last one.
        last: FrameFault,
    },
    /// The device reports a fault of its own.
    #[error("{link}: device fault: {fault}")]
    DeviceFault {
        /// The link.
        link: Link,
        /// The fault.
        fault: DeviceFault,
    },
    /// The port hung up or was closed (cable unplugged, USB adapter gone).
    #[error("{link}: disconnected (the port hung up)")]
    Disconnected {
        /// The link.
        link: Link,
    },
    /// The port has not accepted our bytes for several calls in a row.
    #[error("{link}: write stalled, {pending} bytes not accepted for {calls} calls")]
    StalledWrite {
        /// The link.
        link: Link,
        /// Bytes still waiting.
        pending: u16,
        /// Calls in a row that could not send everything.
        calls: u16,
    },
    /// A setpoint value cannot be represented on the wire (non-finite or out of range).
    #[error(
        "{link}: joint {joint} setpoint not representable on the wire (non-finite or out of range)"
    )]
    BadSetpoint {
        /// The link.
        link: Link,
        /// Joint index, 0-based.
        joint: u8,
    },
    /// The device numbers its frames afresh: it restarted (a reboot, a brown-out), and
    /// whatever state it was in for us is gone (a servo comes back with the drives off and
    /// refuses hold and follow until a power-off).
    #[error("{link}: the device restarted (its frame numbers began again)")]
    PeerRestarted {
        /// The link.
        link: Link,
    },
    /// States arrive, but none has acknowledged a newer setpoint for the last `behind` sent:
    /// the device does not apply what it is sent (a restarted servo refuses hold and follow until a power-off;
    /// or nothing we send reaches it).
    #[error(
        "{link}: the last {behind} setpoints were not acknowledged (the device does not apply them)"
    )]
    NotAcknowledged {
        /// The link.
        link: Link,
        /// Setpoints sent since an acknowledgement last moved.
        behind: u16,
    },
    /// Any other operating-system error on the port.
    #[error("{link}: I/O error (errno {errno})")]
    Io {
        /// The link.
        link: Link,
        /// `errno`.
        errno: i32,
    },
}

impl crate::hw::ErrorCode for SerialError {
    fn code(&self) -> &'static str {
        match self {
            SerialError::Timeout { .. } => "timeout",
            SerialError::CrcBurst { .. } => "crc_burst",
            SerialError::BadFrames { .. } => "bad_frames",
            SerialError::DeviceFault { .. } => "device_fault",
            SerialError::Disconnected { .. } => "disconnected",
            SerialError::StalledWrite { .. } => "stalled_write",
            SerialError::BadSetpoint { .. } => "bad_setpoint",
            SerialError::PeerRestarted { .. } => "peer_restarted",
            SerialError::NotAcknowledged { .. } => "not_acknowledged",
            SerialError::Io { .. } => "io",
        }
    }
}

impl SerialError {
    /// The link the error comes from.
    pub fn link(&self) -> Link {
        match *self {
            SerialError::Timeout { link, .. }
            | SerialError::CrcBurst { link, .. }
            | SerialError::BadFrames { link, .. }
            | SerialError::DeviceFault { link, .. }
            | SerialError::Disconnected { link }
            | SerialError::StalledWrite { link, .. }
            | SerialError::BadSetpoint { link, .. }
            | SerialError::PeerRestarted { link }
            | SerialError::NotAcknowledged { link, .. }
            | SerialError::Io { link, .. } => link,
        }
    }
}

/// Opening or configuring a link at start-up failed. Names the device.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OpenError {
    /// `serialport` could not open or configure the device.
    #[error("{link}: cannot open {port}: {source}")]
    Port {
        /// The link.
        link: Link,
        /// The device path.
        port: String,
        /// Why.
        source: serialport::Error,
    },
    /// The device did not answer as the protocol says within the start-up timeout.
    #[error("{link}: no answer from {port} to {what} within {timeout_ms} ms")]
    NoAnswer {
        /// The link.
        link: Link,
        /// The device path.
        port: String,
        /// What was asked.
        what: &'static str,
        /// The timeout, ms.
        timeout_ms: u32,
    },
    /// A configuration value is unusable.
    #[error("{link}: configuration field `{field}`: {why}")]
    Config {
        /// The link.
        link: Link,
        /// The field name, as in the configuration struct.
        field: &'static str,
        /// What is wrong with it.
        why: &'static str,
    },
    /// The link failed while starting up.
    #[error("{port}: {source}")]
    Link {
        /// The device path.
        port: String,
        /// The failure.
        source: SerialError,
    },
}
