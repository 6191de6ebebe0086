//! Step 1 of the cycle: the sensors' data and how fresh it is, and the health of the links.
//!
//! - [`Sensors`] keeps the newest joint state and wrench and their ages in cycles: a joint state
//!   repeated with the same source stamp (a frozen servo controller) ages like a missing one, so
//!   the gate sees it go stale;
//! - [`LinkHealth`] counts the links' errors, logs a run of the same error once, and says when
//!   the links have been clean long enough for a fault to count as cleared.
//!
//! `Controller::read_sensors` reads the backends through them, in the order the log shows:
//! the bone monitor, the robot, the force sensor, the safety inputs, the fault's clearing.

use super::Controller;
use super::cycle::Io;
use crate::hw::{BoneMonitor, ErrorCode, ForceSensor, JointFeedback, RobotBackend, WrenchSample};
use crate::modes::{Event, HardwareFault};
use crate::telemetry::Note;

/// Error-free cycles after which a hardware fault counts as cleared.
pub(super) const FAULT_CLEAR_CYCLES: u32 = 100;

/// The newest measurements and their ages, in cycles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Sensors {
    /// The newest joint state.
    pub fb: JointFeedback,
    /// Cycles since the joint state last changed its source stamp (`u32::MAX`: never read).
    pub fb_age: u32,
    /// A joint state was ever read.
    pub have_fb: bool,
    /// The newest wrench sample.
    pub wrench: WrenchSample,
    /// Cycles since the last wrench sample (`u32::MAX`: never read).
    pub wrench_age: u32,
    /// A wrench was ever read.
    pub have_wrench: bool,
}

impl Sensors {
    pub fn new() -> Self {
        Sensors {
            fb: JointFeedback::default(),
            fb_age: u32::MAX,
            have_fb: false,
            wrench: WrenchSample::default(),
            wrench_age: u32::MAX,
            have_wrench: false,
        }
    }

    /// A joint state was read: its age restarts only when its source stamp changed.
    pub fn joint_state(&mut self, fb: JointFeedback) {
        let new = !self.have_fb || fb.source_stamp != self.fb.source_stamp;
        self.fb_age = if new {
            0
        } else {
            self.fb_age.saturating_add(1)
        };
        self.fb = fb;
        self.have_fb = true;
    }

    /// No joint state this cycle (a link error).
    pub fn joint_state_missed(&mut self) {
        self.fb_age = self.fb_age.saturating_add(1);
    }

    /// The force sensor's read: a sample, or none this cycle.
    pub fn wrench_read(&mut self, sample: Option<WrenchSample>) {
        match sample {
            Some(s) => {
                self.wrench = s;
                self.wrench_age = 0;
                self.have_wrench = true;
            }
            None => self.wrench_age = self.wrench_age.saturating_add(1),
        }
    }

    /// The joint state is at most `max_age_cycles` old.
    pub fn joints_fresh(&self, max_age_cycles: u32) -> bool {
        self.have_fb && self.fb_age <= max_age_cycles
    }

    /// This cycle's joint state is new and says the drives are off.
    pub fn drives_report_off(&self) -> bool {
        self.have_fb && self.fb_age == 0 && !self.fb.status.powered
    }

    /// Both the servo and the sensor have answered at least once.
    pub fn both_answered(&self) -> bool {
        self.have_fb && self.have_wrench
    }
}

/// A log line about a link: `what`, the error's code, the link's error count.
pub(super) type LinkNote = (Note, &'static str, f64);

/// Error counts of the robot and force-sensor links, what of them was last logged, and the
/// streak of clean cycles that clears a fault.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct LinkHealth {
    errors: [u64; 2],
    /// The last link error logged per link, until the links are clean.
    logged: [Option<&'static str>; 2],
    clean_cycles: u32,
    /// The last bone-monitor error logged, until the monitor reads cleanly.
    monitor_logged: Option<&'static str>,
}

fn link(f: HardwareFault) -> (usize, Note) {
    match f {
        HardwareFault::Robot => (0, Note::RobotLinkError),
        HardwareFault::ForceSensor => (1, Note::ForceSensorError),
    }
}

impl LinkHealth {
    /// Errors so far (robot, force sensor).
    pub fn errors(&self) -> (u64, u64) {
        (self.errors[0], self.errors[1])
    }

    /// The device reported a fault of its own (counted, not logged: the transition says it).
    pub fn device_fault(&mut self, f: HardwareFault) {
        self.errors[link(f).0] += 1;
    }

    /// A link error with its code: counted, and the note to log when the code differs from the
    /// last one logged for that link (a run of the same error is one line).
    pub fn error(&mut self, f: HardwareFault, code: &'static str) -> Option<LinkNote> {
        let (i, what) = link(f);
        self.errors[i] += 1;
        if self.logged[i] == Some(code) {
            return None;
        }
        self.logged[i] = Some(code);
        Some((what, code, self.errors[i] as f64))
    }

    /// A command the backend refused: an error, and the clean streak starts again.
    pub fn command_error(&mut self, f: HardwareFault, code: &'static str) -> Option<LinkNote> {
        let note = self.error(f, code);
        self.clean_cycles = 0;
        note
    }

    /// The end of a cycle's reads; true on the cycle the links have been clean for
    /// [`FAULT_CLEAR_CYCLES`] (the fault clears, and the memory of logged errors with it).
    pub fn reads_done(&mut self, clean: bool) -> bool {
        if !clean {
            self.clean_cycles = 0;
            return false;
        }
        self.clean_cycles = self.clean_cycles.saturating_add(1);
        if self.clean_cycles == FAULT_CLEAR_CYCLES {
            self.logged = [None; 2];
            return true;
        }
        false
    }

    /// The bone monitor's error of this cycle (`None`: it read cleanly); the code to log when
    /// it differs from the last one logged.
    pub fn monitor(&mut self, error: Option<&'static str>) -> Option<&'static str> {
        if error == self.monitor_logged {
            return None;
        }
        self.monitor_logged = error;
        error
    }
}

impl Controller {
    /// Step 1: the bone monitor, the joint state, the wrench, then the e-stop and the enabling
    /// device; an error becomes a `Fault` and the data's age grows (the gate stops on stale
    /// data).
    pub(super) fn read_sensors<R: RobotBackend, F: ForceSensor, S, M: BoneMonitor>(
        &mut self,
        now_ns: u64,
        io: &mut Io<'_, R, F, S, M>,
    ) {
        let read = self.bone_motion.read(now_ns, io.bone_monitor);
        if let Some(code) = self.links.monitor(read.error) {
            let n = self.bone_motion.errors() as f64;
            self.log.note(now_ns, Note::BoneMonitorError, code, n);
        }
        let mut clean = true;
        match io.robot.read(now_ns) {
            Ok(fb) => {
                self.sensors.joint_state(fb);
                if fb.status.fault {
                    clean = false;
                    self.links.device_fault(HardwareFault::Robot);
                    self.feed(now_ns, Event::Fault(HardwareFault::Robot));
                }
            }
            Err(e) => {
                clean = false;
                self.sensors.joint_state_missed();
                self.link_error(now_ns, HardwareFault::Robot, e.code());
            }
        }
        match io.ft.read(now_ns) {
            Ok(s) => self.sensors.wrench_read(s),
            Err(e) => {
                clean = false;
                self.sensors.wrench_read(None);
                self.link_error(now_ns, HardwareFault::ForceSensor, e.code());
            }
        }
        // The e-stop and the enabling device, from a report as fresh as the joint state the
        // gate accepts (a stale one counts as the e-stop pressed).
        let max_age = self.cfg.gate.freshness.measurement_max_age_cycles;
        let report = if self.sensors.joints_fresh(max_age) {
            io.robot.hardware_inputs()
        } else {
            None
        };
        for change in self.inputs.update(report) {
            let (what, detail) = change.note();
            self.log.note(now_ns, what, detail, 0.0);
        }
        if self.links.reads_done(clean) {
            self.feed(now_ns, Event::FaultCleared);
        }
    }

    /// A link's read failed: counted, logged when it is another error than the last, a fault.
    fn link_error(&mut self, now_ns: u64, f: HardwareFault, code: &'static str) {
        if let Some((what, code, n)) = self.links.error(f, code) {
            self.log.note(now_ns, what, code, n);
        }
        self.feed(now_ns, Event::Fault(f));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(stamp: u64) -> JointFeedback {
        JointFeedback {
            source_stamp: stamp,
            ..JointFeedback::default()
        }
    }

    #[test]
    fn a_joint_state_repeated_unchanged_ages_like_a_missing_one() {
        let mut s = Sensors::new();
        assert!(!s.joints_fresh(u32::MAX - 1), "never read is never fresh");
        s.joint_state(state(1));
        assert_eq!(s.fb_age, 0);
        s.joint_state(state(1));
        s.joint_state(state(1));
        assert_eq!(s.fb_age, 2, "a frozen servo controller's state goes stale");
        assert!(s.joints_fresh(2) && !s.joints_fresh(1));
        s.joint_state_missed();
        assert_eq!(s.fb_age, 3);
        s.joint_state(state(2));
        assert_eq!(s.fb_age, 0);
    }

    #[test]
    fn the_wrench_ages_until_a_sample_comes_and_never_wraps() {
        let mut s = Sensors::new();
        s.wrench_read(None);
        assert_eq!(s.wrench_age, u32::MAX, "saturates");
        assert!(!s.both_answered());
        s.wrench_read(Some(WrenchSample::default()));
        s.wrench_read(None);
        assert_eq!((s.wrench_age, s.have_wrench), (1, true));
    }

    #[test]
    fn only_a_new_state_can_say_the_drives_are_off() {
        let mut s = Sensors::new();
        let mut off = state(1);
        off.status.powered = false;
        s.joint_state(off);
        assert!(s.drives_report_off());
        s.joint_state(off);
        assert!(!s.drives_report_off(), "a repeated state is no news");
        let mut on = state(2);
        on.status.powered = true;
        s.joint_state(on);
        assert!(!s.drives_report_off());
    }

    #[test]
    fn a_run_of_the_same_link_error_is_logged_once_and_counted_every_time() {
        let mut h = LinkHealth::default();
        let r = HardwareFault::Robot;
        assert_eq!(
            h.error(r, "timeout"),
            Some((Note::RobotLinkError, "timeout", 1.0))
        );
        assert_eq!(h.error(r, "timeout"), None);
        assert_eq!(
            h.error(HardwareFault::ForceSensor, "timeout"),
            Some((Note::ForceSensorError, "timeout", 1.0)),
            "the links are logged apart"
        );
        assert_eq!(h.error(r, "crc"), Some((Note::RobotLinkError, "crc", 3.0)));
        h.device_fault(r);
        assert_eq!(h.errors(), (4, 1));
    }

    #[test]
    fn a_fault_clears_after_enough_clean_cycles_and_the_log_memory_with_it() {
        let mut h = LinkHealth::default();
        h.error(HardwareFault::Robot, "timeout");
        for _ in 1..FAULT_CLEAR_CYCLES {
            assert!(!h.reads_done(true));
        }
        assert!(!h.reads_done(false), "an error restarts the streak");
        for _ in 1..FAULT_CLEAR_CYCLES {
            assert!(!h.reads_done(true));
        }
        assert!(h.reads_done(true));
        assert!(!h.reads_done(true), "cleared once");
        assert!(h.error(HardwareFault::Robot, "timeout").is_some());
        for _ in 1..FAULT_CLEAR_CYCLES {
            h.reads_done(true);
        }
        h.command_error(HardwareFault::Robot, "refused");
        assert!(!h.reads_done(true), "a refused command restarts the streak");
    }

    #[test]
    fn a_bone_monitor_error_is_logged_when_it_changes() {
        let mut h = LinkHealth::default();
        assert_eq!(h.monitor(None), None);
        assert_eq!(h.monitor(Some("stale")), Some("stale"));
        assert_eq!(h.monitor(Some("stale")), None);
        assert_eq!(h.monitor(None), None);
        assert_eq!(
            h.monitor(Some("stale")),
            Some("stale"),
            "again after a clean read"
        );
    }
}
