//! The records the loop sends: a sampled cycle ([`CycleRecord`]), a mode change, a refused
//! command, a [`Note`] — one [`Telemetry`] enum, `Copy` and string-free (its texts are
//! `'static`), so sending one never allocates — and the [`RunSummary`] the logger writes last.

use serde::Serialize;

use crate::modes::{Mode, Refusal, Transition};
use crate::rt::Percentiles;

/// One cycle's state, sampled (every cycle the gate did not simply pass, and every Nth).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CycleRecord {
    /// Cycle index.
    pub cycle: u64,
    /// Loop time, s.
    pub t_s: f64,
    /// Mode.
    pub mode: Mode,
    /// Joint setpoint released by the gate, rad.
    pub q_cmd_rad: [f64; 6],
    /// Measured joints, rad.
    pub q_meas_rad: [f64; 6],
    /// Tool-centre point of the released setpoint in the robot frame, m.
    pub tcp_robot_m: [f64; 3],
    /// Measured force in the sensor frame, N.
    pub force_n: [f64; 3],
    /// Measured torque in the sensor frame, N·m.
    pub torque_nm: [f64; 3],
    /// Gate outcome code (`pass`, `scale`, `stop_cat2`, …).
    pub gate: &'static str,
    /// First reason of a non-pass outcome (`""` on pass).
    pub reason: &'static str,
    /// Trajectory time scale applied this cycle (1 = planned speed).
    pub scale: f64,
    /// Bone being cut (`""` when none).
    pub bone: &'static str,
    /// Plane index in the bone's plan.
    pub plane: u16,
    /// Layer index within the plane.
    pub layer: u16,
    /// Pass index within the layer.
    pub pass: u32,
    /// Path segment kind (`cut`, `rapid`, …, `""` when none).
    pub segment: &'static str,
    /// Wake-up lateness, µs.
    pub lateness_us: f64,
    /// Compute time of the previous cycle, µs.
    pub compute_us: f64,
}

macro_rules! notes {
    ($( $(#[$doc:meta])* $name:ident = $code:literal, )*) => {
        /// What a `note` record says happened: one variant per line kind of the log, its
        /// [`code`](Note::code) the `what` field every log, JSON and report writes.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Note {
            $( $(#[$doc])* $name, )*
        }

        impl Note {
            /// Every note kind.
            pub const ALL: &'static [Note] = &[ $( Note::$name, )* ];

            /// Stable snake-case code (the log's `what`).
            pub fn code(self) -> &'static str {
                match self { $( Note::$name => $code, )* }
            }
        }
    };
}

notes! {
    /// A registration message was taken (detail: the bone; value: its identity).
    RegistrationReceived = "registration_received",
    /// Another publisher process sends a bone's registrations (value: its pid).
    RegistrationPublisherChanged = "registration_publisher_changed",
    /// A registration message was refused (detail: why; value: the bone's index).
    RegistrationRejected = "registration_rejected",
    /// The supervisor's verdict on the publisher is stale.
    RegistrationSupervisorStale = "registration_supervisor_stale",
    /// The registration publisher is gone or silent.
    RegistrationPublisherLost = "registration_publisher_lost",
    /// The registration publisher is alive again.
    RegistrationPublisherBack = "registration_publisher_back",
    /// The operator accepted a new registration (value: its identity).
    RegistrationAccepted = "registration_accepted",
    /// A trajectory was planned for a registration (value: its identity).
    TrajectoryPlanned = "trajectory_planned",
    /// A registration took the bone monitor's reading as its reference.
    BoneMonitorReference = "bone_monitor_reference",
    /// The bone monitor's link reported an error (detail: its code; value: errors so far).
    BoneMonitorError = "bone_monitor_error",
    /// The robot link reported an error (detail: its code; value: errors so far).
    RobotLinkError = "robot_link_error",
    /// The force sensor link reported an error (detail: its code; value: errors so far).
    ForceSensorError = "force_sensor_error",
    /// Start-up done, the drives stay off until the operator powers them.
    DrivesOff = "drives_off",
    /// The operator powered the drives (detail: the command).
    DrivesPowered = "drives_powered",
    /// The unattended operator gave a command (detail: the command).
    UnattendedOperator = "unattended_operator",
    /// The jog slowed itself before a wall (detail: the wall; value: clearance, mm).
    JogWallLimited = "jog_wall_limited",
    /// A jog started with the tool loaded kept the force bias it had (value: the contact
    /// force, N): a bias taken under load would read the load's release as a pull.
    JogBiasKept = "jog_bias_kept",
    /// The hardware e-stop was pressed or released.
    HardwareEstop = "hardware_estop",
    /// The hardware enabling device was held or released.
    EnablingDevice = "enabling_device",
    /// The software e-stop latch was released by cycling the hardware button.
    SoftwareEstopCleared = "software_estop_cleared",
    /// The backend stopped reporting its safety inputs (counted as the e-stop pressed).
    HardwareInputsLost = "hardware_inputs_lost",
    /// A shutdown was requested (detail: its cause; value: the fastest joint speed, rad/s).
    ShutdownRequested = "shutdown_requested",
    /// The shutdown ended with the drives reporting themselves off (value: ms to power-off).
    ShutdownComplete = "shutdown_complete",
    /// The shutdown ended without the drives' word (the confirmation timed out).
    ShutdownUnconfirmed = "shutdown_unconfirmed",
}

impl Serialize for Note {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.code())
    }
}

/// Everything the loop reports.
// Boxing the large variant would allocate on the real-time path; the channel holds fixed slots.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Telemetry {
    /// A sampled cycle.
    Cycle(CycleRecord),
    /// A mode change.
    Transition {
        /// Loop time, s.
        t_s: f64,
        /// The change.
        #[serde(flatten)]
        transition: Transition,
    },
    /// A refused operator command.
    Refused {
        /// Loop time, s.
        t_s: f64,
        /// The refusal.
        #[serde(flatten)]
        refusal: Refusal,
    },
    /// Something worth a line: a registration accepted or rejected, a stop's end, …
    Note {
        /// Loop time, s.
        t_s: f64,
        /// What happened (serialised as its code).
        what: Note,
        /// Context: the bone, the reason code, …
        detail: &'static str,
        /// A number that goes with it (sequence, cycles, …).
        value: f64,
    },
}

/// The end-of-run summary the logger writes last.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Always `"summary"`.
    pub kind: &'static str,
    /// Cycles run.
    pub cycles: u64,
    /// Deadlines missed.
    pub overruns: u64,
    /// Wake-up lateness percentiles, µs.
    pub lateness_us: Percentiles,
    /// Compute time percentiles, µs.
    pub compute_us: Percentiles,
    /// Telemetry records dropped (both classes).
    pub telemetry_dropped: u64,
    /// Cycle records dropped.
    pub telemetry_dropped_cycles: u64,
    /// Events (transitions, refusals, notes) dropped.
    pub telemetry_dropped_events: u64,
    /// Mode at the end.
    pub final_mode: Mode,
    /// Why the loop stopped moving, if it did.
    pub stop_reason: Option<&'static str>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn note_codes_are_distinct_snake_case_and_are_what_the_log_writes() {
        let mut seen = std::collections::HashSet::new();
        for n in Note::ALL {
            let c = n.code();
            assert!(seen.insert(c), "{c} twice");
            assert!(
                c.bytes().all(|b| b.is_ascii_lowercase() || b == b'_'),
                "{c}"
            );
            let record = Telemetry::Note {
                t_s: 0.0,
                what: *n,
                detail: "d",
                value: 1.0,
            };
            let v = serde_json::to_value(record).unwrap();
            assert_eq!(v["what"], c);
            assert_eq!(v["kind"], "note");
        }
    }
}
