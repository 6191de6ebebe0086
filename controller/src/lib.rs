//! The controller: Puma 560 kinematics, resection plans and milling passes, the fixed-rate
//! real-time loop and its modes, the registration subscriber and the serial hardware links.
//!
//! Hardware sits behind the small traits of [`hw`]; the simulator (`sim`) and the serial
//! drivers implement the same traits. Every command reaches a backend through the safety gate
//! (`safety::GatedCommand` is the only command type a backend accepts).

pub mod hw;

// The arm model and the offline planning are their own crates; re-exported under the names the
// loop's users know (`controller::kinematics::Puma560`, `controller::plan::Plan`).
pub use kinematics;
pub use planning::{path, plan};

// Issue 7: the real-time loop, its modes and interfaces.
pub mod app;
pub mod emulated;
pub mod modes;
pub mod operator;
pub mod registration_intake;
pub mod rt;
pub mod serial;
pub mod telemetry;
