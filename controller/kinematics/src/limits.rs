//! Joint limits of the Puma 560: position ranges (the toolbox's classic set), velocity and
//! acceleration limits of the real arm, and the angle wrapping used before checking them.

use core::f64::consts::{PI, TAU};

use safety::Joints;

const DEG: f64 = PI / 180.0;

pub use safety::JointLimits;

/// The Puma 560's limits (`margin_rad` zero: the planner, the IK and the gate choose theirs).
///
/// Positions: the classic set the Robotics Toolbox ships (`models.DH.Puma560.qlim`):
/// ±160°, −45…225°, −225…45°, −110…170°, ±100°, ±266°.
///
/// Velocities: 100, 95, 100, 150, 130, 110 °/s. The Robotics Toolbox has none; this is the
/// set commonly quoted for the PUMA 560 in the trajectory-planning literature (it is the
/// set named in our issue 4). It is below the Unimate Mark II controller's top joint speeds,
/// so it is safe to plan with; the origin of the exact figures was not verified against
/// Unimation's manual.
///
/// Accelerations: 150, 150, 150, 300, 300, 300 °/s² — our own conservative choice (no
/// published set exists for the PUMA 560): roughly one and a half times each velocity limit
/// per second for the heavy base joints and two to three times for the light wrist, so that
/// any joint reaches its top speed in under a second. Milling feeds are slow (mm/s), so the
/// accelerations only shape the rapid moves.
pub fn puma560_limits() -> JointLimits {
    JointLimits {
        min_rad: [
            -160.0 * DEG,
            -45.0 * DEG,
            -225.0 * DEG,
            -110.0 * DEG,
            -100.0 * DEG,
            -266.0 * DEG,
        ],
        max_rad: [
            160.0 * DEG,
            225.0 * DEG,
            45.0 * DEG,
            170.0 * DEG,
            100.0 * DEG,
            266.0 * DEG,
        ],
        margin_rad: [0.0; 6],
        max_velocity_rad_s: [
            100.0 * DEG,
            95.0 * DEG,
            100.0 * DEG,
            150.0 * DEG,
            130.0 * DEG,
            110.0 * DEG,
        ],
        max_acceleration_rad_s2: [
            150.0 * DEG,
            150.0 * DEG,
            150.0 * DEG,
            300.0 * DEG,
            300.0 * DEG,
            300.0 * DEG,
        ],
    }
}

/// Bringing joint angles into the limits by whole turns (a kinematic operation on
/// [`JointLimits`], which lives in `safety`).
pub trait WrapIntoLimits {
    /// Brings every angle of `q_rad` into the limits (less `margin_rad`) by whole turns,
    /// choosing for each joint the representative nearest `near_rad`. `None` when some joint
    /// has no representative inside its range.
    fn wrap_near(&self, q_rad: &Joints, near_rad: &Joints, margin_rad: f64) -> Option<Joints>;
}

impl WrapIntoLimits for JointLimits {
    fn wrap_near(&self, q_rad: &Joints, near_rad: &Joints, margin_rad: f64) -> Option<Joints> {
        let mut out = [0.0; 6];
        for j in 0..6 {
            out[j] = wrap_into(
                q_rad[j],
                near_rad[j],
                self.min_rad[j] + margin_rad,
                self.max_rad[j] - margin_rad,
            )?;
        }
        Some(out)
    }
}

/// Wraps `a` into `[−π, π)` (the toolbox's `angdiff` of one angle).
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// The representative `q + 2πk` inside `[lo, hi]` nearest `near`, if any.
#[inline]
pub fn wrap_into(q: f64, near: f64, lo: f64, hi: f64) -> Option<f64> {
    if !(q.is_finite() && near.is_finite()) {
        return None;
    }
    let k0 = ((near - q) / TAU).round();
    let mut best: Option<f64> = None;
    // The nearest representative first, then its neighbours: ranges up to 2 turns wide.
    for dk in [0.0, -1.0, 1.0, -2.0, 2.0] {
        let c = q + (k0 + dk) * TAU;
        if c >= lo && c <= hi {
            match best {
                Some(b) if (b - near).abs() <= (c - near).abs() => {}
                _ => best = Some(c),
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_pi_range() {
        for k in -5..5 {
            let a = 0.3 + k as f64 * TAU;
            assert!((wrap_pi(a) - 0.3).abs() < 1e-12);
        }
        assert!((wrap_pi(PI) + PI).abs() < 1e-15);
    }

    #[test]
    fn wrap_into_picks_nearest_inside() {
        let l = puma560_limits();
        // Joint 6 spans more than a turn: two representatives of 3 rad; the one near −3 wins.
        let c = wrap_into(3.0, -3.0, l.min_rad[5], l.max_rad[5]).unwrap();
        assert!((c - (3.0 - TAU)).abs() < 1e-12);
        let c = wrap_into(3.0, 2.0, l.min_rad[5], l.max_rad[5]).unwrap();
        assert!((c - 3.0).abs() < 1e-12);
        // Joint 5 spans ±100°: 150° has no representative.
        assert!(wrap_into(150.0 * DEG, 0.0, l.min_rad[4], l.max_rad[4]).is_none());
        // Joint 2 spans −45…225°: −170° is 190°.
        let c = wrap_into(-170.0 * DEG, 0.0, l.min_rad[1], l.max_rad[1]).unwrap();
        assert!((c - 190.0 * DEG).abs() < 1e-12);
        assert!(wrap_into(f64::NAN, 0.0, -1.0, 1.0).is_none());
    }

    #[test]
    fn contains_with_margin() {
        let l = puma560_limits();
        let q = [0.0, 0.5, -0.5, 0.0, 0.3, 0.0];
        assert!(l.contains(&q, 0.0));
        let mut q2 = q;
        q2[4] = 99.0 * DEG;
        assert!(l.contains(&q2, 0.0));
        assert!(!l.contains(&q2, 2.0 * DEG));
    }
}
