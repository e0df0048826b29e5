//! # washout-core
//!
//! The mathematics of operator-support control with washout controllers, after
//! "Washout Control for Manual Operations" (IEEE TCST 2008; equation numbers below are the
//! paper's):
//!
//! * [`lti`] — [`StateSpace`] systems in continuous and discrete time, MIMO: poles, DC gain,
//!   frequency response, the lower LFT `F_l(M, N)`, interconnections, PBH controllability and
//!   observability, c2d (ZOH, Tustin) and d2c.
//! * [`mateqn`] — algebraic Riccati (`care`, `dare`) and Lyapunov (`lyap`, `dlyap`) equations,
//!   LQR / DLQR and steady-state Kalman gains.
//! * [`qz`] — the complex QZ (generalized Schur) form of a matrix pair (faer's), its reordering
//!   and the condition numbers of generalized eigenvalues (written here), for the Riccati solvers.
//! * [`place`] — robust single- and multi-input pole placement (Kautsky–Nichols–Van Dooren).
//! * [`washout`] — Definitions 2/3, Theorems 1/2 (eqs. 13, 21, 23, Remark 1), ways to choose
//!   F and L (poles, LQR/Kalman, modal), design diagnostics, and the baselines (8)/(9) and
//!   delayed feedback control.
//! * [`reduce`] — balanced truncation (square-root method) with its Hankel singular values.
//! * [`runtime`] — the allocation-free real-time controller `step(y) -> u`.
//! * [`format`] — the JSON model format of docs/formats.md (strings in, strings out; no files).
//!
//! No Rust crate does washout design or trustworthy Riccati / Lyapunov / MIMO pole placement;
//! those are written here on top of nalgebra's Schur, SVD, QR and matrix exponential, and faer's QZ.
//! Nothing in this crate touches files, terminals or networks.
//!
//! ## Conventions (docs/conventions.md)
//! Plant `x⁺ = A x + B u`, `y = C x + D u`; controller `w⁺ = Â w + B̂ y`, `u = Ĉ w + D̂ y`:
//! **positive feedback**, `u = K y`. State-feedback and observer gains F, L are chosen so that
//! `A + B F` and `A + L C` are stable (so `F = −K` of python-control's `place`/`lqr`).

pub mod error;
pub mod format;
pub mod linalg;
pub mod lti;
pub mod mateqn;
mod optim;
pub mod place;
pub mod qz;
pub mod reduce;
pub mod runtime;
pub mod washout;

pub use error::{Error, Result};
pub use linalg::C64;
pub use lti::{Domain, StateSpace};
