//! The cart and pendulum on an inclined rail (docs/plant.md).
//!
//! Rail at angle α above horizontal; x is the cart position along the rail, θ the pendulum
//! angle from the rail's normal (the pendulum is vertical at θ = α). With J′ = J + m l²:
//! ```text
//! (M+m) ẍ + m l cos θ θ̈ − m l sin θ θ̇² + (M+m) g sin α = F
//! m l cos θ ẍ + J′ θ̈ − m g l sin(θ − α) = 0
//! ```
//! These are the Euler–Lagrange equations of T = ½(M+m)ẋ² + m l cos θ ẋ θ̇ + ½J′θ̇²,
//! V = (M+m) g x sin α + m g l cos(θ − α), so T + V is conserved when F = 0.

use nalgebra::DMatrix;
use washout_core::{Result, StateSpace};

/// Physical parameters (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Cart mass M (kg).
    pub cart_mass: f64,
    /// Pendulum mass m (kg).
    pub mass: f64,
    /// Joint to centre of gravity l (m).
    pub length: f64,
    /// Inertia about the centre of gravity J (kg m²).
    pub inertia: f64,
    /// Rail angle α (rad).
    pub alpha: f64,
    pub g: f64,
}

impl Default for Params {
    /// The paper's values; the pendulum is a uniform 1 m rod (J = m l²/3).
    fn default() -> Self {
        let (m, l) = (0.056, 0.5);
        Params {
            cart_mass: 0.235,
            mass: m,
            length: l,
            inertia: m * l * l / 3.0,
            alpha: 0.18,
            g: 9.81,
        }
    }
}

/// How the cart is driven.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuator {
    /// Force along the rail (N): the paper's experiment.
    Force,
    /// Cart acceleration commanded directly (m/s²).
    Acceleration,
    /// Position servo ẍ = ω²(x_cmd − x) − 2ζω ẋ, input x_cmd (m): what a mouse drives.
    PositionServo { omega: f64, zeta: f64 },
}

/// State [x, ẋ, θ, θ̇].
pub type State = [f64; 4];

/// The plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InclinedPendulum {
    pub params: Params,
    pub actuator: Actuator,
    /// Rail half length (m): |x| beyond it ends a run.
    pub rail: f64,
}

impl Default for InclinedPendulum {
    fn default() -> Self {
        InclinedPendulum {
            params: Params::default(),
            actuator: Actuator::Force,
            rail: 1.0,
        }
    }
}

impl InclinedPendulum {
    /// J′ = J + m l².
    fn jp(&self) -> f64 {
        let p = &self.params;
        p.inertia + p.mass * p.length * p.length
    }

    /// Force that holds the cart still at θ = α: (M+m) g sin α.
    pub fn holding_force(&self) -> f64 {
        let p = &self.params;
        (p.cart_mass + p.mass) * p.g * p.alpha.sin()
    }

    /// Time derivative of the state under the input `v` (force, acceleration or position
    /// command, by the actuator).
    pub fn rhs(&self, s: &State, v: f64) -> State {
        let (sa, ca) = self.params.alpha.sin_cos();
        self.rhs_with(s, v, sa, ca)
    }

    /// [`rhs`](Self::rhs) with sin α and cos α given (computed once per sample by [`step`](Self::step)).
    fn rhs_with(&self, s: &State, v: f64, sin_a: f64, cos_a: f64) -> State {
        let p = &self.params;
        let [x, xd, th, thd] = *s;
        let (sn, cs) = th.sin_cos();
        let ml = p.mass * p.length;
        let jp = self.jp();
        // sin(θ − α) from sin θ, cos θ: one transcendental call per evaluation.
        let grav = p.mass * p.g * p.length * (sn * cos_a - cs * sin_a);
        let xdd_of = |xdd: f64| (grav - ml * cs * xdd) / jp;
        match self.actuator {
            Actuator::Force => {
                let mt = p.cart_mass + p.mass;
                let r1 = v + ml * sn * thd * thd - mt * p.g * sin_a;
                let det = mt * jp - (ml * cs) * (ml * cs);
                let xdd = (jp * r1 - ml * cs * grav) / det;
                let thdd = (mt * grav - ml * cs * r1) / det;
                [xd, xdd, thd, thdd]
            }
            Actuator::Acceleration => [xd, v, thd, xdd_of(v)],
            Actuator::PositionServo { omega, zeta } => {
                let xdd = omega * omega * (v - x) - 2.0 * zeta * omega * xd;
                [xd, xdd, thd, xdd_of(xdd)]
            }
        }
    }

    /// One sampling interval `h` with the input held, by `substeps` RK4 steps.
    pub fn step(&self, s: &State, v: f64, h: f64, substeps: usize) -> State {
        let dt = h / substeps.max(1) as f64;
        let add = |a: &State, k: &State, f: f64| [a[0] + f * k[0], a[1] + f * k[1], a[2] + f * k[2], a[3] + f * k[3]];
        let (sa, ca) = self.params.alpha.sin_cos();
        let mut x = *s;
        for _ in 0..substeps.max(1) {
            let k1 = self.rhs_with(&x, v, sa, ca);
            let k2 = self.rhs_with(&add(&x, &k1, dt / 2.0), v, sa, ca);
            let k3 = self.rhs_with(&add(&x, &k2, dt / 2.0), v, sa, ca);
            let k4 = self.rhs_with(&add(&x, &k3, dt), v, sa, ca);
            for i in 0..4 {
                x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        x
    }

    /// T + V (J), the energy of the force-driven plant (conserved when F = 0).
    pub fn energy(&self, s: &State) -> f64 {
        let p = &self.params;
        let [x, xd, th, thd] = *s;
        let mt = p.cart_mass + p.mass;
        let t = 0.5 * mt * xd * xd + p.mass * p.length * th.cos() * xd * thd + 0.5 * self.jp() * thd * thd;
        let v = mt * p.g * x * p.alpha.sin() + p.mass * p.g * p.length * (th - p.alpha).cos();
        t + v
    }

    /// Has the cart hit the end of the rail?
    pub fn off_rail(&self, s: &State) -> bool {
        s[0].abs() >= self.rail
    }

    /// Linearization about the upright equilibrium θ = α, ẋ = θ̇ = 0 (with the holding force for
    /// the force actuator), states [x, ẋ, θ − α, θ̇], output θ − α, continuous time.
    pub fn linearize(&self) -> Result<StateSpace> {
        let p = &self.params;
        let ml = p.mass * p.length;
        let c = p.alpha.cos();
        let jp = self.jp();
        let mgl = p.mass * p.g * p.length;
        let (a, b) = match self.actuator {
            Actuator::Force => {
                let mt = p.cart_mass + p.mass;
                let det = mt * jp - (ml * c) * (ml * c);
                // ẍ = (J′ δF − ml c mgl φ)/det, φ̈ = (mt mgl φ − ml c δF)/det
                (
                    [
                        [0.0, 1.0, 0.0, 0.0],
                        [0.0, 0.0, -ml * c * mgl / det, 0.0],
                        [0.0, 0.0, 0.0, 1.0],
                        [0.0, 0.0, mt * mgl / det, 0.0],
                    ],
                    [0.0, jp / det, 0.0, -ml * c / det],
                )
            }
            Actuator::Acceleration => (
                [
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0; 4],
                    [0.0, 0.0, 0.0, 1.0],
                    [0.0, 0.0, mgl / jp, 0.0],
                ],
                [0.0, 1.0, 0.0, -ml * c / jp],
            ),
            Actuator::PositionServo { omega, zeta } => {
                let (w2, d) = (omega * omega, 2.0 * zeta * omega);
                (
                    [
                        [0.0, 1.0, 0.0, 0.0],
                        [-w2, -d, 0.0, 0.0],
                        [0.0, 0.0, 0.0, 1.0],
                        [ml * c * w2 / jp, ml * c * d / jp, mgl / jp, 0.0],
                    ],
                    [0.0, w2, 0.0, -ml * c * w2 / jp],
                )
            }
        };
        StateSpace::continuous(
            DMatrix::from_fn(4, 4, |i, j| a[i][j]),
            DMatrix::from_fn(4, 1, |i, _| b[i]),
            DMatrix::from_row_slice(1, 4, &[0.0, 0.0, 1.0, 0.0]),
            DMatrix::zeros(1, 1),
        )
    }
}
