//! What the loop hands the gate each cycle: one plain `Copy` struct.

use nalgebra::{Isometry3, Matrix4};

use crate::constraint::CutConstraint;
use crate::types::{Joints, Wrench};
use crate::volume::{BoneVolume, MAX_BONES};

/// Constraint mode of force-guided jog.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JogMode<'a> {
    /// Translation and rotation (about the burr centre).
    Free,
    /// Translation only; the orientation is held.
    TranslationOnly,
    /// Translation only, confined to the removable side of the resection plane and the prism
    /// over its boundary (the Acrobot way). Needs a valid registration.
    InPlane(&'a CutConstraint),
}

/// What the arm is doing this cycle, as the loop's state machine says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionContext<'a> {
    /// No motion requested: the gate holds the last released position (braking to it first
    /// if the arm was still moving). The requested setpoint is ignored.
    Idle,
    /// An automatic move that does not cut (approach, retract, between planes).
    Rapid,
    /// Automatic milling under the active constraint.
    Cutting(&'a CutConstraint),
    /// An automatic move through material whose active constraint the loop does not have (a
    /// plan or loop fault): the gate stops (`constraint_missing`) — it never treats such a
    /// move as a rapid.
    CuttingUnconstrained,
    /// Force-guided jog.
    Jog(JogMode<'a>),
}

impl<'a> MotionContext<'a> {
    /// True for every context but `Idle`.
    pub fn is_motion(&self) -> bool {
        !matches!(self, MotionContext::Idle)
    }

    /// True for jog.
    pub fn is_jog(&self) -> bool {
        matches!(self, MotionContext::Jog(_))
    }

    /// True when the context needs a valid registration: automatic moves and in-plane jog.
    pub fn needs_registration(&self) -> bool {
        matches!(
            self,
            MotionContext::Rapid
                | MotionContext::Cutting(_)
                | MotionContext::CuttingUnconstrained
                | MotionContext::Jog(JogMode::InPlane(_))
        )
    }

    /// True where the burr may cut (the spindle may run): automatic cutting and in-plane jog,
    /// the contexts under an active constraint.
    pub fn allows_cutting(&self) -> bool {
        matches!(
            self,
            MotionContext::Cutting(_) | MotionContext::Jog(JogMode::InPlane(_))
        )
    }

    /// The active cut constraint, if any.
    pub fn constraint(&self) -> Option<&'a CutConstraint> {
        match *self {
            MotionContext::Cutting(c) | MotionContext::Jog(JogMode::InPlane(c)) => Some(c),
            MotionContext::Idle
            | MotionContext::Rapid
            | MotionContext::CuttingUnconstrained
            | MotionContext::Jog(JogMode::Free | JogMode::TranslationOnly) => None,
        }
    }

    /// Stable code for logs: `idle`, `rapid`, `cutting`, `cutting_unconstrained`,
    /// `jog_free`, `jog_translation`, `jog_in_plane`.
    pub fn code(&self) -> &'static str {
        match self {
            MotionContext::Idle => "idle",
            MotionContext::Rapid => "rapid",
            MotionContext::Cutting(_) => "cutting",
            MotionContext::CuttingUnconstrained => "cutting_unconstrained",
            MotionContext::Jog(JogMode::Free) => "jog_free",
            MotionContext::Jog(JogMode::TranslationOnly) => "jog_translation",
            MotionContext::Jog(JogMode::InPlane(_)) => "jog_in_plane",
        }
    }
}

/// The newest registration as the loop holds it. The gate decides whether it is valid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationStatus {
    /// A registration was received (the other fields are ignored when false).
    pub present: bool,
    /// Cycles since its last message or heartbeat.
    pub age_cycles: u32,
    /// The supervisor thread judges the publisher alive (heartbeats arriving).
    pub publisher_alive: bool,
    /// Identity of the registration (a digest of its content: equal for the same result from
    /// any publisher, different for any other result).
    pub id: u64,
    /// Which bone it registers (an index below [`crate::volume::MAX_BONES`]; the controller:
    /// 0 femur, 1 tibia): the gate holds one registration per bone through the job, so moving
    /// on to the next bone is not a superseded registration.
    pub bone: u8,
    /// `robot_from_ct` as received, homogeneous 4×4 (m).
    pub robot_from_ct: Matrix4<f64>,
    /// RMS residual, m.
    pub rms_m: f64,
    /// Weakest-constraint figure, 0..1 (smallest over largest eigenvalue of the constraint
    /// matrix).
    pub weakest_constraint: f64,
    /// Largest predicted target registration error, m.
    pub predicted_tre_m: f64,
}

impl RegistrationStatus {
    /// No registration.
    pub fn absent() -> Self {
        RegistrationStatus {
            present: false,
            age_cycles: 0,
            publisher_alive: false,
            id: 0,
            bone: 0,
            robot_from_ct: Matrix4::identity(),
            rms_m: 0.0,
            weakest_constraint: 0.0,
            predicted_tre_m: 0.0,
        }
    }

    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        self.robot_from_ct.iter().all(|v| v.is_finite())
            && self.rms_m.is_finite()
            && self.weakest_constraint.is_finite()
            && self.predicted_tre_m.is_finite()
    }
}

/// The bone-motion monitor's newest reading of one bone, as the loop holds it: how far the
/// bone moved since it was registered (a reference fixed to the bone, read by a tracker or a
/// mechanical linkage, zeroed when its registration was taken into use). The gate decides
/// whether the bone is where the registration says (docs/bone-motion.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneMotionStatus {
    /// A monitor watches this bone. When false the gate checks nothing of it, unless
    /// [`crate::BoneMotionLimits::required`].
    pub fitted: bool,
    /// Cycles since the monitor's last sample (`u32::MAX`: none yet, or the monitor is lost).
    pub age_cycles: u32,
    /// The bone's displacement since it was registered, robot frame: a point of the bone that
    /// was at `p` is now at `moved_from_registered * p`.
    pub moved_from_registered: Isometry3<f64>,
}

impl BoneMotionStatus {
    /// No monitor on this bone.
    pub fn not_fitted() -> BoneMotionStatus {
        BoneMotionStatus {
            fitted: false,
            age_cycles: u32::MAX,
            moved_from_registered: Isometry3::identity(),
        }
    }

    /// A fitted monitor's fresh reading of a bone that did not move.
    pub fn still() -> BoneMotionStatus {
        BoneMotionStatus {
            fitted: true,
            age_cycles: 0,
            moved_from_registered: Isometry3::identity(),
        }
    }

    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        self.moved_from_registered
            .translation
            .vector
            .iter()
            .chain(self.moved_from_registered.rotation.coords.iter())
            .all(|v| v.is_finite())
    }

    /// How far the bone point at `p_robot` moved, m.
    pub fn displacement_at_m(&self, p_robot: &nalgebra::Vector3<f64>) -> f64 {
        let p = nalgebra::Point3::from(*p_robot);
        (self.moved_from_registered * p - p).norm()
    }
}

/// Everything the gate needs for one decision, filled by the loop each cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateInput<'a> {
    /// Control cycle number; must increase from call to call.
    pub cycle: u64,
    /// Loop clock, ns; must not decrease.
    pub now_ns: u64,
    /// Time since the previous cycle, s (within the configured range).
    pub dt_s: f64,
    /// What the arm is doing.
    pub context: MotionContext<'a>,
    /// Requested joint setpoint, rad (ignored in `Idle`).
    pub q_request_rad: Joints,
    /// Requested joint velocity feed-forward, rad/s.
    pub qd_request_rad_s: Joints,
    /// Newest measured joint positions, rad.
    pub q_measured_rad: Joints,
    /// Newest measured joint velocities, rad/s.
    pub qd_measured_rad_s: Joints,
    /// Age of the measurement, cycles: since the last state whose source stamp (the servo's
    /// own clock or counter) advanced, so that a state repeated unchanged ages (0 = a new
    /// measurement this cycle).
    pub measured_age_cycles: u32,
    /// Newest force/torque sample, sensor frame, as read (the gate removes bias and weight).
    pub wrench_sensor: Wrench,
    /// Age of the sample, cycles.
    pub wrench_age_cycles: u32,
    /// The newest registration.
    pub registration: RegistrationStatus,
    /// The bones' volumes in the robot frame, placed by their registrations, with their
    /// planned cuts excepted (`None`: no bone known). The burr is kept out of them in every
    /// motion context.
    pub bone_volumes: [Option<&'a BoneVolume>; MAX_BONES],
    /// The bone-motion monitor's reading per bone (index as [`RegistrationStatus::bone`]);
    /// the gate checks the one of the registration's bone in the contexts that need a
    /// registration ([`BoneMotionStatus::not_fitted()`] where no monitor watches it).
    pub bone_motion: [BoneMotionStatus; MAX_BONES],
    /// Control-loop overruns in a row, up to and including the last cycle.
    pub overrun_streak: u32,
    /// The enabling device is held (in its middle position).
    pub enabling_held: bool,
    /// The emergency stop is pressed.
    pub estop_pressed: bool,
    /// The run is ending (quit, SIGINT/SIGTERM): stop with category 1 and keep the drives
    /// off ([`crate::Reason::Shutdown`]).
    pub shutdown: bool,
}
