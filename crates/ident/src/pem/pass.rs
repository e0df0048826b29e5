//! The passes over the data of the refinement: statistics, the cost, and the square-root
//! Jacobian by sensitivity recursions.
//!
//! With e(k) = y(k) − C x(k) − D u(k) and x(k+1) = Ã x(k) + B̃ u(k) + K y(k) (Ã = A − K C,
//! B̃ = B − K D; K = 0 for the simulation error), the sensitivity ψᵢ = ∂x/∂θᵢ of a direction
//! (δA, δB, δC, δD, δK) obeys
//!   ψᵢ(k+1) = Ã ψᵢ(k) + (δA − K δC) x(k) + (δB − K δD) u(k) + δK e(k),
//!   ∂e/∂θᵢ(k) = −(C ψᵢ(k) + δC x(k) + δD u(k)),
//! and the sensitivity to the initial state x(0) of an experiment is Ãᵏ. The rows
//! [∂e/∂θ, e] are streamed into the triangular factor of the Jacobian (the blocked
//! Householder update of [`crate::qrupdate`]), so the Gauss–Newton normal equations are
//! never formed and memory does not grow with the number of samples.

#![allow(clippy::needless_range_loop)] // index loops over small matrices, as in the formulas

use super::param::{Direction, Inner};
use crate::error::{IdentError, Result};
use crate::record::{Event, Record};
use crate::validate::{ResidualSums, ResidualTests};
use nalgebra::{DMatrix, DVector};
use washout_core::StateSpace;

/// Centring and scaling of the samples: per-experiment means [y; u] and pooled RMS.
#[derive(Debug, Clone)]
pub(crate) struct Units {
    pub means: Vec<Vec<f64>>,
    pub scale: Vec<f64>,
    pub m: usize,
    pub r: usize,
}

impl Units {
    /// A model in data units (deviations from the means) in these units: B S_u, S_y⁻¹ C,
    /// S_y⁻¹ D S_u, K S_y (the state is unchanged).
    pub fn to_inner(&self, model: &StateSpace, k: &DMatrix<f64>) -> Inner {
        let (sy, su) = self.scales();
        let sy_inv = DMatrix::from_diagonal(&sy.map(|s| 1.0 / s));
        let su = DMatrix::from_diagonal(&su);
        Inner {
            a: model.a().clone(),
            b: model.b() * &su,
            c: &sy_inv * model.c(),
            d: &sy_inv * model.d() * &su,
            k: k * DMatrix::from_diagonal(&sy),
        }
    }

    /// The inverse of [`Units::to_inner`]: the discrete-time model (sampling time `dt`) and
    /// its K in data units.
    pub fn to_data(&self, inner: &Inner, dt: f64) -> Result<(StateSpace, DMatrix<f64>)> {
        let (sy, su) = self.scales();
        let sy_inv = DMatrix::from_diagonal(&sy.map(|s| 1.0 / s));
        let su_inv = DMatrix::from_diagonal(&su.map(|s| 1.0 / s));
        let sy = DMatrix::from_diagonal(&sy);
        let model = StateSpace::discrete(
            inner.a.clone(),
            &inner.b * &su_inv,
            &sy * &inner.c,
            &sy * &inner.d * &su_inv,
            dt,
        )?;
        Ok((model, &inner.k * sy_inv))
    }

    /// The output and input scales (RMS).
    fn scales(&self) -> (DVector<f64>, DVector<f64>) {
        (
            DVector::from_column_slice(&self.scale[..self.m]),
            DVector::from_column_slice(&self.scale[self.m..]),
        )
    }

    fn apply(&self, exp: usize, y: &[f64], u: &[f64], ys: &mut [f64], us: &mut [f64]) {
        let mu = &self.means[exp.min(self.means.len() - 1)];
        for o in 0..self.m {
            ys[o] = (y[o] - mu[o]) / self.scale[o];
        }
        for j in 0..self.r {
            us[j] = (u[j] - mu[self.m + j]) / self.scale[self.m + j];
        }
    }
}

/// Per-experiment lengths, means and the pooled RMS about them (`given` means replace the
/// computed ones). One pass.
pub(crate) fn stats(data: &dyn Record, given: Option<&[Vec<f64>]>, names: &[String]) -> Result<(Units, Vec<usize>)> {
    let (m, r) = data.channels();
    let d = m + r;
    let mut lens = Vec::new();
    let mut sums: Vec<Vec<f64>> = Vec::new();
    let mut cur = vec![0.0; d];
    let mut count = 0usize;
    // Shifted sums (by the first sample) so that a large offset does not cancel digits.
    let mut shift = vec![0.0; d];
    let mut sq: Vec<Vec<f64>> = Vec::new();
    let mut cur_sq = vec![0.0; d];
    data.pass(&mut |ev| {
        match ev {
            Event::Samples { y, u } => {
                let rows = y.len() / m;
                for t in 0..rows {
                    for c in 0..d {
                        let v = if c < m { y[t * m + c] } else { u[t * r + c - m] };
                        if !v.is_finite() {
                            return Err(IdentError::NonFinite {
                                column: names.get(c).cloned().unwrap_or_default(),
                                sample: count,
                            });
                        }
                        if count == 0 {
                            shift[c] = v;
                        }
                        let w = v - shift[c];
                        cur[c] += w;
                        cur_sq[c] += w * w;
                    }
                    count += 1;
                }
            }
            Event::End => {
                if count > 0 {
                    lens.push(count);
                    sums.push(cur.iter().zip(&shift).map(|(s, sh)| s / count as f64 + sh).collect());
                    sq.push(
                        cur_sq
                            .iter()
                            .zip(&cur)
                            .map(|(ss, s)| ss - s * s / count as f64)
                            .collect(),
                    );
                }
                cur.fill(0.0);
                cur_sq.fill(0.0);
                count = 0;
            }
        }
        Ok(())
    })?;
    if count > 0 {
        lens.push(count);
        sums.push(cur.iter().zip(&shift).map(|(s, sh)| s / count as f64 + sh).collect());
        sq.push(
            cur_sq
                .iter()
                .zip(&cur)
                .map(|(ss, s)| ss - s * s / count as f64)
                .collect(),
        );
    }
    let total: usize = lens.iter().sum();
    if total == 0 {
        return Err(IdentError::TooShort {
            have: 0,
            need: 1,
            why: "refinement needs data".into(),
        });
    }
    let means = match given {
        Some(g) => {
            if g.len() != lens.len() || g.iter().any(|v| v.len() != d) {
                return Err(IdentError::Dimension(format!(
                    "{} sets of channel means for {} experiments of {d} channels",
                    g.len(),
                    lens.len()
                )));
            }
            g.to_vec()
        }
        None => sums.clone(),
    };
    let mut scale = vec![0.0; d];
    for (e, len) in lens.iter().enumerate() {
        for c in 0..d {
            // Σ (v − μ_given)² = Σ (v − μ)² + n (μ − μ_given)².
            let diff = sums[e][c] - means[e][c];
            scale[c] += sq[e][c].max(0.0) + *len as f64 * diff * diff;
        }
    }
    for (c, s) in scale.iter_mut().enumerate() {
        *s = (*s / total as f64).sqrt();
        if !(*s > 0.0 && s.is_finite()) {
            return Err(IdentError::Constant(names.get(c).cloned().unwrap_or_default()));
        }
    }
    Ok((Units { means, scale, m, r }, lens))
}

/// The error and state recursions of a model, row-major:
/// e = y − C x − D u, x⁺ = Ã x + B̃ u + K y (Ã = A − K C, B̃ = B − K D).
struct Recursion {
    n: usize,
    m: usize,
    r: usize,
    at: Vec<f64>,
    bt: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
    k: Vec<f64>,
}

impl Recursion {
    fn new(model: &Inner) -> Self {
        let row_major = |mat: &DMatrix<f64>| -> Vec<f64> { mat.transpose().as_slice().to_vec() };
        Recursion {
            n: model.n(),
            m: model.m(),
            r: model.r(),
            at: row_major(&(&model.a - &model.k * &model.c)),
            bt: row_major(&(&model.b - &model.k * &model.d)),
            c: row_major(&model.c),
            d: row_major(&model.d),
            k: row_major(&model.k),
        }
    }

    /// e = y − C x − D u.
    #[inline]
    fn error(&self, x: &[f64], u: &[f64], y: &[f64], e: &mut [f64]) {
        let (n, r) = (self.n, self.r);
        for o in 0..self.m {
            let mut v = y[o];
            for b in 0..n {
                v -= self.c[o * n + b] * x[b];
            }
            for j in 0..r {
                v -= self.d[o * r + j] * u[j];
            }
            e[o] = v;
        }
    }

    /// xn = Ã x + B̃ u + K y.
    #[inline]
    fn advance(&self, x: &[f64], u: &[f64], y: &[f64], xn: &mut [f64]) {
        let (n, m, r) = (self.n, self.m, self.r);
        for a in 0..n {
            let mut v = 0.0;
            for b in 0..n {
                v += self.at[a * n + b] * x[b];
            }
            for j in 0..r {
                v += self.bt[a * r + j] * u[j];
            }
            for o in 0..m {
                v += self.k[a * m + o] * y[o];
            }
            xn[a] = v;
        }
    }
}

/// What a cost pass returns.
#[derive(Debug, Clone)]
pub(crate) struct Cost {
    /// Σ‖e‖² over all samples (scaled units).
    pub total: f64,
    /// Per output: Σ e², and Σ (y − ȳ)² of the centred, scaled output.
    pub per_output: Vec<f64>,
    pub output_var: Vec<f64>,
    pub samples: usize,
    /// Σ e eᵀ (scaled units).
    pub ee: DMatrix<f64>,
    /// Σ x xᵀ / N of the states (for normalizing the state basis).
    pub xx: DMatrix<f64>,
    /// The residual tests of [`crate::validate`] on the errors (None without lags, or with
    /// too few samples for them).
    pub tests: Option<ResidualTests>,
}

/// The residuals of `model` from initial states `x0` (one per experiment): cost and
/// statistics; `lags` > 0 also correlates inputs with past residuals.
pub(crate) fn cost(data: &dyn Record, units: &Units, model: &Inner, x0: &[Vec<f64>], lags: usize) -> Result<Cost> {
    let (n, m, r) = (model.n(), units.m, units.r);
    let rec = Recursion::new(model);
    let (mut ys, mut us) = (vec![0.0; m], vec![0.0; r]);
    let mut x = x0.first().cloned().unwrap_or_else(|| vec![0.0; n]);
    let mut xn = vec![0.0; n];
    let mut e = vec![0.0; m];
    let mut out = Cost {
        total: 0.0,
        per_output: vec![0.0; m],
        output_var: vec![0.0; m],
        samples: 0,
        ee: DMatrix::zeros(m, m),
        xx: DMatrix::zeros(n, n),
        tests: None,
    };
    let mut ysum = vec![0.0; m];
    let mut ysq = vec![0.0; m];
    let mut sums = (lags > 0).then(|| ResidualSums::new(m, r, lags));
    let mut exp = 0usize;
    let mut fresh = true;
    data.pass(&mut |ev| {
        match ev {
            Event::Samples { y, u } => {
                if fresh {
                    x.copy_from_slice(&x0[exp.min(x0.len() - 1)]);
                    fresh = false;
                }
                let rows = y.len() / m;
                for t in 0..rows {
                    units.apply(exp, &y[t * m..(t + 1) * m], &u[t * r..(t + 1) * r], &mut ys, &mut us);
                    rec.error(&x, &us, &ys, &mut e);
                    for o in 0..m {
                        out.per_output[o] += e[o] * e[o];
                        ysum[o] += ys[o];
                        ysq[o] += ys[o] * ys[o];
                    }
                    for i in 0..m {
                        for j in 0..m {
                            out.ee[(i, j)] += e[i] * e[j];
                        }
                    }
                    for i in 0..n {
                        for j in 0..n {
                            out.xx[(i, j)] += x[i] * x[j];
                        }
                    }
                    if let Some(s) = sums.as_mut() {
                        s.push(&e, &us);
                    }
                    rec.advance(&x, &us, &ys, &mut xn);
                    std::mem::swap(&mut x, &mut xn);
                    out.samples += 1;
                }
                if !x.iter().all(|v| v.is_finite()) {
                    return Err(IdentError::Internal("the model's state diverged".into()));
                }
            }
            Event::End => {
                if !fresh {
                    exp += 1;
                    if let Some(s) = sums.as_mut() {
                        s.end_experiment();
                    }
                }
                fresh = true;
            }
        }
        Ok(())
    })?;
    let nn = out.samples.max(1) as f64;
    out.total = out.per_output.iter().sum();
    for o in 0..m {
        out.output_var[o] = ysq[o] - ysum[o] * ysum[o] / nn;
    }
    out.xx /= nn;
    out.tests = sums.and_then(|s| s.finish().ok());
    Ok(out)
}

/// The paired comparison of two models' errors on the same samples: the mean of
/// d(k) = ‖e_a(k)‖² − ‖e_b(k)‖² and its standard error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paired {
    /// Mean of d(k) (scaled units, per sample): negative when `a` has the smaller errors.
    pub mean: f64,
    /// Standard error of `mean`: √(Ω / N) with Ω the long-run variance of d (Bartlett
    /// kernel of bandwidth ⌈√N_e⌉ per experiment, Newey & West 1987): the errors of a
    /// simulation are strongly autocorrelated, and the plain sample variance would
    /// understate the uncertainty.
    pub std_error: f64,
    pub samples: usize,
}

/// Per-experiment sums of the paired differences for the long-run variance.
struct LagSums {
    lags: usize,
    /// The last `lags` differences, newest first.
    recent: std::collections::VecDeque<f64>,
    /// The first `lags` differences of the experiment.
    first: Vec<f64>,
    /// Σ d(k) d(k − j), j = 0..=lags.
    prod: Vec<f64>,
    sum: f64,
    n: usize,
}

impl LagSums {
    fn new(lags: usize) -> Self {
        LagSums {
            lags,
            recent: std::collections::VecDeque::with_capacity(lags + 1),
            first: Vec::with_capacity(lags),
            prod: vec![0.0; lags + 1],
            sum: 0.0,
            n: 0,
        }
    }

    fn push(&mut self, d: f64) {
        self.prod[0] += d * d;
        for (j, &old) in self.recent.iter().enumerate() {
            self.prod[j + 1] += d * old;
        }
        self.recent.push_front(d);
        self.recent.truncate(self.lags);
        if self.first.len() < self.lags {
            self.first.push(d);
        }
        self.sum += d;
        self.n += 1;
    }

    /// Σ_j w_j Σ_k (d(k) − μ)(d(k − j) − μ) over the experiment's samples (w_0 = 1, the
    /// Bartlett weights 2 (1 − j/(L+1)) for j ≥ 1) with μ the pooled mean.
    fn long_run(&self, mu: f64) -> f64 {
        let lags = self.lags.min(self.n.saturating_sub(1));
        let mut total = 0.0;
        // Σ_{k≥j} d(k) = sum − (first j); Σ_{k≤N−1−j} d(k) = sum − (last j).
        let (mut head, mut tail) = (0.0, 0.0);
        for j in 0..=lags {
            if j > 0 {
                head += self.first.get(j - 1).copied().unwrap_or(0.0);
                tail += self.recent.get(j - 1).copied().unwrap_or(0.0);
            }
            let pairs = (self.n - j) as f64;
            let centred = self.prod[j] - mu * ((self.sum - head) + (self.sum - tail)) + pairs * mu * mu;
            let w = if j == 0 {
                1.0
            } else {
                2.0 * (1.0 - j as f64 / (lags as f64 + 1.0))
            };
            total += w * centred;
        }
        total
    }
}

/// The paired comparison of models `a` and `b` (initial states `xa`, `xb`) on `data`.
pub(crate) fn paired(
    data: &dyn Record,
    units: &Units,
    (a, xa): (&Inner, &[Vec<f64>]),
    (b, xb): (&Inner, &[Vec<f64>]),
) -> Result<Paired> {
    let (m, r) = (units.m, units.r);
    let lens = data.lengths()?;
    let recs = [Recursion::new(a), Recursion::new(b)];
    let x0s = [xa, xb];
    let (mut ys, mut us) = (vec![0.0; m], vec![0.0; r]);
    let mut x = [vec![0.0; a.n()], vec![0.0; b.n()]];
    let mut xn = x.clone();
    let mut e = vec![0.0; m];
    let mut done: Vec<LagSums> = Vec::new();
    let mut cur: Option<LagSums> = None;
    let mut exp = 0usize;
    data.pass(&mut |ev| {
        match ev {
            Event::Samples { y, u } => {
                if cur.is_none() {
                    for i in 0..2 {
                        x[i].copy_from_slice(&x0s[i][exp.min(x0s[i].len() - 1)]);
                    }
                    let len = lens.get(exp).copied().unwrap_or(0);
                    cur = Some(LagSums::new(((len as f64).sqrt().ceil() as usize).min(len / 4).max(1)));
                }
                let sums = cur.as_mut().expect("set above");
                for t in 0..y.len() / m {
                    units.apply(exp, &y[t * m..(t + 1) * m], &u[t * r..(t + 1) * r], &mut ys, &mut us);
                    let mut d = 0.0;
                    for i in 0..2 {
                        recs[i].error(&x[i], &us, &ys, &mut e);
                        let sq: f64 = e.iter().map(|v| v * v).sum();
                        d += if i == 0 { sq } else { -sq };
                        recs[i].advance(&x[i], &us, &ys, &mut xn[i]);
                        std::mem::swap(&mut x[i], &mut xn[i]);
                    }
                    sums.push(d);
                }
                if !x.iter().flatten().all(|v| v.is_finite()) {
                    return Err(IdentError::Internal("a model's state diverged".into()));
                }
            }
            Event::End => {
                if let Some(s) = cur.take() {
                    done.push(s);
                    exp += 1;
                }
            }
        }
        Ok(())
    })?;
    done.extend(cur.take());
    let n: usize = done.iter().map(|s| s.n).sum();
    if n < 2 {
        return Err(IdentError::TooShort {
            have: n,
            need: 2,
            why: "a paired comparison of two models".into(),
        });
    }
    let mu = done.iter().map(|s| s.sum).sum::<f64>() / n as f64;
    let omega = (done.iter().map(|s| s.long_run(mu)).sum::<f64>() / n as f64).max(0.0);
    Ok(Paired {
        mean: mu,
        std_error: (omega / n as f64).sqrt(),
        samples: n,
    })
}

/// Rows per block of the Jacobian factor update.
const BLOCK: usize = 256;

/// The triangular factor R of [J e] (J = ∂e/∂θ, one row per sample and output), columns:
/// the initial states of the experiments (n each, in order), then the directions, then e.
pub(crate) fn jacobian(
    data: &dyn Record,
    units: &Units,
    model: &Inner,
    dirs: &[Direction],
    x0: &[Vec<f64>],
) -> Result<DMatrix<f64>> {
    let (n, m, r) = (model.n(), units.m, units.r);
    let p = dirs.len();
    let ne = x0.len() * n;
    let cols = ne + p + 1;
    let q = n + r + m;
    // G[(a·q + c)·p + i] and H[(o·q + c)·p + i]: the forcing of ψᵢ and the direct term of
    // ∂e/∂θᵢ by s = [x; u; e], laid out so that the inner loops run over the directions.
    let mut g = vec![0.0; n * q * p];
    let mut h = vec![0.0; m * q * p];
    for (i, dir) in dirs.iter().enumerate() {
        let gx = &dir.a - &model.k * &dir.c;
        let gu = &dir.b - &model.k * &dir.d;
        for a in 0..n {
            for c in 0..n {
                g[(a * q + c) * p + i] = gx[(a, c)];
            }
            for c in 0..r {
                g[(a * q + n + c) * p + i] = gu[(a, c)];
            }
            for c in 0..m {
                g[(a * q + n + r + c) * p + i] = dir.k[(a, c)];
            }
        }
        for o in 0..m {
            for c in 0..n {
                h[(o * q + c) * p + i] = dir.c[(o, c)];
            }
            for c in 0..r {
                h[(o * q + n + c) * p + i] = dir.d[(o, c)];
            }
        }
    }
    let rec = Recursion::new(model);
    let (atv, cv) = (&rec.at, &rec.c);
    let mut rf = DMatrix::zeros(cols, cols);
    let mut block = DMatrix::zeros(BLOCK, cols);
    let mut filled = 0usize;
    let (mut ys, mut us) = (vec![0.0; m], vec![0.0; r]);
    let mut s = vec![0.0; q];
    let mut x = vec![0.0; n];
    let mut xn = vec![0.0; n];
    let mut psi = vec![0.0; n * p];
    let mut psin = vec![0.0; n * p];
    let mut psix = vec![0.0; n * n];
    let mut psixn = vec![0.0; n * n];
    let mut row = vec![0.0; p];
    let mut x0_alive = true;
    let mut exp = 0usize;
    let mut fresh = true;
    data.pass(&mut |ev| {
        match ev {
            Event::Samples { y, u } => {
                if fresh {
                    x.copy_from_slice(&x0[exp.min(x0.len() - 1)]);
                    psi.fill(0.0);
                    psix.fill(0.0);
                    for j in 0..n {
                        psix[j * n + j] = 1.0;
                    }
                    x0_alive = true;
                    fresh = false;
                }
                let rows = y.len() / m;
                for t in 0..rows {
                    units.apply(exp, &y[t * m..(t + 1) * m], &u[t * r..(t + 1) * r], &mut ys, &mut us);
                    s[..n].copy_from_slice(&x);
                    s[n..n + r].copy_from_slice(&us);
                    rec.error(&x, &us, &ys, &mut s[n + r..]);
                    for o in 0..m {
                        // −(C ψ + H s) over the directions.
                        combine(
                            &mut row,
                            cv[o * n..(o + 1) * n].iter().enumerate().map(|(b, &cb)| (cb, b * p)),
                            &psi,
                            s.iter().enumerate().map(|(c, &sc)| (sc, (o * q + c) * p)),
                            &h,
                        );
                        for j in 0..ne {
                            block[(filled, j)] = 0.0;
                        }
                        for j in 0..n {
                            let mut v = 0.0;
                            for b in 0..n {
                                v += cv[o * n + b] * psix[b * n + j];
                            }
                            block[(filled, exp * n + j)] = -v;
                        }
                        for (i, v) in row.iter().enumerate() {
                            block[(filled, ne + i)] = -v;
                        }
                        block[(filled, cols - 1)] = s[n + r + o];
                        filled += 1;
                        if filled == BLOCK {
                            crate::qrupdate::update(&mut rf, &mut block, filled);
                            filled = 0;
                        }
                    }
                    // ψ ← Ã ψ + G s, Ψx ← Ã Ψx, x ← Ã x + B̃ u + K y.
                    for a in 0..n {
                        combine(
                            &mut psin[a * p..(a + 1) * p],
                            atv[a * n..(a + 1) * n].iter().enumerate().map(|(b, &ab)| (ab, b * p)),
                            &psi,
                            s.iter().enumerate().map(|(c, &sc)| (sc, (a * q + c) * p)),
                            &g,
                        );
                        if x0_alive {
                            for j in 0..n {
                                let mut v = 0.0;
                                for b in 0..n {
                                    v += atv[a * n + b] * psix[b * n + j];
                                }
                                psixn[a * n + j] = v;
                            }
                        }
                    }
                    std::mem::swap(&mut psi, &mut psin);
                    if x0_alive {
                        std::mem::swap(&mut psix, &mut psixn);
                        // Ãᵏ decays (Ã is stable): once negligible it is zero for good, which
                        // also keeps the arithmetic away from subnormal numbers (≈100× slower).
                        if psix.iter().all(|v| v.abs() < 1e-150) {
                            psix.fill(0.0);
                            x0_alive = false;
                        }
                    }
                    rec.advance(&x, &us, &ys, &mut xn);
                    std::mem::swap(&mut x, &mut xn);
                }
                if !(x.iter().all(|v| v.is_finite()) && psi.iter().all(|v| v.is_finite())) {
                    return Err(IdentError::Internal("the sensitivities diverged".into()));
                }
            }
            Event::End => {
                if !fresh {
                    exp += 1;
                }
                fresh = true;
            }
        }
        Ok(())
    })?;
    if filled > 0 {
        crate::qrupdate::update(&mut rf, &mut block, filled);
    }
    // The update leaves the strict lower part alone: clear it.
    for j in 0..cols {
        for i in j + 1..cols {
            rf[(i, j)] = 0.0;
        }
    }
    Ok(rf)
}

/// out = Σ_j a_j x_j + Σ_k b_k y_k over the terms whose coefficient is not zero, in that
/// order, where x_j = `xs[at_j..at_j + out.len()]` and y_k = `ys[at_k..…]`: the sums of
/// repeated axpy from zero, element by element in the same order (so bitwise the same), with
/// eight (then four, then one) elements at a time kept in registers instead of reloading
/// `out` for every term.
#[inline(always)]
fn combine(
    out: &mut [f64],
    xterms: impl Iterator<Item = (f64, usize)> + Clone,
    xs: &[f64],
    yterms: impl Iterator<Item = (f64, usize)> + Clone,
    ys: &[f64],
) {
    let len = out.len();
    let mut i = 0;
    while i + 8 <= len {
        combine_chunk::<8>(&mut out[i..i + 8], i, xterms.clone(), xs, yterms.clone(), ys);
        i += 8;
    }
    while i + 4 <= len {
        combine_chunk::<4>(&mut out[i..i + 4], i, xterms.clone(), xs, yterms.clone(), ys);
        i += 4;
    }
    while i < len {
        combine_chunk::<1>(&mut out[i..i + 1], i, xterms.clone(), xs, yterms.clone(), ys);
        i += 1;
    }
}

/// W elements of [`combine`] from offset `i`.
#[inline(always)]
fn combine_chunk<const W: usize>(
    out: &mut [f64],
    i: usize,
    xterms: impl Iterator<Item = (f64, usize)>,
    xs: &[f64],
    yterms: impl Iterator<Item = (f64, usize)>,
    ys: &[f64],
) {
    let mut acc = [0.0f64; W];
    for (a, at) in xterms {
        if a != 0.0 {
            let x = &xs[at + i..at + i + W];
            for k in 0..W {
                acc[k] += a * x[k];
            }
        }
    }
    for (b, at) in yterms {
        if b != 0.0 {
            let y = &ys[at + i..at + i + W];
            for k in 0..W {
                acc[k] += b * y[k];
            }
        }
    }
    out.copy_from_slice(&acc);
}
