//! The single integration-test binary of `washout-sim` (one binary per crate, as nalgebra
//! does). Its modules:
//!
//! * `loop_metrics`: the sampled loop and its metrics.
//! * `plant_operator`: the plant against its physics and the reference operator's statistics.
//! * `procedure`: a short version of the experimental procedure on a few seeds.

mod loop_metrics;
mod plant_operator;
mod procedure;
