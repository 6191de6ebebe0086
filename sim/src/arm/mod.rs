//! The simulated Puma 560: the joint-servo model ([`servo`]) and the robot backend over it
//! that the control loop drives with gated commands.
//!
//! [`SimArm`] implements [`RobotBackend`]: it accepts only [`GatedCommand`]s, steps the servos
//! in sub-steps of at most one servo period up to the time the loop passes in, turns the
//! joints into the burr pose through the injected [`ToolKinematics`], and moves the burr
//! through the shared [`World`](crate::cutting::World), whose spindle follows the command's
//! (a burr that does not spin meets bone as a contact, it does not cut). Each state it reports
//! carries the servo's own clock (µs of simulated time) as its source stamp.

pub mod servo;

use controller::hw::{JointFeedback, RobotBackend};
use safety::types::ToolKinematics;
use safety::{DriveState, GatedCommand, JOINTS, Joints};

pub use servo::{
    JointState, PUMA560_COUNTS_PER_MOTOR_TURN, PUMA560_GEAR_RATIO, ServoFault, ServoModel,
    ServoParams,
};

use crate::cutting::SharedWorld;

/// Errors of the simulated arm's link. `Copy`, string-free.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ArmError {
    /// No fresh joint state within the link timeout.
    #[error("arm link timed out")]
    LinkTimeout,
    /// The loop's time went backwards.
    #[error("time went backwards")]
    TimeReversed,
}

impl controller::hw::ErrorCode for ArmError {
    fn code(&self) -> &'static str {
        match self {
            ArmError::LinkTimeout => "link_timeout",
            ArmError::TimeReversed => "time_reversed",
        }
    }
}

/// Link faults of the simulated arm, for the fault campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkFault {
    /// From now on no frame arrives either way: reads give the last state until the link
    /// timeout, then [`ArmError::LinkTimeout`]; commands are lost.
    Down,
    /// Frames arrive, but the state in them stays as it is now, the servo's clock included
    /// (a servo controller that repeats its last state).
    FrozenFeedback,
    /// A latency spike in the servo controller's input (a congested adapter): from the fault
    /// on, the commands reach the servo ever later — the latency grows at half real time, so
    /// the servo's setpoint advances at half speed — up to `max_delay_ns`, until `until_ns`;
    /// then it catches up with the newest command at once. Commands keep arriving (one every
    /// other cycle at first), so the servo's own watchdog does not trip.
    Lag {
        /// The largest latency, ns (at most [`MAX_LAG_NS`]).
        max_delay_ns: u64,
        /// When the spike ends, loop time, ns.
        until_ns: u64,
    },
}

/// Longest latency a [`LinkFault::Lag`] can add, ns (the commands it holds back).
pub const MAX_LAG_NS: u64 = 120_000_000;
const LAG_SLOTS: usize = 128;

/// A command as the servo controller receives it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sent {
    at_ns: u64,
    q: Joints,
    qd: Joints,
    drive: DriveState,
    spindle: bool,
}

/// The arm as it really is, when it is not its model (the realistic world, see
/// [`crate::realism::arm`]): between the joints the encoders measure and the burr, each
/// joint's backlash (a dead band of full width `backlash_rad`: the link follows the motor
/// only once the motor has taken up the play), its compliance under the torque the cutting
/// force puts on it (`δq = C · Jᵀ F`, with the bone's force on the burr of the world's last
/// step), and DH parameters that differ from the nominal model's; past the flange, a burr
/// that bends across its axis under the same force; and the bone's fixation, which gives
/// under the force the burr puts on the bone (the world moves the bone: [`ArmTruth::fixation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmTruth {
    /// The true kinematics (the nominal arm's tool and base, other DH links).
    pub kin: controller::kinematics::Puma560,
    /// Joint compliance, rad/(N·m).
    pub compliance_rad_per_nm: Joints,
    /// Backlash, full width, rad.
    pub backlash_rad: Joints,
    /// Lateral compliance of the burr at its centre, m/N (0: rigid).
    pub burr_compliance_m_per_n: f64,
    /// The bone's fixation compliance (none: rigid); the stage gives it to the world's bones
    /// unless a bone-motion script sets its own.
    pub fixation: Option<crate::cutting::motion::Fixation>,
}

/// The burr's bend: the part of the force `force_n` on it across its axis `axis` (unit, robot
/// frame) times the lateral compliance, m.
pub fn burr_bend(
    force_n: &nalgebra::Vector3<f64>,
    axis: &nalgebra::Vector3<f64>,
    compliance_m_per_n: f64,
) -> nalgebra::Vector3<f64> {
    (force_n - axis * axis.dot(force_n)) * compliance_m_per_n
}

/// Backlash: each link angle follows its motor angle `q` only once the motor has taken up
/// the play, so `|q − link| ≤ width / 2`.
pub fn take_up_backlash(link_q: &mut Joints, q: &Joints, width_rad: &Joints) {
    for i in 0..JOINTS {
        let half = 0.5 * width_rad[i];
        let gap = q[i] - link_q[i];
        if gap > half {
            link_q[i] = q[i] - half;
        } else if gap < -half {
            link_q[i] = q[i] + half;
        }
    }
}

/// Joint compliance: the joints `q` deflected by the torques `Jᵀ F` of a force `force_n`
/// (robot frame) on the tool, `δq = C · Jᵀ F`.
pub fn deflect(
    kin: &controller::kinematics::Puma560,
    q: &Joints,
    force_n: &nalgebra::Vector3<f64>,
    compliance_rad_per_nm: &Joints,
) -> Joints {
    let mut out = *q;
    if force_n.norm_squared() > 0.0 {
        let j = kin.jacobian(q);
        let wrench = nalgebra::Vector6::new(force_n.x, force_n.y, force_n.z, 0.0, 0.0, 0.0);
        let tau = j.transpose() * wrench;
        for i in 0..JOINTS {
            out[i] += compliance_rad_per_nm[i] * tau[i];
        }
    }
    out
}

/// Set-up of the simulated arm backend.
#[derive(Debug, Clone, PartialEq)]
pub struct SimArmParams {
    /// Servo model.
    pub servo: ServoParams,
    /// A read with no fresh state for longer than this fails, ns.
    pub link_timeout_ns: u64,
    /// The servo controller's own watchdog: no command for this long while powered → drive
    /// fault (drives off, brakes on), ns. `None` disables it.
    pub command_watchdog_ns: Option<u64>,
    /// Seed of the measurement noise; `None` for none.
    pub seed: Option<u64>,
    /// The arm as it really is; `None`: exactly the kinematics the arm is built with.
    pub truth: Option<ArmTruth>,
}

impl Default for SimArmParams {
    fn default() -> Self {
        Self {
            servo: ServoParams::puma560(),
            link_timeout_ns: 5_000_000,
            command_watchdog_ns: Some(50_000_000),
            seed: None,
            truth: None,
        }
    }
}

/// The simulated arm: a [`RobotBackend`] over the [`ServoModel`] that moves the burr through
/// the shared world.
#[derive(Debug)]
pub struct SimArm<K> {
    servo: ServoModel,
    kin: K,
    world: SharedWorld,
    params: SimArmParams,
    last_ns: Option<u64>,
    q_sp: Joints,
    qd_ff: Joints,
    drive: DriveState,
    last_command_ns: Option<u64>,
    link: Option<(LinkFault, u64)>,
    last_feedback: JointFeedback,
    /// The commands of the last [`MAX_LAG_NS`], a ring (for a lag spike).
    sent: [Option<Sent>; LAG_SLOTS],
    sent_head: usize,
    /// When the command the servo applies was sent, ns.
    applied_at_ns: Option<u64>,
    /// The links' angles behind the backlash (with [`SimArmParams::truth`]).
    link_q: Joints,
    /// The burr pose of the last step.
    tool_pose: nalgebra::Isometry3<f64>,
    /// The cutting force the compliance acts on, low-passed (see [`COMPLIANCE_TAU_S`]), N.
    force_filtered_n: nalgebra::Vector3<f64>,
}

/// Time constant of the arm's structural response to the cutting force, s: the compliant
/// joints deflect through the arm's own dynamics (a first mode of the order of 20 Hz for an
/// arm of this size), not instantly; deflecting at once on the last step's force would make
/// a stiff contact and the compliance a numerically unstable loop.
pub const COMPLIANCE_TAU_S: f64 = 0.008;

impl<K: ToolKinematics> SimArm<K> {
    /// The arm at rest at `q0_rad`, drives off, burr at the pose `kin` gives for `q0_rad`
    /// (placed in the world now, if the world has no burr pose yet).
    pub fn new(params: SimArmParams, q0_rad: Joints, kin: K, world: SharedWorld) -> Self {
        let servo = ServoModel::new(params.servo.clone(), q0_rad, params.seed);
        let mut arm = Self {
            servo,
            kin,
            world,
            params,
            last_ns: None,
            q_sp: q0_rad,
            qd_ff: [0.0; JOINTS],
            drive: DriveState::PowerOff,
            last_command_ns: None,
            link: None,
            last_feedback: JointFeedback::default(),
            sent: [None; LAG_SLOTS],
            sent_head: 0,
            applied_at_ns: None,
            link_q: q0_rad,
            tool_pose: nalgebra::Isometry3::identity(),
            force_filtered_n: nalgebra::Vector3::zeros(),
        };
        arm.last_feedback = arm.feedback(0);
        // Put the burr in the world at once, so the sensor feels the tool's weight (and can
        // be tared) before the loop's first read.
        let pose = arm.true_tool_pose(0.0);
        if let Ok(mut w) = arm.world.try_borrow_mut()
            && w.robot_from_tool().is_none()
        {
            let now = w.now_ns();
            w.move_tool(now, &pose);
        }
        arm
    }

    /// The servo model (true state, faults).
    pub fn servo(&self) -> &ServoModel {
        &self.servo
    }

    /// Mutable servo model, to inject faults.
    pub fn servo_mut(&mut self) -> &mut ServoModel {
        &mut self.servo
    }

    /// The shared world.
    pub fn world(&self) -> &SharedWorld {
        &self.world
    }

    /// Injects a link fault at `now_ns`.
    pub fn inject_link_fault(&mut self, fault: LinkFault, now_ns: u64) {
        self.link = Some((fault, now_ns));
    }

    /// Restores the link.
    pub fn clear_link_fault(&mut self) {
        self.link = None;
    }

    /// The burr pose of the true joint state (through the arm's true kinematics, backlash
    /// and compliance when [`SimArmParams::truth`] is set), as of the last step.
    pub fn robot_from_tool(&self) -> nalgebra::Isometry3<f64> {
        if self.params.truth.is_some() {
            self.tool_pose
        } else {
            self.kin.robot_from_tool(&self.servo.truth().q_rad)
        }
    }

    /// Steps the backlash to the servo's true motor angles and returns the burr pose.
    fn true_tool_pose(&mut self, dt_s: f64) -> nalgebra::Isometry3<f64> {
        let q = self.servo.truth().q_rad;
        let Some(t) = &self.params.truth else {
            self.tool_pose = self.kin.robot_from_tool(&q);
            return self.tool_pose;
        };
        take_up_backlash(&mut self.link_q, &q, &t.backlash_rad);
        let force = self
            .world
            .try_borrow()
            .map(|w| w.bone_force_robot_n())
            .unwrap_or_else(|_| nalgebra::Vector3::zeros());
        let k = (dt_s / COMPLIANCE_TAU_S).clamp(0.0, 1.0);
        self.force_filtered_n += (force - self.force_filtered_n) * k;
        let q_eff = deflect(
            &t.kin,
            &self.link_q,
            &self.force_filtered_n,
            &t.compliance_rad_per_nm,
        );
        let mut pose = t.kin.fk(&q_eff);
        let axis = pose.rotation * nalgebra::Vector3::z();
        pose.translation.vector +=
            burr_bend(&self.force_filtered_n, &axis, t.burr_compliance_m_per_n);
        self.tool_pose = pose;
        self.tool_pose
    }

    fn feedback(&self, now_ns: u64) -> JointFeedback {
        let m = self.servo.measured();
        JointFeedback {
            q_rad: m.q_rad,
            qd_rad_s: m.qd_rad_s,
            stamp_ns: now_ns,
            // The servo's clock: the simulated time it has measured up to, µs.
            source_stamp: self.last_ns.unwrap_or(now_ns) / 1000,
            status: self.servo.status(),
        }
    }

    /// Steps servos and world up to `now_ns`, a servo period at a time.
    fn advance(&mut self, now_ns: u64) -> Result<(), ArmError> {
        let Some(last) = self.last_ns else {
            self.last_ns = Some(now_ns);
            let pose = self.true_tool_pose(0.0);
            if let Ok(mut w) = self.world.try_borrow_mut() {
                w.move_tool(now_ns, &pose);
            }
            return Ok(());
        };
        if now_ns < last {
            return Err(ArmError::TimeReversed);
        }
        let period = ((self.params.servo.max_substep_s * 1e9) as u64).max(1);
        let mut t = last;
        while t < now_ns {
            let next = (t + period).min(now_ns);
            if let (Some(wd), Some(cmd)) = (self.params.command_watchdog_ns, self.last_command_ns)
                && self.servo.status().powered
                && next.saturating_sub(cmd) > wd
            {
                self.servo.inject(ServoFault::DriveFault);
            }
            self.servo.step(
                &self.q_sp,
                &self.qd_ff,
                self.drive,
                (next - t) as f64 * 1e-9,
            );
            let pose = self.true_tool_pose((next - t) as f64 * 1e-9);
            if let Ok(mut w) = self.world.try_borrow_mut() {
                w.move_tool(next, &pose);
            }
            t = next;
        }
        self.last_ns = Some(now_ns);
        Ok(())
    }

    /// Applies a setpoint as a gated command does (the body of [`RobotBackend::command`]).
    fn apply(
        &mut self,
        now_ns: u64,
        q_rad: &Joints,
        qd_rad_s: &Joints,
        drive: DriveState,
        spindle: bool,
    ) -> Result<(), ArmError> {
        self.advance(now_ns)?;
        if matches!(self.link, Some((LinkFault::Down, _))) {
            return Ok(()); // the frame is sent and lost
        }
        let sent = Sent {
            at_ns: now_ns,
            q: *q_rad,
            qd: *qd_rad_s,
            drive,
            spindle,
        };
        self.sent_head = (self.sent_head + 1) % LAG_SLOTS;
        self.sent[self.sent_head] = Some(sent);
        let applied = match self.link {
            Some((
                LinkFault::Lag {
                    max_delay_ns,
                    until_ns,
                },
                since,
            )) if now_ns < until_ns => {
                let delay = (now_ns.saturating_sub(since) / 2).min(max_delay_ns.min(MAX_LAG_NS));
                self.delayed(now_ns.saturating_sub(delay))
                    .filter(|c| self.applied_at_ns.is_none_or(|t| c.at_ns > t))
            }
            // No lag (any more): the command arrives now.
            None
            | Some((LinkFault::Lag { .. } | LinkFault::Down | LinkFault::FrozenFeedback, _)) => {
                Some(sent)
            }
        };
        let Some(c) = applied else {
            return Ok(()); // nothing new has come through: the servo keeps what it had
        };
        self.applied_at_ns = Some(c.at_ns);
        self.q_sp = c.q;
        self.qd_ff = c.qd;
        self.drive = c.drive;
        self.last_command_ns = Some(now_ns);
        if let Ok(mut w) = self.world.try_borrow_mut() {
            w.set_spindle(c.spindle && c.drive == DriveState::Follow);
        }
        Ok(())
    }

    /// The newest command sent at or before `t_ns`.
    fn delayed(&self, t_ns: u64) -> Option<Sent> {
        (0..LAG_SLOTS)
            .filter_map(|k| self.sent[(self.sent_head + LAG_SLOTS - k) % LAG_SLOTS])
            .find(|c| c.at_ns <= t_ns)
    }

    fn read_at(&mut self, now_ns: u64) -> Result<JointFeedback, ArmError> {
        self.advance(now_ns)?;
        match self.link {
            Some((LinkFault::Down, since)) => {
                if now_ns.saturating_sub(since) > self.params.link_timeout_ns {
                    Err(ArmError::LinkTimeout)
                } else {
                    Ok(self.last_feedback)
                }
            }
            Some((LinkFault::FrozenFeedback, _)) => Ok(JointFeedback {
                stamp_ns: now_ns,
                ..self.last_feedback
            }),
            Some((LinkFault::Lag { .. }, _)) | None => {
                self.last_feedback = self.feedback(now_ns);
                Ok(self.last_feedback)
            }
        }
    }
}

impl<K: ToolKinematics> RobotBackend for SimArm<K> {
    type Error = ArmError;

    fn read(&mut self, now_ns: u64) -> Result<JointFeedback, ArmError> {
        self.read_at(now_ns)
    }

    fn command(&mut self, now_ns: u64, cmd: GatedCommand) -> Result<(), ArmError> {
        let (q, qd, drive) = (*cmd.q_rad(), *cmd.qd_rad_s(), cmd.drive());
        self.apply(now_ns, &q, &qd, drive, cmd.spindle_on())
    }
}

#[cfg(test)]
mod tests {
    use super::servo::tests::ideal;
    use super::*;
    use crate::cutting::{ForceParams, World};
    use nalgebra::{Isometry3, Translation3};

    /// A Cartesian gantry: q[0..3] are x, y, z of the burr, m.
    #[derive(Debug)]
    struct Gantry;
    impl ToolKinematics for Gantry {
        fn robot_from_tool(&self, q: &Joints) -> Isometry3<f64> {
            Isometry3::from_parts(Translation3::new(q[0], q[1], q[2]), Default::default())
        }
    }

    fn arm() -> SimArm<Gantry> {
        let world = World::new(3e-3, ForceParams::default()).into_shared();
        let params = SimArmParams {
            servo: ideal(),
            ..SimArmParams::default()
        };
        SimArm::new(params, [0.1, 0.0, 0.2, 0.0, 0.0, 0.0], Gantry, world)
    }

    #[test]
    fn backend_steps_the_world_and_reports_the_state() {
        let mut a = arm();
        let fb = a.read(0).unwrap();
        assert!(fb.status.brakes_engaged);
        let target = [0.15, 0.0, 0.2, 0.0, 0.0, 0.0];
        for n in 1..=500u64 {
            a.apply(
                n * 1_000_000,
                &target,
                &[0.0; JOINTS],
                DriveState::Follow,
                false,
            )
            .unwrap();
            a.read(n * 1_000_000).unwrap();
        }
        let fb = a.read(500_000_000).unwrap();
        assert!((fb.q_rad[0] - 0.15).abs() < 1e-6);
        assert!(fb.status.powered);
        assert_eq!(fb.stamp_ns, 500_000_000);
        {
            let w = a.world().borrow();
            assert!((w.robot_from_tool().unwrap().translation.x - 0.15).abs() < 1e-6);
            assert_eq!(
                w.steps(),
                501,
                "one world step per servo period, plus the first read"
            );
        }
        assert_eq!(a.read(1).unwrap_err(), ArmError::TimeReversed);
    }

    #[test]
    fn link_down_times_out_and_the_servo_watchdog_brakes() {
        let mut a = arm();
        let q = [0.1, 0.0, 0.2, 0.0, 0.0, 0.0];
        a.apply(1_000_000, &q, &[0.0; JOINTS], DriveState::Follow, false)
            .unwrap();
        a.read(2_000_000).unwrap();
        a.inject_link_fault(LinkFault::Down, 2_000_000);
        assert!(
            a.read(6_000_000).is_ok(),
            "within the link timeout: last state"
        );
        assert_eq!(a.read(8_000_000), Err(ArmError::LinkTimeout));
        a.apply(9_000_000, &q, &[0.0; JOINTS], DriveState::Follow, false)
            .unwrap();
        // Commands are lost: the servo's watchdog (50 ms) faults the drives.
        a.clear_link_fault();
        let fb = a.read(60_000_000).unwrap();
        assert!(fb.status.fault && fb.status.brakes_engaged);
    }

    #[test]
    fn frozen_feedback_repeats_the_old_state_and_its_source_stamp() {
        let mut a = arm();
        a.read(0).unwrap();
        let before = a.read(1_000_000).unwrap();
        assert_eq!(before.source_stamp, 1000, "the servo's clock, µs");
        a.inject_link_fault(LinkFault::FrozenFeedback, 1_000_000);
        for n in 2..=300u64 {
            a.apply(
                n * 1_000_000,
                &[0.2, 0.0, 0.2, 0.0, 0.0, 0.0],
                &[0.0; JOINTS],
                DriveState::Follow,
                false,
            )
            .unwrap();
        }
        let fb = a.read(300_000_000).unwrap();
        assert_eq!(fb.q_rad[0], 0.1);
        assert_eq!(fb.stamp_ns, 300_000_000);
        assert_eq!(fb.source_stamp, before.source_stamp, "repeated, so it ages");
        assert!(a.servo().truth().q_rad[0] > 0.15, "the arm itself moved");
        a.clear_link_fault();
        assert_eq!(a.read(301_000_000).unwrap().source_stamp, 301_000);
    }

    #[test]
    fn the_world_spindle_follows_the_command() {
        let mut a = arm();
        let q = [0.1, 0.0, 0.2, 0.0, 0.0, 0.0];
        a.apply(1_000_000, &q, &[0.0; JOINTS], DriveState::Follow, true)
            .unwrap();
        assert!(a.world().borrow().spindle_on());
        a.apply(2_000_000, &q, &[0.0; JOINTS], DriveState::Follow, false)
            .unwrap();
        assert!(!a.world().borrow().spindle_on());
        // Only while following.
        a.apply(3_000_000, &q, &[0.0; JOINTS], DriveState::Hold, true)
            .unwrap();
        assert!(!a.world().borrow().spindle_on());
    }

    #[test]
    fn a_lag_spike_delays_the_commands_ever_more_then_catches_up() {
        let mut a = arm();
        a.inject_link_fault(
            LinkFault::Lag {
                max_delay_ns: 30_000_000,
                until_ns: 100_000_000,
            },
            0,
        );
        let ramp = |n: u64| [0.1 + 1e-4 * n as f64, 0.0, 0.2, 0.0, 0.0, 0.0];
        let ff = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut applied = Vec::new();
        for n in 1..=99u64 {
            a.apply(n * 1_000_000, &ramp(n), &ff, DriveState::Follow, false)
                .unwrap();
            applied.push(a.q_sp[0]);
        }
        // At 40 ms the latency is 20 ms; from 60 ms on it is 30 ms; never going back.
        assert!((applied[39] - ramp(20)[0]).abs() < 1e-12, "{}", applied[39]);
        assert!((applied[98] - ramp(69)[0]).abs() < 1e-12, "{}", applied[98]);
        assert!(applied.windows(2).all(|w| w[1] >= w[0]));
        a.apply(100_000_000, &ramp(100), &ff, DriveState::Follow, false)
            .unwrap();
        assert!((a.q_sp[0] - ramp(100)[0]).abs() < 1e-12, "caught up");
    }
}
