//! The safety gate: one [`Gate::check`] per control cycle turns the loop's request into the
//! only command a backend accepts.
//!
//! Each cycle the gate
//! 1. checks the *conditions* — timing, finiteness, the e-stop, the enabling device, data
//!    freshness, the measured arm (its tracking in millimetres at the burr, its joint speeds,
//!    and where its burr is against every geometric limit), forces, the registration and the
//!    cut constraint — any of which trips a protective stop;
//! 2. when not stopped and motion is requested, plans the *candidate*: the request, slowed down
//!    (scaled along the step from the last released setpoint) until every joint, speed and
//!    braking-distance limit holds, then verified at the pose the gate computes itself;
//! 3. releases the candidate, a hold, or the next step of the stopping motion it generates.
//!
//! Stops latch until [`Gate::reset`], which succeeds only at rest with every condition clear.
//! The gate starts latched ([`Reason::StartUp`], drives off) so that a restart never powers
//! the arm by itself. The spindle is part of the command: on only when a cutting context's
//! motion is released, off on every stop, hold and move outside cutting.

mod checks;
mod motion;

use nalgebra::{Isometry3, Point3, Vector3};

use crate::command::{DriveState, GatedCommand};
use crate::config::{GateConfig, MAX_TRACKING_WINDOW};
use crate::constraint::CutConstraint;
use crate::decision::{Decision, GateOutput, Outcome, StopPhase};
use crate::error::SafetyError;
use crate::input::{GateInput, MotionContext};
use crate::reason::{Reason, ReasonSet, StopCategory};
use crate::types::{JOINTS, Joints, ToolKinematics, Twist, Wrench};
use crate::volume::{BoneVolume, MAX_BONES};
use crate::wrench::WrenchModel;

/// The geometric limits of one cycle beside the configured ones: the cut constraint and the
/// bone volumes of the input, the malformed ones left out (they are a condition of their own).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Geometry<'a> {
    pub cut: Option<&'a CutConstraint>,
    pub bones: [Option<&'a BoneVolume>; MAX_BONES],
}

/// A latched protective stop.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StopState {
    category: StopCategory,
    first: Reason,
    latched: ReasonSet,
    braking: bool,
    elapsed_s: f64,
}

/// What one cycle releases.
#[derive(Debug, Clone, Copy)]
struct Released {
    /// Smallest clearance of the released burr, when the candidate's check computed it.
    clearance: Option<f64>,
    /// The released burr is on the planned side of the cut plane and inside its prism, each
    /// within the cut tolerance, by its own clearance — not released only because it moved
    /// back towards them (a burr beyond a limit may always move back in, `margins`). Only
    /// there may the burr spin.
    within_cut: bool,
    q: Joints,
    v: Joints,
    qd: Joints,
    pose: Isometry3<f64>,
    drive: DriveState,
    outcome: Outcome,
    scale: f64,
    scale_reasons: ReasonSet,
}

/// The safety gate. See the module documentation.
#[derive(Debug, Clone)]
pub struct Gate {
    cfg: GateConfig,
    wrench: WrenchModel,
    /// The wrist point (sensor origin) in the tool frame; its speed is limited like the burr's.
    wrist_tool: Point3<f64>,
    q_prev: Joints,
    v_prev: Joints,
    /// The time `v_prev` spans: the `dt` of the step it was measured over, s.
    v_prev_dt_s: f64,
    pose_prev: Isometry3<f64>,
    twist_prev: Twist,
    initialised: bool,
    q_measured: Joints,
    measured_ok: bool,
    /// Whether the last usable measurement had every joint slower than the velocity
    /// estimate's margin (a reset after a power-off waits for it).
    measured_still: bool,
    /// Tool pose of this cycle's measurement (forward kinematics of the measured joints).
    measured_pose: Option<Isometry3<f64>>,
    /// This cycle's tracking error and measured clearance, for the decision.
    tracking_m: Option<f64>,
    measured_clearance_m: Option<f64>,
    /// Burr centres of the last released setpoints, a ring (newest at `track_head`).
    track: [Vector3<f64>; MAX_TRACKING_WINDOW],
    track_len: usize,
    track_head: usize,
    /// Drive state of the last released command.
    drive_prev: DriveState,
    last_cycle: Option<u64>,
    last_now_ns: u64,
    dt_last_s: f64,
    stop: Option<StopState>,
    conditions: ReasonSet,
    /// Per bone, the registration motion started with (reset when no motion needs one).
    reg_latch: [Option<u64>; MAX_BONES],
}

impl Gate {
    /// Validates the configuration and builds a gate, latched in [`Reason::StartUp`] with the
    /// drives off: feed it cycles until it has a valid measurement, then [`Gate::reset`] and
    /// [`Gate::tare`].
    pub fn new(cfg: GateConfig) -> Result<Gate, SafetyError> {
        cfg.validate()?;
        let wrist_tool = Point3::from(cfg.tool.tool_from_sensor.translation.vector);
        Ok(Gate {
            wrench: WrenchModel::new(cfg.tool),
            wrist_tool,
            q_prev: [0.0; JOINTS],
            v_prev: [0.0; JOINTS],
            v_prev_dt_s: cfg.timing.min_dt_s,
            pose_prev: Isometry3::identity(),
            twist_prev: Twist::zero(),
            initialised: false,
            q_measured: [0.0; JOINTS],
            measured_ok: false,
            measured_still: false,
            measured_pose: None,
            tracking_m: None,
            measured_clearance_m: None,
            track: [Vector3::zeros(); MAX_TRACKING_WINDOW],
            track_len: 0,
            track_head: 0,
            drive_prev: DriveState::PowerOff,
            last_cycle: None,
            last_now_ns: 0,
            dt_last_s: cfg.timing.min_dt_s,
            stop: Some(StopState {
                category: StopCategory::Cat0,
                first: Reason::StartUp,
                latched: [Reason::StartUp].into_iter().collect(),
                braking: false,
                elapsed_s: 0.0,
            }),
            conditions: [Reason::StartUp].into_iter().collect(),
            reg_latch: [None; MAX_BONES],
            cfg,
        })
    }

    /// One decision: checks `input`, computes the pose of what it releases through `kin`, and
    /// returns the command for the backend with the decision for the loop. Never panics,
    /// never allocates.
    pub fn check<K: ToolKinematics + ?Sized>(
        &mut self,
        input: &GateInput<'_>,
        kin: &K,
    ) -> GateOutput {
        let (dt, mut cond) = self.check_timing(input);
        cond = cond.union(self.check_finite(input));
        cond = cond.union(self.check_measurement(input, kin));
        let (geo, cond_geo) = self.check_geometry(input);
        cond = cond.union(cond_geo);
        cond = cond.union(self.check_measured_position(input, &geo));
        let (force, cond_f) = self.check_forces(input);
        cond = cond.union(cond_f);
        cond = cond.union(self.check_registration(input));
        cond = cond.union(self.check_bone_motion(input));
        cond.insert_if(
            matches!(input.context, MotionContext::CuttingUnconstrained),
            Reason::ConstraintMissing,
        );
        cond.insert_if(input.estop_pressed, Reason::EStop);
        cond.insert_if(input.shutdown, Reason::Shutdown);
        cond.insert_if(
            input.overrun_streak >= self.cfg.freshness.max_overrun_streak,
            Reason::OverrunStreak,
        );
        cond.insert_if(
            input.context.is_motion() && !input.enabling_held,
            Reason::EnablingReleased,
        );
        self.conditions = cond;
        if !cond.is_empty() {
            self.trip(cond);
        }

        let mut active = cond;
        let released = if self.stop.is_some() {
            self.stop_step(dt, kin)
        } else if !input.context.is_motion() {
            self.hold_step(dt, kin)
        } else {
            match self.plan(input, dt, kin, &geo, force.slowdown) {
                Ok(r) => r,
                Err(reasons) => {
                    active = active.union(reasons);
                    self.trip(reasons);
                    self.stop_step(dt, kin)
                }
            }
        };
        active = active.union(released.scale_reasons);
        self.commit(input, dt, &released, active, force, &geo)
    }

    /// Clears a latched stop. Refused while the stopping motion runs (after a power-off: until
    /// the arm is still, every joint within the velocity estimate's margin), and while any
    /// condition of the last cycle is still active (the reason is returned). After a power-off
    /// stop the gate resumes from the measured position.
    pub fn reset(&mut self) -> Result<(), SafetyError> {
        let Some(stop) = self.stop else {
            return Ok(());
        };
        if stop.braking {
            return Err(SafetyError::StopInProgress);
        }
        if let Some(r) = self.conditions.first() {
            return Err(SafetyError::ResetRefused(r));
        }
        if !self.initialised {
            return Err(SafetyError::ResetRefused(Reason::StartUp));
        }
        // After a power-off the arm coasts on its brakes: powered again while it still moves,
        // the hold at the last measured position would be a step, and a tracking stop again.
        if stop.category != StopCategory::Cat2 && !self.measured_still {
            return Err(SafetyError::StopInProgress);
        }
        self.stop = None;
        self.v_prev = [0.0; JOINTS];
        self.twist_prev = Twist::zero();
        Ok(())
    }

    /// Takes the force sensor's bias from `wrench_sensor` (a reading with the tool free) at the
    /// gate's last released pose. Call at start-up after the first reset, and on entering jog.
    /// Refused while the arm moves, before the gate knows the arm's pose, or when the bias is
    /// implausible.
    pub fn tare(&mut self, wrench_sensor: &Wrench) -> Result<(), SafetyError> {
        if !self.initialised {
            return Err(SafetyError::TareRefused {
                problem: "the gate has no valid joint measurement yet",
            });
        }
        if self.v_prev.iter().any(|v| *v != 0.0) {
            return Err(SafetyError::TareRefused {
                problem: "the arm is moving",
            });
        }
        let pose = self.pose_prev;
        self.wrench.tare(wrench_sensor, &pose)
    }

    /// The validated configuration.
    pub fn config(&self) -> &GateConfig {
        &self.cfg
    }

    /// The force compensation model (bias and tool weight).
    pub fn wrench_model(&self) -> &WrenchModel {
        &self.wrench
    }

    /// Tool pose of the last released setpoint (the start of the next jog step).
    pub fn released_pose(&self) -> &Isometry3<f64> {
        &self.pose_prev
    }

    /// Burr-centre twist between the last two released setpoints (robot frame; zero while
    /// powered off). Force-guided jog integrates from it.
    pub fn released_twist(&self) -> &Twist {
        &self.twist_prev
    }

    /// The first reason of the latched stop, if any.
    pub fn stop_reason(&self) -> Option<Reason> {
        self.stop.map(|s| s.first)
    }

    /// The last released joint setpoint, rad.
    pub fn released_q(&self) -> &Joints {
        &self.q_prev
    }

    /// The last released joint velocity, rad/s.
    pub fn released_qd(&self) -> &Joints {
        &self.v_prev
    }

    /// How long the last released step was (its `dt`), s. The next step's velocity may differ
    /// from [`released_qd`](Self::released_qd) by the acceleration limit times
    /// `(dt + released_step_s) / 2`, the time between the two steps' midpoints.
    pub fn released_step_s(&self) -> f64 {
        self.v_prev_dt_s
    }

    /// The category of the latched stop, if any.
    pub fn stop_category(&self) -> Option<StopCategory> {
        self.stop.map(|s| s.category)
    }

    /// The conditions active at the last check (what a reset waits for).
    pub fn active_conditions(&self) -> ReasonSet {
        self.conditions
    }

    /// The wrist point (sensor origin) of a tool pose, robot frame.
    pub fn wrist_point(&self, robot_from_tool: &Isometry3<f64>) -> Vector3<f64> {
        (robot_from_tool * self.wrist_tool).coords
    }

    /// The category a reason stops with under this configuration.
    pub fn category_of(&self, r: Reason) -> StopCategory {
        if r == Reason::EStop {
            self.cfg.stop.estop_category
        } else {
            r.stop_category()
        }
    }

    /// Latches (or escalates) a stop for `reasons`.
    fn trip(&mut self, reasons: ReasonSet) {
        let mut cat = StopCategory::Cat2;
        let mut first = None;
        for r in reasons.iter() {
            let c = self.category_of(r);
            if first.is_none() || c > cat {
                cat = c;
                first = Some(r);
            }
        }
        let Some(first) = first else {
            return;
        };
        let moving = self.v_prev.iter().any(|v| *v != 0.0);
        match &mut self.stop {
            None => {
                self.stop = Some(StopState {
                    category: cat,
                    first,
                    latched: reasons,
                    braking: moving && cat != StopCategory::Cat0,
                    elapsed_s: 0.0,
                });
            }
            Some(s) => {
                s.latched = s.latched.union(reasons);
                if cat > s.category {
                    s.category = cat;
                    if cat == StopCategory::Cat0 {
                        s.braking = false;
                    }
                }
            }
        }
    }

    fn commit(
        &mut self,
        input: &GateInput<'_>,
        dt: f64,
        r: &Released,
        active: ReasonSet,
        force: checks::ForceReading,
        geo: &Geometry<'_>,
    ) -> GateOutput {
        let linear = (r.pose.translation.vector - self.pose_prev.translation.vector) / dt;
        let tcp_speed = linear.norm();
        self.twist_prev = if r.drive == DriveState::PowerOff {
            Twist::zero()
        } else {
            Twist {
                linear_m_s: linear,
                angular_rad_s: (r.pose.rotation * self.pose_prev.rotation.inverse()).scaled_axis()
                    / dt,
            }
        };
        self.q_prev = r.q;
        self.v_prev = r.v;
        self.v_prev_dt_s = dt;
        self.pose_prev = r.pose;
        self.drive_prev = r.drive;
        self.push_track(r.pose.translation.vector);
        self.last_cycle = Some(self.last_cycle.map_or(input.cycle, |c| c.max(input.cycle)));
        self.last_now_ns = self.last_now_ns.max(input.now_ns);
        let clearance = r
            .clearance
            .unwrap_or_else(|| self.clearances(&r.pose.translation.vector, geo).min());
        // The burr spins only where cutting is allowed and the motion was released: never on
        // a stop (from its first cycle), a hold or outside a cutting context, nor while the
        // burr is beyond the plane or the prism (guided back in jog: it must not cut there).
        let spindle = matches!(r.outcome, Outcome::Pass | Outcome::Scale)
            && self.stop.is_none()
            && input.context.allows_cutting()
            && geo.cut.is_some()
            && r.within_cut;
        let (first, latched, phase, elapsed) = match self.stop {
            Some(s) => (
                Some(s.first),
                s.latched,
                Some(if s.braking {
                    StopPhase::Braking
                } else {
                    StopPhase::AtRest
                }),
                s.elapsed_s,
            ),
            None => (r.scale_reasons.first(), ReasonSet::EMPTY, None, 0.0),
        };
        let decision = Decision {
            cycle: input.cycle,
            outcome: r.outcome,
            scale: r.scale,
            first,
            active,
            latched,
            stop_phase: phase,
            stop_elapsed_s: elapsed,
            q_rad: r.q,
            qd_rad_s: r.qd,
            drive: r.drive,
            spindle_on: spindle,
            robot_from_tool: r.pose,
            tcp_speed_m_s: tcp_speed,
            contact_force_n: force.force_n,
            contact_torque_nm: force.torque_nm,
            clearance_m: clearance.is_finite().then_some(clearance),
            tracking_error_m: self.tracking_m,
            measured_clearance_m: self.measured_clearance_m,
        };
        GateOutput {
            command: GatedCommand {
                q_rad: r.q,
                qd_rad_s: r.qd,
                drive: r.drive,
                spindle,
                cycle: input.cycle,
            },
            decision,
        }
    }

    /// Remembers a released burr centre for the tracking check.
    fn push_track(&mut self, p: Vector3<f64>) {
        self.track_head = (self.track_head + 1) % MAX_TRACKING_WINDOW;
        self.track[self.track_head] = p;
        self.track_len = (self.track_len + 1).min(MAX_TRACKING_WINDOW);
    }

    /// Distance of `p` from the burr path released over the last `window` cycles (the polyline
    /// through their burr centres), m; ∞ before any release.
    fn track_distance(&self, p: &Vector3<f64>, window: usize) -> f64 {
        let n = self.track_len.min(window.max(1));
        if n == 0 {
            return f64::INFINITY;
        }
        let at = |k: usize| {
            self.track[(self.track_head + MAX_TRACKING_WINDOW - k) % MAX_TRACKING_WINDOW]
        };
        let mut best = (p - at(0)).norm_squared();
        for k in 1..n {
            let (a, b) = (at(k - 1), at(k));
            let e = b - a;
            let len2 = e.norm_squared();
            let t = if len2 > 0.0 {
                ((p - a).dot(&e) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            best = best.min((p - a - e * t).norm_squared());
        }
        crate::geometry::sqrt(best)
    }
}
