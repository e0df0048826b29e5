//! The integration tests of washout-console, one test binary:
//!
//! - `browser`: end to end in headless Chromium over WebDriver (SKIPPED without it unless WASHOUT_REQUIRE_BROWSER).
//! - `server`: the server over real sockets: bad messages, the session limit, oversized frames, complete files.
//! - `server::doors`: who may connect: the `Host` and `Origin` checks, the header timeout, the connection limit.
//! - `server::pages`: what a page can make the server do: floods, tabs that come and go, 50 sessions on time.
//! - `server::parser`: the page-message parser under random and near-valid input.
//! - `servo_operator`: identify and redesign on the position-servo path with a synthetic person.
//! - `session`: the session without clocks or sockets: Section IV.B with the simulated operator.
//! - `common` (tests/common/mod.rs, also included by the examples): a server on a free port, plain HTTP requests.

#[path = "../common/mod.rs"]
mod common;

mod browser;
mod server;
mod servo_operator;
mod session;

/// Held by the tests that measure the loops' timing or load the machine, so that they do not
/// run at the same time: the timing and load tests of `server`, each case of `server::parser`,
/// the `browser` test (Chromium, and its own timing) and every test of `session` and
/// `servo_operator` (CPU-bound: they ran in binaries of their own before).
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());
