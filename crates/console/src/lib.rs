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
//! * [`protocol`] — the WebSocket messages; [`server`] — axum, the page, the session limit.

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

use std::future::Future;
use std::net::SocketAddr;
use tokio::sync::watch;

/// Serves the console on `listener` until `stop` completes; then every session is closed (its
/// files complete) before this returns.
pub async fn serve(
    listener: tokio::net::TcpListener,
    cfg: ConsoleConfig,
    stop: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let (tx, rx) = watch::channel(false);
    let (router, app) = server::router(cfg, rx);
    axum::serve(listener, router)
        .with_graceful_shutdown(async move {
            stop.await;
            let _ = tx.send(true);
        })
        .await?;
    // WebSocket connections are detached from the HTTP server: wait for their sessions to
    // write their last rows and metrics (each ends within a tick of the shutdown signal).
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while app.active_sessions() > 0 && std::time::Instant::now() < deadline {
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    Ok(())
}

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
