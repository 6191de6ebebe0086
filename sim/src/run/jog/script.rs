//! The loop hooks that play one jog scenario — the surgeon's commands, the hand's wrench, the
//! provoked event — and measure it every cycle on the simulated arm's true joints and the
//! gate's decision.

use controller::app::{Controller, LoopHooks, StepReport};
use controller::kinematics::Puma560;
use controller::modes::{JogMode, Mode, OperatorCommand};
use controller::registration_intake::FixedRegistrations;
use nalgebra::{Isometry3, Vector3};
use safety::{CutConstraint, Outcome, StopPhase, Wrench};

use super::{JogEvent, JogLimits, Push, Scenario, ScenarioReport, StopRecord, TraceRow};
use crate::arm::SimArm;
use crate::ft::{FtFault, SimForceSensor};
use crate::run::SimIo;

/// A burr speed below this counts as at rest, m/s.
const REST_SPEED_M_S: f64 = 1e-3;
/// Time the controller is left Ready before jog is switched on, s.
const SETTLE_S: f64 = 0.05;
/// Travel after a recovery that shows the jog moves again, m.
const RECOVERED_TRAVEL_M: f64 = 5e-3;

/// The stop being followed.
#[derive(Debug)]
struct OpenStop {
    rec: StopRecord,
    cause_ns: u64,
    odometer_at_cause_m: f64,
}

/// Where the scripted surgeon is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Recovery {
    /// Not yet (or not in this scenario).
    Waiting,
    /// Enabling device held again; reset next.
    Enabled,
    /// Reset taken; jog on next.
    Reset,
    /// Jogging again.
    Done,
}

/// The hooks that play a scenario and measure it.
pub(super) struct Script<'a> {
    sc: &'a Scenario,
    plane: &'a CutConstraint,
    limits: JogLimits,
    /// A command the scenario needs was refused before jog started.
    pub(super) setup_error: Option<String>,
    ready_since_ns: Option<u64>,
    /// Loop time jog was switched on, ns.
    pub(super) t0_ns: Option<u64>,
    event: Option<(u64, f64, f64)>,
    recovery: Recovery,
    recover_from_m: Option<f64>,
    prev: Option<(u64, Isometry3<f64>, Isometry3<f64>)>,
    r0: Option<Isometry3<f64>>,
    odometer_m: f64,
    speed_m_s: f64,
    stop: Option<OpenStop>,
    /// Keep a row per cycle.
    pub(super) trace: Option<Vec<TraceRow>>,
    /// The report so far.
    pub(super) r: ScenarioReport,
}

impl<'a> Script<'a> {
    pub(super) fn new(sc: &'a Scenario, plane: &'a CutConstraint, limits: JogLimits) -> Self {
        let peak = sc
            .pushes
            .iter()
            .map(Push::force_magnitude_n)
            .fold(0.0, f64::max);
        let in_plane = sc.mode == JogMode::InPlane;
        Script {
            sc,
            plane,
            limits,
            setup_error: None,
            ready_since_ns: None,
            t0_ns: None,
            event: None,
            recovery: Recovery::Waiting,
            recover_from_m: None,
            prev: None,
            r0: None,
            odometer_m: 0.0,
            speed_m_s: 0.0,
            stop: None,
            trace: None,
            r: ScenarioReport {
                name: sc.name,
                description: sc.description,
                mode: sc.mode,
                spindle: sc.spindle,
                spindle_mismatch_cycles: 0,
                max_tracking_error_mm: 0.0,
                min_measured_clearance_mm: None,
                pushes: sc.pushes.clone(),
                event: sc.event,
                peak_push_n: peak,
                unlimited_speed_mm_s: (peak - limits.deadband_n).max(0.0) / limits.damping_n_s_m
                    * 1e3,
                max_speed_mm_s: 0.0,
                max_wrist_speed_mm_s: 0.0,
                max_commanded_speed_mm_s: 0.0,
                max_commanded_wrist_speed_mm_s: 0.0,
                max_rotation_deg: 0.0,
                travel_mm: 0.0,
                max_plane_deviation_mm: in_plane.then_some(f64::NEG_INFINITY),
                max_commanded_plane_deviation_mm: in_plane.then_some(f64::NEG_INFINITY),
                min_boundary_clearance_mm: in_plane.then_some(f64::INFINITY),
                final_plane_clearance_mm: None,
                max_contact_force_n: 0.0,
                gate_scaled_cycles: 0,
                stops: Vec::new(),
                stopped_by_event: None,
                recovered: sc.recover_s.map(|_| false),
                refused: Vec::new(),
                removed_mm3: 0.0,
                max_overcut_mm: 0.0,
                removed_outside_mm3: 0.0,
                final_mode: "",
            },
        }
    }

    fn t_s(&self, now_ns: u64) -> f64 {
        self.t0_ns
            .map_or(0.0, |t0| now_ns.saturating_sub(t0) as f64 * 1e-9)
    }

    fn command(&mut self, ctl: &mut Controller, now_ns: u64, cmd: OperatorCommand) -> bool {
        let reply = ctl.command(now_ns, cmd);
        if !reply.taken {
            self.r
                .refused
                .push(format!("{:.3} s {cmd:?}: {}", self.t_s(now_ns), reply.text));
        }
        reply.taken
    }

    /// The hand's wrench at `t_s`, robot frame, at the burr centre.
    fn hand(&self, t_s: f64) -> Wrench {
        let c = self.plane;
        let to_robot = |a: [f64; 3]| c.u_axis * a[0] + c.v_axis * a[1] + c.normal * a[2];
        let mut w = Wrench::zero();
        for p in &self.sc.pushes {
            let s = p.share(t_s);
            w.force_n += to_robot(p.force_n) * s;
            w.torque_nm += to_robot(p.torque_nm) * s;
        }
        w
    }

    fn apply_event(&mut self, ctl: &mut Controller, io: &mut SimIo<'_>, now_ns: u64, e: JogEvent) {
        match e {
            JogEvent::EnablingReleased => {
                self.command(ctl, now_ns, OperatorCommand::EnableReleased);
            }
            JogEvent::ForceSpike { force_n, samples } => io.ft.inject(FtFault::Spike {
                wrench_sensor: Wrench {
                    force_n: Vector3::new(0.0, 0.0, force_n),
                    torque_nm: Vector3::zeros(),
                },
                samples,
            }),
            JogEvent::SensorStale => io.ft.inject(FtFault::Stale),
            JogEvent::SensorDisconnected => io.ft.inject(FtFault::Disconnected),
        }
        self.event = Some((now_ns, self.odometer_m, self.speed_m_s));
    }

    /// Switches jog on once the controller has been Ready a moment.
    fn start(&mut self, ctl: &mut Controller, now_ns: u64) -> bool {
        if ctl.mode() != Mode::Ready {
            self.ready_since_ns = None;
            return true;
        }
        let since = *self.ready_since_ns.get_or_insert(now_ns);
        if now_ns.saturating_sub(since) as f64 * 1e-9 < SETTLE_S {
            return true;
        }
        self.t0_ns = Some(now_ns);
        let enabled = self.command(ctl, now_ns, OperatorCommand::EnableHeld);
        if !(enabled && self.command(ctl, now_ns, OperatorCommand::JogOn(self.sc.mode))) {
            self.setup_error = Some(self.r.refused.join("; "));
            return false;
        }
        true
    }

    /// The surgeon's recovery after a stop: hand off (the script's pushes), enabling device
    /// held, reset, jog on again — one step per cycle.
    fn recover(&mut self, ctl: &mut Controller, now_ns: u64) {
        match self.recovery {
            Recovery::Waiting => {
                self.command(ctl, now_ns, OperatorCommand::EnableHeld);
                self.recovery = Recovery::Enabled;
            }
            Recovery::Enabled => {
                if self.command(ctl, now_ns, OperatorCommand::Reset) {
                    self.recovery = Recovery::Reset;
                }
            }
            Recovery::Reset => {
                if self.command(ctl, now_ns, OperatorCommand::JogOn(self.sc.mode)) {
                    self.recovery = Recovery::Done;
                    self.recover_from_m = Some(self.odometer_m);
                    self.close_stop();
                }
            }
            Recovery::Done => {}
        }
    }

    /// Measures one cycle on the arm's true pose and the gate's decision.
    fn measure(&mut self, ctl: &Controller, io: &SimIo<'_>, report: &StepReport, now_ns: u64) {
        let gate = ctl.gate();
        let d = &report.decision;
        let pose = io.robot.robot_from_tool();
        let p = pose.translation.vector;
        let r0 = *self.r0.get_or_insert(pose);
        let rot = (r0.rotation.inverse() * pose.rotation).angle().to_degrees();
        let r = &mut self.r;
        r.max_rotation_deg = r.max_rotation_deg.max(rot);
        self.speed_m_s = 0.0;
        if let Some((t, prev, prev_cmd)) = self.prev {
            let dt = now_ns.saturating_sub(t) as f64 * 1e-9;
            if dt > 0.0 {
                let step = (p - prev.translation.vector).norm();
                self.speed_m_s = step / dt;
                self.odometer_m += step;
                let wrist = (gate.wrist_point(&pose) - gate.wrist_point(&prev)).norm() / dt;
                let cmd_wrist =
                    (gate.wrist_point(&d.robot_from_tool) - gate.wrist_point(&prev_cmd)).norm()
                        / dt;
                r.max_speed_mm_s = r.max_speed_mm_s.max(self.speed_m_s * 1e3);
                r.max_wrist_speed_mm_s = r.max_wrist_speed_mm_s.max(wrist * 1e3);
                r.max_commanded_wrist_speed_mm_s =
                    r.max_commanded_wrist_speed_mm_s.max(cmd_wrist * 1e3);
            }
        }
        self.prev = Some((now_ns, pose, d.robot_from_tool));
        r.travel_mm = self.odometer_m * 1e3;
        r.max_commanded_speed_mm_s = r.max_commanded_speed_mm_s.max(d.tcp_speed_m_s * 1e3);
        r.max_contact_force_n = r.max_contact_force_n.max(d.contact_force_n);
        let spinning = io.robot.world().borrow().spindle_on();
        let released = matches!(d.outcome, Outcome::Pass | Outcome::Scale);
        if (report.mode == Mode::Jog && released && spinning != self.sc.spindle)
            || (d.outcome.is_stop() && spinning)
        {
            r.spindle_mismatch_cycles += 1;
        }
        if let Some(e) = d.tracking_error_m {
            r.max_tracking_error_mm = r.max_tracking_error_mm.max(e * 1e3);
        }
        if let Some(c) = d.measured_clearance_m {
            let c = c * 1e3;
            r.min_measured_clearance_mm = Some(r.min_measured_clearance_mm.map_or(c, |m| m.min(c)));
        }
        if d.outcome == Outcome::Scale {
            r.gate_scaled_cycles += 1;
        }
        if self.sc.mode == JogMode::InPlane {
            let radius = gate.config().burr_radius_m;
            let dev = -self.plane.plane_wall(&p, radius).clearance_m * 1e3;
            let cmd_p = d.robot_from_tool.translation.vector;
            let cmd_dev = -self.plane.plane_wall(&cmd_p, radius).clearance_m * 1e3;
            let edge = self.plane.boundary_clearance(&p, radius) * 1e3;
            let up = |o: &mut Option<f64>, v: f64| *o = o.map(|x| x.max(v));
            up(&mut r.max_plane_deviation_mm, dev);
            up(&mut r.max_commanded_plane_deviation_mm, cmd_dev);
            r.min_boundary_clearance_mm = r.min_boundary_clearance_mm.map(|x| x.min(edge));
            r.final_plane_clearance_mm = Some(-dev);
        }
        if let (Some(from), Some(false)) = (self.recover_from_m, r.recovered)
            && self.odometer_m - from > RECOVERED_TRAVEL_M
        {
            r.recovered = Some(true);
        }
        self.follow_stop(ctl, report, now_ns);
        if self.trace.is_some() {
            let radius = gate.config().burr_radius_m;
            let hand = io.robot.world().borrow().hand_wrench_robot(now_ns);
            let row = TraceRow {
                t_s: self.t_s(now_ns),
                mode: report.mode.name(),
                gate: d.outcome.code(),
                reason: d.first.map_or("", |r| r.code()),
                burr_mm: (p * 1e3).into(),
                speed_mm_s: self.speed_m_s * 1e3,
                commanded_speed_mm_s: d.tcp_speed_m_s * 1e3,
                plane_clearance_mm: self.plane.plane_wall(&p, radius).clearance_m * 1e3,
                boundary_clearance_mm: self.plane.boundary_clearance(&p, radius) * 1e3,
                hand_force_n: hand.force_n.norm(),
                contact_force_n: d.contact_force_n,
                qd_rad_s: d.qd_rad_s,
            };
            if let Some(t) = self.trace.as_mut() {
                t.push(row);
            }
        }
    }

    /// Opens and follows the record of a protective stop.
    fn follow_stop(&mut self, ctl: &Controller, report: &StepReport, now_ns: u64) {
        let d = &report.decision;
        let stopped_mode = matches!(report.mode, Mode::ProtectiveStop | Mode::Fault);
        if self.stop.is_none() && (d.outcome.is_stop() || stopped_mode) {
            let (reason, category) = match (d.outcome, d.first) {
                (Outcome::Stop(c), Some(r)) => (r.code(), c.code()),
                (Outcome::Stop(c), None) => ("stop", c.code()),
                (Outcome::Pass | Outcome::Scale | Outcome::Hold, _) => {
                    (ctl.stop_reason().unwrap_or("stop"), "hold")
                }
            };
            let (cause_ns, odo, speed) = self.event.filter(|e| e.0 <= now_ns).unwrap_or((
                now_ns,
                self.odometer_m,
                self.speed_m_s,
            ));
            if self.r.stops.is_empty()
                && let Some(e) = self.sc.event
            {
                self.r.stopped_by_event = Some(reason == e.event.expected_reason());
            }
            self.stop = Some(OpenStop {
                rec: StopRecord {
                    t_s: self.t_s(now_ns),
                    reason: reason.to_string(),
                    category: category.to_string(),
                    latched: Vec::new(),
                    detected_ms: now_ns.saturating_sub(cause_ns) as f64 * 1e-6,
                    stop_ms: None,
                    settled_ms: None,
                    bound_ms: self.limits.controlled_stop_bound_ms,
                    within_bound: false,
                    speed_at_cause_mm_s: speed * 1e3,
                    travel_after_cause_mm: 0.0,
                },
                cause_ns,
                odometer_at_cause_m: odo,
            });
        }
        let Some(s) = self.stop.as_mut() else {
            return;
        };
        for r in d.latched.iter() {
            if !s.rec.latched.contains(&r.code()) {
                s.rec.latched.push(r.code());
            }
        }
        let since_ms = now_ns.saturating_sub(s.cause_ns) as f64 * 1e-6;
        let at_rest = match d.stop_phase {
            Some(phase) => phase == StopPhase::AtRest,
            None => d.qd_rad_s.iter().all(|v| *v == 0.0),
        };
        if s.rec.stop_ms.is_none() && at_rest {
            s.rec.stop_ms = Some(since_ms);
            s.rec.within_bound = since_ms <= s.rec.bound_ms;
        }
        if s.rec.stop_ms.is_some() && s.rec.settled_ms.is_none() && self.speed_m_s < REST_SPEED_M_S
        {
            s.rec.settled_ms = Some(since_ms);
            s.rec.travel_after_cause_mm = (self.odometer_m - s.odometer_at_cause_m) * 1e3;
        }
    }

    /// Files the open stop.
    fn close_stop(&mut self) {
        if let Some(s) = self.stop.take() {
            self.r.stops.push(s.rec);
        }
    }

    /// The report, with the evaluation of the bone after the run.
    pub(super) fn finish(
        mut self,
        final_mode: &'static str,
        bone: Option<&crate::evaluate::BoneReport>,
    ) -> ScenarioReport {
        self.close_stop();
        let plane = bone.and_then(|b| b.planes.first());
        self.r.final_mode = final_mode;
        self.r.removed_mm3 = bone.map_or(0.0, |b| b.removed_mm3);
        self.r.removed_outside_mm3 = bone.map_or(0.0, |b| b.removed_outside_mm3);
        self.r.max_overcut_mm = plane.map_or(0.0, |p| p.max_overcut_mm);
        self.r
    }
}

impl LoopHooks<SimArm<Puma560>, SimForceSensor, FixedRegistrations, crate::monitor::SimBoneMonitor>
    for Script<'_>
{
    fn before_cycle(&mut self, ctl: &mut Controller, io: &mut SimIo<'_>, now_ns: u64) -> bool {
        let Some(t0) = self.t0_ns else {
            return self.start(ctl, now_ns);
        };
        let t = now_ns.saturating_sub(t0) as f64 * 1e-9;
        let hand = self.hand(t);
        io.robot.world().borrow_mut().set_hand_wrench(hand);
        if let Some(e) = self.sc.event
            && self.event.is_none()
            && t >= e.at_s
        {
            self.apply_event(ctl, io, now_ns, e.event);
        }
        if let Some(at) = self.sc.recover_s
            && t >= at
        {
            self.recover(ctl, now_ns);
        }
        true
    }

    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut SimIo<'_>,
        report: &StepReport,
        now_ns: u64,
    ) -> bool {
        let Some(t0) = self.t0_ns else {
            return true;
        };
        self.measure(ctl, io, report, now_ns);
        now_ns.saturating_sub(t0) as f64 * 1e-9 < self.sc.duration_s
    }
}
