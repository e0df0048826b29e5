//! Timing of the real-time loop: the lateness of every tick (a histogram with 0.05 ms bins,
//! quantiles, maximum), the samples caught up or lost, the compute time per tick, and the
//! catch-up policy itself ([`plan`]).

use serde_json::{json, Value};
use std::time::Duration;

/// Missed samples stepped back to back before the loop gives up and drops them.
pub const MAX_CATCH_UP: usize = 5;

/// Bins of the lateness histogram (0.05 ms each, up to 50 ms; later ticks fall in the last).
const BINS: usize = 1000;
const BIN_MS: f64 = 0.05;

/// Timing statistics of a loop.
#[derive(Debug, Clone)]
pub struct LoopStats {
    /// Ticks measured.
    pub ticks: u64,
    /// Samples stepped.
    pub samples: u64,
    hist: Vec<u64>,
    pub max_late_ms: f64,
    sum_late_ms: f64,
    /// Ticks more than 2 ms late.
    pub late_2ms: u64,
    /// Samples stepped late, back to back, to catch up.
    pub caught_up: u64,
    /// Samples dropped because the loop was more than [`MAX_CATCH_UP`] periods behind.
    pub lost: u64,
    /// Longest compute time of a tick (µs).
    pub max_work_us: f64,
    sum_work_us: f64,
    /// Display messages dropped because the page did not keep up (the CSV has every sample).
    pub dropped_frames: u64,
    /// Other messages for the page dropped because it had stopped reading.
    pub dropped_events: u64,
}

impl Default for LoopStats {
    fn default() -> Self {
        LoopStats {
            ticks: 0,
            samples: 0,
            hist: vec![0; BINS],
            max_late_ms: 0.0,
            sum_late_ms: 0.0,
            late_2ms: 0,
            caught_up: 0,
            lost: 0,
            max_work_us: 0.0,
            sum_work_us: 0.0,
            dropped_frames: 0,
            dropped_events: 0,
        }
    }
}

impl LoopStats {
    /// Records a tick that woke `late_ms` after its deadline.
    pub fn record(&mut self, late_ms: f64) {
        self.ticks += 1;
        let late_ms = late_ms.max(0.0);
        self.hist[((late_ms / BIN_MS) as usize).min(BINS - 1)] += 1;
        self.max_late_ms = self.max_late_ms.max(late_ms);
        self.sum_late_ms += late_ms;
        if late_ms > 2.0 {
            self.late_2ms += 1;
        }
    }

    /// Records the compute time of a tick (µs).
    pub fn work(&mut self, us: f64) {
        self.max_work_us = self.max_work_us.max(us);
        self.sum_work_us += us;
    }

    /// Lateness quantile (ms), to the histogram's resolution (upper bin edge).
    pub fn quantile_ms(&self, q: f64) -> f64 {
        if self.ticks == 0 {
            return 0.0;
        }
        let target = (q * self.ticks as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (i, &c) in self.hist.iter().enumerate() {
            acc += c;
            if acc >= target {
                return ((i + 1) as f64 * BIN_MS).min(self.max_late_ms.max(BIN_MS));
            }
        }
        self.max_late_ms
    }

    pub fn mean_late_ms(&self) -> f64 {
        self.sum_late_ms / self.ticks.max(1) as f64
    }

    /// Adds another loop's statistics (for the server-wide figures).
    pub fn merge(&mut self, o: &LoopStats) {
        self.ticks += o.ticks;
        self.samples += o.samples;
        for (a, b) in self.hist.iter_mut().zip(&o.hist) {
            *a += b;
        }
        self.max_late_ms = self.max_late_ms.max(o.max_late_ms);
        self.sum_late_ms += o.sum_late_ms;
        self.late_2ms += o.late_2ms;
        self.caught_up += o.caught_up;
        self.lost += o.lost;
        self.max_work_us = self.max_work_us.max(o.max_work_us);
        self.sum_work_us += o.sum_work_us;
        self.dropped_frames += o.dropped_frames;
        self.dropped_events += o.dropped_events;
    }

    pub fn to_json(&self) -> Value {
        json!({
            "ticks": self.ticks,
            "samples": self.samples,
            "late_p50_ms": round3(self.quantile_ms(0.5)),
            "late_p99_ms": round3(self.quantile_ms(0.99)),
            "late_p999_ms": round3(self.quantile_ms(0.999)),
            "late_mean_ms": round3(self.mean_late_ms()),
            "late_max_ms": round3(self.max_late_ms),
            "late_over_2ms": self.late_2ms,
            "caught_up": self.caught_up,
            "lost": self.lost,
            "work_mean_us": round3(self.sum_work_us / self.ticks.max(1) as f64),
            "work_max_us": round3(self.max_work_us),
            "dropped_frames": self.dropped_frames,
            "dropped_events": self.dropped_events,
        })
    }
}

/// Rounded to 3 decimals (for the JSON reports).
pub fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// A tick later than this (ms), or any missed sample, marks the loop degraded on the page.
pub const DEGRADED_LATE_MS: f64 = 5.0;

/// What a tick does when it wakes `late` after its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickPlan {
    /// Samples to step now.
    pub steps: usize,
    /// Of those, the missed ones stepped back to back.
    pub caught_up: usize,
    /// Missed samples dropped (the clock is rebased to now).
    pub lost: usize,
}

/// The catch-up policy: up to [`MAX_CATCH_UP`] missed periods are stepped at once, keeping
/// simulated time equal to wall-clock time; beyond that they are dropped and counted.
pub fn plan(late: Duration, h: Duration) -> TickPlan {
    let behind = (late.as_secs_f64() / h.as_secs_f64()) as usize;
    if behind > MAX_CATCH_UP {
        TickPlan {
            steps: 1,
            caught_up: 0,
            lost: behind,
        }
    } else {
        TickPlan {
            steps: 1 + behind,
            caught_up: behind,
            lost: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn late_ticks_catch_up_then_drop_and_the_histogram_quantiles_bound_the_data() {
        let h = Duration::from_millis(20);
        assert_eq!(
            plan(Duration::from_micros(300), h),
            TickPlan {
                steps: 1,
                caught_up: 0,
                lost: 0
            }
        );
        assert_eq!(
            plan(Duration::from_millis(45), h),
            TickPlan {
                steps: 3,
                caught_up: 2,
                lost: 0
            }
        );
        assert_eq!(plan(Duration::from_millis(20 * MAX_CATCH_UP as u64 + 5), h).lost, 0);
        assert_eq!(
            plan(Duration::from_millis(250), h),
            TickPlan {
                steps: 1,
                caught_up: 0,
                lost: 12
            }
        );
        let mut st = LoopStats::default();
        for k in 0..1000 {
            st.record(if k % 100 == 0 { 7.3 } else { 0.12 });
        }
        assert!(st.quantile_ms(0.5) >= 0.12 && st.quantile_ms(0.5) <= 0.15 + 1e-9);
        assert!(st.quantile_ms(0.999) >= 7.3 && st.quantile_ms(0.999) <= 7.35 + 1e-9);
        assert_eq!(st.late_2ms, 10);
        assert!((st.max_late_ms - 7.3).abs() < 1e-12);
    }
}
