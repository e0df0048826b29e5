//! The open-loop methods CVA and PO-MOESP, from the same [`StackFactor`] as SSARX. They
//! differ only in the weighting of step 3 (Van Overschee & De Moor, "A unifying theorem for
//! three subspace system identification algorithms", Automatica 31(12), 1995: N4SID, MOESP
//! and CVA are one SVD with different weights).
//!
//! 1. **Projection.** Z = y_f − (y_f | u_f) and P_c = p − (p | u_f), the future outputs and
//!    the past with the future inputs projected out (least squares on u_f). In open loop the
//!    noise in y_f is uncorrelated with u_f and with the past, so Z's correlation with P_c
//!    is that of Γ_f x(k): the oblique projection O = Z P_cᵀ(P_c P_cᵀ)⁻¹ p of y_f along u_f
//!    onto the past is Γ_f X̂, Γ_f = [C; CA; …; CA^{f−1}] the extended observability matrix and
//!    X̂ a Kalman-filter state sequence (Van Overschee & De Moor 1994).
//! 2. **Canonical correlations** of Z and P_c (square-root data, as in [`super`]): Q_zᵀQ_p =
//!    U S Vᵀ, with R Zᵀ = Q_z R_z, R P_cᵀ = Q_p R_p. They choose the order (Bauer's SVC) for
//!    both methods.
//! 3. **Column space of Γ_f.** The data of the projection of Z onto the span of P_c are
//!    Q_p (Q_pᵀ Q_z R_z), so its left singular vectors come from the small matrix
//!    R_zᵀ Q_zᵀ Q_p. *PO-MOESP* (M. Verhaegen, "Identification of the deterministic part of
//!    MIMO state space models given in innovations form from input-output data",
//!    Automatica 30(1), 1994): the SVD of that matrix, unweighted (its R₃₂ block),
//!    Γ̂ = U_n S_n^{1/2}. *CVA* (W. E. Larimore, "Canonical variate analysis in identification,
//!    filtering, and adaptive control", IEEE CDC 1990): the same SVD weighted on the left by
//!    (Z Zᵀ)^{−1/2}, which is the SVD of Q_zᵀQ_p of step 2, and Γ̂ = R_zᵀ U_n S_n^{1/2} (the
//!    weight undone; any square root of Z Zᵀ gives the same Γ̂).
//! 4. **A and C** from the shift invariance of Γ̂ (Kung 1978; Verhaegen 1994): C is its first
//!    block row, A the least-squares solution of Γ̂_↑ A = Γ̂_↓ (Γ̂ without its last, first
//!    block row).
//! 5. **B and D** by linear least squares over whole windows of L = p + f samples: the stacked
//!    outputs are y_L(k) = Γ_L x(k − p) + T_L(B, D) u_L(k) + noise, Γ_L from A, C and T_L
//!    the block-Toeplitz matrix of D, CB, CAB, …, linear in (B, D). The unknown initial state
//!    of every window is projected out with Π = I − Γ_L Γ_L⁺ (as in Verhaegen 1994, there on
//!    the future block only), so min Σ_k ‖Π (y_L(k) − T_L(B, D) u_L(k))‖² is a regression of a
//!    map of the window on maps of the window, solved from the factor: the q × Lm data of
//!    the target and of each regressor are stacked into one tall least-squares problem,
//!    triangularized column block by column block ([`crate::qrupdate`]) so that only
//!    q·(number of parameters) numbers are held at a time. Consistent in open loop (u is
//!    uncorrelated with the noise); no truncation, since each window's initial state is free.
//! 6. **K and the innovation covariance** from the state sequence X̂ = Γ̂⁺ O and the shifted
//!    one (from p(k+1)): the residuals w = x̂(k+1) − A x̂ − B u, e = y − C x̂ − D u have the
//!    covariance [Q S; Sᵀ R], and the steady Kalman filter of (A, C, Q, R, S) — the
//!    stabilizing solution of the filter Riccati equation, [`washout_core::mateqn::dkalman`]
//!    — gives K and the innovation covariance C P Cᵀ + R, so A − KC is stable (Van Overschee
//!    & De Moor, *Subspace Identification for Linear Systems*, Kluwer 1996, §4.3). When the
//!    Riccati equation has no stabilizing solution, K = S R⁻¹ (the regression of w on e) and R.
//!
//! Why A comes from shift invariance and not from a regression of the state sequence (as
//! this crate's earlier CVA did, and SIPPY's CVA and MOESP and nfoursid do): the regression
//! x̂(k+1) on [x̂(k), u(k)] is collinear when the input is predictable from the past — on the
//! DaISy robot-arm record (a periodic sine sweep) it gave simulation fits from −25 % to 90 %
//! depending on order and horizons, and unstable A at horizons other than p = f = 20 —
//! while Γ's shift invariance does not involve u. The earlier CVA was worse still: its
//! regression of x̂(k+1) on [x̂(k), u(k), e(k)] (the innovation form of SSARX's step 5)
//! determines A − KC and leaves A = (A − KC) + KC unconstrained, which gave unstable models
//! on the heat exchanger at every order ≥ 4.

use super::{cca, order, stack, Scaled};
use crate::arx::{self, least_squares, past_rows, selector, u_rows, y_rows};
use crate::cov::StackFactor;
use crate::error::{IdentError, Result};
use crate::qrupdate;
use crate::subspace::{Method, Options};
use nalgebra::DMatrix;

/// CVA or PO-MOESP (by `opts.method`) in the scaled units of the factor.
pub(super) fn estimate(cov: &StackFactor, opts: &Options) -> Result<Scaled> {
    let (m, r, f) = (cov.m, cov.r, cov.future);
    let q = cov.factor.nrows();
    let name = if opts.method == Method::Cva { "CVA" } else { "MOESP" };
    if f < 2 {
        return Err(IdentError::Settings(format!(
            "{name} needs a future horizon of at least 2 (A comes from the shift invariance of the observability matrix), got {f}"
        )));
    }
    let yf = selector(&(0..f as isize).flat_map(|o| y_rows(cov, o)).collect::<Vec<_>>(), q);
    let uf = selector(&(0..f as isize).flat_map(|o| u_rows(cov, o)).collect::<Vec<_>>(), q);
    let pmap = selector(&past_rows(cov, 0), q);
    let p1map = selector(&past_rows(cov, 1), q);
    // Step 1: Z = y_f − (y_f | u_f), P_c = p − (p | u_f).
    let (z, pc, regression_cond) = if r == 0 {
        (yf.clone(), pmap.clone(), 1.0)
    } else {
        let both = stack(&yf, &pmap);
        let fit = least_squares(cov, &both, &uf, 0.0, &format!("the future inputs ({name})"))?;
        let removed = &both - &fit.theta * &uf;
        let (ny, np) = (yf.nrows(), pmap.nrows());
        (
            removed.rows(0, ny).into_owned(),
            removed.rows(ny, np).into_owned(),
            fit.condition,
        )
    };
    // Step 2: canonical correlations and the order (at most (f − 1)·m for the shift).
    let cc = cca(
        cov,
        &z,
        &pc,
        "the covariance of the future outputs given the future inputs",
    )?;
    let nmax = opts.max_order.min(cc.correlations.len()).min((f - 1) * m);
    if let Some(n) = opts.order {
        if n > (f - 1) * m {
            return Err(IdentError::Settings(format!(
                "order {n} needs a future horizon of at least {} for {name} (shift invariance: n <= (f - 1) m)",
                n.div_ceil(m) + 1
            )));
        }
    }
    let (criterion, best, n) = order(&cc.correlations, opts, m, r, cov.windows, nmax)?;
    // Step 3: Γ̂ from the (weighted) SVD. M = R_zᵀ Q_zᵀ Q_p, so 𝒵ᵀ𝒫_c = M R_p.
    let sqrt_w = (cov.windows as f64).sqrt();
    let zp = cc.q_z.tr_mul(&cc.q_p);
    let mmat = cc.r_z.tr_mul(&zp);
    let gamma = match opts.method {
        Method::Cva => {
            let un = cc.u.columns(0, n).into_owned();
            let half = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
                n,
                cc.correlations[..n].iter().map(|s| s.sqrt()),
            ));
            cc.r_z.tr_mul(&un) * half / sqrt_w
        }
        _ => {
            let (u, s) = sorted_left_svd(&(&mmat / sqrt_w))?;
            let mut g = u.columns(0, n).into_owned();
            for (j, sj) in s.iter().take(n).enumerate() {
                g.column_mut(j).scale_mut(sj.sqrt());
            }
            g
        }
    };
    // Step 4: C and A (shift invariance).
    let c = gamma.rows(0, m).into_owned();
    let up = gamma.rows(0, (f - 1) * m).into_owned();
    let down = gamma.rows(m, (f - 1) * m).into_owned();
    let a = solve_ls(&up, &down, "the shift invariance of the observability matrix (A)")?;
    // Step 5: B and D over whole windows.
    let (b, d) = input_matrices(cov, &a, &c, opts.feedthrough, name)?;
    // Step 6: state sequence X̂ = Γ̂⁺ L p, L = 𝒵ᵀ𝒫_c (𝒫_cᵀ𝒫_c)⁻¹ = M R_p⁻ᵀ.
    let lt = cc
        .rp
        .solve_upper_triangular(&mmat.transpose())
        .ok_or_else(|| IdentError::SingularCovariance("the factor of the past (conditioned on u_f)".into()))?;
    let gpinv = pinv(&gamma, "the observability matrix")?;
    let tx = gpinv * lt.transpose();
    let (xmap, x1map) = (&tx * &pmap, &tx * &p1map);
    let y0 = selector(&y_rows(cov, 0), q);
    let u0 = selector(&u_rows(cov, 0), q);
    let w = &x1map - &a * &xmap - &b * &u0;
    let e = &y0 - &c * &xmap - &d * &u0;
    let res = cov.data(&stack(&w, &e));
    let rc = res.tr_mul(&res) / cov.windows as f64;
    let rc = (&rc + rc.transpose()) * 0.5;
    let qn = rc.view((0, 0), (n, n)).into_owned();
    let sn = rc.view((0, n), (n, m)).into_owned();
    let rn = rc.view((n, n), (m, m)).into_owned();
    let (k, noise) = match washout_core::mateqn::dkalman(&a, &c, &qn, &rn, Some(&sn)) {
        Ok(kal) => {
            let noise = &c * &kal.p * c.transpose() + &rn;
            (-kal.l, noise)
        }
        Err(_) => {
            // No stabilizing solution: the regression gain S R⁻¹.
            let k = washout_core::linalg::solve_right(&sn, &rn, "the output residual covariance")?;
            (k, rn)
        }
    };
    Ok(Scaled {
        a,
        b,
        c,
        d,
        k,
        noise,
        correlations: cc.correlations,
        criterion,
        best,
        nmax,
        regression_cond,
        past_cond: cc.past_cond,
    })
}

/// Left singular vectors and singular values, sorted by decreasing singular value.
fn sorted_left_svd(a: &DMatrix<f64>) -> Result<(DMatrix<f64>, Vec<f64>)> {
    let svd = a.clone().svd(true, false);
    let u = svd
        .u
        .ok_or_else(|| IdentError::SingularCovariance("SVD of the projected future failed".into()))?;
    let s = &svd.singular_values;
    let mut idx: Vec<usize> = (0..s.len()).collect();
    idx.sort_by(|&i, &j| s[j].total_cmp(&s[i]));
    Ok((
        DMatrix::from_fn(u.nrows(), idx.len(), |i, j| u[(i, idx[j])]),
        idx.iter().map(|&i| s[i]).collect(),
    ))
}

/// Least squares X with A X ≈ B (A of full column rank), by SVD.
fn solve_ls(a: &DMatrix<f64>, b: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    let cond = arx::condition(a);
    if cond.is_nan() || cond > arx::MAX_CONDITION {
        return Err(IdentError::SingularCovariance(format!(
            "{what}: the matrix has condition number {cond:.1e} (limit {:.0e})",
            arx::MAX_CONDITION
        )));
    }
    a.clone()
        .svd(true, true)
        .solve(b, 0.0)
        .map_err(|e| IdentError::Internal(format!("{what}: {e}")))
}

/// Moore–Penrose pseudo-inverse of a matrix of full column rank.
fn pinv(a: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    solve_ls(a, &DMatrix::identity(a.nrows(), a.nrows()), what)
}

/// Step 5: B and D minimizing Σ_k ‖Π (y_L(k) − T_L(B, D) u_L(k))‖² over the windows, Π the
/// projector onto the orthogonal complement of Γ_L = [C; CA; …; CA^{L−1}], L = p + f.
/// Parameters θ = [vec(B); vec(D)] (column-major; D only with `feedthrough`).
fn input_matrices(
    cov: &StackFactor,
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    feedthrough: bool,
    name: &str,
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let (m, r, p) = (cov.m, cov.r, cov.past);
    let n = a.nrows();
    let l = p + cov.future;
    if r == 0 {
        return Ok((DMatrix::zeros(n, 0), DMatrix::zeros(m, 0)));
    }
    let q = cov.factor.nrows();
    // Columns of the factor in time order k − p … k + f − 1: the data of y_L and u_L.
    let t = |i: usize| i as isize - p as isize;
    let col = |i: usize, ch: usize| cov.factor.column(cov.index(t(i), ch)).into_owned();
    let yd: Vec<DMatrix<f64>> = (0..l)
        .map(|i| DMatrix::from_fn(q, m, |row, ch| cov.factor[(row, cov.index(t(i), ch))]))
        .collect();
    // C A^i, i = 0 … L − 1, and an orthonormal basis of the span of Γ_L.
    let mut powers = Vec::with_capacity(l);
    let mut ca = c.clone();
    for _ in 0..l {
        powers.push(ca.clone());
        ca = &ca * a;
    }
    let gamma_l = DMatrix::from_fn(l * m, n, |row, j| powers[row / m][(row % m, j)]);
    if gamma_l.iter().any(|v| !v.is_finite()) {
        return Err(IdentError::SingularCovariance(format!(
            "{name}: the identified A grows without bound over the window of {l} samples (spectral radius far above 1)"
        )));
    }
    let basis = {
        let svd = gamma_l.svd(true, false);
        let u = svd
            .u
            .ok_or_else(|| IdentError::Internal("SVD of the window observability matrix".into()))?;
        let s = &svd.singular_values;
        let top = s.iter().cloned().fold(0.0, f64::max);
        let keep: Vec<usize> = (0..s.len()).filter(|&j| s[j] > top * 1e-12).collect();
        DMatrix::from_fn(l * m, keep.len(), |i, j| u[(i, keep[j])])
    };
    let nb = n * r;
    let npar = nb + if feedthrough { m * r } else { 0 };
    // The regressor data of output time i: a q × (m·npar) block, column ch·npar + θ.
    // B(a, b) (θ = a + n b): Σ_{j<i} (C A^{i−j−1})[ch, a] · u_b(j); D(ch', b) (θ = nb + ch' + m b):
    // δ(ch, ch') u_b(i).
    let ucols: Vec<Vec<nalgebra::DVector<f64>>> = (0..r).map(|b| (0..l).map(|j| col(j, m + b)).collect()).collect();
    let block = |i: usize| -> DMatrix<f64> {
        let mut out = DMatrix::zeros(q, m * npar);
        for (b, ub_cols) in ucols.iter().enumerate() {
            if i > 0 {
                // U_b (q × i) times H (i × m n), H[j, ch n + a] = (C A^{i−j−1})[ch, a].
                let ub = DMatrix::from_fn(q, i, |row, j| ub_cols[j][(row, 0)]);
                let h = DMatrix::from_fn(i, m * n, |j, k| powers[i - j - 1][(k / n, k % n)]);
                let g = ub * h;
                for ch in 0..m {
                    for a_ in 0..n {
                        out.column_mut(ch * npar + a_ + n * b).copy_from(&g.column(ch * n + a_));
                    }
                }
            }
            if feedthrough {
                for ch in 0..m {
                    out.column_mut(ch * npar + nb + ch + m * b).copy_from(&ub_cols[i]);
                }
            }
        }
        out
    };
    // Pass 1: the components along the span of Γ_L, G_θ = Σ_{(i,ch)} reg_θ[:, (i,ch)] ⊗ basis row.
    let nk = basis.ncols();
    let mut g = vec![DMatrix::<f64>::zeros(q, nk); npar + 1];
    for (i, ydi) in yd.iter().enumerate() {
        let blk = block(i);
        for ch in 0..m {
            let brow = basis.row(i * m + ch);
            for (th, gt) in g.iter_mut().enumerate() {
                let v = if th < npar {
                    blk.column(ch * npar + th).into_owned()
                } else {
                    ydi.column(ch).into_owned()
                };
                *gt += v * brow;
            }
        }
    }
    // Pass 2: the projected columns, triangularized block by block.
    let mut tri = DMatrix::<f64>::zeros(npar + 1, npar + 1);
    let mut rows = DMatrix::<f64>::zeros(q, npar + 1);
    for (i, ydi) in yd.iter().enumerate() {
        let blk = block(i);
        for ch in 0..m {
            let brow = basis.row(i * m + ch).transpose();
            for (th, gt) in g.iter().enumerate() {
                let v = if th < npar {
                    blk.column(ch * npar + th).into_owned()
                } else {
                    ydi.column(ch).into_owned()
                };
                rows.column_mut(th).copy_from(&(v - gt * &brow));
            }
            qrupdate::update(&mut tri, &mut rows, q);
        }
    }
    let r11 = tri.view((0, 0), (npar, npar)).into_owned();
    let cond = arx::condition(&r11);
    if cond.is_nan() || cond > arx::MAX_CONDITION {
        return Err(IdentError::SingularCovariance(format!(
            "{name}: the least squares for B{} have condition number {cond:.1e} (limit {:.0e}): the input is not exciting enough for these horizons",
            if feedthrough { " and D" } else { "" },
            arx::MAX_CONDITION
        )));
    }
    let theta = r11
        .solve_upper_triangular(&tri.view((0, npar), (npar, 1)).into_owned())
        .ok_or_else(|| IdentError::SingularCovariance(format!("{name}: singular factor of the B, D least squares")))?;
    let bm = DMatrix::from_fn(n, r, |a_, b| theta[(a_ + n * b, 0)]);
    let dm = if feedthrough {
        DMatrix::from_fn(m, r, |ch, b| theta[(nb + ch + m * b, 0)])
    } else {
        DMatrix::zeros(m, r)
    };
    Ok((bm, dm))
}

#[cfg(test)]
mod tests {
    use crate::subspace::{identify, Method, Options};
    use crate::IoData;
    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng};

    /// y = C x + D u + 1e-6 e, x⁺ = A x + B u: an almost deterministic open-loop record of a
    /// 3rd-order SISO system with a direct term, white input.
    fn record() -> (IoData, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let a = DMatrix::from_row_slice(3, 3, &[0.9, 0.2, 0.0, -0.2, 0.9, 0.0, 0.0, 0.0, -0.6]);
        let b = DMatrix::from_row_slice(3, 1, &[1.0, 0.0, 0.5]);
        let c = DMatrix::from_row_slice(1, 3, &[1.0, 0.5, 1.0]);
        let d = DMatrix::from_row_slice(1, 1, &[0.3]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 1500;
        let (mut u, mut y) = (DMatrix::zeros(n, 1), DMatrix::zeros(n, 1));
        let mut x = DMatrix::zeros(3, 1);
        for t in 0..n {
            let ut: f64 = rng.random::<f64>() - 0.5;
            let e: f64 = rng.random::<f64>() - 0.5;
            y[(t, 0)] = (&c * &x)[(0, 0)] + d[(0, 0)] * ut + 1e-6 * e;
            u[(t, 0)] = ut;
            x = &a * &x + &b * ut;
        }
        (IoData::new(u, y, 1.0).unwrap(), a, b, c, d)
    }

    #[test]
    fn exact_data_give_the_system() {
        let (data, a, b, c, d) = record();
        for method in [Method::Moesp, Method::Cva] {
            let opts = Options {
                method,
                order: Some(3),
                past: Some(8),
                future: Some(6),
                feedthrough: true,
                ..Default::default()
            };
            let id = identify(std::slice::from_ref(&data), &opts).unwrap();
            let want = washout_core::linalg::eigvals(&a).unwrap();
            let dist = washout_core::linalg::pole_distance(&id.model.poles().unwrap(), &want);
            assert!(dist < 1e-5, "{method:?}: poles {:?}", id.model.poles().unwrap());
            assert!((id.model.d()[(0, 0)] - d[(0, 0)]).abs() < 1e-5, "{method:?}: D");
            let (mut ca, mut cat) = (c.clone(), id.model.c().clone());
            for k in 0..8 {
                let (want, got) = ((&ca * &b)[(0, 0)], (&cat * id.model.b())[(0, 0)]);
                assert!((got - want).abs() < 1e-5, "{method:?}: C A^{k} B = {got} vs {want}");
                ca = &ca * &a;
                cat = &cat * id.model.a();
            }
            assert!(id.predictor_stable);
        }
    }

    #[test]
    fn a_future_of_one_sample_is_refused() {
        let (data, ..) = record();
        let opts = Options {
            method: Method::Moesp,
            order: Some(1),
            past: Some(4),
            future: Some(1),
            ..Default::default()
        };
        let err = identify(std::slice::from_ref(&data), &opts).unwrap_err();
        assert!(err.to_string().contains("future horizon of at least 2"), "{err}");
    }
}
