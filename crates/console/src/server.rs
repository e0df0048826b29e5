//! The HTTP and WebSocket server (axum): serves the page from the binary, runs one real-time
//! session per WebSocket connection (up to `max_sessions`; further tabs get a clear refusal),
//! counts rejected messages, reports the loops' timing at `/api/status`, and serves the
//! session files for download.

use crate::protocol::{self, Rejection, MAX_MESSAGE_BYTES, SAMPLE_FIELDS};
use crate::realtime::{self, Command, LoopIo};
use crate::recorder::{self, Recorder};
use crate::redesign::ControllerInfo;
use crate::session::{Session, SessionConfig};
use crate::timing::LoopStats;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path as UrlPath, State};
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::watch;

const INDEX_HTML: &str = include_str!("../assets/index.html");
const CONSOLE_JS: &str = include_str!("../assets/console.js");
const CONSOLE_CSS: &str = include_str!("../assets/console.css");

/// Frames beyond this size end the connection at the protocol level (bounded memory); those
/// between [`MAX_MESSAGE_BYTES`] and this are rejected one by one and the session goes on.
pub const MAX_FRAME_BYTES: usize = 64 * 1024;

/// Settings of the server.
#[derive(Debug, Clone)]
pub struct ConsoleConfig {
    /// Folder of the session files.
    pub sessions_dir: PathBuf,
    /// Most sessions (tabs) running at once.
    pub max_sessions: usize,
    /// Settings every session starts from (its seed is offset by the session number).
    pub session: SessionConfig,
    /// Controllers every session starts with.
    pub controllers: Vec<Arc<ControllerInfo>>,
}

struct SessionEntry {
    id: String,
    stats: Arc<Mutex<LoopStats>>,
    running: bool,
}

/// Shared state of the server.
pub struct App {
    cfg: ConsoleConfig,
    active: AtomicUsize,
    started: AtomicU64,
    refused: AtomicU64,
    rejected: [AtomicU64; 4],
    sessions: Mutex<Vec<SessionEntry>>,
    shutdown: watch::Receiver<bool>,
}

impl App {
    fn reject(&self, r: Rejection) -> u64 {
        let i = match r {
            Rejection::Oversized => 0,
            Rejection::Binary => 1,
            Rejection::Malformed => 2,
            Rejection::OutOfRange => 3,
        };
        self.rejected[i].fetch_add(1, Ordering::Relaxed) + 1
    }

    /// Sessions running now.
    pub fn active_sessions(&self) -> usize {
        self.active.load(Ordering::SeqCst)
    }

    /// The `/api/status` document.
    pub fn status(&self) -> Value {
        let sessions = self.sessions.lock().unwrap_or_else(|e| e.into_inner());
        let mut all = LoopStats::default();
        let list: Vec<Value> = sessions
            .iter()
            .map(|s| {
                let st = s.stats.lock().map(|g| g.clone()).unwrap_or_default();
                all.merge(&st);
                json!({"id": s.id, "running": s.running, "loop": st.to_json()})
            })
            .collect();
        let r = |i: usize| self.rejected[i].load(Ordering::Relaxed);
        json!({
            "sessions_active": self.active.load(Ordering::Relaxed),
            "sessions_started": self.started.load(Ordering::Relaxed),
            "sessions_refused": self.refused.load(Ordering::Relaxed),
            "max_sessions": self.cfg.max_sessions,
            "rejected": {"oversized": r(0), "binary": r(1), "malformed": r(2), "out_of_range": r(3),
                         "total": r(0) + r(1) + r(2) + r(3)},
            "loop": all.to_json(),
            "sessions": list,
        })
    }
}

/// The router of a console server; `shutdown` turning true ends every session.
pub fn router(cfg: ConsoleConfig, shutdown: watch::Receiver<bool>) -> (Router, Arc<App>) {
    let app = Arc::new(App {
        cfg,
        active: AtomicUsize::new(0),
        started: AtomicU64::new(0),
        refused: AtomicU64::new(0),
        rejected: Default::default(),
        sessions: Mutex::new(Vec::new()),
        shutdown,
    });
    let r = Router::new()
        .route("/", get(|| async { Html(INDEX_HTML) }))
        .route(
            "/console.js",
            get(|| async { asset("text/javascript; charset=utf-8", CONSOLE_JS) }),
        )
        .route(
            "/console.css",
            get(|| async { asset("text/css; charset=utf-8", CONSOLE_CSS) }),
        )
        .route(
            "/api/status",
            get(|State(app): State<Arc<App>>| async move { Json(app.status()) }),
        )
        .route("/sessions/{file}", get(download))
        .route("/ws", get(upgrade))
        .with_state(app.clone());
    (r, app)
}

fn asset(kind: &'static str, body: &'static str) -> Response {
    (
        [(header::CONTENT_TYPE, kind), (header::CACHE_CONTROL, "no-cache")],
        body,
    )
        .into_response()
}

/// `GET /sessions/<id>.csv` or `<id>-metrics.json`: a file of this server's sessions folder.
async fn download(State(app): State<Arc<App>>, UrlPath(file): UrlPath<String>) -> Response {
    let (id, kind) = if let Some(id) = file.strip_suffix(".csv") {
        (id, "text/csv; charset=utf-8")
    } else if let Some(id) = file.strip_suffix("-metrics.json") {
        (id, "application/json")
    } else {
        return (StatusCode::NOT_FOUND, "no such session file\n").into_response();
    };
    if !recorder::valid_id(id) {
        return (StatusCode::NOT_FOUND, "no such session file\n").into_response();
    }
    match tokio::fs::read(app.cfg.sessions_dir.join(&file)).await {
        Ok(bytes) => (
            [
                (header::CONTENT_TYPE, kind.to_string()),
                (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{file}\"")),
            ],
            bytes,
        )
            .into_response(),
        Err(_) => (StatusCode::NOT_FOUND, "no such session file\n").into_response(),
    }
}

async fn upgrade(ws: WebSocketUpgrade, State(app): State<Arc<App>>) -> Response {
    ws.max_message_size(MAX_FRAME_BYTES)
        .max_frame_size(MAX_FRAME_BYTES)
        .on_upgrade(move |socket| connection(socket, app))
}

/// Is this socket error the protocol's size limit (tungstenite's capacity error)?
fn is_capacity_error(e: axum::Error) -> bool {
    e.into_inner()
        .downcast_ref::<tungstenite::Error>()
        .is_some_and(|t| matches!(t, tungstenite::Error::Capacity(_)))
}

async fn send_json(tx: &mut futures_util::stream::SplitSink<WebSocket, Message>, v: &Value) -> bool {
    tx.send(Message::Text(v.to_string().into())).await.is_ok()
}

/// One page: admission, a session thread, and the relay between the socket and the thread.
async fn connection(socket: WebSocket, app: Arc<App>) {
    let (mut tx, mut rx) = socket.split();
    let max = app.cfg.max_sessions;
    if app.active.fetch_add(1, Ordering::SeqCst) >= max {
        app.active.fetch_sub(1, Ordering::SeqCst);
        app.refused.fetch_add(1, Ordering::Relaxed);
        let why = format!(
            "{max} session(s) are already running on this server (the limit of --max-sessions); \
             close another tab or restart with a higher limit"
        );
        let _ = send_json(&mut tx, &json!({"type": "refused", "reason": why})).await;
        let _ = tx.send(Message::Close(None)).await;
        return;
    }
    let number = app.started.fetch_add(1, Ordering::SeqCst) + 1;
    let id = recorder::session_id(number);
    let recorder = match Recorder::create(&app.cfg.sessions_dir, &id) {
        Ok(r) => r,
        Err(e) => {
            app.active.fetch_sub(1, Ordering::SeqCst);
            let why = format!(
                "cannot create the session file in {}: {e}",
                app.cfg.sessions_dir.display()
            );
            let _ = send_json(&mut tx, &json!({"type": "refused", "reason": why})).await;
            return;
        }
    };
    let mut scfg = app.cfg.session.clone();
    scfg.seed = scfg.seed.wrapping_add(number);
    let session = Session::new(scfg.clone(), app.cfg.controllers.clone());
    let stats = Arc::new(Mutex::new(LoopStats::default()));
    app.sessions
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push(SessionEntry {
            id: id.clone(),
            stats: stats.clone(),
            running: true,
        });
    let (cmd_tx, cmd_rx) = std::sync::mpsc::channel();
    let (samples_tx, mut samples_rx) = tokio::sync::mpsc::channel::<Value>(256);
    let (events_tx, mut events_rx) = tokio::sync::mpsc::unbounded_channel::<Value>();
    let hello = json!({
        "type": "hello",
        "session": id,
        "csv": format!("/sessions/{id}.csv"),
        "metrics": format!("/sessions/{id}-metrics.json"),
        "h": scfg.h,
        "rail": 1.0,
        "fields": SAMPLE_FIELDS,
        "max_message_bytes": MAX_MESSAGE_BYTES,
        "actuator": session.actuator(),
        "driver": session.driver(),
    });
    let io = LoopIo {
        commands: cmd_rx,
        samples: samples_tx,
        events: events_tx,
        metrics_path: app.cfg.sessions_dir.join(format!("{id}-metrics.json")),
        recorder,
        stats,
        id: id.clone(),
    };
    let worker = std::thread::Builder::new()
        .name(format!("washout-session-{number}"))
        .spawn(move || {
            realtime::run_loop(session, io);
        });
    let worker = match worker {
        Ok(w) => w,
        Err(e) => {
            app.active.fetch_sub(1, Ordering::SeqCst);
            let _ = send_json(
                &mut tx,
                &json!({"type": "refused", "reason": format!("cannot start the session thread: {e}")}),
            )
            .await;
            return;
        }
    };
    let mut shutdown = app.shutdown.clone();
    let mut open = send_json(&mut tx, &hello).await;
    while open {
        tokio::select! {
            msg = rx.next() => match msg {
                Some(Ok(Message::Text(t))) => match protocol::parse(t.as_str()) {
                    Ok(m) => open = cmd_tx.send(Command::Client(m)).is_ok(),
                    Err((kind, why)) => {
                        let n = app.reject(kind);
                        open = send_json(&mut tx, &json!({"type": "rejected", "kind": kind.name(), "reason": why, "count": n})).await;
                    }
                },
                Some(Ok(Message::Binary(b))) => {
                    let n = app.reject(Rejection::Binary);
                    let why = format!("binary message of {} bytes: the protocol is JSON text", b.len());
                    open = send_json(&mut tx, &json!({"type": "rejected", "kind": "binary", "reason": why, "count": n})).await;
                }
                Some(Ok(Message::Ping(_) | Message::Pong(_))) => {}
                Some(Ok(Message::Close(_))) | None => open = false,
                Some(Err(e)) => {
                    // A frame over MAX_FRAME_BYTES (or a broken frame) ends the connection.
                    app.reject(if is_capacity_error(e) { Rejection::Oversized } else { Rejection::Malformed });
                    open = false;
                }
            },
            Some(v) = events_rx.recv() => open = send_json(&mut tx, &v).await,
            Some(v) = samples_rx.recv() => open = send_json(&mut tx, &v).await,
            _ = shutdown.changed() => {
                let _ = send_json(&mut tx, &json!({"type": "notice", "level": "warn", "text": "the server is shutting down; the session file is complete"})).await;
                open = false;
            }
        }
    }
    let _ = cmd_tx.send(Command::Close);
    let _ = tokio::task::spawn_blocking(move || worker.join()).await;
    // The thread has written its last rows and metrics; tell the page if it is still there.
    while let Ok(v) = events_rx.try_recv() {
        if !send_json(&mut tx, &v).await {
            break;
        }
    }
    let _ = tx.send(Message::Close(None)).await;
    if let Some(e) = app
        .sessions
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .iter_mut()
        .find(|e| e.id == id)
    {
        e.running = false;
    }
    app.active.fetch_sub(1, Ordering::SeqCst);
}
