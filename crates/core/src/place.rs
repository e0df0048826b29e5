//! Robust pole placement by state feedback (and, by duality, observer gains).
//!
//! **Method.** J. Kautsky, N. K. Nichols and P. Van Dooren, "Robust pole assignment in linear
//! state feedback", *Int. J. Control* 41 (1985) 1129–1155, with the rank-2 updates of
//! A. L. Tits and Y. Yang, "Globally convergent algorithms for robust pole assignment by state
//! feedback", *IEEE Trans. Automat. Control* 41 (1996) 1432–1452 — the variant that
//! `scipy.signal.place_poles` uses by default (`method="YT"`).
//!
//! With `B = [U₀ U₁] [Z; 0]` (from an SVD, so a rank-deficient B is handled by its range), an
//! eigenvector x of `A + B F` for the pole λ must lie in `S_λ = ker U₁ᵀ(A − λI)`. The
//! eigenvector matrix X is chosen column by column from these spaces so that its columns are as
//! orthogonal as possible (|det X| is maximized with unit columns, which bounds the sensitivity
//! of the placed poles, cond(X)); then `F = Z⁺ U₀ᵀ (X Λ X⁻¹ − A)`, evaluated as
//! `Z⁺ U₀ᵀ (X Λ − A X) X⁻¹` (Λ in real 2×2-block form for complex pairs).
//!
//! * Real poles are improved two at a time (Tits–Yang §6.1: the best pair in `S_i × S_j` is the
//!   top singular pair of a small matrix), one at a time when their count is odd (KNV method 0);
//!   every pair of real poles is visited once per sweep, in the order of the round-robin
//!   ("circle") schedule rather than Tits–Yang's exact order.
//! * A complex pair λ, λ̄ is one slot holding the columns Re x, Im x (Tits–Yang §6.2: x is the
//!   eigenvector of a small Hermitian matrix), so X, Λ and the gain stay real.
//! * The orthogonal complement of the other columns is read from rows of X⁻¹, kept up to date by
//!   rank-2 (Woodbury) updates and recomputed after each sweep (after each round of disjoint
//!   updates when cond(X) > 1e6, where the updates drift); the iteration stops when |det X|
//!   changed by less than `rtol` (relatively) over a sweep, as in scipy.
//! * With one input (and no uncontrollable mode) every `S_λ` is a line, X is determined and the
//!   (unique) gain needs no iteration; when B has full row rank, X = I.
//!
//! No Rust crate does robust MIMO pole placement, hence this module.
//!
//! **Balancing.** The placement is computed on the balanced pair (A_b, B_b) = (D⁻¹AD, D⁻¹B),
//! D a diagonal of powers of two from [`crate::linalg::balance_system`] (Parlett–Reinsch on
//! A's columns against the rows of [A B], as SLICOT `TB01ID` balances a system), and the
//! gain is transformed back exactly: eig(A_b + B_b F_b) = eig(A + B F) for F = F_b D⁻¹. The
//! uncontrollable-mode test, the rank decisions on S_λ and the choice of X are therefore made in
//! coordinates where the states have comparable scale, so a plant given in badly scaled states
//! (T⁻¹AT, T⁻¹B, T = diag(10^±4)) gets the same decisions as the well-scaled one (and for one
//! input the same gain, F_s = F T); without balancing, a controllable mode of such a plant is
//! declared uncontrollable. [`Placement::achieved`] are the eigenvalues of the balanced
//! A_b + B_b F_b (balanced again by [`crate::linalg::eigvals`]), which are those of A + B F
//! without the rounding a badly scaled A + B F would add. The observer gain is the dual
//! placement of (Aᵀ, Cᵀ), balanced the same way.
//!
//! **Sign convention** (docs/conventions.md): [`place`] returns F with `eig(A + B F)` = the requested
//! poles, i.e. `F = −K` of `scipy.signal.place_poles` / python-control's `place`;
//! [`place_observer`] returns L with `eig(A + L C)` = the requested poles.
//!
//! **Uncontrollable modes.** An eigenvalue μ of A is uncontrollable when the smallest singular
//! value of `[A_b − μI, B_b]` is at most `pbh_tol · ‖[A_b B_b]‖₂` on the balanced pair
//! ([`PlaceOptions::pbh_tol`], 1e-9 by default: far above the ~1e-16 of an exactly
//! uncontrollable mode in floating point, and small enough that only modes which would need
//! gains of order 1e9 to move are refused). Such a mode
//! stays a closed-loop pole whatever F is, so it must be among the requested poles; a requested
//! pole on it is recognized by the same tolerance (U₁ᵀ(A − λI) loses rank), which widens S_λ.

use crate::error::{Error, Result};
use crate::linalg::{balance_system, check_finite, pole_distance, C64};
use nalgebra::{ComplexField, DMatrix, DVector, Dyn, SymmetricEigen, SVD};

/// Tuning of [`place`] and [`place_observer`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaceOptions {
    /// Maximum number of sweeps over all poles (0: keep the initial eigenvector matrix).
    pub max_iter: usize,
    /// Stop when |det X| changed by less than this fraction over a sweep (scipy's `rtol`; a
    /// negative value forces `max_iter` sweeps).
    pub rtol: f64,
    /// Relative tolerance of the PBH test for uncontrollable modes (see the module docs).
    pub pbh_tol: f64,
}

impl Default for PlaceOptions {
    /// 30 sweeps, `rtol` 1e-3 (scipy's defaults), `pbh_tol` 1e-9.
    fn default() -> Self {
        PlaceOptions {
            max_iter: 30,
            rtol: 1e-3,
            pbh_tol: 1e-9,
        }
    }
}

/// Result of a pole placement.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// F (r×n) with eig(A + B F) = poles, or L (n×m) with eig(A + L C) = poles.
    pub gain: DMatrix<f64>,
    /// Eigenvalues of the closed loop, computed from the gain, sorted by real then imaginary part.
    pub achieved: Vec<C64>,
    /// Largest |achieved − requested| after matching the two sets
    /// ([`crate::linalg::pole_distance`]).
    pub max_error: f64,
    /// 2-norm condition number of the closed-loop eigenvector matrix X of A + B F in the given
    /// coordinates (unit columns; scipy's measure): the robustness measure (the placed poles
    /// move by at most about cond(X)·‖ΔA‖). X is optimized on the balanced pair and reported as
    /// D X_b with unit columns, so for a badly scaled plant this number reflects the scaling
    /// too (it is not invariant; the placement itself is).
    pub eigvec_cond: f64,
    /// Number of sweeps performed (0 when X is determined without iterating).
    pub iterations: usize,
    /// Whether the `rtol` stopping test was met (true when no iteration was needed). When false
    /// the poles are still placed; only the robustness may be short of the optimum.
    pub converged: bool,
}

/// State-feedback gain F (r×n) with eig(A + B F) = `poles` (n poles, closed under conjugation,
/// each repeated at most rank(B) times), chosen for a well-conditioned eigenvector matrix.
///
/// Complex poles are paired with their conjugates within 1e-10·max(1, |λ|); poles that close
/// count as repeated. Check [`Placement::max_error`]: the accuracy of the placed poles is about
/// ε·cond(X)·‖A + B F‖, which for one input and many states can be poor.
///
/// Errors: [`Error::Dimension`], [`Error::NonFinite`], [`Error::NonConjugate`],
/// [`Error::Multiplicity`], [`Error::CannotMove`] (an uncontrollable mode not requested),
/// [`Error::Singular`] (the eigenvector matrix is numerically singular, reciprocal condition
/// ≤ n·ε: the poles cannot be placed to any accuracy), [`Error::Invalid`] (options),
/// [`Error::NoConvergence`] (an eigenvalue or singular value iteration failed).
pub fn place(a: &DMatrix<f64>, b: &DMatrix<f64>, poles: &[C64], opts: &PlaceOptions) -> Result<Placement> {
    check_square(a)?;
    if b.nrows() != a.nrows() {
        return Err(Error::Dimension(format!(
            "B has {} rows but A is {}x{}",
            b.nrows(),
            a.nrows(),
            a.nrows()
        )));
    }
    place_impl(a, b, poles, opts, &STATE)
}

/// Observer gain L (n×m) with eig(A + L C) = `poles`, by duality: L = Fᵀ for the placement of
/// (Aᵀ, Cᵀ). Requirements and errors as for [`place`], with "unobservable" modes.
pub fn place_observer(a: &DMatrix<f64>, c: &DMatrix<f64>, poles: &[C64], opts: &PlaceOptions) -> Result<Placement> {
    check_square(a)?;
    if c.ncols() != a.nrows() {
        return Err(Error::Dimension(format!(
            "C has {} columns but A is {}x{}",
            c.ncols(),
            a.nrows(),
            a.nrows()
        )));
    }
    let p = place_impl(&a.transpose(), &c.transpose(), poles, opts, &OBSERVER)?;
    Ok(Placement {
        gain: p.gain.transpose(),
        ..p
    })
}

/// Words used in errors, so the dual problem reports in its own terms.
struct Names {
    input: &'static str,
    kind: &'static str,
}

const STATE: Names = Names {
    input: "B",
    kind: "uncontrollable",
};
const OBSERVER: Names = Names {
    input: "C",
    kind: "unobservable",
};

/// Improvements of |det X| by a factor below this are not applied.
const GAIN_MIN: f64 = 1.0 + 1e-12;

fn check_square(a: &DMatrix<f64>) -> Result<()> {
    if a.nrows() == a.ncols() {
        Ok(())
    } else {
        Err(Error::Dimension(format!(
            "A must be square, got {}x{}",
            a.nrows(),
            a.ncols()
        )))
    }
}

/// Tolerance for "equal" poles (conjugate partners, repeated poles).
fn pole_tol(z: C64) -> f64 {
    1e-10 * z.norm().max(1.0)
}

/// Orthonormal basis of an allowed eigenvector space S_λ (real for a real pole).
enum Basis {
    Real(DMatrix<f64>),
    Complex(DMatrix<C64>),
}

impl Basis {
    fn dim(&self) -> usize {
        match self {
            Basis::Real(s) => s.ncols(),
            Basis::Complex(s) => s.ncols(),
        }
    }
}

/// One real pole (one column of X) or one complex pair (columns Re x, Im x).
struct Slot {
    /// The pole; a complex pair is stored with Im > 0.
    pole: C64,
    /// First column of X belonging to this slot.
    col: usize,
    basis: Basis,
}

fn place_impl(
    a_given: &DMatrix<f64>,
    b_given: &DMatrix<f64>,
    poles: &[C64],
    opts: &PlaceOptions,
    names: &Names,
) -> Result<Placement> {
    let (n, r) = b_given.shape();
    check_finite(a_given, "A")?;
    check_finite(b_given, names.input)?;
    if !poles.iter().all(|p| p.re.is_finite() && p.im.is_finite()) {
        return Err(Error::NonFinite("requested poles".into()));
    }
    if poles.len() != n {
        return Err(Error::Dimension(format!(
            "{} poles requested for {n} states",
            poles.len()
        )));
    }
    if !(opts.rtol <= 1.0 && opts.pbh_tol >= 0.0 && opts.pbh_tol.is_finite()) {
        return Err(Error::Invalid(format!(
            "place options: rtol must be at most 1 and pbh_tol finite and nonnegative, got {} and {}",
            opts.rtol, opts.pbh_tol
        )));
    }
    let slot_poles = pair_poles(poles)?;
    if n == 0 {
        return Ok(Placement {
            gain: DMatrix::zeros(r, 0),
            achieved: Vec::new(),
            max_error: 0.0,
            eigvec_cond: 1.0,
            iterations: 0,
            converged: true,
        });
    }

    // Everything below works on the balanced pair (A_b, B_b) = (D⁻¹AD, D⁻¹B), called a and b;
    // the gain goes back as F = F_b D⁻¹ at the end.
    let bal = balance_system(a_given, Some(b_given), None);
    let (a, b) = (&bal.a(a_given), &bal.b(b_given));

    // B = U [Σ_q Vᵀ_q; 0]: U₀ = U[:, ..q], U₁ = U[:, q..], Z⁺ = V_q Σ_q⁻¹.
    let (u, q, sigma_q, z_pinv) = input_factor(b)?;
    let u1t = u.columns(q, n - q).transpose();
    let u1ta = &u1t * a;
    let mut ab = DMatrix::zeros(n, n + r);
    ab.columns_mut(0, n).copy_from(a);
    ab.columns_mut(n, r).copy_from(b);
    let tau = opts.pbh_tol * singular_values(ab)?.first().copied().unwrap_or(0.0);

    // Uncontrollable modes; none when σ_n(B) > τ, since σ_min([A − μI, B]) ≥ σ_n(B).
    let modes = if q == n && sigma_q > tau {
        Vec::new()
    } else {
        uncontrollable_modes(a, b, tau)?
    };

    // Allowed eigenvector spaces. Only next to an uncontrollable mode can U₁ᵀ(A − λI) lose rank;
    // elsewhere a QR gives the kernel faster than an SVD.
    let mut slots = Vec::with_capacity(slot_poles.len());
    let mut col = 0;
    for &p in &slot_poles {
        let basis = if q == n {
            Basis::Real(DMatrix::identity(n, n)) // unused: X = I below
        } else if p.im == 0.0 {
            Basis::Real(kernel(&(&u1ta - &u1t * p.re), tau, !modes.is_empty())?)
        } else {
            let m = u1ta.map(|v| C64::new(v, 0.0)) - u1t.map(|v| C64::new(v, 0.0) * p);
            Basis::Complex(kernel(&m, tau, !modes.is_empty())?)
        };
        let width = if p.im == 0.0 { 1 } else { 2 };
        slots.push(Slot { pole: p, col, basis });
        col += width;
    }
    match_modes(&modes, &slots, q, names)?;

    // Multiplicity: a pole can be repeated at most dim S_λ (= rank B, more on an
    // uncontrollable mode) times; `occurrence` numbers the repetitions.
    let mut occurrence = vec![0; slots.len()];
    for (s, slot) in slots.iter().enumerate() {
        let same = |t: &Slot| (t.pole - slot.pole).norm() <= pole_tol(slot.pole);
        let count = slots.iter().filter(|t| same(t)).count();
        if count > slot.basis.dim() {
            return Err(Error::Multiplicity {
                pole: slot.pole,
                count,
                max: slot.basis.dim(),
            });
        }
        occurrence[s] = slots[..s].iter().filter(|t| same(t)).count();
    }

    // Eigenvector matrix X: real columns of unit norm, complex pairs (Re x, Im x) with |x| = 1.
    let (x, iterations, converged) = if q == n {
        let mut x = DMatrix::identity(n, n);
        for s in slots.iter().filter(|s| s.pole.im != 0.0) {
            x[(s.col, s.col)] = std::f64::consts::FRAC_1_SQRT_2;
            x[(s.col + 1, s.col + 1)] = std::f64::consts::FRAC_1_SQRT_2;
        }
        (x, 0, true)
    } else {
        let mut x = initial_x(&slots, &occurrence, n)?;
        let (it, conv) = optimize(&slots, &mut x, opts)?;
        (x, it, conv)
    };

    // The balanced X must be invertible to working precision (F_b is computed with X⁻¹).
    let (smax, smin) = eigvec_singular_values(&x, &slots)?;
    if smin <= n as f64 * f64::EPSILON * smax {
        return Err(Error::Singular {
            what: "closed-loop eigenvector matrix X (the poles cannot be assigned)".into(),
            rcond: if smax > 0.0 { smin / smax } else { 0.0 },
        });
    }

    // A + B F = X Λ X⁻¹ (Λ in real block form) ⇔ B F X = X Λ − A X, and U₁ᵀ(X Λ − A X) = 0 by
    // the choice of X, so F = Z⁺ U₀ᵀ (X Λ − A X) X⁻¹.
    let mut lambda = DMatrix::zeros(n, n);
    for s in &slots {
        let (c, p) = (s.col, s.pole);
        lambda[(c, c)] = p.re;
        if p.im != 0.0 {
            lambda[(c + 1, c + 1)] = p.re;
            lambda[(c, c + 1)] = p.im;
            lambda[(c + 1, c)] = -p.im;
        }
    }
    let gain = if q == 0 {
        DMatrix::zeros(r, n)
    } else {
        let g = &z_pinv * (u.columns(0, q).transpose() * (&x * &lambda - a * &x));
        x.transpose()
            .lu()
            .solve(&g.transpose())
            .ok_or_else(|| Error::Singular {
                what: "closed-loop eigenvector matrix X".into(),
                rcond: smin / smax,
            })?
            .transpose()
    };
    check_finite(&gain, "computed gain (overflow)")?;
    let achieved = eigenvalues(&(a + b * &gain))?;
    let max_error = pole_distance(&achieved, poles);
    // X of A + B F is D X_b (columns renormalized).
    let eigvec_cond = if bal.is_identity() {
        smax / smin
    } else {
        let (hi, lo) = eigvec_singular_values(&bal.to_original(&x), &slots)?;
        hi / lo
    };
    let gain = bal.gain_to_original(&gain);
    check_finite(&gain, "computed gain (overflow)")?;
    Ok(Placement {
        gain,
        achieved,
        max_error,
        eigvec_cond,
        iterations,
        converged,
    })
}

/// Largest and smallest singular value of the complex eigenvector matrix [.., x, x̄, ..] with
/// unit columns, for a real X holding real eigenvectors and the pairs (Re x, Im x): equal to
/// those of X with each real column normalized and each pair scaled to |x| = 1, then by √2.
fn eigvec_singular_values(x: &DMatrix<f64>, slots: &[Slot]) -> Result<(f64, f64)> {
    let mut xc = x.clone();
    for s in slots {
        let width = if s.pole.im == 0.0 { 1 } else { 2 };
        let norm = xc.columns(s.col, width).norm();
        if norm > 0.0 {
            let f = if width == 2 { std::f64::consts::SQRT_2 } else { 1.0 } / norm;
            xc.columns_mut(s.col, width).scale_mut(f);
        }
    }
    let sv = singular_values(xc)?;
    Ok((sv[0], sv[sv.len() - 1]))
}

/// Checks conjugate closure and returns one pole per slot: the real poles sorted, then one
/// representative (Im > 0, averaged with its partner) per complex pair, sorted.
fn pair_poles(poles: &[C64]) -> Result<Vec<C64>> {
    let mut reals = Vec::new();
    let mut upper = Vec::new();
    let mut lower = Vec::new();
    for &p in poles {
        if p.im.abs() <= pole_tol(p) {
            reals.push(C64::new(p.re, 0.0));
        } else if p.im > 0.0 {
            upper.push(p);
        } else {
            lower.push(p);
        }
    }
    let mut used = vec![false; lower.len()];
    let mut pairs = Vec::with_capacity(upper.len());
    for &p in &upper {
        let best = lower
            .iter()
            .enumerate()
            .filter(|&(k, _)| !used[k])
            .map(|(k, z)| (k, (z - p.conj()).norm()))
            .min_by(|x, y| x.1.total_cmp(&y.1));
        match best {
            Some((k, d)) if d <= pole_tol(p) => {
                used[k] = true;
                pairs.push(C64::new((p.re + lower[k].re) / 2.0, (p.im - lower[k].im) / 2.0));
            }
            _ => return Err(Error::NonConjugate(p)),
        }
    }
    if let Some(k) = used.iter().position(|u| !u) {
        return Err(Error::NonConjugate(lower[k]));
    }
    let by_value = |x: &C64, y: &C64| x.re.total_cmp(&y.re).then(x.im.total_cmp(&y.im));
    reals.sort_by(by_value);
    pairs.sort_by(by_value);
    reals.extend(pairs);
    Ok(reals)
}

/// SVD with finite-input check and an iteration limit (nalgebra's default has none).
fn svd<T: ComplexField<RealField = f64>>(m: DMatrix<T>, u: bool, v: bool) -> Result<SVD<T, Dyn, Dyn>> {
    if !m.iter().all(|z| z.is_finite()) {
        return Err(Error::NonFinite(
            "intermediate matrix of the pole placement (overflow)".into(),
        ));
    }
    let iters = 10_000 + 100 * m.nrows().max(m.ncols());
    SVD::try_new(m, u, v, f64::EPSILON, iters).ok_or(Error::NoConvergence {
        what: "singular value decomposition",
        iterations: iters,
    })
}

/// Singular values in nonincreasing order (empty for an empty matrix).
fn singular_values<T: ComplexField<RealField = f64>>(m: DMatrix<T>) -> Result<Vec<f64>> {
    if m.is_empty() {
        return Ok(Vec::new());
    }
    Ok(svd(m, false, false)?.singular_values.iter().copied().collect())
}

/// Eigenvalues, sorted ([`crate::linalg::eigvals`], which retries a stalled Schur iteration).
fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<C64>> {
    crate::linalg::eigvals(m)
}

/// Reciprocal 2-norm condition number σ_min/σ_max of a nonempty square matrix.
fn rcond(x: &DMatrix<f64>) -> Result<f64> {
    let sv = singular_values(x.clone())?;
    let (hi, lo) = (sv[0], sv[sv.len() - 1]);
    Ok(if hi > 0.0 { lo / hi } else { 0.0 })
}

/// `(U, q, σ_q, Z⁺)` with B = U [Σ_q V_qᵀ; 0] (U n×n orthogonal, q = rank B, σ_q the smallest
/// nonzero singular value, Z⁺ = V_q Σ_q⁻¹, r×q).
fn input_factor(b: &DMatrix<f64>) -> Result<(DMatrix<f64>, usize, f64, DMatrix<f64>)> {
    let (n, r) = b.shape();
    let w = n.max(r);
    let mut padded = DMatrix::zeros(n, w); // so that U is square
    padded.columns_mut(0, r).copy_from(b);
    let s = svd(padded, true, true)?;
    let (Some(u), Some(vt)) = (s.u, s.v_t) else {
        return Err(Error::NoConvergence {
            what: "SVD of B",
            iterations: 0,
        });
    };
    let sv = &s.singular_values;
    let q = sv.iter().filter(|&&x| x > w as f64 * f64::EPSILON * sv[0]).count();
    let mut z_pinv = vt.view((0, 0), (q, r)).transpose();
    for k in 0..q {
        z_pinv.column_mut(k).unscale_mut(sv[k]);
    }
    let sigma_q = if q > 0 { sv[q - 1] } else { 0.0 };
    Ok((u, q, sigma_q, z_pinv))
}

/// Orthonormal basis of ker `m` for a k×n matrix `m` (k ≤ n): n − k columns, from a QR of mᴴ;
/// with `detect`, from an SVD, adding a column for each singular value at most `tau`.
fn kernel<T: ComplexField<RealField = f64>>(m: &DMatrix<T>, tau: f64, detect: bool) -> Result<DMatrix<T>> {
    let (k, n) = m.shape();
    if !detect {
        let mut square = DMatrix::zeros(n, n); // so that Q is square
        square.columns_mut(0, k).copy_from(&m.adjoint());
        return Ok(square.qr().q().columns(k, n - k).into_owned());
    }
    let mut square = DMatrix::zeros(n, n); // so that V is square
    square.rows_mut(0, k).copy_from(m);
    let s = svd(square, false, true)?;
    let Some(vt) = s.v_t else {
        return Err(Error::NoConvergence {
            what: "SVD for an eigenvector space",
            iterations: 0,
        });
    };
    let rank = s.singular_values.iter().take(k).filter(|&&x| x > tau).count();
    Ok(vt.rows(rank, n - rank).adjoint())
}

/// Uncontrollable modes of A by the PBH test, with multiplicity: each cluster of equal
/// eigenvalues μ (within √ε·max(1, |μ|)) contributes as many copies as `[A − μI, B]` has
/// singular values ≤ τ (at most its size), e.g. one copy of 1 for A = I₃ with rank B = 2.
fn uncontrollable_modes(a: &DMatrix<f64>, b: &DMatrix<f64>, tau: f64) -> Result<Vec<C64>> {
    let (n, r) = b.shape();
    let mut clusters: Vec<(C64, usize)> = Vec::new(); // (sum of members, count)
    for mu in eigenvalues(a)?.into_iter().filter(|z| z.im >= 0.0) {
        let near = |c: &&mut (C64, usize)| (c.0 / c.1 as f64 - mu).norm() <= f64::EPSILON.sqrt() * mu.norm().max(1.0);
        match clusters.iter_mut().find(near) {
            Some(c) => *c = (c.0 + mu, c.1 + 1),
            None => clusters.push((mu, 1)),
        }
    }
    let mut modes = Vec::new();
    for (sum, count) in clusters {
        let mu = sum / count as f64;
        let small = if mu.im == 0.0 {
            let mut m = DMatrix::zeros(n, n + r);
            m.columns_mut(0, n).copy_from(&(a - DMatrix::identity(n, n) * mu.re));
            m.columns_mut(n, r).copy_from(b);
            count_small_singular_values(m, tau)?
        } else {
            let mut m = DMatrix::zeros(n, n + r);
            m.columns_mut(0, n).copy_from(&a.map(|v| C64::new(v, 0.0)));
            for i in 0..n {
                m[(i, i)] -= mu;
            }
            m.columns_mut(n, r).copy_from(&b.map(|v| C64::new(v, 0.0)));
            count_small_singular_values(m, tau)?
        };
        for _ in 0..small.min(count) {
            modes.push(mu);
            if mu.im != 0.0 {
                modes.push(mu.conj());
            }
        }
    }
    Ok(modes)
}

/// How many of the n singular values of the n×k matrix `m` (k ≥ n) are at most `tau`? None when
/// σ_min ≥ 1/‖R⁻¹‖_F > τ for mᴴ = Q R (cheap, the usual case); else counted from an SVD.
fn count_small_singular_values<T: ComplexField<RealField = f64>>(m: DMatrix<T>, tau: f64) -> Result<usize> {
    let n = m.nrows();
    let r = m.adjoint().qr().unpack_r();
    if let Some(r_inv) = r.solve_upper_triangular(&DMatrix::identity(n, n)) {
        let f = r_inv.norm();
        if f.is_finite() && 1.0 / f > tau {
            return Ok(0);
        }
    }
    Ok(singular_values(m)?.iter().filter(|&&s| s <= tau).count())
}

/// Every uncontrollable mode must be matched by a requested pole at which U₁ᵀ(A − λI) lost rank
/// (S_λ wider than q); greedy matching by distance.
fn match_modes(modes: &[C64], slots: &[Slot], q: usize, names: &Names) -> Result<()> {
    let mut candidates = Vec::new();
    for s in slots.iter().filter(|s| s.basis.dim() > q) {
        candidates.push(s.pole);
        if s.pole.im != 0.0 {
            candidates.push(s.pole.conj());
        }
    }
    let mut dist: Vec<(f64, usize, usize)> = Vec::new();
    for (i, mu) in modes.iter().enumerate() {
        for (j, p) in candidates.iter().enumerate() {
            dist.push(((mu - p).norm(), i, j));
        }
    }
    dist.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut mode_done = vec![false; modes.len()];
    let mut cand_used = vec![false; candidates.len()];
    for (_, i, j) in dist {
        if !mode_done[i] && !cand_used[j] {
            mode_done[i] = true;
            cand_used[j] = true;
        }
    }
    match mode_done.iter().position(|d| !d) {
        Some(i) => Err(Error::CannotMove {
            kind: names.kind,
            pole: modes[i],
        }),
        None => Ok(()),
    }
}

/// Writes the columns of slot `s` for the coefficient vector `c` (x = S c / |S c|).
fn set_slot_columns(x: &mut DMatrix<f64>, s: &Slot, c: &DVector<f64>) {
    match &s.basis {
        Basis::Real(b) => {
            let v = b * c;
            x.set_column(s.col, &(&v / v.norm().max(f64::MIN_POSITIVE)));
        }
        Basis::Complex(b) => {
            let v = b * c.map(|t| C64::new(t, 0.0));
            let v = &v / C64::new(v.norm().max(f64::MIN_POSITIVE), 0.0);
            x.set_column(s.col, &v.map(|z| z.re));
            x.set_column(s.col + 1, &v.map(|z| z.im));
        }
    }
}

/// Initial X: the k-th repetition of a pole gets the k-th cosine (DCT-II) combination of its
/// basis, so repeated poles start with orthogonal eigenvectors (k = 0 is scipy's sum of the
/// basis vectors). If that X is nearly singular, a few pseudo-random combinations are tried.
fn initial_x(slots: &[Slot], occurrence: &[usize], n: usize) -> Result<DMatrix<f64>> {
    let mut x = DMatrix::zeros(n, n);
    for (s, &k) in slots.iter().zip(occurrence) {
        let d = s.basis.dim();
        let c = DVector::from_fn(d, |i, _| {
            (std::f64::consts::PI * k as f64 * (i as f64 + 0.5) / d as f64).cos()
        });
        set_slot_columns(&mut x, s, &c);
    }
    let mut best = (rcond(&x)?, x.clone());
    let mut seed: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let determined = slots.iter().all(|s| s.basis.dim() <= 1); // nothing to choose
    for _ in 0..if determined { 0 } else { 8 } {
        if best.0 >= 1e-8 {
            break;
        }
        for s in slots {
            set_slot_columns(&mut x, s, &DVector::from_fn(s.basis.dim(), |_, _| next()));
        }
        let qx = rcond(&x)?;
        if qx > best.0 {
            best = (qx, x.clone());
        }
    }
    Ok(best.1)
}

/// Inverse and log|det| of X by LU.
fn inverse_logdet(x: &DMatrix<f64>) -> Result<(DMatrix<f64>, f64)> {
    let lu = x.clone().lu();
    let logdet = lu.u().diagonal().iter().map(|v| v.abs().ln()).sum::<f64>();
    match lu.try_inverse() {
        Some(y) if logdet.is_finite() && y.iter().all(|v| v.is_finite()) => Ok((y, logdet)),
        _ => Err(Error::Singular {
            what: "closed-loop eigenvector matrix X (the poles cannot be assigned)".into(),
            rcond: rcond(x).unwrap_or(0.0),
        }),
    }
}

/// Sweeps of pair updates until |det X| settles; returns (sweeps, converged).
fn optimize(slots: &[Slot], x: &mut DMatrix<f64>, opts: &PlaceOptions) -> Result<(usize, bool)> {
    if slots.iter().all(|s| s.basis.dim() <= 1) {
        return Ok((0, true)); // every eigenvector is determined (single input)
    }
    let reals: Vec<&Slot> = slots.iter().filter(|s| s.pole.im == 0.0).collect();
    let complexes: Vec<&Slot> = slots.iter().filter(|s| s.pole.im != 0.0).collect();
    let rounds = circle_rounds(reals.len());
    let (mut y, mut logdet) = inverse_logdet(x)?;
    for sweep in 1..=opts.max_iter {
        // Each Woodbury update loses about ε·cond(X): with an ill-conditioned X, X⁻¹ is
        // recomputed after every round of updates instead of once per sweep.
        let careful = rcond(x)? < 1e-6;
        for p in 0..rounds.len().max(1) {
            for &(i, j) in rounds.get(p).map(Vec::as_slice).unwrap_or(&[]) {
                match j {
                    Some(j) => update_real_pair(x, &mut y, reals[i], reals[j]),
                    None => update_real_single(x, &mut y, reals[i]),
                }
            }
            for s in &complexes {
                update_complex(x, &mut y, s);
            }
            if careful {
                y = inverse_logdet(x)?.0;
            }
        }
        let (y_new, ld) = inverse_logdet(x)?;
        y = y_new;
        let change = 1.0 - (logdet - ld).exp(); // (|det X_new| − |det X_old|) / |det X_new|
        logdet = ld;
        if change.abs() < opts.rtol {
            return Ok((sweep, true));
        }
    }
    Ok((opts.max_iter, false))
}

/// Round-robin schedule over `k` items: k − 1 (or k) rounds of disjoint pairs covering every
/// pair once; an item paired with the dummy (odd k) is updated alone (`None`).
fn circle_rounds(k: usize) -> Vec<Vec<(usize, Option<usize>)>> {
    if k == 0 {
        return Vec::new();
    }
    let m = k + k % 2;
    let pair = |p: usize, q: usize| match (p < k, q < k) {
        (true, true) => (p, Some(q)),
        (true, false) => (p, None),
        _ => (q, None),
    };
    (0..m - 1)
        .map(|t| {
            let mut round = vec![pair(m - 1, t)];
            for s in 1..m / 2 {
                round.push(pair((t + s) % (m - 1), (t + m - 1 - s) % (m - 1)));
            }
            round
        })
        .collect()
}

/// Replaces columns `cols` of X by `new`, updating Y = X⁻¹ by the Woodbury formula.
fn replace_columns(x: &mut DMatrix<f64>, y: &mut DMatrix<f64>, cols: &[usize], new: &DMatrix<f64>) {
    let mut d = new.clone();
    let rows: Vec<_> = cols.iter().map(|&c| y.row(c).into_owned()).collect();
    let ey = DMatrix::from_rows(&rows);
    for (t, &c) in cols.iter().enumerate() {
        d.set_column(t, &(new.column(t) - x.column(c)));
    }
    let mut k = &ey * &d;
    for t in 0..cols.len() {
        k[(t, t)] += 1.0;
    }
    let Some(k_inv) = k.try_inverse() else { return };
    let yd = &*y * &d;
    *y -= yd * (k_inv * ey);
    for (t, &c) in cols.iter().enumerate() {
        x.set_column(c, &new.column(t));
    }
}

fn real_basis(s: &Slot) -> Option<&DMatrix<f64>> {
    match &s.basis {
        Basis::Real(b) => Some(b),
        Basis::Complex(_) => None,
    }
}

/// KNV method 0 on one real pole: x ∝ S Sᵀ y with y the row of X⁻¹ orthogonal to the others.
fn update_real_single(x: &mut DMatrix<f64>, y: &mut DMatrix<f64>, s: &Slot) {
    let Some(b) = real_basis(s) else { return };
    let g = b.tr_mul(&y.row(s.col).transpose());
    let ratio = g.norm(); // det X_new / det X_old for the best unit x in S
    if ratio > GAIN_MIN {
        let new = DMatrix::from_column_slice(x.nrows(), 1, (b * g / ratio).as_slice());
        replace_columns(x, y, &[s.col], &new);
    }
}

/// Tits–Yang update of two real poles: maximize det([yᵢᵀ; yⱼᵀ][xᵢ xⱼ]) = μᵀ M ν over unit μ, ν
/// (xᵢ = Sᵢμ, xⱼ = Sⱼν), i.e. the top singular pair of M.
fn update_real_pair(x: &mut DMatrix<f64>, y: &mut DMatrix<f64>, si: &Slot, sj: &Slot) {
    let (Some(bi), Some(bj)) = (real_basis(si), real_basis(sj)) else {
        return;
    };
    let (yi, yj) = (y.row(si.col).transpose(), y.row(sj.col).transpose());
    let m = bi.tr_mul(&yi) * bj.tr_mul(&yj).transpose() - bi.tr_mul(&yj) * bj.tr_mul(&yi).transpose();
    let Ok(s) = svd(m, true, true) else { return };
    let (Some(u), Some(vt)) = (&s.u, &s.v_t) else {
        return;
    };
    if s.singular_values[0] > GAIN_MIN {
        let mut new = DMatrix::zeros(x.nrows(), 2);
        new.set_column(0, &(bi * u.column(0)));
        new.set_column(1, &(bj * vt.row(0).transpose()));
        replace_columns(x, y, &[si.col, sj.col], &new);
    }
}

/// Tits–Yang update of a complex pair: maximize |aᴴ H a| with
/// H = (αβᴴ − βαᴴ)/(2i), α = Sᴴyᵢ, β = Sᴴyⱼ (x = S a), i.e. the extreme eigenvector of H.
fn update_complex(x: &mut DMatrix<f64>, y: &mut DMatrix<f64>, s: &Slot) {
    let Basis::Complex(b) = &s.basis else { return };
    let to_c = |v: DVector<f64>| v.map(|t| C64::new(t, 0.0));
    let alpha = b.ad_mul(&to_c(y.row(s.col).transpose()));
    let beta = b.ad_mul(&to_c(y.row(s.col + 1).transpose()));
    let h = (&alpha * beta.adjoint() - &beta * alpha.adjoint()) * C64::new(0.0, -0.5);
    let iters = 10_000;
    let Some(eig) = SymmetricEigen::try_new(h, f64::EPSILON, iters) else {
        return;
    };
    let Some((k, ratio)) = eig
        .eigenvalues
        .iter()
        .map(|v| v.abs())
        .enumerate()
        .max_by(|p, q| p.1.total_cmp(&q.1))
    else {
        return;
    };
    if ratio > GAIN_MIN {
        let v = b * eig.eigenvectors.column(k);
        let mut new = DMatrix::zeros(x.nrows(), 2);
        new.set_column(0, &v.map(|z| z.re));
        new.set_column(1, &v.map(|z| z.im));
        replace_columns(x, y, &[s.col, s.col + 1], &new);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::eigvals;

    fn c(re: f64, im: f64) -> C64 {
        C64::new(re, im)
    }

    fn reals(p: &[f64]) -> Vec<C64> {
        p.iter().map(|&v| c(v, 0.0)).collect()
    }

    /// KNV 1985 example 1 (also in scipy's documentation).
    fn knv_example() -> (DMatrix<f64>, DMatrix<f64>) {
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                1.380, -0.2077, 6.715, -5.676, -0.5814, -4.290, 0.0, 0.6750, 1.067, 4.273, -6.654, 5.893, 0.0480,
                4.273, 1.343, -2.104,
            ],
        );
        let b = DMatrix::from_row_slice(4, 2, &[0.0, 5.679, 1.136, 1.136, 0.0, 0.0, -3.146, 0.0]);
        (a, b)
    }

    #[test]
    fn knv_example_real_poles() {
        let (a, b) = knv_example();
        let poles = reals(&[-0.2, -0.5, -5.0566, -8.6659]);
        let p = place(&a, &b, &poles, &PlaceOptions::default()).unwrap();
        assert!(p.max_error < 1e-12, "error {}", p.max_error);
        assert_eq!(p.gain.shape(), (2, 4));
        assert!(p.converged);
        // scipy's YT result has |det X| ≈ 0.47 here; cond(X) a little above 2.
        assert!(p.eigvec_cond < 5.0, "cond {}", p.eigvec_cond);
    }

    #[test]
    fn complex_poles_scipy_doc_example() {
        let mut a = DMatrix::zeros(4, 4);
        a[(0, 1)] = 7.0 / 3.0;
        a[(1, 3)] = 7.0 / 9.0;
        let b = DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
        let poles = vec![
            c(-1.0, 0.0),
            c(-1.0 / 3.0, 0.0),
            c(-2.0 / 3.0, 1.0 / 3.0),
            c(-2.0 / 3.0, -1.0 / 3.0),
        ];
        let p = place(&a, &b, &poles, &PlaceOptions::default()).unwrap();
        assert!(p.max_error < 1e-12, "error {}", p.max_error);
    }

    #[test]
    fn siso_matches_ackermann() {
        // Double integrator: A + B F with F = [f1 f2] has char. poly s² − f2 s − f1.
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let p = place(&a, &b, &[c(-1.0, 2.0), c(-1.0, -2.0)], &PlaceOptions::default()).unwrap();
        // (s + 1)² + 4 = s² + 2 s + 5 → f2 = −2, f1 = −5.
        assert!(
            (p.gain[(0, 0)] + 5.0).abs() < 1e-12 && (p.gain[(0, 1)] + 2.0).abs() < 1e-12,
            "{}",
            p.gain
        );
        assert_eq!(p.iterations, 0);
    }

    #[test]
    fn full_row_rank_b_uses_identity() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 3.0, 4.0]);
        let b = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 1.0, 0.0, 2.0, 1.0]);
        let p = place(&a, &b, &[c(0.5, 0.5), c(0.5, -0.5)], &PlaceOptions::default()).unwrap();
        assert!(p.max_error < 1e-13 && (p.eigvec_cond - 1.0).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn rank_deficient_b_uses_its_range() {
        let (a, b) = knv_example();
        let mut b3 = DMatrix::zeros(4, 3);
        b3.columns_mut(0, 2).copy_from(&b);
        b3.set_column(2, &(b.column(0) * 2.0 - b.column(1)));
        let poles = reals(&[-1.0, -2.0, -3.0, -4.0]);
        let p = place(&a, &b3, &poles, &PlaceOptions::default()).unwrap();
        assert!(p.max_error < 1e-11, "error {}", p.max_error);
        // Repeated more often than rank(B) = 2 is refused.
        let e = place(&a, &b3, &reals(&[-1.0, -1.0, -1.0, -2.0]), &PlaceOptions::default());
        assert!(matches!(e, Err(Error::Multiplicity { count: 3, max: 2, .. })), "{e:?}");
    }

    #[test]
    fn repeated_poles_up_to_rank() {
        let (a, b) = knv_example();
        let p = place(&a, &b, &reals(&[-1.0, -1.0, -2.0, -2.0]), &PlaceOptions::default()).unwrap();
        assert!(p.max_error < 1e-10, "error {}", p.max_error);
    }

    #[test]
    fn input_errors() {
        let (a, b) = knv_example();
        let o = PlaceOptions::default();
        let four = reals(&[-1.0, -2.0, -3.0, -4.0]);
        assert!(matches!(place(&a, &b, &four[..3], &o), Err(Error::Dimension(_))));
        assert!(matches!(
            place(&a, &b.rows(0, 3).into_owned(), &four, &o),
            Err(Error::Dimension(_))
        ));
        let mut bad = a.clone();
        bad[(1, 1)] = f64::NAN;
        assert!(matches!(place(&bad, &b, &four, &o), Err(Error::NonFinite(_))));
        let mut p = four.clone();
        p[0] = c(-1.0, 1.0);
        assert!(matches!(place(&a, &b, &p, &o), Err(Error::NonConjugate(z)) if z == c(-1.0, 1.0)));
        p[1] = c(-1.0, -1.0 + 1e-6);
        assert!(matches!(place(&a, &b, &p, &o), Err(Error::NonConjugate(_))));
        p[1] = c(-1.0, -1.0 - 1e-12); // within tolerance
        assert!(place(&a, &b, &p, &o).is_ok());
        let bad_opts = PlaceOptions { pbh_tol: -1.0, ..o };
        assert!(matches!(place(&a, &b, &four, &bad_opts), Err(Error::Invalid(_))));
    }

    #[test]
    fn uncontrollable_mode() {
        // Mode 0.5 (state 3) is not reachable from the input.
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.3, 0.0, 0.0, 1.0, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(3, 1, &[0.0, 1.0, 0.0]);
        let o = PlaceOptions::default();
        let e = place(&a, &b, &reals(&[-1.0, -2.0, -3.0]), &o);
        assert!(
            matches!(e, Err(Error::CannotMove { kind: "uncontrollable", pole }) if (pole - c(0.5, 0.0)).norm() < 1e-12),
            "{e:?}"
        );
        let p = place(&a, &b, &reals(&[-1.0, -2.0, 0.5]), &o).unwrap();
        assert!(p.max_error < 1e-12, "error {}", p.max_error);
        let e = place_observer(&a.transpose(), &b.transpose(), &reals(&[-1.0, -2.0, -3.0]), &o);
        assert!(
            matches!(
                e,
                Err(Error::CannotMove {
                    kind: "unobservable",
                    ..
                })
            ),
            "{e:?}"
        );
    }

    #[test]
    fn repeated_eigenvalue_partly_uncontrollable() {
        // A = I₃ with rank B = 2: exactly one copy of the eigenvalue 1 is uncontrollable.
        let a = DMatrix::identity(3, 3);
        let b = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        let o = PlaceOptions::default();
        let e = place(&a, &b, &reals(&[0.5, 0.6, 0.7]), &o);
        assert!(
            matches!(e, Err(Error::CannotMove { pole, .. }) if pole == c(1.0, 0.0)),
            "{e:?}"
        );
        for poles in [[0.5, 0.6, 1.0], [0.5, 0.5, 1.0], [1.0, 1.0, 1.0]] {
            let p = place(&a, &b, &reals(&poles), &o).unwrap();
            assert!(p.max_error < 1e-14, "{poles:?}: {}", p.max_error);
        }
        // A = 0 with one input: the eigenvalue 0 is uncontrollable twice.
        let (a, b) = (DMatrix::zeros(3, 3), DMatrix::from_row_slice(3, 1, &[1.0, 0.0, 0.0]));
        assert!(matches!(
            place(&a, &b, &reals(&[-1.0, -2.0, 0.0]), &o),
            Err(Error::CannotMove { .. })
        ));
        let p = place(&a, &b, &reals(&[-1.0, 0.0, 0.0]), &o).unwrap();
        assert!(p.max_error < 1e-14 && (p.eigvec_cond - 1.0).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn zero_input_and_empty_system() {
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 0.0, -0.5]);
        let b = DMatrix::zeros(2, 1);
        let o = PlaceOptions::default();
        let p = place(&a, &b, &reals(&[-0.5, 0.5]), &o).unwrap();
        assert!(p.gain.iter().all(|&v| v == 0.0) && p.max_error < 1e-15);
        assert!(matches!(
            place(&a, &b, &reals(&[-0.5, 0.4]), &o),
            Err(Error::CannotMove { .. })
        ));
        let p = place(&a, &DMatrix::zeros(2, 0), &reals(&[0.5, -0.5]), &o).unwrap();
        assert_eq!(p.gain.shape(), (0, 2));
        let p = place(&DMatrix::zeros(0, 0), &DMatrix::zeros(0, 2), &[], &o).unwrap();
        assert_eq!(p.gain.shape(), (2, 0));
    }

    #[test]
    fn circle_schedule_covers_every_pair_once() {
        for k in 1..9 {
            let mut seen = std::collections::HashSet::new();
            let mut singles = 0;
            for round in circle_rounds(k) {
                let mut in_round = std::collections::HashSet::new();
                for (i, j) in round {
                    assert!(in_round.insert(i));
                    match j {
                        Some(j) => {
                            assert!(in_round.insert(j));
                            assert!(seen.insert((i.min(j), i.max(j))));
                        }
                        None => singles += 1,
                    }
                }
            }
            assert_eq!(seen.len(), k * (k - 1) / 2);
            assert_eq!(singles, if k % 2 == 1 { k } else { 0 });
        }
    }

    #[test]
    fn woodbury_keeps_inverse() {
        let mut x = DMatrix::from_fn(5, 5, |i, j| if i == j { 2.0 } else { 0.1 * (i + 2 * j) as f64 });
        let mut y = x.clone().try_inverse().unwrap();
        let new = DMatrix::from_fn(5, 2, |i, j| (i as f64 - j as f64).sin());
        replace_columns(&mut x, &mut y, &[1, 3], &new);
        assert!((&x * &y - DMatrix::identity(5, 5)).norm() < 1e-12);
        assert_eq!(x.column(3), new.column(1));
    }

    #[test]
    fn observer_duality() {
        let (a, b) = knv_example();
        let cmat = b.transpose();
        let poles = vec![c(-1.0, 1.0), c(-1.0, -1.0), c(-3.0, 0.0), c(-4.0, 0.0)];
        let p = place_observer(&a, &cmat, &poles, &PlaceOptions::default()).unwrap();
        assert_eq!(p.gain.shape(), (4, 2));
        let achieved = eigvals(&(&a + &p.gain * &cmat)).unwrap();
        assert!(pole_distance(&achieved, &poles) < 1e-11);
    }
}
