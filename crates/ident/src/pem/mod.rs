//! Prediction-error refinement of an identified model (the step after the subspace estimate
//! in MATLAB's `ssest`/`pem`, ControlSystemIdentification.jl's `newpem`, SIPPY):
//! Levenberg–Marquardt on the sum of squared errors, with analytic gradients.
//!
//! * [`Focus::Prediction`] minimizes the one-step prediction error of the innovation model
//!   x(k+1) = A x + B u + K e, y = C x + D u + e with K free (paper eq. (24)): consistent on
//!   closed-loop data, where the input depends on past noise;
//! * [`Focus::Simulation`] minimizes the simulation (output) error with K = 0: the open-loop
//!   model that best reproduces the output from the input alone. Biased under feedback; the
//!   result says when the input looks correlated with past output errors.
//!
//! Method:
//! * the data are centred on each experiment's mean and scaled to unit RMS per channel, and
//!   the state basis is normalized to unit state covariance, so that every parameter is of
//!   order one;
//! * the parameters are data-driven local coordinates ([`param`]): steps orthogonal to the
//!   similarity transformations, re-centred at every accepted step;
//! * the initial state of every experiment is estimated with the model;
//! * the Jacobian is accumulated by sensitivity recursions in square-root form ([`pass`]):
//!   each Levenberg–Marquardt step is a small least-squares problem
//!   min ‖R₁₁ δ + r‖² + λ ‖D δ‖² on its triangular factor (Marquardt's column scaling D),
//!   and the damping λ follows the gain ratio (H. B. Nielsen, "Damping parameter in
//!   Marquardt's method", IMM-REP-1999-05);
//! * a step that makes A − K C (prediction) or A (simulation) unstable is refused like a
//!   step that does not decrease the cost; an unstable starting model is first made stable
//!   (a Kalman gain for the predictor; for the simulation, the unstable poles of A reflected
//!   into the unit disc, then B, D and x(0) re-estimated by linear least squares);
//! * if the refinement cannot improve on the starting model, the starting model is kept and
//!   the result says why ([`Status::Kept`]).
//!
//! Written here because the crates for Levenberg–Marquardt (`levenberg-marquardt`, argmin)
//! want the residual vector and the Jacobian in memory, while this works in passes over a
//! [`Record`] with memory independent of the number of samples.

mod param;
mod pass;

use crate::error::{IdentError, Result};
use crate::record::Record;
use crate::scaling::{Scaled, Scaling};
use crate::validate::Feedback;
use nalgebra::{DMatrix, DVector};
use param::{Free, Inner};
pub use pass::Paired;
use pass::{Cost, Units};
use washout_core::StateSpace;

/// What the refinement minimizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Focus {
    /// One-step prediction error of the innovation model, K free.
    Prediction,
    /// Simulation (output) error, K = 0.
    Simulation,
}

/// Options of [`refine`].
#[derive(Debug, Clone, PartialEq)]
pub struct RefineOptions {
    pub focus: Focus,
    /// D is estimated (else kept at the starting model's value).
    pub feedthrough: bool,
    /// Largest number of Levenberg–Marquardt iterations (default 60).
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction (default 1e-9).
    pub tolerance: f64,
    /// Lags of the check for feedback in the simulation focus (default 25; 0: no check).
    pub lags: usize,
}

impl RefineOptions {
    pub fn new(focus: Focus) -> Self {
        RefineOptions {
            focus,
            feedthrough: false,
            max_iterations: 60,
            tolerance: 1e-9,
            lags: 25,
        }
    }
}

/// How the refinement ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// The cost stopped decreasing (relative decrease below the tolerance, or no step
    /// decreases it): a local minimum.
    Converged,
    /// The iteration limit was reached while the cost was still decreasing.
    IterationLimit,
    /// The starting model was kept, for the reason given.
    Kept(String),
}

/// The refined model and what the refinement did.
#[derive(Debug, Clone)]
pub struct Refined {
    /// The model (data units, deviations from the experiment means, discrete time); the
    /// starting model when [`Status::Kept`].
    pub model: StateSpace,
    /// Innovation gain (zero in the simulation focus).
    pub k: DMatrix<f64>,
    /// Covariance of the final errors (data units): the innovation covariance in the
    /// prediction focus, the output-error covariance in the simulation focus.
    pub noise_cov: DMatrix<f64>,
    /// Initial state of each experiment, in the state basis of `model`.
    pub x0: Vec<DVector<f64>>,
    /// Fit (%) per output, 100 (1 − ‖e‖/‖y − ȳ‖), of the starting model (its initial states
    /// estimated; None when it is unstable in the sense of the focus) and of the result, on
    /// the data refined on, in the sense of the focus.
    pub fit_before: Option<Vec<f64>>,
    pub fit_after: Vec<f64>,
    /// Sum of squared errors (scaled units) before (None as for the fit) and after.
    pub cost_before: Option<f64>,
    pub cost_after: f64,
    pub iterations: usize,
    /// Passes over the data.
    pub passes: usize,
    pub status: Status,
    pub focus: Focus,
    /// Simulation focus: evidence of feedback in the data (the input correlated with past
    /// output errors), as a sentence; None when not seen or not checked.
    pub feedback_warning: Option<String>,
}

/// Refines `model` (with innovation gain `k`, ignored in the simulation focus) on `data`.
/// `means` are the per-experiment channel means [y; u] the model's deviations are taken from
/// (those of the identification); None: each experiment's own mean. Errors are about the
/// data or the sizes; a refinement that cannot improve returns the starting model with
/// [`Status::Kept`]. The data are scaled by powers of two first ([`crate::scaling`]; the
/// model, means and results converted exactly), so that no sum overflows whatever their units.
pub fn refine(
    model: &StateSpace,
    k: Option<&DMatrix<f64>>,
    data: &dyn Record,
    means: Option<&[Vec<f64>]>,
    opts: &RefineOptions,
) -> Result<Refined> {
    check_channels(model, data)?;
    let scaling = Scaling::of(data)?;
    if scaling.is_identity() {
        return refine_as_is(model, k, data, means, opts);
    }
    let (ms, ks, t) = scaling.model_to_scaled(model, k)?;
    let means = means.map(|mu| scaling.means_to_scaled(mu));
    let mut r = refine_as_is(&ms, ks.as_ref(), &scaling.record(data)?, means.as_deref(), opts)?;
    (r.model, r.k) = scaling.model_from_scaled(&r.model, &r.k, t)?;
    r.noise_cov = scaling.covariance_from_scaled(&r.noise_cov);
    for x in &mut r.x0 {
        *x /= t;
    }
    Ok(r)
}

/// [`refine`] on the record as it is.
fn refine_as_is(
    model: &StateSpace,
    k: Option<&DMatrix<f64>>,
    data: &dyn Record,
    means: Option<&[Vec<f64>]>,
    opts: &RefineOptions,
) -> Result<Refined> {
    check_channels(model, data)?;
    let (n, m) = (model.nstates(), model.noutputs());
    let dt = model
        .dt()
        .ok_or_else(|| IdentError::Settings("refinement needs a discrete-time model".into()))?;
    if n == 0 {
        return Err(IdentError::Settings(
            "refinement needs a model with at least one state".into(),
        ));
    }
    if let Some(k) = k {
        if k.shape() != (n, m) {
            return Err(IdentError::Dimension(format!(
                "K is {}x{}, expected {n}x{m}",
                k.nrows(),
                k.ncols()
            )));
        }
    }
    let (units, lens) = pass::stats(data, means, &data.names())?;
    let mut passes = 1;
    let sy = DVector::from_iterator(m, units.scale[..m].iter().copied());
    let prediction = opts.focus == Focus::Prediction;
    let k0 = match (prediction, k) {
        (true, Some(k)) => k.clone(),
        _ => DMatrix::zeros(n, m),
    };
    let start = units.to_inner(model, &k0);
    let free = Free {
        d: opts.feedthrough,
        k: prediction,
        ac: true,
    };
    let ex = lens.len();
    let zero_x0 = vec![vec![0.0; n]; ex];
    let mut run = Run {
        data,
        units: &units,
        passes: &mut passes,
    };
    let keep = |run: &mut Run, why: String| -> Result<Refined> {
        let stable = stable(&start, opts.focus);
        let evaluated = if stable { run.with_x0(&start, ex).ok() } else { None };
        let (x0, c0) = match evaluated {
            Some(v) => v,
            None => {
                // Unstable in the focus' sense: report the cost of the first samples only
                // as undefined (the error grows without bound).
                return Ok(finish_unevaluated(
                    run,
                    model.clone(),
                    k0.clone(),
                    ex,
                    opts,
                    Status::Kept(why),
                ));
            }
        };
        let fit = fits(&c0);
        Ok(finish(
            run,
            model.clone(),
            k0.clone(),
            &c0,
            &x0,
            (Some(fit.clone()), fit, Some(c0.total), c0.total),
            0,
            Status::Kept(why),
            opts,
            &sy,
        ))
    };
    // A stable starting point.
    let start_ok = match stabilized(&start, opts.focus) {
        Ok(s) => s,
        Err(why) => return keep(&mut run, why),
    };
    let (mut cur, restabilized) = start_ok;
    if restabilized && opts.focus == Focus::Simulation {
        // Reflected poles: B, D by linear least squares given A, C (one exact Gauss–Newton step).
        let lin = Free {
            d: opts.feedthrough,
            k: false,
            ac: false,
        };
        let basis = param::directions(&cur, lin);
        let dirs = param::split(&cur, lin, &basis);
        let rf = run.jacobian(&cur, &dirs, &zero_x0)?;
        if let Some((delta, _)) = lm_step(&rf, 0.0) {
            let step = &basis * DVector::from_column_slice(&delta[ex * n..]);
            cur = cur.moved(lin, step.as_slice());
        }
    }
    // Normalize the state basis: unit state covariance.
    let c_probe = run.cost(&cur, &zero_x0, 0)?;
    if let Some(t) = normalizer(&c_probe.xx) {
        cur = transform(&cur, &t.0, &t.1);
    }
    // The starting model with its initial states estimated.
    let (mut x0, mut cost_cur) = match run.with_x0(&cur, ex) {
        Ok(v) => v,
        Err(e) => return keep(&mut run, format!("the starting model cannot be evaluated ({e})")),
    };
    // The starting model itself was unstable in the focus' sense: no fit before.
    let (fit_before, cost_before) = if restabilized {
        (None, None)
    } else {
        (Some(fits(&cost_cur)), Some(cost_cur.total))
    };
    let cost_reference = cost_cur.total;
    // Levenberg–Marquardt.
    let mut lambda = 1e-3;
    let mut nu = 2.0;
    let mut iterations = 0;
    let mut status = Status::IterationLimit;
    'outer: while iterations < opts.max_iterations {
        iterations += 1;
        let basis = param::directions(&cur, free);
        let dirs = param::split(&cur, free, &basis);
        let rf = match run.jacobian(&cur, &dirs, &x0) {
            Ok(rf) => rf,
            Err(e) => {
                status = Status::Kept(format!("the sensitivities could not be computed ({e})"));
                break;
            }
        };
        let v = cost_cur.total;
        loop {
            let Some((delta, pred)) = lm_step(&rf, lambda) else {
                status = Status::Converged;
                break 'outer;
            };
            if pred.is_nan() || pred <= 1e-15 * v.max(f64::MIN_POSITIVE) {
                status = Status::Converged;
                break 'outer;
            }
            let step = &basis * DVector::from_column_slice(&delta[ex * n..]);
            let trial = cur.moved(free, step.as_slice());
            let trial_x0: Vec<Vec<f64>> = x0
                .iter()
                .enumerate()
                .map(|(e, x)| x.iter().zip(&delta[e * n..(e + 1) * n]).map(|(a, b)| a + b).collect())
                .collect();
            let ok = stable(&trial, opts.focus);
            let tried = if ok { run.cost(&trial, &trial_x0, 0).ok() } else { None };
            match tried {
                Some(c) if c.total.is_finite() && c.total < v => {
                    let gain = (v - c.total) / pred;
                    lambda *= (1.0 / 3.0f64).max(1.0 - (2.0 * gain - 1.0).powi(3));
                    nu = 2.0;
                    let decrease = (v - c.total) / v.max(f64::MIN_POSITIVE);
                    cur = trial;
                    x0 = trial_x0;
                    cost_cur = c;
                    if decrease < opts.tolerance {
                        status = Status::Converged;
                        break 'outer;
                    }
                    continue 'outer;
                }
                _ => {
                    lambda *= nu;
                    nu *= 2.0;
                    if lambda > 1e16 {
                        status = Status::Converged;
                        break 'outer;
                    }
                }
            }
        }
    }
    if let Status::Kept(why) = status {
        return keep(&mut run, why);
    }
    if cost_cur.total.is_nan() || cost_cur.total > cost_reference {
        return keep(
            &mut run,
            format!(
                "the refined model's cost {:.6e} is not below the starting model's {:.6e}",
                cost_cur.total, cost_reference
            ),
        );
    }
    let final_cost = run.cost(&cur, &x0, if prediction { 0 } else { opts.lags })?;
    let fit_after = fits(&final_cost);
    let (out_model, k_out) = units.to_data(&cur, dt)?;
    Ok(finish(
        &mut run,
        out_model,
        k_out,
        &final_cost,
        &x0,
        (fit_before, fit_after, cost_before, final_cost.total),
        iterations,
        status,
        opts,
        &sy,
    ))
}

/// A model's fit on a record in the sense of a focus, with the initial state of every
/// experiment estimated by least squares (the held-out score of order and feedthrough
/// selection).
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Per output, 100 (1 − ‖e‖/‖y − ȳ‖) (%).
    pub fit: Vec<f64>,
    /// Σ‖e‖² in units of each output's RMS on the record (comparable between models on
    /// the same record).
    pub cost: f64,
    pub samples: usize,
}

/// Evaluates models on one record (its statistics computed once): the simulation error
/// (`Focus::Simulation`, K ignored) or the one-step prediction error, each experiment
/// centred on its own mean.
pub struct Evaluator<'a> {
    data: &'a dyn Record,
    /// The record scaled by powers of two when its units need it ([`crate::scaling`]); the
    /// models are converted to its units.
    scaled: Option<Scaled<'a>>,
    units: Units,
    ex: usize,
    samples: usize,
}

impl<'a> Evaluator<'a> {
    pub fn new(data: &'a dyn Record) -> Result<Self> {
        let scaling = Scaling::of(data)?;
        let scaled = if scaling.is_identity() {
            None
        } else {
            Some(scaling.record(data)?)
        };
        let rec: &dyn Record = match &scaled {
            Some(s) => s,
            None => data,
        };
        let (units, lens) = pass::stats(rec, None, &data.names())?;
        Ok(Evaluator {
            data,
            scaled,
            units,
            ex: lens.len(),
            samples: lens.iter().sum(),
        })
    }

    /// The record the passes read (scaled when needed).
    fn record(&self) -> &dyn Record {
        match &self.scaled {
            Some(s) => s,
            None => self.data,
        }
    }

    /// Samples of the record the models are evaluated on.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The evaluation, or None when the model is unstable in the focus' sense (A − KC or
    /// A), where the error is not defined.
    pub fn evaluate(&self, model: &StateSpace, k: Option<&DMatrix<f64>>, focus: Focus) -> Result<Option<Evaluation>> {
        match self.prepare(model, k, focus)? {
            Some((_, _, c)) => Ok(Some(Evaluation {
                fit: fits(&c),
                cost: c.total,
                samples: c.samples,
            })),
            None => Ok(None),
        }
    }

    /// The model in the record's inner units (K zeroed in the simulation focus), its
    /// least-squares initial states and its cost; None when unstable in the focus' sense.
    fn prepare(&self, model: &StateSpace, k: Option<&DMatrix<f64>>, focus: Focus) -> Result<Option<Prepared>> {
        check_channels(model, self.data)?;
        let converted = match &self.scaled {
            Some(s) => Some(s.scaling().model_to_scaled(model, k)?),
            None => None,
        };
        let (model, k) = match &converted {
            Some((m, k, _)) => (m, k.as_ref()),
            None => (model, k),
        };
        let kk = match (focus, k) {
            (Focus::Prediction, Some(k)) => k.clone(),
            _ => DMatrix::zeros(model.nstates(), model.noutputs()),
        };
        let inner = self.units.to_inner(model, &kk);
        if !stable(&inner, focus) {
            return Ok(None);
        }
        let mut passes = 0;
        let mut run = Run {
            data: self.record(),
            units: &self.units,
            passes: &mut passes,
        };
        let (x0, c) = run.with_x0(&inner, self.ex)?;
        Ok(Some((inner, x0, c)))
    }

    /// The paired comparison of model `a` against model `b` on the record (each with its
    /// own least-squares initial states): the mean difference of their squared errors per
    /// sample and its standard error, which, unlike the two costs' own spreads, cancels the
    /// error both models share. None when either is unstable in the focus' sense.
    pub fn compare(
        &self,
        a: (&StateSpace, Option<&DMatrix<f64>>),
        b: (&StateSpace, Option<&DMatrix<f64>>),
        focus: Focus,
    ) -> Result<Option<Paired>> {
        let mut prepared = Vec::new();
        for (model, k) in [a, b] {
            match self.prepare(model, k, focus)? {
                Some((inner, x0, _)) => prepared.push((inner, x0)),
                None => return Ok(None),
            }
        }
        let (ia, xa) = &prepared[0];
        let (ib, xb) = &prepared[1];
        pass::paired(self.record(), &self.units, (ia, xa), (ib, xb)).map(Some)
    }
}

/// A model in a record's inner units, its initial states per experiment and its cost.
type Prepared = (Inner, Vec<Vec<f64>>, Cost);

/// The model's output and input counts against the data's.
fn check_channels(model: &StateSpace, data: &dyn Record) -> Result<()> {
    let (m, r) = (model.noutputs(), model.ninputs());
    let (dm, dr) = data.channels();
    if (dm, dr) != (m, r) {
        return Err(IdentError::Dimension(format!(
            "the model has {m} output(s) and {r} input(s), the data {dm} and {dr}"
        )));
    }
    Ok(())
}

/// The passes of one refinement, counted.
struct Run<'a> {
    data: &'a dyn Record,
    units: &'a Units,
    passes: &'a mut usize,
}

impl Run<'_> {
    fn cost(&mut self, model: &Inner, x0: &[Vec<f64>], lags: usize) -> Result<Cost> {
        *self.passes += 1;
        pass::cost(self.data, self.units, model, x0, lags)
    }
    fn jacobian(&mut self, model: &Inner, dirs: &[param::Direction], x0: &[Vec<f64>]) -> Result<DMatrix<f64>> {
        *self.passes += 1;
        pass::jacobian(self.data, self.units, model, dirs, x0)
    }
    /// The initial states by linear least squares (the response is linear in them), and
    /// the cost with them.
    fn with_x0(&mut self, model: &Inner, ex: usize) -> Result<(Vec<Vec<f64>>, Cost)> {
        let n = model.n();
        let zero = vec![vec![0.0; n]; ex];
        let rf = self.jacobian(model, &[], &zero)?;
        let x0 = match lm_step(&rf, 0.0) {
            Some((delta, _)) => delta.chunks(n).map(|c| c.to_vec()).collect(),
            None => zero,
        };
        let c = self.cost(model, &x0, 0)?;
        Ok((x0, c))
    }
}

#[allow(clippy::too_many_arguments)]
fn finish(
    run: &mut Run,
    model: StateSpace,
    k: DMatrix<f64>,
    cost: &Cost,
    x0: &[Vec<f64>],
    (fit_before, fit_after, cost_before, cost_after): (Option<Vec<f64>>, Vec<f64>, Option<f64>, f64),
    iterations: usize,
    status: Status,
    opts: &RefineOptions,
    sy: &DVector<f64>,
) -> Refined {
    let ns = cost.samples.max(1) as f64;
    let s = DMatrix::from_diagonal(sy);
    let noise_cov = &s * (&cost.ee / ns) * &s;
    let feedback_warning = if opts.focus == Focus::Simulation {
        feedback_evidence(cost)
    } else {
        None
    };
    Refined {
        model,
        k,
        noise_cov,
        x0: x0.iter().map(|v| DVector::from_column_slice(v)).collect(),
        fit_before,
        fit_after,
        cost_before,
        cost_after,
        iterations,
        passes: *run.passes,
        status,
        focus: opts.focus,
        feedback_warning,
    }
}

/// The result for a starting model that is kept but cannot be evaluated (unstable in the
/// focus' sense): no fits.
fn finish_unevaluated(
    run: &mut Run,
    model: StateSpace,
    k: DMatrix<f64>,
    ex: usize,
    opts: &RefineOptions,
    status: Status,
) -> Refined {
    let (n, m) = (model.nstates(), model.noutputs());
    Refined {
        model,
        k,
        noise_cov: DMatrix::zeros(m, m),
        x0: vec![DVector::zeros(n); ex],
        fit_before: None,
        fit_after: vec![f64::NEG_INFINITY; m],
        cost_before: None,
        cost_after: f64::INFINITY,
        iterations: 0,
        passes: *run.passes,
        status,
        focus: opts.focus,
        feedback_warning: None,
    }
}

/// Fit (%) per output from a cost pass.
fn fits(c: &Cost) -> Vec<f64> {
    c.per_output
        .iter()
        .zip(&c.output_var)
        .map(|(e, v)| 100.0 * (1.0 - (e / v.max(f64::MIN_POSITIVE)).sqrt()))
        .collect()
}

/// Inputs correlated with past simulation errors beyond the 99 % band: a sign of feedback.
fn feedback_evidence(c: &Cost) -> Option<String> {
    let t = c.tests.as_ref()?;
    let f = Feedback::from_cross(&t.cross_corr, t.band);
    f.seen().then(|| {
        format!(
            "the data look closed-loop: the input is correlated with past output errors ({} of {} lags outside the 99 % band ±{:.4}, largest |r| = {:.3}); a simulation-focus model of closed-loop data is biased, use --focus prediction",
            f.outside, f.tested, f.band, f.largest
        )
    })
}

/// Whether the matrix the focus needs stable (A − KC or A) has spectral radius below
/// 1 − 1e-9.
fn stable(model: &Inner, focus: Focus) -> bool {
    radius(model, focus).is_some_and(|rho| rho < 1.0 - 1e-9)
}

/// Spectral radius of the matrix whose stability the focus needs.
fn radius(model: &Inner, focus: Focus) -> Option<f64> {
    let m = match focus {
        Focus::Prediction => &model.a - &model.k * &model.c,
        Focus::Simulation => model.a.clone(),
    };
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let ev = washout_core::linalg::eigvals(&m).ok()?;
    Some(ev.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// A stable starting model for the focus (and whether it had to be changed), or why none.
fn stabilized(start: &Inner, focus: Focus) -> std::result::Result<(Inner, bool), String> {
    let rho = radius(start, focus).ok_or("the starting model has non-finite entries")?;
    if rho < 1.0 - 1e-9 {
        return Ok((start.clone(), false));
    }
    match focus {
        Focus::Prediction => {
            // A Kalman predictor gain for (A, C) with the innovation structure of K and a
            // small floor on the process noise (scaled units: unit innovation variance).
            let (n, m) = (start.n(), start.m());
            let qn = &start.k * start.k.transpose() + DMatrix::identity(n, n) * 1e-6;
            let rn = DMatrix::identity(m, m);
            let nn = start.k.clone();
            let kal = washout_core::mateqn::dkalman(&start.a, &start.c, &qn, &rn, Some(&nn)).map_err(|e| {
                format!("the predictor A - KC of the starting model is unstable (rho = {rho:.4}) and no stabilizing Kalman gain exists ({e})")
            })?;
            let mut out = start.clone();
            out.k = -kal.l;
            match radius(&out, focus) {
                Some(r) if r < 1.0 - 1e-9 => Ok((out, true)),
                _ => Err(format!(
                    "the predictor A - KC of the starting model is unstable (rho = {rho:.4}) and the Kalman gain did not stabilize it"
                )),
            }
        }
        Focus::Simulation => {
            let (q, mut t) = start.a.clone().schur().unpack();
            let n = t.nrows();
            let mut i = 0;
            while i < n {
                let size = if i + 1 < n && t[(i + 1, i)].abs() > 0.0 { 2 } else { 1 };
                let block = t.view((i, i), (size, size)).into_owned();
                let rb = washout_core::linalg::eigvals(&block)
                    .map_err(|e| format!("the poles of A could not be computed ({e})"))?
                    .iter()
                    .map(|z| z.norm())
                    .fold(0.0, f64::max);
                if rb >= 1.0 - 1e-9 {
                    // Eigenvalues λ of the block become λ/ρ_b² (moduli ≤ 1/ρ_b, angles kept):
                    // the reflection of the outermost one into the unit disc.
                    let s = (1.0 / (rb * rb)).min(0.999 / rb);
                    for a in 0..size {
                        for b in 0..size {
                            t[(i + a, i + b)] *= s;
                        }
                    }
                }
                i += size;
            }
            let mut out = start.clone();
            out.a = &q * t * q.transpose();
            match radius(&out, focus) {
                Some(r) if r < 1.0 - 1e-9 => Ok((out, true)),
                _ => Err(format!(
                    "the starting model is unstable (rho(A) = {rho:.4}) and could not be stabilized"
                )),
            }
        }
    }
}

/// The change of state basis x = L z that makes the state covariance the identity (L the
/// Cholesky factor), as (L, L⁻¹); None when the covariance is not positive definite.
fn normalizer(xx: &DMatrix<f64>) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let n = xx.nrows();
    let scale = xx.trace() / n.max(1) as f64;
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let chol = (xx + DMatrix::identity(n, n) * (1e-12 * scale)).cholesky()?;
    let l = chol.l();
    let li = l.clone().try_inverse()?;
    if washout_core::linalg::rcond(&l) < 1e-8 {
        return None;
    }
    Some((l, li))
}

/// The model in the basis z with x = L z: (L⁻¹ A L, L⁻¹ B, C L, D, L⁻¹ K).
fn transform(model: &Inner, l: &DMatrix<f64>, li: &DMatrix<f64>) -> Inner {
    Inner {
        a: li * &model.a * l,
        b: li * &model.b,
        c: &model.c * l,
        d: model.d.clone(),
        k: li * &model.k,
    }
}

/// The Levenberg–Marquardt step of the factor R of [J e]: δ minimizing
/// ‖R₁₁ δ + r‖² + λ ‖D δ‖² (D the column norms of R₁₁, floored), and the predicted decrease
/// ‖r‖² − ‖R₁₁ δ + r‖². λ = 0: the Gauss–Newton (least-squares) step. None when the problem
/// is degenerate.
fn lm_step(rf: &DMatrix<f64>, lambda: f64) -> Option<(Vec<f64>, f64)> {
    let pt = rf.ncols().checked_sub(1)?;
    if pt == 0 {
        return None;
    }
    let r11 = rf.view((0, 0), (pt, pt)).into_owned();
    let rr = rf.view((0, pt), (pt, 1)).into_owned();
    let norms: Vec<f64> = (0..pt).map(|j| r11.column(j).norm()).collect();
    let top = norms.iter().copied().fold(0.0, f64::max);
    if !(top > 0.0 && top.is_finite()) {
        return None;
    }
    let mut a = DMatrix::zeros(2 * pt, pt);
    a.view_mut((0, 0), (pt, pt)).copy_from(&r11);
    // A floor on the scaling keeps the damped problem full rank (directions the data do
    // not determine get no step).
    let floor = 1e-10 * top;
    for j in 0..pt {
        a[(pt + j, j)] = lambda.sqrt() * norms[j].max(floor) + if lambda == 0.0 { floor } else { 0.0 };
    }
    let mut b = DVector::zeros(2 * pt);
    for i in 0..pt {
        b[i] = -rr[(i, 0)];
    }
    let qr = a.qr();
    let qtb = qr.q().tr_mul(&b);
    let rr_a = qr.r();
    let delta = rr_a.solve_upper_triangular(&qtb.rows(0, pt).into_owned())?;
    if !delta.iter().all(|v| v.is_finite()) {
        return None;
    }
    let resid = &r11 * &delta + &rr;
    let pred = rr.norm_squared() - resid.norm_squared();
    Some((delta.iter().copied().collect(), pred))
}

#[cfg(test)]
mod tests;
