//! Baselines from the paper's related work, for comparison with the full-order washout
//! controller:
//!
//! * washout-filter aided controllers satisfying (8) (continuous: det Â ≠ 0, B̂ = −Â, D̂ = −Ĉ)
//!   or (9) (discrete: det(I − Â) ≠ 0, B̂ = I − Â, D̂ = −Ĉ) — u = −Ĉ (y − w) with w a low-pass
//!   filtered y, so the controller feeds back the high-passed output;
//! * delayed feedback control K(z) = K′ (z^{−d} − 1), a washout controller too (K(1) = 0).
//!
//! Their few parameters are tuned here by Nelder–Mead on the closed-loop spectral radius
//! (discrete) or spectral abscissa (continuous) of the plant model, from several deterministic
//! starting points; the structure limits what they can achieve, which is the paper's point.

use crate::error::{Error, Result};
use crate::linalg;
use crate::lti::{Domain, StateSpace};
use crate::optim::nelder_mead;
use nalgebra::DMatrix;

/// The washout-filter aided controller (8)/(9) with filter matrix Â (m×m) and gain Ĉ (r×m).
pub fn washout_filter(a_hat: DMatrix<f64>, c_hat: DMatrix<f64>, domain: Domain) -> Result<StateSpace> {
    let m = a_hat.nrows();
    if a_hat.ncols() != m || c_hat.ncols() != m {
        return Err(Error::Dimension(format!(
            "washout filter: Â is {}x{}, Ĉ is {}x{}; need m x m and r x m",
            a_hat.nrows(),
            a_hat.ncols(),
            c_hat.nrows(),
            c_hat.ncols()
        )));
    }
    let b_hat = match domain {
        Domain::Continuous => -&a_hat,
        Domain::Discrete(_) => DMatrix::identity(m, m) - &a_hat,
    };
    let rc = linalg::rcond(&b_hat);
    if rc < linalg::RCOND_MIN {
        let what = if matches!(domain, Domain::Continuous) {
            "Â (condition (8))"
        } else {
            "I - Â (condition (9))"
        };
        return Err(Error::Singular {
            what: what.into(),
            rcond: rc,
        });
    }
    let d_hat = -&c_hat;
    StateSpace::new(a_hat, b_hat, c_hat, d_hat, domain)
}

/// Delayed feedback control u(k) = K′ (y(k − d) − y(k)), d ≥ 1 samples, as a state-space
/// controller with a delay line of d·m states.
pub fn delayed_feedback(k_prime: DMatrix<f64>, delay: usize, dt: f64) -> Result<StateSpace> {
    if delay == 0 {
        return Err(Error::Invalid(
            "delayed feedback needs a delay of at least one sample".into(),
        ));
    }
    let (r, m) = k_prime.shape();
    let ns = delay * m;
    let mut a = DMatrix::zeros(ns, ns);
    for i in 1..delay {
        a.view_mut((i * m, (i - 1) * m), (m, m))
            .copy_from(&DMatrix::identity(m, m));
    }
    let mut b = DMatrix::zeros(ns, m);
    b.view_mut((0, 0), (m, m)).copy_from(&DMatrix::identity(m, m));
    let mut c = DMatrix::zeros(r, ns);
    c.view_mut((0, (delay - 1) * m), (r, m)).copy_from(&k_prime);
    StateSpace::discrete(a, b, c, -k_prime, dt)
}

/// Result of a baseline tuning.
#[derive(Debug, Clone)]
pub struct BaselineDesign {
    pub controller: StateSpace,
    /// Closed-loop spectral radius (discrete) or spectral abscissa (continuous) reached.
    pub objective: f64,
    pub stabilizing: bool,
}

/// The closed-loop figure of merit minimized by the tuners (∞ for an ill-posed loop).
fn objective(plant: &StateSpace, k: &StateSpace) -> f64 {
    let Ok(cl) = plant.closed_loop_with(k) else {
        return f64::INFINITY;
    };
    let Ok(poles) = cl.poles() else { return f64::INFINITY };
    let dom = plant.domain();
    poles
        .iter()
        .map(|p| match dom {
            Domain::Continuous => p.re,
            Domain::Discrete(_) => p.norm(),
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

fn tune(
    plant: &StateSpace,
    nparam: usize,
    build: &dyn Fn(&[f64]) -> Result<StateSpace>,
    starts: &[Vec<f64>],
) -> Result<BaselineDesign> {
    let mut best: Option<(Vec<f64>, f64)> = None;
    for x0 in starts {
        debug_assert_eq!(x0.len(), nparam);
        let mut f = |x: &[f64]| build(x).map(|k| objective(plant, &k)).unwrap_or(f64::INFINITY);
        let (x, v) = nelder_mead(&mut f, x0, 0.5, 400 * nparam.max(1));
        if best.as_ref().is_none_or(|b| v < b.1) {
            best = Some((x, v));
        }
    }
    let (x, v) = best.ok_or_else(|| Error::Invalid("no starting point".into()))?;
    let controller = build(&x)?;
    let stabilizing = match plant.domain() {
        Domain::Continuous => v < 0.0,
        Domain::Discrete(_) => v < 1.0,
    };
    Ok(BaselineDesign {
        controller,
        objective: v,
        stabilizing,
    })
}

/// Typical inverse plant gain, to scale the starting gains of the tuners.
fn gain_scale(plant: &StateSpace) -> f64 {
    let grid = super::diagnostics::frequency_grid(&[plant], 200);
    let peak = grid.iter().filter_map(|&w| plant.gain_at(w).ok()).fold(0.0, f64::max);
    if peak > 0.0 && peak.is_finite() {
        1.0 / peak
    } else {
        1.0
    }
}

/// Tunes a washout-filter aided controller (8)/(9) with Â = diag(a_i) and a full gain Ĉ.
/// Discrete filter poles are kept in (0, 1), continuous ones negative.
pub fn design_washout_filter(plant: &StateSpace) -> Result<BaselineDesign> {
    let (r, m) = (plant.ninputs(), plant.noutputs());
    let dom = plant.domain();
    let build = move |x: &[f64]| {
        let pole = |p: f64| match dom {
            Domain::Discrete(_) => 1.0 / (1.0 + (-p).exp()), // logistic: (0, 1)
            Domain::Continuous => -p.exp(),
        };
        let a_hat = DMatrix::from_fn(m, m, |i, j| if i == j { pole(x[i]) } else { 0.0 });
        let c_hat = DMatrix::from_fn(r, m, |i, j| x[m + i * m + j]);
        washout_filter(a_hat, c_hat, dom)
    };
    let g = gain_scale(plant);
    let mut starts = Vec::new();
    for p0 in [0.0, 2.0] {
        for s in [-1.0, 1.0] {
            let mut x = vec![p0; m];
            x.extend((0..r * m).map(|i| if i % (m + 1) == 0 { s * g } else { 0.0 }));
            starts.push(x);
        }
    }
    tune(plant, m + r * m, &build, &starts)
}

/// Tunes a delayed feedback controller K′ (z^{−d} − 1) with a full gain K′ for a given delay.
pub fn design_delayed_feedback(plant: &StateSpace, delay: usize) -> Result<BaselineDesign> {
    let dt = plant
        .dt()
        .ok_or_else(|| Error::Domain("delayed feedback control is designed in discrete time".into()))?;
    let (r, m) = (plant.ninputs(), plant.noutputs());
    let build = move |x: &[f64]| delayed_feedback(DMatrix::from_row_slice(r, m, x), delay, dt);
    let g = gain_scale(plant);
    let starts: Vec<Vec<f64>> = [-1.0, 1.0]
        .iter()
        .map(|s| (0..r * m).map(|i| if i % (m + 1) == 0 { s * g } else { 0.0 }).collect())
        .collect();
    tune(plant, r * m, &build, &starts)
}

/// A baseline tuned for the H2 objective of [`super::h2`] (the same J = tr E[y yᵀ] +
/// ρ tr E[u uᵀ] as the full-order design) inside an acceptance policy.
#[derive(Debug, Clone)]
pub struct H2Baseline {
    pub controller: StateSpace,
    pub cost: super::h2::Cost,
    /// Evaluations of J, and how many of them the policy was asked about.
    pub evaluations: usize,
    pub policy_checks: usize,
}

/// The rules every tuned baseline must pass: an acceptance policy, and closed-loop stability
/// with other models of the same plant ([`super::acceptance::unstable_on`]).
#[derive(Debug, Clone, Default)]
pub struct Rules {
    pub policy: super::acceptance::Policy,
    pub validation: Vec<(String, StateSpace)>,
}

/// Does the controller pass the rules on `plant` (diagnostics without known gains)?
fn admissible(plant: &StateSpace, k: &StateSpace, rules: &Rules) -> Result<()> {
    let diag = super::diagnostics::diagnose(plant, k, None)?;
    let verdict = super::acceptance::assess(plant, &diag, None, &rules.policy);
    if let Some(r) = verdict.rejections.into_iter().next() {
        return Err(Error::Rejected(r));
    }
    match super::acceptance::unstable_on(&rules.validation, k) {
        None => Ok(()),
        Some(r) => Err(Error::Rejected(r)),
    }
}

/// Nelder–Mead on J from each start; the answer is the best point seen that is stable and
/// passes `policy`. The policy (a frequency sweep) is asked only about points whose J beats
/// the best admissible one so far, the only ones that could become the answer; a refused
/// point counts as J = ∞ for the simplex.
#[allow(clippy::too_many_arguments)]
fn tune_h2(
    plant: &StateSpace,
    dist: &super::h2::Disturbance,
    rho: f64,
    rules: &Rules,
    build: &dyn Fn(&[f64]) -> Result<StateSpace>,
    starts: &[Vec<f64>],
    iterations: usize,
) -> Result<H2Baseline> {
    let mut best: Option<(StateSpace, super::h2::Cost)> = None;
    let (mut evaluations, mut policy_checks) = (0usize, 0usize);
    let mut first_error: Option<Error> = None;
    let mut f = |x: &[f64]| -> f64 {
        evaluations += 1;
        let evaluated = build(x).and_then(|k| super::h2::loop_cost(plant, dist, rho, &k).map(|c| (k, c)));
        let (k, cost) = match evaluated {
            Ok(kc) => kc,
            Err(e) => {
                first_error.get_or_insert(e);
                return f64::INFINITY;
            }
        };
        if best.as_ref().is_none_or(|(_, b)| cost.total < b.total) {
            policy_checks += 1;
            if let Err(e) = admissible(plant, &k, rules) {
                first_error.get_or_insert(e);
                return f64::INFINITY;
            }
            best = Some((k, cost));
        }
        cost.total
    };
    for x0 in starts {
        nelder_mead(&mut f, x0, 0.5, iterations);
    }
    let (controller, cost) =
        best.ok_or_else(|| first_error.unwrap_or_else(|| Error::Invalid("no starting point".into())))?;
    Ok(H2Baseline {
        controller,
        cost,
        evaluations,
        policy_checks,
    })
}

/// The washout-filter aided controller (9) (Â = diag(a_i) in (0, 1), full Ĉ) that minimizes J
/// within `rules`; starts: the spectral-radius design of [`design_washout_filter`] and a
/// grid of filter poles and gains.
pub fn design_washout_filter_h2(
    plant: &StateSpace,
    dist: &super::h2::Disturbance,
    rho: f64,
    rules: &Rules,
) -> Result<H2Baseline> {
    let dt = plant
        .dt()
        .ok_or_else(|| Error::Domain("the H2 baselines are designed in discrete time".into()))?;
    let (r, m) = (plant.ninputs(), plant.noutputs());
    let dom = Domain::discrete(dt)?;
    let build = move |x: &[f64]| {
        let a_hat = DMatrix::from_fn(m, m, |i, j| if i == j { 1.0 / (1.0 + (-x[i]).exp()) } else { 0.0 });
        let c_hat = DMatrix::from_fn(r, m, |i, j| x[m + i * m + j]);
        washout_filter(a_hat, c_hat, dom)
    };
    let g = gain_scale(plant);
    let mut starts = Vec::new();
    if let Ok(b) = design_washout_filter(plant) {
        let mut x: Vec<f64> = (0..m)
            .map(|i| {
                let a = b.controller.a()[(i, i)].clamp(1e-9, 1.0 - 1e-9);
                (a / (1.0 - a)).ln()
            })
            .collect();
        x.extend(
            (0..r)
                .flat_map(|i| (0..m).map(move |j| (i, j)))
                .map(|(i, j)| b.controller.c()[(i, j)]),
        );
        starts.push(x);
    }
    for p0 in [0.0, 3.0] {
        for s in [-1.0, 1.0] {
            let mut x = vec![p0; m];
            x.extend((0..r * m).map(|i| if i % (m + 1) == 0 { s * g } else { 0.0 }));
            starts.push(x);
        }
    }
    tune_h2(plant, dist, rho, rules, &build, &starts, 100 * (m + r * m))
}

/// Delayed feedback control K′ (z^{−d} − 1) for a given delay d that minimizes J within
/// `rules`; starts: the spectral-radius design of [`design_delayed_feedback`] and a range of
/// gains.
pub fn design_delayed_feedback_h2(
    plant: &StateSpace,
    dist: &super::h2::Disturbance,
    rho: f64,
    rules: &Rules,
    delay: usize,
) -> Result<H2Baseline> {
    let dt = plant
        .dt()
        .ok_or_else(|| Error::Domain("delayed feedback control is designed in discrete time".into()))?;
    let (r, m) = (plant.ninputs(), plant.noutputs());
    let build = move |x: &[f64]| delayed_feedback(DMatrix::from_row_slice(r, m, x), delay, dt);
    let g = gain_scale(plant);
    let mut starts = Vec::new();
    if let Ok(b) = design_delayed_feedback(plant, delay) {
        starts.push(
            b.controller
                .c()
                .columns((delay - 1) * m, m)
                .transpose()
                .iter()
                .copied()
                .collect::<Vec<f64>>(),
        );
    }
    for s in [-1.0, 1.0] {
        starts.push((0..r * m).map(|i| if i % (m + 1) == 0 { s * g } else { 0.0 }).collect());
    }
    tune_h2(plant, dist, rho, rules, &build, &starts, 100 * (r * m))
}
