//! The procedure of the paper's Section IV.B on the simulated experiment of Section V, one run.
//!
//! Identification runs and scored runs are kept apart: the white excitation that closed-loop
//! identification needs is on only in the identification runs, and every scored phase runs
//! without it, with the same operator and the same operator noise stream (common random
//! numbers, so that the paired ratios compare controllers, not noise draws):
//!
//! 1. scored: manual control only;
//! 2. identification: manual control with the excitation (`ident_duration` s), SSARX → the
//!    initial model;
//! 3. the initial washout design (modal LQG that leaves the modes with |1 − λ| < 0.03 alone,
//!    docs/experiment.md), checked by the acceptance policy; scored: the initial phase;
//! 4. identification: the initial controller with the excitation (`duration` s), SSARX → the
//!    closed-loop model with its innovation gain K and covariance Σ;
//! 5. every controller family tuned on the closed-loop model for the same objective
//!    J = tr E[y²] + ρ tr E[u²] (`washout_core::washout::h2`) and the same acceptance policy:
//!    the full-order washout controller (H2 from the modal and LQR starts, or the modal design
//!    when that is better on J), its double-blocking-zero variant, the conventional
//!    observer-based controller (no blocking zero), the washout-filter aided controller (9),
//!    delayed feedback (best delay); scored: each of them;
//! 6. scored: every controller and manual control again under a ramping incline and under a
//!    slowly oscillating one (the paper's stated future issue).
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
use washout_core::washout::h2::{self, Blocking, Cost, Disturbance};
use washout_core::washout::{
    self, acceptance, DesignSpec, ModalSpec, ModalTarget, ModeSelection, ObserverChoice, StateFeedbackChoice,
    WashoutDesign,
};
use washout_core::StateSpace;
use washout_ident::subspace::{identify, Identified, Options};
use washout_ident::IoData;

/// Settings of the procedure (defaults: docs/experiment.md).
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentConfig {
    pub seed: u64,
    /// Length of each scored phase and of the closed-loop identification run (s).
    pub duration: f64,
    /// Length of the initial identification record (s).
    pub ident_duration: f64,
    /// White excitation added to u in the identification runs only (N).
    pub excitation: f64,
    pub order: usize,
    pub past: usize,
    pub future: usize,
    /// Relative scatter of the operator's gains per run.
    pub scatter: f64,
    /// Modes this close to z = 1 are left alone by the modal design.
    pub keep: f64,
    /// Amplitude (rad) and period (s) of the oscillating incline α(t) = α₀ + A sin(2πt/T).
    pub drift: (f64, f64),
    /// Slope of the ramping incline α(t) = α₀ + c t (rad/s).
    pub ramp: f64,
    /// ρ of the design objective J = tr E[y²] + ρ tr E[u²] (rad² per N²).
    pub effort_weight: f64,
    /// The operator (before the per-run scatter).
    pub operator: OperatorParams,
}

/// A setting of the procedure that cannot be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error(transparent)]
    Operator(#[from] crate::operator::OperatorError),
    #[error("{name} = {value:?}: {rule}")]
    Setting {
        name: &'static str,
        value: f64,
        rule: &'static str,
    },
}

/// The sample time of every run (s).
pub const SAMPLE_TIME: f64 = 0.02;

impl ExperimentConfig {
    /// Checks the settings before anything runs: positive finite durations, finite
    /// excitation ≥ 0, scatter in [0, 1), effort weight ≥ 0, and an operator that fits the
    /// shortest run ([`OperatorParams::validate`]).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let setting = |name, value: f64, ok: bool, rule| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(ConfigError::Setting { name, value, rule })
            }
        };
        setting("duration", self.duration, self.duration > 0.0, "must be > 0 s")?;
        setting(
            "ident_duration",
            self.ident_duration,
            self.ident_duration > 0.0,
            "must be > 0 s",
        )?;
        setting("excitation", self.excitation, self.excitation >= 0.0, "must be >= 0 N")?;
        setting(
            "scatter",
            self.scatter,
            (0.0..1.0).contains(&self.scatter),
            "must be in [0, 1)",
        )?;
        setting(
            "effort_weight",
            self.effort_weight,
            self.effort_weight >= 0.0,
            "must be >= 0",
        )?;
        setting("keep", self.keep, self.keep >= 0.0, "must be >= 0")?;
        setting("ramp", self.ramp, true, "must be finite")?;
        setting("drift amplitude", self.drift.0, true, "must be finite")?;
        setting("drift period", self.drift.1, self.drift.1 > 0.0, "must be > 0 s")?;
        self.operator
            .validate(SAMPLE_TIME, self.duration.min(self.ident_duration))?;
        Ok(())
    }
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
            ramp: 0.001,
            effort_weight: EFFORT_WEIGHT,
            operator: OperatorParams::default(),
        }
    }
}

/// The effort weight ρ of the experiment's objective J = var y + ρ var u (the core's default).
pub use washout_core::washout::options::EFFORT_WEIGHT;

/// One scored phase of a run (no excitation).
#[derive(Debug, Clone)]
pub struct Phase {
    pub name: &'static str,
    pub metrics: Metrics,
    /// Mean operator force minus that of manual control under the same incline (N).
    pub mean_v_shift: f64,
    /// |K(1)| of the applied controller, and the distance of its slowest pole from z = 1.
    pub k1_residual: Option<f64>,
    pub slowest_pole_distance: Option<f64>,
    /// The excitation the phase ran with (N): [`SCORED_EXCITATION`] = 0 for every scored phase.
    pub excitation: f64,
    pub result: RunResult,
}

/// One identification run (with excitation; not scored).
#[derive(Debug, Clone)]
pub struct IdentificationRun {
    pub name: &'static str,
    pub duration: f64,
    pub excitation: f64,
    /// Samples given to SSARX.
    pub samples: usize,
    pub metrics: Metrics,
}

/// A controller family's design on the closed-loop model: its J, and how it was obtained.
#[derive(Debug, Clone)]
pub struct DesignReport {
    /// The phase the controller is scored in.
    pub phase: &'static str,
    /// J on the closed-loop model, with its output and effort parts.
    pub cost: Option<Cost>,
    /// What was designed (method, start, delay, …) or why nothing was.
    pub detail: String,
    /// For the full-order washout controller: J of the modal design it was compared with.
    pub modal_cost: Option<Cost>,
}

/// A whole run of the procedure.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub index: usize,
    pub phases: Vec<Phase>,
    pub identification: Vec<IdentificationRun>,
    pub designs: Vec<DesignReport>,
    /// What happened that a reader should know (designs weakened, phases skipped).
    pub notes: Vec<String>,
    /// Poles of the identified models and of the applied controllers, labelled.
    pub models: Vec<(String, Vec<washout_core::C64>)>,
}

impl RunOutcome {
    /// Frees the time series of every phase (the metrics stay).
    pub fn drop_traces(&mut self) {
        for p in &mut self.phases {
            p.result.trace = Default::default();
        }
    }
}

fn record(r: &RunResult, from: usize, dt: f64) -> Option<IoData> {
    record_range(r, from, r.trace.t.len(), dt)
}

fn record_range(r: &RunResult, from: usize, to: usize, dt: f64) -> Option<IoData> {
    let n = to.min(r.trace.t.len()).checked_sub(from)?;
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
    let mut out = Vec::with_capacity(runs.min(1 << 12));
    monte_carlo_streamed(cfg, runs, &|_| true, progress, &mut |r| out.push(r));
    out
}

/// The runs [`monte_carlo_streamed`] computes at once: four per thread of rayon's pool.
pub fn batch_size() -> usize {
    4 * rayon::current_num_threads().max(1)
}

/// [`monte_carlo`] in batches of a few runs per thread, handing each outcome to `sink` in run
/// order as soon as its batch is done: memory does not grow with `runs`. Runs for which
/// `keep_traces(index)` is false lose their traces (1.5 MB per run) before they reach `sink`.
pub fn monte_carlo_streamed(
    cfg: &ExperimentConfig,
    runs: usize,
    keep_traces: &(dyn Fn(usize) -> bool + Sync),
    progress: &(dyn Fn() + Sync),
    sink: &mut dyn FnMut(RunOutcome),
) {
    use rayon::prelude::*;
    let batch = batch_size();
    let mut start = 0;
    while start < runs {
        let end = runs.min(start + batch);
        let done: Vec<RunOutcome> = (start..end)
            .into_par_iter()
            .map(|i| {
                let mut r = run_procedure(cfg, i);
                if !keep_traces(i) {
                    r.drop_traces();
                }
                progress();
                r
            })
            .collect();
        done.into_iter().for_each(&mut *sink);
        start = end;
    }
}

/// Runs the whole procedure for run `index`.
pub fn run_procedure(cfg: &ExperimentConfig, index: usize) -> RunOutcome {
    let mut out = RunOutcome {
        index,
        phases: Vec::new(),
        identification: Vec::new(),
        designs: Vec::new(),
        notes: Vec::new(),
        models: Vec::new(),
    };
    procedure(cfg, index, &mut out);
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
) -> Option<Identified> {
    match identify(&[record(r, from, h)?], opts) {
        Ok(id) => Some(id),
        Err(e) => {
            notes.push(format!("{what} identification failed: {e}"));
            None
        }
    }
}

/// The excitation of every scored phase (N): none, so that all phases are scored under the
/// same conditions (the excitation is for identification only).
pub const SCORED_EXCITATION: f64 = 0.0;

/// BFGS iterations per start of the H2 designs in the experiment.
pub const H2_ITERATIONS: usize = 25;

/// Delays tried for delayed feedback control (samples).
pub const DELAYS: [usize; 4] = [1, 2, 5, 10];

/// The inclines of the scored phases: constant, ramping, oscillating; the phase-name suffix
/// and the operator stream of each (the same for every controller under one incline).
const SCENARIOS: [(&str, u64); 3] = [("", 100), ("_ramp", 200), ("_drift", 300)];

/// The controller families scored after the closed-loop identification, in table order.
pub const FAMILIES: [&str; 5] = [
    "tuned",
    "double_zero",
    "conventional",
    "washout_filter",
    "delayed_feedback",
];

/// The controllers tuned on the closed-loop model `id` for J and the policy; each family's
/// design report. `modal` is the checked modal design (the start of the H2 designs).
fn tuned_family(
    cfg: &ExperimentConfig,
    id: &Identified,
    modal: Option<&WashoutDesign>,
    initial: Option<&StateSpace>,
    validation: &[(String, StateSpace)],
    notes: &mut Vec<String>,
) -> (Vec<(&'static str, StateSpace)>, Vec<DesignReport>) {
    let model = &id.model;
    let dist = Disturbance {
        k: id.k.clone(),
        noise_cov: id.noise_cov.clone(),
    };
    let rho = cfg.effort_weight;
    let pol = policy();
    let mut starts = Vec::new();
    if let Some(d) = modal {
        starts.push(h2::Start {
            name: "modal".into(),
            f: d.f.clone(),
            l: d.l.clone(),
        });
    }
    match h2::lqr_start(model, &dist, rho) {
        Ok(s) => starts.push(s),
        Err(e) => notes.push(format!("LQR start: {e}")),
    }
    let mut controllers = Vec::new();
    let mut reports = Vec::new();
    let mut report =
        |phase: &'static str, got: Result<(StateSpace, Option<Cost>, String), String>, ctrls: &mut Vec<_>| match got {
            Ok((k, cost, detail)) => {
                ctrls.push((phase, k));
                reports.push(DesignReport {
                    phase,
                    cost,
                    detail,
                    modal_cost: None,
                });
            }
            Err(why) => {
                notes.push(format!("{phase}: no design passed the checks: {why}"));
                reports.push(DesignReport {
                    phase,
                    cost: None,
                    detail: why,
                    modal_cost: None,
                });
            }
        };
    let spec = |b: Blocking| {
        h2::Spec::new(rho, b)
            .with_policy(pol.clone())
            .with_validation(validation.to_vec())
            .with_iterations(H2_ITERATIONS)
    };
    let rules = washout::baselines::Rules {
        policy: pol.clone(),
        validation: validation.to_vec(),
    };
    // The full-order washout controller: H2, or the modal design if that is better on J.
    let modal_cost = modal.and_then(|d| h2::loop_cost(model, &dist, rho, &d.controller).ok());
    let modal_pair = modal.zip(modal_cost);
    let from_h2 = |d: h2::H2Design| {
        let modal_j = modal_cost.map_or("-".into(), |m| format!("{:.4e}", m.total));
        let detail = format!(
            "H2 from the {} start (J {:.4e}; modal design J {modal_j})",
            d.start, d.cost.total
        );
        (d.controller, d.cost, detail)
    };
    let tuned = match (h2::design(model, &dist, &spec(Blocking::Single), &starts), modal_pair) {
        (Ok(d), None) => Ok(from_h2(d)),
        (Ok(d), Some((_, c))) if d.cost.total < c.total => Ok(from_h2(d)),
        (_, Some((m, c))) => Ok((
            m.controller.clone(),
            c,
            format!("modal design (J {:.4e}), not improved by H2", c.total),
        )),
        (Err(e), None) => Err(e.to_string()),
    };
    // No redesign passed: the procedure keeps the controller it has (Section IV.B: the loop
    // of steps 2-4 goes on only "if necessary"), and says why.
    let tuned = match (tuned, initial) {
        (Err(why), Some(k)) => Ok((
            k.clone(),
            h2::loop_cost(model, &dist, rho, k).ok(),
            format!("the initial controller, kept: no redesign passed the checks ({why})"),
        )),
        (t, _) => t.map(|(k, c, d)| (k, Some(c), d)),
    };
    report("tuned", tuned, &mut controllers);
    // The double zero amplifies high frequencies more for the same (F, L) (Q₁ ~ (I − A)⁻²):
    // its starts are the modal designs with the state weight cut until one passes the rules.
    let mut double_starts = starts.clone();
    let cut_modal = (0..9).filter_map(|k| {
        let q = 3f64.powi(-k);
        modal_design(model, q, cfg.keep, OBSERVER_R).ok().map(|d| h2::Start {
            name: format!("modal, state weight {q:.3}"),
            f: d.f,
            l: d.l,
        })
    });
    double_starts.extend(h2::first_admissible(model, &dist, &spec(Blocking::Double), cut_modal));
    for (phase, blocking) in [("double_zero", Blocking::Double), ("conventional", Blocking::None)] {
        let st = if blocking == Blocking::Double {
            &double_starts
        } else {
            &starts
        };
        let got = h2::design(model, &dist, &spec(blocking), st)
            .map(|d| {
                let detail = format!("H2 {} from the {} start", blocking.name(), d.start);
                (d.controller, d.cost, detail)
            })
            .map_err(|e| e.to_string());
        report(phase, got.map(|(k, c, d)| (k, Some(c), d)), &mut controllers);
    }
    let wf = washout::baselines::design_washout_filter_h2(model, &dist, rho, &rules)
        .map(|b| {
            (
                b.controller,
                b.cost,
                "washout-filter aided controller (9), J by Nelder-Mead".to_string(),
            )
        })
        .map_err(|e| e.to_string());
    report("washout_filter", wf.map(|(k, c, d)| (k, Some(c), d)), &mut controllers);
    let mut dfc: Option<(StateSpace, Cost, String)> = None;
    let mut dfc_err = String::new();
    for d in DELAYS {
        match washout::baselines::design_delayed_feedback_h2(model, &dist, rho, &rules, d) {
            Ok(b) if dfc.as_ref().is_none_or(|x| b.cost.total < x.1.total) => {
                dfc = Some((
                    b.controller,
                    b.cost,
                    format!("delayed feedback K'(z^-{d} - 1), best of delays {DELAYS:?}"),
                ))
            }
            Ok(_) => {}
            Err(e) => dfc_err = format!("delay {d}: {e}"),
        }
    }
    report(
        "delayed_feedback",
        dfc.map(|(k, c, d)| (k, Some(c), d)).ok_or(dfc_err),
        &mut controllers,
    );
    if let Some(r) = reports.iter_mut().find(|r| r.phase == "tuned") {
        r.modal_cost = modal_cost;
    }
    (controllers, reports)
}

/// The procedure; stops early when an identification or a design fails, with the phases run
/// so far and a note saying why.
fn procedure(cfg: &ExperimentConfig, index: usize, out: &mut RunOutcome) -> Option<()> {
    let plant = InclinedPendulum::default();
    let h = SAMPLE_TIME;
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
        let mut rt = ctrl.and_then(|c| ControllerRuntime::new(c, 1.0).ok());
        let rc = RunConfig {
            duration: dur,
            excitation_std: exc,
            seed: base + 11 + k,
            ..Default::default()
        };
        run(&plant, &mut op, rt.as_mut(), &rc, 0.01, incline)
    };
    let (amp, period) = cfg.drift;
    let slope = cfg.ramp;
    let incline = move |which: &str, t: f64| match which {
        "_ramp" => alpha + slope * t,
        "_drift" => alpha + amp * (2.0 * std::f64::consts::PI * t / period).sin(),
        _ => alpha,
    };
    let fixed = |_: f64| alpha;
    let evaluate = |name: &'static str, r: RunResult, design: Option<&StateSpace>, manual_v: f64, exc: f64| {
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
            excitation: exc,
            result: r,
        }
    };
    let opts = Options {
        order: Some(cfg.order),
        past: Some(cfg.past),
        future: Some(cfg.future),
        ..Default::default()
    };
    // Manual control under each incline (the reference of the mean-v shifts).
    let mut manual_v = Vec::new();
    for (suffix, k) in SCENARIOS {
        let r = sim(k, None, cfg.duration, SCORED_EXCITATION, &|t| incline(suffix, t));
        let v = metrics(&r, h, 10.0).mean_v;
        manual_v.push(v);
        out.phases
            .push(evaluate(phase_name("manual", suffix), r, None, v, SCORED_EXCITATION));
    }
    let ident_run = sim(1, None, cfg.ident_duration, cfg.excitation, &fixed);
    out.identification.push(IdentificationRun {
        name: "initial",
        duration: cfg.ident_duration,
        excitation: cfg.excitation,
        samples: ident_run.trace.t.len(),
        metrics: metrics(&ident_run, h, 0.0),
    });
    let model0 = identified(&ident_run, 0, h, &opts, "initial", &mut out.notes)?;
    let d0 = checked_design(&model0.model, cfg.keep, &mut out.notes, "initial")?;
    let closed = sim(2, Some(&d0.controller), cfg.duration, cfg.excitation, &fixed);
    out.identification.push(IdentificationRun {
        name: "closed_loop",
        duration: cfg.duration,
        excitation: cfg.excitation,
        samples: closed.trace.t.len().saturating_sub(100),
        metrics: metrics(&closed, h, 10.0),
    });
    let model1 = identified(&closed, 100, h, &opts, "closed-loop", &mut out.notes);
    // Validation models: SSARX on each half of the closed-loop record. Every controller family
    // must also be stable with both (a design that only the full model supports is fragile).
    let mid = (100 + closed.trace.t.len()) / 2;
    let validation: Vec<(String, StateSpace)> = [("first", 100, mid), ("second", mid, closed.trace.t.len())]
        .into_iter()
        .filter_map(|(name, a, b)| {
            let rec = record_range(&closed, a, b, h)?;
            identify(&[rec], &opts)
                .ok()
                .map(|id| (format!("{name} half of the closed-loop record"), id.model))
        })
        .collect();
    let mut controllers: Vec<(&'static str, StateSpace)> = vec![("initial", d0.controller.clone())];
    let mut tuned_ctrl = None;
    if let Some(model1) = &model1 {
        let tried = checked_design_by(&model1.model, cfg.keep, OBSERVER_R, &|_| None);
        for n in attempt_notes(&tried, "tuned (modal start)") {
            out.notes
                .push(n.replace("; phase skipped", "; the H2 designs start from LQR only"));
        }
        let modal = tried.design;
        let (family, reports) = tuned_family(
            cfg,
            model1,
            modal.as_ref(),
            Some(&d0.controller),
            &validation,
            &mut out.notes,
        );
        tuned_ctrl = family.iter().find(|(n, _)| *n == "tuned").map(|(_, k)| k.clone());
        controllers.extend(family);
        out.designs = reports;
    }
    for ((suffix, k), v) in SCENARIOS.into_iter().zip(&manual_v) {
        for (name, ctrl) in &controllers {
            let r = sim(k, Some(ctrl), cfg.duration, SCORED_EXCITATION, &|t| incline(suffix, t));
            out.phases
                .push(evaluate(phase_name(name, suffix), r, Some(ctrl), *v, SCORED_EXCITATION));
        }
    }
    let poles = |s: &StateSpace| s.poles().unwrap_or_default();
    out.models.push(("initial model".to_string(), poles(&model0.model)));
    if let Some(m) = &model1 {
        out.models.push(("closed-loop model".to_string(), poles(&m.model)));
    }
    out.models
        .push(("initial controller".to_string(), poles(&d0.controller)));
    if let Some(k) = &tuned_ctrl {
        out.models.push(("tuned controller".to_string(), poles(k)));
    }
    Some(())
}

/// `base` + `suffix` as a phase name of static lifetime (the names of [`phase_names`]).
fn phase_name(base: &str, suffix: &str) -> &'static str {
    phase_names()
        .into_iter()
        .find(|n| n.strip_prefix(base) == Some(suffix))
        .unwrap_or("unknown")
}

/// Every scored phase name, in table order: per incline (constant, ramp, oscillating) manual
/// control, the initial controller and the families of [`FAMILIES`].
pub fn phase_names() -> Vec<&'static str> {
    const NAMES: [&str; 21] = [
        "manual",
        "initial",
        "tuned",
        "double_zero",
        "conventional",
        "washout_filter",
        "delayed_feedback",
        "manual_ramp",
        "initial_ramp",
        "tuned_ramp",
        "double_zero_ramp",
        "conventional_ramp",
        "washout_filter_ramp",
        "delayed_feedback_ramp",
        "manual_drift",
        "initial_drift",
        "tuned_drift",
        "double_zero_drift",
        "conventional_drift",
        "washout_filter_drift",
        "delayed_feedback_drift",
    ];
    NAMES.to_vec()
}
