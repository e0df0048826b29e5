//! "Identify and redesign" (Section IV.B with the user as the operator): SSARX on the recorded
//! closed-loop data (input u with its excitation, output θ), the modal LQG washout design of the
//! experiment (on closed-loop data improved by its H2 design, `washout_core::washout::h2`, when
//! that has the lower J on the model; the notes give both), and the checks of [`washout_sim::experiment::checked_design`] before anything is
//! applied, plus a cross-check: the closed loop must also be stable on the models identified
//! from each half of the recording (docs/experiment.md: checks on the identified model alone are not
//! enough; a synthetic person for whom a design passed them and still doubled the vibration is
//! in `tests/console/servo_operator.rs`). Runs off the real-time thread; a refusal says why.

use crate::session::{actuator_name, ActuatorKind};
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use washout_core::washout::acceptance::{unstable_on, Outcome, Rejection};
use washout_core::washout::h2::{self, Disturbance};
use washout_core::washout::{self, WashoutDesign};
use washout_core::{StateSpace, C64};
use washout_ident::subspace::{identify, Options};
use washout_ident::IoData;
use washout_sim::experiment::{attempt_notes, checked_design_by, EFFORT_WEIGHT, OBSERVER_R};
use washout_sim::operator::{Operator, OperatorParams};
use washout_sim::plant::InclinedPendulum;
use washout_sim::sampled::{run, RunConfig};

/// Standard deviation of θ in the reference operator's identification record (manual control
/// with the 0.05 N excitation; 0.028–0.035 rad over 8 seeds): the amplitude at which the
/// experiment's observer weight [`OBSERVER_R`] was chosen.
pub const THETA_REF: f64 = 0.03;

/// Settings of identification and redesign (defaults: those of `washout experiment`).
#[derive(Debug, Clone, PartialEq)]
pub struct RedesignConfig {
    /// Least recorded time accepted (s).
    pub min_record_s: f64,
    pub order: usize,
    pub past: usize,
    pub future: usize,
    /// Modes with |1 − λ| below this are left alone by the design (docs/experiment.md).
    pub keep: f64,
    /// Samples dropped at the start of every recorded segment (s): the transient of a reset.
    pub skip_s: f64,
    /// Also require a stable closed loop on the models identified from each half of the
    /// recording (a design that leans on a detail one half of the data does not confirm is
    /// rejected).
    pub cross_check: bool,
}

impl Default for RedesignConfig {
    fn default() -> Self {
        RedesignConfig {
            min_record_s: 20.0,
            order: 4,
            past: 40,
            future: 20,
            keep: 0.03,
            skip_s: 1.0,
            cross_check: true,
        }
    }
}

/// A controller the session can apply, with what the page shows of it.
#[derive(Debug, Clone)]
pub struct ControllerInfo {
    /// Session-wide number, 1, 2, … (0 before it is applied).
    pub id: u32,
    /// Where it came from, one line.
    pub label: String,
    pub actuator: ActuatorKind,
    /// The discrete controller, u = K(z) θ (positive feedback, docs/conventions.md).
    pub controller: StateSpace,
    /// Controller poles.
    pub poles: Vec<C64>,
    /// |K(1)|: the blocking-zero residual.
    pub k1_residual: f64,
    /// Distance of the slowest controller pole from z = 1.
    pub slowest_distance: f64,
    /// Checks on the identified model, when it was designed here.
    pub modulus_margin: Option<f64>,
    pub peak_gain: Option<f64>,
    /// Closed-loop poles on the identified model.
    pub closed_loop_poles: Vec<C64>,
    /// Poles of the identified manual control system.
    pub model_poles: Vec<C64>,
    /// Recorded time the model was identified from (s).
    pub data_s: Option<f64>,
    /// What the checks adjusted.
    pub notes: Vec<String>,
}

impl ControllerInfo {
    /// Wraps a given controller (from a file): it must be discrete at `h`, single input and
    /// output, and a washout controller (K(1) = 0).
    pub fn from_controller(
        controller: StateSpace,
        actuator: ActuatorKind,
        label: String,
        h: f64,
    ) -> Result<ControllerInfo, String> {
        match controller.dt() {
            Some(dt) if (dt - h).abs() <= 1e-9 * h => {}
            Some(dt) => return Err(format!("the controller is sampled at {dt} s, the console at {h} s")),
            None => return Err("the controller is continuous-time; the console needs a discrete one".into()),
        }
        if controller.ninputs() != 1 || controller.noutputs() != 1 {
            return Err(format!(
                "the controller has {} inputs and {} outputs; the console needs θ in, u out",
                controller.ninputs(),
                controller.noutputs()
            ));
        }
        let check = washout::check(&controller).map_err(|e| format!("not a washout controller: {e}"))?;
        if !check.is_washout {
            return Err(format!(
                "not a washout controller: |K(1)| = {:.3e} (relative {:.3e})",
                check.residual, check.relative_residual
            ));
        }
        let poles = controller.poles().map_err(|e| e.to_string())?;
        let slowest = poles
            .iter()
            .map(|p| (p - C64::new(1.0, 0.0)).norm())
            .fold(f64::INFINITY, f64::min);
        Ok(ControllerInfo {
            id: 0,
            label,
            actuator,
            poles,
            k1_residual: check.residual,
            slowest_distance: slowest,
            modulus_margin: None,
            peak_gain: None,
            closed_loop_poles: Vec::new(),
            model_poles: Vec::new(),
            data_s: None,
            notes: Vec::new(),
            controller,
        })
    }

    fn from_design(d: WashoutDesign, model: &StateSpace, actuator: ActuatorKind, label: String) -> ControllerInfo {
        let g = &d.diagnostics;
        ControllerInfo {
            id: 0,
            label,
            actuator,
            poles: g.controller_poles.clone(),
            k1_residual: g.blocking_residual,
            slowest_distance: g.slowest_distance,
            modulus_margin: Some(g.margins.modulus_margin),
            peak_gain: Some(g.peak_gain),
            closed_loop_poles: g.closed_loop_poles.clone(),
            model_poles: model.poles().unwrap_or_default(),
            data_s: None,
            notes: Vec::new(),
            controller: d.controller,
        }
    }
}

/// The data and settings of one identification, detached from the session.
#[derive(Debug, Clone)]
pub struct RedesignJob {
    data: Vec<IoData>,
    seconds: f64,
    actuator: ActuatorKind,
    based_on: Option<u32>,
    cfg: RedesignConfig,
}

/// The result of a [`RedesignJob`].
#[derive(Debug, Clone)]
pub enum RedesignOutcome {
    Applied(Box<ControllerInfo>),
    Refused(String),
}

impl RedesignJob {
    /// Builds the job from recorded segments of (u, θ) (one per trial); each segment loses its
    /// first `skip_s` and must keep more than the horizons need.
    pub fn new(
        record: &[(u32, Vec<(f64, f64)>)],
        h: f64,
        actuator: ActuatorKind,
        based_on: Option<u32>,
        cfg: RedesignConfig,
    ) -> Result<RedesignJob, String> {
        let skip = (cfg.skip_s / h).round() as usize;
        let least = 2 * (cfg.past + cfg.future);
        let mut data = Vec::new();
        let mut n = 0usize;
        for (_, seg) in record {
            if seg.len() < skip + least {
                continue;
            }
            let s = &seg[skip..];
            let d = IoData::new(
                DMatrix::from_fn(s.len(), 1, |k, _| s[k].0),
                DMatrix::from_fn(s.len(), 1, |k, _| s[k].1),
                h,
            )
            .map_err(|e| e.to_string())?;
            n += s.len();
            data.push(d);
        }
        let seconds = n as f64 * h;
        if seconds < cfg.min_record_s {
            let total: usize = record.iter().map(|(_, s)| s.len()).sum();
            return Err(format!(
                "{:.1} s of usable recording (of {:.1} s recorded; falls and resets split it, and each \
                 piece loses its first {:.0} s): at least {:.0} s are needed",
                seconds,
                total as f64 * h,
                cfg.skip_s,
                cfg.min_record_s
            ));
        }
        Ok(RedesignJob {
            data,
            seconds,
            actuator,
            based_on,
            cfg,
        })
    }

    /// Recorded time used (s).
    pub fn seconds(&self) -> f64 {
        self.seconds
    }

    /// Models identified from the first and from the second half of every segment.
    fn half_models(&self, opts: &Options) -> Result<Vec<(&'static str, StateSpace)>, String> {
        let mut out = Vec::new();
        for (k, name) in ["first", "second"].into_iter().enumerate() {
            let parts: Vec<IoData> = self
                .data
                .iter()
                .filter_map(|d| {
                    let n = d.len();
                    let (a, b) = if k == 0 { (0, n / 2) } else { (n / 2, n) };
                    d.slice(a, b).ok()
                })
                .collect();
            let m = identify(&parts, opts).map_err(|e| {
                format!("the {name} half of the recording identifies nothing for the cross-check ({e})")
            })?;
            out.push((name, m.model));
        }
        Ok(out)
    }

    /// Variance of θ about each segment's mean, pooled over the segments.
    pub fn theta_var(&self) -> f64 {
        let (mut ss, mut n) = (0.0, 0usize);
        for d in &self.data {
            let y = d.y.column(0);
            let m = y.mean();
            ss += y.iter().map(|v| (v - m) * (v - m)).sum::<f64>();
            n += y.len();
        }
        ss / n.max(1) as f64
    }

    /// Identifies the manual control system (SSARX) and designs a checked washout controller.
    pub fn run(self) -> RedesignOutcome {
        let opts = Options {
            order: Some(self.cfg.order),
            past: Some(self.cfg.past),
            future: Some(self.cfg.future),
            ..Default::default()
        };
        let id = match identify(&self.data, &opts) {
            Ok(id) => id,
            Err(e) => return RedesignOutcome::Refused(format!("identification failed: {e}")),
        };
        let model = id.model.clone();
        let mut notes = Vec::new();
        // The observer's measurement weight is a variance (rad²): scaled with the recorded
        // variance of θ, the design does not depend on how large the person's motion is (a
        // calm person on the servo moves θ ten times less than the reference operator).
        let r_obs = OBSERVER_R * (self.theta_var() / (THETA_REF * THETA_REF));
        if !(r_obs.is_finite() && r_obs > 0.0) {
            return RedesignOutcome::Refused("the recorded θ does not vary: nothing to identify".into());
        }
        let halves = if self.cfg.cross_check {
            match self.half_models(&opts) {
                Ok(h) => h,
                Err(why) => {
                    return RedesignOutcome::Refused(format!("not applied: {why}; the current controller stays"))
                }
            }
        } else {
            Vec::new()
        };
        // The same validation models for the modal design's cross-check and the H2 descent.
        let validation: Vec<(String, StateSpace)> = halves
            .iter()
            .map(|(name, m)| (format!("{name} half of the recording"), m.clone()))
            .collect();
        let cross = |d: &WashoutDesign| unstable_on(&validation, &d.controller);
        let tried = checked_design_by(&model, self.cfg.keep, r_obs, &cross);
        notes.extend(attempt_notes(&tried, "redesign"));
        let Some(d) = tried.design else {
            let why = match tried.last_rejection() {
                Some(Rejection::UnstableOnValidation { model, .. }) => format!(
                    "every design that passed the checks on the model (state weight 1 down to 1.5e-4) makes \
                     the closed loop unstable on the model identified from the {model}: the data do not \
                     determine the loop well enough to trust a design"
                ),
                Some(r) => format!("no design passed the checks; the last one was refused because {r}"),
                None => match tried.attempts.iter().rev().find_map(|a| match &a.outcome {
                    Outcome::Failed(e) => Some(e),
                    _ => None,
                }) {
                    Some(e) => format!("the design failed: {e}"),
                    None => "no design was tried".to_string(),
                },
            };
            return RedesignOutcome::Refused(format!("not applied: {why}; the current controller stays"));
        };
        // On closed-loop data (the tuned controller of Section IV.B), the H2 design of the
        // experiment from the modal design and LQR, within the same checks and the same
        // cross-check; applied when its J = var θ + ρ var u on the model beats the modal one's.
        let mut d = d;
        if self.based_on.is_some() {
            let dist = Disturbance {
                k: id.k.clone(),
                noise_cov: id.noise_cov.clone(),
            };
            let rho = EFFORT_WEIGHT;
            let mut starts = vec![h2::Start {
                name: "modal".into(),
                f: d.f.clone(),
                l: d.l.clone(),
            }];
            if let Ok(s) = h2::lqr_start(&model, &dist, rho) {
                starts.push(s);
            }
            let spec = h2::Spec::new(rho, h2::Blocking::Single)
                .with_policy(washout_sim::experiment::policy())
                .with_validation(validation.clone())
                .with_iterations(washout_sim::experiment::H2_ITERATIONS);
            let modal_cost = h2::loop_cost(&model, &dist, rho, &d.controller).ok();
            match h2::design(&model, &dist, &spec, &starts) {
                Ok(h) if modal_cost.is_none_or(|m| h.cost.total < m.total) => {
                    notes.push(format!(
                        "redesign: H2 design applied (J = var θ + {rho} var u on the model {:.3e}, from the {} start; the modal design's J {})",
                        h.cost.total,
                        h.start,
                        modal_cost.map_or("-".into(), |m| format!("{:.3e}", m.total))
                    ));
                    d = WashoutDesign {
                        controller: h.controller,
                        f: h.f,
                        l: h.l,
                        diagnostics: h.diagnostics,
                    };
                }
                Ok(h) => notes.push(format!(
                    "redesign: the modal design kept (J {:.3e}; H2 {:.3e})",
                    modal_cost.map_or(f64::NAN, |m| m.total),
                    h.cost.total
                )),
                Err(e) => notes.push(format!("redesign: the modal design kept; H2: {e}")),
            }
        }
        let source = match self.based_on {
            Some(k) => format!("closed loop with controller #{k}"),
            None => "manual control".to_string(),
        };
        let label = format!(
            "SSARX order {} from {:.1} s of {} ({} actuator)",
            model.nstates(),
            self.seconds,
            source,
            actuator_name(self.actuator)
        );
        let mut info = ControllerInfo::from_design(d, &model, self.actuator, label);
        info.data_s = Some(self.seconds);
        info.notes = notes;
        RedesignOutcome::Applied(Box::new(info))
    }
}

/// The initial controller for the simulated operator: 20 s of the reference operator of
/// docs/operator.md under manual control with the 0.05 N excitation, SSARX and the checked design,
/// exactly the first step of `washout experiment` (seeded, so every start gives the same one).
pub fn bootstrap_force_controller(seed: u64, cfg: &RedesignConfig) -> Result<ControllerInfo, String> {
    let plant = InclinedPendulum::default();
    let h = 0.02;
    let mut op = Operator::new(
        OperatorParams::default(),
        h,
        plant.holding_force(),
        ChaCha8Rng::seed_from_u64(seed.wrapping_add(1)),
    );
    let rc = RunConfig {
        duration: (cfg.min_record_s + cfg.skip_s).max(20.0) + 1.0,
        excitation_std: 0.05,
        seed: seed.wrapping_add(2),
        ..Default::default()
    };
    let alpha = plant.params.alpha;
    let r = run(&plant, &mut op, None, &rc, 0.01, &|_| alpha);
    if r.fell.is_some() {
        return Err("the simulated operator fell while recording the bootstrap data".into());
    }
    let seg: Vec<(f64, f64)> = r.trace.u.iter().zip(&r.trace.theta).map(|(&u, &y)| (u, y)).collect();
    let job = RedesignJob::new(&[(0, seg)], h, ActuatorKind::Force, None, cfg.clone())?;
    match job.run() {
        RedesignOutcome::Applied(info) => {
            let mut info = *info;
            info.label = format!(
                "initial: {} of the simulated reference operator",
                info.label.replace("manual control (force actuator)", "manual control")
            );
            Ok(info)
        }
        RedesignOutcome::Refused(why) => Err(why),
    }
}
