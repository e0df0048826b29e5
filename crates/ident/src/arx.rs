//! High-order ARX by least squares from the square-root data (SSARX step 1), and the
//! least-squares solver every step of [`crate::subspace`] uses.
//!
//! y(k) = Σ_{i=1}^{p} (A_i y(k−i) + B_i u(k−i)) [+ D u(k)] + e(k), MIMO, in the scaled units of
//! [`StackFactor`]. A regression of a map T of the window on a map X is solved from the
//! q-row square-root data R Xᵀ, R Tᵀ (R the factor of the window data, [`crate::cov`]): since
//! 𝒲 = Q R with Q orthonormal, ‖𝒲Tᵀ − 𝒲XᵀΘᵀ‖ = ‖RTᵀ − RXᵀΘᵀ‖, so a QR factorization of
//! the small matrix R Xᵀ and a triangular solve give Θ (Golub & Van Loan §5.3.3) — the
//! normal equations XΦXᵀ Θᵀ = XΦTᵀ, whose condition is the square of the regression's, are
//! never formed. Ridge regularization appends √λ·I rows to R Xᵀ (the square-root form of
//! adding λ I to the regressor covariance).

use crate::cov::StackFactor;
use crate::error::{IdentError, Result};
use nalgebra::DMatrix;

/// Largest condition number of a regressor (square-root) data matrix that is accepted: beyond
/// it the solution has no reliable digits (the normal equations would have κ² > 1e24).
pub const MAX_CONDITION: f64 = 1e12;

/// An ARX model in scaled units: `a[i]` = A_{i+1} (m×m), `b[i]` = B_{i+1} (m×r), `d` = D.
#[derive(Debug, Clone)]
pub struct Arx {
    pub a: Vec<DMatrix<f64>>,
    pub b: Vec<DMatrix<f64>>,
    pub d: DMatrix<f64>,
    /// Innovation covariance estimate (m×m, scaled units).
    pub noise_cov: DMatrix<f64>,
    /// 2-norm condition number of the regressor data R Xᵀ (the square root of the regressor
    /// covariance's condition number), before any ridge.
    pub condition: f64,
}

/// A least-squares fit: Θ, the residual covariance per window, and κ₂ of the regressor data.
#[derive(Debug, Clone)]
pub(crate) struct Fit {
    pub theta: DMatrix<f64>,
    pub residual_cov: DMatrix<f64>,
    pub condition: f64,
}

/// Row selector over the window vector.
pub(crate) fn selector(rows: &[usize], q: usize) -> DMatrix<f64> {
    let mut s = DMatrix::zeros(rows.len(), q);
    for (i, &r) in rows.iter().enumerate() {
        s[(i, r)] = 1.0;
    }
    s
}

/// Window rows of the past p(k) = [y(k−1); …; y(k−p); u(k−1); …; u(k−p)] (the paper's order),
/// shifted by `shift` samples (shift = 1 gives p(k+1)).
pub(crate) fn past_rows(cov: &StackFactor, shift: isize) -> Vec<usize> {
    let mut rows = Vec::new();
    for (c0, c1) in [(0, cov.m), (cov.m, cov.d())] {
        for i in 1..=cov.past as isize {
            for c in c0..c1 {
                rows.push(cov.index(shift - i, c));
            }
        }
    }
    rows
}

/// Rows of y(k + o) or u(k + o).
pub(crate) fn y_rows(cov: &StackFactor, o: isize) -> Vec<usize> {
    (0..cov.m).map(|c| cov.index(o, c)).collect()
}
pub(crate) fn u_rows(cov: &StackFactor, o: isize) -> Vec<usize> {
    (cov.m..cov.d()).map(|c| cov.index(o, c)).collect()
}

/// 2-norm condition number σ_max/σ_min of a matrix (∞ if rank deficient).
pub(crate) fn condition(a: &DMatrix<f64>) -> f64 {
    let s = a.singular_values();
    let hi = s.iter().cloned().fold(0.0, f64::max);
    let lo = s.iter().cloned().fold(f64::INFINITY, f64::min);
    if lo > 0.0 {
        hi / lo
    } else {
        f64::INFINITY
    }
}

/// Least squares Θ minimizing ‖𝒲Tᵀ − 𝒲XᵀΘᵀ‖² + λ‖Θ‖², λ = ridge·‖𝒲Xᵀ‖²_F/dim, for maps T
/// (`target`) and X (`regressors`) over the window vector, from the square-root data, and
/// the residual covariance (per window). `what` names the regression in errors.
pub(crate) fn least_squares(
    cov: &StackFactor,
    target: &DMatrix<f64>,
    regressors: &DMatrix<f64>,
    ridge: f64,
    what: &str,
) -> Result<Fit> {
    let xd = cov.data(regressors);
    let yd = cov.data(target);
    let (q, k) = xd.shape();
    let cond = condition(&xd);
    let (a, rhs) = if ridge > 0.0 {
        let lam = ridge * xd.norm_squared() / k as f64;
        let mut a = DMatrix::zeros(q + k, k);
        a.view_mut((0, 0), (q, k)).copy_from(&xd);
        for i in 0..k {
            a[(q + i, i)] = lam.sqrt();
        }
        let mut rhs = DMatrix::zeros(q + k, yd.ncols());
        rhs.view_mut((0, 0), (q, yd.ncols())).copy_from(&yd);
        (a, rhs)
    } else {
        (xd.clone(), yd.clone())
    };
    let eff = if ridge > 0.0 { condition(&a) } else { cond };
    if eff.is_nan() || eff > MAX_CONDITION {
        return Err(IdentError::SingularCovariance(format!(
            "{what}: the regressor data have condition number {cond:.1e} (limit {MAX_CONDITION:.0e}; the regressor covariance's would be {:.1e}): the input is not persistently exciting for these horizons, or they are too long for the data; try --ridge",
            cond * cond
        )));
    }
    if a.nrows() < k {
        return Err(IdentError::SingularCovariance(format!(
            "{what}: {k} regressors but only {} data rows",
            a.nrows()
        )));
    }
    let qr = a.qr();
    let mut qty = rhs;
    qr.q_tr_mul(&mut qty);
    let r11 = qr.r();
    let theta_t = r11
        .solve_upper_triangular(&qty.rows(0, k).into_owned())
        .ok_or_else(|| IdentError::SingularCovariance(format!("{what}: singular triangular factor")))?;
    // The residual of the data (not of the ridge-augmented problem), in square-root form.
    let res = &yd - &xd * &theta_t;
    let rc = res.tr_mul(&res) / cov.windows.max(1) as f64;
    Ok(Fit {
        theta: theta_t.transpose(),
        residual_cov: (&rc + rc.transpose()) * 0.5,
        condition: cond,
    })
}

/// Fits the ARX model of order p = `cov.past` (with a direct term when `feedthrough`).
pub fn arx(cov: &StackFactor, feedthrough: bool, ridge: f64) -> Result<Arx> {
    let q = cov.factor.nrows();
    let mut rows = past_rows(cov, 0);
    if feedthrough {
        rows.extend(u_rows(cov, 0));
    }
    let x = selector(&rows, q);
    let y = selector(&y_rows(cov, 0), q);
    let fit = least_squares(cov, &y, &x, ridge, "high-order ARX")?;
    let theta = fit.theta;
    let (m, r, p) = (cov.m, cov.r, cov.past);
    let a = (0..p).map(|i| theta.view((0, i * m), (m, m)).into_owned()).collect();
    let b = (0..p)
        .map(|i| theta.view((0, p * m + i * r), (m, r)).into_owned())
        .collect();
    let d = if feedthrough {
        theta.view((0, p * (m + r)), (m, r)).into_owned()
    } else {
        DMatrix::zeros(m, r)
    };
    Ok(Arx {
        a,
        b,
        d,
        noise_cov: fit.residual_cov,
        condition: fit.condition,
    })
}
