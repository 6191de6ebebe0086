//! The jog's joint step: the admittance law's IK target made into a step the gate releases
//! ([`shape_jog_step`]), and the episodes of the jog slowing itself before a wall
//! ([`JogWallEpisodes`], logged once each as `jog_wall_limited`).
//!
//! Pure and allocation-free; the property test below holds the shaping to its bounds.

use safety::{JointLimits, Joints, WallKind};

/// A wall that has not shaped the jog for this long starts a new `jog_wall_limited` episode.
pub(super) const JOG_WALL_EPISODE_GAP_NS: u64 = 500_000_000;

/// Share of a joint's acceleration limit a jog step may use (the gate's own check has the
/// rest as margin).
pub(super) const JOG_JOINT_ACCELERATION_SHARE: f64 = 0.9;
/// Share of a joint's velocity limit a jog step may use (so that rounding does not make the
/// gate scale a step that is at the limit).
pub(super) const JOG_JOINT_VELOCITY_SHARE: f64 = 0.999;

/// The jog's IK target `q_target` as a step the gate can release: a joint velocity within the
/// velocity limits (scaled down together) that changes from the released `v_prev` (over a step
/// of `prev_dt_s`) by at most what the acceleration limits allow between the two steps'
/// midpoints, `(dt_s + prev_dt_s) / 2` (the change scaled down together), and that velocity as
/// the feed-forward.
///
/// The jog limits the burr's Cartesian acceleration, but the Jacobian can turn that into more
/// joint acceleration than a joint has (a wrist joint turning twice as fast as the tool): the
/// gate stops a request that would decelerate a joint beyond its limit, so without shaping
/// letting go of the tool would end in a protective stop. The feed-forward matters as much:
/// without it the servos lag by qd/kp, and a stop's braking ramp, which feeds its velocity
/// forward, would add that lag to the arm's speed. Both velocity sets are convex, so the result
/// respects the velocity limits too (when `v_prev` does); allocation-free.
pub(crate) fn shape_jog_step(
    q_target: &Joints,
    q_released: &Joints,
    v_prev: &Joints,
    dt_s: f64,
    prev_dt_s: f64,
    lim: &JointLimits,
) -> (Joints, Joints) {
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return (*q_target, [0.0; 6]);
    }
    let mut v: Joints = core::array::from_fn(|j| (q_target[j] - q_released[j]) / dt_s);
    let mut f = 1.0f64;
    for (j, vj) in v.iter().enumerate() {
        let v_max = lim.max_velocity_rad_s[j] * JOG_JOINT_VELOCITY_SHARE;
        if vj.abs() > v_max {
            f = f.min(v_max / vj.abs());
        }
    }
    let span = 0.5 * (dt_s + if prev_dt_s > 0.0 { prev_dt_s } else { dt_s });
    let mut k = 1.0f64;
    for j in 0..6 {
        v[j] *= f;
        let dv = (v[j] - v_prev[j]).abs();
        let a_dt = lim.max_acceleration_rad_s2[j] * JOG_JOINT_ACCELERATION_SHARE * span;
        if dv > a_dt {
            k = k.min(a_dt / dv);
        }
    }
    let mut q = *q_released;
    for j in 0..6 {
        v[j] = v_prev[j] + k * (v[j] - v_prev[j]);
        q[j] += v[j] * dt_s;
    }
    (q, v)
}

/// The episodes of the jog slowing itself before a wall: one starts when another wall takes
/// over, or when the same wall comes back after [`JOG_WALL_EPISODE_GAP_NS`] without acting.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct JogWallEpisodes {
    /// The last wall that shaped a jog step's approach, and when (loop time, ns).
    last: Option<(WallKind, u64)>,
}

impl JogWallEpisodes {
    /// `wall` shaped this step at `now_ns`; true when that starts a new episode (log it).
    pub fn limited_by(&mut self, wall: WallKind, now_ns: u64) -> bool {
        let new = self.last.is_none_or(|(last, t)| {
            last != wall || now_ns.saturating_sub(t) > JOG_WALL_EPISODE_GAP_NS
        });
        self.last = Some((wall, now_ns));
        new
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The gate's joint limits at 1 kHz, as `ControllerConfig::new` makes them for the Puma.
    fn limits() -> JointLimits {
        let arm = crate::kinematics::Puma560::corke();
        JointLimits {
            margin_rad: super::super::GATE_JOINT_MARGIN_RAD,
            ..super::super::gated_limits(&arm)
        }
    }

    #[test]
    fn a_step_within_the_limits_is_the_target_itself_with_its_velocity() {
        let lim = limits();
        let q0 = [0.1; 6];
        let v = [0.01; 6];
        let target: Joints = core::array::from_fn(|j| q0[j] + v[j] * 1e-3);
        let (q, qd) = shape_jog_step(&target, &q0, &v, 1e-3, 1e-3, &lim);
        for j in 0..6 {
            assert!((q[j] - target[j]).abs() < 1e-15, "joint {j}");
            assert!((qd[j] - v[j]).abs() < 1e-9, "joint {j}");
        }
    }

    #[test]
    fn a_bad_dt_holds_the_target_without_feed_forward() {
        let lim = limits();
        for dt in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
            let (q, qd) = shape_jog_step(&[0.2; 6], &[0.1; 6], &[0.3; 6], dt, 1e-3, &lim);
            assert_eq!((q, qd), ([0.2; 6], [0.0; 6]), "dt {dt}");
        }
    }

    #[test]
    fn letting_go_at_speed_decelerates_within_the_acceleration_limit() {
        let lim = limits();
        let q0 = [0.0; 6];
        let v_prev = [0.4; 6];
        // The target says stop at once: the step brakes at the shaping's share of the limit.
        let (q, v) = shape_jog_step(&q0, &q0, &v_prev, 1e-3, 1e-3, &lim);
        for j in 0..6 {
            let a_max = lim.max_acceleration_rad_s2[j] * JOG_JOINT_ACCELERATION_SHARE * 1e-3;
            assert!((v_prev[j] - v[j]) <= a_max + 1e-12, "joint {j}");
            assert!(v[j] > 0.0, "joint {j} still moves: a ramp, not a jump");
            assert!((q[j] - v[j] * 1e-3).abs() < 1e-15);
        }
    }

    #[test]
    fn a_wall_is_logged_once_per_episode() {
        let mut e = JogWallEpisodes::default();
        assert!(e.limited_by(WallKind::Workspace, 0));
        assert!(!e.limited_by(WallKind::Workspace, 1_000_000));
        assert!(
            !e.limited_by(WallKind::Workspace, 1_000_000 + JOG_WALL_EPISODE_GAP_NS),
            "a gap of exactly the limit continues the episode"
        );
        assert!(
            e.limited_by(WallKind::KeepOut, 2_000_000_000),
            "another wall"
        );
        assert!(e.limited_by(WallKind::Workspace, 2_000_000_001));
        assert!(
            e.limited_by(WallKind::Workspace, 3_000_000_000),
            "after a gap"
        );
    }

    fn joints(range: f64) -> impl Strategy<Value = Joints> {
        proptest::array::uniform6(-range..range)
    }

    proptest! {
        /// Whatever the IK target (up to a radian away in a step) and the previous velocity
        /// (within the shaping's velocity bound), the step's velocity stays within
        /// `JOG_JOINT_VELOCITY_SHARE` of each joint's velocity limit, changes by at most
        /// `JOG_JOINT_ACCELERATION_SHARE` of each joint's acceleration limit times the span
        /// between the steps' midpoints, and is the step it feeds forward.
        #[test]
        fn the_shaped_step_keeps_speed_and_acceleration_within_their_bounds(
            target in joints(1.0),
            q0 in joints(1.0),
            v_share in proptest::array::uniform6(-1.0f64..1.0),
            dt in 0.5e-3f64..10e-3,
            prev_dt in 0.0f64..10e-3,
        ) {
            let lim = limits();
            let v_prev: Joints = core::array::from_fn(|j| {
                v_share[j] * lim.max_velocity_rad_s[j] * JOG_JOINT_VELOCITY_SHARE
            });
            let (q, v) = shape_jog_step(&target, &q0, &v_prev, dt, prev_dt, &lim);
            let span = 0.5 * (dt + if prev_dt > 0.0 { prev_dt } else { dt });
            for j in 0..6 {
                let v_max = lim.max_velocity_rad_s[j] * JOG_JOINT_VELOCITY_SHARE;
                let a_max = lim.max_acceleration_rad_s2[j] * JOG_JOINT_ACCELERATION_SHARE;
                prop_assert!(v[j].abs() <= v_max * (1.0 + 1e-12), "joint {} speed {}", j, v[j]);
                let dv = (v[j] - v_prev[j]).abs();
                prop_assert!(dv <= a_max * span * (1.0 + 1e-9) + 1e-15, "joint {} dv {}", j, dv);
                prop_assert!(((q[j] - q0[j]) - v[j] * dt).abs() <= 1e-12, "joint {} step", j);
            }
        }

        /// The shaping only ever shortens the step: toward the target, never past it, when the
        /// arm was at rest.
        #[test]
        fn from_rest_the_step_goes_toward_the_target_and_never_past_it(
            target in joints(1.0),
            q0 in joints(1.0),
            dt in 0.5e-3f64..10e-3,
        ) {
            let (q, _) = shape_jog_step(&target, &q0, &[0.0; 6], dt, dt, &limits());
            for j in 0..6 {
                let (want, got) = (target[j] - q0[j], q[j] - q0[j]);
                prop_assert!(got * want >= 0.0 && got.abs() <= want.abs() + 1e-15, "joint {}", j);
            }
        }
    }
}
