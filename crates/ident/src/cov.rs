//! The stacked past/future covariance, accumulated in one streaming pass.
//!
//! Every method of this crate needs only Φ = Σ_k W(k) W(k)ᵀ, where the window
//! W(k) = [w(k−p); …; w(k−1); w(k); …; w(k+f−1)], w = [y; u], runs over k = p … N−f of each
//! experiment (p past, f future samples; L = p + f blocks of d = m + r channels).
//!
//! Block (i, j) of Φ is a lagged sum Σ_t w(t) w(t+ℓ)ᵀ, ℓ = j − i, over a window of t that is
//! the full range less at most L samples at each end. So the accumulator keeps, per sample,
//! only the L lagged products of the new sample with the L−1 before it (L·d² multiply–adds),
//! plus copies of the first and the last L samples; the exact window edges are removed when an
//! experiment ends. Memory is O(L·d²), independent of N.
//!
//! Numerics: samples are shifted by the experiment's first sample before accumulating (so
//! that a large operating point does not cancel digits), partial sums are added into the
//! totals every 4096 samples (rounding grows with √(N/4096)·4096 rather than N), each
//! experiment is centered on its own mean (the unknown operating point ỹ is a constant offset,
//! and experiments may have different ones), and the result is scaled so that every channel
//! has unit RMS.

use crate::error::{IdentError, Result};
use crate::history::History;
use nalgebra::DMatrix;

const BLOCK: usize = 4096;

/// The result of the accumulation: centered, scaled Φ and what is needed to undo the scaling.
#[derive(Debug, Clone)]
pub struct StackCovariance {
    /// Outputs m, inputs r, past p, future f.
    pub m: usize,
    pub r: usize,
    pub past: usize,
    pub future: usize,
    /// Σ over windows of W Wᵀ, of the centered data scaled to unit RMS, (L·d)×(L·d).
    pub phi: DMatrix<f64>,
    /// Number of windows summed (over all experiments).
    pub windows: usize,
    /// Number of samples (over all experiments).
    pub samples: usize,
    /// RMS of each channel [y; u] after centering: the scale that was divided out.
    pub scale: Vec<f64>,
    /// Mean of each channel [y; u], per experiment (the operating points).
    pub means: Vec<Vec<f64>>,
}

impl StackCovariance {
    /// Channels per sample, d = m + r.
    pub fn d(&self) -> usize {
        self.m + self.r
    }
    /// Blocks per window, L = p + f.
    pub fn blocks(&self) -> usize {
        self.past + self.future
    }
    /// Row of channel `c` (0..d) at time offset `o` (−p ≤ o < f) in the window vector.
    pub fn index(&self, o: isize, c: usize) -> usize {
        ((o + self.past as isize) as usize) * self.d() + c
    }
}

/// One-pass accumulator of [`StackCovariance`]; push samples, end experiments, finish.
#[derive(Debug, Clone)]
pub struct Accumulator {
    m: usize,
    r: usize,
    d: usize,
    past: usize,
    future: usize,
    l: usize,
    names: Vec<String>,
    // Current experiment.
    t: usize,
    shift: Vec<f64>,
    head: Vec<f64>,
    /// The last L samples, newest first per channel.
    hist: History,
    g_part: Vec<f64>,
    g: Vec<f64>,
    s_part: Vec<f64>,
    s: Vec<f64>,
    w: Vec<f64>,
    // Totals over experiments.
    phi: DMatrix<f64>,
    windows: usize,
    samples: usize,
    sumsq: Vec<f64>,
    means: Vec<Vec<f64>>,
}

impl Accumulator {
    /// Accumulator for m outputs, r inputs, past and future horizons. `names` are the channel
    /// names [outputs…, inputs…] used in error messages.
    pub fn new(m: usize, r: usize, past: usize, future: usize, names: Vec<String>) -> Result<Self> {
        if m == 0 {
            return Err(IdentError::Settings("at least one output is needed".into()));
        }
        if past == 0 || future == 0 {
            return Err(IdentError::Settings(format!(
                "horizons must be >= 1 (past {past}, future {future})"
            )));
        }
        if names.len() != m + r {
            return Err(IdentError::Dimension("channel names do not match m + r".into()));
        }
        let d = m + r;
        let l = past + future;
        Ok(Accumulator {
            m,
            r,
            d,
            past,
            future,
            l,
            names,
            t: 0,
            shift: vec![0.0; d],
            head: vec![0.0; l * d],
            hist: History::new(d, l),
            g_part: vec![0.0; l * d * d],
            g: vec![0.0; l * d * d],
            s_part: vec![0.0; d],
            s: vec![0.0; d],
            w: vec![0.0; d],
            phi: DMatrix::zeros(l * d, l * d),
            windows: 0,
            samples: 0,
            sumsq: vec![0.0; d],
            means: Vec::new(),
        })
    }

    /// Samples needed per experiment: one window, L = p + f.
    pub fn min_samples(&self) -> usize {
        self.l
    }

    /// Adds one sample (outputs y, inputs u) to the current experiment.
    pub fn push(&mut self, y: &[f64], u: &[f64]) -> Result<()> {
        if y.len() != self.m || u.len() != self.r {
            return Err(IdentError::Dimension(format!(
                "sample with {} outputs and {} inputs, expected {} and {}",
                y.len(),
                u.len(),
                self.m,
                self.r
            )));
        }
        let d = self.d;
        for (c, v) in y.iter().chain(u).enumerate() {
            if !v.is_finite() {
                return Err(IdentError::NonFinite {
                    column: self.names[c].clone(),
                    sample: self.t,
                });
            }
            if self.t == 0 {
                self.shift[c] = *v;
            }
            self.w[c] = v - self.shift[c];
        }
        if self.t < self.l {
            self.head[self.t * d..(self.t + 1) * d].copy_from_slice(&self.w);
        }
        self.hist.push(&self.w);
        // G(ℓ) += w(t − ℓ) w(t)ᵀ for ℓ < L: for each channel pair an axpy over the lags.
        let l = self.l;
        for a in 0..d {
            let ha = self.hist.recent(a);
            let lags = ha.len();
            for b in 0..d {
                let wb = self.w[b];
                let g = &mut self.g_part[(a * d + b) * l..(a * d + b) * l + lags];
                for (gv, hv) in g.iter_mut().zip(ha) {
                    *gv += hv * wb;
                }
            }
        }
        for (sp, w) in self.s_part.iter_mut().zip(&self.w) {
            *sp += w;
        }
        self.t += 1;
        if self.t % BLOCK == 0 {
            self.flush();
        }
        Ok(())
    }

    fn flush(&mut self) {
        for (g, p) in self.g.iter_mut().zip(self.g_part.iter_mut()) {
            *g += *p;
            *p = 0.0;
        }
        for (s, p) in self.s.iter_mut().zip(self.s_part.iter_mut()) {
            *s += *p;
            *p = 0.0;
        }
    }

    /// Channel `c` of sample `t` (shifted) of the current experiment, from the head copy or
    /// the newest-first history (which holds the last L samples).
    fn sample(&self, t: usize, c: usize) -> f64 {
        if t < self.l {
            self.head[t * self.d + c]
        } else {
            debug_assert!(t + self.l >= self.t, "sample {t} is no longer buffered");
            self.hist.recent(c)[self.t - 1 - t]
        }
    }

    /// Ends the current experiment: its windows are added to the totals and the next sample
    /// starts a new experiment. An experiment shorter than L samples is an error.
    pub fn end_experiment(&mut self) -> Result<()> {
        let (d, l, tn) = (self.d, self.l, self.t);
        if tn == 0 {
            return Ok(());
        }
        if tn < l {
            return Err(IdentError::TooShort {
                have: tn,
                need: l,
                why: format!(
                    "one window of past {} + future {} samples per experiment",
                    self.past, self.future
                ),
            });
        }
        self.flush();
        let nw = tn - l + 1;
        let mu: Vec<f64> = self.s.iter().map(|s| s / tn as f64).collect();
        // Window sums S_i = Σ_{t=i}^{i+nw−1} w(t) for each block i.
        let mut sw = vec![vec![0.0; d]; l];
        for (i, swi) in sw.iter_mut().enumerate() {
            swi.copy_from_slice(&self.s);
            for t in (0..i).chain(i + nw..tn) {
                for (c, v) in swi.iter_mut().enumerate() {
                    *v -= self.sample(t, c);
                }
            }
        }
        // Blocks (i, j), j ≥ i: G(ℓ) minus the head t < i and the tail t > i + nw − 1.
        let mut blk = DMatrix::<f64>::zeros(d, d);
        for i in 0..l {
            for j in i..l {
                let lag = j - i;
                for a in 0..d {
                    for b in 0..d {
                        blk[(a, b)] = self.g[(a * d + b) * l + lag];
                    }
                }
                for t in (0..i).chain(i + nw..tn - lag) {
                    for a in 0..d {
                        let x = self.sample(t, a);
                        for b in 0..d {
                            blk[(a, b)] -= x * self.sample(t + lag, b);
                        }
                    }
                }
                // Center: Σ (w_i − μ)(w_j − μ)ᵀ = Σ w_i w_jᵀ − μ S_jᵀ − S_i μᵀ + nw μ μᵀ.
                for a in 0..d {
                    for b in 0..d {
                        let v = blk[(a, b)] - mu[a] * sw[j][b] - sw[i][a] * mu[b] + nw as f64 * mu[a] * mu[b];
                        self.phi[(i * d + a, j * d + b)] += v;
                        if j != i {
                            self.phi[(j * d + b, i * d + a)] += v;
                        }
                    }
                }
            }
        }
        for (c, mc) in mu.iter().enumerate() {
            self.sumsq[c] += self.g[(c * d + c) * l] - tn as f64 * mc * mc;
        }
        self.means
            .push(mu.iter().zip(&self.shift).map(|(m, s)| m + s).collect());
        self.windows += nw;
        self.samples += tn;
        // Reset the experiment state.
        self.t = 0;
        self.hist.clear();
        self.g.iter_mut().chain(self.g_part.iter_mut()).for_each(|v| *v = 0.0);
        self.s.iter_mut().chain(self.s_part.iter_mut()).for_each(|v| *v = 0.0);
        Ok(())
    }

    /// Ends the last experiment and returns the scaled covariance.
    pub fn finish(mut self) -> Result<StackCovariance> {
        self.end_experiment()?;
        if self.windows == 0 {
            return Err(IdentError::TooShort {
                have: 0,
                need: self.l,
                why: "no data".into(),
            });
        }
        let mut scale = Vec::with_capacity(self.d);
        for c in 0..self.d {
            let rms = (self.sumsq[c].max(0.0) / self.samples as f64).sqrt();
            let typical = self.means.iter().map(|m| m[c].abs()).fold(0.0, f64::max);
            if rms.is_nan() || rms <= 1e-12 * typical.max(f64::MIN_POSITIVE) {
                return Err(IdentError::Constant(self.names[c].clone()));
            }
            scale.push(rms);
        }
        let (d, l) = (self.d, self.l);
        let inv: Vec<f64> = (0..l * d).map(|k| 1.0 / scale[k % d]).collect();
        let phi = DMatrix::from_fn(l * d, l * d, |i, j| self.phi[(i, j)] * inv[i] * inv[j]);
        Ok(StackCovariance {
            m: self.m,
            r: self.r,
            past: self.past,
            future: self.future,
            phi,
            windows: self.windows,
            samples: self.samples,
            scale,
            means: self.means,
        })
    }
}

/// Accumulates the covariance of in-memory experiments.
pub fn accumulate(data: &[crate::IoData], past: usize, future: usize) -> Result<StackCovariance> {
    let (m, r, _) = crate::data::common_shape(data)?;
    let names = data[0]
        .output_names
        .iter()
        .chain(&data[0].input_names)
        .cloned()
        .collect();
    let mut acc = Accumulator::new(m, r, past, future, names)?;
    let (mut y, mut u) = (vec![0.0; m], vec![0.0; r]);
    for e in data {
        for k in 0..e.len() {
            for (j, v) in y.iter_mut().enumerate() {
                *v = e.y[(k, j)];
            }
            for (j, v) in u.iter_mut().enumerate() {
                *v = e.u[(k, j)];
            }
            acc.push(&y, &u)?;
        }
        acc.end_experiment()?;
    }
    acc.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::IoData;

    /// The streamed Φ equals the direct sum over explicitly built windows of the centered,
    /// scaled data (two experiments with different offsets, one long enough to flush).
    #[test]
    fn streamed_equals_direct() {
        let (p, f) = (3, 2);
        let mk = |n: usize, off: f64, seed: f64| {
            let y = DMatrix::from_fn(n, 2, |k, j| off + ((k as f64 * 0.37 + seed + j as f64).sin() * 3.0));
            let u = DMatrix::from_fn(n, 1, |k, _| (k as f64 * 1.3 + seed).cos() + 0.1 * (k % 7) as f64);
            IoData::new(u, y, 0.1).unwrap()
        };
        let data = [mk(9000, 5.0, 0.2), mk(11, -2.0, 1.0)];
        let cov = accumulate(&data, p, f).unwrap();
        let (d, l) = (3, p + f);
        // Direct: center per experiment, scale by the pooled RMS, sum the windows.
        let mut sumsq = [0.0; 3];
        let mut centered = Vec::new();
        let mut means = Vec::new();
        for e in &data {
            let w = DMatrix::from_fn(e.len(), d, |k, c| if c < 2 { e.y[(k, c)] } else { e.u[(k, 0)] });
            let mu: Vec<f64> = (0..d).map(|c| w.column(c).mean()).collect();
            let wc = DMatrix::from_fn(e.len(), d, |k, c| w[(k, c)] - mu[c]);
            for (c, s) in sumsq.iter_mut().enumerate() {
                *s += wc.column(c).norm_squared();
            }
            centered.push(wc);
            means.push(mu);
        }
        let n: usize = data.iter().map(|e| e.len()).sum();
        let sc: Vec<f64> = sumsq.iter().map(|s| (s / n as f64).sqrt()).collect();
        let mut phi = DMatrix::<f64>::zeros(l * d, l * d);
        for wc in &centered {
            for k in p..=wc.nrows() - f {
                let win = nalgebra::DVector::from_fn(l * d, |i, _| wc[(k - p + i / d, i % d)] / sc[i % d]);
                phi += &win * win.transpose();
            }
        }
        let err = (&phi - &cov.phi).norm() / phi.norm();
        assert!(err < 1e-12, "relative difference {err:.3e}");
        assert_eq!(cov.windows, 9000 - l + 1 + 11 - l + 1);
        // Each experiment's own means, channels [y; u].
        for (got, want) in cov.means.iter().zip(&means) {
            for (a, b) in got.iter().zip(want) {
                assert!((a - b).abs() < 1e-12 * (1.0 + b.abs()), "mean {a} vs {b}");
            }
        }
        assert_eq!(cov.means.len(), 2);
        for (a, b) in cov.scale.iter().zip(&sc) {
            assert!((a - b).abs() < 1e-12 * b);
        }
    }

    #[test]
    fn errors() {
        let mut acc = Accumulator::new(1, 1, 2, 2, vec!["y".into(), "u".into()]).unwrap();
        acc.push(&[1.0], &[0.0]).unwrap();
        assert!(matches!(
            acc.push(&[f64::NAN], &[0.0]),
            Err(IdentError::NonFinite { sample: 1, .. })
        ));
        assert!(matches!(
            acc.clone().finish(),
            Err(IdentError::TooShort { have: 1, need: 4, .. })
        ));
        let mut acc = Accumulator::new(1, 1, 1, 1, vec!["y".into(), "u".into()]).unwrap();
        for k in 0..50 {
            acc.push(&[k as f64], &[3.0]).unwrap();
        }
        assert!(matches!(acc.finish(), Err(IdentError::Constant(c)) if c == "u"));
    }
}
