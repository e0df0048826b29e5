//! Honest statistics of the Monte Carlo runs: per-run paired ratios with the median and a
//! percentile-bootstrap 95 % interval, a fall counted as the worst outcome (never dropped),
//! and the number of runs behind every figure.
//!
//! A phase's value of a metric is the metric, or +∞ when the pendulum fell in that phase (a
//! run that fell early has a small RMS over its short life; it must not look good). The paired
//! ratio of phases a/b in one run is a/b, +∞ when only a fell, 0 when only b fell, 1 when both
//! fell. Medians order ±∞ like any number, so a controller that falls more cannot look better.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The median (mean of the middle two for an even count; the upper one if either is infinite), or None for
/// no values. NaNs are not expected (callers map falls to +∞ first).
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        let (a, b) = (v[n / 2 - 1], v[n / 2]);
        // The upper middle value when one of them is infinite (sorted: b ≥ a).
        if a.is_infinite() || b.is_infinite() {
            b
        } else {
            0.5 * (a + b)
        }
    })
}

/// The paired ratio of one run (module docs): `a`, `b` are the metric or +∞ for a fall.
pub fn paired_ratio(a: f64, b: f64) -> f64 {
    match (a.is_infinite(), b.is_infinite()) {
        (true, true) => 1.0,
        (true, false) => f64::INFINITY,
        (false, true) => 0.0,
        (false, false) => a / b,
    }
}

/// Median with its percentile-bootstrap 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Values behind the figure (runs, or pairs).
    pub n: usize,
    pub median: f64,
    /// 2.5 % and 97.5 % percentiles of the bootstrap medians.
    pub ci95: (f64, f64),
}

/// Resamples of the bootstrap.
pub const RESAMPLES: usize = 2000;

/// The median of `values` and its bootstrap interval from [`RESAMPLES`] resamples drawn from a
/// ChaCha8 stream seeded with `seed` (reproducible).
pub fn summarize(values: &[f64], seed: u64) -> Option<Summary> {
    let med = median(values)?;
    let n = values.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut medians = Vec::with_capacity(RESAMPLES);
    let mut draw = vec![0.0; n];
    for _ in 0..RESAMPLES {
        for d in draw.iter_mut() {
            *d = values[rng.random_range(0..n)];
        }
        medians.push(median(&draw).unwrap_or(f64::NAN));
    }
    medians.sort_by(f64::total_cmp);
    let at = |q: f64| medians[((q * (RESAMPLES - 1) as f64).round() as usize).min(RESAMPLES - 1)];
    Some(Summary {
        n,
        median: med,
        ci95: (at(0.025), at(0.975)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, LogNormal};

    #[test]
    fn medians_keep_falls_as_the_worst_outcome() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[1.0, f64::INFINITY, f64::INFINITY]), Some(f64::INFINITY));
        assert_eq!(median(&[1.0, 2.0, f64::INFINITY, f64::INFINITY]), Some(f64::INFINITY));
        assert_eq!(median(&[]), None);
        assert_eq!(paired_ratio(f64::INFINITY, 0.02), f64::INFINITY);
        assert_eq!(paired_ratio(0.02, f64::INFINITY), 0.0);
        assert_eq!(paired_ratio(f64::INFINITY, f64::INFINITY), 1.0);
        assert_eq!(paired_ratio(0.01, 0.02), 0.5);
    }

    /// The interval covers the true median of a skewed distribution in about 95 % of samples
    /// of 20 (the Monte Carlo size): 300 samples, coverage within [0.88, 0.99] (the percentile
    /// bootstrap of a median is a little off nominal at n = 20, never far).
    #[test]
    fn the_bootstrap_interval_covers_the_median_about_95_percent_of_the_time() {
        let dist = LogNormal::new(0.0, 0.5).unwrap();
        let truth = 1.0; // median of a log-normal with μ = 0
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let trials = 300;
        let mut covered = 0;
        for t in 0..trials {
            let x: Vec<f64> = (0..20).map(|_| dist.sample(&mut rng)).collect();
            let s = summarize(&x, t as u64).unwrap();
            assert!(s.ci95.0 <= s.median && s.median <= s.ci95.1, "{s:?}");
            if s.ci95.0 <= truth && truth <= s.ci95.1 {
                covered += 1;
            }
        }
        let rate = covered as f64 / trials as f64;
        assert!((0.88..=0.99).contains(&rate), "coverage {rate}");
    }

    #[test]
    fn the_same_seed_gives_the_same_interval() {
        let x = [0.9, 1.1, 0.8, 1.3, 0.7, 1.0];
        assert_eq!(summarize(&x, 3), summarize(&x, 3));
    }
}
