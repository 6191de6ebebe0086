//! A joint-space move between two configurations, all joints synchronised on one trapezoid
//! and within their velocity and acceleration limits: how the arm gets to a trajectory's
//! start joints before the Cartesian motion begins. Sampling allocates nothing.

use safety::Joints;

use super::Trapezoid;
use kinematics::JointLimits;

/// A synchronised point-to-point joint move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointMove {
    from: Joints,
    to: Joints,
    profile: Option<Trapezoid>,
}

impl JointMove {
    /// From `from` to `to` using at most `fraction` (0…1] of each joint's limits.
    pub fn new(from: &Joints, to: &Joints, limits: &JointLimits, fraction: f64) -> Self {
        let f = fraction.clamp(1e-3, 1.0);
        let mut v = f64::INFINITY;
        let mut a = f64::INFINITY;
        for j in 0..6 {
            let d = (to[j] - from[j]).abs();
            if d > 1e-12 {
                v = v.min(f * limits.max_velocity_rad_s[j] / d);
                a = a.min(f * limits.max_acceleration_rad_s2[j] / d);
            }
        }
        let profile = v.is_finite().then(|| Trapezoid::new(v, a));
        JointMove {
            from: *from,
            to: *to,
            profile,
        }
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.profile.map_or(0.0, |p| p.duration())
    }

    /// Joint positions (rad) and velocities (rad/s) at time `t` (clamped).
    pub fn sample(&self, t: f64) -> (Joints, Joints) {
        let (u, ud) = match self.profile {
            Some(p) if t.is_finite() => p.at(t),
            Some(_) => (0.0, 0.0),
            None => (1.0, 0.0),
        };
        let q = core::array::from_fn(|j| self.from[j] + (self.to[j] - self.from[j]) * u);
        let qd = core::array::from_fn(|j| (self.to[j] - self.from[j]) * ud);
        (q, qd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_hold_and_it_arrives() {
        let l = kinematics::puma560_limits();
        let a = [0.0, 0.5, -2.0, 0.0, 0.5, 0.0];
        let b = [1.0, 1.0, -2.5, 1.5, -0.5, 3.0];
        let m = JointMove::new(&a, &b, &l, 0.8);
        let d = m.duration_s();
        let (q_end, qd_end) = m.sample(d);
        for j in 0..6 {
            assert!((q_end[j] - b[j]).abs() < 1e-12 && qd_end[j].abs() < 1e-12);
        }
        let dt = 1e-3;
        let mut prev = m.sample(0.0).1;
        let mut t = 0.0;
        while t < d {
            t += dt;
            let (_, qd) = m.sample(t);
            for j in 0..6 {
                assert!(qd[j].abs() <= 0.8 * l.max_velocity_rad_s[j] + 1e-9);
                assert!(
                    ((qd[j] - prev[j]) / dt).abs() <= 0.8 * l.max_acceleration_rad_s2[j] + 1e-6
                );
            }
            prev = qd;
        }
        let still = JointMove::new(&a, &a, &l, 1.0);
        assert_eq!(still.duration_s(), 0.0);
        assert_eq!(still.sample(1.0).0, a);
    }
}
