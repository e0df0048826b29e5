//! Held-out validation of an identified model on a [`Record`] (the measures of MATLAB's
//! `compare` and `resid`), in two passes over the data, memory independent of its length.
//!
//! Definitions (docs/formats.md, "washout compare"):
//!
//! * every experiment is detrended by its own channel means (u and y) — not by the means the
//!   model was identified with;
//! * **simulation fit** per output, NRMSE: fit = 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖) over all samples
//!   of all experiments, ŷ the free run x(k+1) = A x + B u, ŷ = C x + D u from x₀ per
//!   experiment, x₀ the least-squares fit of y − ŷ₀ = C Aᵏ x₀ (ŷ₀: the run from rest);
//!   undefined (`None`) when ρ(A) ≥ 1 − 10⁻⁹ ([`STABILITY_MARGIN`]);
//! * **K-step prediction fit**: the innovation predictor x̂(k+1) = A x̂ + B u + K (y − C x̂ − D u)
//!   from x̂₀ per experiment, x̂₀ the least-squares fit of the one-step residuals from rest,
//!   ε₀(k) = C (A − KC)ᵏ x̂₀; ŷ(k|k−K) starts from x̂(s|s−1), s = max(k − K + 1, 0), and runs
//!   x(j+1) = A x + B u(j) for j = s…k−1, ŷ = C x(k) + D u(k). K = 1 is the one-step predictor.
//!   Undefined when ρ(A − KC) ≥ 1 − 10⁻⁹. Without K (K = 0) it equals the simulation;
//! * **residual tests** of the one-step residuals (with x̂₀): [`crate::validate::ResidualSums`].
//!
//! Pass 1, per experiment: the channel means and the square-root least-squares data of x₀ and
//! x̂₀. The regression needs data detrended by means known only at the end of the experiment;
//! the response is affine in the means, so it is accumulated on the raw data with the means as
//! extra regressors and solved once they are known (`initial.rs`: blocked Householder updates
//! of a triangular factor, the normal equations never formed; minimum-norm x₀).
//!
//! Pass 2: the simulation, the predictor and its K-step runs (one open-loop run started per
//! sample, kept for the largest K: memory min(K, length)·n), the fit sums, the residual sums and the last
//! samples for a plot.

use crate::error::{IdentError, Result};
use crate::initial::InitialState;
use crate::record::{self, Record, Sink};
use crate::scaling::Scaling;
use crate::validate::{ResidualSums, ResidualTests};
use nalgebra::{DMatrix, DVector};
use std::collections::VecDeque;
use washout_core::StateSpace;

/// A model is treated as unstable (its free run undefined) when its spectral radius is at
/// least 1 − `STABILITY_MARGIN`.
pub const STABILITY_MARGIN: f64 = 1e-9;

/// What to compute.
#[derive(Debug, Clone, PartialEq)]
pub struct CompareOptions {
    /// Prediction horizons K ≥ 1 (duplicates are dropped, the order is kept).
    pub horizons: Vec<usize>,
    /// Lags L of the residual tests.
    pub lags: usize,
    /// Samples kept at the end of the record for a plot.
    pub plot_samples: usize,
}

impl Default for CompareOptions {
    fn default() -> Self {
        CompareOptions {
            horizons: vec![1],
            lags: 25,
            plot_samples: 2000,
        }
    }
}

/// Fits of one prediction horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct HorizonFit {
    pub horizon: usize,
    /// Per output, % (`None` when the predictor is unstable).
    pub fit: Vec<Option<f64>>,
}

/// One plotted sample, in the data's units (the experiment's means added back).
#[derive(Debug, Clone, PartialEq)]
pub struct PlotSample {
    /// Sample number counted over all experiments.
    pub index: usize,
    /// Experiment number (0-based).
    pub experiment: usize,
    pub measured: Vec<f64>,
    /// The free run (`None` for an unstable model).
    pub simulated: Option<Vec<f64>>,
    /// The K-step prediction for the largest K (`None` for an unstable predictor).
    pub predicted: Option<Vec<f64>>,
}

/// The comparison of a model with data.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub samples: usize,
    /// Samples per experiment.
    pub lengths: Vec<usize>,
    /// Per experiment, the channel means [ȳ; ū] that were removed.
    pub means: Vec<Vec<f64>>,
    /// ρ(A).
    pub spectral_radius: f64,
    pub model_stable: bool,
    /// ρ(A − KC).
    pub predictor_spectral_radius: f64,
    pub predictor_stable: bool,
    /// Whether a K was given (else K = 0 and the prediction is the simulation).
    pub innovation_gain: bool,
    /// Per output, % (`None` for an unstable model).
    pub simulation_fit: Vec<Option<f64>>,
    /// Per horizon, in the order asked.
    pub prediction_fit: Vec<HorizonFit>,
    /// Per experiment, the initial state of the simulation (in deviations from the means);
    /// `None` for an unstable model.
    pub x0: Option<Vec<DVector<f64>>>,
    /// Per experiment, the initial state x̂₀ of the predictor; `None` for an unstable
    /// predictor.
    pub x0_predictor: Option<Vec<DVector<f64>>>,
    /// Residual tests of the one-step residuals; `None` for an unstable predictor.
    pub residuals: Option<ResidualTests>,
    /// The horizon of [`PlotSample::predicted`] (the largest asked).
    pub plot_horizon: usize,
    /// The last [`CompareOptions::plot_samples`] samples.
    pub tail: Vec<PlotSample>,
}

/// The longest prediction horizon K: the K-step runs keep min(K, length) states, and each
/// sample advances all of them.
pub const MAX_HORIZON: usize = 100_000;

/// Checks prediction horizons before any work: each between 1 and [`MAX_HORIZON`], at least
/// one.
pub fn check_horizons(horizons: &[usize]) -> Result<()> {
    if horizons.is_empty() {
        return Err(IdentError::Settings("no prediction horizon given".into()));
    }
    if horizons.contains(&0) {
        return Err(IdentError::Settings("prediction horizons must be at least 1".into()));
    }
    if let Some(&h) = horizons.iter().find(|&&h| h > MAX_HORIZON) {
        return Err(IdentError::TooLarge {
            what: "the prediction horizon".into(),
            value: h.to_string(),
            limit: MAX_HORIZON,
            why: "each sample advances that many open-loop runs".into(),
        });
    }
    Ok(())
}

/// Compares `model` (discrete time) with innovation gain `k` (n×m; `None`: K = 0) to `data`,
/// as defined in the module documentation: two passes over `data`. The lags, horizons and
/// sample count are checked before anything is allocated; the record is scaled by powers of
/// two ([`crate::scaling`], one factor for all outputs) and the means and plot samples
/// converted back, so that the sums do not overflow whatever the data's units.
pub fn compare(
    model: &StateSpace,
    k: Option<&DMatrix<f64>>,
    data: &dyn Record,
    opts: &CompareOptions,
) -> Result<Comparison> {
    let (m, r) = (model.noutputs(), model.ninputs());
    let (dm, dr) = data.channels();
    if (dm, dr) != (m, r) {
        return Err(IdentError::Dimension(format!(
            "the model has {r} input(s) and {m} output(s), the data {dr} input(s) and {dm} output(s)"
        )));
    }
    crate::validate::check_lags(opts.lags)?;
    check_horizons(&opts.horizons)?;
    let samples: usize = data.lengths()?.iter().sum();
    if samples <= opts.lags + 1 {
        return Err(IdentError::TooShort {
            have: samples,
            need: opts.lags + 2,
            why: "comparison with residual tests".into(),
        });
    }
    // One factor for all outputs: the initial states are least squares over the outputs
    // unweighted, in the data's units.
    let scaling = Scaling::of(data)?.common_output_factor();
    if scaling.is_identity() {
        return compare_as_is(model, k, data, opts);
    }
    let (ms, ks, t) = scaling.model_to_scaled(model, k)?;
    let mut c = compare_as_is(&ms, ks.as_ref(), &scaling.record(data)?, opts)?;
    c.means = scaling.means_from_scaled(&c.means);
    for x in c.x0.iter_mut().chain(c.x0_predictor.iter_mut()).flatten() {
        *x /= t;
    }
    for s in &mut c.tail {
        s.measured = scaling.outputs_from_scaled(&s.measured);
        s.simulated = s.simulated.as_ref().map(|v| scaling.outputs_from_scaled(v));
        s.predicted = s.predicted.as_ref().map(|v| scaling.outputs_from_scaled(v));
    }
    Ok(c)
}

/// [`compare`] on the record as it is.
fn compare_as_is(
    model: &StateSpace,
    k: Option<&DMatrix<f64>>,
    data: &dyn Record,
    opts: &CompareOptions,
) -> Result<Comparison> {
    let (n, m, r) = (model.nstates(), model.noutputs(), model.ninputs());
    let (dm, dr) = data.channels();
    if (dm, dr) != (m, r) {
        return Err(IdentError::Dimension(format!(
            "the model has {r} input(s) and {m} output(s), the data {dr} input(s) and {dm} output(s)"
        )));
    }
    if model.dt().is_none() {
        return Err(IdentError::Settings("comparison needs a discrete-time model".into()));
    }
    let kg = match k {
        Some(k) if k.shape() != (n, m) => {
            return Err(IdentError::Dimension(format!(
                "K is {}x{}, expected {n}x{m} (states x outputs)",
                k.nrows(),
                k.ncols()
            )))
        }
        Some(k) => k.clone(),
        None => DMatrix::zeros(n, m),
    };
    let mut horizons: Vec<usize> = Vec::new();
    for &h in &opts.horizons {
        if !horizons.contains(&h) {
            horizons.push(h);
        }
    }
    if horizons.is_empty() {
        return Err(IdentError::Settings("no prediction horizon given".into()));
    }
    let (a, b, c, d) = (model.a(), model.b(), model.c(), model.d());
    let abar = a - &kg * c;
    let bbar = b - &kg * d;
    let rho = spectral_radius(a)?;
    let rho_bar = spectral_radius(&abar)?;
    let stable = rho < 1.0 - STABILITY_MARGIN;
    let pstable = rho_bar < 1.0 - STABILITY_MARGIN;

    // Pass 1: means and initial states.
    let mut first = FirstPass {
        m,
        sum: vec![0.0; m + r],
        len: 0,
        before: 0,
        sim: stable.then(|| InitialState::new(a, b, &DMatrix::zeros(n, m), c, d)),
        pred: pstable.then(|| InitialState::new(&abar, &bbar, &kg, c, d)),
        exps: Vec::new(),
    };
    record::feed(data, &mut first)?;
    first.end()?;
    let exps = first.exps;
    let samples: usize = exps.iter().map(|e| e.len).sum();
    if samples <= opts.lags + 1 {
        return Err(IdentError::TooShort {
            have: samples,
            need: opts.lags + 2,
            why: "comparison with residual tests".into(),
        });
    }

    // Pass 2: fits, residual tests, plot tail.
    let kmax = *horizons.iter().max().unwrap_or(&1);
    let mut second = SecondPass {
        a: a.clone(),
        b: b.clone(),
        c: c.clone(),
        d: d.clone(),
        k: kg,
        stable,
        pstable,
        horizons: horizons.clone(),
        kmax,
        exps: &exps,
        exp: 0,
        t: 0,
        index: 0,
        samples,
        plot_samples: opts.plot_samples,
        yd: DVector::zeros(m),
        ud: DVector::zeros(r),
        yhat: DVector::zeros(m),
        e: DVector::zeros(m),
        tmp: DVector::zeros(n),
        xs: DVector::zeros(n),
        xp: DVector::zeros(n),
        runs: VecDeque::new(),
        first_run: 0,
        spare: Vec::new(),
        sy: vec![0.0; m],
        syy: vec![0.0; m],
        ymax: vec![0.0; m],
        ses: vec![0.0; m],
        sek: vec![vec![0.0; m]; horizons.len()],
        tests: ResidualSums::new(m, r, opts.lags),
        tail: VecDeque::new(),
    };
    record::feed(data, &mut second)?;
    second.end()?;
    if second.exp != exps.len() || second.index != samples {
        return Err(IdentError::Internal(format!(
            "the record delivered {} samples in {} experiments on its second pass, {samples} in {} on its first",
            second.index,
            second.exp,
            exps.len()
        )));
    }
    let var: Vec<f64> = (0..m)
        .map(|i| second.syy[i] - second.sy[i] * second.sy[i] / samples as f64)
        .collect();
    for (i, v) in var.iter().enumerate() {
        if !(*v > 0.0 && (v / samples as f64).sqrt() > 1e-12 * second.ymax[i]) {
            return Err(IdentError::Constant(format!("output {}", i + 1)));
        }
    }
    let fit = |err: &[f64], defined: bool| -> Vec<Option<f64>> {
        err.iter()
            .zip(&var)
            .map(|(e, v)| {
                let f = 100.0 * (1.0 - (e / v).sqrt());
                (defined && f.is_finite()).then_some(f)
            })
            .collect()
    };
    let residuals = if pstable { Some(second.tests.finish()?) } else { None };
    Ok(Comparison {
        samples,
        lengths: exps.iter().map(|e| e.len).collect(),
        means: exps.iter().map(|e| e.mean.clone()).collect(),
        spectral_radius: rho,
        model_stable: stable,
        predictor_spectral_radius: rho_bar,
        predictor_stable: pstable,
        innovation_gain: k.is_some(),
        simulation_fit: fit(&second.ses, stable),
        prediction_fit: horizons
            .iter()
            .zip(&second.sek)
            .map(|(&h, err)| HorizonFit {
                horizon: h,
                fit: fit(err, pstable),
            })
            .collect(),
        x0: stable.then(|| exps.iter().map(|e| e.x0.clone()).collect()),
        x0_predictor: pstable.then(|| exps.iter().map(|e| e.x0_pred.clone()).collect()),
        residuals,
        plot_horizon: kmax,
        tail: second.tail.into_iter().collect(),
    })
}

/// ρ(M), 0 for an empty matrix.
fn spectral_radius(mat: &DMatrix<f64>) -> Result<f64> {
    Ok(washout_core::linalg::eigvals(mat)?
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max))
}

/// What pass 1 learns about one experiment.
struct Experiment {
    len: usize,
    /// [ȳ; ū].
    mean: Vec<f64>,
    x0: DVector<f64>,
    x0_pred: DVector<f64>,
}

struct FirstPass {
    m: usize,
    sum: Vec<f64>,
    len: usize,
    /// Samples of the experiments before the current one.
    before: usize,
    sim: Option<InitialState>,
    pred: Option<InitialState>,
    exps: Vec<Experiment>,
}

impl Sink for FirstPass {
    fn sample(&mut self, y: &[f64], u: &[f64]) -> Result<()> {
        let sample = self.before + self.len;
        for (i, v) in y.iter().chain(u).enumerate() {
            if !v.is_finite() {
                let column = if i < self.m {
                    format!("output {}", i + 1)
                } else {
                    format!("input {}", i - self.m + 1)
                };
                return Err(IdentError::NonFinite { column, sample });
            }
            self.sum[i] += v;
        }
        for ls in [&mut self.sim, &mut self.pred].into_iter().flatten() {
            ls.push(y, u);
        }
        self.len += 1;
        Ok(())
    }

    fn end(&mut self) -> Result<()> {
        if self.len == 0 {
            return Ok(());
        }
        let mean: Vec<f64> = self.sum.iter().map(|s| s / self.len as f64).collect();
        let solve = |ls: &mut Option<InitialState>| -> Result<DVector<f64>> {
            match ls {
                Some(ls) => {
                    let x = ls.solve(&mean)?;
                    ls.reset();
                    Ok(x)
                }
                None => Ok(DVector::zeros(0)),
            }
        };
        let x0 = solve(&mut self.sim)?;
        let x0_pred = solve(&mut self.pred)?;
        self.exps.push(Experiment {
            len: self.len,
            mean,
            x0,
            x0_pred,
        });
        self.before += self.len;
        self.len = 0;
        self.sum.fill(0.0);
        Ok(())
    }
}

struct SecondPass<'a> {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    k: DMatrix<f64>,
    stable: bool,
    pstable: bool,
    horizons: Vec<usize>,
    kmax: usize,
    exps: &'a [Experiment],
    exp: usize,
    /// Sample within the experiment.
    t: usize,
    /// Sample over all experiments.
    index: usize,
    samples: usize,
    plot_samples: usize,
    yd: DVector<f64>,
    ud: DVector<f64>,
    yhat: DVector<f64>,
    e: DVector<f64>,
    tmp: DVector<f64>,
    /// Simulation state.
    xs: DVector<f64>,
    /// One-step predictor state x̂(t|t−1).
    xp: DVector<f64>,
    /// Open-loop runs started from x̂(s|s−1), s = first_run, first_run + 1, …, t.
    runs: VecDeque<DVector<f64>>,
    first_run: usize,
    spare: Vec<DVector<f64>>,
    sy: Vec<f64>,
    syy: Vec<f64>,
    ymax: Vec<f64>,
    ses: Vec<f64>,
    sek: Vec<Vec<f64>>,
    tests: ResidualSums,
    tail: VecDeque<PlotSample>,
}

impl Sink for SecondPass<'_> {
    fn sample(&mut self, y: &[f64], u: &[f64]) -> Result<()> {
        let exps = self.exps;
        let Some(ex) = exps.get(self.exp) else {
            return Err(IdentError::Internal(
                "the record delivered more experiments on its second pass than on its first".into(),
            ));
        };
        if self.t >= ex.len {
            return Err(IdentError::Internal(format!(
                "experiment {} has more samples on the second pass than the {} of the first",
                self.exp + 1,
                ex.len
            )));
        }
        let m = y.len();
        if self.t == 0 {
            if self.stable {
                self.xs.copy_from(&ex.x0);
            }
            if self.pstable {
                self.xp.copy_from(&ex.x0_pred);
            }
        }
        for (i, yi) in y.iter().enumerate() {
            self.yd[i] = yi - ex.mean[i];
            self.sy[i] += self.yd[i];
            self.syy[i] += self.yd[i] * self.yd[i];
            self.ymax[i] = self.ymax[i].max(yi.abs());
        }
        for (j, uj) in u.iter().enumerate() {
            self.ud[j] = uj - ex.mean[m + j];
        }
        let keep = self.plot_samples > 0 && self.index + self.plot_samples >= self.samples;
        let mut simulated = None;
        let mut predicted = None;
        if self.stable {
            // ŷ = C x + D u; x ← A x + B u.
            self.yhat.gemv(1.0, &self.c, &self.xs, 0.0);
            self.yhat.gemv(1.0, &self.d, &self.ud, 1.0);
            for i in 0..m {
                self.ses[i] += (self.yd[i] - self.yhat[i]).powi(2);
            }
            if keep {
                simulated = Some(self.yhat.iter().zip(&ex.mean).map(|(v, mu)| v + mu).collect());
            }
            self.tmp.gemv(1.0, &self.a, &self.xs, 0.0);
            self.tmp.gemv(1.0, &self.b, &self.ud, 1.0);
            std::mem::swap(&mut self.xs, &mut self.tmp);
        }
        if self.pstable {
            // The open-loop run started now, from x̂(t|t−1).
            let mut run = self.spare.pop().unwrap_or_else(|| DVector::zeros(self.xp.len()));
            run.copy_from(&self.xp);
            self.runs.push_back(run);
            // ŷ(t|t−K) from the run started at max(t − K + 1, 0).
            for (h, &kh) in self.horizons.iter().enumerate() {
                let start = (self.t + 1).saturating_sub(kh);
                let x = &self.runs[start - self.first_run];
                self.yhat.gemv(1.0, &self.c, x, 0.0);
                self.yhat.gemv(1.0, &self.d, &self.ud, 1.0);
                for i in 0..m {
                    self.sek[h][i] += (self.yd[i] - self.yhat[i]).powi(2);
                }
                if keep && kh == self.kmax {
                    predicted = Some(self.yhat.iter().zip(&ex.mean).map(|(v, mu)| v + mu).collect());
                }
            }
            // One-step residual e = y − C x̂ − D u; x̂ ← A x̂ + B u + K e.
            self.e.copy_from(&self.yd);
            self.e.gemv(-1.0, &self.c, &self.xp, 1.0);
            self.e.gemv(-1.0, &self.d, &self.ud, 1.0);
            self.tests.push(self.e.as_slice(), self.ud.as_slice());
            self.tmp.gemv(1.0, &self.a, &self.xp, 0.0);
            self.tmp.gemv(1.0, &self.b, &self.ud, 1.0);
            self.tmp.gemv(1.0, &self.k, &self.e, 1.0);
            std::mem::swap(&mut self.xp, &mut self.tmp);
            // Runs still needed at t + 1 started at s ≥ t + 2 − K_max; advance them.
            while self.first_run + self.kmax < self.t + 2 {
                if let Some(old) = self.runs.pop_front() {
                    self.spare.push(old);
                }
                self.first_run += 1;
            }
            for x in self.runs.iter_mut() {
                self.tmp.gemv(1.0, &self.a, x, 0.0);
                self.tmp.gemv(1.0, &self.b, &self.ud, 1.0);
                std::mem::swap(x, &mut self.tmp);
            }
        }
        if keep {
            self.tail.push_back(PlotSample {
                index: self.index,
                experiment: self.exp,
                measured: y.to_vec(),
                simulated,
                predicted,
            });
            if self.tail.len() > self.plot_samples {
                self.tail.pop_front();
            }
        }
        self.t += 1;
        self.index += 1;
        Ok(())
    }

    fn end(&mut self) -> Result<()> {
        if self.t == 0 {
            return Ok(());
        }
        if self.t != self.exps[self.exp].len {
            return Err(IdentError::Internal(format!(
                "experiment {} has {} samples on the second pass, {} on the first",
                self.exp + 1,
                self.t,
                self.exps[self.exp].len
            )));
        }
        self.exp += 1;
        self.t = 0;
        self.spare.extend(self.runs.drain(..));
        self.first_run = 0;
        self.tests.end_experiment();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::IoData;

    /// A static gain (no states): the fits are those of y = D u, from any offsets.
    #[test]
    fn static_gain_has_no_initial_state() {
        let d = DMatrix::from_row_slice(1, 1, &[2.0]);
        let model = StateSpace::gain(d, washout_core::Domain::Discrete(0.1)).unwrap();
        let u = DMatrix::from_fn(60, 1, |i, _| ((i * 7) % 11) as f64 - 1.5);
        let y = DMatrix::from_fn(60, 1, |i, _| {
            2.0 * u[(i, 0)] + 4.0 + if i % 2 == 0 { 0.1 } else { -0.1 }
        });
        let data = vec![IoData::new(u, y, 0.1).unwrap()];
        let opts = CompareOptions {
            horizons: vec![1, 3],
            lags: 5,
            plot_samples: 10,
        };
        let c = compare(&model, None, &data, &opts).unwrap();
        assert_eq!(c.x0.as_ref().unwrap()[0].len(), 0);
        // ‖e‖ = 0.1 √60 exactly (the alternating part, zero mean); ‖y − ȳ‖ from the data.
        let yd: Vec<f64> = (0..60).map(|i| data[0].y[(i, 0)] - c.means[0][0]).collect();
        let want = 100.0 * (1.0 - (0.01 * 60.0f64).sqrt() / yd.iter().map(|v| v * v).sum::<f64>().sqrt());
        let sim = c.simulation_fit[0].unwrap();
        assert!((sim - want).abs() < 1e-9, "{sim} vs {want}");
        for h in &c.prediction_fit {
            assert_eq!(h.fit[0], c.simulation_fit[0]);
        }
        assert_eq!(c.tail.len(), 10);
        // The residual alternates: r(1) = −1 (up to the ends), clearly not white.
        let t = c.residuals.unwrap();
        assert!(
            t.residual_acf[0][0] < -0.9 && !t.residual_white,
            "{:?}",
            t.residual_acf[0]
        );
    }
}
