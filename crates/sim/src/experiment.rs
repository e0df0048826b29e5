//! The procedure of the paper's Section IV.B on the simulated experiment of Section V, one run:
//!
//! 1. manual control only (60 s);
//! 2. an identification record of `ident_duration` s with a small white excitation on u (the
//!    paper: little usable data near the operating point without support), SSARX;
//! 3. the initial washout design (modal LQG that leaves the modes with |1 − λ| < 0.03 alone,
//!    docs/experiment.md), checked before it is applied, and a supported run with excitation whose
//!    closed-loop record feeds SSARX (without excitation u would be a linear function of past
//!    θ, and the closed-loop data would not identify anything);
//! 4. the redesign from the closed-loop model and a final run;
//! 5. the comparator that shows why washout matters: the conventional observer-based
//!    controller with the same F and L but no blocking zero, which biases u.
//!
//! Every run index has its own random streams (operator scatter, noise, excitation), so the
//! result of a run does not depend on which thread ran it.

use crate::metrics::{metrics, Metrics};
use crate::operator::{Operator, OperatorParams};
use crate::plant::InclinedPendulum;
use crate::sampled::{run, RunConfig, RunResult};
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use washout_core::runtime::ControllerRuntime;
use washout_core::washout::{
    self, acceptance, DesignSpec, ModalSpec, ModalTarget, ModeSelection, ObserverChoice, StateFeedbackChoice,
    WashoutDesign,
};
use washout_core::StateSpace;
use washout_ident::subspace::{identify, Options};
use washout_ident::IoData;

/// Settings of the procedure (defaults: docs/experiment.md).
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentConfig {
    pub seed: u64,
    /// Length of each evaluated phase (s).
    pub duration: f64,
    /// Length of the initial identification record (s).
    pub ident_duration: f64,
    /// White excitation added to u while identifying (N).
    pub excitation: f64,
    pub order: usize,
    pub past: usize,
    pub future: usize,
    /// Relative scatter of the operator's gains per run.
    pub scatter: f64,
    /// Modes this close to z = 1 are left alone by the modal design.
    pub keep: f64,
    /// Amplitude (rad) and period (s) of the drifting incline α(t) = α₀ + A sin(2πt/T) of the
    /// drift phases (the paper's future work).
    pub drift: (f64, f64),
    /// The operator (before the per-run scatter).
    pub operator: OperatorParams,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        ExperimentConfig {
            seed: 0,
            duration: 60.0,
            ident_duration: 20.0,
            excitation: 0.05,
            order: 4,
            past: 40,
            future: 20,
            scatter: 0.1,
            keep: 0.03,
            drift: (0.05, 60.0),
            operator: OperatorParams::default(),
        }
    }
}

/// One evaluated phase of a run.
#[derive(Debug, Clone)]
pub struct Phase {
    pub name: &'static str,
    pub metrics: Metrics,
    /// Mean operator force minus that of manual control (N).
    pub mean_v_shift: f64,
    /// |K(1)| of the applied controller, and the distance of its slowest pole from z = 1.
    pub k1_residual: Option<f64>,
    pub slowest_pole_distance: Option<f64>,
    pub result: RunResult,
}

/// A whole run of the procedure.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub index: usize,
    pub phases: Vec<Phase>,
    /// What happened that a reader should know (designs weakened, phases skipped).
    pub notes: Vec<String>,
    /// Poles of the identified models and of the applied controllers, labelled.
    pub models: Vec<(String, Vec<washout_core::C64>)>,
}

fn record(r: &RunResult, from: usize, dt: f64) -> Option<IoData> {
    let n = r.trace.t.len().checked_sub(from)?;
    IoData::new(
        DMatrix::from_fn(n, 1, |k, _| r.trace.u[from + k]),
        DMatrix::from_fn(n, 1, |k, _| r.trace.theta[from + k]),
        dt,
    )
    .ok()
}

/// Observer measurement weight of the modal LQG design (the experiment's, docs/experiment.md).
pub const OBSERVER_R: f64 = 0.1;

/// Modal LQG washout design with state weight `q` and observer measurement weight `r_obs`.
fn modal_design(model: &StateSpace, q: f64, keep: f64, r_obs: f64) -> washout_core::Result<WashoutDesign> {
    let sel = ModeSelection {
        keep_near_steady_state: keep,
        max_damping: None,
    };
    washout::design(
        model,
        &DesignSpec {
            state_feedback: StateFeedbackChoice::Modal(ModalSpec {
                select: sel.clone(),
                target: ModalTarget::Lqr { q, r: 1.0 },
            }),
            observer: ObserverChoice::Modal(ModalSpec {
                select: sel,
                target: ModalTarget::Lqr { q: 1.0, r: r_obs },
            }),
        },
    )
}

/// The acceptance policy of the experiment and the console ([`acceptance::Policy::apply`]):
/// closed loop stable on the identified model with the poles the gains place, blocking zero
/// met, modulus margin ≥ 0.3, controller poles inside |z| < 0.995, peak controller gain < 50.
pub fn policy() -> acceptance::Policy {
    acceptance::Policy::apply()
}

/// A design that passes [`policy`] before it is applied; the state weight is cut 3× until one
/// does (at most 8 times). Every refusal becomes a note for `phase`.
pub fn checked_design(model: &StateSpace, keep: f64, notes: &mut Vec<String>, phase: &str) -> Option<WashoutDesign> {
    let tried = checked_design_by(model, keep, OBSERVER_R, &|_| None);
    notes.extend(attempt_notes(&tried, phase));
    tried.design
}

/// The weight back-off of [`checked_design`] with the observer's measurement weight given and a
/// further check: `extra` returns why a design that passed the policy is refused (then the
/// next, weaker weight is tried), or `None` to accept it. The log of every attempt is typed.
pub fn checked_design_by(
    model: &StateSpace,
    keep: f64,
    r_obs: f64,
    extra: &dyn Fn(&WashoutDesign) -> Option<acceptance::Rejection>,
) -> acceptance::BackedOff {
    acceptance::back_off(
        model,
        &|q| modal_design(model, q, keep, r_obs),
        &policy(),
        extra,
        acceptance::BackOff::default(),
    )
}

/// The notes of a weight back-off: refusals, the weight that passed, or that nothing did.
pub fn attempt_notes(tried: &acceptance::BackedOff, phase: &str) -> Vec<String> {
    use acceptance::Outcome;
    let mut notes = Vec::new();
    for a in &tried.attempts {
        match &a.outcome {
            Outcome::Accepted if a.weight < 1.0 => notes.push(format!(
                "{phase}: state weight cut to {:.3} to pass the checks",
                a.weight
            )),
            Outcome::Accepted => {}
            Outcome::Failed(e) => notes.push(format!("{phase}: design with q = {:.3} refused: {e}", a.weight)),
            // Designs that merely miss a margin are the normal course of the back-off.
            Outcome::Rejected(r) => {
                if let Some(r) = r.iter().find(|r| !is_margin(r)) {
                    notes.push(format!("{phase}: design with q = {:.2e} rejected: {r}", a.weight));
                }
            }
        }
    }
    if tried.design.is_none() {
        notes.push(format!("{phase}: no design passed the checks; phase skipped"));
    }
    notes
}

fn is_margin(r: &acceptance::Rejection) -> bool {
    use acceptance::Rejection::*;
    matches!(
        r,
        ModulusMargin { .. } | ControllerPole { .. } | PeakGain { .. } | ClosedLoopUnstable { .. }
    )
}

/// The conventional observer-based controller with the same F and L: x̂⁺ = (A + BF + LC + LDF)
/// x̂ − L y, u = F x̂ (positive feedback u = K y, docs/conventions.md). Its K(1) ≠ 0.
pub fn conventional(model: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> washout_core::Result<StateSpace> {
    let (a, b, c, d) = (model.a(), model.b(), model.c(), model.d());
    let ak = a + b * f + l * c + l * d * f;
    StateSpace::new(ak, -l, f.clone(), DMatrix::zeros(f.nrows(), l.ncols()), model.domain())
}

/// Runs `runs` procedures in parallel (rayon); the outcomes are in run order and each depends
/// only on (seed, index), so the thread count does not change any number.
pub fn monte_carlo(cfg: &ExperimentConfig, runs: usize, progress: &(dyn Fn() + Sync)) -> Vec<RunOutcome> {
    use rayon::prelude::*;
    (0..runs)
        .into_par_iter()
        .map(|i| {
            let r = run_procedure(cfg, i);
            progress();
            r
        })
        .collect()
}

/// Runs the whole procedure for run `index`.
pub fn run_procedure(cfg: &ExperimentConfig, index: usize) -> RunOutcome {
    let mut out = RunOutcome {
        index,
        phases: Vec::new(),
        notes: Vec::new(),
        models: Vec::new(),
    };
    if let Some(models) = procedure(cfg, index, &mut out.phases, &mut out.notes) {
        out.models = models;
    }
    out
}

/// SSARX on the record of `r` from sample `from` on; a failure becomes a note.
fn identified(
    r: &RunResult,
    from: usize,
    h: f64,
    opts: &Options,
    what: &str,
    notes: &mut Vec<String>,
) -> Option<StateSpace> {
    match identify(&[record(r, from, h)?], opts) {
        Ok(id) => Some(id.model),
        Err(e) => {
            notes.push(format!("{what} identification failed: {e}"));
            None
        }
    }
}

/// The procedure; stops early (returning `None`) when an identification or a design fails,
/// with the phases run so far and a note saying why.
fn procedure(
    cfg: &ExperimentConfig,
    index: usize,
    phases: &mut Vec<Phase>,
    notes: &mut Vec<String>,
) -> Option<Vec<(String, Vec<washout_core::C64>)>> {
    let plant = InclinedPendulum::default();
    let h = 0.02;
    let alpha = plant.params.alpha;
    let base = cfg.seed.wrapping_mul(1_000_003).wrapping_add(index as u64 * 97);
    let mut scatter_rng = ChaCha8Rng::seed_from_u64(base);
    let params = cfg.operator.scattered(cfg.scatter, &mut scatter_rng);
    // Run k: its own operator stream and excitation stream, `ctrl` as the support (None:
    // manual control), the rail angle given by `incline`.
    let sim = |k: u64, ctrl: Option<&StateSpace>, dur: f64, exc: f64, incline: &dyn Fn(f64) -> f64| {
        let mut op = Operator::new(
            params,
            h,
            plant.holding_force(),
            ChaCha8Rng::seed_from_u64(base + 1 + k),
        );
        let mut rt = ctrl.map(|c| ControllerRuntime::new(c, 1.0).expect("designs on sampled models are discrete"));
        let rc = RunConfig {
            duration: dur,
            excitation_std: exc,
            seed: base + 11 + k,
            ..Default::default()
        };
        run(&plant, &mut op, rt.as_mut(), &rc, 0.01, incline)
    };
    let fixed = |_: f64| alpha;
    let evaluate = |name: &'static str, r: RunResult, design: Option<&StateSpace>, manual_v: f64| {
        let m = metrics(&r, h, 10.0);
        let (k1, slow) = match design {
            Some(k) => {
                let one = washout_core::C64::new(1.0, 0.0);
                let slowest = k
                    .poles()
                    .ok()
                    .map(|ps| ps.iter().map(|p| (p - one).norm()).fold(f64::INFINITY, f64::min));
                (washout::check(k).ok().map(|c| c.residual), slowest)
            }
            None => (None, None),
        };
        Phase {
            name,
            mean_v_shift: m.mean_v - manual_v,
            metrics: m,
            k1_residual: k1,
            slowest_pole_distance: slow,
            result: r,
        }
    };
    let manual = sim(0, None, cfg.duration, 0.0, &fixed);
    let manual_v = metrics(&manual, h, 10.0).mean_v;
    phases.push(evaluate("manual", manual, None, manual_v));
    let opts = Options {
        order: Some(cfg.order),
        past: Some(cfg.past),
        future: Some(cfg.future),
        ..Default::default()
    };
    let ident_run = sim(1, None, cfg.ident_duration, cfg.excitation, &fixed);
    let model0 = identified(&ident_run, 0, h, &opts, "initial", notes)?;
    let d0 = checked_design(&model0, cfg.keep, notes, "initial")?;
    let initial = sim(2, Some(&d0.controller), cfg.duration, cfg.excitation, &fixed);
    let model1 = identified(&initial, 100, h, &opts, "closed-loop", notes);
    phases.push(evaluate("initial", initial, Some(&d0.controller), manual_v));
    let model1 = model1?;
    let d1 = checked_design(&model1, cfg.keep, notes, "tuned")?;
    let tuned = sim(3, Some(&d1.controller), cfg.duration, 0.0, &fixed);
    phases.push(evaluate("tuned", tuned, Some(&d1.controller), manual_v));
    let kc = conventional(&model1, &d1.f, &d1.l).ok();
    // Baselines from the related work, tuned on the same closed-loop model: the washout-filter
    // aided controller (9) and delayed feedback control K′(z⁻ᵈ − 1) (best of d = 2, 5, 10).
    let wf = washout::baselines::design_washout_filter(&model1)
        .ok()
        .filter(|b| b.stabilizing)
        .map(|b| b.controller);
    let dfc = [2usize, 5, 10]
        .iter()
        .filter_map(|&d| washout::baselines::design_delayed_feedback(&model1, d).ok())
        .filter(|b| b.stabilizing)
        .min_by(|a, b| a.objective.total_cmp(&b.objective))
        .map(|b| b.controller);
    let comparators = [
        ("conventional", &kc),
        ("washout_filter", &wf),
        ("delayed_feedback", &dfc),
    ];
    for (k, (name, ctrl)) in comparators.into_iter().enumerate() {
        match ctrl {
            Some(c) => {
                let r = sim(4 + k as u64, Some(c), cfg.duration, 0.0, &fixed);
                phases.push(evaluate(name, r, Some(c), manual_v));
            }
            None => notes.push(format!("{name}: no stabilizing design on the closed-loop model")),
        }
    }
    // The drifting incline: manual, tuned washout and conventional, with the same operator.
    let (amp, period) = cfg.drift;
    let drift = move |t: f64| alpha + amp * (2.0 * std::f64::consts::PI * t / period).sin();
    let manual_d = sim(10, None, cfg.duration, 0.0, &drift);
    let manual_dv = metrics(&manual_d, h, 10.0).mean_v;
    phases.push(evaluate("manual_drift", manual_d, None, manual_dv));
    let drifting = [
        ("tuned_drift", Some(&d1.controller)),
        ("conventional_drift", kc.as_ref()),
    ];
    for (k, (name, ctrl)) in drifting.into_iter().enumerate() {
        if let Some(c) = ctrl {
            let r = sim(11 + k as u64, Some(c), cfg.duration, 0.0, &drift);
            phases.push(evaluate(name, r, Some(c), manual_dv));
        }
    }
    let poles = |s: &StateSpace| s.poles().unwrap_or_default();
    Some(vec![
        ("initial model".to_string(), poles(&model0)),
        ("closed-loop model".to_string(), poles(&model1)),
        ("initial controller".to_string(), poles(&d0.controller)),
        ("tuned controller".to_string(), poles(&d1.controller)),
    ])
}
