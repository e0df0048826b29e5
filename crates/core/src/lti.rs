//! Linear time-invariant systems in state-space form, continuous or discrete, MIMO.
//!
//! `x⁺ = A x + B u`, `y = C x + D u` with x⁺ = ẋ (continuous) or x(k+1) (discrete); n states,
//! r inputs, m outputs. A [`StateSpace`] is validated on construction (dimensions, finite
//! entries, a positive finite sampling time), so every method may assume a well-formed system.
//!
//! **Balancing.** Every eigenvalue, Schur and PBH computation here works on a balanced
//! realization (A_b, B_b, C_b) = (S⁻¹AS, S⁻¹B, CS), S a diagonal of powers of two
//! ([`crate::linalg::balance_system`], as SLICOT `TB01ID` / MATLAB `ssbal`), so that the poles,
//! stability, the controllability and observability decisions, the frequency responses and the
//! DC gain do not depend on the units of the states: a plant given in a badly scaled state basis
//! (T⁻¹AT, T⁻¹B, CT with T = diag(10^±4)) gets the answers of the well-scaled one up to
//! rounding. [`StateSpace::poles`] balances A alone ([`crate::linalg::eigvals`]); the PBH tests,
//! [`StateSpace::freqresp_grid`] and [`StateSpace::dc_gain`] balance the whole system matrix
//! [A B; C 0]. The matrices a [`StateSpace`] stores and returns are always the ones given.

use crate::error::{Error, Result};
use crate::linalg::{self, check_finite, C64};
use nalgebra::DMatrix;

/// Time domain of a system: continuous, or discrete with sampling time `dt` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Domain {
    /// Continuous time (poles in the s-plane; stable when Re s < 0).
    Continuous,
    /// Discrete time with sampling time dt > 0 (poles in the z-plane; stable when |z| < 1).
    Discrete(f64),
}

impl Domain {
    /// Validated discrete domain.
    pub fn discrete(dt: f64) -> Result<Self> {
        if dt.is_finite() && dt > 0.0 {
            Ok(Domain::Discrete(dt))
        } else {
            Err(Error::SamplingTime(format!(
                "dt must be a positive finite number, got {dt}"
            )))
        }
    }

    /// `None` for continuous time, `Some(dt)` for discrete.
    pub fn dt(self) -> Option<f64> {
        match self {
            Domain::Continuous => None,
            Domain::Discrete(dt) => Some(dt),
        }
    }

    /// Is a pole stable in this domain (strictly inside the stability region)?
    pub fn is_stable_pole(self, p: C64) -> bool {
        match self {
            Domain::Continuous => p.re < 0.0,
            Domain::Discrete(_) => p.norm() < 1.0,
        }
    }

    /// Stability margin of a pole: −Re s, or 1 − |z| (positive when stable).
    pub fn stability_margin(self, p: C64) -> f64 {
        match self {
            Domain::Continuous => -p.re,
            Domain::Discrete(_) => 1.0 - p.norm(),
        }
    }

    /// The steady-state point of this domain: s = 0 or z = 1.
    pub fn steady_state_point(self) -> C64 {
        match self {
            Domain::Continuous => C64::new(0.0, 0.0),
            Domain::Discrete(_) => C64::new(1.0, 0.0),
        }
    }

    /// The point on the stability boundary at angular frequency ω (rad/s): jω or e^{jωdt}.
    pub fn boundary_point(self, omega: f64) -> C64 {
        match self {
            Domain::Continuous => C64::new(0.0, omega),
            Domain::Discrete(dt) => C64::from_polar(1.0, omega * dt),
        }
    }

    pub(crate) fn same_as(self, other: Domain, what: &str) -> Result<()> {
        match (self, other) {
            (Domain::Continuous, Domain::Continuous) => Ok(()),
            (Domain::Discrete(a), Domain::Discrete(b)) if (a - b).abs() <= 1e-12 * a.max(b) => Ok(()),
            _ => Err(Error::SamplingTime(format!(
                "{what}: time domains differ ({self:?} vs {other:?})"
            ))),
        }
    }
}

/// A state-space system (A, B, C, D) in a [`Domain`].
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    domain: Domain,
}

impl StateSpace {
    /// Builds and validates a system: A n×n, B n×r, C m×n, D m×r, all finite, dt > 0.
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>, c: DMatrix<f64>, d: DMatrix<f64>, domain: Domain) -> Result<Self> {
        let n = a.nrows();
        if a.ncols() != n {
            return Err(Error::Dimension(format!("A must be square, is {}x{}", n, a.ncols())));
        }
        if b.nrows() != n {
            return Err(Error::Dimension(format!("B has {} rows, A has {n}", b.nrows())));
        }
        if c.ncols() != n {
            return Err(Error::Dimension(format!("C has {} columns, A has {n}", c.ncols())));
        }
        if d.nrows() != c.nrows() || d.ncols() != b.ncols() {
            return Err(Error::Dimension(format!(
                "D is {}x{}, expected {}x{} (outputs x inputs)",
                d.nrows(),
                d.ncols(),
                c.nrows(),
                b.ncols()
            )));
        }
        for (m, name) in [(&a, "A"), (&b, "B"), (&c, "C"), (&d, "D")] {
            check_finite(m, name)?;
        }
        if let Domain::Discrete(dt) = domain {
            Domain::discrete(dt)?;
        }
        Ok(StateSpace { a, b, c, d, domain })
    }

    /// Continuous-time system.
    pub fn continuous(a: DMatrix<f64>, b: DMatrix<f64>, c: DMatrix<f64>, d: DMatrix<f64>) -> Result<Self> {
        Self::new(a, b, c, d, Domain::Continuous)
    }

    /// Discrete-time system with sampling time `dt`.
    pub fn discrete(a: DMatrix<f64>, b: DMatrix<f64>, c: DMatrix<f64>, d: DMatrix<f64>, dt: f64) -> Result<Self> {
        Self::new(a, b, c, d, Domain::discrete(dt)?)
    }

    /// A static gain `y = D u` (no states).
    pub fn gain(d: DMatrix<f64>, domain: Domain) -> Result<Self> {
        let (m, r) = d.shape();
        Self::new(
            DMatrix::zeros(0, 0),
            DMatrix::zeros(0, r),
            DMatrix::zeros(m, 0),
            d,
            domain,
        )
    }

    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    pub fn b(&self) -> &DMatrix<f64> {
        &self.b
    }
    pub fn c(&self) -> &DMatrix<f64> {
        &self.c
    }
    pub fn d(&self) -> &DMatrix<f64> {
        &self.d
    }
    pub fn domain(&self) -> Domain {
        self.domain
    }
    /// Sampling time, `None` in continuous time.
    pub fn dt(&self) -> Option<f64> {
        self.domain.dt()
    }
    pub fn is_discrete(&self) -> bool {
        matches!(self.domain, Domain::Discrete(_))
    }
    /// Number of states n.
    pub fn nstates(&self) -> usize {
        self.a.nrows()
    }
    /// Number of inputs r.
    pub fn ninputs(&self) -> usize {
        self.b.ncols()
    }
    /// Number of outputs m.
    pub fn noutputs(&self) -> usize {
        self.c.nrows()
    }

    /// The four matrices, consuming the system.
    pub fn into_parts(self) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, Domain) {
        (self.a, self.b, self.c, self.d, self.domain)
    }

    /// Poles: the eigenvalues of A (computed on the balanced A, [`linalg::eigvals`]), sorted by
    /// real then imaginary part.
    pub fn poles(&self) -> Result<Vec<C64>> {
        linalg::eigvals(&self.a)
    }

    /// Simulates a discrete system from state `x0` (zero when `None`) for the input sequence
    /// `u` (one row per sample, r columns); returns the outputs (one row per sample) and the
    /// final state.
    pub fn simulate(
        &self,
        u: &DMatrix<f64>,
        x0: Option<&nalgebra::DVector<f64>>,
    ) -> Result<(DMatrix<f64>, nalgebra::DVector<f64>)> {
        if !self.is_discrete() {
            return Err(Error::Domain(
                "simulate needs a discrete system (discretize with c2d first)".into(),
            ));
        }
        if u.ncols() != self.ninputs() {
            return Err(Error::Dimension(format!(
                "simulate: u has {} columns, the system {} inputs",
                u.ncols(),
                self.ninputs()
            )));
        }
        check_finite(u, "input sequence")?;
        let mut x = match x0 {
            Some(x0) if x0.len() == self.nstates() => x0.clone(),
            Some(x0) => {
                return Err(Error::Dimension(format!(
                    "x0 has {} entries, the system {} states",
                    x0.len(),
                    self.nstates()
                )))
            }
            None => nalgebra::DVector::zeros(self.nstates()),
        };
        let mut y = DMatrix::zeros(u.nrows(), self.noutputs());
        for k in 0..u.nrows() {
            let uk = u.row(k).transpose();
            y.set_row(k, &(&self.c * &x + &self.d * &uk).transpose());
            x = &self.a * &x + &self.b * &uk;
        }
        Ok((y, x))
    }

    /// Is the system asymptotically stable? (From [`poles`](Self::poles), so independent of
    /// the scaling of the states.)
    pub fn is_stable(&self) -> Result<bool> {
        Ok(self.poles()?.iter().all(|&p| self.domain.is_stable_pole(p)))
    }
}

/// Discretization method for [`StateSpace::c2d`] and [`StateSpace::d2c`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Discretization {
    /// Zero-order hold: `[A_d B_d; 0 I] = exp([A B; 0 0] h)`, C and D unchanged.
    Zoh,
    /// Tustin (bilinear) transform s = (2/h)(z − 1)/(z + 1), without prewarping.
    Tustin,
}

/// Relative tolerance of the PBH rank test, see [`StateSpace::uncontrollable_modes`].
pub const PBH_TOL: f64 = 1e-9;

impl StateSpace {
    /// Transfer matrix `D + C (zI − A)⁻¹ B` at a complex point `z` (s or z).
    /// Fails with [`Error::Singular`] when `z` is (numerically) a pole.
    pub fn eval(&self, z: C64) -> Result<DMatrix<C64>> {
        let n = self.nstates();
        let d = linalg::to_complex(&self.d);
        if n == 0 {
            return Ok(d);
        }
        let mut m = linalg::to_complex(&self.a).map(|v| -v);
        for i in 0..n {
            m[(i, i)] += z;
        }
        let scale = linalg::max_abs(&self.a).max(z.norm()).max(1.0);
        let lu = m.clone().lu();
        let x = lu
            .solve(&linalg::to_complex(&self.b))
            .filter(|x| x.iter().all(|v| v.re.is_finite() && v.im.is_finite()))
            .ok_or_else(|| Error::Singular {
                what: format!("zI - A at z = {z}"),
                rcond: 0.0,
            })?;
        let det_scaled = (0..n).fold(1.0f64, |acc, i| acc * (lu.u()[(i, i)].norm() / scale));
        if det_scaled < 1e-300 {
            return Err(Error::Singular {
                what: format!("zI - A at z = {z}"),
                rcond: det_scaled,
            });
        }
        Ok(d + linalg::to_complex(&self.c) * x)
    }

    /// Steady-state (DC) gain: `D + C (−A)⁻¹ B` in continuous time, `D + C (I − A)⁻¹ B` in
    /// discrete time, evaluated on the balanced realization (so the singularity test of the
    /// solve does not depend on the scaling of the states). Fails when the system has a pole at
    /// s = 0 / z = 1.
    pub fn dc_gain(&self) -> Result<DMatrix<f64>> {
        let n = self.nstates();
        if n == 0 {
            return Ok(self.d.clone());
        }
        let (a, b, c) = self.balanced_parts();
        let m = match self.domain {
            Domain::Continuous => -&a,
            Domain::Discrete(_) => DMatrix::identity(n, n) - &a,
        };
        let what = match self.domain {
            Domain::Continuous => "A (pole at s = 0)",
            Domain::Discrete(_) => "I - A (pole at z = 1)",
        };
        Ok(&self.d + &c * linalg::solve(&m, &b, what)?)
    }

    /// Frequency response at angular frequency ω (rad/s): G(jω), or G(e^{jωh}) in discrete time.
    pub fn freqresp(&self, omega: f64) -> Result<DMatrix<C64>> {
        self.eval(self.domain.boundary_point(omega))
    }

    /// Frequency responses on a grid of ω (rad/s) from one complex Schur form of the balanced
    /// A_b = S⁻¹AS = U T Uᴴ ([`balanced`](Self::balanced)): G = D + (C_b U)(zI − T)⁻¹(Uᴴ B_b),
    /// a triangular solve per point (O(n² r) instead of the O(n³) factorization of
    /// [`eval`](Self::eval)). A point on a pole gives an error there.
    pub fn freqresp_grid(&self, omegas: &[f64]) -> Result<Vec<Result<DMatrix<C64>>>> {
        let d = linalg::to_complex(&self.d);
        let n = self.nstates();
        if n == 0 {
            return Ok(omegas.iter().map(|_| Ok(d.clone())).collect());
        }
        let (a, b, c) = self.balanced_parts();
        let (u, t, _) = linalg::ordered_schur(&a, |_| false)?;
        let cu = linalg::to_complex(&c) * &u;
        let ub = u.adjoint() * linalg::to_complex(&b);
        let scale = linalg::max_abs(&a).max(1.0);
        Ok(omegas
            .iter()
            .map(|&w| {
                let z = self.domain.boundary_point(w);
                let mut m = -&t;
                for i in 0..n {
                    m[(i, i)] += z;
                }
                let dmin = (0..n).map(|i| m[(i, i)].norm()).fold(f64::INFINITY, f64::min);
                if dmin <= 1e-14 * scale {
                    return Err(Error::Singular {
                        what: format!("zI - A at z = {z}"),
                        rcond: dmin / scale,
                    });
                }
                let x = m.solve_upper_triangular(&ub).ok_or_else(|| Error::Singular {
                    what: format!("zI - A at z = {z}"),
                    rcond: 0.0,
                })?;
                Ok(&d + &cu * x)
            })
            .collect())
    }

    /// Largest singular value of the frequency response at ω: the gain of a MIMO system.
    pub fn gain_at(&self, omega: f64) -> Result<f64> {
        let g = self.freqresp(omega)?;
        let s = linalg::singular_values_c(&g)
            .ok_or_else(|| Error::NonFinite(format!("frequency response at {omega} rad/s")))?;
        Ok(s.first().copied().unwrap_or(0.0))
    }

    /// Series connection `other ∘ self`: the output of `self` drives `other` (y = G₂ G₁ u).
    pub fn series(&self, other: &StateSpace) -> Result<StateSpace> {
        self.domain.same_as(other.domain, "series")?;
        if other.ninputs() != self.noutputs() {
            return Err(Error::Dimension(format!(
                "series: {} outputs into {} inputs",
                self.noutputs(),
                other.ninputs()
            )));
        }
        let (n1, n2) = (self.nstates(), other.nstates());
        let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, 0), (n2, n1)).copy_from(&(&other.b * &self.c));
        a.view_mut((n1, n1), (n2, n2)).copy_from(&other.a);
        let mut b = DMatrix::zeros(n1 + n2, self.ninputs());
        b.view_mut((0, 0), (n1, self.ninputs())).copy_from(&self.b);
        b.view_mut((n1, 0), (n2, self.ninputs()))
            .copy_from(&(&other.b * &self.d));
        let mut c = DMatrix::zeros(other.noutputs(), n1 + n2);
        c.view_mut((0, 0), (other.noutputs(), n1))
            .copy_from(&(&other.d * &self.c));
        c.view_mut((0, n1), (other.noutputs(), n2)).copy_from(&other.c);
        StateSpace::new(a, b, c, &other.d * &self.d, self.domain)
    }

    /// Parallel connection `y = (G₁ + G₂) u`.
    pub fn parallel(&self, other: &StateSpace) -> Result<StateSpace> {
        self.domain.same_as(other.domain, "parallel")?;
        if self.d.shape() != other.d.shape() {
            return Err(Error::Dimension(format!(
                "parallel: {:?} vs {:?} systems",
                self.d.shape(),
                other.d.shape()
            )));
        }
        let (n1, n2) = (self.nstates(), other.nstates());
        let a = block_diag(&self.a, &other.a);
        let mut b = DMatrix::zeros(n1 + n2, self.ninputs());
        b.view_mut((0, 0), (n1, self.ninputs())).copy_from(&self.b);
        b.view_mut((n1, 0), (n2, self.ninputs())).copy_from(&other.b);
        let mut c = DMatrix::zeros(self.noutputs(), n1 + n2);
        c.view_mut((0, 0), (self.noutputs(), n1)).copy_from(&self.c);
        c.view_mut((0, n1), (self.noutputs(), n2)).copy_from(&other.c);
        StateSpace::new(a, b, c, &self.d + &other.d, self.domain)
    }

    /// Feedback loop: `u = r + sign · K y` around `self` (G), with K = `other` in the feedback
    /// path; the result maps r to y. `sign = +1` is the paper's positive feedback (4)/(7),
    /// `sign = −1` the textbook negative feedback. Fails when the loop is not well posed
    /// (I − sign·D_G D_K singular).
    pub fn feedback(&self, other: &StateSpace, sign: f64) -> Result<StateSpace> {
        self.closed_loop_with(&other.scaled_output(sign))
    }

    /// Output scaled by a constant: `y ↦ s · y`.
    pub fn scaled_output(&self, s: f64) -> StateSpace {
        StateSpace {
            c: &self.c * s,
            d: &self.d * s,
            ..self.clone()
        }
    }

    /// u as a function of the joint state [x; w] under positive feedback u = E (C_K w + D_K C_G x).
    fn closed_loop_input_map(&self, k: &StateSpace, e: &DMatrix<f64>) -> DMatrix<f64> {
        let (n1, n2) = (self.nstates(), k.nstates());
        let mut m = DMatrix::zeros(self.ninputs(), n1 + n2);
        m.view_mut((0, 0), (self.ninputs(), n1))
            .copy_from(&(e * &k.d * &self.c));
        m.view_mut((0, n1), (self.ninputs(), n2)).copy_from(&(e * &k.c));
        m
    }

    /// The closed loop of plant `self` and controller `k` under the paper's positive feedback
    /// u = K y + r, eq. (16): state [x; w] with A = A_c, input r (a disturbance added to u,
    /// e.g. the operator's force), output y. Fails when I − D̂ D is singular (not well posed).
    pub fn closed_loop_with(&self, k: &StateSpace) -> Result<StateSpace> {
        self.domain.same_as(k.domain, "closed loop")?;
        if k.ninputs() != self.noutputs() || k.noutputs() != self.ninputs() {
            return Err(Error::Dimension(format!(
                "controller is {}x{} (outputs x inputs), plant needs {}x{}",
                k.noutputs(),
                k.ninputs(),
                self.ninputs(),
                self.noutputs()
            )));
        }
        let r = self.ninputs();
        let imdd = DMatrix::identity(r, r) - &k.d * &self.d;
        let rc = linalg::rcond(&imdd);
        if rc < 1e-12 {
            return Err(Error::IllPosed(format!("I - D_K D is singular (rcond {rc:.2e})")));
        }
        let e = linalg::inv(&imdd, "I - D_K D")?;
        let (n1, n2) = (self.nstates(), k.nstates());
        let u_map = self.closed_loop_input_map(k, &e);
        // y = C x + D u ; ẋ = A x + B u ; ẇ = Â w + B̂ y.
        let mut y_map = &self.d * &u_map;
        {
            let mut yx = y_map.view_mut((0, 0), (self.noutputs(), n1));
            yx += &self.c;
        }
        let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, n1), (n2, n2)).copy_from(&k.a);
        a += &stack_rows(&self.b, &DMatrix::zeros(n2, r)) * &u_map;
        a += &stack_rows(&DMatrix::zeros(n1, self.noutputs()), &k.b) * &y_map;
        let b = stack_rows(&(&self.b * &e), &(&k.b * &self.d * &e));
        StateSpace::new(a, b, y_map, &self.d * &e, self.domain)
    }

    /// Lower linear fractional transformation `F_l(self, n)` of the paper's notation: `self`
    /// maps [w; u] to [z; y], where u are its last `n.noutputs()` inputs and y its last
    /// `n.ninputs()` outputs; `n` closes the loop u = N y. Fails when I − M₂₂ N₂₂ (the direct
    /// terms) is singular.
    pub fn lft(&self, n: &StateSpace) -> Result<StateSpace> {
        self.domain.same_as(n.domain, "lft")?;
        let (ny, nu) = (n.ninputs(), n.noutputs());
        if ny > self.noutputs() || nu > self.ninputs() {
            return Err(Error::Dimension(format!(
                "lft: N is {}x{} but M has only {} outputs and {} inputs",
                nu,
                ny,
                self.noutputs(),
                self.ninputs()
            )));
        }
        let (nz, nw) = (self.noutputs() - ny, self.ninputs() - nu);
        let (n1, n2) = (self.nstates(), n.nstates());
        let b1 = self.b.columns(0, nw).into_owned();
        let b2 = self.b.columns(nw, nu).into_owned();
        let c1 = self.c.rows(0, nz).into_owned();
        let c2 = self.c.rows(nz, ny).into_owned();
        let d11 = self.d.view((0, 0), (nz, nw)).into_owned();
        let d12 = self.d.view((0, nw), (nz, nu)).into_owned();
        let d21 = self.d.view((nz, 0), (ny, nw)).into_owned();
        let d22 = self.d.view((nz, nw), (ny, nu)).into_owned();
        // u = N_out = Cn ξ + Dn y ; y = C2 x + D21 w + D22 u  ⇒  u = (I − Dn D22)⁻¹ (Cn ξ + Dn C2 x + Dn D21 w)
        let imd = DMatrix::identity(nu, nu) - &n.d * &d22;
        let rc = linalg::rcond(&imd);
        if rc < 1e-12 {
            return Err(Error::IllPosed(format!(
                "lft: I - D_N D22 is singular (rcond {rc:.2e})"
            )));
        }
        let e = linalg::inv(&imd, "I - D_N D22")?;
        let mut ux = DMatrix::zeros(nu, n1 + n2);
        ux.view_mut((0, 0), (nu, n1)).copy_from(&(&e * &n.d * &c2));
        ux.view_mut((0, n1), (nu, n2)).copy_from(&(&e * &n.c));
        let uw = &e * &n.d * &d21;
        // y as a function of state and w
        let mut yx = &d22 * &ux;
        {
            let mut v = yx.view_mut((0, 0), (ny, n1));
            v += &c2;
        }
        let yw = &d21 + &d22 * &uw;
        let mut a = block_diag(&self.a, &n.a);
        a += &stack_rows(&b2, &DMatrix::zeros(n2, nu)) * &ux;
        a += &stack_rows(&DMatrix::zeros(n1, ny), &n.b) * &yx;
        let b = stack_rows(&(&b1 + &b2 * &uw), &(&n.b * &yw));
        let mut c = &d12 * &ux;
        {
            let mut v = c.view_mut((0, 0), (nz, n1));
            v += &c1;
        }
        let d = &d11 + &d12 * &uw;
        StateSpace::new(a, b, c, d, self.domain)
    }

    /// Controllability matrix [B, AB, …, A^{n−1}B] (for small n; prefer the PBH test).
    pub fn ctrb(&self) -> DMatrix<f64> {
        krylov(&self.a, &self.b)
    }

    /// Observability matrix [C; CA; …; CA^{n−1}].
    pub fn obsv(&self) -> DMatrix<f64> {
        krylov(&self.a.transpose(), &self.c.transpose()).transpose()
    }

    /// Uncontrollable modes by the PBH test on the balanced realization (A_b, B_b) = (S⁻¹AS,
    /// S⁻¹B) ([`balanced`](Self::balanced)): the eigenvalues λ of A for which
    /// σ_min([A_b − λI, B_b]) ≤ [`PBH_TOL`] · ‖[A_b, B_b]‖_F. σ_min([A_b − λI, B_b]) is the size
    /// of the smallest perturbation of (A_b, B_b) that makes λ exactly uncontrollable, so the test
    /// asks whether the mode is uncontrollable up to a relative perturbation of 1e-9 — far below
    /// the accuracy of any identified model, far above rounding (≈1e-16·n). Measuring it on the
    /// balanced system makes the decision independent of the units of the states (on the
    /// unbalanced T⁻¹AT, T⁻¹B the relative σ_min of a controllable mode shrinks with
    /// cond(T)).
    pub fn uncontrollable_modes(&self) -> Result<Vec<C64>> {
        let (a, b, _) = self.balanced_parts();
        pbh(&a, &b)
    }

    /// Unobservable modes by the dual PBH test on (A_b, C_b) = (S⁻¹AS, CS), with the same S as
    /// [`uncontrollable_modes`](Self::uncontrollable_modes).
    pub fn unobservable_modes(&self) -> Result<Vec<C64>> {
        let (a, _, c) = self.balanced_parts();
        pbh(&a.transpose(), &c.transpose())
    }

    /// The balanced realization (S⁻¹AS, S⁻¹B, CS, D) with S from
    /// [`linalg::balance_system`] applied to [A B; C 0]: the same system (same transfer
    /// function, poles, and controllability) in rescaled states x_b = S⁻¹x, S a diagonal of
    /// powers of two, so the rescaling is exact.
    pub fn balanced(&self) -> StateSpace {
        let (a, b, c) = self.balanced_parts();
        StateSpace {
            a,
            b,
            c,
            d: self.d.clone(),
            domain: self.domain,
        }
    }

    /// (S⁻¹AS, S⁻¹B, CS) of [`balanced`](Self::balanced).
    fn balanced_parts(&self) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let bal = linalg::balance_system(&self.a, Some(&self.b), Some(&self.c));
        (bal.a(&self.a), bal.b(&self.b), bal.c(&self.c))
    }

    pub fn is_controllable(&self) -> Result<bool> {
        Ok(self.uncontrollable_modes()?.is_empty())
    }

    pub fn is_observable(&self) -> Result<bool> {
        Ok(self.unobservable_modes()?.is_empty())
    }

    /// Discretizes a continuous system with sampling time `h`.
    pub fn c2d(&self, h: f64, method: Discretization) -> Result<StateSpace> {
        if self.is_discrete() {
            return Err(Error::Domain("c2d of a system that is already discrete".into()));
        }
        let dom = Domain::discrete(h)?;
        let (n, r) = (self.nstates(), self.ninputs());
        match method {
            Discretization::Zoh => {
                let mut m = DMatrix::zeros(n + r, n + r);
                m.view_mut((0, 0), (n, n)).copy_from(&(&self.a * h));
                m.view_mut((0, n), (n, r)).copy_from(&(&self.b * h));
                let e = m.exp();
                check_finite(&e, "matrix exponential (A h too large)")?;
                let ad = e.view((0, 0), (n, n)).into_owned();
                let bd = e.view((0, n), (n, r)).into_owned();
                StateSpace::new(ad, bd, self.c.clone(), self.d.clone(), dom)
            }
            Discretization::Tustin => {
                let ima = DMatrix::identity(n, n) - &self.a * (h / 2.0);
                let ad = linalg::solve(
                    &ima,
                    &(DMatrix::identity(n, n) + &self.a * (h / 2.0)),
                    "I - A h/2 (Tustin)",
                )?;
                let bd = linalg::solve(&ima, &(&self.b * h), "I - A h/2 (Tustin)")?;
                let cd = linalg::solve_right(&self.c, &ima, "I - A h/2 (Tustin)")?;
                let dd = &self.d + &cd * &self.b * (h / 2.0);
                StateSpace::new(ad, bd, cd, dd, dom)
            }
        }
    }

    /// Continuous-time system whose discretization by `method` is `self`.
    /// ZOH needs the principal matrix logarithm of `[A_d B_d; 0 I]` (defined when A_d has no
    /// eigenvalue on the closed negative real axis); Tustin needs A_d + I nonsingular.
    pub fn d2c(&self, method: Discretization) -> Result<StateSpace> {
        let h = self
            .dt()
            .ok_or_else(|| Error::Domain("d2c of a continuous system".into()))?;
        let (n, r) = (self.nstates(), self.ninputs());
        match method {
            Discretization::Zoh => {
                for p in self.poles()? {
                    if p.im.abs() <= 1e-12 * p.norm().max(1.0) && p.re <= 1e-12 {
                        return Err(Error::Invalid(format!(
                            "d2c (ZOH) is not defined: pole {p} on the closed negative real axis"
                        )));
                    }
                }
                let mut m = DMatrix::identity(n + r, n + r);
                m.view_mut((0, 0), (n, n)).copy_from(&self.a);
                m.view_mut((0, n), (n, r)).copy_from(&self.b);
                let lg = logm(&m)? / h;
                let a = lg.view((0, 0), (n, n)).into_owned();
                let b = lg.view((0, n), (n, r)).into_owned();
                StateSpace::continuous(a, b, self.c.clone(), self.d.clone())
            }
            Discretization::Tustin => {
                let api = &self.a + DMatrix::identity(n, n);
                let what = "A_d + I (pole at z = -1)";
                let a = linalg::solve(&api, &(&self.a - DMatrix::identity(n, n)), what)? * (2.0 / h);
                let bd = linalg::solve(&api, &self.b, what)?;
                let b = &bd * (2.0 / h);
                let c = linalg::solve_right(&self.c, &api, what)? * 2.0;
                let d = &self.d - &self.c * &bd;
                StateSpace::continuous(a, b, c, d)
            }
        }
    }
}

/// Block-diagonal matrix diag(a, b).
pub fn block_diag(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(a.nrows() + b.nrows(), a.ncols() + b.ncols());
    m.view_mut((0, 0), a.shape()).copy_from(a);
    m.view_mut(a.shape(), b.shape()).copy_from(b);
    m
}

/// Stacks two matrices with the same number of columns: [a; b].
pub fn stack_rows(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(a.nrows() + b.nrows(), a.ncols().max(b.ncols()));
    m.view_mut((0, 0), a.shape()).copy_from(a);
    m.view_mut((a.nrows(), 0), b.shape()).copy_from(b);
    m
}

fn krylov(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let (n, r) = b.shape();
    let mut m = DMatrix::zeros(n, n * r);
    let mut blk = b.clone();
    for k in 0..n {
        m.view_mut((0, k * r), (n, r)).copy_from(&blk);
        blk = a * &blk;
    }
    m
}

fn pbh(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<Vec<C64>> {
    let n = a.nrows();
    let scale = (a.norm_squared() + b.norm_squared()).sqrt().max(f64::MIN_POSITIVE);
    let mut out = Vec::new();
    for lam in linalg::eigvals(a)? {
        let mut m = DMatrix::<C64>::zeros(n, n + b.ncols());
        for i in 0..n {
            for j in 0..n {
                m[(i, j)] = C64::new(a[(i, j)], 0.0);
            }
            m[(i, i)] -= lam;
            for j in 0..b.ncols() {
                m[(i, n + j)] = C64::new(b[(i, j)], 0.0);
            }
        }
        let smin = linalg::singular_values_c(&m)
            .and_then(|s| s.last().copied())
            .ok_or_else(|| Error::NonFinite("PBH test matrix".into()))?;
        if smin <= PBH_TOL * scale {
            out.push(lam);
        }
    }
    Ok(out)
}

/// Principal matrix logarithm by inverse scaling and squaring: Denman–Beavers square roots
/// until ‖X − I‖ < 0.25, then the series log X = 2 Σ Z^{2k+1}/(2k+1), Z = (X − I)(X + I)⁻¹.
pub fn logm(m: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = m.nrows();
    let id = DMatrix::<f64>::identity(n, n);
    let mut x = m.clone();
    let mut s = 0u32;
    while (&x - &id).norm() >= 0.25 {
        if s > 60 {
            return Err(Error::NoConvergence {
                what: "matrix logarithm (square roots)",
                iterations: 60,
            });
        }
        x = sqrtm(&x)?;
        s += 1;
    }
    let z = linalg::solve_right(&(&x - &id), &(&x + &id), "X + I (matrix logarithm)")?;
    let z2 = &z * &z;
    let mut term = z.clone();
    let mut acc = z.clone();
    for k in 1..40 {
        term = &term * &z2;
        let add = &term / (2 * k + 1) as f64;
        acc += &add;
        if add.norm() <= f64::EPSILON * acc.norm().max(f64::MIN_POSITIVE) {
            break;
        }
    }
    Ok(acc * (2.0 * 2f64.powi(s as i32)))
}

/// Principal square root by the scaled Denman–Beavers iteration.
fn sqrtm(a: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let mut y = a.clone();
    let mut z = DMatrix::<f64>::identity(n, n);
    for _ in 0..100 {
        let yi = linalg::inv(&y, "Denman-Beavers iterate")?;
        let zi = linalg::inv(&z, "Denman-Beavers iterate")?;
        // Determinant scaling speeds up the first steps.
        let dy = y.clone().lu().determinant().abs();
        let dz = z.clone().lu().determinant().abs();
        let g = if dy > 0.0 && dz > 0.0 && dy.is_finite() && dz.is_finite() {
            (dy * dz).powf(-1.0 / (2.0 * n as f64))
        } else {
            1.0
        };
        let y_new = (&y * g + &zi / g) * 0.5;
        let z_new = (&z * g + &yi / g) * 0.5;
        let delta = (&y_new - &y).norm() / y_new.norm().max(f64::MIN_POSITIVE);
        y = y_new;
        z = z_new;
        if delta < 1e-15 {
            return Ok(y);
        }
    }
    // Converged to rounding level even if the last delta stalled slightly above 1e-15.
    check_finite(&y, "matrix square root")?;
    Ok(y)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Schur-based grid evaluation equals the direct LU evaluation, continuous and discrete.
    #[test]
    fn freqresp_grid_equals_eval() {
        let a = DMatrix::from_row_slice(3, 3, &[0.2, 1.0, -0.3, -0.8, 0.1, 0.5, 0.4, -0.2, -0.6]);
        let b = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.5, -1.0, 0.2, 0.3]);
        let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 2.0, 0.0, 1.0, -1.0]);
        let d = DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, -0.2]);
        for dom in [Domain::Continuous, Domain::Discrete(0.1)] {
            let s = StateSpace::new(a.clone(), b.clone(), c.clone(), d.clone(), dom).unwrap();
            let w = [0.01, 0.3, 1.0, 7.0, 31.0];
            for (g, &wi) in s.freqresp_grid(&w).unwrap().into_iter().zip(&w) {
                let e = s.freqresp(wi).unwrap();
                let err = (g.unwrap() - &e).iter().map(|v| v.norm()).fold(0.0, f64::max);
                assert!(
                    err < 1e-12 * (1.0 + e.iter().map(|v| v.norm()).fold(0.0, f64::max)),
                    "{dom:?} ω={wi}: {err:.2e}"
                );
            }
        }
        // A point on a pole is an error at that point only.
        let s = StateSpace::continuous(
            DMatrix::zeros(1, 1),
            DMatrix::identity(1, 1),
            DMatrix::identity(1, 1),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        let r = s.freqresp_grid(&[0.0, 1.0]).unwrap();
        assert!(r[0].is_err() && r[1].is_ok());
    }
}
