//! Summary statistics of a sample of figures, for the reports of the campaigns and experiments:
//! one definition of each figure, in the lowest crate that every report's writer reaches
//! (`sim`'s campaigns, budget and basin experiment; registration's laboratory).
//!
//! Two quantile definitions are in use, and each report keeps its own because its published
//! figures were measured with it: [`Stats::p95`] is the nearest rank (the smallest value with at
//! least 95 % of the sample at or below it), [`percentile`] (and [`median`]) the element at the
//! rounded index `(n − 1)·q`.

use serde::{Deserialize, Serialize};

/// Summary statistics of one figure over a sample (e.g. the runs of a campaign).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Standard deviation (sample: over n − 1; 0 for a single value).
    pub sd: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

impl Stats {
    /// Statistics of `v` (empty: all zero).
    pub fn of(v: &[f64]) -> Stats {
        if v.is_empty() {
            return Stats {
                mean: 0.0,
                sd: 0.0,
                p95: 0.0,
                max: 0.0,
            };
        }
        let (mean, sd) = mean_sd(v);
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let k = ((0.95 * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
        Stats {
            mean,
            sd,
            p95: s[k],
            max: s[s.len() - 1],
        }
    }
}

/// Mean and sample standard deviation (over n − 1; 0 for one value; `(0, 0)` when empty).
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    (mean, sd)
}

/// The root mean square of `v` (0 when empty).
pub fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// The `q` quantile (0 ≤ q ≤ 1) of `v`: the element at the rounded index `(n − 1)·q` of the
/// sorted sample; NaN when `v` is empty.
pub fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The median: [`percentile`] at ½, i.e. the element at index n / 2 of the sorted sample (the
/// upper of the two middle ones for an even n); NaN when `v` is empty.
pub fn median(v: Vec<f64>) -> f64 {
    percentile(v, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_is_the_root_of_the_mean_square() {
        assert_eq!(rms(&[3.0, -4.0]), 12.5f64.sqrt());
        assert_eq!(rms(&[-2.0]), 2.0);
        assert_eq!(rms(&[]), 0.0);
    }

    #[test]
    fn stats_of_a_known_sample() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        let s = Stats::of(&v);
        assert_eq!(s.mean, 10.5);
        assert_eq!(s.max, 20.0);
        assert_eq!(s.p95, 19.0);
        assert!((s.sd - 5.916_079_783).abs() < 1e-6);
        assert_eq!(Stats::of(&[]), Stats::of(&[0.0]));
        assert_eq!(mean_sd(&[4.0]), (4.0, 0.0));
        // Nearest rank: 13 values, 0.95 · 13 = 12.35 → the 13th; the rounded index would be
        // the 12th (round(11.4) = 11).
        let v: Vec<f64> = (1..=13).map(f64::from).collect();
        assert_eq!(Stats::of(&v).p95, 13.0);
        assert_eq!(percentile(v, 0.95), 12.0);
    }

    #[test]
    fn the_median_is_the_element_at_half_the_length() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 3.0);
        assert!(median(Vec::new()).is_nan());
        // The same as indexing the sorted sample at n / 2, for every length.
        for n in 1..200usize {
            let v: Vec<f64> = (0..n).map(|i| ((i * 7919) % n) as f64).collect();
            let mut s = v.clone();
            s.sort_by(f64::total_cmp);
            assert_eq!(median(v), s[n / 2], "n = {n}");
        }
    }

    #[test]
    fn percentile_rounds_the_index() {
        let v: Vec<f64> = (0..=10).map(f64::from).collect();
        assert_eq!(percentile(v.clone(), 0.0), 0.0);
        assert_eq!(percentile(v.clone(), 0.95), 10.0); // round(9.5) = 10
        assert_eq!(percentile(v.clone(), 0.94), 9.0);
        assert_eq!(percentile(v, 1.0), 10.0);
    }
}
