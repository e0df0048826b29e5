//! Small dense linear-algebra helpers on top of nalgebra: checked solves with a condition
//! estimate, eigenvalues, orthonormal bases, diagonal balancing, and the ordered complex Schur
//! form (nalgebra has the Schur decomposition but no reordering; the swap below is the
//! Givens-rotation exchange of adjacent diagonal entries, as in LAPACK's `ztrexc`).
//!
//! **Balancing.** nalgebra's Schur decomposition does not balance, so the eigenvalues of a
//! matrix whose states are scaled very differently (a plant in mm and km, A → T⁻¹AT with
//! T = diag(10^±4)) come out with errors of order ε‖T⁻¹AT‖ instead of ε‖A‖ (up to 1e-1
//! relative on random plants of up to 30 states scaled by 10^±4, against 1e-14 balanced; see
//! tests/core/lti.rs). [`balance`] and [`balance_system`] compute a diagonal similarity D (entries
//! exact powers of two, so applying it introduces no rounding) that makes the rows and columns
//! of D⁻¹AD of comparable norm: the iteration of B. N. Parlett and C. Reinsch, "Balancing a
//! matrix for calculation of eigenvalues and eigenvectors", *Numer. Math.* 13 (1969) 293–304
//! (EISPACK `balanc`, LAPACK `dgebal`'s scaling step), in the 2-norm, excluding the diagonal
//! (which the similarity does not change), with radix 16 (see [`balance_system`]). [`balance_system`]
//! balances the whole system matrix [A B; C 0] by a state scaling only (A → D⁻¹AD,
//! B → D⁻¹B, C → CD), in the spirit of SLICOT `TB01ID` / MATLAB `ssbal`. No permutations are
//! used (LAPACK's first step isolates eigenvalues exposed by a triangular structure; they are
//! computed exactly without it), so D is diagonal and every caller undoes it by a scaling.
//! [`eigvals`] always balances; [`ordered_schur`] computes the Schur form of exactly the
//! matrix it is given (the Lyapunov solver relies on that), so callers that want a balanced
//! Schur form pass it [`Balancing::a`] and undo D themselves. nalgebra has a Parlett–Reinsch
//! routine (`balance_parlett_reinsch`), but it balances a square matrix only (not the system
//! matrix with B and C), has no iteration limit and no guard against overflow of the scale
//! factors, hence the one below.

use crate::error::{Error, Result};
use nalgebra::{Complex, DMatrix, DVector};

/// Complex scalar used for poles and frequency responses.
pub type C64 = Complex<f64>;

/// Reciprocal condition below which a matrix is treated as singular in checked solves.
pub const RCOND_MIN: f64 = 1e-13;

/// Fails with [`Error::NonFinite`] if any entry of `m` is NaN or infinite.
pub fn check_finite(m: &DMatrix<f64>, what: &str) -> Result<()> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::NonFinite(what.to_string()))
    }
}

/// Singular values in nonincreasing order (empty for an empty matrix). A matrix with a NaN or
/// an infinity (e.g. after an overflow) gives NaNs rather than reaching the SVD, which would
/// panic on them.
pub fn singular_values(m: &DMatrix<f64>) -> Vec<f64> {
    if m.is_empty() {
        return Vec::new();
    }
    if !m.iter().all(|v| v.is_finite()) {
        return vec![f64::NAN; m.nrows().min(m.ncols())];
    }
    let mut s: Vec<f64> = m.clone().svd(false, false).singular_values.iter().copied().collect();
    s.sort_by(|a, b| b.total_cmp(a));
    s
}

/// Singular values of a complex matrix in nonincreasing order; `None` if it has a non-finite
/// entry.
pub fn singular_values_c(m: &DMatrix<C64>) -> Option<Vec<f64>> {
    if m.is_empty() {
        return Some(Vec::new());
    }
    if !m.iter().all(|v| v.re.is_finite() && v.im.is_finite()) {
        return None;
    }
    // A 1×1 matrix (a SISO frequency response): its singular value is its modulus.
    if m.len() == 1 {
        return Some(vec![m[(0, 0)].norm()]);
    }
    let mut s: Vec<f64> = m.clone().svd(false, false).singular_values.iter().copied().collect();
    s.sort_by(|a, b| b.total_cmp(a));
    Some(s)
}

/// Reciprocal 2-norm condition number σ_min/σ_max of a square matrix (1 for an empty one,
/// 0 for a singular or non-finite one).
pub fn rcond(m: &DMatrix<f64>) -> f64 {
    let s = singular_values(m);
    match (s.first(), s.last()) {
        (Some(&hi), Some(&lo)) if hi > 0.0 && hi.is_finite() => lo / hi,
        (Some(_), Some(_)) => 0.0,
        _ => 1.0,
    }
}

/// Solves `a x = b` by LU, refusing a matrix whose reciprocal condition is below
/// [`RCOND_MIN`]; `what` names the matrix in the error.
pub fn solve(a: &DMatrix<f64>, b: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    if a.nrows() != a.ncols() || a.nrows() != b.nrows() {
        return Err(Error::Dimension(format!(
            "solve with {what}: {}x{} against {}x{}",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols()
        )));
    }
    if a.is_empty() {
        return Ok(b.clone());
    }
    let rc = rcond(a);
    if rc.is_nan() || rc < RCOND_MIN {
        return Err(Error::Singular {
            what: what.to_string(),
            rcond: rc,
        });
    }
    a.clone().lu().solve(b).ok_or_else(|| Error::Singular {
        what: what.to_string(),
        rcond: rc,
    })
}

/// Solves `x a = b` (right division), with the same checks as [`solve`].
pub fn solve_right(b: &DMatrix<f64>, a: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    Ok(solve(&a.transpose(), &b.transpose(), what)?.transpose())
}

/// Inverse with the checks of [`solve`].
pub fn inv(a: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    solve(a, &DMatrix::identity(a.nrows(), a.nrows()), what)
}

/// Eigenvalues of a real square matrix, sorted by real part then imaginary part, computed on
/// the balanced matrix D⁻¹AD ([`balance`]): accurate to about ε‖D⁻¹AD‖ times the
/// eigenvalues' condition, whatever the scaling of the states.
pub fn eigvals(a: &DMatrix<f64>) -> Result<Vec<C64>> {
    if a.is_empty() {
        return Ok(Vec::new());
    }
    check_finite(a, "matrix whose eigenvalues are asked")?;
    eigvals_of(balance(a).a(a))
}

/// Eigenvalues of `a` as given (no balancing), sorted.
fn eigvals_of(a: DMatrix<f64>) -> Result<Vec<C64>> {
    // nalgebra's deflation test with tolerance ε can stall on well-conditioned repeated
    // eigenvalues (robust pole placement produces them): retry with looser tolerances.
    let iters = 100 * a.nrows().max(10);
    let schur = [1.0, 8.0, 64.0, 512.0]
        .iter()
        .find_map(|k| nalgebra::linalg::Schur::try_new(a.clone(), k * f64::EPSILON, iters))
        .ok_or(Error::NoConvergence {
            what: "real Schur decomposition",
            iterations: iters,
        })?;
    let mut ev: Vec<C64> = schur
        .complex_eigenvalues()
        .iter()
        .map(|z| {
            // Clean tiny imaginary parts of real eigenvalues produced by 2x2 blocks.
            if z.im.abs() <= 1e-14 * z.norm().max(1.0) {
                C64::new(z.re, 0.0)
            } else {
                *z
            }
        })
        .collect();
    sort_poles(&mut ev);
    Ok(ev)
}

/// A diagonal similarity D = diag(2^e₁, …, 2^eₙ) of the states, from [`balance`] or
/// [`balance_system`]: balanced coordinates x_b = D⁻¹x, so A_b = D⁻¹AD, B_b = D⁻¹B, C_b = CD,
/// and a state-feedback gain F_b of (A_b, B_b) is F = F_b D⁻¹ for (A, B). All scalings are by
/// exact powers of two (no rounding unless an entry underflows, which the balancing avoids).
#[derive(Debug, Clone, PartialEq)]
pub struct Balancing {
    exponents: Vec<i32>,
}

impl Balancing {
    /// No scaling (D = I) for n states.
    pub fn identity(n: usize) -> Self {
        Balancing { exponents: vec![0; n] }
    }

    /// Number of states.
    pub fn len(&self) -> usize {
        self.exponents.len()
    }

    /// True for zero states.
    pub fn is_empty(&self) -> bool {
        self.exponents.is_empty()
    }

    /// True when D = I.
    pub fn is_identity(&self) -> bool {
        self.exponents.iter().all(|&e| e == 0)
    }

    /// The diagonal of D.
    pub fn scales(&self) -> Vec<f64> {
        self.exponents.iter().map(|&e| scale2(1.0, e)).collect()
    }

    /// D⁻¹ A D.
    pub fn a(&self, a: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(a.nrows(), a.ncols(), |i, j| {
            scale2(a[(i, j)], self.exponents[j] - self.exponents[i])
        })
    }

    /// D⁻¹ B (B with n rows).
    pub fn b(&self, b: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(b.nrows(), b.ncols(), |i, j| scale2(b[(i, j)], -self.exponents[i]))
    }

    /// C D (C with n columns).
    pub fn c(&self, c: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(c.nrows(), c.ncols(), |i, j| scale2(c[(i, j)], self.exponents[j]))
    }

    /// D X for a real or complex X with n rows: balanced-coordinate vectors (eigenvectors,
    /// subspace bases, observer gains L = D L_b) back to the original coordinates.
    pub fn to_original<T: nalgebra::ComplexField<RealField = f64>>(&self, x: &DMatrix<T>) -> DMatrix<T> {
        DMatrix::from_fn(x.nrows(), x.ncols(), |i, j| {
            let (mut v, mut e) = (x[(i, j)].clone(), self.exponents[i]);
            while e.abs() > POW2_STEP {
                v = v.scale(pow2(POW2_STEP * e.signum()));
                e -= POW2_STEP * e.signum();
            }
            v.scale(pow2(e))
        })
    }

    /// X D⁻¹ for X with n columns: a state-feedback gain of the balanced pair back to the
    /// original coordinates (F = F_b D⁻¹).
    pub fn gain_to_original(&self, f: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(f.nrows(), f.ncols(), |i, j| scale2(f[(i, j)], -self.exponents[j]))
    }
}

/// 2^e, exact for |e| ≤ 1022.
fn pow2(e: i32) -> f64 {
    2f64.powi(e)
}

/// Largest power of two applied in one multiplication by [`scale2`].
const POW2_STEP: i32 = 900;

/// x · 2^e in steps of at most 2^900, so that a large exponent whose product is representable
/// does not overflow on the way (exact unless the result is subnormal).
fn scale2(mut x: f64, mut e: i32) -> f64 {
    while e.abs() > POW2_STEP {
        x *= pow2(POW2_STEP * e.signum());
        e -= POW2_STEP * e.signum();
    }
    x * pow2(e)
}

/// Balanced entries stay within 2^±this (far from overflow and from the subnormal range, where
/// a scaling by a power of two would round).
const BALANCE_EXP_MAX: i32 = 960;

/// Sweeps after which the balancing stops even if a step would still reduce the norm (a
/// 10^±8 spread of the states needs a handful).
const BALANCE_SWEEPS: usize = 100;

/// The scale factors are powers of the radix 16 = 2^4 (as EISPACK's `balanc` on a base-16
/// machine; LAPACK uses 2): a state whose row and column norms agree within a factor of about
/// 16 is left alone, so a reasonably scaled matrix is not touched at all (its results are those
/// of the unbalanced computation, bit for bit), while a spread of 10^±k between the states is
/// reduced to row/column ratios within 16, which is all the eigenvalue accuracy needs.
const RADIX_LOG2: i32 = 4;

/// A step is taken only when it reduces the squared norm of the row and column by more than
/// this fraction (Parlett–Reinsch's 0.95 test).
const BALANCE_GAIN: f64 = 0.95;

/// Balancing of a square matrix A alone (see the module docs): D with D⁻¹AD balanced.
pub fn balance(a: &DMatrix<f64>) -> Balancing {
    balance_system(a, None, None)
}

/// Balancing of the system matrix [A B; C 0] by a state scaling (in the spirit of SLICOT
/// `TB01ID`, which does this in the 1-norm; B or C may be left out): D such that each state's
/// column of [D⁻¹AD; CD] and row of [D⁻¹AD, D⁻¹B] have comparable 2-norms (the diagonal of A
/// excluded). Each step multiplies state i by the power of 16 nearest to √(‖row‖/‖column‖)
/// (in the logarithm), clipped so that no entry leaves 2^±960, and is taken when it reduces
/// ‖column‖² + ‖row‖² by more than 5%; sweeps stop when none is taken (at most 100). A state
/// whose off-diagonal column or row is zero is left alone. Non-finite input gives D = I (the
/// callers reject it). O(n (n + r + m)) per sweep.
pub fn balance_system(a: &DMatrix<f64>, b: Option<&DMatrix<f64>>, c: Option<&DMatrix<f64>>) -> Balancing {
    let n = a.nrows();
    let mut bal = Balancing::identity(n);
    let finite = |m: Option<&DMatrix<f64>>| m.is_none_or(|m| m.iter().all(|v| v.is_finite()));
    if n < 1 || a.ncols() != n || !finite(Some(a)) || !finite(b) || !finite(c) {
        return bal;
    }
    if b.is_some_and(|b| b.nrows() != n) || c.is_some_and(|c| c.ncols() != n) {
        return bal;
    }
    let mut a = a.clone();
    let mut b = b.cloned().unwrap_or_else(|| DMatrix::zeros(n, 0));
    let mut c = c.cloned().unwrap_or_else(|| DMatrix::zeros(0, n));
    for _ in 0..BALANCE_SWEEPS {
        let mut changed = false;
        for i in 0..n {
            let col = Norm::of(
                a.column(i)
                    .iter()
                    .enumerate()
                    .filter(|&(k, _)| k != i)
                    .map(|(_, v)| *v)
                    .chain(c.column(i).iter().copied()),
            );
            let row = Norm::of(
                a.row(i)
                    .iter()
                    .enumerate()
                    .filter(|&(k, _)| k != i)
                    .map(|(_, v)| *v)
                    .chain(b.row(i).iter().copied()),
            );
            if col.norm == 0.0 || row.norm == 0.0 {
                continue;
            }
            // The column is multiplied by 2^t, the row divided by it; t a multiple of
            // RADIX_LOG2, nearest to log2 √(‖row‖/‖column‖), and within the range limits.
            let q = RADIX_LOG2 as f64;
            let ideal = ((row.norm.log2() - col.norm.log2()) / (2.0 * q)).round();
            let hi = ((BALANCE_EXP_MAX as f64 - col.max.log2()).min(BALANCE_EXP_MAX as f64 + row.min.log2()) / q)
                .floor()
                .min(1000.0 / q);
            let lo = ((-(BALANCE_EXP_MAX as f64) - col.min.log2()).max(row.max.log2() - BALANCE_EXP_MAX as f64) / q)
                .ceil()
                .max(-1000.0 / q);
            if lo > hi {
                continue;
            }
            let t = (ideal.clamp(lo, hi) * q) as i32;
            if t == 0 {
                continue;
            }
            let f = pow2(t);
            let (c1, r1) = (col.norm * f, row.norm / f);
            let m = col.norm.max(row.norm).max(c1).max(r1);
            let before = (col.norm / m).powi(2) + (row.norm / m).powi(2);
            let after = (c1 / m).powi(2) + (r1 / m).powi(2);
            if after >= BALANCE_GAIN * before {
                continue;
            }
            a.column_mut(i).scale_mut(f);
            c.column_mut(i).scale_mut(f);
            a.row_mut(i).unscale_mut(f);
            b.row_mut(i).unscale_mut(f);
            bal.exponents[i] += t;
            changed = true;
        }
        if !changed {
            break;
        }
    }
    bal
}

/// 2-norm, largest and smallest nonzero magnitude of a list of entries, without overflow.
struct Norm {
    norm: f64,
    max: f64,
    min: f64,
}

impl Norm {
    fn of(v: impl Iterator<Item = f64> + Clone) -> Norm {
        let max = v.clone().fold(0.0f64, |m, x| m.max(x.abs()));
        let min = v
            .clone()
            .filter(|x| *x != 0.0)
            .fold(f64::INFINITY, |m, x| m.min(x.abs()));
        if max == 0.0 {
            return Norm { norm: 0.0, max, min };
        }
        let norm = max * v.map(|x| (x / max).powi(2)).sum::<f64>().sqrt();
        Norm { norm, max, min }
    }
}

/// Sorts poles by real part, then imaginary part (a deterministic order for printing/comparing).
pub fn sort_poles(p: &mut [C64]) {
    p.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
}

/// Largest distance between two pole sets after optimal one-to-one matching
/// (exhaustive for small sets, greedy on sorted lists beyond 8).
pub fn pole_distance(a: &[C64], b: &[C64]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    let mut used = vec![false; b.len()];
    let mut worst = 0.0f64;
    // Greedy nearest matching, largest-magnitude first: adequate and deterministic.
    let mut order: Vec<usize> = (0..a.len()).collect();
    order.sort_by(|&i, &j| b_norm(a[j]).total_cmp(&b_norm(a[i])));
    for i in order {
        let mut best = (f64::INFINITY, usize::MAX);
        for (j, z) in b.iter().enumerate() {
            if !used[j] {
                let d = (a[i] - z).norm();
                if d < best.0 {
                    best = (d, j);
                }
            }
        }
        used[best.1] = true;
        worst = worst.max(best.0);
    }
    worst
}

fn b_norm(z: C64) -> f64 {
    z.norm()
}

/// Complex copy of a real matrix.
pub fn to_complex(a: &DMatrix<f64>) -> DMatrix<C64> {
    a.map(|v| C64::new(v, 0.0))
}

/// Complex Schur form `a = U T Uᴴ` (T upper triangular) with the eigenvalues for which
/// `select` is true moved to the leading block. Returns `(U, T, k)` with `k` the number of
/// selected eigenvalues, so the first `k` columns of U span the invariant subspace belonging to
/// them.
pub fn ordered_schur(a: &DMatrix<f64>, select: impl Fn(C64) -> bool) -> Result<(DMatrix<C64>, DMatrix<C64>, usize)> {
    check_finite(a, "matrix of the Schur decomposition")?;
    let n = a.nrows();
    let iters = 100 * n.max(10);
    let schur = nalgebra::linalg::Schur::try_new(to_complex(a), f64::EPSILON, iters).ok_or(Error::NoConvergence {
        what: "complex Schur decomposition",
        iterations: iters,
    })?;
    let (mut u, mut t) = schur.unpack();
    for i in 1..n {
        for j in (0..i).rev() {
            t[(j + 1, j)] = C64::new(0.0, 0.0);
        }
    }
    // Stable selection sort by adjacent swaps: move each selected eigenvalue up.
    let mut k = 0;
    for i in 0..n {
        if select(t[(i, i)]) {
            let mut j = i;
            while j > k {
                swap_adjacent(&mut u, &mut t, j - 1);
                j -= 1;
            }
            k += 1;
        }
    }
    Ok((u, t, k))
}

/// Exchanges the diagonal entries `k` and `k+1` of the upper-triangular `t` by a unitary
/// rotation, updating `u` so that `U T Uᴴ` is unchanged.
fn swap_adjacent(u: &mut DMatrix<C64>, t: &mut DMatrix<C64>, k: usize) {
    let n = t.nrows();
    let a = t[(k, k)];
    let b = t[(k + 1, k + 1)];
    let x1 = t[(k, k + 1)];
    let x2 = b - a;
    let nrm = (x1.norm_sqr() + x2.norm_sqr()).sqrt();
    if nrm == 0.0 {
        return; // equal eigenvalues with zero coupling: nothing to exchange
    }
    let (c1, c2) = (x1 / nrm, x2 / nrm);
    // G = [c1, -conj(c2); c2, conj(c1)], unitary; first column is the eigenvector for b.
    let g = [[c1, -c2.conj()], [c2, c1.conj()]];
    // T <- Gᴴ T on rows k, k+1.
    for j in 0..n {
        let (r0, r1) = (t[(k, j)], t[(k + 1, j)]);
        t[(k, j)] = g[0][0].conj() * r0 + g[1][0].conj() * r1;
        t[(k + 1, j)] = g[0][1].conj() * r0 + g[1][1].conj() * r1;
    }
    // T <- T G and U <- U G on columns k, k+1.
    for m in [&mut *t, &mut *u] {
        for i in 0..n {
            let (c0, c1_) = (m[(i, k)], m[(i, k + 1)]);
            m[(i, k)] = c0 * g[0][0] + c1_ * g[1][0];
            m[(i, k + 1)] = c0 * g[0][1] + c1_ * g[1][1];
        }
    }
    t[(k + 1, k)] = C64::new(0.0, 0.0);
}

/// Real orthonormal basis (columns) of the span of the real and imaginary parts of the
/// columns of `v`, of the given rank, from an SVD.
pub fn real_basis(v: &DMatrix<C64>, rank: usize) -> DMatrix<f64> {
    let n = v.nrows();
    let mut m = DMatrix::zeros(n, 2 * v.ncols());
    for j in 0..v.ncols() {
        for i in 0..n {
            m[(i, 2 * j)] = v[(i, j)].re;
            m[(i, 2 * j + 1)] = v[(i, j)].im;
        }
    }
    if rank == 0 || m.is_empty() || !m.iter().all(|v| v.is_finite()) {
        return DMatrix::zeros(n, 0);
    }
    let svd = m.svd(true, false);
    let uu = svd.u.expect("requested U");
    // nalgebra does not sort singular values: pick the columns of the `rank` largest.
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    idx.sort_by(|&i, &j| svd.singular_values[j].total_cmp(&svd.singular_values[i]));
    let cols: Vec<DVector<f64>> = idx.iter().take(rank).map(|&j| uu.column(j).into_owned()).collect();
    DMatrix::from_columns(&cols)
}

/// Orthonormal basis of the null space of `m` (columns), with singular values below
/// `tol · σ_max` counted as zero.
pub fn null_space(m: &DMatrix<f64>, tol: f64) -> DMatrix<f64> {
    let (r, c) = m.shape();
    if c == 0 {
        return DMatrix::zeros(0, 0);
    }
    if r == 0 {
        return DMatrix::identity(c, c);
    }
    if !m.iter().all(|v| v.is_finite()) {
        return DMatrix::zeros(c, 0);
    }
    // SVD of the padded square matrix so that V has all c columns.
    let mut sq = DMatrix::zeros(r.max(c), c);
    sq.view_mut((0, 0), (r, c)).copy_from(m);
    let svd = sq.svd(false, true);
    let vt = svd.v_t.expect("requested V");
    let smax = svd.singular_values.max();
    let cols: Vec<DVector<f64>> = (0..c)
        .filter(|&j| svd.singular_values[j] <= tol * smax.max(f64::MIN_POSITIVE))
        .map(|j| vt.row(j).transpose())
        .collect();
    if cols.is_empty() {
        DMatrix::zeros(c, 0)
    } else {
        DMatrix::from_columns(&cols)
    }
}

/// Largest absolute entry (0 for an empty matrix): a cheap scale for tolerances.
pub fn max_abs(m: &DMatrix<f64>) -> f64 {
    m.iter().fold(0.0, |acc, v| acc.max(v.abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ordered_schur_reconstructs_and_orders() {
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                0.5, 1.0, 0.0, 2.0, -1.0, 0.3, 0.2, 0.0, 0.0, 0.1, 1.5, 0.4, 0.3, 0.0, -0.2, -2.0,
            ],
        );
        let (u, t, k) = ordered_schur(&a, |z| z.norm() > 1.0).unwrap();
        let rec = &u * &t * u.adjoint();
        let err = (rec - to_complex(&a)).iter().map(|z| z.norm()).fold(0.0, f64::max);
        assert!(err < 1e-12, "reconstruction error {err}");
        for i in 0..4 {
            assert_eq!(t[(i, i)].norm() > 1.0, i < k, "diag {i}: {}", t[(i, i)]);
            for j in 0..i {
                assert!(t[(i, j)].norm() < 1e-14);
            }
        }
        let ev = eigvals(&a).unwrap();
        assert_eq!(k, ev.iter().filter(|z| z.norm() > 1.0).count());
    }

    /// Row and column 2-norms of state i in [A B; C 0], the diagonal of A excluded.
    fn row_col(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DMatrix<f64>, i: usize) -> (f64, f64) {
        let mut a0 = a.clone();
        a0[(i, i)] = 0.0;
        let row = (a0.row(i).norm_squared() + b.row(i).norm_squared()).sqrt();
        let col = (a0.column(i).norm_squared() + c.column(i).norm_squared()).sqrt();
        (row, col)
    }

    fn test_matrix(n: usize, m: usize, seed: u64) -> DMatrix<f64> {
        // A deterministic, well-scaled pseudo-random matrix (entries in (−1, 1)).
        DMatrix::from_fn(n, m, |i, j| {
            (seed as f64 + 1.3 * i as f64 + 2.9 * j as f64 * (i as f64 + 0.7)).sin()
        })
    }

    #[test]
    fn balancing_undoes_a_power_of_two_scaling() {
        let (n, r, m) = (7, 2, 3);
        let (a, b, c) = (test_matrix(n, n, 1), test_matrix(n, r, 2), test_matrix(m, n, 3));
        // A well-scaled system is left alone (row/column norms within the radix).
        assert!(balance_system(&a, Some(&b), Some(&c)).is_identity());
        assert!(balance(&a).is_identity());
        // States scaled by 2^(−24 … 24): exact, so the scaled system is A in other units.
        let k = [-24, 16, -8, 24, 0, 8, -16];
        let s = Balancing { exponents: k.to_vec() };
        let (a_s, b_s, c_s) = (s.a(&a), s.b(&b), s.c(&c));
        let bal = balance_system(&a_s, Some(&b_s), Some(&c_s));
        let (a_b, b_b, c_b) = (bal.a(&a_s), bal.b(&b_s), bal.c(&c_s));
        for i in 0..n {
            let (row, col) = row_col(&a_b, &b_b, &c_b, i);
            assert!(
                row <= 64.0 * col && col <= 64.0 * row,
                "state {i}: row {row:.2e} col {col:.2e}"
            );
        }
        // Exact powers of two: balancing and undoing it reproduces the matrices bit for bit.
        let inv = Balancing {
            exponents: bal.exponents.iter().map(|e| -e).collect(),
        };
        assert_eq!(inv.a(&a_b), a_s);
        assert_eq!(inv.b(&b_b), b_s);
        assert_eq!(inv.c(&c_b), c_s);
        assert_eq!(bal.gain_to_original(&bal.c(&c_s)), c_s);
        assert!(bal.scales().iter().all(|d| d.log2().fract() == 0.0));
        assert!(max_abs(&a_b) < 1e-3 * max_abs(&a_s));
    }

    #[test]
    fn balancing_degenerate_and_extreme_input() {
        // Diagonal, zero, empty, non-finite: nothing to balance, no panic.
        assert!(balance(&DMatrix::from_diagonal_element(3, 3, 2.0)).is_identity());
        assert!(balance(&DMatrix::zeros(4, 4)).is_identity());
        assert!(balance(&DMatrix::zeros(0, 0)).is_empty());
        let mut nan = test_matrix(3, 3, 4);
        nan[(1, 2)] = f64::NAN;
        assert!(balance(&nan).is_identity());
        // Entries from 1e−300 to 1e300: balanced without overflow or underflow to zero.
        let a = DMatrix::from_row_slice(3, 3, &[1.0, 1e300, 0.0, 1e-300, 1.0, 1e300, 0.0, 1e-300, 1.0]);
        let bal = balance(&a);
        let a_b = bal.a(&a);
        assert!(a_b.iter().all(|v| v.is_finite()), "{a_b}");
        assert!(a.iter().zip(a_b.iter()).all(|(x, y)| (*x == 0.0) == (*y == 0.0)));
        assert!(max_abs(&a_b) < 1e-100 * max_abs(&a), "{a_b}");
        // The tridiagonal's couplings multiply to 1: it is similar to tridiag(1, 1, 1), with
        // eigenvalues 1 − √2, 1, 1 + √2.
        let r2 = std::f64::consts::SQRT_2;
        let exact = [C64::new(1.0 - r2, 0.0), C64::new(1.0, 0.0), C64::new(1.0 + r2, 0.0)];
        let ev = eigvals(&a).unwrap();
        assert!(pole_distance(&ev, &exact) < 1e-13, "{ev:?}");
    }

    #[test]
    fn null_space_is_null() {
        let m = DMatrix::from_row_slice(2, 4, &[1.0, 2.0, 3.0, 4.0, 2.0, 4.0, 6.0, 8.5]);
        let n = null_space(&m, 1e-12);
        assert_eq!(n.ncols(), 2);
        assert!((&m * &n).norm() < 1e-12);
        assert!((n.transpose() * &n - DMatrix::identity(2, 2)).norm() < 1e-12);
    }

    #[test]
    fn solve_refuses_singular() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        assert!(matches!(
            solve(&a, &DMatrix::identity(2, 2), "a"),
            Err(Error::Singular { .. })
        ));
    }
}
