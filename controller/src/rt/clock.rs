//! The wall clock for hardware runs: `CLOCK_MONOTONIC`, waiting on absolute deadlines.
//!
//! `wait_until` sleeps with `clock_nanosleep(TIMER_ABSTIME)` to just before the deadline and
//! spins the rest, as ur_rtde and copper-rs do: the kernel's wake-up jitter (tens of µs) lands
//! in the sleep, and the spin makes the wake-up exact. Deadlines are absolute, so the time a
//! cycle takes never turns into drift.

use crate::hw::Clock;

/// Default time before the deadline at which the sleep ends and the spin begins.
pub const DEFAULT_SPIN_NS: u64 = 100_000;

/// `CLOCK_MONOTONIC` with sleep-then-spin waiting.
#[derive(Debug, Clone)]
pub struct WallClock {
    spin_ns: u64,
}

impl WallClock {
    /// A wall clock that spins the last `spin_ns` before each deadline.
    pub fn new(spin_ns: u64) -> Self {
        Self { spin_ns }
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new(DEFAULT_SPIN_NS)
    }
}

/// `CLOCK_MONOTONIC` now, ns: the one definition, shared with the registration publisher's
/// stamps (`wire::monotonic_ns`), so that the loop compares stamps on the same clock.
pub use wire::monotonic_ns;

fn sleep_until_abs(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `ts` is a valid timespec and the remainder pointer may be null with
    // TIMER_ABSTIME. An EINTR return only ends the sleep early; the caller spins the rest.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            core::ptr::null_mut(),
        );
    }
}

impl Clock for WallClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn wait_until(&mut self, deadline_ns: u64) {
        let now = monotonic_ns();
        if deadline_ns > now + self.spin_ns {
            sleep_until_abs(deadline_ns - self.spin_ns);
        }
        while monotonic_ns() < deadline_ns {
            core::hint::spin_loop();
        }
    }
}

/// A clock that only moves when waited on: simulated time for deterministic runs faster than
/// real time (`tka-sim`, the simulated backends), and for tests that step time exactly.
/// `wait_until(deadline)` sets the time to the deadline (never backwards): nothing in a
/// simulated run reads a wall clock.
#[derive(Debug, Clone, Default)]
pub struct StepClock {
    now_ns: u64,
}

impl StepClock {
    /// A clock at `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self { now_ns: start_ns }
    }

    /// Moves time forward by `ns` (an injected delay: a cycle that took that long).
    pub fn advance(&mut self, ns: u64) {
        self.now_ns = self.now_ns.saturating_add(ns);
    }
}

impl Clock for StepClock {
    fn now_ns(&self) -> u64 {
        self.now_ns
    }

    fn wait_until(&mut self, deadline_ns: u64) {
        self.now_ns = self.now_ns.max(deadline_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waits_at_least_to_the_deadline() {
        let mut c = WallClock::default();
        let t0 = c.now_ns();
        for k in 1..=20u64 {
            let deadline = t0 + k * 1_000_000;
            c.wait_until(deadline);
            assert!(c.now_ns() >= deadline);
        }
    }

    #[test]
    fn step_clock_jumps_and_never_goes_back() {
        let mut c = StepClock::new(10);
        c.wait_until(1_000);
        assert_eq!(c.now_ns(), 1_000);
        c.wait_until(500);
        assert_eq!(c.now_ns(), 1_000);
        c.advance(7);
        assert_eq!(c.now_ns(), 1_007);
    }

    #[test]
    fn step_clock_absolute_deadlines_do_not_drift() {
        let mut c = StepClock::new(0);
        let period = 1_000_000;
        let mut deadline = 0;
        for _ in 0..1000 {
            deadline += period;
            c.wait_until(deadline);
        }
        assert_eq!(c.now_ns(), 1_000 * period);
        c.advance(u64::MAX);
        assert_eq!(c.now_ns(), u64::MAX, "advancing saturates");
    }

    #[test]
    fn a_past_deadline_returns_at_once() {
        let mut c = WallClock::default();
        let t0 = c.now_ns();
        c.wait_until(t0.saturating_sub(5_000_000));
        // Returned without sleeping the 5 ms: well under one millisecond later.
        assert!(c.now_ns() - t0 < 1_000_000);
    }
}
