//! The stacked past/future data in square-root form, accumulated in one streaming pass.
//!
//! Every method of this crate works with the windows
//! W(k) = [w(k); w(k+1); …; w(k+f−1); w(k−1); w(k−2); …; w(k−p)], w = [y; u], k = p … N−f of
//! each experiment (p past, f future samples; L = p + f blocks of d = m + r channels; the
//! future blocks first, then the past in order of increasing lag, so that the leading columns
//! are the windows of every shorter past, see [`StackFactor::with_past`]). The data matrix
//! 𝒲 has one row W(k)ᵀ per window. Its Gram matrix Φ = 𝒲ᵀ𝒲 (the stacked covariance, up to
//! the factor 1/windows) is **not** formed: the accumulator keeps the upper-triangular factor
//! R of the QR factorization 𝒲 = Q R (so RᵀR = Φ), and every regression and canonical
//! correlation is computed from R's columns ([`crate::arx`], [`crate::subspace`]). Forming Φ
//! would square the condition number of every regression (κ(Φ) = κ(R)²): on closed-loop
//! records where the input is nearly a function of past outputs, κ(R) ~ 1e6–1e8 is harmless
//! while κ(Φ) ~ 1e12–1e16 leaves few or no correct digits.
//!
//! Streaming: window rows are collected in a block of [`BLOCK_ROWS`] rows and the factor is
//! re-triangularized with the block, [R; block] → R (a structured Householder update,
//! [`crate::qrupdate`]), on one or two threads while the caller reads and forms the next block
//! (each thread holds its own factor of the blocks it got; they are merged at the end of the
//! experiment). Stored: per thread a factor ((L·d+1)², with the constant column below) and at
//! most three blocks of rows, the total factor, the last L samples, and per-channel sums; memory is
//! O((L·d)²), independent of N. Each sample costs ≈ 2 (L·d)² flops, against L·d² for the
//! lagged sums of a covariance: the price of not squaring the condition number.
//!
//! Centering on each experiment's own mean (the unknown operating point ỹ is a constant
//! offset, and experiments may have different ones), without a second pass: each row is
//! [1, W(k)ᵀ] (samples shifted by the experiment's first sample, so that a large operating
//! point does not cancel digits). Householder QR of [𝟙 𝒲] gives R = [√n_w, sᵀ; 0, R₂₂] where
//! R₂₂ is the factor of 𝒲 centered on its column means m_w = s/√n_w (the first reflection
//! removes the mean; no subtraction of large sums). The experiment mean μ over all its
//! samples differs from m_w by the window edges, and
//! Σ (W − μ)(W − μ)ᵀ = R₂₂ᵀR₂₂ + n_w (m_w − μ)(m_w − μ)ᵀ, so one more row √n_w (m_w − μ)ᵀ is
//! added to R₂₂ by the same update; the experiment's factor is then merged into the total
//! one (another update). Finally the columns are scaled so that every channel has unit RMS
//! (a column scaling keeps R triangular). The result has exactly the Gram matrix of the
//! earlier covariance accumulator: centered per experiment, pooled RMS scaling.
//!
//! [`accumulate_record`] first takes the faster Gram route of [`crate::gram`] (the same R from
//! lagged products and a Cholesky factorization, O(L·d²) per sample) and keeps it only when
//! its error bound κ(R)²·u·g is at most [`crate::gram::GRAM_TOLERANCE`]; otherwise (the
//! ill-conditioned closed-loop records above) it runs this square-root accumulation in a
//! second pass. [`StackFactor::accumulation`] records which.

use crate::error::{IdentError, Result};
use crate::history::History;
use crate::pool::Pool;
use crate::qrupdate;
use crate::record::{Record, Sink};
use crate::scaling::Scaling;
use nalgebra::DMatrix;

/// Rows per block update: large enough that the update runs as matrix products, small enough
/// that the block stays in cache.
pub const BLOCK_ROWS: usize = 256;

/// The most numbers a window may hold, (p + f)·(m + r): the factor holds the square of it
/// (32 MiB at the limit) and each sample costs twice that in flops. Checked before anything is
/// allocated. (The automatic past stays within it, [`crate::subspace::past_limit`].)
pub const MAX_WINDOW: usize = 2048;

/// A channel whose RMS about its means is at most this fraction of its largest |value| is
/// constant: nothing but rounding is left in it.
pub const CONSTANT_FRACTION: f64 = 1e-12;

/// The result of the accumulation: the triangular factor of the centered, scaled window data
/// and what is needed to undo the scaling.
#[derive(Debug, Clone)]
pub struct StackFactor {
    /// Outputs m, inputs r, past p, future f.
    pub m: usize,
    pub r: usize,
    pub past: usize,
    pub future: usize,
    /// Upper-triangular R, (L·d)×(L·d), with RᵀR = Σ over windows of W Wᵀ of the centered data
    /// scaled to unit RMS; columns in the window order of [`StackFactor::index`].
    pub factor: DMatrix<f64>,
    /// Number of windows (rows of the data matrix, over all experiments).
    pub windows: usize,
    /// Number of samples (over all experiments).
    pub samples: usize,
    /// RMS of each channel [y; u] after centering: the scale that was divided out.
    pub scale: Vec<f64>,
    /// Mean of each channel [y; u], per experiment (the operating points).
    pub means: Vec<Vec<f64>>,
    /// How R was computed.
    pub accumulation: Accumulation,
}

/// How a [`StackFactor`] was computed: the Gram route of [`crate::gram`] (one pass of lagged
/// products, Cholesky) or the square-root accumulation of this module.
#[derive(Debug, Clone, PartialEq)]
pub enum Accumulation {
    /// Lagged products and Cholesky; `condition` = κ(R), `bound` = κ(R)²·u·g, the relative
    /// error bound of the regressions ([`crate::gram`]), at most [`crate::gram::GRAM_TOLERANCE`]
    /// when chosen automatically.
    Gram { condition: f64, bound: f64 },
    /// Block Householder updates of the square-root form. `gram_bound`: the bound of the
    /// Gram route that was tried first and rejected (∞: its Cholesky factorization failed;
    /// None: not tried).
    SquareRoot { gram_bound: Option<f64> },
}

impl std::fmt::Display for Accumulation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let tol = crate::gram::GRAM_TOLERANCE;
        match self {
            Accumulation::Gram { condition, bound } => write!(
                f,
                "Gram matrix of lagged products, Cholesky factor (kappa(R) = {condition:.2e}; error bound kappa^2 u g = {bound:.1e} <= {tol:.0e})"
            ),
            Accumulation::SquareRoot { gram_bound: Some(b) } if b.is_finite() => write!(
                f,
                "square-root (block Householder) in a second pass: the Gram matrix would lose too many digits (kappa^2 u g = {b:.1e} > {tol:.0e})"
            ),
            Accumulation::SquareRoot { gram_bound: Some(_) } => write!(
                f,
                "square-root (block Householder) in a second pass: the Gram matrix is not numerically positive definite"
            ),
            Accumulation::SquareRoot { gram_bound: None } => write!(f, "square-root (block Householder)"),
        }
    }
}

impl StackFactor {
    /// Channels per sample, d = m + r.
    pub fn d(&self) -> usize {
        self.m + self.r
    }
    /// Blocks per window, L = p + f.
    pub fn blocks(&self) -> usize {
        self.past + self.future
    }
    /// Column of channel `c` (0..d) at time offset `o` (−p ≤ o < f) in the window vector.
    pub fn index(&self, o: isize, c: usize) -> usize {
        column(self.past, self.future, self.d(), o, c)
    }
    /// The factor of the windows with a shorter past `p` (≤ `self.past`): the leading
    /// (p + f)·d block of R (the columns of the shorter window come first), over the same
    /// windows k = `self.past` … N − f.
    pub fn with_past(&self, p: usize) -> Result<StackFactor> {
        if p == 0 || p > self.past {
            return Err(IdentError::Settings(format!(
                "past {p} is not between 1 and the {} the data were accumulated for",
                self.past
            )));
        }
        let q = (p + self.future) * self.d();
        Ok(StackFactor {
            past: p,
            factor: self.factor.view((0, 0), (q, q)).into_owned(),
            scale: self.scale.clone(),
            means: self.means.clone(),
            accumulation: self.accumulation.clone(),
            ..*self
        })
    }
    /// Φ = RᵀR, formed explicitly — for tests and diagnostics only (the estimators never use
    /// it: it has the squared condition number).
    pub fn gram(&self) -> DMatrix<f64> {
        self.factor.tr_mul(&self.factor)
    }
    /// The square-root data of a linear map M of the window: R Mᵀ, whose Gram is M Φ Mᵀ.
    pub fn data(&self, map: &DMatrix<f64>) -> DMatrix<f64> {
        &self.factor * map.transpose()
    }
}

/// Column of (offset o, channel c) in the window order: future blocks o = 0…f−1 first, then
/// the past blocks o = −1, −2, …, −p.
fn column(_past: usize, future: usize, d: usize, o: isize, c: usize) -> usize {
    if o >= 0 {
        o as usize * d + c
    } else {
        (future + (-o) as usize - 1) * d + c
    }
}

/// The threads that apply the block updates while the caller reads and forms the next block.
/// Blocks go round-robin to [`workers`] threads, each with its own factor of the rows it got;
/// at the end of an experiment the factors are merged by one more update (the R of all rows
/// is the R of the stacked partial R's: the tall-skinny QR of Demmel, Grigori, Hoemmen &
/// Langou 2012). The arithmetic per row is the same; on a machine with free cores the update
/// costs less wall time.
struct Updater {
    pool: Pool<(DMatrix<f64>, usize), DMatrix<f64>>,
    n: usize,
}

/// Update threads: two when the machine has two or more cores, else one.
fn workers() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, 2)
}

impl Updater {
    fn new(n: usize, threads: usize) -> Updater {
        let pool = Pool::new(
            threads,
            "factor update",
            move || DMatrix::<f64>::zeros(n, n),
            |raug: &mut DMatrix<f64>, (mut block, rows): (DMatrix<f64>, usize)| {
                qrupdate::update(raug, &mut block, rows)
            },
        );
        Updater { pool, n }
    }

    fn send(&mut self, block: DMatrix<f64>, rows: usize) -> Result<()> {
        self.pool.send((block, rows))
    }

    /// The factor of all rows sent since the last call (and every worker starts anew).
    fn take(&mut self) -> Result<DMatrix<f64>> {
        let mut total = DMatrix::<f64>::zeros(self.n, self.n);
        for mut part in self.pool.take()? {
            qrupdate::update(&mut total, &mut part, self.n);
        }
        Ok(total)
    }
}

impl std::fmt::Debug for Updater {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Updater({} threads)", self.pool.threads())
    }
}

/// The pooled RMS of every channel about its experiments' means (`sumsq`: the centred sums of
/// squares over `samples` samples), refused as constant when it is zero or at most
/// [`CONSTANT_FRACTION`] of the channel's own largest |value| `magnitudes[c]` (nothing left
/// to identify from it but rounding; relative, so the units do not matter).
pub(crate) fn channel_scales(sumsq: &[f64], samples: usize, magnitudes: &[f64], names: &[String]) -> Result<Vec<f64>> {
    let mut scale = Vec::with_capacity(sumsq.len());
    for (c, &ss) in sumsq.iter().enumerate() {
        let rms = (ss.max(0.0) / samples as f64).sqrt();
        let own = magnitudes.get(c).copied().unwrap_or(0.0);
        if !(rms > 0.0 && rms.is_finite() && rms > CONSTANT_FRACTION * own) {
            return Err(IdentError::Constant(names[c].clone()));
        }
        scale.push(rms);
    }
    Ok(scale)
}

/// The numbers in a window of past p and future f samples of d channels, (p + f)·d, checked
/// against [`MAX_WINDOW`] without overflow.
pub fn window_size(past: usize, future: usize, d: usize) -> Result<usize> {
    let q = past.checked_add(future).and_then(|l| l.checked_mul(d));
    match q {
        Some(q) if q <= MAX_WINDOW => Ok(q),
        _ => Err(IdentError::TooLarge {
            what: format!("the window (past {past} + future {future} samples of {d} channels)"),
            value: q.map_or("beyond the range of integers".to_string(), |q| format!("{q} numbers")),
            limit: MAX_WINDOW,
            why: "the accumulated factor holds its square of numbers; shorten the horizons".into(),
        }),
    }
}

/// The settings both window accumulators (this one and [`crate::gram`]) need: an output,
/// horizons of at least one sample, a window within [`MAX_WINDOW`], a name per channel.
pub(crate) fn check_window_shape(m: usize, r: usize, past: usize, future: usize, names: &[String]) -> Result<()> {
    if m == 0 {
        return Err(IdentError::Settings("at least one output is needed".into()));
    }
    if past == 0 || future == 0 {
        return Err(IdentError::Settings(format!(
            "horizons must be >= 1 (past {past}, future {future})"
        )));
    }
    window_size(past, future, m + r)?;
    if names.len() != m + r {
        return Err(IdentError::Dimension("channel names do not match m + r".into()));
    }
    Ok(())
}

/// [`check_window_shape`] and, from the record's lengths (known without a pass for the
/// records of this crate), one window per experiment: everything an accumulation can refuse
/// before it allocates.
pub fn check_record_windows(data: &dyn Record, past: usize, future: usize) -> Result<()> {
    let (m, r) = data.channels();
    check_window_shape(m, r, past, future, &data.names())?;
    let l = past + future; // no overflow: checked above
    let lens = data.lengths()?;
    if lens.is_empty() {
        return Err(IdentError::TooShort {
            have: 0,
            need: l,
            why: "no data".into(),
        });
    }
    if let Some(&n) = lens.iter().find(|&&n| n < l) {
        return Err(IdentError::TooShort {
            have: n,
            need: l,
            why: format!("one window of past {past} + future {future} samples per experiment"),
        });
    }
    Ok(())
}

/// One-pass accumulator of [`StackFactor`]; push samples, end experiments, finish.
#[derive(Debug)]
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
    w: Vec<f64>,
    /// The last L samples, newest first per channel.
    hist: History,
    /// Block of window rows [1, W(k)ᵀ] not yet in the factor (column-major).
    block: DMatrix<f64>,
    filled: usize,
    /// Holds the factor of [𝟙 𝒲] of the current experiment, (q+1)×(q+1), and updates it.
    updater: Updater,
    s_part: Vec<f64>,
    s: Vec<f64>,
    ss_part: Vec<f64>,
    ss: Vec<f64>,
    // Totals over experiments.
    total: DMatrix<f64>,
    windows: usize,
    samples: usize,
    sumsq: Vec<f64>,
    means: Vec<Vec<f64>>,
    /// Largest |value| per channel (for the constant-channel test).
    magnitudes: Vec<f64>,
}

/// Samples between additions of the partial sums into the totals.
const FLUSH: usize = 4096;

impl Accumulator {
    /// Accumulator for m outputs, r inputs, past and future horizons. `names` are the channel
    /// names [outputs…, inputs…] used in error messages.
    pub fn new(m: usize, r: usize, past: usize, future: usize, names: Vec<String>) -> Result<Self> {
        check_window_shape(m, r, past, future, &names)?;
        let d = m + r;
        let l = past + future;
        let q = l * d;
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
            w: vec![0.0; d],
            hist: History::new(d, l),
            block: DMatrix::zeros(BLOCK_ROWS, q + 1),
            filled: 0,
            updater: Updater::new(q + 1, workers()),
            s_part: vec![0.0; d],
            s: vec![0.0; d],
            ss_part: vec![0.0; d],
            ss: vec![0.0; d],
            total: DMatrix::zeros(q, q),
            windows: 0,
            samples: 0,
            sumsq: vec![0.0; d],
            means: Vec::new(),
            magnitudes: vec![0.0; d],
        })
    }

    /// The same accumulator with `threads` update threads (tests of the merge).
    #[cfg(test)]
    fn with_threads(mut self, threads: usize) -> Self {
        self.updater = Updater::new(self.total.nrows() + 1, threads);
        self
    }

    /// Samples needed per experiment: one window, L = p + f.
    pub fn min_samples(&self) -> usize {
        self.l
    }

    /// Numbers stored (factors, row blocks — the one being filled and at most three per
    /// update thread —, sample history, sums): depends on the horizons and channels only,
    /// never on the number of samples pushed.
    pub fn stored_len(&self) -> usize {
        let (q1, w) = (self.total.nrows() + 1, self.updater.pool.threads());
        (1 + 3 * w) * self.block.len() + w * q1 * q1 + self.total.len() + self.hist.stored_len() + 6 * self.d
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
        let w = &mut self.w;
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
            self.magnitudes[c] = self.magnitudes[c].max(v.abs());
            w[c] = v - self.shift[c];
        }
        self.hist.push(w);
        for ((sp, ssp), wc) in self.s_part.iter_mut().zip(self.ss_part.iter_mut()).zip(&self.w) {
            *sp += wc;
            *ssp += wc * wc;
        }
        self.t += 1;
        if self.t % FLUSH == 0 {
            self.flush_sums();
        }
        if self.t >= self.l {
            // The window whose newest sample is this one: k = t − f (0-based, t samples seen).
            let (f, p, row) = (self.future, self.past, self.filled);
            self.block[(row, 0)] = 1.0;
            for c in 0..d {
                let rc = self.hist.recent(c);
                for o in 0..f {
                    self.block[(row, 1 + o * d + c)] = rc[f - 1 - o];
                }
                for i in 1..=p {
                    self.block[(row, 1 + (f + i - 1) * d + c)] = rc[f - 1 + i];
                }
            }
            self.filled += 1;
            if self.filled == BLOCK_ROWS {
                self.flush_block()?;
            }
        }
        Ok(())
    }

    fn flush_sums(&mut self) {
        for (s, p) in self.s.iter_mut().zip(self.s_part.iter_mut()) {
            *s += *p;
            *p = 0.0;
        }
        for (s, p) in self.ss.iter_mut().zip(self.ss_part.iter_mut()) {
            *s += *p;
            *p = 0.0;
        }
    }

    fn flush_block(&mut self) -> Result<()> {
        if self.filled > 0 {
            let full = std::mem::replace(&mut self.block, DMatrix::zeros(BLOCK_ROWS, self.total.nrows() + 1));
            self.updater.send(full, self.filled)?;
        }
        self.filled = 0;
        Ok(())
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
        self.flush_sums();
        self.flush_block()?;
        let raug = self.updater.take()?;
        let q = l * d;
        let nw = tn - l + 1;
        let mu: Vec<f64> = self.s.iter().map(|s| s / tn as f64).collect();
        // R₂₂ (centered on the window-column means m_w), plus the row √n_w (m_w − μ)ᵀ.
        let r00 = raug[(0, 0)];
        let mut rc = raug.view((1, 1), (q, q)).into_owned();
        let mut row = DMatrix::<f64>::from_fn(1, q, |_, j| {
            let mw = raug[(0, 1 + j)] / r00;
            (nw as f64).sqrt() * (mw - mu[j % d])
        });
        qrupdate::update(&mut rc, &mut row, 1);
        // Merge into the total factor (the strict lower part of rc is zero by construction).
        qrupdate::update(&mut self.total, &mut rc, q);
        for (c, mc) in mu.iter().enumerate() {
            self.sumsq[c] += self.ss[c] - tn as f64 * mc * mc;
        }
        self.means
            .push(mu.iter().zip(&self.shift).map(|(m, s)| m + s).collect());
        self.windows += nw;
        self.samples += tn;
        // Reset the experiment state.
        self.t = 0;
        self.hist.clear();
        self.s.iter_mut().chain(self.s_part.iter_mut()).for_each(|v| *v = 0.0);
        self.ss.iter_mut().chain(self.ss_part.iter_mut()).for_each(|v| *v = 0.0);
        Ok(())
    }

    /// Ends the last experiment and returns the scaled factor.
    pub fn finish(mut self) -> Result<StackFactor> {
        self.end_experiment()?;
        if self.windows == 0 {
            return Err(IdentError::TooShort {
                have: 0,
                need: self.l,
                why: "no data".into(),
            });
        }
        let scale = channel_scales(&self.sumsq, self.samples, &self.magnitudes, &self.names)?;
        let (d, q) = (self.d, self.l * self.d);
        let mut factor = self.total;
        for j in 0..q {
            let s = 1.0 / scale[j % d];
            for i in 0..=j {
                factor[(i, j)] *= s;
            }
            for i in j + 1..q {
                factor[(i, j)] = 0.0;
            }
        }
        Ok(StackFactor {
            m: self.m,
            r: self.r,
            past: self.past,
            future: self.future,
            factor,
            windows: self.windows,
            samples: self.samples,
            scale,
            means: self.means,
            accumulation: Accumulation::SquareRoot { gram_bound: None },
        })
    }
}

/// Accumulates the factor of in-memory experiments (checked to agree on channels and
/// sampling time).
pub fn accumulate(data: &[crate::IoData], past: usize, future: usize) -> Result<StackFactor> {
    crate::data::common_shape(data)?;
    accumulate_record(&data, past, future)
}

/// Window factors already accumulated from an immutable record, by (past, future): the
/// estimators ask for the same factor several times (the feedthrough check, the final
/// estimate), and a record whose samples cannot change ([`crate::csvio::CsvRecord`]) keeps
/// them here ([`Record::factor_memo`]). At most [`FactorMemo::CAPACITY`] factors of
/// (L·d)² numbers each, the oldest dropped first.
#[derive(Debug, Default)]
pub struct FactorMemo {
    entries: std::sync::Mutex<Vec<((usize, usize), StackFactor)>>,
}

impl FactorMemo {
    pub const CAPACITY: usize = 4;

    fn get(&self, past: usize, future: usize) -> Option<StackFactor> {
        let entries = self.entries.lock().ok()?;
        entries
            .iter()
            .find(|(k, _)| *k == (past, future))
            .map(|(_, f)| f.clone())
    }

    fn put(&self, past: usize, future: usize, factor: &StackFactor) {
        if let Ok(mut entries) = self.entries.lock() {
            if entries.len() >= Self::CAPACITY {
                entries.remove(0);
            }
            entries.push(((past, future), factor.clone()));
        }
    }
}

/// Accumulates the factor of a record's windows for past p and future f: the Gram route of
/// [`crate::gram`] (one pass), kept when its error bound is at most
/// [`crate::gram::GRAM_TOLERANCE`]; else the square-root accumulation in a second pass.
/// [`StackFactor::accumulation`] says which. A record with a [`FactorMemo`] gives a factor it
/// was asked for before without a pass.
pub fn accumulate_record(data: &dyn Record, past: usize, future: usize) -> Result<StackFactor> {
    check_record_windows(data, past, future)?;
    if let Some(memo) = data.factor_memo() {
        if let Some(f) = memo.get(past, future) {
            return Ok(f);
        }
        let f = accumulate_fresh(data, past, future)?;
        memo.put(past, future, &f);
        return Ok(f);
    }
    accumulate_fresh(data, past, future)
}

fn accumulate_fresh(data: &dyn Record, past: usize, future: usize) -> Result<StackFactor> {
    in_data_units(data, |data| {
        let gram = crate::gram::accumulate_as_is(data, past, future)?;
        match gram.factor {
            Some(f) if gram.bound <= crate::gram::GRAM_TOLERANCE => Ok(f),
            _ => {
                let mut f = accumulate_into(data, past, future, |a| a)?;
                f.accumulation = Accumulation::SquareRoot {
                    gram_bound: Some(gram.bound),
                };
                Ok(f)
            }
        }
    })
}

/// `accumulate` on the record scaled by [`Scaling::of`] it, with the factor's channel scales and
/// means converted back to the record's units. R itself is of data scaled to unit RMS, so it
/// does not change: the factor is the one of unlimited exponent range (see [`crate::scaling`]).
pub(crate) fn in_data_units(
    data: &dyn Record,
    accumulate: impl FnOnce(&dyn Record) -> Result<StackFactor>,
) -> Result<StackFactor> {
    let scaling = Scaling::of(data)?;
    if scaling.is_identity() {
        return accumulate(data);
    }
    let scaled = scaling.record(data)?;
    let mut f = accumulate(&scaled)?;
    factor_to_units(&mut f, &scaling);
    Ok(f)
}

/// A factor accumulated from data scaled by `scaling`, in the units of the data: its channel
/// scales and means divided by the factors (exact, powers of two).
pub(crate) fn factor_to_units(f: &mut StackFactor, scaling: &Scaling) {
    f.scale = f.scale.iter().zip(scaling.gains()).map(|(s, g)| s / g).collect();
    f.means = scaling.means_from_scaled(&f.means);
}

/// The square-root accumulation alone (one pass), whatever the conditioning.
pub fn accumulate_square_root(data: &dyn Record, past: usize, future: usize) -> Result<StackFactor> {
    check_record_windows(data, past, future)?;
    in_data_units(data, |data| accumulate_into(data, past, future, |a| a))
}

fn accumulate_into(
    data: &dyn Record,
    past: usize,
    future: usize,
    setup: impl FnOnce(Accumulator) -> Accumulator,
) -> Result<StackFactor> {
    let (m, r) = data.channels();
    let mut acc = setup(Accumulator::new(m, r, past, future, data.names())?);
    crate::record::feed(data, &mut acc)?;
    acc.finish()
}

impl Sink for Accumulator {
    fn sample(&mut self, y: &[f64], u: &[f64]) -> Result<()> {
        self.push(y, u)
    }
    fn end(&mut self) -> Result<()> {
        self.end_experiment()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::IoData;

    /// Sinusoids plus LCG noise (full rank windows), with an offset on the outputs.
    fn record(n: usize, off: f64, seed: f64) -> IoData {
        let mut s = (seed * 1e3) as u64 + 1;
        let mut rnd = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let y = DMatrix::from_fn(n, 2, |k, j| {
            off + ((k as f64 * 0.37 + seed + j as f64).sin() * 3.0) + rnd()
        });
        let u = DMatrix::from_fn(n, 1, |k, _| {
            (k as f64 * 1.3 + seed).cos() + 0.1 * (k % 7) as f64 + rnd()
        });
        IoData::new(u, y, 0.1).unwrap()
    }

    /// The explicit data matrix of the windows (centered per experiment on the mean of all its
    /// samples, scaled by the pooled RMS), built independently of the accumulator: one row per
    /// window k = p … N−f, column (o, c) at `index(o, c)`.
    fn explicit(
        data: &[IoData],
        p: usize,
        f: usize,
        idx: impl Fn(isize, usize) -> usize,
    ) -> (DMatrix<f64>, Vec<Vec<f64>>, Vec<f64>) {
        let d = 3;
        let mut sumsq = [0.0; 3];
        let mut centered = Vec::new();
        let mut means = Vec::new();
        for e in data {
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
        let rows: usize = centered.iter().map(|wc| wc.nrows() + 1 - p - f).sum();
        let mut big = DMatrix::<f64>::zeros(rows, (p + f) * d);
        let mut row = 0;
        for wc in &centered {
            for k in p..=wc.nrows() - f {
                for o in -(p as isize)..f as isize {
                    for c in 0..d {
                        big[(row, idx(o, c))] = wc[((k as isize + o) as usize, c)] / sc[c];
                    }
                }
                row += 1;
            }
        }
        (big, means, sc)
    }

    /// The streamed factor is the R of the explicitly built data matrix (two experiments with
    /// different offsets, one long enough for many block updates, one shorter than a block):
    /// its Gram matrix equals 𝒲ᵀ𝒲 and R equals nalgebra's QR of 𝒲 up to the signs of its rows.
    #[test]
    fn streamed_factor_is_the_qr_of_the_window_data() {
        let (p, f) = (3, 2);
        let data = [record(9000, 5.0, 0.2), record(11, -2.0, 1.0)];
        // One update thread, or three (blocks round-robin, factors merged): the same R.
        let fac = accumulate_into(&data.as_slice(), p, f, |a| a.with_threads(1)).unwrap();
        let fac3 = accumulate_into(&data.as_slice(), p, f, |a| a.with_threads(3)).unwrap();
        assert!((fac.gram() - fac3.gram()).norm() < 1e-12 * fac.gram().norm());
        let (big, means, sc) = explicit(&data, p, f, |o, c| fac.index(o, c));
        let phi = big.tr_mul(&big);
        let err = (&phi - fac.gram()).norm() / phi.norm();
        assert!(err < 1e-12, "relative difference of the Gram matrices {err:.3e}");
        let want = big.clone().qr().r();
        let q = fac.factor.nrows();
        for i in 0..q {
            let s = want[(i, i)].signum() * fac.factor[(i, i)].signum();
            for j in 0..q {
                let diff = (s * fac.factor[(i, j)] - want[(i, j)]).abs();
                assert!(
                    diff < 1e-9 * want[(0, 0)].abs(),
                    "R[{i},{j}]: {} vs {}",
                    fac.factor[(i, j)],
                    want[(i, j)]
                );
            }
        }
        assert_eq!(fac.windows, 9000 - (p + f) + 1 + 11 - (p + f) + 1);
        assert_eq!(big.nrows(), fac.windows);
        // Each experiment's own means, channels [y; u].
        assert_eq!(fac.means.len(), 2);
        for (got, want) in fac.means.iter().zip(&means) {
            for (a, b) in got.iter().zip(want) {
                assert!((a - b).abs() < 1e-12 * (1.0 + b.abs()), "mean {a} vs {b}");
            }
        }
        for (a, b) in fac.scale.iter().zip(&sc) {
            assert!((a - b).abs() < 1e-12 * b);
        }
        // The shorter past is the leading block: the factor of the windows with past 1 (over
        // the same windows k = 3 …).
        let short = fac.with_past(1).unwrap();
        // Columns of the short window in its own order (offsets 0, 1, −1), located in 𝒲.
        let offsets: Vec<(isize, usize)> = [0isize, 1, -1]
            .iter()
            .flat_map(|&o| (0..3).map(move |c| (o, c)))
            .collect();
        for (j, &(o, c)) in offsets.iter().enumerate() {
            assert_eq!(short.index(o, c), j);
        }
        let sub = DMatrix::from_fn(big.nrows(), offsets.len(), |i, j| {
            big[(i, fac.index(offsets[j].0, offsets[j].1))]
        });
        let want = sub.tr_mul(&sub);
        let err = (&want - short.gram()).norm() / want.norm();
        assert!(err < 1e-12, "with_past: {err:.3e}");
    }

    /// The Gram route (lagged products, Cholesky) against the explicitly built window data and
    /// against the square-root accumulator, on records that cross its blocks of samples, end
    /// exactly on a block boundary, and are shorter than a block: the same Gram matrix, the
    /// same R up to the signs of its rows, the same means, scales and window count; and the
    /// automatic choice keeps it (the data are well conditioned).
    #[test]
    fn gram_route_equals_the_explicit_window_data() {
        let (p, f) = (4, 3);
        let b = crate::gram::BLOCK;
        let data = [
            record(b + 2500, 5.0, 0.2),
            record(2 * b, -2.0, 1.0),
            record(12, 40.0, 2.0),
        ];
        let g = crate::gram::accumulate(&data.as_slice(), p, f).unwrap();
        let fac = g.factor.clone().unwrap();
        let (big, means, sc) = explicit(&data, p, f, |o, c| fac.index(o, c));
        let phi = big.tr_mul(&big);
        let err = (&phi - fac.gram()).norm() / phi.norm();
        assert!(err < 1e-12, "relative difference of the Gram matrices {err:.3e}");
        let sq = accumulate_square_root(&data.as_slice(), p, f).unwrap();
        assert_eq!(sq.accumulation, Accumulation::SquareRoot { gram_bound: None });
        let q = fac.factor.nrows();
        for i in 0..q {
            let s = sq.factor[(i, i)].signum() * fac.factor[(i, i)].signum();
            for j in 0..q {
                let diff = (s * fac.factor[(i, j)] - sq.factor[(i, j)]).abs();
                assert!(
                    diff < 1e-9 * sq.factor[(0, 0)].abs(),
                    "R[{i},{j}]: {} vs {}",
                    fac.factor[(i, j)],
                    sq.factor[(i, j)]
                );
            }
        }
        assert_eq!((fac.windows, fac.samples), (sq.windows, sq.samples));
        assert_eq!(fac.windows, big.nrows());
        for (got, want) in fac.means.iter().zip(&means) {
            for (a, b) in got.iter().zip(want) {
                assert!((a - b).abs() < 1e-12 * (1.0 + b.abs()), "mean {a} vs {b}");
            }
        }
        for (a, b) in fac.scale.iter().zip(&sc) {
            assert!((a - b).abs() < 1e-12 * b);
        }
        assert!(g.bound <= crate::gram::GRAM_TOLERANCE, "bound {:.2e}", g.bound);
        let auto = accumulate_record(&data.as_slice(), p, f).unwrap();
        assert!(matches!(auto.accumulation, Accumulation::Gram { bound, .. } if bound == g.bound));
        // Errors as in the square-root path.
        let short = [record(6, 0.0, 0.3)];
        assert!(matches!(
            crate::gram::accumulate(&short.as_slice(), p, f),
            Err(IdentError::TooShort { have: 6, need: 7, .. })
        ));
        let mut bad = record(50, 0.0, 0.1);
        bad.u[(17, 0)] = f64::NAN;
        // (IoData::new would refuse the NaN; the record trait takes it as it is.)
        assert!(matches!(
            crate::gram::accumulate(&std::slice::from_ref(&bad), p, f),
            Err(IdentError::NonFinite { sample: 17, ref column }) if column == "u1"
        ));
    }

    /// Memory independent of N: the accumulator stores the same numbers after 1e3 and 1e5
    /// samples, and the factor is (L·d)×(L·d) whatever N.
    #[test]
    fn storage_does_not_grow_with_the_data() {
        let names = vec!["y1".into(), "y2".into(), "u".into()];
        let mut sizes = Vec::new();
        for n in [1000usize, 100_000] {
            let mut acc = Accumulator::new(2, 1, 6, 4, names.clone()).unwrap();
            let before = acc.stored_len();
            for k in 0..n {
                let t = k as f64;
                acc.push(&[(0.3 * t).sin(), (0.11 * t).cos()], &[((k * 7919) % 13) as f64])
                    .unwrap();
            }
            assert_eq!(acc.stored_len(), before, "storage grew while pushing {n} samples");
            sizes.push(before);
            let fac = acc.finish().unwrap();
            assert_eq!(fac.factor.shape(), (30, 30));
            assert_eq!(fac.windows, n - 9);
        }
        assert_eq!(sizes[0], sizes[1]);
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
            acc.finish(),
            Err(IdentError::TooShort { have: 1, need: 4, .. })
        ));
        let mut acc = Accumulator::new(1, 1, 1, 1, vec!["y".into(), "u".into()]).unwrap();
        for k in 0..50 {
            acc.push(&[k as f64], &[3.0]).unwrap();
        }
        assert!(matches!(acc.finish(), Err(IdentError::Constant(c)) if c == "u"));
    }
}
