//! Washout controllers: feedback controllers with a steady-state blocking zero.
//!
//! * [`check`] — Definitions 2/3: is a given controller a washout controller, and how far from
//!   one is it (eq. 10 / 11).
//! * [`from_gains`] — Theorems 1/2: the full-order washout controller from a state-feedback gain
//!   F and an observer gain L, by the closed forms (21) / Remark 1; [`from_gains_lft`] builds
//!   the same controller from the LFT forms (13) / (23), for cross-checking.
//! * [`design`] — F and L chosen from explicit matrices, pole lists, LQR/Kalman weights or a
//!   modal specification that moves only selected modes ([`gains`]), with the diagnostics of
//!   [`diagnostics`] attached.
//! * [`baselines`] — washout-filter aided controllers (8)/(9) and delayed feedback control.
//!
//! Conventions (docs/conventions.md): positive feedback u = K y; A + BF and A + LC stable. Then the
//! closed loop has the poles eig(A + BF) ∪ eig(A + LC) and K(1) = 0 (discrete) / K(0) = 0
//! (continuous), so u → 0 at steady state whatever the unknown operating point ỹ (eqs. 4, 7).
//!
//! No Rust crate does washout design; this module is written for this project.

pub mod acceptance;
pub mod baselines;
pub mod diagnostics;
pub mod double;
pub mod gains;
pub mod h2;
pub mod options;

use crate::error::{Error, Result};
use crate::linalg::{self, C64};
use crate::lti::{Domain, StateSpace};
use nalgebra::DMatrix;

pub use diagnostics::{Diagnostics, Margins};
pub use gains::{ModalSpec, ModalTarget, ModeSelection, ObserverChoice, StateFeedbackChoice};

/// Distance of the nearest plant pole to s = 0 / z = 1, relative to max(1, spectral radius),
/// below which no washout controller is considered to exist: closer than that, Q = −F A⁻¹ L
/// (Q′ = F (I − A)⁻¹ L) and the controller gains grow like 1/distance.
pub const EXISTENCE_TOL: f64 = 1e-8;

/// Well-posedness tolerance: a matrix the design inverts — I + Q′D (I + QD), R = I − A + LDF
/// (R₄ = A − LDF) of Remark 1 / (21), and I − D̂D of the loop (16) — is refused when its
/// smallest singular value is below this times the sum of the norms of its terms
/// (e.g. ‖I‖ + ‖Q′‖‖D‖). Closer than that, (F, L) is numerically on the boundary of S′ and the
/// controller gains grow like 1/σ_min (seen: ‖[Â B̂; Ĉ D̂]‖ ≈ 1e12 at 1 + Q′D = −1e-11).
/// Singular values are absolute, so the test fires for single-input plants too (a ratio
/// σ_min/σ_max is 1 for every 1×1 matrix).
pub const WELLPOSED_TOL: f64 = 1e-8;

/// Fails with [`Error::NearlySingular`] when σ_min(`m`) ≤ [`WELLPOSED_TOL`] · `scale`.
fn well_posed(m: &DMatrix<f64>, scale: f64, what: &'static str) -> Result<()> {
    let sigma_min = linalg::singular_values(m).last().copied().unwrap_or(f64::INFINITY);
    let scale = scale.max(f64::MIN_POSITIVE);
    if sigma_min.is_nan() || sigma_min <= WELLPOSED_TOL * scale {
        return Err(Error::NearlySingular {
            what,
            sigma_min,
            scale,
            tol: WELLPOSED_TOL,
        });
    }
    Ok(())
}

/// [`well_posed`] for a matrix R = Σ terms acting on the plant's states, in the plant's
/// balanced coordinates (`bal` from [`linalg::balance_system`] of (A, B, C), a diagonal
/// similarity by powers of two): σ_min(R) and the norms of its terms are not invariant under a
/// scaling of the states, the decision then is (up to the balancing's factor-16 granularity).
fn well_posed_states(bal: &linalg::Balancing, terms: &[&DMatrix<f64>], what: &'static str) -> Result<()> {
    let r = terms
        .iter()
        .fold(DMatrix::zeros(terms[0].nrows(), terms[0].ncols()), |acc, t| acc + *t);
    let scale: f64 = terms.iter().map(|t| norm2(&bal.a(t))).sum();
    well_posed(&bal.a(&r), scale, what)
}

/// Solves `m x = b` for a matrix `m` acting on the plant's states in the plant's balanced
/// coordinates (x = D y, (D⁻¹ m D) y = D⁻¹ b): the conditioning check of [`linalg::solve`] then
/// sees the matrix as it is, not as the units of the states make it.
fn solve_states(bal: &linalg::Balancing, m: &DMatrix<f64>, b: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    if m.nrows() != b.nrows() || bal.len() != m.nrows() {
        return linalg::solve(m, b, what);
    }
    Ok(bal.to_original(&linalg::solve(&bal.a(m), &bal.b(b), what)?))
}

/// The balancing of the plant (A, B, C) that the design's solves and checks work in.
fn plant_balancing(plant: &StateSpace) -> linalg::Balancing {
    linalg::balance_system(plant.a(), Some(plant.b()), Some(plant.c()))
}

/// Spectral norm (0 for an empty matrix).
fn norm2(m: &DMatrix<f64>) -> f64 {
    linalg::singular_values(m).first().copied().unwrap_or(0.0)
}

/// Relative blocking-zero residual below which [`check`] calls a controller a washout controller.
pub const WASHOUT_TOL: f64 = 1e-9;

/// The matrix whose nonsingularity Theorems 1/2 require: A (continuous) or I − A (discrete).
fn steady_state_matrix(a: &DMatrix<f64>, domain: Domain) -> DMatrix<f64> {
    match domain {
        Domain::Continuous => a.clone(),
        Domain::Discrete(_) => DMatrix::identity(a.nrows(), a.nrows()) - a,
    }
}

fn steady_state_name(domain: Domain) -> &'static str {
    match domain {
        Domain::Continuous => "s = 0",
        Domain::Discrete(_) => "z = 1",
    }
}

/// Existence condition of Theorems 1/2 for a plant: Ok with the distance of its nearest pole to
/// s = 0 / z = 1, or [`Error::NoWashout`] when that distance is below [`EXISTENCE_TOL`] ·
/// max(1, spectral radius). The poles come from the balanced eigenvalue computation, so the
/// decision does not depend on how the states are scaled (a diagonal similarity changes
/// neither the poles nor this test; a condition number of A or I − A would).
pub fn existence(plant: &StateSpace) -> Result<f64> {
    if plant.nstates() == 0 {
        return Ok(f64::INFINITY);
    }
    let dom = plant.domain();
    let ss = dom.steady_state_point();
    let poles = plant.poles()?;
    let dist = poles.iter().map(|p| (p - ss).norm()).fold(f64::INFINITY, f64::min);
    let radius = poles.iter().map(|p| p.norm()).fold(0.0, f64::max);
    if dist.is_nan() || dist <= EXISTENCE_TOL * radius.max(1.0) {
        return Err(Error::NoWashout {
            at: steady_state_name(dom),
            distance: dist,
            tol: EXISTENCE_TOL,
        });
    }
    Ok(dist)
}

/// Stabilizability and detectability, the standing assumption of Theorems 1/2 (Section III:
/// controllability and observability "can be relaxed to stabilizability and detectability"):
/// every mode that is not strictly stable must be controllable from u (else no F makes A + BF
/// stable) and observable from y (else no L makes A + LC stable). Refused with
/// [`Error::NotStabilizing`] naming the first offending mode and its distance from the
/// stability boundary; uses the PBH tests of [`StateSpace::uncontrollable_modes`].
pub fn stabilizable_and_detectable(plant: &StateSpace) -> Result<()> {
    let dom = plant.domain();
    let boundary = match dom {
        Domain::Continuous => "Re s",
        Domain::Discrete(_) => "|z|",
    };
    for (modes, what, gain) in [
        (
            plant.uncontrollable_modes()?,
            "uncontrollable from the input u",
            "A + BF",
        ),
        (plant.unobservable_modes()?, "unobservable from the output y", "A + LC"),
    ] {
        if let Some(p) = modes.into_iter().find(|&p| !dom.is_stable_pole(p)) {
            let size = match dom {
                Domain::Continuous => p.re,
                Domain::Discrete(_) => p.norm(),
            };
            return Err(Error::NotStabilizing(format!(
                "the plant mode {} ({boundary} = {size:.6}) is not stable and {what}: no gain makes {gain} stable",
                acceptance::pole_text(p)
            )));
        }
    }
    Ok(())
}

/// Result of [`check`].
#[derive(Debug, Clone, PartialEq)]
pub struct WashoutCheck {
    /// Definition 2/3 holds to [`WASHOUT_TOL`].
    pub is_washout: bool,
    /// Reciprocal condition number of Â (continuous) or I − Â (discrete), in the controller's
    /// balanced coordinates ([`StateSpace::balanced`]); 0 when singular.
    pub rcond: f64,
    /// ‖K(1)‖₂ (‖K(0)‖₂): the spectral norm of the steady-state gain. It is also the distance
    /// to the set of washout controllers when only D̂ may change (D̂ − K(1) is washout).
    pub residual: f64,
    /// `residual` relative to ‖D̂‖₂ + ‖Ĉ (I − Â)⁻¹ B̂‖₂ (the size of the two terms that cancel).
    pub relative_residual: f64,
}

/// Definitions 2 and 3: `det Â ≠ 0, D̂ − Ĉ Â⁻¹ B̂ = 0` (10), or
/// `det(I − Â) ≠ 0, D̂ + Ĉ (I − Â)⁻¹ B̂ = 0` (11).
pub fn check(controller: &StateSpace) -> Result<WashoutCheck> {
    let dom = controller.domain();
    let n = controller.nstates();
    let dh = controller.d();
    // In the controller's balanced coordinates: a controller inherits the state scaling of
    // the plant it was designed for, and the condition number of Â (I − Â) must not.
    let rc = if n == 0 {
        1.0
    } else {
        linalg::rcond(&steady_state_matrix(controller.balanced().a(), dom))
    };
    let norm2 = |m: &DMatrix<f64>| linalg::singular_values(m).first().copied().unwrap_or(0.0);
    if n > 0 && rc < linalg::RCOND_MIN {
        return Ok(WashoutCheck {
            is_washout: false,
            rcond: rc,
            residual: f64::INFINITY,
            relative_residual: f64::INFINITY,
        });
    }
    let dyn_part = if n == 0 {
        DMatrix::zeros(dh.nrows(), dh.ncols())
    } else {
        controller.dc_gain()? - dh
    };
    let k_ss = dh + &dyn_part;
    let residual = norm2(&k_ss);
    let scale = norm2(dh) + norm2(&dyn_part);
    let relative_residual = if scale > 0.0 {
        residual / scale
    } else if residual == 0.0 {
        0.0
    } else {
        f64::INFINITY
    };
    Ok(WashoutCheck {
        is_washout: relative_residual <= WASHOUT_TOL,
        rcond: rc,
        residual,
        relative_residual,
    })
}

fn check_gains(plant: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<()> {
    let (n, r, m) = (plant.nstates(), plant.ninputs(), plant.noutputs());
    if f.shape() != (r, n) {
        return Err(Error::Dimension(format!(
            "F is {}x{}, expected {r}x{n} (inputs x states)",
            f.nrows(),
            f.ncols()
        )));
    }
    if l.shape() != (n, m) {
        return Err(Error::Dimension(format!(
            "L is {}x{}, expected {n}x{m} (states x outputs)",
            l.nrows(),
            l.ncols()
        )));
    }
    linalg::check_finite(f, "F")?;
    linalg::check_finite(l, "L")
}

/// Q = −F A⁻¹ L (Theorem 1) or Q′ = F (I − A)⁻¹ L (Theorem 2), and the check that I + Q D
/// is nonsingular in absolute terms: σ_min(I + Q′D) > [`WELLPOSED_TOL`] · (1 + ‖Q′‖‖D‖),
/// else [`Error::NearlySingular`] ((F, L) is numerically outside the set S′).
pub fn q_matrix(plant: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    existence(plant)?;
    check_gains(plant, f, l)?;
    let dom = plant.domain();
    let what = match dom {
        Domain::Continuous => "A",
        Domain::Discrete(_) => "I - A",
    };
    let x = solve_states(&plant_balancing(plant), &steady_state_matrix(plant.a(), dom), l, what)?;
    let q = match dom {
        Domain::Continuous => -(f * x),
        Domain::Discrete(_) => f * x,
    };
    let r = plant.ninputs();
    let iqd = DMatrix::identity(r, r) + &q * plant.d();
    let name = match dom {
        Domain::Continuous => "I + QD",
        Domain::Discrete(_) => "I + Q'D",
    };
    well_posed(&iqd, 1.0 + norm2(&q) * norm2(plant.d()), name)?;
    Ok(q)
}

/// Theorem 1 / Theorem 2: the full-order washout controller built from (F, L) by the closed
/// forms — (21) in continuous time with R₄ = A − L D F, Remark 1 in discrete time with
/// R = I − A + L D F. The controller lives in the plant's time domain and has n states.
///
/// Checks the existence condition, the shapes of F and L and the well-posedness of I + Q′D and
/// R (R₄) in absolute terms ([`WELLPOSED_TOL`]); does *not* require A + BF and A + LC to be
/// stable (see [`design`] for that).
pub fn from_gains(plant: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<StateSpace> {
    q_matrix(plant, f, l)?;
    let (a, b, c, d) = (plant.a(), plant.b(), plant.c(), plant.d());
    let n = plant.nstates();
    let id = DMatrix::<f64>::identity(n, n);
    let ldf = l * d * f;
    let bal = plant_balancing(plant);
    match plant.domain() {
        Domain::Discrete(_) => {
            let r = &id - a + &ldf;
            well_posed_states(&bal, &[&(&id - a), &ldf], "R = I - A + LDF")?;
            let p = &id - a - b * f; // I − A − BF
            let o = &id - a - l * c; // I − A − LC
            let ri_o = solve_states(&bal, &r, &o, "R = I - A + LDF")?;
            let ri_l = solve_states(&bal, &r, l, "R = I - A + LDF")?;
            let ah = &id - &p * &ri_o;
            let bh = -(&p * &ri_l);
            let ch = f * &ri_o;
            let dh = f * &ri_l;
            StateSpace::new(ah, bh, ch, dh, plant.domain())
        }
        Domain::Continuous => {
            let r4 = a - &ldf;
            well_posed_states(&bal, &[a, &(-&ldf)], "R4 = A - LDF")?;
            let p = a + b * f;
            let o = a + l * c;
            let ri_o = solve_states(&bal, &r4, &o, "R4 = A - LDF")?;
            let ri_l = solve_states(&bal, &r4, l, "R4 = A - LDF")?;
            let ah = &p * &ri_o;
            let bh = -(&p * &ri_l);
            let ch = f * &ri_o;
            let dh = -(f * &ri_l);
            StateSpace::new(ah, bh, ch, dh, plant.domain())
        }
    }
}

/// The LFT form (13) / (23): `[Â B̂; Ĉ D̂] = F_l(J, Q)` with J of (14). Algebraically equal to
/// [`from_gains`]; kept as an independent formula for tests and for users who want to see it.
pub fn from_gains_lft(plant: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<StateSpace> {
    let q = q_matrix(plant, f, l)?;
    let j = j_matrix(plant, f, l);
    let (n, r, m) = (plant.nstates(), plant.ninputs(), plant.noutputs());
    // J maps [w; y; v] to [ẇ; u; η] with the loop v = Q η closed by the LFT.
    let jss = StateSpace::gain(j, plant.domain())?;
    let qss = StateSpace::gain(q, plant.domain())?;
    let m11 = jss.lft(&qss)?.d().clone();
    let ah = m11.view((0, 0), (n, n)).into_owned();
    let bh = m11.view((0, n), (n, m)).into_owned();
    let ch = m11.view((n, 0), (r, n)).into_owned();
    let dh = m11.view((n, n), (r, m)).into_owned();
    StateSpace::new(ah, bh, ch, dh, plant.domain())
}

/// J of (14), (n + r + m) × (n + m + r): rows [ẇ; u; η], columns [w; y; v].
pub fn j_matrix(plant: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> DMatrix<f64> {
    let (a, b, c, d) = (plant.a(), plant.b(), plant.c(), plant.d());
    let (n, r, m) = (plant.nstates(), plant.ninputs(), plant.noutputs());
    let mut j = DMatrix::zeros(n + r + m, n + m + r);
    j.view_mut((0, 0), (n, n)).copy_from(&(a + b * f + l * c + l * d * f));
    j.view_mut((0, n), (n, m)).copy_from(&(-l));
    j.view_mut((0, n + m), (n, r)).copy_from(&(b + l * d));
    j.view_mut((n, 0), (r, n)).copy_from(f);
    j.view_mut((n, n + m), (r, r)).copy_from(&DMatrix::identity(r, r));
    j.view_mut((n + r, 0), (m, n)).copy_from(&(-(c + d * f)));
    j.view_mut((n + r, n), (m, m)).copy_from(&DMatrix::identity(m, m));
    j.view_mut((n + r, n + m), (m, r)).copy_from(&(-d));
    j
}

/// How to choose F and L for [`design`].
#[derive(Debug, Clone, PartialEq)]
pub struct DesignSpec {
    pub state_feedback: StateFeedbackChoice,
    pub observer: ObserverChoice,
}

/// A designed washout controller with the gains it was built from and its diagnostics.
#[derive(Debug, Clone)]
pub struct WashoutDesign {
    /// The controller (Â, B̂, Ĉ, D̂), u = K y.
    pub controller: StateSpace,
    /// State-feedback gain, A + BF stable.
    pub f: DMatrix<f64>,
    /// Observer gain, A + LC stable.
    pub l: DMatrix<f64>,
    pub diagnostics: Diagnostics,
}

/// Designs a washout controller: chooses F and L by `spec`, requires A + BF and A + LC to be
/// stable, builds the controller by Theorem 1/2 and computes its [`Diagnostics`]; see
/// [`design_from_gains`] for the checks on the controller, and [`acceptance`] for the policy
/// (including how close placed poles must come to the requested ones).
pub fn design(plant: &StateSpace, spec: &DesignSpec) -> Result<WashoutDesign> {
    existence(plant)?;
    stabilizable_and_detectable(plant)?;
    let f = gains::state_feedback(plant, &spec.state_feedback)?;
    let l = gains::observer(plant, &spec.observer)?;
    design_from_gains(plant, f, l)
}

/// [`design`] for given F and L (which must make A + BF and A + LC stable).
///
/// Never hands out a controller that is numerically broken: the loop (16) ill-posed
/// (σ_min(I − D̂D) ≤ [`WELLPOSED_TOL`] · (1 + ‖D̂‖‖D‖), [`Error::NearlySingular`]), the closed
/// loop on the model unstable, or |K(1)| above 1e-9 relative to the terms that cancel
/// ([`Error::Rejected`] with the typed reason). The other limits — the closed-loop pole
/// mismatch, the margins — depend on what the controller is for: check them with
/// [`acceptance::assess`] and a [`acceptance::Policy`] (the `washout design` command uses
/// [`acceptance::Policy::numerical`], the experiment and the console
/// [`acceptance::Policy::apply`]).
pub fn design_from_gains(plant: &StateSpace, f: DMatrix<f64>, l: DMatrix<f64>) -> Result<WashoutDesign> {
    check_gains(plant, &f, &l)?;
    let dom = plant.domain();
    for (m, name) in [
        (plant.a() + plant.b() * &f, "A + BF"),
        (plant.a() + &l * plant.c(), "A + LC"),
    ] {
        if let Some(p) = linalg::eigvals(&m)?.into_iter().find(|&p| !dom.is_stable_pole(p)) {
            return Err(Error::NotStabilizing(format!(
                "{name} has the unstable eigenvalue {p:.6}"
            )));
        }
    }
    let controller = from_gains(plant, &f, &l)?;
    let dd = controller.d() * plant.d();
    well_posed(
        &(DMatrix::identity(dd.nrows(), dd.ncols()) - &dd),
        1.0 + norm2(controller.d()) * norm2(plant.d()),
        "I - D̂D",
    )?;
    // Â (I − Â) too ill-conditioned to evaluate K(0) (K(1)) at all: the blocking zero cannot
    // be verified.
    let wc = check(&controller)?;
    if controller.nstates() > 0 && wc.rcond < linalg::RCOND_MIN {
        let what = match dom {
            Domain::Continuous => "Â of the designed controller (K(0) cannot be verified)",
            Domain::Discrete(_) => "I - Â of the designed controller (K(1) cannot be verified)",
        };
        return Err(Error::Singular {
            what: what.into(),
            rcond: wc.rcond,
        });
    }
    let diagnostics = diagnostics::diagnose(plant, &controller, Some((&f, &l)))?;
    let verdict = acceptance::assess(plant, &diagnostics, None, &acceptance::Policy::numerical());
    if let Some(r) = verdict.rejections.into_iter().find(|r| {
        matches!(
            r,
            acceptance::Rejection::ClosedLoopUnstable { .. } | acceptance::Rejection::BlockingResidual { .. }
        )
    }) {
        return Err(Error::Rejected(r));
    }
    Ok(WashoutDesign {
        controller,
        f,
        l,
        diagnostics,
    })
}

/// Poles that a pole list may request: closed under conjugation (checked by the callers via
/// [`crate::place`]) and stable in the domain.
pub(crate) fn check_stable_request(poles: &[C64], dom: Domain) -> Result<()> {
    for &p in poles {
        if !p.re.is_finite() || !p.im.is_finite() {
            return Err(Error::NonFinite("requested poles".into()));
        }
        if !dom.is_stable_pole(p) {
            let why = match dom {
                Domain::Continuous => "continuous poles need Re s < 0",
                Domain::Discrete(_) => "discrete poles need |z| < 1",
            };
            return Err(Error::UnstablePole { pole: p, why });
        }
    }
    Ok(())
}
