//! Validation of an identified model, in one streaming pass over the data.
//!
//! * fit (%) = 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) per output, for the one-step-ahead predictor
//!   x̂⁺ = A x̂ + B u + K (y − C x̂ − D u) and for the simulation x⁺ = A x + B u (the latter is
//!   meaningless for an unstable model, and on closed-loop data it measures the open-loop
//!   plant only);
//! * residual whiteness: normalized autocorrelations r_e(τ), τ = 1…L, against the 99 % band
//!   ±2.576/√N, and the Ljung–Box statistic Q = N(N+2) Σ r_e(τ)²/(N−τ) against the 99 %
//!   quantile of χ²(L) (Wilson–Hilferty approximation);
//! * input–residual cross-correlation r_ue(τ) = corr(u(k), e(k+τ)), τ = −L…L, against the same
//!   band. Only τ ≥ 1 is tested (past inputs must not predict the innovation); τ ≤ 0 is
//!   correlated by design under feedback and is reported, not tested.
//!
//! The residual tests are [`ResidualSums`] → [`ResidualTests`], shared with the held-out
//! comparison of [`crate::compare`].

use crate::error::{IdentError, Result};
use crate::record::{Record, Sink};
use nalgebra::DMatrix;
use washout_core::StateSpace;

/// One plotted sample: time, measured y, one-step prediction, simulation (per output).
pub type TailSample = (f64, Vec<f64>, Vec<f64>, Vec<f64>);

/// Validation results.
#[derive(Debug, Clone)]
pub struct Validation {
    pub samples: usize,
    pub fit_prediction: Vec<f64>,
    pub fit_simulation: Vec<f64>,
    /// The whiteness and input cross-correlation tests of the one-step residuals.
    pub tests: ResidualTests,
    pub model_stable: bool,
    /// The last samples (up to the tail length) of y, the prediction and the simulation, per
    /// output, for plots.
    pub tail: Vec<TailSample>,
}

/// Streaming validator; feed experiments with [`push`](Validator::push) (or blocks of samples
/// with [`push_rows`](Validator::push_rows)) and [`end_experiment`](Validator::end_experiment).
///
/// Blocks of samples are processed in three steps: the input terms of the predictor
/// x̂⁺ = (A − KC) x̂ + (B − KD) u + K y and of the simulation x⁺ = A x + B u for the whole block
/// (matrix products), the two state recursions (the only serial part: n² multiply–adds per
/// sample and state, written out for n ≤ 8), and the outputs C x + D u of the block (matrix
/// products). The predictor is the same as x̂⁺ = A x̂ + B u + K e, e = y − C x̂ − D u.
pub struct Validator {
    m: usize,
    r: usize,
    /// A − KC and A (n×n, row-major), for the recursions.
    a_pred: Vec<f64>,
    a_sim: Vec<f64>,
    /// [B − KD, K]ᵀ ((r+m)×n), Bᵀ (r×n), Cᵀ (n×m), Dᵀ (r×m).
    in_pred: DMatrix<f64>,
    b_t: DMatrix<f64>,
    c_t: DMatrix<f64>,
    d_t: DMatrix<f64>,
    /// A, for the stability test.
    a_matrix: DMatrix<f64>,
    dt: f64,
    tail_len: usize,
    means: Vec<Vec<f64>>,
    exp: usize,
    t: usize,
    xp: Vec<f64>,
    xs: Vec<f64>,
    /// The simulation state left the finite numbers (unstable model): it stays NaN.
    diverged: bool,
    // Sums.
    n: usize,
    sy: Vec<f64>,
    syy: Vec<f64>,
    sep: Vec<f64>,
    ses: Vec<f64>,
    tests: ResidualSums,
    // Block work space (column-major, VALIDATE_BLOCK rows): [u, y] detrended, the input terms,
    // the states, the outputs.
    v: DMatrix<f64>,
    g: DMatrix<f64>,
    g_sim: DMatrix<f64>,
    states: DMatrix<f64>,
    states_sim: DMatrix<f64>,
    out: DMatrix<f64>,
    e: DMatrix<f64>,
    ys: DMatrix<f64>,
    tail: std::collections::VecDeque<TailSample>,
    /// Samples expected in all (when known): the plot tail is recorded only near the end.
    expected: usize,
    time: f64,
}

/// The most residual lags the tests take (their sums hold (m + r)·L numbers and cost
/// m·r·L flops per sample; the Ljung–Box test is meant for L ≪ N).
pub const MAX_LAGS: usize = 10_000;

/// The residual lags L checked: 1 ≤ L ≤ [`MAX_LAGS`] (with no lag the tests would pass
/// without testing anything).
pub fn check_lags(lags: usize) -> Result<()> {
    if lags == 0 {
        return Err(IdentError::Settings(
            "the residual tests need at least 1 lag, got 0".into(),
        ));
    }
    if lags > MAX_LAGS {
        return Err(IdentError::TooLarge {
            what: "the number of residual lags".into(),
            value: lags.to_string(),
            limit: MAX_LAGS,
            why: "the residual tests are meant for lags far below the number of samples".into(),
        });
    }
    Ok(())
}

/// Samples per block of [`Validator::push_rows`].
const VALIDATE_BLOCK: usize = 1024;

/// Row-major copy of a matrix.
fn row_major(a: &DMatrix<f64>) -> Vec<f64> {
    a.transpose().as_slice().to_vec()
}

/// One state recursion x(k+1) = F x(k) + g(k): F row-major n×n, the input terms g and the
/// states (x(k) stored at row k) column-major with leading dimension `ld`; x ends as x(rows).
struct Chain<'a> {
    f: &'a [f64],
    x: &'a mut [f64],
    g: &'a [f64],
    states: &'a mut [f64],
}

/// Runs one or two recursions of the same order over `rows` samples, side by side.
fn recurse(a: Chain<'_>, b: Option<Chain<'_>>, ld: usize, rows: usize) {
    macro_rules! fixed {
        ($($n:literal)*) => {
            match a.x.len() {
                $($n => {
                    recurse_fixed::<$n>(a, b, ld, rows)
                })*
                _ => {
                    recurse_any(a, ld, rows);
                    if let Some(b) = b {
                        recurse_any(b, ld, rows);
                    }
                }
            }
        };
    }
    fixed!(1 2 3 4 5 6 7 8)
}

#[inline(always)]
fn recurse_fixed<const N: usize>(a: Chain<'_>, b: Option<Chain<'_>>, ld: usize, rows: usize) {
    let load = |c: &Chain<'_>| {
        let mut fm = [[0.0f64; N]; N];
        for (l, row) in fm.iter_mut().enumerate() {
            row.copy_from_slice(&c.f[l * N..(l + 1) * N]);
        }
        let mut xv = [0.0f64; N];
        xv.copy_from_slice(c.x);
        (fm, xv)
    };
    #[inline(always)]
    fn step<const N: usize>(fm: &[[f64; N]; N], xv: &mut [f64; N], g: &[f64], states: &mut [f64], ld: usize, k: usize) {
        let mut nx = [0.0f64; N];
        for l in 0..N {
            states[l * ld + k] = xv[l];
            let mut s = g[l * ld + k];
            for q in 0..N {
                s += fm[l][q] * xv[q];
            }
            nx[l] = s;
        }
        *xv = nx;
    }
    let (fa, mut xa) = load(&a);
    match b {
        Some(b) => {
            let (fb, mut xb) = load(&b);
            for k in 0..rows {
                step(&fa, &mut xa, a.g, a.states, ld, k);
                step(&fb, &mut xb, b.g, b.states, ld, k);
            }
            b.x.copy_from_slice(&xb);
        }
        None => {
            for k in 0..rows {
                step(&fa, &mut xa, a.g, a.states, ld, k);
            }
        }
    }
    a.x.copy_from_slice(&xa);
}

fn recurse_any(c: Chain<'_>, ld: usize, rows: usize) {
    let n = c.x.len();
    let mut nx = vec![0.0f64; n];
    for k in 0..rows {
        for (l, v) in nx.iter_mut().enumerate() {
            c.states[l * ld + k] = c.x[l];
            *v = c.g[l * ld + k]
                + c.f[l * n..(l + 1) * n]
                    .iter()
                    .zip(c.x.iter())
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
        }
        c.x.copy_from_slice(&nx);
    }
}

impl Validator {
    /// Validator of `model` with innovation gain `k`, residual lags `lags`, keeping
    /// `tail_len` samples for plots; `means` are the per-experiment channel means [y; u] that
    /// identification removed (the model works in deviations from them).
    pub fn new(
        model: &StateSpace,
        k: &DMatrix<f64>,
        means: Vec<Vec<f64>>,
        lags: usize,
        tail_len: usize,
    ) -> Result<Self> {
        check_lags(lags)?;
        let (n, m, r) = (model.nstates(), model.noutputs(), model.ninputs());
        if k.shape() != (n, m) {
            return Err(IdentError::Dimension(format!(
                "K is {}x{}, expected {n}x{m}",
                k.nrows(),
                k.ncols()
            )));
        }
        let dt = model
            .dt()
            .ok_or_else(|| IdentError::Settings("validation needs a discrete-time model".into()))?;
        let (a, b, c, d) = (model.a(), model.b(), model.c(), model.d());
        let mut in_pred = DMatrix::zeros(r + m, n);
        in_pred.rows_mut(0, r).copy_from(&(b - k * d).transpose());
        in_pred.rows_mut(r, m).copy_from(&k.transpose());
        let vb = VALIDATE_BLOCK;
        Ok(Validator {
            m,
            r,
            a_pred: row_major(&(a - k * c)),
            a_sim: row_major(a),
            in_pred,
            b_t: b.transpose(),
            c_t: c.transpose(),
            d_t: d.transpose(),
            a_matrix: a.clone(),
            dt,
            tail_len,
            means,
            exp: 0,
            t: 0,
            xp: vec![0.0; n],
            xs: vec![0.0; n],
            diverged: false,
            n: 0,
            sy: vec![0.0; m],
            syy: vec![0.0; m],
            sep: vec![0.0; m],
            ses: vec![0.0; m],
            tests: ResidualSums::new(m, r, lags),
            v: DMatrix::zeros(vb, r + m),
            g: DMatrix::zeros(vb, n),
            g_sim: DMatrix::zeros(vb, n),
            states: DMatrix::zeros(vb, n),
            states_sim: DMatrix::zeros(vb, n),
            out: DMatrix::zeros(vb, m),
            e: DMatrix::zeros(vb, m),
            ys: DMatrix::zeros(vb, m),
            tail: Default::default(),
            expected: 0,
            time: 0.0,
        })
    }

    /// Tells the validator how many samples will come, so that it keeps the plot tail only
    /// for the last ones (without it, every sample is recorded and the oldest dropped).
    pub fn expect_samples(&mut self, n: usize) {
        self.expected = n;
    }

    /// One sample of the current experiment.
    pub fn push(&mut self, y: &[f64], u: &[f64]) -> Result<()> {
        if y.len() != self.m || u.len() != self.r {
            return Err(IdentError::Dimension("sample size does not match the model".into()));
        }
        self.push_rows(y, u)
    }

    /// Consecutive samples of the current experiment: outputs `y` (rows × m) and inputs `u`
    /// (rows × r), row-major. Allocates nothing except the plot tail.
    pub fn push_rows(&mut self, y: &[f64], u: &[f64]) -> Result<()> {
        let (m, r) = (self.m, self.r);
        let rows = y.len().checked_div(m).unwrap_or(0);
        if y.len() != rows * m || u.len() != rows * r {
            return Err(IdentError::Dimension("sample size does not match the model".into()));
        }
        let mut from = 0;
        while from < rows {
            let to = (from + VALIDATE_BLOCK).min(rows);
            self.block(&y[from * m..to * m], &u[from * r..to * r], to - from);
            from = to;
        }
        Ok(())
    }

    fn block(&mut self, y: &[f64], u: &[f64], rows: usize) {
        let (m, r, ld) = (self.m, self.r, VALIDATE_BLOCK);
        let exp = self.exp.min(self.means.len().saturating_sub(1));
        let mu: Vec<f64> = (0..m + r)
            .map(|i| self.means.get(exp).and_then(|v| v.get(i)).copied().unwrap_or(0.0))
            .collect();
        // Detrended [u, y] of the block.
        for j in 0..r {
            let col = &mut self.v.as_mut_slice()[j * ld..j * ld + rows];
            for (k, v) in col.iter_mut().enumerate() {
                *v = u[k * r + j] - mu[m + j];
            }
        }
        for i in 0..m {
            let col = &mut self.v.as_mut_slice()[(r + i) * ld..(r + i) * ld + rows];
            for (k, v) in col.iter_mut().enumerate() {
                *v = y[k * m + i] - mu[i];
            }
        }
        let v = self.v.rows(0, rows);
        let ud = v.columns(0, r);
        let yd = v.columns(r, m);
        // Input terms of both recursions, then the recursions side by side (independent
        // chains: the processor overlaps them), then the outputs.
        let sim = !self.diverged;
        self.g.rows_mut(0, rows).gemm(1.0, &v, &self.in_pred, 0.0);
        if sim {
            self.g_sim.rows_mut(0, rows).gemm(1.0, &ud, &self.b_t, 0.0);
        }
        let pred = Chain {
            f: &self.a_pred,
            x: &mut self.xp,
            g: self.g.as_slice(),
            states: self.states.as_mut_slice(),
        };
        let simc = sim.then_some(Chain {
            f: &self.a_sim,
            x: &mut self.xs,
            g: self.g_sim.as_slice(),
            states: self.states_sim.as_mut_slice(),
        });
        recurse(pred, simc, ld, rows);
        let mut out = self.out.rows_mut(0, rows);
        out.gemm(1.0, &self.states.rows(0, rows), &self.c_t, 0.0);
        out.gemm(1.0, &ud, &self.d_t, 1.0);
        let mut e = self.e.rows_mut(0, rows);
        e.copy_from(&yd);
        e -= &out;
        let mut ys = self.ys.rows_mut(0, rows);
        if sim {
            ys.gemm(1.0, &self.states_sim.rows(0, rows), &self.c_t, 0.0);
            ys.gemm(1.0, &ud, &self.d_t, 1.0);
            if !self.xs.iter().all(|x| x.is_finite()) {
                self.xs.fill(f64::NAN);
                self.diverged = true;
            }
        } else {
            ys.fill(f64::NAN);
        }
        for i in 0..m {
            let (ydi, ei, ysi) = (yd.column(i), e.column(i), ys.column(i));
            let (mut sy, mut syy, mut sep, mut ses) = (0.0, 0.0, 0.0, 0.0);
            for k in 0..rows {
                let (yk, ek) = (ydi[k], ei[k]);
                sy += yk;
                syy += yk * yk;
                sep += ek * ek;
                let es = yk - ysi[k];
                ses += if es.is_finite() { es * es } else { f64::INFINITY };
            }
            self.sy[i] += sy;
            self.syy[i] += syy;
            self.sep[i] += sep;
            self.ses[i] += ses;
        }
        let ecols: Vec<&[f64]> = (0..m).map(|i| &self.e.as_slice()[i * ld..i * ld + rows]).collect();
        let ucols: Vec<&[f64]> = (0..r).map(|j| &self.v.as_slice()[j * ld..j * ld + rows]).collect();
        self.tests.push_columns(&ecols, &ucols, rows);
        // The plot tail: samples n + k + 1 > expected − tail_len.
        let first = if self.tail_len == 0 {
            rows
        } else {
            (self.expected.saturating_sub(self.tail_len))
                .saturating_sub(self.n)
                .min(rows)
        };
        let (out, ys) = (self.out.rows(0, rows), self.ys.rows(0, rows));
        for k in first..rows {
            let pred: Vec<f64> = (0..m).map(|i| out[(k, i)] + mu[i]).collect();
            let sim: Vec<f64> = (0..m)
                .map(|i| {
                    if ys[(k, i)].is_finite() {
                        ys[(k, i)] + mu[i]
                    } else {
                        f64::NAN
                    }
                })
                .collect();
            let time = self.time + k as f64 * self.dt;
            self.tail.push_back((time, y[k * m..(k + 1) * m].to_vec(), pred, sim));
            if self.tail.len() > self.tail_len {
                self.tail.pop_front();
            }
        }
        self.n += rows;
        self.time += rows as f64 * self.dt;
        self.t += rows;
    }

    /// Ends the current experiment (states restart from zero for the next).
    pub fn end_experiment(&mut self) {
        if self.t > 0 {
            self.exp += 1;
        }
        self.t = 0;
        self.xp.fill(0.0);
        self.xs.fill(0.0);
        self.diverged = false;
        self.tests.end_experiment();
    }

    /// The results.
    pub fn finish(mut self) -> Result<Validation> {
        self.end_experiment();
        let n = self.n;
        let t = self.tests.finish()?;
        let m = self.sy.len();
        let fit = |err: &[f64]| -> Vec<f64> {
            (0..m)
                .map(|i| {
                    let var = self.syy[i] - self.sy[i] * self.sy[i] / n as f64;
                    100.0 * (1.0 - (err[i] / var.max(f64::MIN_POSITIVE)).sqrt())
                })
                .collect()
        };
        let model_stable = washout_core::linalg::eigvals(&self.a_matrix)?
            .iter()
            .all(|z| z.norm() < 1.0);
        Ok(Validation {
            samples: n,
            fit_prediction: fit(&self.sep),
            fit_simulation: fit(&self.ses),
            tests: t,
            model_stable,
            tail: self.tail.into_iter().collect(),
        })
    }
}

/// The residual tests of the module documentation, from their sums.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualTests {
    /// Samples N the sums ran over.
    pub samples: usize,
    /// Per output, r_e(τ) for τ = 1…L.
    pub residual_acf: Vec<Vec<f64>>,
    /// Per output, Ljung–Box Q and its 99 % critical value.
    pub ljung_box: Vec<(f64, f64)>,
    /// ±2.576/√N.
    pub band: f64,
    /// Every output's Q is within its critical value.
    pub residual_white: bool,
    /// Indexed \[input\]\[output\]: r_ue(τ) for τ = −L…L.
    pub cross_corr: Vec<Vec<Vec<f64>>>,
    /// No past input predicts the residual (τ ≥ 1 within the band, at most one lag in 100 out).
    pub cross_ok: bool,
}

/// Streaming sums of the residual tests: Σ e_i(k) e_i(k − τ), Σ u_j(k)², and
/// Σ u_j(k − τ) e_i(k) (τ = −L…L), lagged products taken within each experiment only.
/// Samples are gathered in columnar blocks of [`RESIDUAL_BLOCK`] (each with the L samples
/// before it) whose lagged products are vectorized dot products (`crate::lagged`); allocates
/// nothing per sample.
#[derive(Debug, Clone)]
pub struct ResidualSums {
    lags: usize,
    m: usize,
    r: usize,
    n: usize,
    see: Vec<Vec<f64>>,
    suu: Vec<f64>,
    sue: Vec<Vec<Vec<f64>>>,
    /// Columns e_1 … e_m, u_1 … u_r, each L history samples then the block's.
    buf: Vec<f64>,
    filled: usize,
    /// Lagged products of one column pair (work space).
    work: Vec<f64>,
}

/// Samples per block of [`ResidualSums`].
pub const RESIDUAL_BLOCK: usize = 4096;

impl ResidualSums {
    /// Sums for m residuals, r inputs and lags 1…`lags`.
    pub fn new(m: usize, r: usize, lags: usize) -> Self {
        ResidualSums {
            lags,
            m,
            r,
            n: 0,
            see: vec![vec![0.0; lags + 1]; m],
            suu: vec![0.0; r],
            sue: vec![vec![vec![0.0; 2 * lags + 1]; m]; r],
            buf: vec![0.0; (m + r) * (lags + RESIDUAL_BLOCK)],
            filled: 0,
            work: vec![0.0; lags + 1],
        }
    }

    /// Samples added so far.
    pub fn samples(&self) -> usize {
        self.n
    }

    /// One sample: residual `e` (m) and input `u` (r), both detrended. Slices of other
    /// lengths are cut to (or read as zero beyond) the sizes given to [`new`](Self::new).
    pub fn push(&mut self, e: &[f64], u: &[f64]) {
        let (h, stride) = (self.lags, self.lags + RESIDUAL_BLOCK);
        let at = |v: &[f64], i: usize| v.get(i).copied().unwrap_or(0.0);
        for i in 0..self.m {
            self.buf[i * stride + h + self.filled] = at(e, i);
        }
        for j in 0..self.r {
            self.buf[(self.m + j) * stride + h + self.filled] = at(u, j);
        }
        self.filled += 1;
        self.n += 1;
        if self.filled == RESIDUAL_BLOCK {
            self.flush();
        }
    }

    /// Consecutive samples given as columns: `e[i]` the residual i and `u[j]` the input j of
    /// `rows` samples (the counts given to [`new`](Self::new)).
    pub(crate) fn push_columns(&mut self, e: &[&[f64]], u: &[&[f64]], rows: usize) {
        let (h, stride) = (self.lags, self.lags + RESIDUAL_BLOCK);
        let mut from = 0;
        while from < rows {
            let take = (RESIDUAL_BLOCK - self.filled).min(rows - from);
            let at = h + self.filled;
            for (c, col) in e.iter().chain(u).enumerate().take(self.m + self.r) {
                self.buf[c * stride + at..c * stride + at + take].copy_from_slice(&col[from..from + take]);
            }
            self.filled += take;
            self.n += take;
            from += take;
            if self.filled == RESIDUAL_BLOCK {
                self.flush();
            }
        }
    }

    /// Adds the block's lagged products; the last L samples become the next block's history.
    fn flush(&mut self) {
        let (h, stride, n, lags) = (self.lags, self.lags + RESIDUAL_BLOCK, self.filled, self.lags);
        if n == 0 {
            return;
        }
        let buf = &self.buf;
        let col = |c: usize| &buf[c * stride..c * stride + h + n];
        let new = |c: usize| &buf[c * stride + h..c * stride + h + n];
        let work = &mut self.work;
        let lagged = |work: &mut Vec<f64>, a: &[f64], b: &[f64]| {
            work.iter_mut().for_each(|v| *v = 0.0);
            crate::lagged::add_lagged(a, b, h, work);
        };
        for i in 0..self.m {
            lagged(work, new(i), col(i));
            for (s, w) in self.see[i].iter_mut().zip(work.iter()) {
                *s += w;
            }
        }
        for j in 0..self.r {
            let uj = self.m + j;
            self.suu[j] += new(uj).iter().map(|v| v * v).sum::<f64>();
            for i in 0..self.m {
                // τ ≥ 0: u(k − τ) with e(k), at lags + τ.
                lagged(work, new(i), col(uj));
                for (s, w) in self.sue[j][i][lags..].iter_mut().zip(work.iter()) {
                    *s += w;
                }
                // τ < 0: u(k) with e(k − |τ|), at lags − |τ|.
                lagged(work, new(uj), col(i));
                for (s, w) in self.sue[j][i][..lags].iter_mut().rev().zip(work[1..].iter()) {
                    *s += w;
                }
            }
        }
        for c in 0..self.m + self.r {
            self.buf.copy_within(c * stride + n..c * stride + n + h, c * stride);
        }
        self.filled = 0;
    }

    /// Ends the current experiment: lagged products do not reach across it.
    pub fn end_experiment(&mut self) {
        self.flush();
        let stride = self.lags + RESIDUAL_BLOCK;
        for c in 0..self.m + self.r {
            self.buf[c * stride..c * stride + self.lags]
                .iter_mut()
                .for_each(|v| *v = 0.0);
        }
    }

    /// The tests. A residual that is exactly zero has autocorrelations 0 (white). Needs
    /// N ≥ L + 2 samples.
    pub fn finish(&self) -> Result<ResidualTests> {
        if self.filled > 0 {
            let mut done = self.clone();
            done.flush();
            return done.finish();
        }
        check_lags(self.lags)?;
        let n = self.n;
        if n <= self.lags + 1 {
            return Err(IdentError::TooShort {
                have: n,
                need: self.lags + 2,
                why: "residual tests".into(),
            });
        }
        let ratio = |num: f64, den: f64| if den > 0.0 { num / den } else { 0.0 };
        let band = 2.576 / (n as f64).sqrt();
        let lb_crit = chi2_99(self.lags);
        let mut acf = Vec::new();
        let mut lb = Vec::new();
        for see in &self.see {
            let r: Vec<f64> = (1..=self.lags).map(|t| ratio(see[t], see[0])).collect();
            let q = n as f64
                * (n as f64 + 2.0)
                * r.iter()
                    .enumerate()
                    .map(|(t, v)| v * v / (n - t - 1) as f64)
                    .sum::<f64>();
            lb.push((q, lb_crit));
            acf.push(r);
        }
        let residual_white = lb.iter().all(|(q, c)| q <= c);
        let mut cross = Vec::new();
        let mut outside = 0usize;
        let mut tested = 0usize;
        for (suu, sue) in self.suu.iter().zip(&self.sue) {
            let mut per = Vec::new();
            for (see, row) in self.see.iter().zip(sue) {
                let norm = (suu * see[0]).sqrt();
                let r: Vec<f64> = row.iter().map(|v| ratio(*v, norm)).collect();
                for v in &r[self.lags + 1..] {
                    tested += 1;
                    outside += (v.abs() > band) as usize;
                }
                per.push(r);
            }
            cross.push(per);
        }
        let cross_ok = outside <= tested.div_ceil(100);
        Ok(ResidualTests {
            samples: n,
            residual_acf: acf,
            ljung_box: lb,
            band,
            residual_white,
            cross_corr: cross,
            cross_ok,
        })
    }
}

/// Evidence of feedback in input–residual cross-correlations (the layout of
/// [`ResidualTests::cross_corr`]): how many of r_ue(τ), τ = −1…−L — the input u(k) against past
/// residuals e(k − |τ|) — lie outside the 99 % band, which an open-loop input cannot do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feedback {
    pub outside: usize,
    pub tested: usize,
    /// The largest |r| among them.
    pub largest: f64,
    pub band: f64,
}

impl Feedback {
    pub fn from_cross(cross: &[Vec<Vec<f64>>], band: f64) -> Self {
        let (mut outside, mut tested, mut largest) = (0, 0, 0.0f64);
        for row in cross.iter().flatten() {
            let lags = row.len() / 2;
            // row[lags − τ] for τ = 1…lags: u(k) with e(k − τ).
            for v in &row[..lags] {
                tested += 1;
                outside += (v.abs() > band) as usize;
                largest = largest.max(v.abs());
            }
        }
        Feedback {
            outside,
            tested,
            largest,
            band,
        }
    }

    /// More outside the band than the 1 % expected by chance, and at least 3.
    pub fn seen(&self) -> bool {
        self.outside >= 3 && self.outside > self.tested / 100
    }
}

/// 99 % quantile of χ²(k) by the Wilson–Hilferty approximation.
fn chi2_99(k: usize) -> f64 {
    let k = k.max(1) as f64;
    let z = 2.326_347_874;
    let h = 2.0 / (9.0 * k);
    k * (1.0 - h + z * h.sqrt()).powi(3)
}

/// Validates a model on in-memory experiments.
pub fn validate(
    model: &StateSpace,
    k: &DMatrix<f64>,
    means: Vec<Vec<f64>>,
    data: &[crate::IoData],
    lags: usize,
) -> Result<Validation> {
    validate_record(model, k, means, &data, lags, 0)
}

/// Validates a model on a record (one pass), keeping the last `tail_len` samples for plots.
/// The lags and the sample count are checked before anything is allocated; the record is
/// scaled by powers of two ([`crate::scaling`]) and the plot tail converted back, so that the
/// sums do not overflow whatever the data's units.
pub fn validate_record(
    model: &StateSpace,
    k: &DMatrix<f64>,
    means: Vec<Vec<f64>>,
    data: &dyn Record,
    lags: usize,
    tail_len: usize,
) -> Result<Validation> {
    check_lags(lags)?;
    let samples: usize = data.lengths()?.iter().sum();
    if samples <= lags + 1 {
        return Err(IdentError::TooShort {
            have: samples,
            need: lags + 2,
            why: "residual tests".into(),
        });
    }
    let scaling = crate::scaling::Scaling::of(data)?;
    if scaling.is_identity() {
        return validate_as_is(model, k, means, data, lags, tail_len);
    }
    let (ms, ks, _) = scaling.model_to_scaled(model, Some(k))?;
    let ks = ks.unwrap_or_else(|| k.clone());
    let mut v = validate_as_is(
        &ms,
        &ks,
        scaling.means_to_scaled(&means),
        &scaling.record(data)?,
        lags,
        tail_len,
    )?;
    scaling.tail_from_scaled(&mut v.tail);
    Ok(v)
}

/// [`validate_record`] on the record as it is.
fn validate_as_is(
    model: &StateSpace,
    k: &DMatrix<f64>,
    means: Vec<Vec<f64>>,
    data: &dyn Record,
    lags: usize,
    tail_len: usize,
) -> Result<Validation> {
    let mut v = Validator::new(model, k, means, lags, tail_len)?;
    if tail_len > 0 {
        v.expect_samples(data.lengths()?.iter().sum());
    }
    data.pass(&mut |ev| match ev {
        crate::record::Event::Samples { y, u } => v.push_rows(y, u),
        crate::record::Event::End => {
            v.end_experiment();
            Ok(())
        }
    })?;
    v.finish()
}

impl Sink for Validator {
    fn sample(&mut self, y: &[f64], u: &[f64]) -> Result<()> {
        self.push(y, u)
    }
    fn end(&mut self) -> Result<()> {
        self.end_experiment();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn chi2_quantile() {
        // Tabulated 99 % quantiles: χ²(10) = 23.209, χ²(25) = 44.314.
        assert!((super::chi2_99(10) - 23.209).abs() < 0.1);
        assert!((super::chi2_99(25) - 44.314).abs() < 0.1);
    }
}
