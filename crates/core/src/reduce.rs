//! Model reduction by balanced truncation (Moore 1981), square-root form (Tombs & Postlethwaite
//! 1987; Laub, Heath, Paige & Ward 1987).
//!
//! For a stable system (A, B, C, D) the controllability and observability Gramians solve
//! A Wc Aᵀ − Wc + B Bᵀ = 0 and Aᵀ Wo A − Wo + Cᵀ C = 0 (discrete; A Wc + Wc Aᵀ + B Bᵀ = 0 and
//! Aᵀ Wo + Wo A + Cᵀ C = 0 continuous). With square roots Wc = Lc Lcᵀ, Wo = Lo Loᵀ and the SVD
//! Loᵀ Lc = U Σ Vᵀ, the Hankel singular values are the diagonal of Σ, and the order-n model is
//! (Tᵢ A T, Tᵢ B, C T, D) with T = Lc V_n Σ_n^{−1/2}, Tᵢ = Σ_n^{−1/2} U_nᵀ Loᵀ (Tᵢ T = I). The
//! Gramians themselves are never inverted, so a nearly uncontrollable or unobservable mode does
//! not spoil the others. The reduced model is stable (balanced in continuous time; a discrete
//! truncation of a balanced realization is stable but not balanced itself), and
//! ‖G − G_n‖_∞ ≤ 2 Σ_{i>n} σᵢ (Enns 1984; Al-Saggaf & Franklin 1987 in discrete time).
//!
//! The square roots are taken from symmetric eigendecompositions (a Gramian is positive
//! semidefinite; eigenvalues that rounding makes slightly negative are set to zero), which,
//! unlike a Cholesky factor, exist for singular Gramians too. Written here: nalgebra has no
//! model reduction, and python-control's `balred` calls SLICOT.

use crate::error::{Error, Result};
use crate::lti::{Domain, StateSpace};
use crate::mateqn;
use nalgebra::DMatrix;

/// The result of [`balanced_truncation`].
#[derive(Debug, Clone)]
pub struct Truncation {
    /// The reduced model, in balanced coordinates.
    pub model: StateSpace,
    /// All Hankel singular values of the original model, nonincreasing.
    pub hankel: Vec<f64>,
    /// 2 Σ_{i>n} σᵢ: the bound on ‖G − G_n‖_∞.
    pub error_bound: f64,
}

/// The order-`order` balanced truncation of a stable system (see the module docs). Refused
/// when the system is unstable (the Gramians do not exist), when `order` exceeds its number of
/// states, or when σ_n is zero in absolute terms (below 1e-14 σ₁: the kept part would not be
/// minimal).
pub fn balanced_truncation(sys: &StateSpace, order: usize) -> Result<Truncation> {
    let n = sys.nstates();
    if order == 0 || order > n {
        return Err(Error::Invalid(format!(
            "balanced truncation to order {order} of a system with {n} states"
        )));
    }
    let (a, b, c) = (sys.a(), sys.b(), sys.c());
    let (wc, wo) = match sys.domain() {
        Domain::Discrete(_) => (
            mateqn::dlyap(a, &(b * b.transpose()))?,
            mateqn::dlyap(&a.transpose(), &(c.transpose() * c))?,
        ),
        Domain::Continuous => (
            mateqn::lyap(a, &(b * b.transpose()))?,
            mateqn::lyap(&a.transpose(), &(c.transpose() * c))?,
        ),
    };
    let radius = sys.poles()?.iter().fold(f64::NEG_INFINITY, |r, p| match sys.domain() {
        Domain::Discrete(_) => r.max(p.norm() - 1.0),
        Domain::Continuous => r.max(p.re),
    });
    if radius >= 0.0 {
        return Err(Error::Invalid(format!(
            "balanced truncation needs a stable system (a pole is {radius:.3e} beyond the stability boundary)"
        )));
    }
    let lc = psd_sqrt(&wc);
    let lo = psd_sqrt(&wo);
    let svd = (lo.transpose() * &lc).svd(true, true);
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => return Err(Error::Invalid("the SVD of the Gramian factors failed".into())),
    };
    // nalgebra returns the singular values unordered: sort them with their vectors.
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    idx.sort_by(|&i, &j| svd.singular_values[j].total_cmp(&svd.singular_values[i]));
    let hankel: Vec<f64> = idx.iter().map(|&i| svd.singular_values[i]).collect();
    let s1 = hankel.first().copied().unwrap_or(0.0);
    let sn = hankel[order - 1];
    if sn.is_nan() || sn <= 1e-14 * s1 {
        return Err(Error::Invalid(format!(
            "Hankel singular value {order} is {sn:.3e} against {s1:.3e} for the first: the order-{order} part is not minimal"
        )));
    }
    let mut t = DMatrix::zeros(n, order);
    let mut ti = DMatrix::zeros(order, n);
    for (k, &i) in idx.iter().take(order).enumerate() {
        let w = 1.0 / hankel[k].sqrt();
        t.set_column(k, &(&lc * vt.row(i).transpose() * w));
        ti.set_row(k, &(u.column(i).transpose() * lo.transpose() * w));
    }
    let model = StateSpace::new(&ti * a * &t, &ti * b, c * &t, sys.d().clone(), sys.domain())?;
    let error_bound = 2.0 * hankel[order..].iter().sum::<f64>();
    Ok(Truncation {
        model,
        hankel,
        error_bound,
    })
}

/// A square root L (L Lᵀ = W) of a symmetric positive semidefinite matrix.
fn psd_sqrt(w: &DMatrix<f64>) -> DMatrix<f64> {
    let sym = (w + w.transpose()) * 0.5;
    let eig = sym.symmetric_eigen();
    let mut l = eig.eigenvectors.clone();
    for (j, &lambda) in eig.eigenvalues.iter().enumerate() {
        let s = lambda.max(0.0).sqrt();
        l.column_mut(j).scale_mut(s);
    }
    l
}
