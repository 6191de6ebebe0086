//! The serial hardware links: the wrist force/torque sensor (ATI serial F/T controller), the
//! joint-servo link of the retrofitted Puma controller and the bone-motion monitor (our binary
//! protocols). All are specified in `docs/serial.md`.
//!
//! The split follows the real-time rules: ports are opened and configured with `serialport`
//! in the constructors (which may allocate, block and return [`OpenError`]); every call the
//! 1 kHz loop makes ([`AtiSensor::read`](crate::hw::ForceSensor::read),
//! [`ServoLink::read`](crate::hw::RobotBackend::read) and `command`) works on the raw,
//! non-blocking file descriptor with fixed buffers, never allocates, never blocks, and fails
//! with the `Copy`, string-free [`SerialError`].
//!
//! - [`port`]: the non-blocking raw-fd port and its bounded transmit queue.
//! - `config`: [`AtiConfig`], [`Calibration`], [`ServoConfig`].
//! - [`frame`]: the frame layout both binary protocols share (sync, version, type, length,
//!   sequence, payload, CRC-32C): sealing and the decoder that finds frames in a byte stream.
//! - [`servo_wire`]: frames, CRC and messages of the joint-servo protocol (shared with the
//!   simulated servo controller in `sim::peers`).
//! - [`servo`]: [`ServoLink`], the [`RobotBackend`](crate::hw::RobotBackend) over that protocol.
//! - [`ati`]: the ATI command set and binary record format.
//! - [`ft`]: [`AtiSensor`], the [`ForceSensor`](crate::hw::ForceSensor) over it.
//! - [`monitor_wire`]: frames and messages of the bone-monitor protocol; [`monitor`]:
//!   [`SerialBoneMonitor`], the [`BoneMonitor`](crate::hw::BoneMonitor) over it;
//!   [`monitor_peer`]: an emulated tracker on a pseudo-terminal, for tests and the simulator.

pub mod ati;
mod config;
mod error;
pub mod frame;
pub mod ft;
pub mod monitor;
pub mod monitor_peer;
pub mod monitor_wire;
pub mod port;
pub mod servo;
pub mod servo_wire;

pub use config::{AtiConfig, Calibration, MAX_STATE_TIMEOUT_MS, ServoConfig};
pub use error::{DeviceFault, FrameFault, Link, OpenError, SerialError};
pub use ft::{AtiSensor, FtState, FtStats};
pub use monitor::{MonitorConfig, MonitorStats, SerialBoneMonitor};
pub use port::RawPort;
pub use servo::{ServoLink, ServoStats};

/// The `serialport` crate the constructors take ports from (`TTYPort`, `TTYPort::pair()` for a
/// pseudo-terminal pair), re-exported so that users need not depend on it themselves.
pub use serialport;

/// Milliseconds to nanoseconds, for the `*_ms` fields of the configurations.
pub(crate) const fn ms_to_ns(ms: u32) -> u64 {
    ms as u64 * 1_000_000
}

/// Nanoseconds to whole milliseconds, saturating, for error reports.
pub(crate) fn ns_to_ms(ns: u64) -> u32 {
    u32::try_from(ns / 1_000_000).unwrap_or(u32::MAX)
}
