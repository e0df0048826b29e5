//! The console's HTTP/1.1 connections (hyper under axum's router): an accept loop that holds
//! at most `max_connections` at once, hyper's header read timeout on each of them (a client
//! that sends half a request, or nothing, is closed after `header_read_timeout`), the
//! [`Access`] rules on every request, and a graceful shutdown.

use crate::access::{Access, Denied};
use crate::server::{self, App, ConsoleConfig};
use axum::http::{header, Request};
use axum::response::{IntoResponse, Response};
use axum::Router;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::convert::Infallible;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{watch, Semaphore};

/// Largest request head (bytes) a connection buffers.
const MAX_HEAD_BYTES: usize = 64 * 1024;

/// How long the shutdown waits for requests under way (a download) before it goes on.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(5);

/// How long the shutdown waits for the sessions to write their last rows and metrics (each
/// ends within a tick of the signal).
const SESSIONS_GRACE: Duration = Duration::from_secs(10);

const TOO_MANY: &[u8] = b"HTTP/1.1 503 Service Unavailable\r\ncontent-type: text/plain; charset=utf-8\r\n\
content-length: 21\r\nconnection: close\r\n\r\ntoo many connections\n";

/// Serves the console on `listener` until `stop` completes; then every session is closed (its
/// files complete) before this returns. Fails at once when the sessions folder cannot be used
/// (see [`crate::recorder::prepare_dir`]).
pub async fn serve(
    listener: TcpListener,
    cfg: ConsoleConfig,
    stop: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    crate::recorder::prepare_dir(&cfg.sessions_dir).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("sessions folder {}: {e}", cfg.sessions_dir.display()),
        )
    })?;
    let bound = listener.local_addr()?;
    let (stopping, stopped) = watch::channel(false);
    let (router, app) = server::router(cfg, stopped.clone());
    let access = Arc::new(Access::new(bound, &app.config().allowed_origins));
    // Clamped to what a semaphore holds and `acquire_many` takes (a setting, never a panic).
    let max = app
        .config()
        .max_connections
        .clamp(1, Semaphore::MAX_PERMITS.min(u32::MAX as usize));
    let slots = Arc::new(Semaphore::new(max));
    tokio::pin!(stop);
    loop {
        let (stream, _peer) = tokio::select! {
            _ = &mut stop => break,
            accepted = listener.accept() => match accepted {
                Ok(s) => s,
                Err(_) => {
                    // Out of file descriptors or a connection reset before it was taken: the
                    // next accept may succeed; do not spin meanwhile.
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
            },
        };
        let Ok(permit) = slots.clone().try_acquire_owned() else {
            app.http.refused_connections.fetch_add(1, Ordering::Relaxed);
            tokio::spawn(too_many(stream));
            continue;
        };
        let (router, access, app, stopped) = (router.clone(), access.clone(), app.clone(), stopped.clone());
        tokio::spawn(async move {
            connection(stream, bound, router, access, app, stopped).await;
            drop(permit);
        });
    }
    drop(listener);
    let _ = stopping.send(true);
    let _ = tokio::time::timeout(SHUTDOWN_GRACE, slots.acquire_many(max as u32)).await;
    // WebSocket connections are detached from their HTTP connection: wait for their sessions.
    let deadline = Instant::now() + SESSIONS_GRACE;
    while app.active_sessions() > 0 && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    Ok(())
}

/// Answers 503 and closes: the answer, the end of the stream, and a short drain of what the
/// client sent (closing with unread data would reset the connection and lose the answer).
async fn too_many(mut stream: TcpStream) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let answer = async {
        stream.write_all(TOO_MANY).await?;
        stream.shutdown().await?;
        let mut buf = [0u8; 1024];
        for _ in 0..16 {
            if stream.read(&mut buf).await? == 0 {
                break;
            }
        }
        Ok::<_, std::io::Error>(())
    };
    let _ = tokio::time::timeout(Duration::from_millis(250), answer).await;
}

/// Serves one connection until it closes, is upgraded to a WebSocket, times out, or the server
/// stops (then the request under way is finished first).
async fn connection(
    stream: TcpStream,
    bound: SocketAddr,
    router: Router,
    access: Arc<Access>,
    app: Arc<App>,
    mut stopped: watch::Receiver<bool>,
) {
    let local = stream.local_addr().unwrap_or(bound);
    let _ = stream.set_nodelay(true);
    let header_timeout = app.config().header_read_timeout;
    let service = hyper::service::service_fn(move |req: Request<Incoming>| {
        let (router, access, app) = (router.clone(), access.clone(), app.clone());
        async move { Ok::<_, Infallible>(respond(req, router, &access, &app, local).await) }
    });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(header_timeout)
        .max_buf_size(MAX_HEAD_BYTES);
    let conn = builder.serve_connection(TokioIo::new(stream), service).with_upgrades();
    tokio::pin!(conn);
    tokio::select! {
        _ = conn.as_mut() => {}
        _ = stopped.changed() => {
            conn.as_mut().graceful_shutdown();
            let _ = conn.await;
        }
    }
}

/// Checks the request against the [`Access`] rules, then routes it.
async fn respond(
    req: Request<Incoming>,
    mut router: Router,
    access: &Access,
    app: &App,
    local: SocketAddr,
) -> Response {
    if let Err(denied) = access.check(req.headers(), local) {
        let counter = match denied {
            Denied::ForeignOrigin(_) => &app.http.denied_origin,
            _ => &app.http.denied_host,
        };
        counter.fetch_add(1, Ordering::Relaxed);
        let code = denied.status();
        let text = format!(
            "{}: {denied}\n",
            code.canonical_reason().unwrap_or("refused").to_lowercase()
        );
        return (
            code,
            [
                (header::CONTENT_TYPE, "text/plain; charset=utf-8"),
                (header::CONNECTION, "close"),
            ],
            text,
        )
            .into_response();
    }
    match tower_service::Service::call(&mut router, req).await {
        Ok(r) => r,
        Err(never) => match never {},
    }
}
