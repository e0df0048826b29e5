//! SSARX (M. Jansson, "Subspace identification and ARX modeling", IFAC SYSID 2003; the
//! paper's Section IV.A), step by step (paper eq. 25):
//! 1. a high-order ARX model of order p (the past horizon) — [`crate::arx`];
//! 2. from its coefficients, the predictor Markov parameters C Ã^{i−1} B̃ and C Ã^{i−1} K that
//!    fill the block-Toeplitz matrices D̃ and K̃;
//! 3. z(k) = y_f(k) − D̃ u_f(k) − K̃ y_f(k), which is ≈ Õ L̃ p(k) + noise with no future-input
//!    term — this is what removes the feedback bias of open-loop methods;
//! 4. canonical correlation analysis between z and the past p(k) (square-root form, see
//!    [`super`]): the first n canonical variates of p are the state estimate
//!    x̂(k) = V_nᵀ Σ_pp^{−1/2} p(k);
//! 5. least squares for C, D from y(k) = C x̂ + D u + e, then for A, B, K from
//!    x̂(k+1) = A x̂ + B u + K e (innovation form (24)), and the innovation covariance.
//!
//! Step 5 regresses on the residual e, that is on y(k) given x̂(k): what it determines well is
//! the predictor Ã = A − KC (x̂(k+1) is a function of p(k+1), which holds y(k)), and A is
//! recovered as Ã + KC. That is the paper's method and what closed loops need; on open-loop
//! data the methods of [`super::open_loop`] determine A directly.

use super::{cca, order, stack, Scaled};
use crate::arx::{self, least_squares, past_rows, selector, u_rows, y_rows};
use crate::cov::StackFactor;
use crate::error::{IdentError, Result};
use crate::subspace::Options;
use nalgebra::DMatrix;

/// SSARX in the scaled units of the factor.
pub(super) fn estimate(cov: &StackFactor, opts: &Options) -> Result<Scaled> {
    let (m, r, f) = (cov.m, cov.r, cov.future);
    let q = cov.factor.nrows();
    let pmap = selector(&past_rows(cov, 0), q);
    let p1map = selector(&past_rows(cov, 1), q);
    // Steps 1–3: the corrected future z = y_f − D̃ u_f − K̃ y_f as a map of the window.
    let model = arx::arx(cov, opts.feedthrough, opts.ridge)?;
    let mut z = DMatrix::zeros(f * m, q);
    for i in 0..f {
        let rows = i * m..(i + 1) * m;
        for (a, &c) in y_rows(cov, i as isize).iter().enumerate() {
            z[(i * m + a, c)] += 1.0;
        }
        for j in 0..i {
            let lag = i - j; // 1 ≤ lag ≤ f − 1 ≤ p
            for (b, &c) in y_rows(cov, j as isize).iter().enumerate() {
                for a in 0..m {
                    z[(rows.start + a, c)] -= model.a[lag - 1][(a, b)];
                }
            }
            for (b, &c) in u_rows(cov, j as isize).iter().enumerate() {
                for a in 0..m {
                    z[(rows.start + a, c)] -= model.b[lag - 1][(a, b)];
                }
            }
        }
        if opts.feedthrough {
            for (b, &c) in u_rows(cov, i as isize).iter().enumerate() {
                for a in 0..m {
                    z[(rows.start + a, c)] -= model.d[(a, b)];
                }
            }
        }
    }
    // Step 4: canonical correlations between z and the past.
    let cc = cca(cov, &z, &pmap, "the covariance of the corrected future z")?;
    let nmax = opts.max_order.min(cc.correlations.len()).min(f * m);
    let (criterion, best, n) = order(&cc.correlations, opts, m, r, cov.windows, nmax)?;
    let vn = cc.v_t.rows(0, n).into_owned();
    // x̂ = T_x p with unit covariance per window: T_x = √windows · V_nᵀ R_p⁻ᵀ.
    let tx_t = cc
        .rp
        .solve_upper_triangular(&vn.transpose())
        .ok_or_else(|| IdentError::SingularCovariance("past covariance factor".into()))?;
    let tx = tx_t.transpose() * (cov.windows as f64).sqrt();
    let (xmap, x1map) = (&tx * &pmap, &tx * &p1map);
    // Step 5: least squares in the innovation form (24).
    let y0 = selector(&y_rows(cov, 0), q);
    let u0 = selector(&u_rows(cov, 0), q);
    let reg_cd = if opts.feedthrough {
        stack(&xmap, &u0)
    } else {
        xmap.clone()
    };
    let cd = least_squares(cov, &y0, &reg_cd, opts.ridge, "the output equation (C, D)")?.theta;
    let e = &y0 - &cd * &reg_cd;
    let reg_abk = stack(&stack(&xmap, &u0), &e);
    let abk = least_squares(cov, &x1map, &reg_abk, opts.ridge, "the state equation (A, B, K)")?.theta;
    let ed = cov.data(&e);
    let noise = ed.tr_mul(&ed) / cov.windows as f64;
    let d = if opts.feedthrough {
        cd.columns(n, r).into_owned()
    } else {
        DMatrix::zeros(m, r)
    };
    Ok(Scaled {
        a: abk.columns(0, n).into_owned(),
        b: abk.columns(n, r).into_owned(),
        c: cd.columns(0, n).into_owned(),
        d,
        k: abk.columns(n + r, m).into_owned(),
        noise,
        correlations: cc.correlations,
        criterion,
        best,
        nmax,
        regression_cond: model.condition,
        past_cond: cc.past_cond,
    })
}
