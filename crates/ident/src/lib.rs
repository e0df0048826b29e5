//! # washout-ident
//!
//! Closed-loop subspace identification for washout design (paper Section IV):
//!
//! * [`data`] — [`IoData`], a typed input–output record (one experiment), and combining
//!   several experiments without gluing their boundaries together;
//! * [`csvio`] — the CSV format of docs/formats.md: files read once, parsed in parallel chunks,
//!   kept in memory up to a budget and beyond it in a temporary file (memory independent of
//!   length), as a [`Record`];
//! * [`cov`] — the one-pass accumulator of the square-root form of the stacked past/future
//!   window data every method here is computed from: the triangular factor R (RᵀR = the
//!   stacked covariance, which is never formed), per-experiment detrending, scaling to unit RMS;
//! * [`qrupdate`] — the blocked Householder update [R; rows] → R behind it;
//! * [`gram`] — the fast route to the same factor when the data allow it: the window Gram
//!   matrix from lagged products (O(L·d²) per sample), its Cholesky factor, and the error
//!   bound that decides whether it is kept;
//! * [`arx`] — high-order ARX by (ridge-regularized) least squares, by QR from the factor;
//! * [`subspace`] — SSARX (Jansson 2003, paper Section IV.A steps 1–4) and the open-loop CVA
//!   and PO-MOESP (N4SID family) comparators, order selection from the canonical
//!   correlations, the automatic past from ρ(A − KC)^p;
//! * [`benchmarks`] — the closed-loop identification benchmarks (Verhaegen's example, MIMO under
//!   static output feedback, a plant under a washout controller) and their Monte Carlo;
//! * [`record`] — [`Record`], a data source that can be passed over more than once (in memory
//!   or in files), and [`record::Segment`], a range of its samples;
//! * [`scaling`] — per-channel power-of-two scaling before any sum is formed, so that the
//!   results do not depend on the data's units (1e160 or 1e-300 as well as 1);
//! * [`validate`] — prediction and simulation fit, residual whiteness and input–residual
//!   cross-correlation tests, stability, excitation;
//! * [`compare`] — held-out validation on a [`Record`]: simulation fit from least-squares
//!   initial states, K-step prediction fits, residual tests, each experiment detrended by its
//!   own means.
//!
//! No Rust crate does subspace identification; everything here is written for this project.

pub mod arx;
pub mod benchmarks;
pub mod compare;
pub mod cov;
pub mod csvio;
pub mod data;
pub mod error;
pub mod estimate;
pub mod gram;
mod history;
mod initial;
mod lagged;
pub mod pem;
mod pool;
pub mod qrupdate;
pub mod record;
pub mod scaling;
pub mod subspace;
pub mod validate;

pub use data::IoData;
pub use error::{IdentError, Result};
pub use record::Record;
