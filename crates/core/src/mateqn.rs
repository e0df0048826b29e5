//! Algebraic Lyapunov and Riccati equations, and the LQR / steady-state Kalman gains built on
//! them.
//!
//! No Rust crate solves these equations in a way we could trust (checked inputs, a stabilizing
//! solution or a typed refusal, a reported residual), so they are written here on nalgebra's
//! complex Schur form ([`crate::linalg::ordered_schur`]) and faer's complex QZ with our own
//! reordering ([`crate::qz`]).
//!
//! ## Methods
//! * [`lyap`], [`dlyap`]: Bartels–Stewart. `A = U T Uᴴ` (complex Schur); the transformed
//!   equation in `Y = Uᴴ X U` is triangular and is solved column by column, last column first;
//!   `X = Re(U Y Uᴴ)`, symmetrized when Q is symmetric. The equation is singular when two
//!   eigenvalues of A satisfy `λi + λj = 0` (resp. `λi λj = 1`); that is refused with the pair.
//! * [`care`], [`dare`]: the extended-pencil method of SLICOT `SB02OD` (Van Dooren, "A
//!   generalized eigenvalue approach for solving Riccati equations", SIAM J. Sci. Stat. Comput.
//!   1981; also scipy's `solve_continuous_are` / `solve_discrete_are`). Neither R⁻¹ nor the
//!   inverse of any pencil block is formed, so singular A (discrete poles at z = 0, pencil
//!   eigenvalues 0 and ∞), cheap control (tiny R) and tiny measurement noise are fine:
//!   1. the (2n+m)-pencil (rows and columns x, μ = X x, u) `H − λJ` in (x, μ, u): continuous
//!      `H = [A 0 B; −Q −Aᵀ −S; Sᵀ Bᵀ R]`, `J = diag(I, I, 0)`; discrete
//!      `H = [A 0 B; −Q I −S; Sᵀ 0 R]`, `J = [I 0 0; 0 Aᵀ 0; 0 −Bᵀ 0]`;
//!   2. **scaling**: a diagonal similarity `D⁻¹(H, J)D`, `D = diag(Dx, Dx⁻¹, Du)` of powers of
//!      2: Osborne balancing of `|H| + |J|` (diagonal removed) forced into that symplectic form
//!      (Benner 2001, as scipy's `balanced=True`). It is the change of coordinates `x = Dx x'`,
//!      `u = Du u'`, which undoes a bad scaling of the states (e.g. mixed units). No scalar
//!      norm scaling of Q, R is applied (SB02OD's `SCAL = 'G'`): it would change X by a
//!      factor only and is not needed by the QZ, which is backward stable on the whole pencil;
//!   3. **compression** to 2n×2n by the orthogonal factor of a QR factorization of the last m
//!      columns `[B; −S; R]`: the rows of `Qᵀ(H, J)` orthogonal to them, columns (x, μ);
//!   4. complex **QZ** of the 2n×2n pencil and **reordering** of the stable eigenvalues
//!      (`|λ| < 1`, resp. `Re λ < 0`) to the leading block; `[U11; U21]` = the leading n
//!      columns of Z, `X' = U21 U11⁻¹` (a linear solve with U11ᵀ), real part, symmetrized;
//!   5. Newton refinement in the balanced coordinates while the residual decreases (none once
//!      it is below 16 ε)
//!      (Kleinman `A_Kᵀ Δ + Δ A_K + Res(X) = 0` with [`lyap`], resp. Hewer
//!      `A_Kᵀ Δ A_K − Δ + Res(X) = 0` with [`dlyap`]); then `X = Dx⁻¹ X' Dx⁻¹`, and the gain and
//!      residual are computed from X in the original coordinates.
//!
//! ## When there is no stabilizing solution
//! Decided from the generalized eigenvalues `λ = α/β` that the QZ found, not from condition
//! numbers of intermediate matrices:
//! 1. an eigenvalue is *on the unit circle* when its scale-free distance
//!    `||α| − |β|| / √(2(|α|² + |β|²))` (chordal distance to `λ/|λ|`) is at most
//!    `10 · 2n · ε · κ · ‖(S, T)‖_F`, the first-order bound on how far rounding in the QZ can move
//!    it (κ its chordal condition number, [`crate::qz::GeneralizedSchur::condition`]). In
//!    continuous time the pair is first normalized to `‖S‖ = ‖T‖` and the distance to the
//!    *imaginary axis* is `|Re λ|` for `|λ| ≤ 1`, `|Re λ| / |λ|` beyond (∞ is no boundary point:
//!    R is positive definite, and the large eigenvalues of cheap control must not count as
//!    "near ∞");
//! 2. such an eigenvalue is nevertheless accepted when it is the image of a mode μ of
//!    `Ā = A − B R⁻¹Sᵀ` (λ ≈ μ or its partner `1/μ̄`, resp. `−μ̄`, within the same tolerance) that
//!    is itself resolved off the boundary by the same test on Ā. This is the stable
//!    uncontrollable (or unweighted) mode close to the boundary, e.g. z = −0.99999999: its pencil
//!    pair `(μ, 1/μ)` is 2e-8 apart and individually ill-conditioned (κ ~ 1e7), and only the
//!    structure tells that it cannot cross. A controllable but unweighted mode *on* the boundary is
//!    a 2×2 Jordan block of the pencil that rounding splits by ~√ε: Ā has the mode on the boundary,
//!    so it is refused. The refusal names the eigenvalue, its distance, the tolerance, κ and the
//!    mode of Ā. Infinite eigenvalues (β = 0, from a singular A) are outside the unit circle;
//!    in continuous time they would mean a numerically singular R. Limitation: a closed-loop pole
//!    within rounding of the boundary that is no mode of Ā (cheap control towards a plant zero
//!    at ~1e-8 from the boundary) is refused;
//! 3. exactly n eigenvalues must be stable, and U11 must be invertible: a stable deflating
//!    subspace that is not a graph (`σ_min(U11) ≤ 10 · 2n · ε · σ_max(U11)`) means an unstable
//!    uncontrollable (undetectable) mode, refused with the singular values;
//! 4. finally [`RiccatiSolution::stabilizing`] is checked on the computed (balanced) closed loop,
//!    and the LQR / Kalman wrappers refuse a solution that is not.
//!
//! ## Accuracy
//! `bench/numerics_vs_scipy.py` measures classes of hard problems against scipy. The residual
//! reaches ~1e-15 in discrete time; in continuous time with cheap control (R = 1e-12) or a weighted
//! uncontrollable mode near the axis (‖X‖ ~ 1e8), rounding X itself to double precision already
//! gives a textbook residual of 1e-9…1e-7, and ours stays within a small factor of that floor.
//!
//! ## Conventions
//! * Equations: `A X + X Aᵀ + Q = 0` (continuous Lyapunov; python-control `lyap(A, Q)`, scipy
//!   `solve_continuous_lyapunov(A, -Q)`), `A X Aᵀ − X + Q = 0` (discrete; python-control
//!   `dlyap(A, Q)`, scipy `solve_discrete_lyapunov(A, Q)`), and the CARE / DARE of [`care`] and
//!   [`dare`] (scipy `solve_continuous_are` / `solve_discrete_are` with `s`).
//! * [`RiccatiSolution::gain`] is python-control's K: `A − B K` is the stable closed loop.
//! * [`Lqr::f`] and [`Kalman::l`] follow docs/conventions.md: **`A + B F` and `A + L C` are stable**,
//!   so `F = −K_lqr` and `L = −L_lqe` of python-control.
//! * R must be symmetric positive definite, Q symmetric (it need not be semidefinite); a
//!   missing cross term S means zero.

use crate::error::{Error, Result};
use crate::linalg::{
    check_finite, eigvals, ordered_schur, rcond, singular_values_c, solve, to_complex, C64, RCOND_MIN,
};
use crate::qz;
use nalgebra::{DMatrix, DVector};

/// Allowed asymmetry `‖M − Mᵀ‖_F / ‖M‖_F` of matrices that must be symmetric.
const SYM_TOL: f64 = 1e-10;
/// A Lyapunov equation is refused when `|λi + λj|` (resp. `|λi λj − 1|`) is below this times
/// `‖A‖_F` (resp. `max(1, ‖A‖_F²)`).
const LYAP_TOL: f64 = 1e-13;
/// A pencil eigenvalue counts as lying on the stability boundary when its relative distance to it
/// is at most `BOUNDARY_TOL · 2n · ε · κ · ‖(S, T)‖_F` (see [`check_boundary`]).
const BOUNDARY_TOL: f64 = 10.0;
/// The stable deflating subspace is not a graph when `σ_min(U11) ≤ GRAPH_TOL · 2n · ε · σ_max(U11)`.
const GRAPH_TOL: f64 = 10.0;
/// At most this many Newton refinement steps.
const MAX_NEWTON: usize = 10;
/// No Newton step is tried once the relative residual is this small (a few roundoffs).
const NEWTON_DONE: f64 = 16.0 * f64::EPSILON;

/// A solution of [`care`] or [`dare`].
#[derive(Debug, Clone, PartialEq)]
pub struct RiccatiSolution {
    /// The (symmetric) stabilizing solution X.
    pub x: DMatrix<f64>,
    /// python-control's gain K (m×n): CARE `K = R⁻¹(BᵀX + Sᵀ)`, DARE
    /// `K = (R + BᵀXB)⁻¹(BᵀXA + Sᵀ)`; `A − B K` is the closed loop.
    pub gain: DMatrix<f64>,
    /// Relative Frobenius residual: `‖Res(X)‖_F` divided by the sum of the Frobenius norms of
    /// the terms of the equation (`2‖XA‖ + ‖(XB+S)K‖ + ‖Q‖` for the CARE,
    /// `‖AᵀXA‖ + ‖X‖ + ‖(AᵀXB+S)K‖ + ‖Q‖` for the DARE).
    pub residual_norm: f64,
    /// Whether every closed-loop pole is strictly stable as computed (Re < 0, resp. |z| < 1).
    /// `care`/`dare` already refuse problems whose structure shows that no stabilizing solution
    /// exists; `false` flags a numerically marginal problem. The LQR / Kalman wrappers refuse it.
    pub stabilizing: bool,
    /// Eigenvalues of `A − B K` (computed on the balanced closed loop).
    pub closed_loop_poles: Vec<C64>,
    /// Generalized eigenvalues `(α, β)`, `λ = α/β`, of the balanced, compressed 2n×2n pencil,
    /// as the QZ iteration found them (before reordering).
    pub pencil_eigenvalues: Vec<(C64, C64)>,
    /// The smallest ratio of an eigenvalue's distance to the stability boundary to the rounding
    /// tolerance of the decision rule (> 1 for every accepted problem; ∞ when no eigenvalue is
    /// within 1e-3 of the boundary). Eigenvalues accepted because they are images of a mode of
    /// `A − B R⁻¹Sᵀ` resolved off the boundary (e.g. a stable uncontrollable mode at −0.99999999)
    /// are not counted.
    pub boundary_margin: f64,
}

/// A linear-quadratic regulator in our sign convention.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    /// State feedback `u = F x` with `A + B F` stable: `F = −K` (python-control `lqr`/`dlqr`).
    pub f: DMatrix<f64>,
    /// The underlying Riccati solution (X is the cost matrix: cost `x₀ᵀ X x₀`).
    pub riccati: RiccatiSolution,
}

/// A steady-state Kalman filter (observer) in our sign convention.
#[derive(Debug, Clone, PartialEq)]
pub struct Kalman {
    /// Observer gain with `A + L C` stable: `L = −L_lqe` of python-control `lqe` / `dlqe`.
    pub l: DMatrix<f64>,
    /// Steady-state estimation error covariance (a-priori, one-step-predicted, in discrete time).
    pub p: DMatrix<f64>,
    /// The underlying (dual) Riccati solution: `x == p`, `gain == −lᵀ`, and the closed-loop
    /// poles are those of `A + L C`.
    pub riccati: RiccatiSolution,
}

/// Solves the continuous Lyapunov equation `A X + X Aᵀ + Q = 0` (python-control `lyap(A, Q)`,
/// scipy `solve_continuous_lyapunov(A, -Q)`) by Bartels–Stewart on the complex Schur form.
///
/// The solution is unique unless two eigenvalues of A have `λi + λj = 0`; a pair closer than
/// `1e-13 ‖A‖_F` is refused with [`Error::Singular`] (naming the pair, `rcond` = relative
/// distance). The result is real, and symmetric when Q is.
pub fn lyap(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    bartels_stewart(a, q, false)
}

/// Solves the discrete Lyapunov (Stein) equation `A X Aᵀ − X + Q = 0` (python-control
/// `dlyap(A, Q)`, scipy `solve_discrete_lyapunov(A, Q)`) by Bartels–Stewart on the complex
/// Schur form. Refused with [`Error::Singular`] when two eigenvalues have `λi λj ≈ 1`
/// (closer than `1e-13 max(1, ‖A‖_F²)`). Real, symmetric when Q is.
pub fn dlyap(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    bartels_stewart(a, q, true)
}

fn bartels_stewart(a: &DMatrix<f64>, q: &DMatrix<f64>, discrete: bool) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    if a.ncols() != n || q.shape() != (n, n) {
        return Err(Error::Dimension(format!(
            "Lyapunov equation: A is {}x{}, Q is {}x{} (both must be square of the same size)",
            n,
            a.ncols(),
            q.nrows(),
            q.ncols()
        )));
    }
    check_finite(a, "A of the Lyapunov equation")?;
    check_finite(q, "Q of the Lyapunov equation")?;
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    let (u, t, _) = ordered_schur(a, |_| false)?;
    // Diagonal of the column-j triangular system: α T_ii + β with (α, β) below.
    let coef = |j: usize| -> (C64, C64) {
        let tjj = t[(j, j)].conj();
        if discrete {
            (tjj, C64::new(-1.0, 0.0))
        } else {
            (C64::new(1.0, 0.0), tjj)
        }
    };
    let scale = if discrete { a.norm().powi(2).max(1.0) } else { a.norm() };
    let tol = LYAP_TOL * scale;
    let mut worst = (f64::INFINITY, 0, 0);
    for j in 0..n {
        let (al, be) = coef(j);
        for i in 0..n {
            let d = (al * t[(i, i)] + be).norm();
            if d < worst.0 {
                worst = (d, i, j);
            }
        }
    }
    if worst.0 <= tol {
        let (d, i, j) = worst;
        let (li, lj) = (t[(i, i)], t[(j, j)].conj());
        let what = if discrete {
            format!("discrete Lyapunov equation: eigenvalues {li:.6} and {lj:.6} of A give |λi λj − 1| = {d:.3e}")
        } else {
            format!("continuous Lyapunov equation: eigenvalues {li:.6} and {lj:.6} of A give |λi + λj| = {d:.3e}")
        };
        return Err(Error::Singular {
            what,
            rcond: d / scale.max(f64::MIN_POSITIVE),
        });
    }
    let qt = u.adjoint() * to_complex(q) * &u;
    let mut y = DMatrix::<C64>::zeros(n, n);
    for j in (0..n).rev() {
        let mut w = DVector::<C64>::zeros(n);
        for k in j + 1..n {
            w.axpy(t[(j, k)].conj(), &y.column(k), C64::new(1.0, 0.0));
        }
        let mut col = if discrete {
            -(qt.column(j) + &t * w)
        } else {
            -(qt.column(j) + w)
        };
        let (al, be) = coef(j);
        for i in (0..n).rev() {
            let mut s = col[i];
            for k in i + 1..n {
                s -= al * t[(i, k)] * col[k];
            }
            col[i] = s / (al * t[(i, i)] + be);
        }
        y.set_column(j, &col);
    }
    let x = (&u * y * u.adjoint()).map(|z| z.re);
    Ok(if is_symmetric(q) { sym(&x) } else { x })
}

/// Solves the continuous algebraic Riccati equation
/// `AᵀX + XA − (XB + S) R⁻¹ (BᵀX + Sᵀ) + Q = 0` for its stabilizing solution
/// (scipy `solve_continuous_are(A, B, Q, R, s=S)`, python-control `care`).
///
/// A is n×n, B n×m, Q n×n symmetric, R m×m symmetric positive definite, S n×m (or `None`).
/// Errors: [`Error::Dimension`], [`Error::NonFinite`], [`Error::Invalid`] (asymmetric Q or R),
/// [`Error::Singular`] (R not positive definite or ill-conditioned), [`Error::NotStabilizing`]
/// (an eigenvalue of the Hamiltonian pencil on the imaginary axis, named with its distance, or a
/// stable deflating subspace that is not a graph — an unstable uncontrollable mode; see the
/// module documentation for the rule). Method: SB02OD's extended pencil, balanced, compressed,
/// complex QZ, reordered.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: Option<&DMatrix<f64>>,
) -> Result<RiccatiSolution> {
    riccati(&Problem::new(a, b, q, r, s, ["A", "B", "Q", "R", "S"])?, false)
}

/// Solves the discrete algebraic Riccati equation
/// `AᵀXA − X − (AᵀXB + S)(R + BᵀXB)⁻¹(BᵀXA + Sᵀ) + Q = 0` for its stabilizing solution
/// (scipy `solve_discrete_are(A, B, Q, R, s=S)`, python-control `dare`). A may be singular.
///
/// Shapes and errors as for [`care`]; in addition `R + BᵀXB` must be positive definite
/// ([`Error::Singular`]), and an eigenvalue of the symplectic pencil on the unit circle gives
/// [`Error::NotStabilizing`] naming it (z = 1 and z = −1 alike: no transform of the pencil is
/// used; eigenvalues 0 and ∞ from a singular A are harmless).
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: Option<&DMatrix<f64>>,
) -> Result<RiccatiSolution> {
    riccati(&Problem::new(a, b, q, r, s, ["A", "B", "Q", "R", "S"])?, true)
}

/// Continuous-time LQR: minimizes `∫ xᵀQx + uᵀRu + 2xᵀN u dt` for `ẋ = Ax + Bu`, with
/// `u = F x`, `F = −R⁻¹(BᵀX + Nᵀ)` (python-control `lqr(A, B, Q, R, N)` returns `K = −F`).
/// `A + B F` is stable; [`Error::NotStabilizing`] otherwise. Arguments as for [`care`].
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    n: Option<&DMatrix<f64>>,
) -> Result<Lqr> {
    let riccati = stabilizing(care(a, b, q, r, n)?, "LQR", false)?;
    Ok(Lqr {
        f: -&riccati.gain,
        riccati,
    })
}

/// Discrete-time LQR: minimizes `Σ xᵀQx + uᵀRu + 2xᵀN u` for `x⁺ = Ax + Bu`, with `u = F x`,
/// `F = −(R + BᵀXB)⁻¹(BᵀXA + Nᵀ)` (python-control `dlqr(A, B, Q, R, N)` returns `K = −F`).
/// `A + B F` is stable (spectral radius < 1); [`Error::NotStabilizing`] otherwise. Arguments
/// as for [`dare`].
pub fn dlqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    n: Option<&DMatrix<f64>>,
) -> Result<Lqr> {
    let riccati = stabilizing(dare(a, b, q, r, n)?, "discrete LQR", true)?;
    Ok(Lqr {
        f: -&riccati.gain,
        riccati,
    })
}

/// Continuous steady-state Kalman filter for `ẋ = Ax + Bu + w`, `y = Cx + Du + v` with
/// `E[w wᵀ] = Qn δ`, `E[v vᵀ] = Rn δ`, `E[w vᵀ] = Nn δ` (process noise directly on the state,
/// G = I). Estimator `x̂' = A x̂ + B u − L (y − C x̂ − D u)`, so the error obeys
/// `ė = (A + L C) e + w + L v`, with `L = −(P Cᵀ + Nn) Rn⁻¹` and P the stabilizing solution of
/// the dual CARE `A P + P Aᵀ − (P Cᵀ + Nn) Rn⁻¹ (C P + Nnᵀ) + Qn = 0`.
///
/// python-control `lqe(A, I, C, Qn, Rn)` returns `−L` (its estimator adds `+L(y − ŷ)`); it has
/// no cross term. C is p×n, Qn n×n, Rn p×p positive definite, Nn n×p. `A + L C` is stable;
/// [`Error::NotStabilizing`] otherwise (e.g. an unstable mode unobservable from C).
pub fn kalman(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    qn: &DMatrix<f64>,
    rn: &DMatrix<f64>,
    nn: Option<&DMatrix<f64>>,
) -> Result<Kalman> {
    let p = Problem::new(
        &a.transpose(),
        &c.transpose(),
        qn,
        rn,
        nn,
        ["Aᵀ", "Cᵀ", "Qn", "Rn", "Nn"],
    )?;
    kalman_from(stabilizing(riccati(&p, false)?, "Kalman filter", false)?)
}

/// Discrete steady-state Kalman filter, *predictor* form, for `x⁺ = Ax + Bu + w`,
/// `y = Cx + Du + v` with `E[w wᵀ] = Qn`, `E[v vᵀ] = Rn`, `E[w vᵀ] = Nn` (G = I).
/// Estimator `x̂(k+1) = A x̂ + B u − L (y − C x̂ − D u)`, error `e⁺ = (A + L C) e + w + L v`, with
/// `L = −(A P Cᵀ + Nn)(C P Cᵀ + Rn)⁻¹` and P the a-priori (one-step-predicted) error covariance,
/// the stabilizing solution of `A P Aᵀ − P − (A P Cᵀ + Nn)(C P Cᵀ + Rn)⁻¹(C P Aᵀ + Nnᵀ) + Qn = 0`.
///
/// python-control `dlqe(A, I, C, Qn, Rn)` returns the same predictor gain with the opposite
/// sign, `−L` (no cross term there). Shapes as for [`kalman`]; `A + L C` has spectral radius
/// < 1, [`Error::NotStabilizing`] otherwise.
pub fn dkalman(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    qn: &DMatrix<f64>,
    rn: &DMatrix<f64>,
    nn: Option<&DMatrix<f64>>,
) -> Result<Kalman> {
    let p = Problem::new(
        &a.transpose(),
        &c.transpose(),
        qn,
        rn,
        nn,
        ["Aᵀ", "Cᵀ", "Qn", "Rn", "Nn"],
    )?;
    kalman_from(stabilizing(riccati(&p, true)?, "discrete Kalman filter", true)?)
}

fn kalman_from(riccati: RiccatiSolution) -> Result<Kalman> {
    Ok(Kalman {
        l: -riccati.gain.transpose(),
        p: riccati.x.clone(),
        riccati,
    })
}

fn stabilizing(sol: RiccatiSolution, what: &str, discrete: bool) -> Result<RiccatiSolution> {
    if sol.stabilizing {
        return Ok(sol);
    }
    let margin = |z: &C64| if discrete { z.norm() } else { z.re };
    let worst = sol
        .closed_loop_poles
        .iter()
        .max_by(|x, y| margin(x).total_cmp(&margin(y)))
        .copied();
    Err(Error::NotStabilizing(format!(
        "{what}: the Riccati solution leaves a closed-loop pole at {:.6} (numerically marginal problem)",
        worst.unwrap_or_default()
    )))
}

/// Checked, symmetrized data of a Riccati equation (no inverse of R is formed).
struct Problem {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    s: DMatrix<f64>,
    r_name: &'static str,
}

impl Problem {
    fn new(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        s: Option<&DMatrix<f64>>,
        names: [&'static str; 5],
    ) -> Result<Self> {
        let (n, m) = b.shape();
        let zero = DMatrix::zeros(n, m);
        let s = s.unwrap_or(&zero);
        let expect = [(a, n, n), (b, n, m), (q, n, n), (r, m, m), (s, n, m)];
        if expect.iter().any(|(x, r, c)| x.shape() != (*r, *c)) {
            let got: Vec<String> = expect
                .iter()
                .zip(names)
                .map(|((x, _, _), name)| format!("{name} {}x{}", x.nrows(), x.ncols()))
                .collect();
            return Err(Error::Dimension(format!(
                "Riccati equation with n = {n}, m = {m} needs {} n×n, {} n×m, {} n×n, {} m×m, {} n×m; got {}",
                names[0],
                names[1],
                names[2],
                names[3],
                names[4],
                got.join(", ")
            )));
        }
        for ((x, _, _), name) in expect.iter().zip(names) {
            check_finite(x, name)?;
        }
        for (x, name) in [(q, names[2]), (r, names[3])] {
            if !is_symmetric(x) {
                return Err(Error::Invalid(format!("{name} must be symmetric")));
            }
        }
        let r = sym(r);
        check_pd(&r, names[3])?;
        Ok(Problem {
            a: a.clone(),
            b: b.clone(),
            q: sym(q),
            r,
            s: s.clone(),
            r_name: names[3],
        })
    }

    /// The same equation in the coordinates `x = Dx x'`, `u = Du u'`: `A' = Dx⁻¹ A Dx`,
    /// `B' = Dx⁻¹ B Du`, `Q' = Dx Q Dx`, `R' = Du R Du`, `S' = Dx S Du`; its solution is
    /// `X' = Dx X Dx` and its gain `K' = Du⁻¹ K Dx`.
    fn scaled(&self, dx: &[f64], du: &[f64]) -> Problem {
        let (n, m) = self.b.shape();
        Problem {
            a: DMatrix::from_fn(n, n, |i, j| self.a[(i, j)] * dx[j] / dx[i]),
            b: DMatrix::from_fn(n, m, |i, j| self.b[(i, j)] * du[j] / dx[i]),
            q: DMatrix::from_fn(n, n, |i, j| self.q[(i, j)] * dx[i] * dx[j]),
            r: DMatrix::from_fn(m, m, |i, j| self.r[(i, j)] * du[i] * du[j]),
            s: DMatrix::from_fn(n, m, |i, j| self.s[(i, j)] * dx[i] * du[j]),
            r_name: self.r_name,
        }
    }

    /// Residual, relative residual and gain K at X (continuous or discrete equation).
    fn residual(&self, x: &DMatrix<f64>, discrete: bool) -> Result<(DMatrix<f64>, f64, DMatrix<f64>)> {
        let (a, b, q, s) = (&self.a, &self.b, &self.q, &self.s);
        let (res, scale, k) = if discrete {
            let xa = x * a;
            let m = b.transpose() * &xa + s.transpose(); // BᵀXA + Sᵀ
            let rr = sym(&(&self.r + b.transpose() * x * b));
            let k = match rr.clone().cholesky() {
                Some(ch) if m.nrows() > 0 => ch.solve(&m),
                Some(_) => m.clone(),
                None => {
                    return Err(Error::Singular {
                        what: format!("{} + BᵀXB (must be positive definite)", self.r_name),
                        rcond: rcond(&rr),
                    })
                }
            };
            let atxa = a.transpose() * &xa;
            let term = m.transpose() * &k;
            let scale = atxa.norm() + x.norm() + term.norm() + q.norm();
            (&atxa - x - &term + q, scale, k)
        } else {
            let xa = x * a;
            let m = b.transpose() * x + s.transpose(); // BᵀX + Sᵀ
            let k = solve(&self.r, &m, self.r_name)?;
            let term = m.transpose() * &k;
            let scale = 2.0 * xa.norm() + term.norm() + q.norm();
            (xa.transpose() + &xa - &term + q, scale, k)
        };
        let res = sym(&res);
        let rel = if scale > 0.0 { res.norm() / scale } else { res.norm() };
        Ok((res, rel, k))
    }

    /// The extended (2n+m)-pencil `H − λJ` with R, S and B in it (rows/columns x, μ, u):
    /// continuous `H = [A 0 B; −Q −Aᵀ −S; Sᵀ Bᵀ R]`, `J = diag(I, I, 0)`;
    /// discrete `H = [A 0 B; −Q I −S; Sᵀ 0 R]`, `J = [I 0 0; 0 Aᵀ 0; 0 −Bᵀ 0]`.
    fn extended_pencil(&self, discrete: bool) -> (DMatrix<f64>, DMatrix<f64>) {
        let (n, m) = self.b.shape();
        let k = 2 * n + m;
        let mut h = DMatrix::zeros(k, k);
        let mut j = DMatrix::zeros(k, k);
        let eye = DMatrix::<f64>::identity(n, n);
        h.view_mut((0, 0), (n, n)).copy_from(&self.a);
        h.view_mut((0, 2 * n), (n, m)).copy_from(&self.b);
        h.view_mut((n, 0), (n, n)).copy_from(&-&self.q);
        h.view_mut((n, 2 * n), (n, m)).copy_from(&-&self.s);
        h.view_mut((2 * n, 0), (m, n)).copy_from(&self.s.transpose());
        h.view_mut((2 * n, 2 * n), (m, m)).copy_from(&self.r);
        j.view_mut((0, 0), (n, n)).copy_from(&eye);
        if discrete {
            h.view_mut((n, n), (n, n)).copy_from(&eye);
            j.view_mut((n, n), (n, n)).copy_from(&self.a.transpose());
            j.view_mut((2 * n, n), (m, n)).copy_from(&-self.b.transpose());
        } else {
            h.view_mut((n, n), (n, n)).copy_from(&-self.a.transpose());
            h.view_mut((2 * n, n), (m, n)).copy_from(&self.b.transpose());
            j.view_mut((n, n), (n, n)).copy_from(&eye);
        }
        (h, j)
    }
}

/// Diagonal scaling `d` (powers of 2) that balances the off-diagonal 1-norms of the rows and
/// columns of `D⁻¹ M D` (Osborne's iteration, as in Parlett & Reinsch / LAPACK `xGEBAL`
/// without permutation; written here).
fn osborne(m: &DMatrix<f64>) -> Vec<f64> {
    let k = m.nrows();
    let mut mm = m.clone();
    mm.fill_diagonal(0.0);
    let mut d = vec![1.0f64; k];
    for _ in 0..100 {
        let mut changed = false;
        for (i, di) in d.iter_mut().enumerate() {
            let c: f64 = mm.column(i).iter().sum();
            let r: f64 = mm.row(i).iter().sum();
            if c == 0.0 || r == 0.0 || !(c.is_finite() && r.is_finite()) {
                continue;
            }
            let e = (0.5 * (r / c).log2()).round();
            if e == 0.0 {
                continue;
            }
            let f = e.exp2();
            if c * f + r / f < 0.95 * (c + r) {
                *di *= f;
                mm.column_mut(i).scale_mut(f);
                mm.row_mut(i).scale_mut(1.0 / f);
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    d
}

/// Symplectic-structure-preserving balancing of the extended pencil (after Benner,
/// "Symplectic balancing of Hamiltonian matrices", SIAM J. Sci. Comput. 2001, and scipy's
/// `solve_*_are(balanced=True)`): Osborne's balancing of `|H| + |J|` (diagonal removed), then
/// forced into the form `D = diag(Dx, Dx⁻¹, Du)` by taking `Dx = 2^round((log₂ d_x − log₂ d_μ)/2)`.
/// Returns `(Dx, Du)`.
fn balancing(h: &DMatrix<f64>, j: &DMatrix<f64>, n: usize) -> (Vec<f64>, Vec<f64>) {
    let d = osborne(&(h.abs() + j.abs()));
    let dx = (0..n)
        .map(|i| (0.5 * (d[i].log2() - d[n + i].log2())).round().exp2())
        .collect();
    (dx, d[2 * n..].to_vec())
}

fn riccati(p: &Problem, discrete: bool) -> Result<RiccatiSolution> {
    let (n, m) = p.b.shape();
    if n == 0 {
        return Ok(RiccatiSolution {
            x: DMatrix::zeros(0, 0),
            gain: DMatrix::zeros(m, 0),
            residual_norm: 0.0,
            stabilizing: true,
            closed_loop_poles: Vec::new(),
            pencil_eigenvalues: Vec::new(),
            boundary_margin: f64::INFINITY,
        });
    }
    let (h, j) = p.extended_pencil(discrete);
    let (dx, du) = balancing(&h, &j, n);
    let ps = p.scaled(&dx, &du);
    // D⁻¹ (H, J) D with D = diag(Dx, Dx⁻¹, Du).
    let dfull: Vec<f64> = dx
        .iter()
        .copied()
        .chain(dx.iter().map(|v| 1.0 / v))
        .chain(du.iter().copied())
        .collect();
    let k = 2 * n + m;
    let hs = DMatrix::from_fn(k, k, |r, c| h[(r, c)] * dfull[c] / dfull[r]);
    let js = DMatrix::from_fn(k, k, |r, c| j[(r, c)] * dfull[c] / dfull[r]);
    // Compress to 2n×2n: W = the last m columns [B; −S; R] = Q [R_w; 0]; the last 2n rows of
    // Qᵀ (H, J), columns (x, μ), are the pencil restricted to the constraint rows orthogonal to W.
    let (h2, j2) = if m == 0 {
        (hs, js)
    } else {
        let w = hs.columns(2 * n, m).into_owned();
        let qr = w.qr();
        let mut hh = hs.columns(0, 2 * n).into_owned();
        let mut jj = js.columns(0, 2 * n).into_owned();
        qr.q_tr_mul(&mut hh);
        qr.q_tr_mul(&mut jj);
        (hh.rows(m, 2 * n).into_owned(), jj.rows(m, 2 * n).into_owned())
    };
    let mut g = qz::qz(&h2, &j2)?;
    let (pencil_eigenvalues, boundary_margin) = check_boundary(&g, &ps, discrete)?;
    let stable = |a: C64, b: C64| {
        if discrete {
            a.norm() < b.norm()
        } else {
            (a * b.conj()).re < 0.0
        }
    };
    let (what, inside) = pencil_words(discrete);
    let count = g.reorder(stable);
    if count != n {
        return Err(Error::NotStabilizing(format!(
            "the {what} has {count} eigenvalues {inside}, a stabilizing solution needs exactly {n}"
        )));
    }
    let u11 = g.z.view((0, 0), (n, n)).into_owned();
    let u21 = g.z.view((n, 0), (n, n)).into_owned();
    let sv = singular_values_c(&u11).unwrap_or_else(|| vec![f64::NAN]);
    let (smax, smin) = (sv[0], sv[sv.len() - 1]);
    let graph_tol = GRAPH_TOL * (2 * n) as f64 * f64::EPSILON;
    if smin.is_nan() || smin <= graph_tol * smax {
        return Err(Error::NotStabilizing(format!(
            "the stable deflating subspace [U11; U21] of the {what} is not a graph: U11 has \
             smallest singular value {smin:.2e} (largest {smax:.2e}, tolerance {:.1e}): an unstable \
             or marginal mode that is uncontrollable (Kalman filter: unobservable)",
            graph_tol * smax
        )));
    }
    // X' = U21 U11⁻¹ from the linear system U11ᵀ X'ᵀ = U21ᵀ (no inverse formed).
    let xt = u11.transpose().lu().solve(&u21.transpose()).ok_or(Error::Singular {
        what: "U11 of the stable deflating subspace".into(),
        rcond: smin / smax,
    })?;
    let x0 = sym(&xt.transpose().map(|z| z.re));
    // Newton refinement of X' in the balanced coordinates while the residual decreases.
    let mut xs = x0;
    let (mut res, mut rel, mut ks) = ps.residual(&xs, discrete)?;
    for _ in 0..MAX_NEWTON {
        if rel <= NEWTON_DONE {
            break;
        }
        let ak_t = (&ps.a - &ps.b * &ks).transpose();
        let delta = match if discrete {
            dlyap(&ak_t, &res)
        } else {
            lyap(&ak_t, &res)
        } {
            Ok(d) => d,
            Err(_) => break,
        };
        let x1 = sym(&(&xs + delta));
        let Ok((res1, rel1, k1)) = ps.residual(&x1, discrete) else {
            break;
        };
        if rel1.is_nan() || rel1 >= rel {
            break;
        }
        (xs, res, rel, ks) = (x1, res1, rel1, k1);
    }
    // Back to the original coordinates: X = Dx⁻¹ X' Dx⁻¹.
    let x = sym(&DMatrix::from_fn(n, n, |i, j| xs[(i, j)] / (dx[i] * dx[j])));
    let (_, rel, k) = p.residual(&x, discrete)?;
    // Closed-loop poles from the balanced closed loop Dx⁻¹ (A − B K) Dx.
    let kb = DMatrix::from_fn(m, n, |i, j| k[(i, j)] * dx[j] / du[i]);
    let closed_loop_poles = eigvals(&(&ps.a - &ps.b * &kb))?;
    let stabilizing = closed_loop_poles
        .iter()
        .all(|z| if discrete { z.norm() < 1.0 } else { z.re < 0.0 });
    Ok(RiccatiSolution {
        x,
        gain: k,
        residual_norm: rel,
        stabilizing,
        closed_loop_poles,
        pencil_eigenvalues,
        boundary_margin,
    })
}

fn pencil_words(discrete: bool) -> (&'static str, &'static str) {
    if discrete {
        ("symplectic pencil", "inside the unit circle")
    } else {
        ("Hamiltonian pencil", "in the open left half-plane")
    }
}

/// Scale-free distance of `λ = α/β` to the stability boundary: `||α| − |β|| / √(2(|α|² + |β|²))`
/// (unit circle; the chordal distance to `λ/|λ|`) or `|Re(α β̄)| / (max(|α|, |β|) |β|)`
/// (imaginary axis: `|Re λ|` for `|λ| ≤ 1`, `|Re λ| / |λ|` beyond, for a pair normalized to
/// `‖S‖ = ‖T‖`).
fn boundary_distance(a: C64, b: C64, discrete: bool) -> f64 {
    if discrete {
        let size = a.norm_sqr() + b.norm_sqr();
        (a.norm() - b.norm()).abs() / (2.0 * size).sqrt()
    } else if b.norm() == 0.0 {
        0.0
    } else {
        // |Re λ| for |λ| ≤ 1, |Re λ| / |λ| beyond: ∞ is no boundary point when R is definite.
        (a * b.conj()).re.abs() / (a.norm().max(b.norm()) * b.norm())
    }
}

/// Chordal distance between `α₁/β₁` and `α₂/β₂`.
fn chordal(a1: C64, b1: C64, a2: C64, b2: C64) -> f64 {
    (a1 * b2 - a2 * b1).norm() / ((a1.norm_sqr() + b1.norm_sqr()).sqrt() * (a2.norm_sqr() + b2.norm_sqr()).sqrt())
}

/// For every diagonal entry of a generalized Schur form closer to the boundary than 1e-3:
/// `(index, distance, tolerance, κ)` with tolerance `BOUNDARY_TOL · dim · ε · κ · ‖(S, T)‖_F`.
/// In continuous time the pair is first normalized to `‖S‖_F = ‖T‖_F` (a positive scaling of λ,
/// which keeps the half-planes).
fn near_boundary(g: &qz::GeneralizedSchur, discrete: bool) -> Vec<(usize, f64, f64, f64)> {
    let mut gn;
    let g = if discrete {
        g
    } else {
        gn = g.clone();
        let (ns, nt) = (gn.s.norm(), gn.t.norm());
        if ns > 0.0 && nt > 0.0 {
            gn.s /= C64::new(ns, 0.0);
            gn.t /= C64::new(nt, 0.0);
        }
        &gn
    };
    let norm = (g.s.norm_squared() + g.t.norm_squared()).sqrt();
    let dim = g.dim() as f64;
    g.alpha_beta()
        .iter()
        .enumerate()
        .filter_map(|(i, &(a, b))| {
            let d = boundary_distance(a, b, discrete);
            (d <= 1e-3).then(|| {
                let kappa = g.condition(i);
                (i, d, BOUNDARY_TOL * dim * f64::EPSILON * kappa * norm, kappa)
            })
        })
        .collect()
}

/// The decision rule (see the module documentation): an eigenvalue of the pencil within its
/// rounding tolerance of the boundary means no stabilizing solution, unless it is the image of a
/// mode of `Ā = A − B R⁻¹Sᵀ` (or of its partner `1/λ̄`, resp. `−λ̄`) that is itself resolved off
/// the boundary — an uncontrollable or unweighted mode close to, but not on, the boundary.
/// Returns the eigenvalues (α, β) and the smallest ratio `distance / tolerance` over the
/// eigenvalues that are not so explained.
fn check_boundary(g: &qz::GeneralizedSchur, p: &Problem, discrete: bool) -> Result<(Vec<(C64, C64)>, f64)> {
    let ab = g.alpha_beta();
    let (what, _) = pencil_words(discrete);
    if let Some(i) = ab.iter().position(|(a, b)| a.norm_sqr() + b.norm_sqr() == 0.0) {
        return Err(Error::NotStabilizing(format!(
            "the {what} is singular (α = β = 0 at position {i}): the data do not define a Riccati equation"
        )));
    }
    let near = near_boundary(g, discrete);
    let mut margin = f64::INFINITY;
    // Modes of Ā, computed only when needed: (α, β, distance, tolerance).
    let mut modes: Option<Vec<(C64, C64, f64, f64)>> = None;
    for (i, d, tol, kappa) in near {
        let (a, b) = ab[i];
        if d > tol {
            margin = margin.min(d / tol);
            continue;
        }
        if modes.is_none() {
            let abar = match solve(&p.r, &p.s.transpose(), p.r_name) {
                Ok(rs) => &p.a - &p.b * rs,
                Err(_) => p.a.clone(),
            };
            let na = abar.nrows();
            let ga = qz::qz(&abar, &DMatrix::identity(na, na))?;
            let ab_a = ga.alpha_beta();
            let mut list: Vec<(C64, C64, f64, f64)> = ab_a
                .iter()
                .map(|&(x, y)| (x, y, boundary_distance(x, y, discrete), 0.0))
                .collect();
            for (j, dj, tj, _) in near_boundary(&ga, discrete) {
                list[j].2 = dj;
                list[j].3 = tj;
            }
            modes = Some(list);
        }
        // The partner of λ under the pencil's symmetry: 1/λ̄ (β̄/ᾱ), resp. −λ̄.
        let (pa, pb) = if discrete {
            (b.conj(), a.conj())
        } else {
            (-a.conj(), b.conj())
        };
        let nearest = modes.as_ref().and_then(|list| {
            list.iter()
                .map(|&(x, y, dx, tx)| (chordal(a, b, x, y).min(chordal(pa, pb, x, y)), x / y, dx, tx))
                .min_by(|u, v| u.0.total_cmp(&v.0))
        });
        if let Some((dist, _, dx, tx)) = nearest {
            if dist <= tol && dx > tx {
                continue; // a mode of Ā resolved off the boundary
            }
        }
        let lam = a / b;
        let mode = match nearest {
            Some((dist, mu, dx, _)) if dist <= tol => {
                format!("; Ā = A − B R⁻¹Sᵀ has the mode {mu:.6} there (relative distance {dx:.1e} to the boundary)")
            }
            _ => String::new(),
        };
        let msg = if discrete {
            format!(
                "the {what} has eigenvalue {lam:.6} on the unit circle (| |λ|−1 | = {:.1e}, relative distance \
                 {d:.1e} within the rounding tolerance {tol:.1e} of an eigenvalue with condition {kappa:.1e}{mode}): \
                 a mode on the unit circle that is unweighted or uncontrollable (Kalman filter: undisturbed or \
                 unobservable)",
                (lam.norm() - 1.0).abs()
            )
        } else if b.norm() <= f64::EPSILON * a.norm() {
            format!(
                "the {what} has an infinite eigenvalue (|β/α| = {:.1e}): R is numerically singular",
                b.norm() / a.norm()
            )
        } else {
            format!(
                "the {what} has eigenvalue {lam:.6} on the imaginary axis (|Re λ| = {:.1e}, relative distance \
                 {d:.1e} within the rounding tolerance {tol:.1e} of an eigenvalue with condition {kappa:.1e}{mode}): \
                 a mode on the imaginary axis that is unweighted or uncontrollable (Kalman filter: undisturbed or \
                 unobservable)",
                lam.re.abs()
            )
        };
        return Err(Error::NotStabilizing(msg));
    }
    Ok((ab, margin))
}

fn is_symmetric(m: &DMatrix<f64>) -> bool {
    (m - m.transpose()).norm() <= SYM_TOL * m.norm()
}

fn sym(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

fn check_pd(r: &DMatrix<f64>, name: &str) -> Result<()> {
    let rc = rcond(r);
    if r.nrows() > 0 && (r.clone().cholesky().is_none() || rc.is_nan() || rc < RCOND_MIN) {
        return Err(Error::Singular {
            what: format!("{name} (must be positive definite)"),
            rcond: rc,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rand_mat(rng: &mut ChaCha8Rng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0))
    }

    /// Random symmetric positive definite weights `[Q S; Sᵀ R] = WᵀW + 0.1 I`.
    fn weights(rng: &mut ChaCha8Rng, n: usize, m: usize) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let w = rand_mat(rng, n + m, n + m);
        let big = w.transpose() * w + DMatrix::identity(n + m, n + m) * 0.1;
        let q = big.view((0, 0), (n, n)).into_owned();
        let s = big.view((0, n), (n, m)).into_owned();
        let r = big.view((n, n), (m, m)).into_owned();
        (q, r, s)
    }

    fn spectral_abscissa(a: &DMatrix<f64>) -> f64 {
        eigvals(a)
            .unwrap()
            .iter()
            .map(|z| z.re)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    fn spectral_radius(a: &DMatrix<f64>) -> f64 {
        eigvals(a).unwrap().iter().map(|z| z.norm()).fold(0.0, f64::max)
    }

    fn rel(x: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
        (x - y).norm() / y.norm().max(f64::MIN_POSITIVE)
    }

    #[test]
    fn lyap_residuals_random() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut worst = 0.0f64;
        for n in 1..=20 {
            let a0 = rand_mat(&mut rng, n, n);
            let a = &a0 - DMatrix::identity(n, n) * (spectral_abscissa(&a0) + 0.5);
            let c = rand_mat(&mut rng, n, n);
            let q = c.transpose() * c;
            let x = lyap(&a, &q).unwrap();
            let res = (&a * &x + &x * a.transpose() + &q).norm() / (2.0 * (&a * &x).norm() + q.norm());
            worst = worst.max(res);
            assert!(res < 1e-13, "n = {n}: relative residual {res:e}");
            assert_eq!(x, x.transpose());
            // A nonsymmetric Q works too (unstable A: only λi + λj ≠ 0 is needed).
            let qn = rand_mat(&mut rng, n, n);
            let xn = lyap(&a0, &qn).unwrap();
            let res = (&a0 * &xn + &xn * a0.transpose() + &qn).norm() / qn.norm();
            assert!(res < 1e-8, "n = {n}: nonsymmetric relative residual {res:e}");
        }
        eprintln!("lyap worst relative residual {worst:e}");
    }

    #[test]
    fn dlyap_residuals_random() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for n in 1..=20 {
            let a0 = rand_mat(&mut rng, n, n);
            let a = &a0 * (0.95 / spectral_radius(&a0));
            let c = rand_mat(&mut rng, n, n);
            let q = c.transpose() * c;
            let x = dlyap(&a, &q).unwrap();
            let res = (&a * &x * a.transpose() - &x + &q).norm() / (x.norm() + q.norm());
            assert!(res < 1e-13, "n = {n}: relative residual {res:e}");
            assert!(x.clone().cholesky().is_some(), "n = {n}: X not positive definite");
        }
    }

    #[test]
    fn lyap_singular_names_the_pair() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 3.0, 0.0, -1.0]);
        let err = lyap(&a, &DMatrix::identity(2, 2)).unwrap_err();
        assert!(
            matches!(&err, Error::Singular { what, rcond } if what.contains("λi + λj") && *rcond < 1e-13),
            "{err}"
        );
        let d = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 0.0, 0.5]);
        let err = dlyap(&d, &DMatrix::identity(2, 2)).unwrap_err();
        assert!(
            matches!(&err, Error::Singular { what, .. } if what.contains("λi λj − 1")),
            "{err}"
        );
    }

    /// The solver's reported residual, the residual and gain recomputed here from X by the
    /// textbook formulas (so a wrong residual routine cannot hide a wrong X), stability and
    /// symmetry.
    #[allow(clippy::too_many_arguments)]
    fn check_solution(
        sol: &RiccatiSolution,
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        s: Option<&DMatrix<f64>>,
        discrete: bool,
        tol: f64,
    ) {
        assert!(sol.residual_norm < tol, "relative residual {:e}", sol.residual_norm);
        let x = &sol.x;
        let s = s.cloned().unwrap_or_else(|| DMatrix::zeros(a.nrows(), b.ncols()));
        let (res, scale, gain) = if discrete {
            let g = (r + b.transpose() * x * b).try_inverse().unwrap() * (b.transpose() * x * a + s.transpose());
            let cross = (a.transpose() * x * b + &s) * &g;
            let res = a.transpose() * x * a - x - &cross + q;
            let scale = (a.transpose() * x * a).norm() + x.norm() + cross.norm() + q.norm();
            (res, scale, g)
        } else {
            let g = r.clone().try_inverse().unwrap() * (b.transpose() * x + s.transpose());
            let cross = (x * b + &s) * &g;
            let res = a.transpose() * x + x * a - &cross + q;
            let scale = 2.0 * (x * a).norm() + cross.norm() + q.norm();
            (res, scale, g)
        };
        let rel = res.norm() / scale;
        assert!(rel < tol, "recomputed relative residual {rel:e}");
        let gerr = (&gain - &sol.gain).norm() / gain.norm().max(1e-300);
        assert!(gerr < 1e-9, "gain differs from its formula by {gerr:e}");
        assert!(sol.stabilizing);
        let cl = a - b * &sol.gain;
        if discrete {
            assert!(spectral_radius(&cl) < 1.0);
        } else {
            assert!(spectral_abscissa(&cl) < 0.0);
        }
        assert_eq!(sol.x, sol.x.transpose());
    }

    #[test]
    fn care_random_residual_and_stabilizing() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut worst = 0.0f64;
        for n in 1..=20 {
            for m in 1..=3 {
                let a = rand_mat(&mut rng, n, n) * 2.0;
                let b = rand_mat(&mut rng, n, m);
                let (q, r, s) = weights(&mut rng, n, m);
                for s in [None, Some(&s)] {
                    let sol = care(&a, &b, &q, &r, s).unwrap();
                    check_solution(&sol, &a, &b, &q, &r, s, false, 5e-12);
                    worst = worst.max(sol.residual_norm);
                }
            }
        }
        eprintln!("care worst relative residual {worst:e}");
    }

    #[test]
    fn dare_random_residual_and_stabilizing() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut worst = 0.0f64;
        for n in 1..=20 {
            for m in 1..=3 {
                let a0 = rand_mat(&mut rng, n, n);
                let a = &a0 * (1.3 / spectral_radius(&a0));
                let b = rand_mat(&mut rng, n, m);
                let (q, r, s) = weights(&mut rng, n, m);
                for s in [None, Some(&s)] {
                    let sol = dare(&a, &b, &q, &r, s).unwrap();
                    check_solution(&sol, &a, &b, &q, &r, s, true, 1e-12);
                    worst = worst.max(sol.residual_norm);
                }
            }
        }
        eprintln!("dare worst relative residual {worst:e}");
    }

    #[test]
    fn scalar_closed_forms() {
        let (a, b, q, r) = (1.5f64, 2.0f64, 3.0f64, 0.5f64);
        let m = |v: f64| DMatrix::from_element(1, 1, v);
        // CARE: 2 a x − b² x² / r + q = 0, positive root.
        let xc = (a * r + (a * a * r * r + b * b * q * r).sqrt()) / (b * b);
        let sol = care(&m(a), &m(b), &m(q), &m(r), None).unwrap();
        assert!((sol.x[(0, 0)] - xc).abs() < 1e-14 * xc);
        // DARE: a² x − x − a² b² x² / (r + b² x) + q = 0 ⇔ b² x² + (r − a² r − q b²) x − q r = 0.
        let (qa, qb, qc) = (b * b, r - a * a * r - q * b * b, -q * r);
        let xd = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        let sol = dare(&m(a), &m(b), &m(q), &m(r), None).unwrap();
        assert!((sol.x[(0, 0)] - xd).abs() < 1e-14 * xd);
        assert!((sol.gain[(0, 0)] - a * b * xd / (r + b * b * xd)).abs() < 1e-14);
    }

    #[test]
    fn dare_with_singular_a() {
        // Deadbeat-like shift matrix (all eigenvalues 0) and a zero column: A is singular.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 6;
        let mut a = DMatrix::from_fn(n, n, |i, j| if j == i + 1 { 1.0 } else { 0.0 });
        let b = rand_mat(&mut rng, n, 2);
        let (q, r, _) = weights(&mut rng, n, 2);
        let sol = dare(&a, &b, &q, &r, None).unwrap();
        check_solution(&sol, &a, &b, &q, &r, None, true, 1e-13);
        a.set_column(0, &DVector::zeros(n));
        a[(2, 3)] = 1.7;
        a[(4, 1)] = -0.9;
        let sol = dare(&a, &b, &q, &r, None).unwrap();
        check_solution(&sol, &a, &b, &q, &r, None, true, 1e-13);
        // A = 0: X = Q exactly.
        let z = DMatrix::zeros(n, n);
        let sol = dare(&z, &b, &q, &r, None).unwrap();
        assert!(rel(&sol.x, &q) < 1e-14);
    }

    #[test]
    fn no_stabilizing_solution() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]); // unstable mode at s = 1 uncontrollable
        let i2 = DMatrix::identity(2, 2);
        let r = DMatrix::identity(1, 1);
        assert!(matches!(care(&a, &b, &i2, &r, None), Err(Error::NotStabilizing(_))));
        assert!(matches!(lqr(&a, &b, &i2, &r, None), Err(Error::NotStabilizing(_))));
        // Integrator with zero weight: Hamiltonian eigenvalues at 0.
        let z = DMatrix::zeros(1, 1);
        let one = DMatrix::identity(1, 1);
        let err = care(&z, &one, &z, &one, None).unwrap_err();
        assert!(
            matches!(&err, Error::NotStabilizing(m) if m.contains("imaginary axis")),
            "{err}"
        );
        // Discrete: uncontrollable mode at z = 2, and one at z = 1 (on the unit circle).
        for pole in [2.0, 1.0, -1.0] {
            let ad = DMatrix::from_row_slice(2, 2, &[pole, 0.0, 0.0, 0.5]);
            let err = dare(&ad, &b, &i2, &r, None).unwrap_err();
            assert!(matches!(err, Error::NotStabilizing(_)), "pole {pole}: {err}");
            assert!(matches!(dlqr(&ad, &b, &i2, &r, None), Err(Error::NotStabilizing(_))));
        }
        // Kalman: unstable mode unobservable from C.
        let c = DMatrix::from_row_slice(1, 2, &[0.0, 1.0]);
        assert!(matches!(kalman(&a, &c, &i2, &r, None), Err(Error::NotStabilizing(_))));
        let ad = DMatrix::from_row_slice(2, 2, &[1.2, 0.0, 0.0, 0.5]);
        assert!(matches!(dkalman(&ad, &c, &i2, &r, None), Err(Error::NotStabilizing(_))));
    }

    #[test]
    fn bad_input_is_refused() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, -0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::identity(1, 1);
        let dim = |e: Result<RiccatiSolution>| matches!(e, Err(Error::Dimension(_)));
        assert!(dim(care(&a, &b, &DMatrix::identity(3, 3), &r, None)));
        assert!(dim(dare(&a, &b, &q, &DMatrix::identity(2, 2), None)));
        assert!(dim(care(&a, &b, &q, &r, Some(&DMatrix::zeros(1, 2)))));
        assert!(dim(care(&DMatrix::zeros(2, 3), &b, &q, &r, None)));
        assert!(matches!(lyap(&a, &DMatrix::identity(3, 3)), Err(Error::Dimension(_))));
        assert!(matches!(dlyap(&DMatrix::zeros(2, 3), &q), Err(Error::Dimension(_))));
        assert!(matches!(
            kalman(&a, &DMatrix::zeros(1, 3), &q, &r, None),
            Err(Error::Dimension(_))
        ));
        // NaN / Inf.
        let mut an = a.clone();
        an[(1, 0)] = f64::NAN;
        assert!(matches!(care(&an, &b, &q, &r, None), Err(Error::NonFinite(_))));
        assert!(matches!(lyap(&an, &q), Err(Error::NonFinite(_))));
        let mut qi = q.clone();
        qi[(0, 0)] = f64::INFINITY;
        assert!(matches!(dare(&a, &b, &qi, &r, None), Err(Error::NonFinite(_))));
        assert!(matches!(dlyap(&a, &qi), Err(Error::NonFinite(_))));
        // Asymmetric Q, R not positive definite.
        let qa = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(matches!(care(&a, &b, &qa, &r, None), Err(Error::Invalid(_))));
        for bad in [0.0, -1.0] {
            let rb = DMatrix::from_element(1, 1, bad);
            assert!(matches!(dare(&a, &b, &q, &rb, None), Err(Error::Singular { .. })));
            assert!(matches!(lqr(&a, &b, &q, &rb, None), Err(Error::Singular { .. })));
        }
    }

    #[test]
    fn lqr_cost_equals_closed_loop_lyapunov() {
        // X is the cost matrix of u = F x: the Lyapunov solution of the closed loop with
        // weight Q + FᵀRF.
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        for (n, m) in [(3, 1), (7, 2), (12, 3)] {
            let a = rand_mat(&mut rng, n, n);
            let b = rand_mat(&mut rng, n, m);
            let (q, r, _) = weights(&mut rng, n, m);
            let c = lqr(&a, &b, &q, &r, None).unwrap();
            let acl = &a + &b * &c.f;
            let w = &q + c.f.transpose() * &r * &c.f;
            let x = lyap(&acl.transpose(), &w).unwrap();
            assert!(
                rel(&x, &c.riccati.x) < 1e-11,
                "continuous n = {n}: {:e}",
                rel(&x, &c.riccati.x)
            );
            let ad = &a * (1.1 / spectral_radius(&a));
            let d = dlqr(&ad, &b, &q, &r, None).unwrap();
            let acl = &ad + &b * &d.f;
            let w = &q + d.f.transpose() * &r * &d.f;
            let x = dlyap(&acl.transpose(), &w).unwrap();
            assert!(
                rel(&x, &d.riccati.x) < 1e-11,
                "discrete n = {n}: {:e}",
                rel(&x, &d.riccati.x)
            );
        }
    }

    #[test]
    fn kalman_covariance_identity() {
        // P is the steady error covariance of e' = (A + LC) e + w + L v.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for (n, p) in [(2, 1), (6, 2), (10, 3)] {
            let a = rand_mat(&mut rng, n, n);
            let c = rand_mat(&mut rng, p, n);
            let (qn, rn, _) = weights(&mut rng, n, p);
            let k = kalman(&a, &c, &qn, &rn, None).unwrap();
            let acl = &a + &k.l * &c;
            assert!(spectral_abscissa(&acl) < 0.0);
            let w = &qn + &k.l * &rn * k.l.transpose();
            assert!(rel(&lyap(&acl, &w).unwrap(), &k.p) < 1e-11);
            let ad = &a * (1.1 / spectral_radius(&a));
            let k = dkalman(&ad, &c, &qn, &rn, None).unwrap();
            let acl = &ad + &k.l * &c;
            assert!(spectral_radius(&acl) < 1.0);
            let w = &qn + &k.l * &rn * k.l.transpose();
            assert!(rel(&dlyap(&acl, &w).unwrap(), &k.p) < 1e-11);
            // Predictor gain formula.
            let s = &c * &k.p * c.transpose() + &rn;
            let l = -(&ad * &k.p * c.transpose()) * s.try_inverse().unwrap();
            assert!(rel(&l, &k.l) < 1e-11);
        }
    }

    #[test]
    fn empty_and_input_free_problems() {
        let e = DMatrix::<f64>::zeros(0, 0);
        let sol = care(&e, &DMatrix::zeros(0, 1), &e, &DMatrix::identity(1, 1), None).unwrap();
        assert!(sol.x.is_empty() && sol.stabilizing && sol.gain.shape() == (1, 0));
        assert!(lyap(&e, &e).unwrap().is_empty());
        // m = 0: the CARE is the Lyapunov equation AᵀX + XA + Q = 0 (A stable).
        let a = DMatrix::from_row_slice(2, 2, &[-1.0, 2.0, 0.0, -3.0]);
        let q = DMatrix::identity(2, 2);
        let sol = care(&a, &DMatrix::zeros(2, 0), &q, &DMatrix::zeros(0, 0), None).unwrap();
        assert!(rel(&sol.x, &lyap(&a.transpose(), &q).unwrap()) < 1e-14);
    }
}
