//! Washout controllers with a **double** steady-state blocking zero: K(1) = 0 and K′(1) = 0,
//! i.e. K(z) = (z − 1)² K₂(z) with K₂ proper. The paper's stated future issue is a
//! time-varying operating point (Section VI). Under a ramp ỹ(k) = ỹ₀ + c k the final-value
//! argument of (7) gives u → (I − K(1)P(1))⁻¹ K′(1) c, so the single-zero controller of
//! Theorem 2 keeps the bias K′(1) c; a double zero removes it.
//!
//! # Derivation (discrete time, the way Theorem 2 is obtained)
//!
//! Every controller F_l(J, Q) with J of (14) is the observer x̂⁺ = A x̂ + B u − L η with the
//! innovation η = y − C x̂ − D u and u = F x̂ + q, q = Q(z) η. Eliminating x̂ gives
//! N u = Δ Ñ⁻¹ (y − P u), with N(z) = I − F (zI − A)⁻¹ B, Ñ(z) = I − C (zI − A)⁻¹ L and
//! Δ(z) = Q(z) − Q*(z), Q*(z) := F (zI − A)⁻¹ L, so
//!
//! K(z) = (N + Δ Ñ⁻¹ P)⁻¹ Δ Ñ⁻¹.
//!
//! At z = 1, N(1) and Ñ(1) are invertible (det N(1) = det(I − A − BF) / det(I − A) ≠ 0 for
//! A + BF stable, likewise Ñ(1)). Hence K(1) = 0 exactly when Δ(1) = 0, i.e. Q(1) = Q′ =
//! F (I − A)⁻¹ L (Theorem 2), and then K′(1) = N(1)⁻¹ Δ′(1) Ñ(1)⁻¹, so K′(1) = 0 exactly when
//! also Q′(1) = Q*′(1) = −F (I − A)⁻² L. The lowest-order stable Q meeting both conditions is
//! the FIR
//!
//! Q(z) = Q₀ + Q₁ z⁻¹,  Q₁ = F (I − A)⁻² L,  Q₀ = Q′ − Q₁ = −F (I − A)⁻² A L,
//!
//! ([`q_parts`]). With ξ⁺ = η (one delay per output) the controller has n + m states
//! ([`from_gains`]):
//!
//! η = M (y − (C + DF) x̂ − D Q₁ ξ),  M = (I + D Q₀)⁻¹,
//! u = F x̂ + Q₁ ξ + Q₀ η,
//! x̂⁺ = (A + BF) x̂ + B Q₁ ξ + (B Q₀ − L) η,  ξ⁺ = η.
//!
//! In the coordinates [x; ε = x − x̂; ξ] the loop is block triangular (ε⁺ = (A + LC) ε,
//! η = C ε + e does not depend on Q), so its poles are eig(A + BF) ∪ eig(A + LC) ∪ {0}ᵐ.
//!
//! **Existence.** A stabilizing controller with a double blocking zero exists if and only if
//! I − A is nonsingular: necessary because it has in particular a single blocking zero
//! (Theorem 2); sufficient by the construction above for any (F, L) with A + BF, A + LC stable
//! and I + D Q₀ nonsingular (always for D = 0). The set of such (F, L) plays the role of S′.
//!
//! Written for this project (no library offers it); verified numerically in the tests
//! (K(1), K′(1), the loop's poles) and against an independent numpy construction.

use super::{existence, norm2, plant_balancing, solve_states, well_posed};
use crate::error::{Error, Result};
use crate::linalg::{self, C64};
use crate::lti::{Domain, StateSpace};
use nalgebra::DMatrix;

/// Q₀ and Q₁ of the FIR Youla parameter Q(z) = Q₀ + Q₁ z⁻¹ (see the module docs).
pub fn q_parts(plant: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    discrete_only(plant)?;
    existence(plant)?;
    super::check_gains(plant, f, l)?;
    let n = plant.nstates();
    let ima = DMatrix::<f64>::identity(n, n) - plant.a();
    let bal = plant_balancing(plant);
    let tl = solve_states(&bal, &ima, l, "I - A")?; // (I − A)⁻¹ L
    let ttl = solve_states(&bal, &ima, &tl, "I - A")?; // (I − A)⁻² L
    let q1 = f * &ttl;
    let q0 = -(f * solve_states(&bal, &ima, &(plant.a() * &tl), "I - A")?);
    Ok((q0, q1))
}

fn discrete_only(plant: &StateSpace) -> Result<()> {
    match plant.domain() {
        Domain::Discrete(_) => Ok(()),
        Domain::Continuous => Err(Error::Domain(
            "the double blocking zero is derived for discrete-time plants (K(1) = K'(1) = 0)".into(),
        )),
    }
}

/// The washout controller with a double blocking zero built from (F, L) (module docs), with
/// n + m states [x̂; ξ]. Checks the existence condition, the shapes, and the well-posedness of
/// I + D Q₀ in absolute terms ([`super::WELLPOSED_TOL`]).
pub fn from_gains(plant: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<StateSpace> {
    let (q0, q1) = q_parts(plant, f, l)?;
    let (a, b, c, d) = (plant.a(), plant.b(), plant.c(), plant.d());
    let (n, m) = (plant.nstates(), plant.noutputs());
    let idq = DMatrix::<f64>::identity(m, m) + d * &q0;
    well_posed(&idq, 1.0 + norm2(d) * norm2(&q0), "I + D Q0")?;
    let mm = linalg::inv(&idq, "I + D Q0")?;
    // η = Cη [x̂; ξ] + M y.
    let mut c_eta = DMatrix::zeros(m, n + m);
    c_eta.view_mut((0, 0), (m, n)).copy_from(&(-(&mm * (c + d * f))));
    c_eta.view_mut((0, n), (m, m)).copy_from(&(-(&mm * d * &q1)));
    let mut gain_eta = DMatrix::zeros(n + m, m); // [B Q₀ − L; I]
    gain_eta.view_mut((0, 0), (n, m)).copy_from(&(b * &q0 - l));
    gain_eta.view_mut((n, 0), (m, m)).copy_from(&DMatrix::identity(m, m));
    let mut ah = DMatrix::zeros(n + m, n + m);
    ah.view_mut((0, 0), (n, n)).copy_from(&(a + b * f));
    ah.view_mut((0, n), (n, m)).copy_from(&(b * &q1));
    ah += &gain_eta * &c_eta;
    let bh = &gain_eta * &mm;
    let mut ch = DMatrix::zeros(f.nrows(), n + m);
    ch.view_mut((0, 0), (f.nrows(), n)).copy_from(f);
    ch.view_mut((0, n), (f.nrows(), m)).copy_from(&q1);
    ch += &q0 * &c_eta;
    let dh = &q0 * &mm;
    StateSpace::new(ah, bh, ch, dh, plant.domain())
}

/// The closed-loop poles the gains place: eig(A + BF) ∪ eig(A + LC) ∪ {0}ᵐ, sorted.
pub fn predicted_poles(plant: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<Vec<C64>> {
    super::diagnostics::placed_poles(plant, f, l, plant.noutputs())
}

/// How well a discrete controller blocks z = 1 twice.
#[derive(Debug, Clone, PartialEq)]
pub struct DoubleZeroCheck {
    /// ‖K(1)‖₂ and relative to ‖D̂‖ + ‖Ĉ (I − Â)⁻¹ B̂‖ (as [`super::check`]).
    pub residual: f64,
    pub relative_residual: f64,
    /// ‖K′(1)‖₂ = ‖Ĉ (I − Â)⁻² B̂‖₂, and relative to ‖Ĉ (I − Â)⁻¹‖ ‖(I − Â)⁻¹ B̂‖ (the size of
    /// the products it is made of).
    pub slope: f64,
    pub relative_slope: f64,
    /// Both relative residuals within [`super::WASHOUT_TOL`].
    pub is_double: bool,
}

/// K(1) and K′(1) of a discrete controller. Fails for continuous controllers or when I − Â
/// is too ill-conditioned to evaluate them ([`Error::Singular`]).
pub fn check(controller: &StateSpace) -> Result<DoubleZeroCheck> {
    if !controller.is_discrete() {
        return Err(Error::Domain("K'(1) is defined for discrete controllers".into()));
    }
    let single = super::check(controller)?;
    if !single.residual.is_finite() {
        return Err(Error::Singular {
            what: "I - Â of the controller (K(1), K'(1) cannot be evaluated)".into(),
            rcond: single.rcond,
        });
    }
    let n = controller.nstates();
    let (slope, relative_slope) = if n == 0 {
        (0.0, 0.0)
    } else {
        let ima = DMatrix::<f64>::identity(n, n) - controller.a();
        let left = linalg::solve(&ima.transpose(), &controller.c().transpose(), "I - Â")?.transpose();
        let right = linalg::solve(&ima, controller.b(), "I - Â")?;
        let slope = norm2(&(&left * &right));
        let scale = norm2(&left) * norm2(&right);
        let rel = if scale > 0.0 {
            slope / scale
        } else if slope == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        (slope, rel)
    };
    let tol = super::WASHOUT_TOL;
    Ok(DoubleZeroCheck {
        residual: single.residual,
        relative_residual: single.relative_residual,
        slope,
        relative_slope,
        is_double: single.relative_residual <= tol && relative_slope <= tol,
    })
}
