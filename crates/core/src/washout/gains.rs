//! Ways to choose the state-feedback gain F and the observer gain L of Theorems 1/2:
//! explicit matrices, pole lists (robust placement), LQR / Kalman weights, and a *modal*
//! specification that moves only selected modes and leaves the others — in particular the
//! slow modes near s = 0 / z = 1 — exactly where they are.
//!
//! Why modal (docs/experiment.md): a mode of the plant near z = 1 that F or L moves turns into a
//! controller pole near z = 1, beside the blocking zero at z = 1; u then washes out only over
//! that pole's long time constant and the operator fights a bias in the meantime.
//!
//! Modal state feedback: with W an orthonormal basis of the left invariant subspace of the
//! selected modes (Wᵀ A = A_s Wᵀ), F = F_s Wᵀ gives eig(A + BF) = eig(A_s + Wᵀ B F_s) ∪ the
//! unselected eigenvalues. Modal observer: with V a basis of the right invariant subspace
//! (A V = V A_s), L = V L_s gives eig(A + LC) = eig(A_s + L_s C V) ∪ the unselected ones.
//!
//! The modes are selected on the ordered Schur form of the balanced matrix D⁻¹AD
//! ([`crate::linalg::balance`], D a diagonal of powers of two): its eigenvalues are accurate
//! whatever the scaling of the plant's states, so which modes are kept near s = 0 / z = 1 does
//! not depend on the units; the invariant subspace D·U_k is mapped back exactly before it is
//! orthonormalized. Pole placement on the modal coordinates balances again ([`place`]).

use super::check_stable_request;
use crate::error::{Error, Result};
use crate::linalg::{self, C64};
use crate::lti::{Domain, StateSpace};
use crate::{mateqn, place};
use nalgebra::DMatrix;

/// How to choose F (A + BF stable).
#[derive(Debug, Clone, PartialEq)]
pub enum StateFeedbackChoice {
    /// F given (r×n).
    Gain(DMatrix<f64>),
    /// eig(A + BF) = these poles (robust pole placement).
    Poles(Vec<C64>),
    /// LQR / DLQR with state weight Q (n×n) and input weight R (r×r).
    Lqr { q: DMatrix<f64>, r: DMatrix<f64> },
    /// Move only selected modes.
    Modal(ModalSpec),
}

/// How to choose L (A + LC stable).
#[derive(Debug, Clone, PartialEq)]
pub enum ObserverChoice {
    /// L given (n×m).
    Gain(DMatrix<f64>),
    /// eig(A + LC) = these poles.
    Poles(Vec<C64>),
    /// Steady-state Kalman gain with process noise covariance Qn (n×n, on the state) and
    /// measurement noise covariance Rn (m×m).
    Kalman { qn: DMatrix<f64>, rn: DMatrix<f64> },
    /// Move only selected modes.
    Modal(ModalSpec),
}

/// Which modes a modal design moves.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeSelection {
    /// Modes closer than this to the steady-state point (|1 − λ| discrete, |s| continuous) are
    /// never moved unless they are unstable. Default 0.03 (docs/experiment.md).
    pub keep_near_steady_state: f64,
    /// Move only modes whose damping ratio is below this (lightly damped ones); `None` moves
    /// every mode that is not kept. Unstable modes are always moved.
    pub max_damping: Option<f64>,
}

impl Default for ModeSelection {
    fn default() -> Self {
        ModeSelection {
            keep_near_steady_state: 0.03,
            max_damping: None,
        }
    }
}

/// Where the selected modes go.
#[derive(Debug, Clone, PartialEq)]
pub enum ModalTarget {
    /// Keep each mode's natural frequency and raise its damping ratio to at least ζ; unstable
    /// real modes are mirrored into the stable half plane.
    Damping(f64),
    /// LQR (Kalman) on the selected modal coordinates with weights q·I and r·I.
    Lqr { q: f64, r: f64 },
}

/// A modal specification: which modes, and where to.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalSpec {
    pub select: ModeSelection,
    pub target: ModalTarget,
}

/// Natural frequency (rad/s, or rad/sample when dt is unknown) and damping ratio of a pole,
/// through s = ln(z)/dt in discrete time.
pub fn damping(p: C64, dom: Domain) -> (f64, f64) {
    let s = match dom {
        Domain::Continuous => p,
        Domain::Discrete(dt) => p.ln() / dt,
    };
    let wn = s.norm();
    let zeta = if wn > 0.0 { -s.re / wn } else { 1.0 };
    (wn, zeta)
}

/// Is pole `p` selected for moving by `sel`?
pub fn is_selected(p: C64, dom: Domain, sel: &ModeSelection) -> bool {
    if !dom.is_stable_pole(p) {
        return true;
    }
    if (p - dom.steady_state_point()).norm() < sel.keep_near_steady_state {
        return false;
    }
    match sel.max_damping {
        Some(zmax) => damping(p, dom).1 < zmax,
        None => true,
    }
}

/// F from the choice.
pub fn state_feedback(plant: &StateSpace, choice: &StateFeedbackChoice) -> Result<DMatrix<f64>> {
    let (a, b) = (plant.a(), plant.b());
    let dom = plant.domain();
    match choice {
        StateFeedbackChoice::Gain(f) => Ok(f.clone()),
        StateFeedbackChoice::Poles(p) => {
            check_stable_request(p, dom)?;
            Ok(place::place(a, b, p, &place::PlaceOptions::default())?.gain)
        }
        StateFeedbackChoice::Lqr { q, r } => Ok(lqr(a, b, q, r, dom)?),
        StateFeedbackChoice::Modal(spec) => {
            // Left invariant subspace of the selected modes = invariant subspace of Aᵀ.
            let (w, k) = invariant_basis(&a.transpose(), dom, &spec.select)?;
            if k == 0 {
                return Ok(DMatrix::zeros(plant.ninputs(), plant.nstates()));
            }
            let a_s = w.transpose() * a * &w;
            let b_s = w.transpose() * b;
            let f_s = match &spec.target {
                ModalTarget::Damping(z) => {
                    let targets = damped_targets(&linalg::eigvals(&a_s)?, dom, *z, b_s.ncols());
                    place::place(&a_s, &b_s, &targets, &place::PlaceOptions::default())?.gain
                }
                ModalTarget::Lqr { q, r } => {
                    let (qm, rm) = weights(k, b_s.ncols(), *q, *r)?;
                    lqr(&a_s, &b_s, &qm, &rm, dom)?
                }
            };
            Ok(f_s * w.transpose())
        }
    }
}

/// L from the choice.
pub fn observer(plant: &StateSpace, choice: &ObserverChoice) -> Result<DMatrix<f64>> {
    let (a, c) = (plant.a(), plant.c());
    let dom = plant.domain();
    match choice {
        ObserverChoice::Gain(l) => Ok(l.clone()),
        ObserverChoice::Poles(p) => {
            check_stable_request(p, dom)?;
            Ok(place::place_observer(a, c, p, &place::PlaceOptions::default())?.gain)
        }
        ObserverChoice::Kalman { qn, rn } => Ok(kalman(a, c, qn, rn, dom)?),
        ObserverChoice::Modal(spec) => {
            let (v, k) = invariant_basis(a, dom, &spec.select)?;
            if k == 0 {
                return Ok(DMatrix::zeros(plant.nstates(), plant.noutputs()));
            }
            let a_s = v.transpose() * a * &v;
            let c_s = c * &v;
            let l_s = match &spec.target {
                ModalTarget::Damping(z) => {
                    let targets = damped_targets(&linalg::eigvals(&a_s)?, dom, *z, c_s.nrows());
                    place::place_observer(&a_s, &c_s, &targets, &place::PlaceOptions::default())?.gain
                }
                ModalTarget::Lqr { q, r } => {
                    let (qm, rm) = weights(k, c_s.nrows(), *q, *r)?;
                    kalman(&a_s, &c_s, &qm, &rm, dom)?
                }
            };
            Ok(v * l_s)
        }
    }
}

fn weights(k: usize, m: usize, q: f64, r: f64) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    if !(q.is_finite() && q > 0.0 && r.is_finite() && r > 0.0) {
        return Err(Error::Invalid(format!(
            "modal LQR weights must be positive, got q = {q}, r = {r}"
        )));
    }
    Ok((DMatrix::identity(k, k) * q, DMatrix::identity(m, m) * r))
}

fn lqr(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>, dom: Domain) -> Result<DMatrix<f64>> {
    Ok(match dom {
        Domain::Continuous => mateqn::lqr(a, b, q, r, None)?.f,
        Domain::Discrete(_) => mateqn::dlqr(a, b, q, r, None)?.f,
    })
}

fn kalman(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    qn: &DMatrix<f64>,
    rn: &DMatrix<f64>,
    dom: Domain,
) -> Result<DMatrix<f64>> {
    Ok(match dom {
        Domain::Continuous => mateqn::kalman(a, c, qn, rn, None)?.l,
        Domain::Discrete(_) => mateqn::dkalman(a, c, qn, rn, None)?.l,
    })
}

/// Real orthonormal basis of the invariant subspace of `a` belonging to the selected
/// eigenvalues, and its dimension. The eigenvalues are those of the ordered Schur form of the
/// balanced D⁻¹ a D = U T Uᴴ; the subspace is spanned by D U[:, ..k].
fn invariant_basis(a: &DMatrix<f64>, dom: Domain, sel: &ModeSelection) -> Result<(DMatrix<f64>, usize)> {
    if sel.keep_near_steady_state.is_nan() || sel.keep_near_steady_state < 0.0 {
        return Err(Error::Invalid("keep_near_steady_state must be >= 0".into()));
    }
    let bal = linalg::balance(a);
    let (u, _t, k) = linalg::ordered_schur(&bal.a(a), |p| is_selected(p, dom, sel))?;
    if k == 0 {
        return Ok((DMatrix::zeros(a.nrows(), 0), 0));
    }
    let cols = bal.to_original(&u.columns(0, k).into_owned());
    Ok((linalg::real_basis(&cols, k), k))
}

/// Target poles for [`ModalTarget::Damping`]: same natural frequency, damping at least ζ;
/// unstable real poles mirrored. Targets repeated more than `max_mult` times are spread
/// slightly (relative 1e-3) so that they can be placed.
fn damped_targets(poles: &[C64], dom: Domain, zeta: f64, max_mult: usize) -> Vec<C64> {
    let zeta = zeta.clamp(1e-3, 1.0);
    let to_s = |p: C64| match dom {
        Domain::Continuous => p,
        Domain::Discrete(dt) => p.ln() / dt,
    };
    let from_s = |s: C64| match dom {
        Domain::Continuous => s,
        Domain::Discrete(dt) => (s * dt).exp(),
    };
    let mut out: Vec<C64> = poles
        .iter()
        .map(|&p| {
            if p.im.abs() <= 1e-12 * p.norm().max(1.0) {
                // Real pole: mirror an unstable one, keep a stable one (it is already damped).
                match dom {
                    Domain::Continuous => C64::new(-p.re.abs().max(1e-3), 0.0),
                    Domain::Discrete(_) if p.re > 0.0 => C64::new(if p.re > 1.0 { 1.0 / p.re } else { p.re }, 0.0),
                    Domain::Discrete(_) => C64::new(0.5 * p.re.max(-1.0), 0.0),
                }
            } else {
                let s = to_s(p);
                let wn = s.norm();
                let z0 = -s.re / wn;
                if z0 >= zeta {
                    p
                } else {
                    let wd = wn * (1.0 - zeta * zeta).sqrt();
                    from_s(C64::new(-zeta * wn, wd * s.im.signum()))
                }
            }
        })
        .collect();
    // Spread repeats beyond what the input count allows.
    for i in 0..out.len() {
        let same = out[..i]
            .iter()
            .filter(|q| (**q - out[i]).norm() <= 1e-9 * out[i].norm().max(1.0))
            .count();
        if same >= max_mult.max(1) {
            let f = 1.0 - 1e-3 * same as f64;
            out[i] = match dom {
                Domain::Continuous => out[i] * (2.0 - f),
                Domain::Discrete(_) => out[i] * f,
            };
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::{eigvals, pole_distance};

    /// A discrete plant with a slow mode at z = 0.995 (kept by the default selection), a
    /// lightly damped pair and other modes, hidden by a dense similarity; and the same plant in
    /// states scaled by T = diag(10^kᵢ), kᵢ spread over [−4, 4].
    fn plants() -> (StateSpace, StateSpace) {
        let mut a0 = DMatrix::zeros(7, 7);
        a0[(0, 0)] = 0.995;
        for (k, (re, im)) in [(1, (0.9, 0.3)), (3, (0.2, 0.7))] {
            a0[(k, k)] = re;
            a0[(k + 1, k + 1)] = re;
            a0[(k, k + 1)] = im;
            a0[(k + 1, k)] = -im;
        }
        a0[(5, 5)] = 0.5;
        a0[(6, 6)] = -0.4;
        let q = DMatrix::identity(7, 7) + DMatrix::from_fn(7, 7, |i, j| 0.3 * ((1 + i + 3 * j) as f64).sin());
        let a = &q * a0 * q.clone().try_inverse().unwrap();
        let b = DMatrix::from_fn(7, 2, |i, j| ((2 * i + 5 * j) as f64).cos());
        let c = DMatrix::from_fn(2, 7, |i, j| ((3 * i + j) as f64 + 0.5).sin());
        let g = StateSpace::discrete(a, b, c, DMatrix::zeros(2, 2), 0.01).unwrap();
        let k = [-4.0, 2.0, 4.0 / 3.0, -2.0, 4.0, -4.0 / 3.0, 0.0];
        let t: Vec<f64> = k.iter().map(|&e| 10f64.powf(e)).collect();
        let s = StateSpace::discrete(
            DMatrix::from_fn(7, 7, |i, j| g.a()[(i, j)] * t[j] / t[i]),
            DMatrix::from_fn(7, 2, |i, j| g.b()[(i, j)] / t[i]),
            DMatrix::from_fn(2, 7, |i, j| g.c()[(i, j)] * t[j]),
            DMatrix::zeros(2, 2),
            0.01,
        )
        .unwrap();
        (g, s)
    }

    /// Modal designs select the same modes on the scaled plant and give the same closed-loop
    /// poles (the damped targets are determined by the selected eigenvalues); the slow mode
    /// stays where it is.
    #[test]
    fn modal_gains_are_invariant_under_state_scaling() {
        let (g, s) = plants();
        let spec = ModalSpec {
            select: ModeSelection::default(),
            target: ModalTarget::Damping(0.7),
        };
        let f = state_feedback(&g, &StateFeedbackChoice::Modal(spec.clone())).unwrap();
        let fs = state_feedback(&s, &StateFeedbackChoice::Modal(spec.clone())).unwrap();
        let l = observer(&g, &ObserverChoice::Modal(spec.clone())).unwrap();
        let ls = observer(&s, &ObserverChoice::Modal(spec)).unwrap();
        for (what, p, ps) in [
            (
                "A + BF",
                eigvals(&(g.a() + g.b() * &f)),
                eigvals(&(s.a() + s.b() * &fs)),
            ),
            (
                "A + LC",
                eigvals(&(g.a() + &l * g.c())),
                eigvals(&(s.a() + &ls * s.c())),
            ),
        ] {
            let (p, ps) = (p.unwrap(), ps.unwrap());
            let e = pole_distance(&p, &ps);
            assert!(
                e < 1e-8,
                "{what}: scaled closed loop differs by {e:.2e}: {p:?} vs {ps:?}"
            );
            for q in [&p, &ps] {
                assert!(
                    q.iter().any(|z| (z - C64::new(0.995, 0.0)).norm() < 1e-9),
                    "{what}: {q:?}"
                );
                assert!(q.iter().all(|z| z.norm() < 1.0), "{what}: {q:?}");
            }
            // The lightly damped pair 0.9 ± 0.3i (ζ ≈ 0.01) was moved.
            assert!(
                ps.iter().all(|z| (z - C64::new(0.9, 0.3)).norm() > 1e-3),
                "{what}: {ps:?}"
            );
        }
    }
}
