//! The design methods by name, with the settings of the command line's `washout design` and of
//! the Python package's `washout.design` (the same names: `state_poles`, `input_weight`, …),
//! so that every shell designs the same controller from the same settings.
//!
//! * [`Method::Poles`] — F and L place eig(A + BF) and eig(A + LC) (Theorems 1/2, Remark 1).
//! * [`Method::Lqr`] — F from LQR weights Q = q I + w CᵀC, R = r I; L from Kalman covariances.
//! * [`Method::Modal`] — only the selected (lightly damped or unstable) modes move
//!   ([`gains::ModalSpec`]), the slow modes near the blocking zero stay.
//! * [`Method::H2`] — F and L minimizing var y + ρ var u on an identified innovation model
//!   (docs/optimal-design.md, [`h2`]) from the modal and LQR starts.
//!
//! The pole, LQR and modal designs pass [`acceptance::Policy::numerical`] (refused when
//! numerically wrong, warnings when fragile); the H2 descent stays inside
//! [`acceptance::Policy::apply`], the policy of the experiment.

use super::{acceptance, gains, h2, WashoutDesign};
use super::{DesignSpec, ModalSpec, ModalTarget, ModeSelection, ObserverChoice, StateFeedbackChoice};
use crate::error::Error;
use crate::linalg::C64;
use crate::lti::StateSpace;
use nalgebra::DMatrix;

/// The weight ρ of var u against var y in J = var y + ρ var u when none is given (the
/// experiment's objective).
pub const EFFORT_WEIGHT: f64 = 0.1;

/// The most plant states a design takes: its margin and frequency sweeps grow as n³ per
/// frequency (about 10 s at this size on one core, minutes at twice it).
pub const MAX_DESIGN_STATES: usize = 200;

/// How F and L are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Method {
    /// From pole lists.
    Poles,
    /// LQR for F, Kalman for L.
    Lqr,
    /// Only the selected modes move.
    Modal,
    /// H2-optimal on an identified innovation model.
    H2,
}

impl Method {
    /// The name of the command line and of the Python package.
    pub fn name(self) -> &'static str {
        match self {
            Method::Poles => "poles",
            Method::Lqr => "lqr",
            Method::Modal => "modal",
            Method::H2 => "h2",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "poles" => Ok(Method::Poles),
            "lqr" => Ok(Method::Lqr),
            "modal" => Ok(Method::Modal),
            "h2" => Ok(Method::H2),
            _ => Err(Error::Invalid(format!(
                "method `{s}`: expected poles, lqr, modal or h2"
            ))),
        }
    }
}

/// The settings of a design, named as the command line's flags (without `--`, `_` for `-`).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct DesignOptions {
    /// None: poles when a pole list is given, else LQR.
    pub method: Option<Method>,
    /// Poles of A + BF (closed under conjugation).
    pub state_poles: Option<Vec<C64>>,
    /// Poles of A + LC.
    pub observer_poles: Option<Vec<C64>>,
    /// LQR: Q = q I (+ the output weight).
    pub state_weight: f64,
    /// LQR: adds w CᵀC to Q.
    pub output_weight: f64,
    /// LQR: R = r I.
    pub input_weight: f64,
    /// Kalman: process noise covariance qn I.
    pub process_noise: f64,
    /// Kalman: measurement noise covariance rn I.
    pub measurement_noise: f64,
    /// Modal: raise the damping of the selected modes to this ratio (else modal LQR/Kalman).
    pub zeta: Option<f64>,
    /// Modal: move only modes with damping below this ratio (unstable ones always move).
    pub max_damping: Option<f64>,
    /// Modal: never move modes closer than this to z = 1 (s = 0); also the distance of the
    /// acceptance policy's warning.
    pub keep: f64,
    /// H2: ρ of J = var y + ρ var u.
    pub effort_weight: f64,
    /// H2: a single or a double steady-state blocking zero.
    pub blocking: h2::Blocking,
}

impl Default for DesignOptions {
    fn default() -> Self {
        DesignOptions {
            method: None,
            state_poles: None,
            observer_poles: None,
            state_weight: 1.0,
            output_weight: 0.0,
            input_weight: 1.0,
            process_noise: 1.0,
            measurement_noise: 1.0,
            zeta: None,
            max_damping: None,
            keep: 0.03,
            effort_weight: EFFORT_WEIGHT,
            blocking: h2::Blocking::Single,
        }
    }
}

/// A design error with the part of the design it comes from: "settings", "plant", "state
/// feedback F", "observer L", "controller", "acceptance" or "H2 design".
#[derive(Debug, Clone, thiserror::Error)]
#[error("{part}: {error}")]
pub struct DesignError {
    pub part: &'static str,
    pub error: Error,
}

fn at(part: &'static str) -> impl Fn(Error) -> DesignError {
    move |error| DesignError { part, error }
}

fn settings(message: String) -> DesignError {
    DesignError {
        part: "settings",
        error: Error::Invalid(message),
    }
}

/// What an H2 design reports beyond the controller.
#[derive(Debug, Clone)]
pub struct H2Outcome {
    pub design: h2::H2Design,
    /// J of the modal washout design from the same settings, or why there is none.
    pub modal: Result<h2::Cost, String>,
}

/// A designed controller: the design, the acceptance policy's warnings, and for
/// [`Method::H2`] the optimization's report.
#[derive(Debug, Clone)]
pub struct Designed {
    pub method: Method,
    pub design: WashoutDesign,
    pub warnings: Vec<String>,
    pub h2: Option<H2Outcome>,
}

impl DesignOptions {
    /// The method that runs: as given, else poles when a pole list is given, else LQR.
    pub fn resolved_method(&self) -> Method {
        self.method
            .unwrap_or(if self.state_poles.is_some() || self.observer_poles.is_some() {
                Method::Poles
            } else {
                Method::Lqr
            })
    }

    /// Checks the numbers: weights finite and ≥ 0, ζ in (0, 1].
    pub fn check(&self) -> Result<(), DesignError> {
        let weights = [
            ("state_weight", Some(self.state_weight)),
            ("output_weight", Some(self.output_weight)),
            ("input_weight", Some(self.input_weight)),
            ("process_noise", Some(self.process_noise)),
            ("measurement_noise", Some(self.measurement_noise)),
            ("keep", Some(self.keep)),
            ("effort_weight", Some(self.effort_weight)),
            ("max_damping", self.max_damping),
        ];
        for (name, w) in weights {
            if let Some(w) = w.filter(|w| !(w.is_finite() && *w >= 0.0)) {
                return Err(settings(format!("{name} must be finite and >= 0, got {w}")));
            }
        }
        if let Some(z) = self.zeta {
            if !(z > 0.0 && z <= 1.0) {
                return Err(settings(format!("zeta must be in (0, 1], got {z}")));
            }
        }
        Ok(())
    }

    /// The [`DesignSpec`] of the pole, LQR and modal methods (for [`Method::H2`], the modal
    /// start's).
    pub fn spec(&self, plant: &StateSpace) -> Result<DesignSpec, DesignError> {
        self.check()?;
        let (n, r, m) = (plant.nstates(), plant.ninputs(), plant.noutputs());
        let (q, qy, rw, qn, rn) = (
            self.state_weight,
            self.output_weight,
            self.input_weight,
            self.process_noise,
            self.measurement_noise,
        );
        Ok(match self.resolved_method() {
            Method::Poles => {
                let list = |p: &Option<Vec<C64>>, name: &str| {
                    p.clone().ok_or_else(|| settings(format!("method poles needs {name}")))
                };
                DesignSpec {
                    state_feedback: StateFeedbackChoice::Poles(list(&self.state_poles, "state_poles")?),
                    observer: ObserverChoice::Poles(list(&self.observer_poles, "observer_poles")?),
                }
            }
            Method::Lqr => {
                if rw <= 0.0 || rn <= 0.0 {
                    return Err(settings("input_weight and measurement_noise must be > 0".into()));
                }
                DesignSpec {
                    state_feedback: StateFeedbackChoice::Lqr {
                        q: DMatrix::identity(n, n) * q + plant.c().transpose() * plant.c() * qy,
                        r: DMatrix::identity(r, r) * rw,
                    },
                    observer: ObserverChoice::Kalman {
                        qn: DMatrix::identity(n, n) * qn,
                        rn: DMatrix::identity(m, m) * rn,
                    },
                }
            }
            Method::Modal | Method::H2 => {
                let select = ModeSelection {
                    keep_near_steady_state: self.keep,
                    max_damping: self.max_damping,
                };
                let (tf, to) = match self.zeta {
                    Some(z) => (ModalTarget::Damping(z), ModalTarget::Damping(z)),
                    None => {
                        if q <= 0.0 || rw <= 0.0 || qn <= 0.0 || rn <= 0.0 {
                            return Err(settings(
                                "modal LQR needs positive state_weight, input_weight, process_noise and measurement_noise"
                                    .into(),
                            ));
                        }
                        (ModalTarget::Lqr { q, r: rw }, ModalTarget::Lqr { q: qn, r: rn })
                    }
                };
                DesignSpec {
                    state_feedback: StateFeedbackChoice::Modal(ModalSpec {
                        select: select.clone(),
                        target: tf,
                    }),
                    observer: ObserverChoice::Modal(ModalSpec { select, target: to }),
                }
            }
        })
    }
}

/// [`super::design`] step by step, so that an error names the part it comes from.
pub fn design_named(plant: &StateSpace, spec: &DesignSpec) -> Result<WashoutDesign, DesignError> {
    super::existence(plant).map_err(at("plant"))?;
    super::stabilizable_and_detectable(plant).map_err(at("plant"))?;
    let f = gains::state_feedback(plant, &spec.state_feedback).map_err(at("state feedback F"))?;
    let l = gains::observer(plant, &spec.observer).map_err(at("observer L"))?;
    super::design_from_gains(plant, f, l).map_err(at("controller"))
}

/// Designs the washout controller of `opts` for `plant`; [`Method::H2`] needs the innovation
/// model's disturbance (`k`, `noise_cov` of an identified model) in `disturbance`.
pub fn design(
    plant: &StateSpace,
    disturbance: Option<&h2::Disturbance>,
    opts: &DesignOptions,
) -> Result<Designed, DesignError> {
    let n = plant.nstates();
    if n > MAX_DESIGN_STATES {
        return Err(DesignError {
            part: "plant",
            error: Error::Invalid(format!(
                "the plant has {n} states; a design takes at most {MAX_DESIGN_STATES} (reduce the model first)"
            )),
        });
    }
    let method = opts.resolved_method();
    if method == Method::H2 {
        return design_h2(plant, disturbance, opts);
    }
    let spec = opts.spec(plant)?;
    let d = design_named(plant, &spec)?;
    let policy = acceptance::Policy::numerical().with_keep(opts.keep);
    let mut verdict = acceptance::assess(plant, &d.diagnostics, Some((&d.f, &d.l)), &policy);
    verdict
        .rejections
        .extend(acceptance::requested_mismatch(plant, &d, &spec, &policy));
    if let Some(r) = verdict.rejections.into_iter().next() {
        return Err(DesignError {
            part: "acceptance",
            error: Error::Rejected(r),
        });
    }
    Ok(Designed {
        method,
        design: d,
        warnings: verdict.warnings.iter().map(|w| w.to_string()).collect(),
        h2: None,
    })
}

/// [`Method::H2`]: the modal design of `opts` and LQR with the model's predictor gain as
/// starts, BFGS on J inside [`acceptance::Policy::apply`] ([`h2::design`]).
fn design_h2(
    plant: &StateSpace,
    disturbance: Option<&h2::Disturbance>,
    opts: &DesignOptions,
) -> Result<Designed, DesignError> {
    use h2::Blocking;
    let dist = disturbance.ok_or_else(|| {
        settings("method h2 needs an identified model with `k` and `noise_cov` (washout identify writes them)".into())
    })?;
    if !plant.is_discrete() {
        return Err(settings("method h2 designs for discrete-time models".into()));
    }
    let rho = opts.effort_weight;
    let base = opts.spec(plant)?;
    let modal = design_named(plant, &base);
    let mut starts = Vec::new();
    let modal_cost = match &modal {
        Ok(d) => {
            starts.push(h2::Start {
                name: "modal".into(),
                f: d.f.clone(),
                l: d.l.clone(),
            });
            h2::loop_cost(plant, dist, rho, &d.controller)
                .map_err(|_| "its closed loop is not stable, J is infinite".to_string())
        }
        Err(e) => Err(e.to_string()),
    };
    if let Ok(s) = h2::lqr_start(plant, dist, rho) {
        starts.push(s);
    }
    let spec = h2::Spec::new(rho, opts.blocking).with_policy(acceptance::Policy::apply());
    // The double zero amplifies high frequencies more for the same gains (Q₁ ~ (I − A)⁻²): as
    // in the experiment, its modal start has the state weight cut 3× until it passes.
    if opts.blocking == Blocking::Double {
        if let StateFeedbackChoice::Modal(ModalSpec {
            select,
            target: ModalTarget::Lqr { q, r },
        }) = &base.state_feedback
        {
            let cut_modal = (1..9).filter_map(|k| {
                let weight = q * 3f64.powi(-k);
                let cut = DesignSpec {
                    state_feedback: StateFeedbackChoice::Modal(ModalSpec {
                        select: select.clone(),
                        target: ModalTarget::Lqr { q: weight, r: *r },
                    }),
                    observer: base.observer.clone(),
                };
                design_named(plant, &cut).ok().map(|d| h2::Start {
                    name: format!("modal, state weight {weight:.3}"),
                    f: d.f,
                    l: d.l,
                })
            });
            starts.extend(h2::first_admissible(plant, dist, &spec, cut_modal));
        }
    }
    let d = h2::design(plant, dist, &spec, &starts).map_err(at("H2 design"))?;
    let design = WashoutDesign {
        controller: d.controller.clone(),
        f: d.f.clone(),
        l: d.l.clone(),
        diagnostics: d.diagnostics.clone(),
    };
    Ok(Designed {
        method: Method::H2,
        design,
        warnings: Vec::new(),
        h2: Some(H2Outcome {
            design: d,
            modal: modal_cost,
        }),
    })
}
