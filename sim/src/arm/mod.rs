//! The simulated Puma 560: the joint-servo model ([`servo`]) and the robot backend over it
//! that the control loop drives with gated commands.
//!
//! [`SimArm`] implements [`RobotBackend`]: it accepts only [`GatedCommand`]s, steps the servos
//! in sub-steps of at most one servo period up to the time the loop passes in, turns the
//! joints into the burr pose through the injected [`ToolKinematics`], and moves the burr
//! through the shared [`World`](crate::cutting::World).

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
    /// Frames arrive, but the joint state in them stays as it is now (a frozen encoder board).
    FrozenFeedback,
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
}

impl Default for SimArmParams {
    fn default() -> Self {
        Self {
            servo: ServoParams::puma560(),
            link_timeout_ns: 5_000_000,
            command_watchdog_ns: Some(50_000_000),
            seed: None,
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
}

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
        };
        arm.last_feedback = arm.feedback(0);
        // Put the burr in the world at once, so the sensor feels the tool's weight (and can
        // be tared) before the loop's first read.
        let pose = arm.kin.robot_from_tool(&q0_rad);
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

    /// The burr pose of the true joint state.
    pub fn robot_from_tool(&self) -> nalgebra::Isometry3<f64> {
        self.kin.robot_from_tool(&self.servo.truth().q_rad)
    }

    fn feedback(&self, now_ns: u64) -> JointFeedback {
        let m = self.servo.measured();
        JointFeedback {
            q_rad: m.q_rad,
            qd_rad_s: m.qd_rad_s,
            stamp_ns: now_ns,
            status: self.servo.status(),
        }
    }

    /// Steps servos and world up to `now_ns`, a servo period at a time.
    fn advance(&mut self, now_ns: u64) -> Result<(), ArmError> {
        let Some(last) = self.last_ns else {
            self.last_ns = Some(now_ns);
            if let Ok(mut w) = self.world.try_borrow_mut() {
                w.move_tool(now_ns, &self.kin.robot_from_tool(&self.servo.truth().q_rad));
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
            let pose = self.kin.robot_from_tool(&self.servo.truth().q_rad);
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
    ) -> Result<(), ArmError> {
        self.advance(now_ns)?;
        if matches!(self.link, Some((LinkFault::Down, _))) {
            return Ok(()); // the frame is sent and lost
        }
        self.q_sp = *q_rad;
        self.qd_ff = *qd_rad_s;
        self.drive = drive;
        self.last_command_ns = Some(now_ns);
        Ok(())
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
                status: self.servo.status(),
                ..self.last_feedback
            }),
            None => {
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
        self.apply(now_ns, &q, &qd, drive)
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
            a.apply(n * 1_000_000, &target, &[0.0; JOINTS], DriveState::Follow)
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
        a.apply(1_000_000, &q, &[0.0; JOINTS], DriveState::Follow)
            .unwrap();
        a.read(2_000_000).unwrap();
        a.inject_link_fault(LinkFault::Down, 2_000_000);
        assert!(
            a.read(6_000_000).is_ok(),
            "within the link timeout: last state"
        );
        assert_eq!(a.read(8_000_000), Err(ArmError::LinkTimeout));
        a.apply(9_000_000, &q, &[0.0; JOINTS], DriveState::Follow)
            .unwrap();
        // Commands are lost: the servo's watchdog (50 ms) faults the drives.
        a.clear_link_fault();
        let fb = a.read(60_000_000).unwrap();
        assert!(fb.status.fault && fb.status.brakes_engaged);
    }

    #[test]
    fn frozen_feedback_keeps_the_old_state_with_fresh_stamps() {
        let mut a = arm();
        a.read(0).unwrap();
        a.inject_link_fault(LinkFault::FrozenFeedback, 0);
        for n in 1..=300u64 {
            a.apply(
                n * 1_000_000,
                &[0.2, 0.0, 0.2, 0.0, 0.0, 0.0],
                &[0.0; JOINTS],
                DriveState::Follow,
            )
            .unwrap();
        }
        let fb = a.read(300_000_000).unwrap();
        assert_eq!(fb.q_rad[0], 0.1);
        assert_eq!(fb.stamp_ns, 300_000_000);
        assert!(a.servo().truth().q_rad[0] > 0.15, "the arm itself moved");
    }
}
