//! The supervisors of the support (docs/experiment.md: a design must be checked before it is applied,
//! and the loop still needs a supervisor that fades u out when things go wrong). Both see only
//! what the system measures — θ and x — never the incline α, which is unknown by the paper's
//! premise: θ is judged against its own running mean θ̄ ([`washout_sim::sampled::ThetaMean`]).
//!
//! * the **envelope**: |θ − θ̄| or |x| beyond the limits of [`washout_sim::sampled::Supervisor`]
//!   (the experiment's);
//! * the **performance supervisor**: with full support, RMS(θ − θ̄) over the last
//!   [`PERF_WINDOW_S`] against manual control's in the same session; above [`PERF_RATIO`] times
//!   it the support goes. A design that passed every check on the identified model can still
//!   make the real loop worse (model error the checks cannot see); this catches it.

use std::collections::VecDeque;

/// Window of the performance supervisor (s).
pub const PERF_WINDOW_S: f64 = 10.0;
/// Support is faded out when RMS(θ − α) over the window exceeds manual control's by this factor.
pub const PERF_RATIO: f64 = 1.5;
/// Manual control needed before the performance supervisor compares (s).
pub const PERF_MIN_MANUAL_S: f64 = 10.0;
/// The comparison runs every this many samples (0.5 s at 20 ms).
const EVERY: u64 = 25;

/// A sliding window of (θ − θ̄)² while the support is fully on, and the same deviation's
/// mean square under manual control (the reference).
#[derive(Debug, Clone)]
pub struct PerformanceSupervisor {
    window: VecDeque<f64>,
    sum: f64,
    n: usize,
    h: f64,
    manual_sum: f64,
    manual_n: u64,
}

impl PerformanceSupervisor {
    /// For sampling time `h`.
    pub fn new(h: f64) -> Self {
        let n = (PERF_WINDOW_S / h).round().max(1.0) as usize;
        PerformanceSupervisor {
            window: VecDeque::with_capacity(n + 1),
            sum: 0.0,
            n,
            h,
            manual_sum: 0.0,
            manual_n: 0,
        }
    }

    /// Adds a sample of manual control (support off) to the reference.
    pub fn push_manual(&mut self, theta_dev: f64) {
        if theta_dev.is_finite() {
            self.manual_sum += theta_dev * theta_dev;
            self.manual_n += 1;
        }
    }

    /// RMS(θ − θ̄) of manual control so far and the seconds it covers.
    pub fn manual_rms(&self) -> Option<(f64, f64)> {
        (self.manual_n > 0).then(|| {
            (
                (self.manual_sum / self.manual_n as f64).sqrt(),
                self.manual_n as f64 * self.h,
            )
        })
    }

    /// Forgets the window (support not fully on, a reset, a trip).
    pub fn clear(&mut self) {
        self.window.clear();
        self.sum = 0.0;
    }

    /// Adds sample `k`'s tilt; returns the window's RMS when the window is full and a
    /// comparison is due.
    pub fn push(&mut self, phi: f64, k: u64) -> Option<f64> {
        self.window.push_back(phi * phi);
        self.sum += phi * phi;
        while self.window.len() > self.n {
            self.sum -= self.window.pop_front().unwrap_or(0.0);
        }
        (self.window.len() == self.n && k % EVERY == 0).then(|| (self.sum.max(0.0) / self.n as f64).sqrt())
    }

    /// Does a window RMS of `rms` trip against `manual` RMS measured over `manual_s` seconds?
    pub fn trips(rms: f64, manual: f64, manual_s: f64) -> bool {
        manual_s >= PERF_MIN_MANUAL_S && manual > 0.0 && rms > PERF_RATIO * manual
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_rms_is_that_of_the_last_ten_seconds_and_trips_only_with_a_reference() {
        let mut p = PerformanceSupervisor::new(0.02);
        let mut last = None;
        for k in 0..=1000u64 {
            // 500 samples of 0.1, then 501 of 0.02: at k = 1000 the window holds only the latter.
            let phi = if k < 500 { 0.1 } else { 0.02 };
            if let Some(r) = p.push(phi, k) {
                last = Some(r);
            }
        }
        assert!((last.unwrap() - 0.02).abs() < 1e-12, "{last:?}");
        assert_eq!(p.manual_rms(), None, "no manual reference yet");
        for _ in 0..1000 {
            p.push_manual(0.03);
        }
        let (rms, secs) = p.manual_rms().unwrap();
        assert!((rms - 0.03).abs() < 1e-12 && (secs - 20.0).abs() < 1e-9, "{rms} {secs}");
        assert!(PerformanceSupervisor::trips(0.031, 0.02, 30.0));
        assert!(!PerformanceSupervisor::trips(0.029, 0.02, 30.0));
        assert!(
            !PerformanceSupervisor::trips(0.05, 0.02, 5.0),
            "not without 10 s of manual control"
        );
        p.clear();
        assert_eq!(p.push(0.3, 25), None, "an empty window does not compare");
    }
}
