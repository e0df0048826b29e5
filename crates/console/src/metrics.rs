//! Per-session metrics: RMS(θ − α), std(v) and mean u of every segment with and without support,
//! and their totals per condition, computed in one pass (Welford) as the samples arrive.
//!
//! A segment is a stretch of one trial under one condition: manual control (support gain 0) or
//! full support by one controller (gain 1). Samples while the support fades are in no segment,
//! and the first `warmup_s` of each segment are left out (the transient of a reset or a switch).

use serde::Serialize;

/// What the loop was doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Condition {
    Manual,
    /// Full support by the controller with this id.
    Supported(u32),
}

impl Condition {
    pub fn name(self) -> String {
        match self {
            Condition::Manual => "manual".into(),
            Condition::Supported(k) => format!("support #{k}"),
        }
    }
}

/// One-pass moments.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Moments {
    pub n: u64,
    sum_phi2: f64,
    mean_v: f64,
    m2_v: f64,
    sum_u: f64,
}

impl Moments {
    fn push(&mut self, phi: f64, v: f64, u: f64) {
        self.n += 1;
        self.sum_phi2 += phi * phi;
        let d = v - self.mean_v;
        self.mean_v += d / self.n as f64;
        self.m2_v += d * (v - self.mean_v);
        self.sum_u += u;
    }

    /// Chan et al.'s pairwise combination.
    fn merge(&mut self, o: &Moments) {
        if o.n == 0 {
            return;
        }
        let n = self.n + o.n;
        let d = o.mean_v - self.mean_v;
        self.m2_v += o.m2_v + d * d * (self.n as f64 * o.n as f64) / n as f64;
        self.mean_v += d * o.n as f64 / n as f64;
        self.sum_phi2 += o.sum_phi2;
        self.sum_u += o.sum_u;
        self.n = n;
    }

    pub fn rms_phi(&self) -> f64 {
        (self.sum_phi2 / self.n as f64).sqrt()
    }
    pub fn std_v(&self) -> f64 {
        (self.m2_v / self.n as f64).sqrt()
    }
    pub fn mean_u(&self) -> f64 {
        self.sum_u / self.n as f64
    }
}

/// A stretch of one trial under one condition.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    pub trial: u32,
    pub condition: Condition,
    pub start: f64,
    pub end: f64,
    pub moments: Moments,
}

/// Metrics of a condition, for the page and the metrics file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConditionSummary {
    pub condition: String,
    /// Controller id, for supported conditions.
    pub controller: Option<u32>,
    /// Time counted (s).
    pub seconds: f64,
    pub segments: usize,
    /// RMS(θ − α) (rad).
    pub rms_theta: f64,
    /// std(v), in the operator's units (m for the servo, N for the force actuator).
    pub std_v: f64,
    /// mean u, in the support input's units.
    pub mean_u: f64,
    /// The first two relative to manual control, when both were measured.
    pub rms_theta_ratio: Option<f64>,
    pub std_v_ratio: Option<f64>,
}

/// A segment as written to the metrics file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentSummary {
    pub trial: u32,
    pub condition: String,
    pub start: f64,
    pub end: f64,
    pub seconds: f64,
    pub rms_theta: f64,
    pub std_v: f64,
    pub mean_u: f64,
}

/// The metrics of a session.
#[derive(Debug, Clone)]
pub struct SessionMetrics {
    warmup_s: f64,
    h: f64,
    segments: Vec<Segment>,
    open: bool,
}

impl SessionMetrics {
    /// Samples every `h` s; leaves out the first `warmup_s` of each segment.
    pub fn new(warmup_s: f64, h: f64) -> Self {
        SessionMetrics {
            warmup_s,
            h,
            segments: Vec::new(),
            open: false,
        }
    }

    /// Ends the current segment (a reset, a fall, a controller swap).
    pub fn break_segment(&mut self) {
        self.open = false;
    }

    /// One sample at time `t` of `trial`; `None` for a sample in no segment.
    pub fn push(&mut self, trial: u32, t: f64, cond: Option<Condition>, phi: f64, v: f64, u: f64) {
        let Some(cond) = cond else {
            self.open = false;
            return;
        };
        let same = self.open
            && self
                .segments
                .last()
                .is_some_and(|s| s.trial == trial && s.condition == cond);
        if !same {
            let seg = Segment {
                trial,
                condition: cond,
                start: t,
                end: t,
                moments: Moments::default(),
            };
            // A segment that ended within its warm-up counted nothing: it is replaced, so
            // resets in a row do not make the list (and every summary) grow.
            match self.segments.last_mut() {
                Some(last) if last.moments.n == 0 => *last = seg,
                _ => self.segments.push(seg),
            }
            self.open = true;
        }
        let warm = self.warmup_s;
        if let Some(s) = self.segments.last_mut() {
            s.end = t + self.h;
            if t - s.start >= warm - 1e-9 {
                s.moments.push(phi, v, u);
            }
        }
    }

    /// RMS(θ − α) of manual control over the session and the time it covers (s), without
    /// allocating.
    pub fn manual_rms(&self) -> Option<(f64, f64)> {
        let (mut ss, mut n) = (0.0, 0u64);
        for s in self.segments.iter().filter(|s| s.condition == Condition::Manual) {
            ss += s.moments.sum_phi2;
            n += s.moments.n;
        }
        (n > 0).then(|| ((ss / n as f64).sqrt(), n as f64 * self.h))
    }

    /// The segments, oldest first (of those that ended within their warm-up, only the last).
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Totals per condition (manual first, then controllers in order of id), with ratios to
    /// manual control.
    pub fn summary(&self) -> Vec<ConditionSummary> {
        let mut conds: Vec<Condition> = Vec::new();
        for s in &self.segments {
            if s.moments.n > 0 && !conds.contains(&s.condition) {
                conds.push(s.condition);
            }
        }
        conds.sort_by_key(|c| match c {
            Condition::Manual => 0,
            Condition::Supported(k) => *k as u64 + 1,
        });
        let total = |c: Condition| {
            let mut m = Moments::default();
            let mut k = 0;
            for s in self.segments.iter().filter(|s| s.condition == c && s.moments.n > 0) {
                m.merge(&s.moments);
                k += 1;
            }
            (m, k)
        };
        let manual = conds.contains(&Condition::Manual).then(|| total(Condition::Manual).0);
        conds
            .into_iter()
            .map(|c| {
                let (m, k) = total(c);
                let ratio = |f: fn(&Moments) -> f64| match (manual, c) {
                    (Some(man), Condition::Supported(_)) if f(&man) > 0.0 => Some(f(&m) / f(&man)),
                    _ => None,
                };
                ConditionSummary {
                    condition: c.name(),
                    controller: match c {
                        Condition::Supported(k) => Some(k),
                        Condition::Manual => None,
                    },
                    seconds: m.n as f64 * self.h,
                    segments: k,
                    rms_theta: m.rms_phi(),
                    std_v: m.std_v(),
                    mean_u: m.mean_u(),
                    rms_theta_ratio: ratio(Moments::rms_phi),
                    std_v_ratio: ratio(Moments::std_v),
                }
            })
            .collect()
    }

    /// Every segment with counted samples.
    pub fn segment_summaries(&self) -> Vec<SegmentSummary> {
        self.segments
            .iter()
            .filter(|s| s.moments.n > 0)
            .map(|s| SegmentSummary {
                trial: s.trial,
                condition: s.condition.name(),
                start: s.start,
                end: s.end,
                seconds: s.moments.n as f64 * self.h,
                rms_theta: s.moments.rms_phi(),
                std_v: s.moments.std_v(),
                mean_u: s.moments.mean_u(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_moments_equal_direct_ones() {
        let xs: Vec<f64> = (0..500).map(|k| ((k * 37 % 101) as f64 - 50.0) * 0.013).collect();
        let mut all = Moments::default();
        let (mut a, mut b) = (Moments::default(), Moments::default());
        for (k, &x) in xs.iter().enumerate() {
            all.push(x, 3.0 * x + 1.0, -x);
            if k < 173 {
                a.push(x, 3.0 * x + 1.0, -x);
            } else {
                b.push(x, 3.0 * x + 1.0, -x);
            }
        }
        a.merge(&b);
        let n = xs.len() as f64;
        let mean_v = xs.iter().map(|x| 3.0 * x + 1.0).sum::<f64>() / n;
        let var_v = xs.iter().map(|x| (3.0 * x + 1.0 - mean_v).powi(2)).sum::<f64>() / n;
        assert!((a.std_v() - var_v.sqrt()).abs() < 1e-12);
        assert!((all.std_v() - var_v.sqrt()).abs() < 1e-12);
        let rms = (xs.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
        assert!((a.rms_phi() - rms).abs() < 1e-15 && (all.rms_phi() - rms).abs() < 1e-15);
        assert!((a.mean_u() + xs.iter().sum::<f64>() / n).abs() < 1e-15);
    }

    #[test]
    fn segments_shorter_than_the_warmup_do_not_accumulate() {
        let mut m = SessionMetrics::new(1.0, 0.02);
        for trial in 0..10_000 {
            m.push(trial, 0.0, Some(Condition::Manual), 0.1, 0.0, 0.0);
            m.break_segment();
        }
        assert_eq!(m.segments().len(), 1);
        for k in 0..100 {
            m.push(10_000, k as f64 * 0.02, Some(Condition::Manual), 0.1, 0.0, 0.0);
        }
        m.break_segment();
        m.push(10_001, 2.0, Some(Condition::Manual), 0.1, 0.0, 0.0);
        assert_eq!(m.segments().len(), 2, "a counted segment stays");
        assert_eq!(m.segment_summaries().len(), 1);
    }

    #[test]
    fn segments_split_on_condition_and_skip_the_warmup() {
        let mut m = SessionMetrics::new(1.0, 0.02);
        for k in 0..200 {
            let t = k as f64 * 0.02;
            let cond = if k < 100 {
                Condition::Manual
            } else {
                Condition::Supported(1)
            };
            // φ = 1 during the warm-up of each segment, 0.1 after it.
            let phi = if k % 100 < 50 { 1.0 } else { 0.1 };
            m.push(1, t, Some(cond), phi, 0.0, 0.0);
        }
        let s = m.summary();
        assert_eq!(s.len(), 2);
        assert!((s[0].rms_theta - 0.1).abs() < 1e-12, "{s:?}");
        assert!((s[1].seconds - 1.0).abs() < 1e-9);
        assert_eq!(s[1].rms_theta_ratio, Some(1.0));
    }
}
