//! Why the gate scaled or stopped: reason codes, sets of them, and the stop categories.
//!
//! Every decision names its reasons with a [`Reason`], whose [`Reason::code`] is a stable
//! lower-case string for logs and JSON (a public contract: codes are never renamed, only
//! added). A [`ReasonSet`] holds every reason active in one cycle as a bit set.

use core::fmt;

/// A protective stop category, after IEC 60204-1 §9.2.2 (as ISO 10218-1 uses them).
///
/// Ordered by severity: `Cat2 < Cat1 < Cat0`, so `max` gives the more severe one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum StopCategory {
    /// Controlled stop, drive power kept, then a monitored hold.
    Cat2,
    /// Controlled stop, then drive power off (brakes).
    Cat1,
    /// Drive power off at once (brakes).
    Cat0,
}

impl StopCategory {
    /// Stable code for logs and JSON: `"cat0"`, `"cat1"`, `"cat2"`.
    pub fn code(self) -> &'static str {
        match self {
            StopCategory::Cat0 => "cat0",
            StopCategory::Cat1 => "cat1",
            StopCategory::Cat2 => "cat2",
        }
    }
}

impl fmt::Display for StopCategory {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.code())
    }
}

macro_rules! reasons {
    ($( $(#[$doc:meta])* $name:ident = $code:literal, $cat:ident, $scalable:literal; )*) => {
        /// One reason the gate scaled or stopped the motion.
        ///
        /// Declaration order is report priority: when several reasons trip in the same cycle,
        /// the earliest one is reported as the first. The category a reason stops with is
        /// [`Reason::stop_category`] (the e-stop's is configurable, see
        /// [`crate::StopConfig::estop_category`]).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[non_exhaustive]
        #[repr(u8)]
        pub enum Reason {
            $( $(#[$doc])* $name, )*
        }

        impl Reason {
            /// Every reason, in priority order.
            pub const ALL: &'static [Reason] = &[ $( Reason::$name, )* ];

            /// Stable lower-case code for logs and JSON.
            pub fn code(self) -> &'static str {
                match self { $( Reason::$name => $code, )* }
            }

            /// The stop category this reason trips when it stops the motion (the gate maps
            /// [`Reason::EStop`] to the configured e-stop category instead).
            pub fn stop_category(self) -> StopCategory {
                match self { $( Reason::$name => StopCategory::$cat, )* }
            }

            /// True when the gate first tries to slow the motion down for this reason, and
            /// stops only when slowing down cannot satisfy the limit.
            pub fn is_scalable(self) -> bool {
                match self { $( Reason::$name => $scalable, )* }
            }

            /// The reason with this code, if any.
            pub fn from_code(code: &str) -> Option<Reason> {
                match code { $( $code => Some(Reason::$name), )* _ => None }
            }
        }
    };
}

reasons! {
    /// The emergency stop is pressed.
    EStop = "estop", Cat0, false;
    /// The gate has not been reset since start-up (drives stay off until a valid measurement
    /// and an explicit reset).
    StartUp = "startup", Cat0, false;
    /// Measured joints deviate from the released command by more than the tracking limit
    /// (collision, drive fault, or motion during a monitored hold).
    TrackingError = "tracking_error", Cat0, false;
    /// `dt_s` is NaN or infinite.
    NonFiniteTime = "nonfinite_time", Cat1, false;
    /// The requested setpoint or its feed-forward holds a NaN or an infinity.
    NonFiniteSetpoint = "nonfinite_setpoint", Cat1, false;
    /// The measured joints hold a NaN or an infinity.
    NonFiniteMeasurement = "nonfinite_measurement", Cat1, false;
    /// The wrench holds a NaN or an infinity.
    NonFiniteWrench = "nonfinite_wrench", Cat1, false;
    /// A present registration holds a NaN or an infinity.
    NonFiniteRegistration = "nonfinite_registration", Cat1, false;
    /// The cut constraint holds a NaN or an infinity.
    NonFiniteConstraint = "nonfinite_constraint", Cat1, false;
    /// The kinematics returned a non-finite pose for a finite setpoint.
    KinematicsFault = "kinematics_fault", Cat1, false;
    /// `dt_s` outside the configured range, or cycle/time not increasing.
    TimingInvalid = "timing_invalid", Cat1, false;
    /// The joint measurement is older than allowed.
    MeasurementStale = "measurement_stale", Cat1, false;
    /// Too many control-loop overruns in a row.
    OverrunStreak = "overrun_streak", Cat1, false;
    /// The run is ending (the operator's quit, SIGINT or SIGTERM, the end of a timed run): a
    /// controlled stop, then the drives off; reset is refused while it stands.
    Shutdown = "shutdown", Cat1, false;
    /// Motion requested while the enabling device is not held.
    EnablingReleased = "enabling_released", Cat2, false;
    /// The force/torque data is older than allowed.
    WrenchStale = "wrench_stale", Cat2, false;
    /// Motion requested before the force sensor bias was taken ([`crate::Gate::tare`]).
    NotTared = "wrench_not_tared", Cat2, false;
    /// Contact force or torque above the collision threshold during an automatic rapid move.
    Collision = "collision", Cat2, false;
    /// Cutting force or torque above the cutting stop limit.
    CuttingOverload = "cutting_overload", Cat2, false;
    /// Force or torque spike above the hand-guiding limit during jog.
    JogForceSpike = "jog_force_spike", Cat2, false;
    /// A context that needs a registration has none.
    RegistrationMissing = "registration_missing", Cat2, false;
    /// The registration is older than allowed.
    RegistrationStale = "registration_stale", Cat2, false;
    /// The registration publisher is not alive (as judged by its supervisor).
    RegistrationPublisherLost = "registration_publisher_lost", Cat2, false;
    /// `robot_from_ct` is not a rigid transform.
    RegistrationNotRigid = "registration_not_rigid", Cat2, false;
    /// RMS, weakest-constraint figure or predicted TRE outside the configured limits.
    RegistrationQuality = "registration_quality", Cat2, false;
    /// The registration changed since the cut started, or the constraint was built from another.
    RegistrationSuperseded = "registration_superseded", Cat2, false;
    /// The cut constraint is malformed (normal or basis not orthonormal, polygon too small).
    ConstraintInvalid = "constraint_invalid", Cat2, false;
    /// The requested setpoint jumps (a step far beyond the velocity limit: a discontinuity).
    SetpointJump = "setpoint_jump", Cat2, false;
    /// A joint outside its limits (the released setpoint outside the margin, or the measured
    /// position outside the hard limits).
    JointPositionLimit = "joint_position_limit", Cat2, false;
    /// The burr centre leaves the workspace box.
    WorkspaceBox = "workspace_box", Cat2, false;
    /// The burr enters a keep-out zone.
    KeepOutZone = "keep_out_zone", Cat2, false;
    /// The burr penetrates beyond the resection plane by more than the tolerance.
    CutPlane = "cut_plane", Cat2, false;
    /// The burr leaves the prism over the cut's boundary polygon by more than the tolerance.
    CutBoundary = "cut_boundary", Cat2, false;
    /// A joint velocity (step or feed-forward) above its limit.
    JointVelocityLimit = "joint_velocity_limit", Cat2, true;
    /// A joint acceleration above its limit.
    JointAccelerationLimit = "joint_acceleration_limit", Cat2, true;
    /// Burr-centre or wrist speed above the context's limit.
    TcpSpeedLimit = "tcp_speed_limit", Cat2, true;
    /// A stop from the candidate would carry the burr across a geometric limit.
    BrakingDistance = "braking_distance", Cat2, true;
    /// Cutting force in the slow-down band: feed reduced.
    CuttingForceHigh = "cutting_force_high", Cat2, true;
    /// The measured burr (forward kinematics of the measured joints) is beyond the cut plane
    /// or outside the prism by more than the measured tolerance.
    MeasuredBeyondConstraint = "measured_beyond_constraint", Cat0, false;
    /// The measured burr is outside the workspace box or inside a keep-out zone by more than
    /// the measured tolerance.
    MeasuredOutsideLimits = "measured_outside_limits", Cat0, false;
    /// The measured burr is inside a bone's volume, outside its planned cuts, by more than the
    /// measured tolerance.
    MeasuredInBone = "measured_in_bone", Cat0, false;
    /// A measured joint speed above its limit plus the measurement margin (a runaway).
    MeasuredJointVelocity = "measured_joint_velocity", Cat0, false;
    /// The released burr would enter a bone's volume outside its planned cuts.
    BoneVolume = "bone_volume", Cat2, false;
    /// An automatic move through material without its active constraint (fail closed).
    ConstraintMissing = "constraint_missing", Cat2, false;
    /// The bone moved since it was registered by more than the bone-motion threshold at the
    /// burr or at the bone's reference (or the monitor's reading is not finite). Category 1:
    /// the path-preserving ramp, then the drives off — the brakes hold the arm still from the
    /// end of the ramp, where a powered hold settles back over tens of milliseconds, and keep
    /// it there while the bone is registered again (minutes).
    BoneMotion = "bone_motion", Cat1, false;
    /// The bone-motion monitor's reading is older than allowed (a dropout, a lost link).
    BoneMotionMonitorStale = "bone_motion_monitor_stale", Cat2, false;
    /// The configuration requires a bone-motion monitor and none watches the bone.
    BoneMotionMonitorMissing = "bone_motion_monitor_missing", Cat2, false;
}

impl Reason {
    fn bit(self) -> u64 {
        1u64 << (self as u8)
    }
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.code())
    }
}

/// A set of [`Reason`]s, one bit each (bit = declaration index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ReasonSet(u64);

impl ReasonSet {
    /// The empty set.
    pub const EMPTY: ReasonSet = ReasonSet(0);

    /// Adds a reason.
    pub fn insert(&mut self, r: Reason) {
        self.0 |= r.bit();
    }

    /// Adds a reason when `cond` holds.
    pub fn insert_if(&mut self, cond: bool, r: Reason) {
        if cond {
            self.insert(r);
        }
    }

    /// True when the set holds `r`.
    pub fn contains(self, r: Reason) -> bool {
        self.0 & r.bit() != 0
    }

    /// True when the set holds no reason.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Number of reasons in the set.
    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }

    /// Both sets together.
    pub fn union(self, other: ReasonSet) -> ReasonSet {
        ReasonSet(self.0 | other.0)
    }

    /// The reasons that are not scalable (those that only ever stop).
    pub fn non_scalable(self) -> ReasonSet {
        let mut out = ReasonSet::EMPTY;
        for r in self.iter() {
            out.insert_if(!r.is_scalable(), r);
        }
        out
    }

    /// The highest-priority reason in the set (earliest in declaration order).
    pub fn first(self) -> Option<Reason> {
        self.iter().next()
    }

    /// The raw bits (bit `i` = `Reason::ALL[i]`), for compact logs.
    pub fn bits(self) -> u64 {
        self.0
    }

    /// The reasons, in priority order.
    pub fn iter(self) -> impl Iterator<Item = Reason> {
        Reason::ALL
            .iter()
            .copied()
            .filter(move |r| self.contains(*r))
    }
}

impl FromIterator<Reason> for ReasonSet {
    fn from_iter<I: IntoIterator<Item = Reason>>(iter: I) -> Self {
        let mut s = ReasonSet::EMPTY;
        for r in iter {
            s.insert(r);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_unique_snake_case_and_round_trip() {
        for (i, a) in Reason::ALL.iter().enumerate() {
            assert_eq!(*a as usize, i, "declaration index");
            assert!(a.code().chars().all(|c| c.is_ascii_lowercase() || c == '_'));
            assert_eq!(Reason::from_code(a.code()), Some(*a));
            for b in &Reason::ALL[i + 1..] {
                assert_ne!(a.code(), b.code());
            }
        }
        assert!(Reason::ALL.len() <= 64, "ReasonSet is a u64");
        assert_eq!(Reason::from_code("no_such_reason"), None);
    }

    #[test]
    fn set_reports_priority_order() {
        let mut s = ReasonSet::EMPTY;
        assert!(s.is_empty() && s.first().is_none());
        s.insert(Reason::TcpSpeedLimit);
        s.insert(Reason::CutPlane);
        s.insert(Reason::TcpSpeedLimit);
        assert_eq!(s.len(), 2);
        assert_eq!(s.first(), Some(Reason::CutPlane));
        assert!(s.contains(Reason::TcpSpeedLimit) && !s.contains(Reason::EStop));
        assert_eq!(s.non_scalable(), [Reason::CutPlane].into_iter().collect());
        let v: heapless::Vec<Reason, 4> = s.iter().collect();
        assert_eq!(&v[..], &[Reason::CutPlane, Reason::TcpSpeedLimit]);
    }

    #[test]
    fn categories_order_by_severity() {
        assert!(StopCategory::Cat0 > StopCategory::Cat1);
        assert!(StopCategory::Cat1 > StopCategory::Cat2);
        assert_eq!(
            StopCategory::Cat2.max(StopCategory::Cat0),
            StopCategory::Cat0
        );
        assert_eq!(Reason::EStop.stop_category(), StopCategory::Cat0);
        assert_eq!(Reason::OverrunStreak.stop_category(), StopCategory::Cat1);
        assert!(Reason::TcpSpeedLimit.is_scalable() && !Reason::CutPlane.is_scalable());
    }
}
