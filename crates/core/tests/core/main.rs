//! The single integration-test binary of `washout-core` (one binary per crate, as nalgebra
//! does; the fixtures stay in `tests/fixtures/`). Its modules:
//!
//! * `alloc`: the real-time step allocates nothing (holds the binary's counting `#[global_allocator]`).
//! * `lti`: `lti.rs` against numpy/scipy/python-control references; `lti::format`, the model-file parser.
//! * `mateqn`: Riccati / Lyapunov solutions against scipy and python-control.
//! * `place`: pole placement on seeded random systems and against scipy.signal.place_poles.
//! * `washout`: properties of the washout design; `washout::h2` (double zero, H2), `washout::options`.
//! * `washout_ref`: washout controllers against an independent numpy implementation.
//! * `common`: seeded random plants, pole sets and JSON helpers shared by the modules above.

mod alloc;
mod common;
mod lti;
mod mateqn;
mod place;
mod washout;
mod washout_ref;
