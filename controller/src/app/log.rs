//! The cycle's telemetry edge: where the loop's enums become the records and codes of the log
//! (`Telemetry`, serialised by the logger thread), and the counts the run's report shows.
//!
//! - [`EventLog`] stamps every record with the loop time since the first cycle and hands it to
//!   the bounded channel (`try_send`, never waits);
//! - [`notable`] decides which cycles get a record; [`cycle_record`] builds it;
//! - [`PauseCounts`] counts the job's pauses by [`PauseCause`] (STATS.json `pauses`).
//!
//! Allocation-free: records are `Copy`, the counts are a fixed-capacity vector.

use safety::{Decision, Outcome, Reason};

use super::Controller;
use super::exec::Position;
use super::sensors::Sensors;
use crate::modes::{Mode, PauseCause, Refusal, Transition};
use crate::telemetry::{CycleRecord, Dropped, Note, Telemetry, TelemetryTx};

/// Distinct pause causes counted (more are not counted).
const PAUSE_CAUSES: usize = 8;

/// The loop's telemetry sender, with the loop time the records count from and the previous
/// cycle's timing.
#[derive(Debug)]
pub(super) struct EventLog {
    telemetry: TelemetryTx,
    /// Loop time of the first cycle, ns.
    t0_ns: u64,
    last_lateness_ns: u64,
    last_compute_ns: u64,
}

impl EventLog {
    pub fn new(telemetry: TelemetryTx) -> Self {
        EventLog {
            telemetry,
            t0_ns: 0,
            last_lateness_ns: 0,
            last_compute_ns: 0,
        }
    }

    /// The first cycle runs at `now_ns`: telemetry times count from it.
    pub fn start(&mut self, now_ns: u64) {
        self.t0_ns = now_ns;
    }

    /// Loop time since the first cycle, s.
    pub fn t_s(&self, now_ns: u64) -> f64 {
        now_ns.saturating_sub(self.t0_ns) as f64 * 1e-9
    }

    /// The previous cycle's wake-up lateness and compute time, for the next cycle record.
    pub fn note_timing(&mut self, lateness_ns: u64, compute_ns: u64) {
        self.last_lateness_ns = lateness_ns;
        self.last_compute_ns = compute_ns;
    }

    /// A `note` record: `what` happened, with a `detail` code and a number.
    pub fn note(&mut self, now_ns: u64, what: Note, detail: &'static str, value: f64) {
        self.telemetry.send(Telemetry::Note {
            t_s: self.t_s(now_ns),
            what,
            detail,
            value,
        });
    }

    /// A mode change.
    pub fn transition(&mut self, now_ns: u64, transition: Transition) {
        self.telemetry.send(Telemetry::Transition {
            t_s: self.t_s(now_ns),
            transition,
        });
    }

    /// A refused operator command.
    pub fn refused(&mut self, now_ns: u64, refusal: Refusal) {
        self.telemetry.send(Telemetry::Refused {
            t_s: self.t_s(now_ns),
            refusal,
        });
    }

    /// A cycle record.
    pub fn cycle(&mut self, record: CycleRecord) {
        self.telemetry.send(Telemetry::Cycle(record));
    }

    /// Records dropped so far, per class.
    pub fn dropped(&self) -> Dropped {
        self.telemetry.dropped_by_class()
    }
}

/// Whether cycle `cycle` gets a record: every `every`th, and every cycle of a stop or a
/// scaled step — but not the drives-off wait for the power-on, which is a stop too.
pub(super) fn notable(d: &Decision, cycle: u64, every: u32) -> bool {
    let unusual =
        !matches!(d.outcome, Outcome::Pass | Outcome::Hold) && d.first != Some(Reason::StartUp);
    unusual || cycle.is_multiple_of(u64::from(every.max(1)))
}

/// The record of one cycle: the gate's decision and the measurements it was made on, where
/// the job is, and the previous cycle's timing. Enums become their codes here.
pub(super) fn cycle_record(
    cycle: u64,
    t_s: f64,
    mode: Mode,
    d: &Decision,
    sensors: &Sensors,
    position: Option<Position>,
    (lateness_ns, compute_ns): (u64, u64),
) -> CycleRecord {
    let (bone, plane, layer, pass, segment) = match position {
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
    let (fb, w) = (&sensors.fb, sensors.wrench.sensor);
    CycleRecord {
        cycle,
        t_s,
        mode,
        q_cmd_rad: d.q_rad,
        q_meas_rad: fb.q_rad,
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
        lateness_us: lateness_ns as f64 * 1e-3,
        compute_us: compute_ns as f64 * 1e-3,
    }
}

impl Controller {
    /// Step 7: this cycle's record, when it is [`notable`].
    pub(super) fn push_telemetry(&mut self, now_ns: u64, d: &Decision) {
        if !notable(d, self.cycle, self.cfg.telemetry_every) {
            return;
        }
        let record = cycle_record(
            self.cycle,
            self.log.t_s(now_ns),
            self.modes.mode(),
            d,
            &self.sensors,
            self.exec.position(),
            (self.log.last_lateness_ns, self.log.last_compute_ns),
        );
        self.log.cycle(record);
    }
}

/// How often the job paused, by cause, in the order the causes first appeared.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(super) struct PauseCounts {
    counts: heapless::Vec<(PauseCause, u32), PAUSE_CAUSES>,
}

impl PauseCounts {
    /// Counts one pause of `cause` (a cause beyond the first [`PAUSE_CAUSES`] is not counted).
    pub fn count(&mut self, cause: PauseCause) {
        match self.counts.iter_mut().find(|(c, _)| *c == cause) {
            Some(e) => e.1 += 1,
            None => {
                let _ = self.counts.push((cause, 1));
            }
        }
    }

    /// `(cause, count)` pairs.
    pub fn as_slice(&self) -> &[(PauseCause, u32)] {
        &self.counts
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::modes::{LoopPause, RegistrationHazard};
    use safety::StopCategory;
    use wire::Bone;

    /// A decision with this outcome and first reason, nothing else set (for unit tests).
    pub(in crate::app) fn decision(outcome: Outcome, first: Option<Reason>) -> Decision {
        Decision {
            cycle: 0,
            outcome,
            scale: 1.0,
            first,
            active: safety::ReasonSet::EMPTY,
            latched: safety::ReasonSet::EMPTY,
            stop_phase: None,
            stop_elapsed_s: 0.0,
            q_rad: [0.0; 6],
            qd_rad_s: [0.0; 6],
            drive: safety::DriveState::Follow,
            spindle_on: false,
            robot_from_tool: nalgebra::Isometry3::identity(),
            tcp_speed_m_s: 0.0,
            contact_force_n: 0.0,
            contact_torque_nm: 0.0,
            clearance_m: None,
            tracking_error_m: None,
            measured_clearance_m: None,
        }
    }

    #[test]
    fn stops_and_scaled_steps_are_logged_every_cycle_but_the_drives_off_wait_is_not() {
        let pass = decision(Outcome::Pass, None);
        assert!(!notable(&pass, 7, 10));
        assert!(notable(&pass, 20, 10));
        assert!(notable(&pass, 7, 0), "every 0 means every cycle");
        assert!(!notable(&decision(Outcome::Hold, None), 7, 10));
        assert!(notable(&decision(Outcome::Scale, None), 7, 10));
        let stop = Outcome::Stop(StopCategory::Cat1);
        assert!(notable(&decision(stop, Some(Reason::OverrunStreak)), 7, 10));
        assert!(!notable(&decision(stop, Some(Reason::StartUp)), 7, 10));
    }

    #[test]
    fn a_cycle_record_writes_codes_and_the_path_position() {
        let mut d = decision(Outcome::Stop(StopCategory::Cat2), Some(Reason::WrenchStale));
        d.robot_from_tool = nalgebra::Isometry3::translation(0.1, 0.2, 0.3);
        let s = Sensors::new();
        let r = cycle_record(5, 0.5, Mode::Paused, &d, &s, None, (2_000, 3_000));
        assert_eq!((r.gate, r.reason), ("stop_cat2", "wrench_stale"));
        assert_eq!((r.bone, r.segment, r.plane, r.pass), ("", "", 0, 0));
        assert_eq!(r.tcp_robot_m, [0.1, 0.2, 0.3]);
        assert_eq!((r.lateness_us, r.compute_us), (2.0, 3.0));
        let at = Position {
            bone: Bone::Tibia,
            plane: 1,
            layer: 2,
            pass: 3,
            segment: "cut",
        };
        let r = cycle_record(5, 0.5, Mode::Executing, &d, &s, Some(at), (0, 0));
        assert_eq!(
            (r.bone, r.plane, r.layer, r.pass, r.segment),
            ("tibia", 1, 2, 3, "cut")
        );
    }

    #[test]
    fn pauses_count_by_cause_in_order_of_first_appearance() {
        let mut p = PauseCounts::default();
        let lost = PauseCause::Registration(RegistrationHazard::PublisherLost);
        p.count(PauseCause::Operator);
        p.count(lost);
        p.count(PauseCause::Operator);
        p.count(PauseCause::Loop(LoopPause::IkNoSolution));
        assert_eq!(
            p.as_slice(),
            &[
                (PauseCause::Operator, 2),
                (lost, 1),
                (PauseCause::Loop(LoopPause::IkNoSolution), 1)
            ]
        );
        let codes: Vec<&str> = p.as_slice().iter().map(|(c, _)| c.code()).collect();
        assert_eq!(
            codes,
            ["operator", "registration_publisher_lost", "ik_no_solution"]
        );
    }

    #[test]
    fn loop_time_counts_from_the_first_cycle() {
        let mut log = EventLog::new(TelemetryTx::discard());
        log.start(2_000_000_000);
        assert_eq!(log.t_s(2_500_000_000), 0.5);
        assert_eq!(log.t_s(1_000_000_000), 0.0, "never negative");
    }
}
