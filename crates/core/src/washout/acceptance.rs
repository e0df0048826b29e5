//! The acceptance policy: what a controller must show on the model before it is written out
//! or applied to the loop it is meant to support.
//!
//! Theorems 1/2 promise a stabilizing washout controller for every (F, L) in S′; rounding does
//! not. Near the boundary of S′ (I + Q′D nearly singular, a plant pole near z = 1) the closed
//! form of Remark 1 / (21) cancels large terms, and the controller that comes out can miss the
//! closed-loop poles eig(A + BF) ∪ eig(A + LC) it was built for, or miss its blocking zero.
//! And a design that is exact on the model can still be fragile: a small modulus margin
//! min_ω σ_min(I − P K) means a small model error destabilizes the loop, a controller pole
//! next to z = 1 makes u wash out only over a long time constant, a large peak gain amplifies
//! sensor noise into the support input.
//!
//! One [`Policy`] states the limits; [`assess`] checks any controller (washout or not — the
//! baselines of the experiment are held to the same rules) against them and returns typed
//! [`Rejection`]s and [`Warning`]s, never strings to match on. [`back_off`] is the weight
//! back-off of the experiment and the console: design with a weight, assess, cut the weight
//! until a design passes, and keep a typed log of every attempt.
//!
//! Two policies are predefined:
//! * [`Policy::numerical`] — what every design must pass (the `washout design` command refuses
//!   otherwise): closed loop stable, closed-loop poles within 1e-6 (relative) of the ones
//!   the gains place, |K(1)| within 1e-9 of zero relative to the terms that cancel; a modulus
//!   margin below 0.2, or a mode within `keep` of z = 1 that the gains move, is a warning.
//! * [`Policy::apply`] — what the experiment and the console require before a controller is
//!   applied to the loop: in addition a modulus margin ≥ 0.3, controller poles at least 0.005
//!   inside the stability boundary (|z| < 0.995), and a peak controller gain below 50.

use super::diagnostics::Diagnostics;
use super::{DesignSpec, ObserverChoice, StateFeedbackChoice, WashoutDesign};
use crate::error::{Error, Result};
use crate::linalg::{self, C64};
use crate::lti::{Domain, StateSpace};

/// Limits of the acceptance policy. Start from [`Policy::numerical`] or [`Policy::apply`] and
/// change fields as needed.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Policy {
    /// Largest relative difference between the closed loop of the interconnection (16) and the
    /// poles the gains place, eig(A + BF) ∪ eig(A + LC): by cluster means
    /// ([`Diagnostics::pole_cluster_mismatch`]) and by the backward error of the loop's block
    /// structure ([`Diagnostics::structure_residual`]); for pole lists also the placed poles
    /// against the requested ones ([`requested_mismatch`]).
    pub max_pole_mismatch: f64,
    /// Largest relative blocking-zero residual ‖K(1)‖ / (‖D̂‖ + ‖Ĉ(I − Â)⁻¹B̂‖) of a controller
    /// that claims to be a washout controller.
    pub max_blocking_residual: f64,
    /// Check the blocking zero (off for baselines that have none, e.g. the conventional
    /// observer-based controller).
    pub require_washout: bool,
    /// Smallest modulus margin min_ω σ_min(I − P K) that is accepted (0: no limit).
    pub min_modulus_margin: f64,
    /// A modulus margin below this is accepted with a [`Warning::LowModulusMargin`].
    pub warn_modulus_margin: f64,
    /// Smallest stability margin of the controller's own poles (1 − |z|, resp. −Re s), or
    /// `None` for no limit.
    pub min_controller_stability_margin: Option<f64>,
    /// Largest peak gain max_ω σ_max(K) (∞: no limit).
    pub max_peak_gain: f64,
    /// Warn when the gains move a plant mode that lies within this distance of z = 1 (s = 0):
    /// the controller then gets a pole beside its blocking zero ([`Warning::MovesSlowMode`]).
    pub keep: Option<f64>,
}

impl Policy {
    /// The numerical checks every design must pass (see the module docs).
    pub fn numerical() -> Self {
        Policy {
            max_pole_mismatch: 1e-6,
            max_blocking_residual: super::WASHOUT_TOL,
            require_washout: true,
            min_modulus_margin: 0.0,
            warn_modulus_margin: 0.2,
            min_controller_stability_margin: None,
            max_peak_gain: f64::INFINITY,
            keep: None,
        }
    }

    /// The checks before a controller is applied to the loop (experiment and console).
    pub fn apply() -> Self {
        Policy {
            min_modulus_margin: 0.3,
            min_controller_stability_margin: Some(0.005),
            max_peak_gain: 50.0,
            ..Policy::numerical()
        }
    }

    /// The same policy for a controller without a blocking zero (a baseline).
    pub fn without_blocking_zero(mut self) -> Self {
        self.require_washout = false;
        self
    }

    /// The same policy with the slow-mode warning for `keep`.
    pub fn with_keep(mut self, keep: f64) -> Self {
        self.keep = Some(keep);
        self
    }
}

impl Default for Policy {
    fn default() -> Self {
        Policy::numerical()
    }
}

/// Why a controller is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Rejection {
    /// The closed loop on the model is not asymptotically stable.
    #[error("the closed loop on the model is unstable: pole {} (|z| = {:.6})", pole_text(*pole), pole.norm())]
    ClosedLoopUnstable { pole: C64 },
    /// The closed-loop poles differ from the ones the gains place (or the ones requested).
    #[error("the closed-loop poles miss {against} by {mismatch:.3e} (relative; limit {limit:.0e})")]
    PoleMismatch {
        against: &'static str,
        mismatch: f64,
        limit: f64,
    },
    /// The closed-loop poles computed from the interconnection differ from the designed ones
    /// although the loop's block structure holds: the loop matrix is so non-normal (its norm
    /// far above the size of its poles) that its poles cannot be verified in floating point —
    /// and a controller implemented in floating point would not reliably have them either.
    #[error(
        "the closed-loop poles cannot be verified: the computed ones differ from eig(A + BF) ∪ eig(A + LC) by {mismatch:.3e} (relative; limit {limit:.0e}) although the loop's block structure holds to {structure:.1e}; the loop matrix has norm {loop_norm:.2e} against {size:.2e} for its poles, too non-normal for its poles to be trusted"
    )]
    UnverifiablePoles {
        mismatch: f64,
        structure: f64,
        loop_norm: f64,
        size: f64,
        limit: f64,
    },
    /// The blocking zero K(1) = 0 (K(0) = 0) does not hold to the tolerance.
    #[error("the blocking zero is not met: |K(1)| = {residual:.3e} (relative {relative:.3e}, limit {limit:.0e})")]
    BlockingResidual { residual: f64, relative: f64, limit: f64 },
    /// The second blocking zero K′(1) = 0 of a double-zero controller
    /// ([`super::double`]) does not hold to the tolerance.
    #[error("the double blocking zero is not met: |K'(1)| = {slope:.3e} (relative {relative:.3e}, limit {limit:.0e})")]
    BlockingSlope { slope: f64, relative: f64, limit: f64 },
    /// The modulus margin is below the limit.
    #[error("modulus margin {margin:.4} at {freq:.4} rad/s is below {limit}")]
    ModulusMargin { margin: f64, freq: f64, limit: f64 },
    /// A controller pole is too close to (or beyond) the stability boundary.
    #[error(
        "controller pole {} has the stability margin {margin:.3e} (1 − |z|, or −Re s), below {limit}",
        pole_text(*pole)
    )]
    ControllerPole { pole: C64, margin: f64, limit: f64 },
    /// The peak gain of the controller over frequency is too large.
    #[error("peak controller gain {gain:.4e} at {freq:.4} rad/s is above {limit}")]
    PeakGain { gain: f64, freq: f64, limit: f64 },
    /// The closed loop with another model of the same plant (e.g. identified from part of the
    /// data) is unstable: the data do not determine the loop well enough to trust the design.
    #[error("the closed loop is unstable on the validation model `{model}`: pole {}", pole_text(*pole))]
    UnstableOnValidation { model: String, pole: C64 },
}

/// `v ≤ limit`, false when either is NaN (a NaN never passes a check).
fn at_most(v: f64, limit: f64) -> bool {
    v <= limit
}

/// A pole as `0.900000` or `0.800000+0.100000i`.
pub(crate) fn pole_text(p: C64) -> String {
    if p.im == 0.0 {
        format!("{:.6}", p.re)
    } else {
        format!("{:.6}{:+.6}i", p.re, p.im)
    }
}

/// What is accepted but should be said.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Warning {
    /// The modulus margin is small: a model error of that relative size can destabilize.
    #[error("modulus margin {margin:.4} at {freq:.4} rad/s is below {limit}: a model error of that relative size can destabilize the loop")]
    LowModulusMargin { margin: f64, freq: f64, limit: f64 },
    /// The gains move a plant mode that lies within `keep` of z = 1 (s = 0).
    #[error("the design moves the plant mode {} that lies {distance:.3e} from {point} (within --keep {keep}): the controller gets a pole beside its blocking zero and u washes out slowly; --method modal leaves such modes alone", pole_text(*pole))]
    MovesSlowMode {
        pole: C64,
        distance: f64,
        point: &'static str,
        keep: f64,
    },
}

/// The verdict of [`assess`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Assessment {
    /// Every limit that is violated (empty: accepted).
    pub rejections: Vec<Rejection>,
    /// What is accepted but should be said.
    pub warnings: Vec<Warning>,
}

impl Assessment {
    /// No rejection.
    pub fn accepted(&self) -> bool {
        self.rejections.is_empty()
    }
}

/// Checks a controller's [`Diagnostics`] (of `plant` with it) against `policy`.
/// `gains` = (F, L) when the controller was built from them (for the slow-mode warning).
pub fn assess(
    plant: &StateSpace,
    diag: &Diagnostics,
    gains: Option<(&nalgebra::DMatrix<f64>, &nalgebra::DMatrix<f64>)>,
    policy: &Policy,
) -> Assessment {
    let dom = plant.domain();
    let mut out = Assessment::default();
    let rej = &mut out.rejections;
    if let Some(&pole) = diag
        .closed_loop_poles
        .iter()
        .filter(|&&p| !dom.is_stable_pole(p))
        .max_by(|a, b| dom.stability_margin(**b).total_cmp(&dom.stability_margin(**a)))
    {
        rej.push(Rejection::ClosedLoopUnstable { pole });
    }
    // The closed loop against the poles the gains place. Forward, by cluster means: a pole
    // that A + BF and A + LC share is a double (often defective) eigenvalue of the loop that no
    // routine resolves beyond about √ε, but the mean of the pair is well conditioned. And
    // backward, by the loop's block structure (the proof of Theorem 1), when the gains are
    // known.
    let limit = policy.max_pole_mismatch;
    let structure_ok = diag.structure_residual.is_some_and(|s| at_most(s, limit));
    if let Some(s) = diag.structure_residual.filter(|&s| !at_most(s, limit)) {
        rej.push(Rejection::PoleMismatch {
            against: "the block structure of the loop (16) (backward error relative to ‖A + BF‖, ‖A + LC‖)",
            mismatch: s,
            limit,
        });
    }
    if let Some(m) = diag.pole_cluster_mismatch.filter(|&m| !at_most(m, limit)) {
        let size = diag.closed_loop_poles.iter().map(|p| p.norm()).fold(1.0, f64::max);
        rej.push(if structure_ok {
            Rejection::UnverifiablePoles {
                mismatch: m,
                structure: diag.structure_residual.unwrap_or(0.0),
                loop_norm: diag.closed_loop_norm,
                size,
                limit,
            }
        } else {
            Rejection::PoleMismatch {
                against: "eig(A + BF) ∪ eig(A + LC)",
                mismatch: m,
                limit,
            }
        });
    }
    if policy.require_washout && !at_most(diag.blocking_residual_rel, policy.max_blocking_residual) {
        rej.push(Rejection::BlockingResidual {
            residual: diag.blocking_residual,
            relative: diag.blocking_residual_rel,
            limit: policy.max_blocking_residual,
        });
    }
    let mm = &diag.margins;
    if !at_most(policy.min_modulus_margin, mm.modulus_margin) {
        rej.push(Rejection::ModulusMargin {
            margin: mm.modulus_margin,
            freq: mm.modulus_margin_freq,
            limit: policy.min_modulus_margin,
        });
    } else if mm.modulus_margin < policy.warn_modulus_margin {
        out.warnings.push(Warning::LowModulusMargin {
            margin: mm.modulus_margin,
            freq: mm.modulus_margin_freq,
            limit: policy.warn_modulus_margin,
        });
    }
    if let Some(limit) = policy.min_controller_stability_margin {
        if let Some((&pole, margin)) = diag
            .controller_poles
            .iter()
            .map(|p| (p, dom.stability_margin(*p)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .filter(|&(_, m)| !at_most(limit, m))
        {
            rej.push(Rejection::ControllerPole { pole, margin, limit });
        }
    }
    let peak_ok = diag.peak_gain < policy.max_peak_gain || policy.max_peak_gain == f64::INFINITY;
    if !peak_ok {
        rej.push(Rejection::PeakGain {
            gain: diag.peak_gain,
            freq: diag.peak_gain_freq,
            limit: policy.max_peak_gain,
        });
    }
    if let (Some(keep), Some((f, l))) = (policy.keep, gains) {
        out.warnings.extend(moved_slow_modes(plant, f, l, keep));
    }
    out
}

/// For pole lists in `spec`: eig(A + BF) and eig(A + LC) of `design` against the requested
/// poles, relative to max(1, |pole|), with the limit of `policy`. (Placement reaches the
/// requested poles only to about ε·cond(X)·‖A + BF‖, X the closed-loop eigenvectors; for a
/// single input and many states that can be far from the request.)
pub fn requested_mismatch(
    plant: &StateSpace,
    design: &WashoutDesign,
    spec: &DesignSpec,
    policy: &Policy,
) -> Vec<Rejection> {
    let lists = [
        match &spec.state_feedback {
            StateFeedbackChoice::Poles(p) => {
                Some((p, plant.a() + plant.b() * &design.f, "the requested poles of A + BF"))
            }
            _ => None,
        },
        match &spec.observer {
            ObserverChoice::Poles(p) => Some((p, plant.a() + &design.l * plant.c(), "the requested poles of A + LC")),
            _ => None,
        },
    ];
    let limit = policy.max_pole_mismatch;
    lists
        .into_iter()
        .flatten()
        .filter_map(|(requested, m, against)| {
            let got = linalg::eigvals(&m).ok()?;
            let mismatch =
                linalg::pole_distance(requested, &got) / requested.iter().map(|p| p.norm()).fold(1.0, f64::max);
            (!at_most(mismatch, limit)).then_some(Rejection::PoleMismatch {
                against,
                mismatch,
                limit,
            })
        })
        .collect()
}

/// Plant modes within `keep` of the steady-state point that A + BF or A + LC does not keep.
fn moved_slow_modes(
    plant: &StateSpace,
    f: &nalgebra::DMatrix<f64>,
    l: &nalgebra::DMatrix<f64>,
    keep: f64,
) -> Vec<Warning> {
    let dom = plant.domain();
    let ss = dom.steady_state_point();
    let point = match dom {
        Domain::Continuous => "s = 0",
        Domain::Discrete(_) => "z = 1",
    };
    let (Ok(open), Ok(pf), Ok(pl)) = (
        plant.poles(),
        linalg::eigvals(&(plant.a() + plant.b() * f)),
        linalg::eigvals(&(plant.a() + l * plant.c())),
    ) else {
        return Vec::new();
    };
    // A mode counts as kept when it is a pole of both A + BF and A + LC (up to rounding
    // relative to its size).
    let kept = |p: C64, set: &[C64]| set.iter().any(|q| (q - p).norm() <= 1e-8 * p.norm().max(1.0));
    open.into_iter()
        .filter(|&p| (p - ss).norm() < keep && !(kept(p, &pf) && kept(p, &pl)))
        .map(|pole| Warning::MovesSlowMode {
            pole,
            distance: (pole - ss).norm(),
            point,
            keep,
        })
        .collect()
}

/// How [`back_off`] cuts the weight.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct BackOff {
    /// The first weight.
    pub start: f64,
    /// Each next weight is the last divided by this.
    pub factor: f64,
    /// At most this many attempts.
    pub attempts: usize,
}

impl Default for BackOff {
    /// Weight 1, cut 3× at a time, 9 attempts (down to 3⁻⁸ ≈ 1.5e-4).
    fn default() -> Self {
        BackOff {
            start: 1.0,
            factor: 3.0,
            attempts: 9,
        }
    }
}

/// What happened to one attempt of [`back_off`].
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The design passed the policy (and the extra check).
    Accepted,
    /// The design itself failed (no gains, ill-posed, …).
    Failed(Error),
    /// The design was built and refused.
    Rejected(Vec<Rejection>),
}

/// One attempt of [`back_off`]: the weight and its outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Attempt {
    pub weight: f64,
    pub outcome: Outcome,
}

/// The result of [`back_off`]: the accepted design (if any) and every attempt.
#[derive(Debug, Clone)]
pub struct BackedOff {
    pub design: Option<WashoutDesign>,
    pub attempts: Vec<Attempt>,
}

impl BackedOff {
    /// The first reason of the last refused attempt: the most telling one when nothing passed.
    pub fn last_rejection(&self) -> Option<&Rejection> {
        self.attempts.iter().rev().find_map(|a| match &a.outcome {
            Outcome::Rejected(r) => r.first(),
            _ => None,
        })
    }
}

/// Designs with weights `start`, `start/factor`, … until a design passes `policy` and `extra`
/// (a further check that returns why it refuses, e.g. [`Rejection::UnstableOnValidation`]).
pub fn back_off(
    plant: &StateSpace,
    design: &dyn Fn(f64) -> Result<WashoutDesign>,
    policy: &Policy,
    extra: &dyn Fn(&WashoutDesign) -> Option<Rejection>,
    plan: BackOff,
) -> BackedOff {
    let mut attempts = Vec::new();
    let mut weight = plan.start;
    for _ in 0..plan.attempts {
        let outcome = match design(weight) {
            Err(e) => Outcome::Failed(e),
            Ok(d) => {
                let verdict = assess(plant, &d.diagnostics, Some((&d.f, &d.l)), policy);
                if !verdict.accepted() {
                    Outcome::Rejected(verdict.rejections)
                } else if let Some(r) = extra(&d) {
                    Outcome::Rejected(vec![r])
                } else {
                    attempts.push(Attempt {
                        weight,
                        outcome: Outcome::Accepted,
                    });
                    return BackedOff {
                        design: Some(d),
                        attempts,
                    };
                }
            }
        };
        attempts.push(Attempt { weight, outcome });
        weight /= plan.factor;
    }
    BackedOff { design: None, attempts }
}

/// The first of `models` (other models of the same plant, e.g. identified from parts of the
/// data) with which the closed loop of `k` is not stable, as [`Rejection::UnstableOnValidation`]
/// (a loop that cannot even be formed counts as unstable).
pub fn unstable_on(models: &[(String, StateSpace)], k: &StateSpace) -> Option<Rejection> {
    models.iter().find_map(|(name, m)| {
        let unstable = match m.closed_loop_with(k).and_then(|cl| cl.poles()) {
            Ok(poles) => poles.into_iter().find(|p| !m.domain().is_stable_pole(*p)),
            Err(_) => Some(C64::new(f64::NAN, f64::NAN)),
        };
        unstable.map(|pole| Rejection::UnstableOnValidation {
            model: name.clone(),
            pole,
        })
    })
}
