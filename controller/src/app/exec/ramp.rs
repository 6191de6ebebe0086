//! The pause ramp: the share of planned speed the job runs at, eased from 0 to 1 when it runs
//! and from 1 to 0 when it pauses, so an operator's pause stops the arm on its path instead of
//! braking it off.

use super::moves::smoothstep;

/// The ramp's level (0: at rest, 1: planned speed) before easing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct PauseRamp {
    level: f64,
}

impl PauseRamp {
    /// Back to rest at once: the next run ramps up from 0.
    pub(super) fn reset(&mut self) {
        self.level = 0.0;
    }

    /// The arm still moves under the ramp (it has not come down to rest).
    pub(super) fn is_up(&self) -> bool {
        self.level > 0.0
    }

    /// One cycle of `dt_s`: up while `running`, down otherwise, across `ramp_s` (at least
    /// 1 ms); the eased rate trajectory time advances at this cycle.
    pub(super) fn step(&mut self, running: bool, dt_s: f64, ramp_s: f64) -> f64 {
        let step = dt_s / ramp_s.max(1e-3);
        self.level = if running {
            (self.level + step).min(1.0)
        } else {
            (self.level - step).max(0.0)
        };
        smoothstep(self.level)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_eases_up_across_the_ramp_time_and_down_again() {
        let mut r = PauseRamp::default();
        assert!(!r.is_up());
        let up: Vec<f64> = (0..4).map(|_| r.step(true, 0.1, 0.4)).collect();
        assert_eq!(up.len(), 4);
        assert!((up[1] - 0.5).abs() < 1e-12, "half way: {up:?}");
        assert!(up.windows(2).all(|w| w[0] < w[1]), "{up:?}");
        assert_eq!(up[3], 1.0);
        assert_eq!(r.step(true, 0.1, 0.4), 1.0, "it stays at planned speed");
        assert!(r.is_up());
        let down: Vec<f64> = (0..4).map(|_| r.step(false, 0.1, 0.4)).collect();
        assert!((down[1] - 0.5).abs() < 1e-12, "{down:?}");
        assert_eq!(down[3], 0.0);
        assert!(!r.is_up());
        assert_eq!(r.step(false, 0.1, 0.4), 0.0, "it stays at rest");
    }

    #[test]
    fn a_reset_stops_at_once_and_a_zero_ramp_time_still_takes_a_millisecond() {
        let mut r = PauseRamp::default();
        r.step(true, 1.0, 0.3);
        assert!(r.is_up());
        r.reset();
        assert!(!r.is_up());
        assert!((r.step(true, 0.0005, 0.0) - 0.5).abs() < 1e-12);
    }
}
