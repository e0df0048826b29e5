//! The stacked window data's Gram matrix from lagged products, and its Cholesky factor: the
//! fast route to [`StackFactor`] when the data are conditioned well enough for it.
//!
//! With the windows W(k) of [`crate::cov`] (future blocks w(k) … w(k+f−1), then the past
//! w(k−1) … w(k−p), k = p … N−f, L = p + f), every entry of Φ = Σ_k W(k)W(k)ᵀ is a sum
//! Σ_k w_a(k+o₁) w_b(k+o₂) over a range of k, i.e. one lagged product of the record,
//! T_τ[a][b] = Σ_j w_a(j+τ) w_b(j) with τ = o₁ − o₂, minus the terms of the at most L − 1
//! samples at each end of the experiment that fall outside the window range (the Toeplitz
//! structure of the stacked data). So one pass keeps L·d² lagged sums, the per-channel
//! sums and the first and last L samples — O(L·d²) flops per sample instead of the
//! ≈ 2(L·d)² of the square-root update — and Φ is assembled once per experiment.
//!
//! Centering on each experiment's own mean μ (as in [`crate::cov`]): the samples are shifted
//! by the experiment's first sample (so that a large operating point cancels no digits),
//! and Σ (W − μ)(W − μ)ᵀ = Φ − μ sᵀ − s μᵀ + n_w μμᵀ with s the window column sums (the
//! total sum minus the end samples outside the range). Experiments are added; the columns
//! are scaled to unit RMS; R is the Cholesky factor of the result (RᵀR = Φ), the same R as
//! the square-root accumulator's up to the signs of its rows.
//!
//! Digits: forming Φ squares the condition number (κ(Φ) = κ(R)²; the reason the crate works
//! in square-root form, see [`crate::cov`]). The computed R is the exact factor of Φ + E with
//! ‖E‖ ≲ u·g·‖Φ‖: u the unit roundoff, g = ρ·q for a Cholesky factorization of dimension
//! q = L·d (Higham 2002, Theorem 10.3) of a Gram matrix whose centering cancelled a factor ρ =
//! max over channels of Σ w²/Σ (w − μ)² (the shifted sums are accumulated in blocks of at most
//! 1024 terms per partial sum, whose rounding is of lower order). Every regression computed
//! from R then has relative error ≲ κ(R)²·u·g, and [`accumulate`] reports that bound;
//! [`crate::cov::accumulate_record`] keeps the result only when it is at most
//! [`GRAM_TOLERANCE`] (κ(R) from the singular values of R), else it accumulates the square-root
//! form in a second pass.
//!
//! Threads: the pass's samples are gathered into columnar blocks of [`BLOCK`] samples (each
//! with the L − 1 samples before it, so that blocks are independent), which go round-robin
//! to worker threads with their own partial sums, added in worker order at the end of each
//! experiment (deterministic). The lagged sums of a block are dot products of shifted
//! columns ([`crate::lagged`]).

use crate::cov::{Accumulation, StackFactor};
use crate::error::{IdentError, Result};
use crate::pool::Pool;
use crate::record::{Event, Record};
use crate::scaling::Scaling;
use nalgebra::DMatrix;
use std::sync::mpsc::{channel, Receiver};

/// The largest κ(R)²·u·g at which the Gram route is kept: its regressions then agree with
/// the square-root ones to about eight digits, far below the statistical error of any
/// estimate.
pub const GRAM_TOLERANCE: f64 = 1e-8;

/// Samples per block of lagged products.
pub const BLOCK: usize = 8192;

/// The result of the Gram route: the factor (None when the Cholesky factorization failed:
/// Φ is not numerically positive definite) and the error bound κ(R)²·u·g (∞ without a
/// factor).
#[derive(Debug, Clone)]
pub struct GramFactor {
    pub factor: Option<StackFactor>,
    pub bound: f64,
    /// κ(R) (∞ without a factor) and the growth factor g.
    pub condition: f64,
    pub growth: f64,
}

/// Per-experiment sums of one worker: T_τ[a][b] at (a·d + b)·L + τ, and Σ w_c.
struct Sums {
    lagged: Vec<f64>,
    sum: Vec<f64>,
}

/// Adds the lagged products and sums of the n new samples of a block to `acc`.
fn lagged_block(buf: &[f64], n: usize, d: usize, l: usize, acc: &mut Sums) {
    let h = l - 1;
    let stride = buf.len() / d;
    for a in 0..d {
        let xa = &buf[a * stride + h..a * stride + h + n];
        acc.sum[a] += xa.iter().sum::<f64>();
        for b in 0..d {
            let xb = &buf[b * stride..b * stride + h + n];
            let at = (a * d + b) * l;
            crate::lagged::add_lagged(xa, xb, h, &mut acc.lagged[at..at + l]);
        }
    }
}

/// One pass: lagged sums, assembled per experiment; see the module docs.
struct GramAccumulator {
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
    /// The first L samples (shifted), sample-major.
    head: Vec<f64>,
    /// Columnar block: d columns of H + BLOCK, the first H the samples before it.
    buf: Vec<f64>,
    filled: usize,
    /// Workers adding the lagged products of a columnar block (d columns of H + n samples,
    /// H = L − 1 history) and n to their partial sums.
    workers: Pool<(Vec<f64>, usize), Sums>,
    /// Blocks the workers are done with, for reuse.
    free: Receiver<Vec<f64>>,
    // Totals.
    gram: DMatrix<f64>,
    windows: usize,
    samples: usize,
    sumsq: Vec<f64>,
    means: Vec<Vec<f64>>,
    cancel: f64,
    /// Largest |value| per channel (for the constant-channel test).
    magnitudes: Vec<f64>,
}

impl GramAccumulator {
    fn new(m: usize, r: usize, past: usize, future: usize, names: Vec<String>) -> Result<Self> {
        crate::cov::check_window_shape(m, r, past, future, &names)?;
        let (d, l) = (m + r, past + future);
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, 4);
        let (free_tx, free) = channel();
        let workers = Pool::new(
            threads,
            "lagged-product",
            move || Sums {
                lagged: vec![0.0; l * d * d],
                sum: vec![0.0; d],
            },
            move |acc: &mut Sums, (buf, n): (Vec<f64>, usize)| {
                lagged_block(&buf, n, d, l, acc);
                let _ = free_tx.send(buf);
            },
        );
        Ok(GramAccumulator {
            m,
            r,
            d,
            past,
            future,
            l,
            names,
            t: 0,
            shift: vec![0.0; d],
            head: Vec::with_capacity(l * d),
            buf: vec![0.0; d * (l - 1 + BLOCK)],
            filled: 0,
            workers,
            free,
            gram: DMatrix::zeros(l * d, l * d),
            windows: 0,
            samples: 0,
            sumsq: vec![0.0; d],
            means: Vec::new(),
            cancel: 1.0,
            magnitudes: vec![0.0; d],
        })
    }

    fn stride(&self) -> usize {
        self.l - 1 + BLOCK
    }

    /// Rows of a pass block: outputs `y` (rows × m) and inputs `u` (rows × r), row-major.
    fn push_rows(&mut self, y: &[f64], u: &[f64]) -> Result<()> {
        let (m, r, d) = (self.m, self.r, self.d);
        let rows = crate::record::whole_samples(y, u, m, r)?;
        let (h, stride) = (self.l - 1, self.stride());
        let mut row = 0;
        while row < rows {
            let take = (BLOCK - self.filled).min(rows - row);
            let base = h + self.filled;
            for c in 0..d {
                let (src, width, at) = if c < m { (y, m, c) } else { (u, r, c - m) };
                let col = &mut self.buf[c * stride + base..c * stride + base + take];
                for (k, w) in col.iter_mut().enumerate() {
                    *w = src[(row + k) * width + at];
                }
            }
            // The first non-finite value in sample order, channels [y; u].
            if (0..d).any(|c| {
                !self.buf[c * stride + base..c * stride + base + take]
                    .iter()
                    .all(|v| v.is_finite())
            }) {
                for k in 0..take {
                    for c in 0..d {
                        if !self.buf[c * stride + base + k].is_finite() {
                            return Err(IdentError::NonFinite {
                                column: self.names[c].clone(),
                                sample: self.t + k,
                            });
                        }
                    }
                }
            }
            for c in 0..d {
                let col = &mut self.buf[c * stride + base..c * stride + base + take];
                self.magnitudes[c] = col.iter().fold(self.magnitudes[c], |a, v| a.max(v.abs()));
                if self.t == 0 {
                    self.shift[c] = col[0];
                }
                let s = self.shift[c];
                col.iter_mut().for_each(|w| *w -= s);
            }
            for k in 0..take.min(self.l.saturating_sub(self.t)) {
                for c in 0..d {
                    self.head.push(self.buf[c * stride + base + k]);
                }
            }
            self.t += take;
            self.filled += take;
            row += take;
            if self.filled == BLOCK {
                self.send_block()?;
            }
        }
        Ok(())
    }

    /// Sends the filled block to a worker; the next block starts with its last H samples.
    fn send_block(&mut self) -> Result<()> {
        if self.filled == 0 {
            return Ok(());
        }
        let (h, stride, d) = (self.l - 1, self.stride(), self.d);
        let mut next = self.free.try_recv().unwrap_or_else(|_| vec![0.0; d * stride]);
        for c in 0..d {
            let end = c * stride + h + self.filled;
            next[c * stride..c * stride + h].copy_from_slice(&self.buf[end - h..end]);
        }
        let full = std::mem::replace(&mut self.buf, next);
        self.workers.send((full, self.filled))?;
        self.filled = 0;
        Ok(())
    }

    /// Ends the current experiment: its window Gram matrix, centered on its mean, is added.
    fn end_experiment(&mut self) -> Result<()> {
        let (d, l, n) = (self.d, self.l, self.t);
        if n == 0 {
            return Ok(());
        }
        if n < l {
            return Err(IdentError::TooShort {
                have: n,
                need: l,
                why: format!(
                    "one window of past {} + future {} samples per experiment",
                    self.past, self.future
                ),
            });
        }
        // The last L − 1 samples, sample-major, before the block goes.
        let (h, stride) = (l - 1, self.stride());
        let mut tail = vec![0.0; h * d];
        for i in 0..h {
            for c in 0..d {
                tail[i * d + c] = self.buf[c * stride + self.filled + i];
            }
        }
        self.send_block()?;
        let mut lagged = vec![0.0; l * d * d];
        let mut sum = vec![0.0; d];
        for part in self.workers.take()? {
            for (a, b) in lagged.iter_mut().zip(&part.lagged) {
                *a += b;
            }
            for (a, b) in sum.iter_mut().zip(&part.sum) {
                *a += b;
            }
        }
        // The next experiment starts with no samples before it (zero history).
        for c in 0..d {
            self.buf[c * stride..c * stride + h].iter_mut().for_each(|v| *v = 0.0);
        }
        self.add_windows(&lagged, &sum, &tail);
        self.t = 0;
        self.head.clear();
        Ok(())
    }

    /// Assembles the experiment's centered window Gram matrix (see the module docs) and adds
    /// it to the total.
    fn add_windows(&mut self, lagged: &[f64], sum: &[f64], tail: &[f64]) {
        let (d, l, p, f, n) = (self.d, self.l, self.past, self.future, self.t);
        let h = l - 1;
        // Sample j (0-based) of channel c: from the head (j < L) or the tail (j ≥ N − H).
        let head = &self.head;
        let at = |j: usize, c: usize| -> f64 {
            if j < l {
                head[j * d + c]
            } else {
                tail[(j - (n - h)) * d + c]
            }
        };
        let tsum = |tau: usize, a: usize, b: usize| lagged[(a * d + b) * l + tau];
        let nw = n - l + 1;
        let mu: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
        // Window offsets in column order (future 0…f−1, then −1…−p).
        let offsets: Vec<isize> = (0..f as isize).chain((1..=p as isize).map(|i| -i)).collect();
        // Column sums over the windows: total minus the samples before p + o and after N − f + o.
        let colsum = |o: isize, c: usize| -> f64 {
            let lo = (p as isize + o) as usize;
            let hi = (n as isize - f as isize + o) as usize;
            let mut s = sum[c];
            for j in 0..lo {
                s -= at(j, c);
            }
            for j in hi + 1..n {
                s -= at(j, c);
            }
            s
        };
        let q = l * d;
        let cols: Vec<(isize, usize)> = offsets.iter().flat_map(|&o| (0..d).map(move |c| (o, c))).collect();
        let sums: Vec<f64> = cols.iter().map(|&(o, c)| colsum(o, c)).collect();
        for i in 0..q {
            for j in i..q {
                // Order the pair so that o1 ≥ o2.
                let ((o1, c1), (o2, c2)) = if cols[i].0 >= cols[j].0 {
                    (cols[i], cols[j])
                } else {
                    (cols[j], cols[i])
                };
                let tau = (o1 - o2) as usize;
                // Σ_{j2 = p+o2}^{N−f+o2} w_c1(j2 + τ) w_c2(j2): the full lagged sum minus the
                // head j2 < p + o2 and the tail j2 > N − f + o2.
                let mut g = tsum(tau, c1, c2);
                for j2 in 0..(p as isize + o2) as usize {
                    g -= at(j2 + tau, c1) * at(j2, c2);
                }
                for j2 in (n as isize - f as isize + o2 + 1) as usize..n - tau {
                    g -= at(j2 + tau, c1) * at(j2, c2);
                }
                let (si, sj) = (sums[i], sums[j]);
                let (mi, mj) = (mu[cols[i].1], mu[cols[j].1]);
                let centered = g - mi * sj - si * mj + nw as f64 * mi * mj;
                self.gram[(i, j)] += centered;
                if i != j {
                    self.gram[(j, i)] += centered;
                }
            }
        }
        for (c, mc) in mu.iter().enumerate() {
            let raw = tsum(0, c, c);
            let centered = raw - n as f64 * mc * mc;
            self.sumsq[c] += centered;
            if centered > 0.0 {
                self.cancel = self.cancel.max(raw / centered);
            }
        }
        self.means
            .push(mu.iter().zip(&self.shift).map(|(m, s)| m + s).collect());
        self.windows += nw;
        self.samples += n;
    }

    fn finish(mut self) -> Result<GramFactor> {
        self.end_experiment()?;
        if self.windows == 0 {
            return Err(IdentError::TooShort {
                have: 0,
                need: self.l,
                why: "no data".into(),
            });
        }
        let scale = crate::cov::channel_scales(&self.sumsq, self.samples, &self.magnitudes, &self.names)?;
        let (d, q) = (self.d, self.l * self.d);
        let phi = DMatrix::from_fn(q, q, |i, j| self.gram[(i, j)] / (scale[i % d] * scale[j % d]));
        let growth = self.cancel * q as f64;
        let Some(chol) = phi.cholesky() else {
            return Ok(GramFactor {
                factor: None,
                bound: f64::INFINITY,
                condition: f64::INFINITY,
                growth,
            });
        };
        let factor = chol.l().transpose();
        let sv = factor.singular_values();
        let (smax, smin) = (sv.max(), sv.min());
        let condition = if smin > 0.0 { smax / smin } else { f64::INFINITY };
        let bound = condition * condition * (f64::EPSILON / 2.0) * growth;
        Ok(GramFactor {
            factor: Some(StackFactor {
                m: self.m,
                r: self.r,
                past: self.past,
                future: self.future,
                factor,
                windows: self.windows,
                samples: self.samples,
                scale,
                means: self.means,
                accumulation: Accumulation::Gram { condition, bound },
            }),
            bound,
            condition,
            growth,
        })
    }
}

/// The Gram route over a record for past p and future f (one pass), without the acceptance
/// check of [`crate::cov::accumulate_record`]: the factor (if Φ is numerically positive
/// definite) and its error bound. The record is scaled first ([`crate::scaling`]); the factor's
/// scales and means are in its units.
pub fn accumulate(data: &dyn Record, past: usize, future: usize) -> Result<GramFactor> {
    crate::cov::check_record_windows(data, past, future)?;
    let scaling = Scaling::of(data)?;
    if scaling.is_identity() {
        return accumulate_as_is(data, past, future);
    }
    let mut g = accumulate_as_is(&scaling.record(data)?, past, future)?;
    if let Some(f) = g.factor.as_mut() {
        crate::cov::factor_to_units(f, &scaling);
    }
    Ok(g)
}

/// [`accumulate`] on the record as it is (no scaling).
pub(crate) fn accumulate_as_is(data: &dyn Record, past: usize, future: usize) -> Result<GramFactor> {
    let (m, r) = data.channels();
    let mut acc = GramAccumulator::new(m, r, past, future, data.names())?;
    data.pass(&mut |ev| match ev {
        Event::Samples { y, u } => acc.push_rows(y, u),
        Event::End => acc.end_experiment(),
    })?;
    acc.finish()
}
