//! Rest-to-rest trapezoidal velocity profile of a path parameter `u` from 0 to 1: accelerate
//! at `a`, cruise at `v`, decelerate at `a` (a triangle when there is no room to cruise).

/// A rest-to-rest trapezoid over `u ∈ [0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trapezoid {
    /// Peak rate, 1/s.
    pub v: f64,
    /// Acceleration, 1/s².
    pub a: f64,
    /// Time to reach `v`, s.
    pub t_acc: f64,
    /// Cruise time, s.
    pub t_cruise: f64,
}

impl Trapezoid {
    /// The fastest profile with rate at most `v_max` and acceleration at most `a_max` (both
    /// positive and finite).
    pub fn new(v_max: f64, a_max: f64) -> Self {
        let (mut v, a) = (v_max, a_max);
        // Distance covered accelerating to v and back: v²/a.
        if v * v / a > 1.0 {
            v = a.sqrt();
        }
        let t_acc = v / a;
        let t_cruise = ((1.0 - v * v / a) / v).max(0.0);
        Trapezoid {
            v,
            a,
            t_acc,
            t_cruise,
        }
    }

    /// Total duration, s.
    pub fn duration(&self) -> f64 {
        2.0 * self.t_acc + self.t_cruise
    }

    /// `(u, u̇)` at time `t` (clamped to the profile).
    #[inline]
    pub fn at(&self, t: f64) -> (f64, f64) {
        let t = t.clamp(0.0, self.duration());
        let (v, a, ta, tc) = (self.v, self.a, self.t_acc, self.t_cruise);
        if t < ta {
            (0.5 * a * t * t, a * t)
        } else if t < ta + tc {
            (0.5 * v * ta + v * (t - ta), v)
        } else {
            let r = self.duration() - t;
            ((1.0 - 0.5 * a * r * r).min(1.0), a * r)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_at_one_and_respects_limits() {
        for (v, a) in [(0.5, 2.0), (10.0, 2.0), (0.01, 100.0)] {
            let p = Trapezoid::new(v, a);
            let d = p.duration();
            assert!((p.at(d).0 - 1.0).abs() < 1e-12, "{v} {a}");
            assert_eq!(p.at(0.0), (0.0, 0.0));
            let mut prev = 0.0;
            let n = 1000;
            for i in 0..=n {
                let (u, ud) = p.at(d * i as f64 / n as f64);
                assert!(u >= prev - 1e-15 && ud <= v + 1e-12);
                prev = u;
            }
            // Continuity at the joins.
            let e = 1e-9;
            for t in [p.t_acc, p.t_acc + p.t_cruise] {
                assert!((p.at(t - e).0 - p.at(t + e).0).abs() < 1e-8);
            }
        }
        // Triangle: peak sqrt(a), duration 2/sqrt(a).
        let p = Trapezoid::new(10.0, 4.0);
        assert!((p.v - 2.0).abs() < 1e-12 && (p.duration() - 1.0).abs() < 1e-12);
    }
}
