//! The complex QZ (generalized Schur) decomposition of a matrix pair, its reordering, and the
//! condition numbers of its generalized eigenvalues — what the Riccati solvers of
//! [`crate::mateqn`] need to find a deflating subspace of a Hamiltonian / symplectic pencil.
//!
//! For a pair `(A, B)` of n×n matrices, [`qz`] computes unitary `Q`, `Z` and upper triangular
//! `S`, `T` with `Qᴴ A Z = S`, `Qᴴ B Z = T`. The generalized eigenvalues are `λᵢ = αᵢ / βᵢ`
//! with `αᵢ = Sᵢᵢ`, `βᵢ = Tᵢᵢ`; `β = 0` is an infinite eigenvalue (singular B), `α = β = 0` a
//! singular pencil.
//!
//! * The decomposition itself is faer's (`faer::linalg::gevd`): a QR factorization of B (done
//!   here with nalgebra), faer's reduction to generalized Hessenberg form and its complex QZ
//!   iteration. faer keeps its reordering private, so the reordering is written here.
//! * [`GeneralizedSchur::swap`] exchanges two adjacent diagonal entries: for the 2×2 pair
//!   `(S_b, T_b)` at rows/columns k, k+1 it takes the right eigenvector `x` of the *second*
//!   eigenvalue, `(β₂ S_b − α₂ T_b) x = 0`, as the first column of a unitary `Z_b`; then
//!   `S_b x` and `T_b x` are parallel (both are multiples of one vector `w`), and a unitary
//!   `Q_b` with first column `w/‖w‖` makes both transformed blocks upper triangular with the
//!   eigenvalues exchanged (the classic construction behind LAPACK's `ztgexc`, derived here from
//!   that identity). `w` is taken from whichever of `S_b x`, `T_b x` is larger relative to its
//!   block, so infinite eigenvalues (`T_b x = 0`) swap as well as finite ones.
//! * [`GeneralizedSchur::reorder`] moves the selected eigenvalues to the leading block by such
//!   swaps (bubbling each one up, keeping the relative order of both groups).
//! * [`GeneralizedSchur::condition`] is the chordal condition number of one eigenvalue,
//!   `κ = ‖x‖ ‖y‖ / √(|yᴴ S x|² + |yᴴ T x|²)` from its right and left eigenvectors of the
//!   triangular pair (Stewart & Sun, *Matrix Perturbation Theory*, §VI.2): a perturbation
//!   `(E, F)` of the pair moves the eigenvalue by at most `κ ‖(E, F)‖` in the chordal metric,
//!   to first order.

use crate::error::{Error, Result};
use crate::linalg::C64;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::gevd::{gen_hessenberg, qz_cplx, ComputeEigenvectors};
use faer::{Auto, Mat, Par};
use nalgebra::DMatrix;

/// A generalized Schur form `Qᴴ (A, B) Z = (S, T)` of a complex matrix pair.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneralizedSchur {
    /// Upper triangular `S = Qᴴ A Z`.
    pub s: DMatrix<C64>,
    /// Upper triangular `T = Qᴴ B Z`.
    pub t: DMatrix<C64>,
    /// Unitary left transformation.
    pub q: DMatrix<C64>,
    /// Unitary right transformation; its leading columns span the deflating subspace of the
    /// leading eigenvalues.
    pub z: DMatrix<C64>,
}

/// The QZ decomposition of a real pair (computed in complex arithmetic).
pub fn qz(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<GeneralizedSchur> {
    qz_complex(&a.map(|v| C64::new(v, 0.0)), &b.map(|v| C64::new(v, 0.0)))
}

/// The complex QZ decomposition `Qᴴ (A, B) Z = (S, T)`, S and T upper triangular.
///
/// Errors: [`Error::Dimension`] unless both are square of one size, [`Error::NonFinite`] for
/// NaN / Inf in the input, [`Error::NoConvergence`] if the QZ iteration produced non-finite
/// numbers.
pub fn qz_complex(a: &DMatrix<C64>, b: &DMatrix<C64>) -> Result<GeneralizedSchur> {
    let n = a.nrows();
    if a.ncols() != n || b.shape() != (n, n) {
        return Err(Error::Dimension(format!(
            "QZ of a {}x{} and a {}x{} matrix (both must be square of one size)",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols()
        )));
    }
    let finite = |m: &DMatrix<C64>| m.iter().all(|z| z.re.is_finite() && z.im.is_finite());
    if !finite(a) || !finite(b) {
        return Err(Error::NonFinite("matrix pair of the QZ decomposition".into()));
    }
    if n == 0 {
        let e = DMatrix::zeros(0, 0);
        return Ok(GeneralizedSchur {
            s: e.clone(),
            t: e.clone(),
            q: e.clone(),
            z: e,
        });
    }
    // B = Q₀ R₀: the Hessenberg reduction needs B upper triangular.
    let qr = b.clone().qr();
    let q0 = qr.q();
    let r0 = qr.r();
    let a0 = q0.adjoint() * a;
    let to_faer = |m: &DMatrix<C64>| Mat::<faer::c64>::from_fn(n, n, |i, j| faer::c64::new(m[(i, j)].re, m[(i, j)].im));
    let mut fa = to_faer(&a0);
    let mut fb = to_faer(&r0.upper_triangle());
    let mut fq = to_faer(&q0);
    let mut fz = Mat::<faer::c64>::identity(n, n);
    let mut alpha = faer::Col::<faer::c64>::zeros(n);
    let mut beta = faer::Col::<faer::c64>::zeros(n);
    let hess: gen_hessenberg::GeneralizedHessenbergParams = Auto::<faer::c64>::auto();
    let schur: faer::linalg::gevd::GeneralizedSchurParams = Auto::<faer::c64>::auto();
    let req = StackReq::any_of(&[
        gen_hessenberg::generalized_hessenberg_scratch::<faer::c64>(n, hess),
        qz_cplx::hessenberg_to_qz_scratch::<faer::c64>(n, Par::Seq, schur),
    ]);
    let mut buf = MemBuffer::new(req);
    let stack = MemStack::new(&mut buf);
    gen_hessenberg::generalized_hessenberg(
        fa.as_mut(),
        fb.as_mut(),
        Some(fq.as_mut()),
        Some(fz.as_mut()),
        Par::Seq,
        stack,
        hess,
    );
    qz_cplx::hessenberg_to_qz(
        fa.as_mut(),
        fb.as_mut(),
        Some(fq.as_mut()),
        Some(fz.as_mut()),
        alpha.as_mut(),
        beta.as_mut(),
        ComputeEigenvectors::Yes,
        Par::Seq,
        schur,
        stack,
    );
    let from_faer = |m: &Mat<faer::c64>, upper: bool| {
        DMatrix::from_fn(n, n, |i, j| {
            if upper && i > j {
                C64::new(0.0, 0.0)
            } else {
                let z = m[(i, j)];
                C64::new(z.re, z.im)
            }
        })
    };
    let out = GeneralizedSchur {
        s: from_faer(&fa, true),
        t: from_faer(&fb, true),
        q: from_faer(&fq, false),
        z: from_faer(&fz, false),
    };
    if [&out.s, &out.t, &out.q, &out.z].iter().any(|m| !finite(m)) {
        return Err(Error::NoConvergence {
            what: "QZ iteration",
            iterations: 0,
        });
    }
    Ok(out)
}

/// Unitary 2×2 matrix `[v₁ −v̄₂; v₂ v̄₁] / ‖v‖` whose first column is `v/‖v‖` (identity for
/// `v = 0`).
fn unitary_with_first_column(v1: C64, v2: C64) -> [[C64; 2]; 2] {
    let r = v1.norm().hypot(v2.norm());
    if r == 0.0 || !r.is_finite() {
        let (o, z) = (C64::new(1.0, 0.0), C64::new(0.0, 0.0));
        return [[o, z], [z, o]];
    }
    let (a, b) = (v1 / r, v2 / r);
    [[a, -b.conj()], [b, a.conj()]]
}

impl GeneralizedSchur {
    /// Size n of the pair.
    pub fn dim(&self) -> usize {
        self.s.nrows()
    }

    /// `(αᵢ, βᵢ)`: the eigenvalues are `αᵢ / βᵢ`, in the order of the diagonal.
    pub fn alpha_beta(&self) -> Vec<(C64, C64)> {
        (0..self.dim()).map(|i| (self.s[(i, i)], self.t[(i, i)])).collect()
    }

    /// Exchanges the diagonal entries k and k+1 (k + 1 < n) by a unitary equivalence, updating
    /// Q and Z so that `Qᴴ (A, B) Z = (S, T)` still holds.
    pub fn swap(&mut self, k: usize) {
        let n = self.dim();
        assert!(k + 1 < n, "swap({k}) in a pair of size {n}");
        let (s11, s12, s22) = (self.s[(k, k)], self.s[(k, k + 1)], self.s[(k + 1, k + 1)]);
        let (t11, t12, t22) = (self.t[(k, k)], self.t[(k, k + 1)], self.t[(k + 1, k + 1)]);
        // Right eigenvector of the second eigenvalue (α₂, β₂) = (s22, t22) of the block:
        // the first row of β₂ S_b − α₂ T_b is (m11, m12), the second is zero.
        let m11 = t22 * s11 - s22 * t11;
        let m12 = t22 * s12 - s22 * t12;
        if m11.norm() == 0.0 && m12.norm() == 0.0 {
            return; // equal eigenvalues (or a singular block): nothing to exchange
        }
        let zb = unitary_with_first_column(-m12, m11);
        let (x1, x2) = (zb[0][0], zb[1][0]);
        // S_b x and T_b x are parallel; take the better-determined one.
        let sx = (s11 * x1 + s12 * x2, s22 * x2);
        let tx = (t11 * x1 + t12 * x2, t22 * x2);
        let ns = (s11.norm().hypot(s12.norm()).hypot(s22.norm())).max(f64::MIN_POSITIVE);
        let nt = (t11.norm().hypot(t12.norm()).hypot(t22.norm())).max(f64::MIN_POSITIVE);
        let w = if sx.0.norm().hypot(sx.1.norm()) / ns >= tx.0.norm().hypot(tx.1.norm()) / nt {
            sx
        } else {
            tx
        };
        let qb = unitary_with_first_column(w.0, w.1);
        // Rows k, k+1 of S and T (columns k..n) ← Q_bᴴ · rows.
        for m in [&mut self.s, &mut self.t] {
            for j in k..n {
                let (u, v) = (m[(k, j)], m[(k + 1, j)]);
                m[(k, j)] = qb[0][0].conj() * u + qb[1][0].conj() * v;
                m[(k + 1, j)] = qb[0][1].conj() * u + qb[1][1].conj() * v;
            }
        }
        // Columns k, k+1 of S, T (rows 0..=k+1), Q and Z (all rows) ← columns · Z_b (Q_b).
        let rot_cols = |m: &mut DMatrix<C64>, rows: usize, g: &[[C64; 2]; 2]| {
            for i in 0..rows {
                let (u, v) = (m[(i, k)], m[(i, k + 1)]);
                m[(i, k)] = u * g[0][0] + v * g[1][0];
                m[(i, k + 1)] = u * g[0][1] + v * g[1][1];
            }
        };
        rot_cols(&mut self.s, k + 2, &zb);
        rot_cols(&mut self.t, k + 2, &zb);
        rot_cols(&mut self.z, n, &zb);
        rot_cols(&mut self.q, n, &qb);
        self.s[(k + 1, k)] = C64::new(0.0, 0.0);
        self.t[(k + 1, k)] = C64::new(0.0, 0.0);
    }

    /// Moves the eigenvalues for which `select(α, β)` holds to the leading diagonal positions
    /// (both groups keep their relative order) and returns how many there are.
    pub fn reorder(&mut self, select: impl Fn(C64, C64) -> bool) -> usize {
        let n = self.dim();
        let mut next = 0;
        for i in 0..n {
            if select(self.s[(i, i)], self.t[(i, i)]) {
                for k in (next..i).rev() {
                    self.swap(k);
                }
                next += 1;
            }
        }
        next
    }

    /// Chordal condition number `κ = ‖x‖ ‖y‖ / √(|yᴴSx|² + |yᴴTx|²)` of the eigenvalue at
    /// diagonal position k (x, y its right and left eigenvectors of the triangular pair).
    /// A repeated eigenvalue gets a large but finite κ (tiny pivots are bounded below by
    /// `ε ‖(S, T)‖`, as in eigenvector back substitution).
    pub fn condition(&self, k: usize) -> f64 {
        let n = self.dim();
        let (a, b) = (self.s[(k, k)], self.t[(k, k)]);
        // M = β S − α T, singular at position k.
        let mm = |i: usize, j: usize| b * self.s[(i, j)] - a * self.t[(i, j)];
        let scale = (self.s.norm().powi(2) + self.t.norm().powi(2)).sqrt() * (a.norm().hypot(b.norm()));
        let small = (f64::EPSILON * scale).max(f64::MIN_POSITIVE);
        let pivot = |i: usize| {
            let d = mm(i, i);
            if d.norm() < small {
                C64::new(small, 0.0)
            } else {
                d
            }
        };
        // Right: x_k = 1, x_j = 0 for j > k, back substitution for i < k.
        let mut x = vec![C64::new(0.0, 0.0); n];
        x[k] = C64::new(1.0, 0.0);
        for i in (0..k).rev() {
            let mut acc = C64::new(0.0, 0.0);
            for (j, xj) in x.iter().enumerate().take(k + 1).skip(i + 1) {
                acc += mm(i, j) * xj;
            }
            x[i] = -acc / pivot(i);
        }
        // Left: yᴴ M = 0 with y_k = 1, y_j = 0 for j < k; solve for w = ȳ forward.
        let mut w = vec![C64::new(0.0, 0.0); n];
        w[k] = C64::new(1.0, 0.0);
        for i in k + 1..n {
            let mut acc = C64::new(0.0, 0.0);
            for (j, wj) in w.iter().enumerate().take(i).skip(k) {
                acc += wj * mm(j, i);
            }
            w[i] = -acc / pivot(i);
        }
        // With x_k = y_k = 1 and both triangular, yᴴ S x = α and yᴴ T x = β.
        let nx = x.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
        let ny = w.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
        let den = a.norm().hypot(b.norm());
        if den == 0.0 {
            f64::INFINITY
        } else {
            nx * ny / den
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rand_mat(rng: &mut ChaCha8Rng, n: usize) -> DMatrix<f64> {
        DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0))
    }

    fn to_c(m: &DMatrix<f64>) -> DMatrix<C64> {
        m.map(|v| C64::new(v, 0.0))
    }

    /// ‖Qᴴ A Z − S‖, ‖Qᴴ B Z − T‖ (relative), unitarity of Q, Z and exact triangularity.
    fn check_form(g: &GeneralizedSchur, a: &DMatrix<f64>, b: &DMatrix<f64>) {
        let n = g.dim();
        let (ac, bc) = (to_c(a), to_c(b));
        let ra = (g.q.adjoint() * &ac * &g.z - &g.s).norm() / ac.norm().max(1e-300);
        let rb = (g.q.adjoint() * &bc * &g.z - &g.t).norm() / bc.norm().max(1e-300);
        assert!(ra < 1e-13 && rb < 1e-13, "reconstruction {ra:e} {rb:e}");
        let eye = DMatrix::<C64>::identity(n, n);
        assert!((g.q.adjoint() * &g.q - &eye).norm() < 1e-13);
        assert!((g.z.adjoint() * &g.z - &eye).norm() < 1e-13);
        for j in 0..n {
            for i in j + 1..n {
                assert_eq!(g.s[(i, j)], C64::new(0.0, 0.0));
                assert_eq!(g.t[(i, j)], C64::new(0.0, 0.0));
            }
        }
    }

    fn sorted_eigs(g: &GeneralizedSchur) -> Vec<C64> {
        let mut e: Vec<C64> = g.alpha_beta().iter().map(|(a, b)| a / b).collect();
        e.sort_by(|x, y| x.re.total_cmp(&y.re).then(x.im.total_cmp(&y.im)));
        e
    }

    #[test]
    fn decomposition_and_reordering_random_pairs() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for n in [1, 2, 3, 7, 20, 40] {
            let (a, b) = (rand_mat(&mut rng, n), rand_mat(&mut rng, n));
            let mut g = qz(&a, &b).unwrap();
            check_form(&g, &a, &b);
            let before = sorted_eigs(&g);
            // det(A − λB) = 0 at each eigenvalue: smallest singular value of A − λB tiny.
            for l in &before {
                let m = to_c(&a) - to_c(&b) * *l;
                let sv = m.svd(false, false).singular_values;
                let scale = a.norm() + l.norm() * b.norm();
                assert!(sv.min() < 1e-12 * scale, "n = {n}: λ = {l}, σ_min {:e}", sv.min());
            }
            let inside = |x: C64, y: C64| x.norm() < y.norm();
            let k = g.reorder(inside);
            check_form(&g, &a, &b);
            let ab = g.alpha_beta();
            assert!(ab[..k].iter().all(|&(x, y)| inside(x, y)));
            assert!(ab[k..].iter().all(|&(x, y)| !inside(x, y)));
            let mut after = sorted_eigs(&g);
            for x in &before {
                let (j, d) = after
                    .iter()
                    .enumerate()
                    .map(|(j, y)| (j, (x - y).norm()))
                    .min_by(|p, q| p.1.total_cmp(&q.1))
                    .unwrap();
                assert!(d <= 1e-10 * (1.0 + x.norm()), "n = {n}: {x} lost ({d:e})");
                after.swap_remove(j);
            }
        }
    }

    #[test]
    fn swap_exchanges_finite_and_infinite_eigenvalues() {
        // B singular: an infinite eigenvalue (β = 0) among finite ones.
        let a = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 0.5, 0.0, 3.0, -1.0, 0.0, 0.0, 0.25]);
        let b = DMatrix::from_row_slice(3, 3, &[1.0, 0.3, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
        let mut g = qz(&a, &b).unwrap();
        let inf = g.alpha_beta().iter().filter(|(_, y)| y.norm() < 1e-14).count();
        assert_eq!(inf, 1);
        for k in [0, 1, 0, 1, 1] {
            let (e0, e1) = (g.alpha_beta()[k], g.alpha_beta()[k + 1]);
            g.swap(k);
            check_form(&g, &a, &b);
            let (f0, f1) = (g.alpha_beta()[k], g.alpha_beta()[k + 1]);
            // Same eigenvalues, exchanged (compared as points of the projective line).
            let same = |p: (C64, C64), q: (C64, C64)| {
                (p.0 * q.1 - p.1 * q.0).norm() < 1e-13 * (1.0 + p.0.norm()) * (1.0 + q.0.norm())
            };
            assert!(same(e0, f1) && same(e1, f0), "swap {k}: {e0:?} {e1:?} -> {f0:?} {f1:?}");
        }
        // Move the infinite eigenvalue last, the one at 1/4 first.
        let k = g.reorder(|x, y| y.norm() > 1e-14 && (x / y - C64::new(0.25, 0.0)).norm() < 1e-12);
        assert_eq!(k, 1);
        check_form(&g, &a, &b);
        assert!(g.alpha_beta()[2].1.norm() > 1e-14 || g.alpha_beta()[1].1.norm() > 1e-14);
    }

    #[test]
    fn condition_numbers_of_known_pairs() {
        // Diagonal pair: x = y = e_k, κ = 1/√(|α|² + |β|²).
        let s = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
            C64::new(2.0, 0.0),
            C64::new(0.0, 1.0),
        ]));
        let t = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
            C64::new(1.0, 0.0),
            C64::new(3.0, 0.0),
        ]));
        let e = DMatrix::<C64>::identity(2, 2);
        let g = GeneralizedSchur {
            s,
            t,
            q: e.clone(),
            z: e,
        };
        assert!((g.condition(0) - 1.0 / 5f64.sqrt()).abs() < 1e-15);
        assert!((g.condition(1) - 1.0 / 10f64.sqrt()).abs() < 1e-15);
        // Nearly defective: S = [1 c; 0 1+γ], T = I. For λ = 1: x = e₁, y = (1, −c/γ)ᴴ-direction,
        // κ = √(1 + |c/γ|²) / √2; for λ = 1+γ the same by symmetry.
        let (c, gam) = (3.0, 1e-6);
        let s = DMatrix::from_row_slice(2, 2, &[1.0, c, 0.0, 1.0 + gam]).map(|v| C64::new(v, 0.0));
        let e = DMatrix::<C64>::identity(2, 2);
        let g = GeneralizedSchur {
            s,
            t: e.clone(),
            q: e.clone(),
            z: e,
        };
        let want0 = (1.0 + (c / gam).powi(2)).sqrt() / 2f64.sqrt();
        let want1 = (1.0 + (c / gam).powi(2)).sqrt() / (1.0 + (1.0 + gam).powi(2)).sqrt();
        assert!(
            (g.condition(0) / want0 - 1.0).abs() < 1e-8,
            "{} vs {want0}",
            g.condition(0)
        );
        assert!(
            (g.condition(1) / want1 - 1.0).abs() < 1e-8,
            "{} vs {want1}",
            g.condition(1)
        );
    }

    #[test]
    fn bad_input() {
        assert!(matches!(
            qz(&DMatrix::zeros(2, 3), &DMatrix::zeros(2, 2)),
            Err(Error::Dimension(_))
        ));
        let mut a = DMatrix::<f64>::identity(2, 2);
        a[(0, 1)] = f64::NAN;
        assert!(matches!(qz(&a, &DMatrix::identity(2, 2)), Err(Error::NonFinite(_))));
        let g = qz(&DMatrix::zeros(0, 0), &DMatrix::zeros(0, 0)).unwrap();
        assert_eq!(g.dim(), 0);
    }
}
