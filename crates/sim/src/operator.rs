//! The reference simulated operator of docs/operator.md: a delayed state-feedback operator with
//! acceleration feedback, muscle lag, trim adaptation, observation noise, motor remnant and
//! tremor, sampled at h with a delay line of N = τ/h samples.
//!
//! ```text
//! perception   p(k) = [x, ẋ, φ, φ̇, φ̈](k) + n_obs(k),   φ = θ − α
//! trim         F̂(k+1) = F̂(k) + h k_i x_p(k−N),          F̂(0) = F̃ (1 + δ), δ ~ U(±trim_err)
//! command      v_c(k) = F̂ + k_x x_p + k_v ẋ_p + k_φ φ_p + k_ω φ̇_p + k_a φ̈_p   (all at k−N)
//! muscle lag   u_h(k) = a u_h(k−1) + (1−a)(v_c(k) + n_m(k)),   a = exp(−h/T_N)
//! output       v(k) = u_h(k) + A_tr sin ψ(k)
//! ```
//! n_m is AR(1) low-pass white noise with corner `remnant_corner` Hz and standard deviation
//! `remnant_std`; the tremor frequency is drawn uniformly in `tremor_band` and its phase
//! jitters by `tremor_jitter` rad per sample. Every draw comes from the operator's own
//! `ChaCha8Rng`, so a seed gives the same operator and the same run.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::VecDeque;

/// Operator parameters (docs/operator.md defaults). Deserializable from JSON with any subset of
/// the fields (the others keep their defaults), e.g. `{"delay": 0.2, "k_phi": 5.0}`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OperatorParams {
    /// Perception–action delay τ (s).
    pub delay: f64,
    /// Neuromuscular lag T_N (s).
    pub muscle_lag: f64,
    pub k_x: f64,
    pub k_v: f64,
    pub k_phi: f64,
    pub k_omega: f64,
    pub k_a: f64,
    /// Trim adaptation gain k_i (N/(m s)).
    pub k_i: f64,
    /// Relative error of the initial trim, δ ~ U(±trim_err).
    pub trim_err: f64,
    /// Observation noise σ of [x, ẋ, φ, φ̇, φ̈].
    pub obs_std: [f64; 5],
    pub remnant_std: f64,
    pub remnant_corner: f64,
    pub tremor_amp: f64,
    pub tremor_band: (f64, f64),
    pub tremor_jitter: f64,
}

impl Default for OperatorParams {
    fn default() -> Self {
        OperatorParams {
            delay: 0.16,
            muscle_lag: 0.08,
            k_x: 0.138,
            k_v: 0.21,
            k_phi: 4.83336,
            k_omega: 1.55232,
            k_a: 0.08694,
            k_i: 0.02,
            trim_err: 0.05,
            obs_std: [0.005, 0.01, 0.002, 0.02, 0.2],
            remnant_std: 0.03,
            remnant_corner: 2.0,
            tremor_amp: 0.005,
            tremor_band: (8.0, 12.0),
            tremor_jitter: 0.05,
        }
    }
}

/// An operator parameter that cannot describe an operator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("operator parameter `{name}` = {value:?}: {rule}")]
pub struct OperatorError {
    pub name: &'static str,
    pub value: f64,
    pub rule: String,
}

/// The longest delay line [`Operator::new`] builds (2¹⁶ samples, 22 min at 20 ms): a guard
/// for parameters that skipped [`OperatorParams::validate`], never reached by valid ones.
pub const MAX_DELAY_SAMPLES: usize = 1 << 16;

impl OperatorParams {
    /// Checks that these parameters describe an operator sampled at `h` in runs of
    /// `shortest_run` seconds: every value finite; the delay, muscle lag, noise levels,
    /// remnant corner, tremor amplitude and jitter ≥ 0; trim error in [0, 1); the tremor band
    /// ordered, ≥ 0 and at most the Nyquist frequency 1/(2h); the delay shorter than the run.
    pub fn validate(&self, h: f64, shortest_run: f64) -> Result<(), OperatorError> {
        let bad = |name: &'static str, value: f64, rule: String| Err(OperatorError { name, value, rule });
        let all = [
            ("delay", self.delay),
            ("muscle_lag", self.muscle_lag),
            ("k_x", self.k_x),
            ("k_v", self.k_v),
            ("k_phi", self.k_phi),
            ("k_omega", self.k_omega),
            ("k_a", self.k_a),
            ("k_i", self.k_i),
            ("trim_err", self.trim_err),
            ("remnant_std", self.remnant_std),
            ("remnant_corner", self.remnant_corner),
            ("tremor_amp", self.tremor_amp),
            ("tremor_band", self.tremor_band.0),
            ("tremor_band", self.tremor_band.1),
            ("tremor_jitter", self.tremor_jitter),
        ];
        if let Some((name, v)) = all.iter().find(|(_, v)| !v.is_finite()) {
            return bad(name, *v, "must be a finite number".into());
        }
        if let Some(v) = self.obs_std.iter().find(|v| !v.is_finite()) {
            return bad("obs_std", *v, "must be finite numbers".into());
        }
        let non_negative = [
            ("delay", self.delay),
            ("muscle_lag", self.muscle_lag),
            ("trim_err", self.trim_err),
            ("remnant_std", self.remnant_std),
            ("remnant_corner", self.remnant_corner),
            ("tremor_amp", self.tremor_amp),
            ("tremor_band", self.tremor_band.0),
            ("tremor_jitter", self.tremor_jitter),
        ];
        if let Some((name, v)) = non_negative.iter().find(|(_, v)| *v < 0.0) {
            return bad(name, *v, "must be >= 0".into());
        }
        if let Some(v) = self.obs_std.iter().find(|v| **v < 0.0) {
            return bad("obs_std", *v, "every standard deviation must be >= 0".into());
        }
        if self.trim_err >= 1.0 {
            return bad("trim_err", self.trim_err, "must be below 1 (a relative error)".into());
        }
        let (lo, hi) = self.tremor_band;
        if hi < lo {
            return bad(
                "tremor_band",
                hi,
                format!("the upper edge is below the lower edge {lo} Hz"),
            );
        }
        if hi > 0.5 / h {
            return bad(
                "tremor_band",
                hi,
                format!("must be at most the Nyquist frequency {} Hz", 0.5 / h),
            );
        }
        if self.delay >= shortest_run {
            return bad(
                "delay",
                self.delay,
                format!("must be shorter than the run ({shortest_run} s)"),
            );
        }
        Ok(())
    }

    /// The same operator with its five feedback gains scattered by U(1 ± `scatter`) (for
    /// Monte Carlo over operators), drawn from `rng`.
    pub fn scattered(&self, scatter: f64, rng: &mut ChaCha8Rng) -> OperatorParams {
        let mut f = || 1.0 + scatter * (2.0 * rng.random::<f64>() - 1.0);
        OperatorParams {
            k_x: self.k_x * f(),
            k_v: self.k_v * f(),
            k_phi: self.k_phi * f(),
            k_omega: self.k_omega * f(),
            k_a: self.k_a * f(),
            ..*self
        }
    }
}

/// A running operator.
#[derive(Debug, Clone)]
pub struct Operator {
    p: OperatorParams,
    h: f64,
    line: VecDeque<[f64; 5]>,
    f_hat: f64,
    u_h: f64,
    n_m: f64,
    psi: f64,
    f_tremor: f64,
    a: f64,
    am: f64,
    bm: f64,
    rng: ChaCha8Rng,
}

impl Operator {
    /// An operator sampled at `h` who starts trimmed at `holding_force` (with its trim error),
    /// drawing everything from `rng`.
    pub fn new(p: OperatorParams, h: f64, holding_force: f64, mut rng: ChaCha8Rng) -> Self {
        // `as` saturates (NaN → 0); valid parameters give at most a run's length.
        let n = ((p.delay / h).round() as usize).min(MAX_DELAY_SAMPLES);
        let delta = p.trim_err * (2.0 * rng.random::<f64>() - 1.0);
        let f_tremor = p.tremor_band.0 + (p.tremor_band.1 - p.tremor_band.0) * rng.random::<f64>();
        let psi = 2.0 * std::f64::consts::PI * rng.random::<f64>();
        let am = (-2.0 * std::f64::consts::PI * p.remnant_corner * h).exp();
        Operator {
            p,
            h,
            line: std::iter::repeat_n([0.0; 5], n).collect(),
            f_hat: holding_force * (1.0 + delta),
            u_h: holding_force,
            n_m: 0.0,
            psi,
            f_tremor,
            // No lag for T_N = 0 (also −0, for which −h/T_N would be +∞).
            a: if p.muscle_lag > 0.0 {
                (-h / p.muscle_lag).exp()
            } else {
                0.0
            },
            am,
            bm: (1.0 - am * am).sqrt(),
            rng,
        }
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// One sample: the operator perceives [x, ẋ, φ, φ̇, φ̈] (true values; the observation noise
    /// is added here) and returns the force v applied to the cart.
    pub fn step(&mut self, perceived: [f64; 5]) -> f64 {
        let mut seen = perceived;
        for (i, s) in seen.iter_mut().enumerate() {
            *s += self.normal() * self.p.obs_std[i];
        }
        self.line.push_back(seen);
        let q = self.line.pop_front().unwrap_or(seen);
        let p = self.p;
        self.f_hat += self.h * p.k_i * q[0];
        let v_c = self.f_hat + p.k_x * q[0] + p.k_v * q[1] + p.k_phi * q[2] + p.k_omega * q[3] + p.k_a * q[4];
        self.n_m = self.am * self.n_m + self.bm * self.normal() * p.remnant_std;
        self.psi += 2.0 * std::f64::consts::PI * self.f_tremor * self.h + self.normal() * p.tremor_jitter;
        self.u_h = self.a * self.u_h + (1.0 - self.a) * (v_c + self.n_m);
        self.u_h + p.tremor_amp * self.psi.sin()
    }
}
