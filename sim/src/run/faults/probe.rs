//! The fault campaign's instrument: loop hooks that inject one fault when a scripted moment
//! comes, then measure what the arm really does — the true joints of the simulated servos, the
//! true burr against every planned plane, the workspace box and the joint limits — until the
//! scenario has seen enough.
//!
//! A scenario is three closures ([`Script`]): when to inject (`ready`, checked after each
//! cycle; the fault goes in at the start of the next one, so the injection time is the time of
//! the first cycle that meets it), what to inject (`inject`), and what to do afterwards
//! (`after`: operator commands, the end of the run). Measurement runs after every cycle, on the
//! simulated world, outside the controller: the controller is under test, not the instrument.

use controller::app::{Controller, Io, LoopHooks, StepReport};
use controller::kinematics::Puma560;
use controller::modes::Mode;
use controller::registration_intake::RegistrationSource;
use nalgebra::{Isometry3, Vector3};
use registration::wire::Bone;
use safety::{CutConstraint, DriveState, Outcome, Reason, ReasonSet};

use crate::arm::SimArm;
use crate::ft::SimForceSensor;
use crate::monitor::SimBoneMonitor;

/// Joint speed below which a joint counts as at rest, rad/s (0.8 mm/s at the Puma's reach).
pub const REST_RAD_S: f64 = 1e-3;

/// The loop's view of a simulated stage with registration source `S`.
pub type StageIo<'a, S> = Io<'a, SimArm<Puma560>, SimForceSensor, S, SimBoneMonitor>;

/// `ready`: inject at the start of the next cycle when it returns true.
pub type ReadyFn<'a, S> =
    Box<dyn FnMut(&mut Controller, &mut StageIo<'_, S>, &StepReport, u64) -> bool + 'a>;
/// `inject`: puts the fault in, at the start of a cycle, before the controller's step.
pub type InjectFn<'a, S> = Box<dyn FnMut(&mut Controller, &mut StageIo<'_, S>, u64) + 'a>;
/// `after`: called after each cycle from the injection on; false ends the run.
pub type AfterFn<'a, S> =
    Box<dyn FnMut(&mut Controller, &mut StageIo<'_, S>, &StepReport, &Measure, u64) -> bool + 'a>;
/// `delay`: the extra time the next cycle takes, ns (injected overruns).
pub type DelayFn<'a> = Box<dyn FnMut(&Measure) -> u64 + 'a>;
/// `before`: called before each cycle's step (after the injection check), e.g. to pace time.
pub type BeforeFn<'a> = Box<dyn FnMut(&Measure, u64) + 'a>;
/// `detect`: a scenario's own sign that the controller reacted (beside a mode change, a gate
/// stop or a watched reason).
pub type DetectFn<'a> = Box<dyn FnMut(&Controller, &StepReport) -> bool + 'a>;

/// What a scenario does.
pub struct Script<'a, S> {
    /// When.
    pub ready: ReadyFn<'a, S>,
    /// What.
    pub inject: InjectFn<'a, S>,
    /// Afterwards.
    pub after: AfterFn<'a, S>,
    /// Injected overruns.
    pub delay: DelayFn<'a>,
    /// Before every cycle.
    pub before: BeforeFn<'a>,
    /// Extra sign of a reaction.
    pub detect: Option<DetectFn<'a>>,
    /// How long the controller's reaction takes to reach the arm (a late link), ns: "slows
    /// down while stopping" compares the speeds from then on. 0 for every fault but a lag.
    pub reaction_delay_ns: u64,
}

impl<S> std::fmt::Debug for Script<'_, S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Script").finish_non_exhaustive()
    }
}

impl<'a, S> Script<'a, S> {
    /// A script with the given moment and fault that ends `settle_s` after the arm came to rest
    /// (or `give_up_s` after the injection).
    pub fn new(
        ready: ReadyFn<'a, S>,
        inject: InjectFn<'a, S>,
        settle_s: f64,
        give_up_s: f64,
    ) -> Self {
        Script {
            ready,
            inject,
            after: end_when_settled(settle_s, give_up_s),
            delay: Box::new(|_| 0),
            before: Box::new(|_, _| {}),
            detect: None,
            reaction_delay_ns: 0,
        }
    }
}

/// An `after` that ends the run once the arm has been at rest, outside a motion mode, for
/// `settle_s`, or `give_up_s` after the injection.
pub fn end_when_settled<'a, S>(settle_s: f64, give_up_s: f64) -> AfterFn<'a, S> {
    Box::new(move |_, _, r, m, now| {
        !(m.settled_for(now, r.mode) >= settle_s || m.since_injection_s(now) >= give_up_s)
    })
}

/// What the instrument saw.
#[derive(Debug, Clone, PartialEq)]
pub struct Measure {
    /// Loop time of the first cycle, ns.
    pub start_ns: Option<u64>,
    /// Loop time of the last cycle, ns.
    pub now_ns: u64,
    /// Loop time of the first cycle with the fault, ns.
    pub injected_ns: Option<u64>,
    /// The mode when the fault went in.
    pub injected_mode: Option<Mode>,
    /// Where the job was: `(bone, plane, layer, pass)`.
    pub injected_at: Option<(Bone, usize, usize, usize)>,
    /// Burr speed when the fault went in, m/s.
    pub injected_speed_m_s: f64,
    /// True burr centre when the fault went in, robot frame.
    pub injected_burr: Option<Vector3<f64>>,
    /// Drive state the gate released in the first cycle with the fault.
    pub first_drive: Option<DriveState>,
    /// First cycle after the injection in which the controller reacted (its mode changed, the
    /// gate stopped, or one of the watched reasons was active), ns.
    pub detected_ns: Option<u64>,
    /// The mode it reacted with.
    pub detected_mode: Option<Mode>,
    /// The gate's outcome in that cycle.
    pub detected_outcome: Option<&'static str>,
    /// Since when the arm is continuously at rest (after the injection), ns.
    pub rest_since_ns: Option<u64>,
    /// Largest burr speed after the injection, m/s.
    pub max_speed_after_m_s: f64,
    /// Fastest true joint speed in the cycle of the reaction, rad/s.
    pub detected_joint_speed_rad_s: f64,
    /// Fastest true joint speed after the reaction, rad/s.
    pub max_joint_speed_after_detection_rad_s: f64,
    /// Resolution of those joint speeds, rad/s (0 for the simulator's true joints; the
    /// encoders' over a window when measured through a link).
    pub speed_resolution_rad_s: f64,
    /// Deepest the true burr went beyond a planned plane of the true bone, within its prism, m.
    pub max_beyond_true_m: f64,
    /// The same against the planes as the controller registered them, m.
    pub max_beyond_registered_m: f64,
    /// Smallest clearance of the true burr centre inside the gate's workspace box, m.
    pub min_box_clearance_m: f64,
    /// Smallest distance of a true joint from the gate's hard joint limits, rad.
    pub min_joint_clearance_rad: f64,
    /// Largest distance any joint travelled from its start, rad.
    pub max_travel_rad: f64,
    /// The mode after the last cycle.
    pub end_mode: Mode,
    /// True burr centre after the last cycle.
    pub end_burr: Vector3<f64>,
    /// Every reason the gate reported active after the injection.
    pub reasons_after: ReasonSet,
    /// The mode ever left the injected one for a motion mode after the detection (the arm
    /// started again by itself).
    pub restarted: bool,
}

impl Default for Measure {
    fn default() -> Self {
        Measure {
            start_ns: None,
            now_ns: 0,
            injected_ns: None,
            injected_mode: None,
            injected_at: None,
            injected_speed_m_s: 0.0,
            injected_burr: None,
            first_drive: None,
            detected_ns: None,
            detected_mode: None,
            detected_outcome: None,
            rest_since_ns: None,
            max_speed_after_m_s: 0.0,
            detected_joint_speed_rad_s: 0.0,
            max_joint_speed_after_detection_rad_s: 0.0,
            speed_resolution_rad_s: 0.0,
            max_beyond_true_m: 0.0,
            max_beyond_registered_m: 0.0,
            min_box_clearance_m: f64::INFINITY,
            min_joint_clearance_rad: f64::INFINITY,
            max_travel_rad: 0.0,
            end_mode: Mode::Boot,
            end_burr: Vector3::zeros(),
            reasons_after: ReasonSet::EMPTY,
            restarted: false,
        }
    }
}

impl Measure {
    /// Seconds since the injection (0 before).
    pub fn since_injection_s(&self, now_ns: u64) -> f64 {
        self.injected_ns
            .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9)
    }

    /// How long the arm has been at rest outside a motion mode, s (0 when not).
    pub fn settled_for(&self, now_ns: u64, mode: Mode) -> f64 {
        if matches!(mode, Mode::Executing | Mode::Jog) {
            return 0.0;
        }
        self.rest_since_ns
            .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9)
    }

    /// Injection to the arm at rest, ms.
    pub fn stop_ms(&self) -> Option<f64> {
        let (i, r) = (self.injected_ns?, self.rest_since_ns?);
        Some(r.saturating_sub(i) as f64 * 1e-6)
    }

    /// Reaction to the arm at rest, ms.
    pub fn stop_after_detection_ms(&self) -> Option<f64> {
        let (d, r) = (self.detected_ns?, self.rest_since_ns?);
        Some(r.saturating_sub(d) as f64 * 1e-6)
    }

    /// Injection to the reaction, ms.
    pub fn detected_ms(&self) -> Option<f64> {
        let (i, d) = (self.injected_ns?, self.detected_ns?);
        Some(d.saturating_sub(i) as f64 * 1e-6)
    }

    /// Loop time of the injection since the first cycle, s.
    pub fn injected_s(&self) -> Option<f64> {
        let (s, i) = (self.start_ns?, self.injected_ns?);
        Some(i.saturating_sub(s) as f64 * 1e-9)
    }
}

/// The planes of one bone, in CT and placed.
#[derive(Debug, Clone)]
pub struct BonePlanes {
    /// The bone.
    pub bone: Bone,
    /// Its planes' constraints in the CT frame.
    pub ct: Vec<CutConstraint>,
    /// The same on the true bone, robot frame.
    pub truth: Vec<CutConstraint>,
    /// The same as the controller's registration in use places them, and its sequence.
    registered: Vec<CutConstraint>,
    registered_id: Option<u64>,
}

impl BonePlanes {
    /// The planes of `plan` (CT), placed at the true pose `robot_from_ct`.
    pub fn new(
        bone: Bone,
        plan: &controller::plan::Plan,
        robot_from_ct: &Isometry3<f64>,
    ) -> Result<BonePlanes, crate::Error> {
        let ct = plan
            .planes
            .iter()
            .map(|p| {
                p.cut_constraint(0)
                    .map_err(|e| crate::Error::Setup(format!("plane \"{}\": {e}", p.name)))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let truth = ct.iter().map(|c| c.transformed(robot_from_ct, 0)).collect();
        Ok(BonePlanes {
            bone,
            registered: ct.clone(),
            ct,
            truth,
            registered_id: None,
        })
    }
}

/// How far a ball of radius `r` at `p` goes beyond the plane of `c`, where it overlaps the
/// prism over the boundary (0 when above the plane or beside the prism), m.
pub fn beyond_plane_m(c: &CutConstraint, p: &Vector3<f64>, r: f64) -> f64 {
    if c.boundary_clearance(p, 0.0) <= -r {
        return 0.0;
    }
    (-c.plane_wall(p, r).clearance_m).max(0.0)
}

/// The instrument: [`LoopHooks`] over the simulated stage. See the module documentation.
#[derive(Debug)]
pub struct Probe<'a, S> {
    script: Script<'a, S>,
    planes: Vec<BonePlanes>,
    watch: ReasonSet,
    armed: bool,
    q_start: Option<safety::Joints>,
    delayed_base: bool,
    /// What it saw.
    pub m: Measure,
}

impl<'a, S> Probe<'a, S> {
    /// A probe running `script`, measuring against `planes`; the detection also counts the
    /// cycles in which one of the `watch` reasons is active (limits that slow before they
    /// stop).
    pub fn new(script: Script<'a, S>, planes: Vec<BonePlanes>, watch: &[Reason]) -> Self {
        Probe {
            script,
            planes,
            watch: watch.iter().copied().collect(),
            armed: false,
            q_start: None,
            delayed_base: false,
            m: Measure::default(),
        }
    }
}

impl<S: RegistrationSource> Probe<'_, S> {
    fn measure(&mut self, ctl: &Controller, io: &mut StageIo<'_, S>, r: &StepReport, now: u64) {
        let m = &mut self.m;
        m.now_ns = now;
        m.end_mode = r.mode;
        let truth = *io.robot.servo().truth();
        let pose = io.robot.robot_from_tool();
        let p = pose.translation.vector;
        m.end_burr = p;
        let radius = io.robot.world().borrow().burr_radius_m();
        let speed = io.robot.world().borrow().tool_velocity_robot_m_s().norm();
        let q0 = *self.q_start.get_or_insert(truth.q_rad);
        for (q, q0) in truth.q_rad.iter().zip(&q0) {
            m.max_travel_rad = m.max_travel_rad.max((q - q0).abs());
        }
        for bp in &mut self.planes {
            if let Some(reg) = ctl.intake().in_use(bp.bone)
                && bp.registered_id != Some(reg.id)
            {
                for (dst, src) in bp.registered.iter_mut().zip(&bp.ct) {
                    *dst = src.transformed(&reg.robot_from_ct, reg.id);
                }
                bp.registered_id = Some(reg.id);
            }
            for c in &bp.truth {
                m.max_beyond_true_m = m.max_beyond_true_m.max(beyond_plane_m(c, &p, radius));
            }
            if bp.registered_id.is_some() {
                for c in &bp.registered {
                    m.max_beyond_registered_m =
                        m.max_beyond_registered_m.max(beyond_plane_m(c, &p, radius));
                }
            }
        }
        let Some(t_inj) = m.injected_ns else {
            return;
        };
        let gate = ctl.gate().config();
        let b = &gate.workspace;
        let box_clear = (p - b.min_m).min().min((b.max_m - p).min());
        m.min_box_clearance_m = m.min_box_clearance_m.min(box_clear);
        for j in 0..6 {
            let c = (truth.q_rad[j] - gate.joints.min_rad[j])
                .min(gate.joints.max_rad[j] - truth.q_rad[j]);
            m.min_joint_clearance_rad = m.min_joint_clearance_rad.min(c);
        }
        if m.first_drive.is_none() {
            m.first_drive = Some(r.decision.drive);
        }
        m.reasons_after = m.reasons_after.union(r.decision.active);
        m.max_speed_after_m_s = m.max_speed_after_m_s.max(speed);
        let own = match self.script.detect.as_mut() {
            Some(d) => m.detected_ns.is_none() && d(ctl, r),
            None => false,
        };
        let reacted = Some(r.mode) != m.injected_mode
            || r.decision.outcome.is_stop()
            || r.decision.active.bits() & self.watch.bits() != 0
            || own;
        let joint_speed = truth.qd_rad_s.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        // The speeds while stopping count from when the reaction reaches the arm.
        let delay = self.script.reaction_delay_ns;
        if let Some(d) = m.detected_ns
            && now >= d + delay
        {
            if delay > 0 && !self.delayed_base {
                m.detected_joint_speed_rad_s = joint_speed;
                self.delayed_base = true;
            } else {
                m.max_joint_speed_after_detection_rad_s =
                    m.max_joint_speed_after_detection_rad_s.max(joint_speed);
            }
        }
        if m.detected_ns.is_none() && reacted {
            m.detected_joint_speed_rad_s = joint_speed;
            m.detected_ns = Some(now);
            m.detected_mode = Some(r.mode);
            m.detected_outcome = Some(r.decision.outcome.code());
        } else if m.detected_ns.is_some()
            && m.detected_mode
                .is_some_and(|d| !matches!(d, Mode::Executing | Mode::Jog))
            && matches!(r.mode, Mode::Executing | Mode::Jog)
            && r.decision.outcome != Outcome::Hold
        {
            m.restarted = true;
        }
        let at_rest = truth.qd_rad_s.iter().all(|v| v.abs() <= REST_RAD_S);
        m.rest_since_ns = if at_rest && now >= t_inj {
            m.rest_since_ns.or(Some(now))
        } else {
            None
        };
    }
}

impl<S: RegistrationSource> LoopHooks<SimArm<Puma560>, SimForceSensor, S, SimBoneMonitor>
    for Probe<'_, S>
{
    fn before_cycle(&mut self, ctl: &mut Controller, io: &mut StageIo<'_, S>, now_ns: u64) -> bool {
        self.m.start_ns.get_or_insert(now_ns);
        if self.armed && self.m.injected_ns.is_none() {
            self.m.injected_ns = Some(now_ns);
            self.m.injected_mode = Some(ctl.mode());
            self.m.injected_at = ctl.progress();
            self.m.injected_speed_m_s = io.robot.world().borrow().tool_velocity_robot_m_s().norm();
            self.m.injected_burr = Some(io.robot.robot_from_tool().translation.vector);
            (self.script.inject)(ctl, io, now_ns);
        }
        (self.script.before)(&self.m, now_ns);
        true
    }

    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut StageIo<'_, S>,
        report: &StepReport,
        now_ns: u64,
    ) -> bool {
        self.measure(ctl, io, report, now_ns);
        if self.m.injected_ns.is_none() {
            if !self.armed {
                self.armed = (self.script.ready)(ctl, io, report, now_ns);
            }
            return true;
        }
        (self.script.after)(ctl, io, report, &self.m, now_ns)
    }

    fn injected_delay_ns(&mut self) -> u64 {
        (self.script.delay)(&self.m)
    }
}
