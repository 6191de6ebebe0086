//! Timing statistics of the loop: wake-up lateness and compute time per cycle, as fixed-size
//! histograms (1 µs bins up to 20 ms, then one overflow bin and the exact maximum), so the loop
//! records them without allocating.

use serde::{Deserialize, Serialize};

/// Number of 1 µs bins.
pub const BINS: usize = 20_000;

/// A histogram of durations in 1 µs bins, with the exact maximum.
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Box<[u32; BINS]>,
    overflow: u64,
    count: u64,
    max_ns: u64,
}

/// Percentiles of a histogram, microseconds (bin upper edges, so never optimistic).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest value seen.
    pub max: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram. Allocates its bins once, here.
    pub fn new() -> Self {
        Self {
            bins: Box::new([0; BINS]),
            overflow: 0,
            count: 0,
            max_ns: 0,
        }
    }

    /// Records one duration. Allocation-free.
    pub fn record(&mut self, ns: u64) {
        let bin = (ns / 1_000) as usize;
        match self.bins.get_mut(bin) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow += 1,
        }
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Number of recorded values.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest recorded value, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The value below which a share `q` (0..=1) of the recordings fall, µs: the upper edge of
    /// the bin holding it (the maximum when it is in the overflow bin).
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                return ((i as u64 + 1) as f64)
                    .min(self.max_ns as f64 / 1_000.0)
                    .max(i as f64);
            }
        }
        self.max_ns as f64 / 1_000.0
    }

    /// p50, p99, p99.9 and max, µs.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles {
            p50: self.quantile_us(0.5),
            p99: self.quantile_us(0.99),
            p999: self.quantile_us(0.999),
            max: self.max_ns as f64 / 1_000.0,
        }
    }
}

/// What the loop measures about itself.
#[derive(Debug, Clone, Default)]
pub struct CycleStats {
    /// Cycles run.
    pub cycles: u64,
    /// Deadlines missed (skipped) in all.
    pub overruns: u64,
    /// Cycles in a row, up to now, that overran their period.
    pub overrun_streak: u32,
    /// Longest overrun streak seen.
    pub max_overrun_streak: u32,
    /// Wake-up lateness: actual start minus deadline.
    pub lateness: Histogram,
    /// Compute time: end of the cycle's work minus its start.
    pub compute: Histogram,
}

impl CycleStats {
    /// Records one cycle. `missed` is the number of deadlines skipped before the next one.
    pub fn record(&mut self, lateness_ns: u64, compute_ns: u64, missed: u64) {
        self.cycles += 1;
        self.lateness.record(lateness_ns);
        self.compute.record(compute_ns);
        if missed > 0 {
            self.overruns += missed;
            self.overrun_streak = self.overrun_streak.saturating_add(1);
            self.max_overrun_streak = self.max_overrun_streak.max(self.overrun_streak);
        } else {
            self.overrun_streak = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut h = Histogram::new();
        for us in 1..=1000u64 {
            h.record(us * 1_000 - 500); // 0.5 µs, 1.5 µs, … 999.5 µs
        }
        let p = h.percentiles();
        assert_eq!(p.p50, 500.0);
        assert_eq!(p.p99, 990.0);
        assert_eq!(p.p999, 999.0);
        assert_eq!(p.max, 999.5);
    }

    #[test]
    fn overflow_reports_the_maximum() {
        let mut h = Histogram::new();
        h.record(10_000);
        h.record(50_000_000); // 50 ms, past the bins
        assert_eq!(h.quantile_us(1.0), 50_000.0);
        assert_eq!(h.quantile_us(0.5), 11.0); // the upper edge of the 10 µs bin
    }

    #[test]
    fn streaks_reset_on_a_good_cycle() {
        let mut s = CycleStats::default();
        for missed in [1, 2, 1, 0, 1] {
            s.record(0, 0, missed);
        }
        assert_eq!(s.overruns, 5);
        assert_eq!(s.max_overrun_streak, 3);
        assert_eq!(s.overrun_streak, 1);
    }
}
