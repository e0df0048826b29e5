//! The integration tests of washout-cli, one test binary; every module runs the built `washout`
//! (`CARGO_BIN_EXE_washout`) in its own temporary folders:
//!
//! - `cli`: `design` and `inspect` against docs/formats.md (outputs, one-line errors, exit statuses, file rules).
//! - `cli::hardening`: hostile or careless input and output, property tests, a signal while writing.
//! - `console`: `washout console` as a process: the URL, the page, bad options, SIGINT and SIGTERM.
//! - `experiment`: `washout experiment` end to end on a small Monte Carlo.
//! - `identify`: `washout identify` on CSV files written by the test.
//! - `identify::compare`: `washout compare` against the numpy reference of washout-ident.

mod cli;
mod console;
mod experiment;
mod identify;
