//! H2-optimal washout design: F and L chosen to minimize the stationary closed-loop variance
//! of y, plus a weight on the support effort u, for the disturbance that the identified
//! innovation model (24) describes.
//!
//! # The objective
//!
//! The manual control system is the innovation model x⁺ = A x + B u + K e, y = C x + D u + e,
//! E[e eᵀ] = Σ (the operator's vibration enters through K and e). With a controller u = K(z) y
//! in the loop,
//!
//! J = tr E[y yᵀ] + ρ tr E[u uᵀ]
//!
//! is one discrete Lyapunov equation: P = A_cl P A_clᵀ + B_cl Σ B_clᵀ, J = tr(W (C_cl P C_clᵀ +
//! D_cl Σ D_clᵀ)) with W = diag(I, ρ I) on [y; u] ([`loop_cost`] for any controller).
//!
//! # The parameterization
//!
//! The controllers of Theorem 2 are F_l(J, Q) with J of (14): the observer x̂⁺ = A x̂ + B u − L η,
//! η = y − C x̂ − D u, and u = F x̂ + Q η. In the coordinates [x; ε = x − x̂] the loop is
//!
//! x⁺ = (A + BF) x + (BQC − BF) ε + (BQ + K) e,  ε⁺ = (A + LC) ε + (K + L) e,
//! y = (C + DF) x + (DQC − DF) ε + (I + DQ) e,  u = F x + (QC − F) ε + Q e,
//!
//! block triangular (the proof of Theorem 1), and *affine* in (F, L, Q). The blocking zero fixes
//! Q ([`Blocking`]): Q′ = F (I − A)⁻¹ L for Theorem 2's single zero, the FIR Q₀ + Q₁ z⁻¹ of
//! [`super::double`] for a double zero (one more state per output), Q = 0 for the conventional
//! observer-based controller (no zero: the baseline). The gradient of J with respect to (F, L)
//! comes from the adjoint Lyapunov equation X = A_clᵀ X A_cl + C_clᵀ W C_cl:
//! ∂J/∂A_cl = 2 X A_cl P, ∂J/∂B_cl = 2 X B_cl Σ, ∂J/∂C_cl = 2 W C_cl P, ∂J/∂D_cl = 2 W D_cl Σ,
//! contracted with the (exact) directional derivatives of the affine map and of Q(F, L).
//!
//! # The optimization
//!
//! BFGS with a backtracking (Armijo) line search from several starts (the modal design, LQR with
//! the innovation model's own predictor gain L = −K), *inside* the acceptance policy: a trial
//! point is taken only if A + BF and A + LC are stable and the realized controller passes the
//! [`Policy`] (modulus margin, controller-pole radius, peak gain). The iterate therefore never
//! leaves the set of controllers that may be applied, and the result is never worse on J than
//! the best start that passed the policy. The optimum is local (J is not convex in (F, L)).
//!
//! Written for this project: no crate designs washout controllers.

use super::acceptance::{self, Policy};
use super::diagnostics::{self, Diagnostics};
use super::{double, from_gains};
use crate::error::{Error, Result};
use crate::linalg;
use crate::lti::StateSpace;
use crate::mateqn;
use nalgebra::DMatrix;

/// Which steady-state blocking zero the controller has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Blocking {
    /// None: the conventional observer-based controller u = F x̂ (Q = 0), a baseline.
    None,
    /// K(1) = 0: Theorem 2 (Q = Q′).
    Single,
    /// K(1) = 0 and K′(1) = 0: [`super::double`] (Q = Q₀ + Q₁ z⁻¹).
    Double,
}

impl Blocking {
    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Blocking::None => "conventional (no blocking zero)",
            Blocking::Single => "washout (K(1) = 0)",
            Blocking::Double => "double-zero washout (K(1) = K'(1) = 0)",
        }
    }
}

/// The disturbance model: innovation gain K (n×m) and innovation covariance Σ (m×m) of the
/// identified model (24).
#[derive(Debug, Clone, PartialEq)]
pub struct Disturbance {
    pub k: DMatrix<f64>,
    pub noise_cov: DMatrix<f64>,
}

/// The stationary closed-loop variances of a design.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cost {
    /// J = output + ρ · effort.
    pub total: f64,
    /// tr E[y yᵀ].
    pub output: f64,
    /// tr E[u uᵀ].
    pub effort: f64,
}

/// A loop in state-space form driven by e: rows of `c`/`d` are [y; u].
struct Loop {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
}

fn check_disturbance(plant: &StateSpace, dist: &Disturbance, rho: f64) -> Result<()> {
    let (n, m) = (plant.nstates(), plant.noutputs());
    if dist.k.shape() != (n, m) {
        return Err(Error::Dimension(format!(
            "the innovation gain K is {}x{}, expected {n}x{m} (states x outputs)",
            dist.k.nrows(),
            dist.k.ncols()
        )));
    }
    if dist.noise_cov.shape() != (m, m) {
        return Err(Error::Dimension(format!(
            "the innovation covariance is {}x{}, expected {m}x{m}",
            dist.noise_cov.nrows(),
            dist.noise_cov.ncols()
        )));
    }
    linalg::check_finite(&dist.k, "the innovation gain K")?;
    linalg::check_finite(&dist.noise_cov, "the innovation covariance")?;
    let sym = (&dist.noise_cov - dist.noise_cov.transpose()).norm();
    if sym > 1e-9 * dist.noise_cov.norm().max(f64::MIN_POSITIVE) {
        return Err(Error::Invalid(format!(
            "the innovation covariance is not symmetric (‖Σ − Σᵀ‖ = {sym:.2e})"
        )));
    }
    let smallest = dist.noise_cov.symmetric_eigenvalues().min();
    if smallest < -1e-12 * dist.noise_cov.norm() {
        return Err(Error::Invalid(format!(
            "the innovation covariance is not positive semidefinite (eigenvalue {smallest:.3e})"
        )));
    }
    if !(rho.is_finite() && rho >= 0.0) {
        return Err(Error::Invalid(format!("the effort weight must be >= 0, got {rho}")));
    }
    if !plant.is_discrete() {
        return Err(Error::Domain(
            "the H2 design works on discrete-time innovation models".into(),
        ));
    }
    Ok(())
}

/// Stationary variances of the loop, and the Lyapunov solutions P (state covariance) and X
/// (adjoint) when `adjoint`.
fn variances(
    lp: &Loop,
    sigma: &DMatrix<f64>,
    rho: f64,
    m: usize,
    adjoint: bool,
) -> Result<(Cost, DMatrix<f64>, Option<DMatrix<f64>>)> {
    let p = mateqn::dlyap(&lp.a, &(&lp.b * sigma * lp.b.transpose()))?;
    let out = &lp.c * &p * lp.c.transpose() + &lp.d * sigma * lp.d.transpose();
    let output: f64 = (0..m).map(|i| out[(i, i)]).sum();
    let effort: f64 = (m..out.nrows()).map(|i| out[(i, i)]).sum();
    let cost = Cost {
        total: output + rho * effort,
        output,
        effort,
    };
    let x = if adjoint {
        let w = weight(m, lp.c.nrows() - m, rho);
        Some(mateqn::dlyap(&lp.a.transpose(), &(lp.c.transpose() * &w * &lp.c))?)
    } else {
        None
    };
    Ok((cost, p, x))
}

fn weight(m: usize, r: usize, rho: f64) -> DMatrix<f64> {
    DMatrix::from_fn(m + r, m + r, |i, j| {
        if i != j {
            0.0
        } else if i < m {
            1.0
        } else {
            rho
        }
    })
}

fn spectral_radius(a: &DMatrix<f64>) -> Result<f64> {
    Ok(linalg::eigvals(a)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// J of `plant` (with the disturbance `dist`) in closed loop with any controller (u = K y,
/// positive feedback, eq. (16)). Fails with [`Error::NotStabilizing`] when the loop is not
/// stable (J is infinite) and [`Error::IllPosed`] when I − D̂D is singular.
pub fn loop_cost(plant: &StateSpace, dist: &Disturbance, rho: f64, controller: &StateSpace) -> Result<Cost> {
    check_disturbance(plant, dist, rho)?;
    plant.domain().same_as(controller.domain(), "H2 cost")?;
    let (n, m, r, nk) = (plant.nstates(), plant.noutputs(), plant.ninputs(), controller.nstates());
    if controller.ninputs() != m || controller.noutputs() != r {
        return Err(Error::Dimension(format!(
            "controller is {}x{} (outputs x inputs), plant needs {r}x{m}",
            controller.noutputs(),
            controller.ninputs()
        )));
    }
    let (a, b, c, d) = (plant.a(), plant.b(), plant.c(), plant.d());
    let (ah, bh, ch, dh) = (controller.a(), controller.b(), controller.c(), controller.d());
    // y = E (C x + D Ĉ w + e), u = G (D̂ C x + Ĉ w + D̂ e), E = (I − D D̂)⁻¹, G = (I − D̂ D)⁻¹.
    let imdd = DMatrix::<f64>::identity(r, r) - dh * d;
    if linalg::rcond(&imdd) < 1e-12 {
        return Err(Error::IllPosed("I - D̂ D is singular".into()));
    }
    let g = linalg::inv(&imdd, "I - D̂ D")?;
    let e = linalg::inv(&(DMatrix::<f64>::identity(m, m) - d * dh), "I - D D̂")?;
    let mut y_map = DMatrix::zeros(m, n + nk);
    y_map.view_mut((0, 0), (m, n)).copy_from(&(&e * c));
    y_map.view_mut((0, n), (m, nk)).copy_from(&(&e * d * ch));
    let mut u_map = DMatrix::zeros(r, n + nk);
    u_map.view_mut((0, 0), (r, n)).copy_from(&(&g * dh * c));
    u_map.view_mut((0, n), (r, nk)).copy_from(&(&g * ch));
    let mut acl = DMatrix::zeros(n + nk, n + nk);
    acl.view_mut((0, 0), (n, n)).copy_from(a);
    acl.view_mut((n, n), (nk, nk)).copy_from(ah);
    {
        let bu = b * &u_map;
        let mut top = acl.view_mut((0, 0), (n, n + nk));
        top += bu;
    }
    {
        let by = bh * &y_map;
        let mut bottom = acl.view_mut((n, 0), (nk, n + nk));
        bottom += by;
    }
    let mut bcl = DMatrix::zeros(n + nk, m);
    bcl.view_mut((0, 0), (n, m)).copy_from(&(b * &g * dh + &dist.k));
    bcl.view_mut((n, 0), (nk, m)).copy_from(&(bh * &e));
    let mut ccl = DMatrix::zeros(m + r, n + nk);
    ccl.view_mut((0, 0), (m, n + nk)).copy_from(&y_map);
    ccl.view_mut((m, 0), (r, n + nk)).copy_from(&u_map);
    let mut dcl = DMatrix::zeros(m + r, m);
    dcl.view_mut((0, 0), (m, m)).copy_from(&e);
    dcl.view_mut((m, 0), (r, m)).copy_from(&(&g * dh));
    let radius = spectral_radius(&acl)?;
    if radius.is_nan() || radius >= 1.0 {
        return Err(Error::NotStabilizing(format!(
            "the closed loop has spectral radius {radius:.6} (J is infinite)"
        )));
    }
    let lp = Loop {
        a: acl,
        b: bcl,
        c: ccl,
        d: dcl,
    };
    Ok(variances(&lp, &dist.noise_cov, rho, m, false)?.0)
}

/// The H2 problem of one plant, disturbance, effort weight and blocking zero: J(F, L), its
/// gradient, and the realized controller.
pub struct Problem<'a> {
    plant: &'a StateSpace,
    dist: &'a Disturbance,
    rho: f64,
    blocking: Blocking,
    /// (I − A)⁻¹ and (I − A)⁻², for Q(F, L).
    t1: DMatrix<f64>,
    t2: DMatrix<f64>,
}

/// Youla parameter Q(z) = q0 + q1 z⁻¹ (q1 empty unless [`Blocking::Double`]).
struct Youla {
    q0: DMatrix<f64>,
    q1: Option<DMatrix<f64>>,
}

impl<'a> Problem<'a> {
    /// Checks the sizes, Σ ⪰ 0, ρ ≥ 0, a discrete plant and (for a blocking zero) the existence
    /// condition of Theorem 2 (I − A nonsingular).
    pub fn new(plant: &'a StateSpace, dist: &'a Disturbance, rho: f64, blocking: Blocking) -> Result<Self> {
        check_disturbance(plant, dist, rho)?;
        let n = plant.nstates();
        let (t1, t2) = if blocking == Blocking::None {
            (DMatrix::zeros(n, n), DMatrix::zeros(n, n))
        } else {
            super::existence(plant)?;
            let t1 = linalg::inv(&(DMatrix::<f64>::identity(n, n) - plant.a()), "I - A")?;
            let t2 = &t1 * &t1;
            (t1, t2)
        };
        Ok(Problem {
            plant,
            dist,
            rho,
            blocking,
            t1,
            t2,
        })
    }

    /// The blocking zero of the problem.
    pub fn blocking(&self) -> Blocking {
        self.blocking
    }

    fn youla(&self, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Youla {
        let (r, m) = (self.plant.ninputs(), self.plant.noutputs());
        match self.blocking {
            Blocking::None => Youla {
                q0: DMatrix::zeros(r, m),
                q1: None,
            },
            Blocking::Single => Youla {
                q0: f * &self.t1 * l,
                q1: None,
            },
            Blocking::Double => Youla {
                q0: -(f * &self.t2 * self.plant.a() * l),
                q1: Some(f * &self.t2 * l),
            },
        }
    }

    /// Directional derivative of Q(F, L): Q is bilinear in F and L, so dQ = Q(dF, L) + Q(F, dL).
    fn youla_derivative(&self, f: &DMatrix<f64>, l: &DMatrix<f64>, df: &DMatrix<f64>, dl: &DMatrix<f64>) -> Youla {
        let (a, b) = (self.youla(df, l), self.youla(f, dl));
        Youla {
            q0: a.q0 + b.q0,
            q1: a.q1.zip(b.q1).map(|(x, y)| x + y),
        }
    }

    /// The loop in [x; ε; ξ] coordinates (module docs). `affine` false drops the constant
    /// terms (A, C, K, I): the result is then the directional derivative for (df, dl, dq).
    fn build(&self, f: &DMatrix<f64>, l: &DMatrix<f64>, q: &Youla, affine: bool) -> Loop {
        let p = self.plant;
        let (a, b, c, d) = (p.a(), p.b(), p.c(), p.d());
        let (n, m, r) = (p.nstates(), p.noutputs(), p.ninputs());
        let nq = if q.q1.is_some() { m } else { 0 };
        let ns = 2 * n + nq;
        let k = &self.dist.k;
        let mut la = DMatrix::zeros(ns, ns);
        let mut lb = DMatrix::zeros(ns, m);
        let mut lc = DMatrix::zeros(m + r, ns);
        let mut ld = DMatrix::zeros(m + r, m);
        let q0c = &q.q0 * c;
        let bf = b * f;
        // x row.
        la.view_mut((0, 0), (n, n)).copy_from(&bf);
        la.view_mut((0, n), (n, n)).copy_from(&(b * &q0c - &bf));
        lb.view_mut((0, 0), (n, m)).copy_from(&(b * &q.q0));
        // ε row.
        la.view_mut((n, n), (n, n)).copy_from(&(l * c));
        lb.view_mut((n, 0), (n, m)).copy_from(l);
        // y and u rows.
        let df = d * f;
        lc.view_mut((0, 0), (m, n)).copy_from(&df);
        lc.view_mut((0, n), (m, n)).copy_from(&(d * &q0c - &df));
        ld.view_mut((0, 0), (m, m)).copy_from(&(d * &q.q0));
        lc.view_mut((m, 0), (r, n)).copy_from(f);
        lc.view_mut((m, n), (r, n)).copy_from(&(&q0c - f));
        ld.view_mut((m, 0), (r, m)).copy_from(&q.q0);
        if let Some(q1) = &q.q1 {
            la.view_mut((0, 2 * n), (n, m)).copy_from(&(b * q1));
            lc.view_mut((0, 2 * n), (m, m)).copy_from(&(d * q1));
            lc.view_mut((m, 2 * n), (r, m)).copy_from(q1);
        }
        if affine {
            {
                let mut v = la.view_mut((0, 0), (n, n));
                v += a;
            }
            {
                let mut v = la.view_mut((n, n), (n, n));
                v += a;
            }
            if nq > 0 {
                // ξ⁺ = η = C ε + e.
                la.view_mut((2 * n, n), (m, n)).copy_from(c);
                lb.view_mut((2 * n, 0), (m, m)).copy_from(&DMatrix::identity(m, m));
            }
            {
                let mut v = lb.view_mut((0, 0), (n, m));
                v += k;
            }
            {
                let mut v = lb.view_mut((n, 0), (n, m));
                v += k;
            }
            {
                let mut v = lc.view_mut((0, 0), (m, n));
                v += c;
            }
            {
                let mut v = ld.view_mut((0, 0), (m, m));
                v += DMatrix::<f64>::identity(m, m);
            }
        }
        Loop {
            a: la,
            b: lb,
            c: lc,
            d: ld,
        }
    }

    /// Largest spectral radius of A + BF and A + LC (the loop's, and for the double zero also
    /// the FIR's zero poles).
    pub fn radius(&self, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<f64> {
        let p = self.plant;
        Ok(spectral_radius(&(p.a() + p.b() * f))?.max(spectral_radius(&(p.a() + l * p.c()))?))
    }

    /// J(F, L). Fails with [`Error::NotStabilizing`] unless A + BF and A + LC are stable.
    pub fn cost(&self, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<Cost> {
        super::check_gains(self.plant, f, l)?;
        self.stable(f, l)?;
        let lp = self.build(f, l, &self.youla(f, l), true);
        Ok(variances(&lp, &self.dist.noise_cov, self.rho, self.plant.noutputs(), false)?.0)
    }

    fn stable(&self, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<()> {
        let radius = self.radius(f, l)?;
        if radius.is_nan() || radius >= 1.0 {
            return Err(Error::NotStabilizing(format!(
                "A + BF or A + LC has spectral radius {radius:.6} (J is infinite)"
            )));
        }
        Ok(())
    }

    /// J(F, L) and its gradient (∂J/∂F, ∂J/∂L), from the Lyapunov equation and its adjoint.
    pub fn cost_and_gradient(&self, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<(Cost, DMatrix<f64>, DMatrix<f64>)> {
        super::check_gains(self.plant, f, l)?;
        self.stable(f, l)?;
        let m = self.plant.noutputs();
        let lp = self.build(f, l, &self.youla(f, l), true);
        let sigma = &self.dist.noise_cov;
        let (cost, p, x) = variances(&lp, sigma, self.rho, m, true)?;
        let x = x.ok_or_else(|| Error::Invalid("adjoint Lyapunov solution missing".into()))?;
        let w = weight(m, self.plant.ninputs(), self.rho);
        let ga = 2.0 * &x * &lp.a * &p;
        let gb = 2.0 * &x * &lp.b * sigma;
        let gc = 2.0 * &w * &lp.c * &p;
        let gd = 2.0 * &w * &lp.d * sigma;
        let inner = |a: &DMatrix<f64>, b: &DMatrix<f64>| a.component_mul(b).sum();
        let mut grad_f = DMatrix::zeros(f.nrows(), f.ncols());
        let mut grad_l = DMatrix::zeros(l.nrows(), l.ncols());
        for (which, shape) in [(0usize, f.shape()), (1, l.shape())] {
            for j in 0..shape.1 {
                for i in 0..shape.0 {
                    let mut df = DMatrix::zeros(f.nrows(), f.ncols());
                    let mut dl = DMatrix::zeros(l.nrows(), l.ncols());
                    if which == 0 {
                        df[(i, j)] = 1.0;
                    } else {
                        dl[(i, j)] = 1.0;
                    }
                    let dq = self.youla_derivative(f, l, &df, &dl);
                    let d = self.build(&df, &dl, &dq, false);
                    let v = inner(&ga, &d.a) + inner(&gb, &d.b) + inner(&gc, &d.c) + inner(&gd, &d.d);
                    if which == 0 {
                        grad_f[(i, j)] = v;
                    } else {
                        grad_l[(i, j)] = v;
                    }
                }
            }
        }
        Ok((cost, grad_f, grad_l))
    }

    /// The controller of (F, L): Remark 1 (single zero), [`double::from_gains`] (double zero)
    /// or the conventional observer-based controller x̂⁺ = (A + BF + LC + LDF) x̂ − L y,
    /// u = F x̂ (no zero).
    pub fn controller(&self, f: &DMatrix<f64>, l: &DMatrix<f64>) -> Result<StateSpace> {
        let p = self.plant;
        match self.blocking {
            Blocking::Single => from_gains(p, f, l),
            Blocking::Double => double::from_gains(p, f, l),
            Blocking::None => {
                super::check_gains(self.plant, f, l)?;
                let (a, b, c, d) = (p.a(), p.b(), p.c(), p.d());
                StateSpace::new(
                    a + b * f + l * c + l * d * f,
                    -l,
                    f.clone(),
                    DMatrix::zeros(f.nrows(), l.ncols()),
                    p.domain(),
                )
            }
        }
    }

    /// The realized controller, its diagnostics, and the policy's verdict.
    pub fn assess(
        &self,
        f: &DMatrix<f64>,
        l: &DMatrix<f64>,
        policy: &Policy,
    ) -> Result<(StateSpace, Diagnostics, acceptance::Assessment)> {
        let k = self.controller(f, l)?;
        let diag = match self.blocking {
            Blocking::Double => {
                diagnostics::diagnose_predicted(self.plant, &k, Some(double::predicted_poles(self.plant, f, l)?), None)?
            }
            _ => diagnostics::diagnose(self.plant, &k, Some((f, l)))?,
        };
        let mut policy = policy.clone();
        if self.blocking == Blocking::None {
            policy.require_washout = false;
        }
        let mut verdict = acceptance::assess(self.plant, &diag, None, &policy);
        if self.blocking == Blocking::Double && policy.require_washout {
            let dz = double::check(&k)?;
            if dz.relative_slope > policy.max_blocking_residual {
                verdict.rejections.push(acceptance::Rejection::BlockingSlope {
                    slope: dz.slope,
                    relative: dz.relative_slope,
                    limit: policy.max_blocking_residual,
                });
            }
        }
        Ok((k, diag, verdict))
    }
}

/// Default of [`Spec::stability_margin`]: closed-loop poles within |z| ≤ 0.999.
pub const STABILITY_MARGIN: f64 = 1e-3;

/// Settings of [`design`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Spec {
    /// ρ: the weight of tr E[u uᵀ] against tr E[y yᵀ].
    pub effort_weight: f64,
    pub blocking: Blocking,
    /// Every iterate must pass it (module docs).
    pub policy: Policy,
    /// BFGS iterations per start.
    pub max_iterations: usize,
    /// Other models of the same plant (e.g. identified from parts of the record) with which
    /// every iterate's closed loop must be stable too ([`acceptance::unstable_on`]).
    pub validation: Vec<(String, StateSpace)>,
    /// Every iterate keeps A + BF and A + LC within spectral radius 1 − this: J can stay
    /// finite while a closed-loop pole that barely affects y and u runs to the unit circle,
    /// and such a loop is not one to apply.
    pub stability_margin: f64,
}

impl Spec {
    /// ρ and the blocking zero, the numerical policy, 200 iterations.
    pub fn new(effort_weight: f64, blocking: Blocking) -> Self {
        Spec {
            effort_weight,
            blocking,
            policy: Policy::numerical(),
            max_iterations: 200,
            validation: Vec::new(),
            stability_margin: STABILITY_MARGIN,
        }
    }

    /// The same with models the closed loop must be stable with too.
    pub fn with_validation(mut self, models: Vec<(String, StateSpace)>) -> Self {
        self.validation = models;
        self
    }

    /// The same with at most `n` BFGS iterations per start.
    pub fn with_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
        self
    }

    /// The same with another policy.
    pub fn with_policy(mut self, policy: Policy) -> Self {
        self.policy = policy;
        self
    }
}

/// A starting point of [`design`].
#[derive(Debug, Clone, PartialEq)]
pub struct Start {
    pub name: String,
    pub f: DMatrix<f64>,
    pub l: DMatrix<f64>,
}

/// What became of one start.
#[derive(Debug, Clone, PartialEq)]
pub struct StartReport {
    pub name: String,
    /// J at the start, if it is stable and passed the policy.
    pub start_cost: Option<Cost>,
    /// J at the end of the descent from it.
    pub cost: Option<Cost>,
    pub iterations: usize,
    /// Why the start was not used (unstable, refused by the policy), if it was not.
    pub refused: Option<String>,
}

/// The H2-optimal design.
#[derive(Debug, Clone)]
pub struct H2Design {
    pub controller: StateSpace,
    pub f: DMatrix<f64>,
    pub l: DMatrix<f64>,
    pub blocking: Blocking,
    pub cost: Cost,
    /// The start the design descended from, and every start's outcome.
    pub start: String,
    pub starts: Vec<StartReport>,
    pub diagnostics: Diagnostics,
}

/// The LQR start: F from DLQR with the weights of J on y = C x + D u (state weight CᵀC, cross
/// term CᵀD, input weight DᵀD + ρ I, ρ floored at 1e-6 (1 + ‖CᵀC‖) to keep the Riccati
/// equation regular) and L = −K, the innovation model's own predictor gain (A + LC = A − KC,
/// stable for a model SSARX accepts).
pub fn lqr_start(plant: &StateSpace, dist: &Disturbance, rho: f64) -> Result<Start> {
    let (c, d) = (plant.c(), plant.d());
    let r = plant.ninputs();
    let q = c.transpose() * c;
    let rw = d.transpose() * d + DMatrix::<f64>::identity(r, r) * rho.max(1e-6 * (1.0 + q.norm()));
    let nw = c.transpose() * d;
    let lqr = mateqn::dlqr(plant.a(), plant.b(), &q, &rw, Some(&nw))?;
    Ok(Start {
        name: "LQR with the innovation model's predictor gain".into(),
        f: lqr.f,
        l: -&dist.k,
    })
}

/// Minimizes J over (F, L) from each start (module docs) and returns the best design that
/// passed `spec.policy`. Fails with [`Error::Rejected`] / [`Error::NotStabilizing`] (the first
/// start's reason) when no start is stable and accepted.
pub fn design(plant: &StateSpace, dist: &Disturbance, spec: &Spec, starts: &[Start]) -> Result<H2Design> {
    let prob = Problem::new(plant, dist, spec.effort_weight, spec.blocking)?;
    let mut reports = Vec::new();
    let mut best: Option<(Cost, DMatrix<f64>, DMatrix<f64>, String)> = None;
    let mut first_error: Option<Error> = None;
    for s in starts {
        match descend(&prob, &s.f, &s.l, spec) {
            Ok(d) => {
                reports.push(StartReport {
                    name: s.name.clone(),
                    start_cost: Some(d.start_cost),
                    cost: Some(d.cost),
                    iterations: d.iterations,
                    refused: None,
                });
                if best.as_ref().is_none_or(|b| d.cost.total < b.0.total) {
                    best = Some((d.cost, d.f, d.l, s.name.clone()));
                }
            }
            Err(e) => {
                reports.push(StartReport {
                    name: s.name.clone(),
                    start_cost: None,
                    cost: None,
                    iterations: 0,
                    refused: Some(e.to_string()),
                });
                first_error.get_or_insert(e);
            }
        }
    }
    let Some((cost, f, l, start)) = best else {
        return Err(first_error.unwrap_or_else(|| Error::Invalid("no start given for the H2 design".into())));
    };
    let (controller, diagnostics, _) = prob.assess(&f, &l, &spec.policy)?;
    Ok(H2Design {
        controller,
        f,
        l,
        blocking: spec.blocking,
        cost,
        start,
        starts: reports,
        diagnostics,
    })
}

/// The first of `candidates` (drawn lazily, e.g. designs with ever weaker weights) that the
/// descent of [`design`] could start from: stable within [`Spec::stability_margin`], accepted by
/// `spec.policy` and stable with `spec.validation`. None if none is (or the problem is invalid).
pub fn first_admissible(
    plant: &StateSpace,
    dist: &Disturbance,
    spec: &Spec,
    candidates: impl IntoIterator<Item = Start>,
) -> Option<Start> {
    let prob = Problem::new(plant, dist, spec.effort_weight, spec.blocking).ok()?;
    candidates
        .into_iter()
        .find(|s| admissible(&prob, &s.f, &s.l, spec).is_ok())
}

struct Descent {
    f: DMatrix<f64>,
    l: DMatrix<f64>,
    start_cost: Cost,
    cost: Cost,
    iterations: usize,
}

fn pack(f: &DMatrix<f64>, l: &DMatrix<f64>) -> Vec<f64> {
    f.iter().chain(l.iter()).copied().collect()
}

fn unpack(x: &[f64], f: (usize, usize), l: (usize, usize)) -> (DMatrix<f64>, DMatrix<f64>) {
    let nf = f.0 * f.1;
    (
        DMatrix::from_column_slice(f.0, f.1, &x[..nf]),
        DMatrix::from_column_slice(l.0, l.1, &x[nf..]),
    )
}

/// Does (F, L) pass the policy and the validation models (with its realized controller)?
fn admissible(prob: &Problem<'_>, f: &DMatrix<f64>, l: &DMatrix<f64>, spec: &Spec) -> Result<()> {
    let radius = prob.radius(f, l)?;
    if radius.is_nan() || radius > 1.0 - spec.stability_margin {
        return Err(Error::NotStabilizing(format!(
            "A + BF or A + LC has spectral radius {radius:.6}, beyond the design's limit {:.6}",
            1.0 - spec.stability_margin
        )));
    }
    let (k, _, verdict) = prob.assess(f, l, &spec.policy)?;
    if let Some(r) = verdict.rejections.into_iter().next() {
        return Err(Error::Rejected(r));
    }
    match acceptance::unstable_on(&spec.validation, &k) {
        None => Ok(()),
        Some(r) => Err(Error::Rejected(r)),
    }
}

/// BFGS inside the admissible set from (f0, l0).
fn descend(prob: &Problem<'_>, f0: &DMatrix<f64>, l0: &DMatrix<f64>, spec: &Spec) -> Result<Descent> {
    let (fs, ls) = (f0.shape(), l0.shape());
    let (c0, gf, gl) = prob.cost_and_gradient(f0, l0)?;
    admissible(prob, f0, l0, spec)?;
    let mut x = pack(f0, l0);
    let mut g = pack(&gf, &gl);
    let mut cost = c0;
    let nx = x.len();
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    // Inverse Hessian estimate; the first step moves at most 10 % of the gains' size.
    let scale0 = 0.1 * norm(&x).max(1e-3) / norm(&g).max(f64::MIN_POSITIVE);
    let mut h = DMatrix::<f64>::identity(nx, nx) * scale0;
    let mut iterations = 0;
    let mut first_update = true;
    for _ in 0..spec.max_iterations {
        let gv = nalgebra::DVector::from_column_slice(&g);
        // Along the quasi-Newton direction; if no step along it is admissible (the iterate is
        // at the boundary of the admissible set), once more along the steepest descent, with a
        // fresh Hessian estimate.
        let mut taken = None;
        for attempt in 0..2 {
            if attempt == 1 {
                h = DMatrix::identity(nx, nx) * scale0;
                first_update = true;
            }
            let mut p = -(&h * &gv);
            let mut slope = p.dot(&gv);
            if slope.is_nan() || slope >= 0.0 {
                h = DMatrix::identity(nx, nx) * scale0;
                p = -(&h * &gv);
                slope = p.dot(&gv);
            }
            if slope.is_nan() || slope >= 0.0 {
                break;
            }
            let mut t = 1.0;
            for _ in 0..40 {
                let xn: Vec<f64> = x.iter().zip(p.iter()).map(|(a, b)| a + t * b).collect();
                let (fnew, lnew) = unpack(&xn, fs, ls);
                // The cost first; the adjoint (gradient) only for a step that is taken.
                let decreases = prob
                    .cost(&fnew, &lnew)
                    .is_ok_and(|cn| cn.total <= cost.total + 1e-4 * t * slope);
                if decreases && admissible(prob, &fnew, &lnew, spec).is_ok() {
                    if let Ok((cn, gfn, gln)) = prob.cost_and_gradient(&fnew, &lnew) {
                        taken = Some((xn, cn, pack(&gfn, &gln)));
                        break;
                    }
                }
                t *= 0.5;
            }
            if taken.is_some() {
                break;
            }
        }
        let Some((xn, cn, gn)) = taken else { break };
        iterations += 1;
        let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gn.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy: f64 = s.iter().zip(&y).map(|(a, b)| a * b).sum();
        let decrease = cost.total - cn.total;
        x = xn;
        g = gn;
        cost = cn;
        if sy > 1e-12 * norm(&s) * norm(&y) {
            let sv = nalgebra::DVector::from_column_slice(&s);
            let yv = nalgebra::DVector::from_column_slice(&y);
            if first_update {
                h = DMatrix::identity(nx, nx) * (sy / yv.dot(&yv));
                first_update = false;
            }
            let rho = 1.0 / sy;
            let i = DMatrix::<f64>::identity(nx, nx);
            let left = &i - rho * &sv * yv.transpose();
            let right = &i - rho * &yv * sv.transpose();
            h = &left * &h * &right + rho * &sv * sv.transpose();
        }
        if decrease <= 1e-12 * cost.total.abs().max(f64::MIN_POSITIVE) {
            break;
        }
    }
    let (f, l) = unpack(&x, fs, ls);
    Ok(Descent {
        f,
        l,
        start_cost: c0,
        cost,
        iterations,
    })
}
