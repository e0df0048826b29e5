//! # washout-console
//!
//! The operator console: a person balances the pendulum on the inclined rail in the browser
//! while the server runs the plant in real time, switches the washout support on and off,
//! records the session, and identifies the manual control system from the recorded closed-loop
//! data (SSARX) to swap in a redesigned controller: the paper's Section IV.B with the user as
//! the operator.
//!
//! * [`session`] — one session sample by sample (plant, mouse or simulated operator, support
//!   with fade and supervisor, recording), no clocks or sockets;
//! * [`redesign`] — identify and redesign, with the experiment's checks, off the real-time path;
//! * [`supervisor`] — the envelope and performance supervisors that fade the support out;
//! * [`metrics`] — RMS(θ − α), std(v), mean u per segment with and without support;
//! * [`recorder`] — the session CSV (flushed per sample) and the metrics file (atomic);
//! * [`realtime`] — the 20 ms loop thread; [`timing`] — its jitter statistics and catch-up;
//! * [`protocol`] — the WebSocket messages; [`server`] — axum, the page, the session limit;
//! * [`http`] — the connections (header read timeout, connection limit, shutdown);
//!   [`access`] — the `Host` and `Origin` checks that keep other web pages out.

pub mod access;
pub mod http;
pub mod metrics;
pub mod protocol;
pub mod realtime;
pub mod recorder;
pub mod redesign;
pub mod server;
pub mod session;
pub mod supervisor;
pub mod timing;

pub use redesign::{bootstrap_force_controller, ControllerInfo, RedesignConfig};
pub use server::{router, ConsoleConfig};
pub use session::{ActuatorKind, Driver, Session, SessionConfig};

use std::net::SocketAddr;

pub use http::serve;

/// Completes on Ctrl-C (SIGINT) or, on Unix, SIGTERM.
async fn stop_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            return;
        }
    }
    let _ = tokio::signal::ctrl_c().await;
}

/// Binds `addr` and serves until Ctrl-C or SIGTERM, calling `ready` with the bound address
/// first; every session's files are complete when it returns.
pub fn run_blocking(addr: SocketAddr, cfg: ConsoleConfig, ready: impl FnOnce(SocketAddr)) -> std::io::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr).await?;
        ready(listener.local_addr()?);
        serve(listener, cfg, stop_signal()).await
    })
}
