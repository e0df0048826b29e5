//! Updating an upper-triangular factor with a block of new rows: given R (n×n, upper
//! triangular) and B (k×n), find R′ upper triangular with R′ᵀR′ = RᵀR + BᵀB, i.e. the R of
//! the QR factorization of [R; B], without forming either Gram matrix.
//!
//! Householder QR of [R; B] that uses the structure of the stacked matrix (Golub & Van Loan,
//! *Matrix Computations*, 4th ed., §5.2 and §6.5.3 on updating the QR factorization): the
//! reflector of column j acts only on row j of R and on the k rows of B, so it is
//! v = [e_j; v_B] and costs 4k flops per trailing column. Columns are taken in panels of
//! 8 (`PANEL`), factored one reflector at a time (level 2); the reflectors of a panel are then
//! accumulated into the compact WY form I − V T Vᵀ (Schreiber & Van Loan 1989; GVL §5.1.7)
//! and applied to the trailing columns as matrix products (level 3, matrixmultiply's
//! kernels, with strides instead of copies). With V = [I; V_B] (one unit per column in the
//! rows of R), Vᵀ V reduces to V_Bᵀ V_B off the diagonal. The cost is ≈ 2·k·n² flops.
//!
//! nalgebra's QR works on the whole (n + k)×n matrix with level-2 reflections and does not
//! know that R is already triangular; no crate we depend on offers this update, so it is
//! written here (from the formulas above), with matrixmultiply's `dgemm` for level 3.

use nalgebra::DMatrix;

/// Columns per panel (8 was the fastest of 8…96 for 81 columns and 256-row blocks: the
/// panel is factored with level-2 reflections, which cost more than the matrix products).
const PANEL: usize = 8;

/// R ← R′ with R′ᵀR′ = RᵀR + B[..rows]ᵀ B[..rows] (the first `rows` rows of `b`, which are
/// overwritten). `r` must be square and upper triangular (its strict lower part is ignored
/// and left as it is), `b` must have as many columns as `r`.
pub fn update(r: &mut DMatrix<f64>, b: &mut DMatrix<f64>, rows: usize) {
    let n = r.ncols();
    debug_assert_eq!(r.nrows(), n);
    debug_assert_eq!(b.ncols(), n);
    let rows = rows.min(b.nrows());
    if rows == 0 || n == 0 {
        return;
    }
    let mut tau = vec![0.0f64; n];
    let mut j0 = 0;
    while j0 < n {
        let j1 = (j0 + PANEL).min(n);
        leaf(r, b, rows, j0, j1, &mut tau);
        apply(r, b, rows, j0, j1, n, &tau);
        j0 = j1;
    }
}

/// The level-2 leaf, compiled for AVX2 + FMA when the CPU has them (the loops then vectorize
/// 4-wide with fused multiply–adds; the default x86-64 target has only SSE2).
fn leaf(r: &mut DMatrix<f64>, b: &mut DMatrix<f64>, rows: usize, j0: usize, j1: usize, tau: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports the features the function is compiled for.
            unsafe { leaf_avx2(r, b, rows, j0, j1, tau) };
            return;
        }
    }
    leaf_impl(r, b, rows, j0, j1, tau)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn leaf_avx2(r: &mut DMatrix<f64>, b: &mut DMatrix<f64>, rows: usize, j0: usize, j1: usize, tau: &mut [f64]) {
    leaf_impl(r, b, rows, j0, j1, tau)
}

/// Σ a_i b_i with eight independent partial sums (so that it vectorizes).
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] = x[l].mul_add(y[l], acc[l]);
        }
    }
    let mut s = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
    for (x, y) in ra.iter().zip(rb) {
        s = x.mul_add(*y, s);
    }
    s
}

/// Level 2: the reflectors of columns j0..j1 one by one.
#[inline(always)]
fn leaf_impl(r: &mut DMatrix<f64>, b: &mut DMatrix<f64>, rows: usize, j0: usize, j1: usize, tau: &mut [f64]) {
    let ldb = b.nrows();
    for j in j0..j1 {
        let (head, tail) = b.as_mut_slice().split_at_mut((j + 1) * ldb);
        let vj = &mut head[j * ldb..j * ldb + rows];
        let sigma = dot(vj, vj);
        if sigma == 0.0 {
            tau[j] = 0.0;
            continue;
        }
        let x0 = r[(j, j)];
        let beta = -(x0.hypot(sigma.sqrt())).copysign(x0);
        tau[j] = (beta - x0) / beta;
        let scale = 1.0 / (x0 - beta);
        vj.iter_mut().for_each(|v| *v *= scale);
        r[(j, j)] = beta;
        let t = tau[j];
        for c in j + 1..j1 {
            let bc = &mut tail[(c - j - 1) * ldb..(c - j - 1) * ldb + rows];
            let s = t * (r[(j, c)] + dot(vj, bc));
            r[(j, c)] -= s;
            bc.iter_mut()
                .zip(vj.iter())
                .for_each(|(b, v)| *b = (-s).mul_add(*v, *b));
        }
    }
}

/// Applies the reflectors of columns j0..j1 (stored: v_B in those columns of `b`, τ) to the
/// columns j1..c1, in the compact WY form I − V T Vᵀ, V = [I; V_B]:
/// Y = Tᵀ (R[j0..j1, ·] + V_Bᵀ B[·]); R[j0..j1, ·] −= Y; B[·] −= V_B Y.
fn apply(r: &mut DMatrix<f64>, b: &mut DMatrix<f64>, rows: usize, j0: usize, j1: usize, c1: usize, tau: &[f64]) {
    let (w, rest) = (j1 - j0, c1 - j1);
    if rest == 0 {
        return;
    }
    let ldb = b.nrows();
    let (ldr, ldb_i) = (r.nrows() as isize, ldb as isize);
    // T (w×w, upper): T_jj = τ_j, T[..j, j] = −τ_j T[..j, ..j] (V_Bᵀ V_B)[..j, j] (the units of
    // V in the rows of R are in different rows, so Vᵀ V = V_Bᵀ V_B off the diagonal).
    let mut g = DMatrix::<f64>::zeros(w, w);
    let mut y = r.view((j0, j1), (w, rest)).into_owned();
    let bp = b.as_mut_ptr();
    // SAFETY: all pointers address elements inside `b` (rows × columns j0..c1 of a column-major
    // matrix with leading dimension ldb ≥ rows), `g` and `y` with the given strides; the
    // read-only V_B (columns j0..j1) and the written trailing columns (j1..c1) do not overlap.
    unsafe {
        let vb = bp.add(j0 * ldb) as *const f64;
        let trail = bp.add(j1 * ldb);
        // G = V_Bᵀ V_B; Y = R[j0..j1, j1..c1] + V_Bᵀ B[.., j1..c1].
        matrixmultiply::dgemm(
            w,
            rows,
            w,
            1.0,
            vb,
            ldb_i,
            1,
            vb,
            1,
            ldb_i,
            0.0,
            g.as_mut_ptr(),
            1,
            w as isize,
        );
        matrixmultiply::dgemm(
            w,
            rows,
            rest,
            1.0,
            vb,
            ldb_i,
            1,
            trail,
            1,
            ldb_i,
            1.0,
            y.as_mut_ptr(),
            1,
            w as isize,
        );
        let mut t = DMatrix::<f64>::zeros(w, w);
        for j in 0..w {
            let tj = tau[j0 + j];
            t[(j, j)] = tj;
            if tj == 0.0 {
                continue;
            }
            for i in 0..j {
                let s: f64 = (i..j).map(|l| t[(i, l)] * g[(l, j)]).sum();
                t[(i, j)] = -tj * s;
            }
        }
        // TY = Tᵀ Y; R[j0..j1, j1..c1] −= TY; B[.., j1..c1] −= V_B TY.
        let mut ty = DMatrix::<f64>::zeros(w, rest);
        matrixmultiply::dgemm(
            w,
            w,
            rest,
            1.0,
            t.as_ptr(),
            w as isize,
            1,
            y.as_ptr(),
            1,
            w as isize,
            0.0,
            ty.as_mut_ptr(),
            1,
            w as isize,
        );
        let rp = r.as_mut_ptr().add(j1 * ldr as usize + j0);
        for c in 0..rest {
            for i in 0..w {
                *rp.offset(c as isize * ldr + i as isize) -= ty[(i, c)];
            }
        }
        matrixmultiply::dgemm(
            rows,
            w,
            rest,
            -1.0,
            vb,
            1,
            ldb_i,
            ty.as_ptr(),
            1,
            w as isize,
            1.0,
            trail,
            1,
            ldb_i,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        }
    }

    /// Updating in blocks of several sizes gives a triangular R whose Gram equals that of all
    /// rows, and R equals nalgebra's QR of the whole matrix up to the signs of its rows.
    #[test]
    fn blocks_equal_one_qr() {
        let mut rnd = lcg(3);
        for n in [1usize, 5, 16, 17, 40] {
            let rows = 300;
            let a = DMatrix::from_fn(rows, n, |_, _| rnd());
            let mut r = DMatrix::<f64>::zeros(n, n);
            let mut start = 0;
            for (i, size) in [1usize, 7, 64, 3, 100].iter().cycle().enumerate() {
                if start >= rows || i > 100 {
                    break;
                }
                let k = (*size).min(rows - start);
                let mut b = DMatrix::from_fn(k + 2, n, |i, j| if i < k { a[(start + i, j)] } else { 1e3 });
                update(&mut r, &mut b, k);
                start += k;
            }
            let want = a.clone().qr().r();
            for i in 0..n {
                let s = if (r[(i, i)] > 0.0) == (want[(i, i)] > 0.0) {
                    1.0
                } else {
                    -1.0
                };
                for j in 0..n {
                    let got = if j >= i { s * r[(i, j)] } else { 0.0 };
                    assert!(
                        (got - want[(i, j)]).abs() < 1e-12,
                        "n {n}: R[{i},{j}] {got} vs {}",
                        want[(i, j)]
                    );
                }
            }
        }
    }

    /// A zero column in the block leaves the corresponding row of R alone.
    #[test]
    fn zero_columns() {
        let mut r = DMatrix::from_row_slice(3, 3, &[2.0, 1.0, 0.5, 0.0, 3.0, 1.0, 0.0, 0.0, 1.0]);
        let before = r.clone();
        let mut b = DMatrix::from_row_slice(2, 3, &[0.0, 0.0, 1.0, 0.0, 0.0, 2.0]);
        update(&mut r, &mut b, 2);
        assert_eq!(r.view((0, 0), (2, 3)), before.view((0, 0), (2, 3)));
        assert!((r[(2, 2)].abs() - 6f64.sqrt()).abs() < 1e-14);
    }
}
