//! # washout-sim
//!
//! Simulation for the paper's Section V experiment:
//!
//! * [`plant`] — the nonlinear cart–pendulum on a rail inclined at α (docs/plant.md), with force,
//!   acceleration and position-servo actuators, a finite rail, fixed-step RK4 with the input held
//!   over each sample, its energy and its linearization;
//! * [`operator`] — the reference simulated human operator of docs/operator.md (delay line, muscle
//!   lag, trim adaptation, observation noise, motor remnant, tremor), seeded and reproducible;
//! * [`sampled`] — the 20 ms sampled loop with an optional real-time support controller,
//!   excitation and a supervisor; [`metrics`] — RMS(θ − α), std(v), mean u, the dominant
//!   frequency and damping of θ;
//! * [`experiment`] — the procedure of Section IV.B (manual → identify → initial washout →
//!   closed-loop SSARX → tuned washout), with every comparator tuned for the same objective and
//!   policy, under constant, ramping and oscillating inclines; [`stats`] — paired ratios with
//!   bootstrap intervals, falls counted as the worst outcome.

pub mod experiment;
pub mod metrics;
pub mod operator;
pub mod plant;
pub mod sampled;
pub mod stats;
