//! The integration tests of `washout-ident`, in one binary (one test binary per crate):
//!
//! - `closed_loop`: closed-loop accuracy, fixed-seed Monte Carlo: SSARX unbiased, CVA biased.
//! - `compare`: held-out validation (`washout_ident::compare`) against a numpy reference.
//! - `hardening`: sizes, files, names and units that used to crash or be misread (with
//!   `hardening::csv_props`, property tests of the two CSV readers).
//! - `measured`: refinement and defaults on the measured DaISy records of `examples/measured`.
//! - `open_loop`: MOESP and CVA against a numpy reference and the peer packages' fits.
//! - `smoke`: SSARX recovers a closed-loop plant and its order; in-memory experiments.
//! - `square_root`: the square-root numerics against dense computations; the automatic past.
//! - `common`: helpers shared by the modules (splits of the measured records).
//!
//! Fixtures are read from `tests/fixtures/` through `CARGO_MANIFEST_DIR`.

mod closed_loop;
mod common;
mod compare;
mod hardening;
mod measured;
mod open_loop;
mod smoke;
mod square_root;
