//! The HTTP and WebSocket routes (axum): serves the page from the binary, runs one real-time
//! session per WebSocket connection (up to `max_sessions`; further tabs get a clear refusal),
//! counts rejected messages, reports the loops' timing at `/api/status`, and serves the
//! session files for download. The connections themselves, and who may make them, are
//! [`crate::http`]'s and [`crate::access`]'s.
//!
//! A page cannot hold up its session: its messages are read as they come (at most
//! [`MAX_MESSAGES_PER_SECOND`], then the socket is left unread), parsed and handed to the
//! loop's [`Inbox`]; a page that stops reading for [`SEND_TIMEOUT`] is disconnected. The
//! session list of `/api/status` keeps the running sessions and the last
//! [`KEPT_FINISHED_SESSIONS`] finished ones.

use crate::protocol::{self, ParseError, Rejection, MAX_MESSAGE_BYTES, SAMPLE_FIELDS};
use crate::realtime::{self, Inbox, LoopIo, Queued, EVENTS_CAPACITY, MAX_QUEUED_COMMANDS};
use crate::recorder;
use crate::redesign::ControllerInfo;
use crate::session::{Session, SessionConfig};
use crate::timing::LoopStats;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path as UrlPath, State};
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::stream::{SplitSink, SplitStream};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};

const INDEX_HTML: &str = include_str!("../assets/index.html");
const CONSOLE_JS: &str = include_str!("../assets/console.js");
const CONSOLE_CSS: &str = include_str!("../assets/console.css");

/// Frames beyond this size end the connection at the protocol level (bounded memory); those
/// between [`MAX_MESSAGE_BYTES`] and this are rejected one by one and the session goes on.
pub const MAX_FRAME_BYTES: usize = 64 * 1024;

/// Finished sessions listed by `/api/status` (older ones leave the list; their timing stays in
/// the server-wide figures).
pub const KEPT_FINISHED_SESSIONS: usize = 32;

/// A page that has not taken a message for this long is disconnected (its session ends with
/// complete files).
pub const SEND_TIMEOUT: Duration = Duration::from_secs(10);

/// Messages a page may send per second, in bursts of up to [`MESSAGE_BURST`]; beyond that its
/// socket is not read until the rate allows (a page sends about 100).
pub const MAX_MESSAGES_PER_SECOND: f64 = 1000.0;

/// See [`MAX_MESSAGES_PER_SECOND`].
pub const MESSAGE_BURST: f64 = 500.0;

/// `rejected` answers waiting to be sent; beyond that they are counted but not sent.
const PENDING_REPLIES: usize = 32;

/// Default of [`ConsoleConfig::header_read_timeout`].
pub const HEADER_READ_TIMEOUT: Duration = Duration::from_secs(5);

/// Default of [`ConsoleConfig::max_connections`].
pub const MAX_CONNECTIONS: usize = 256;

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
    /// Origins besides the page's own whose pages may use the console (`--allow-origin`), as
    /// [`crate::access::parse_origin`] gives them.
    pub allowed_origins: Vec<String>,
    /// Longest wait for a request's headers, from the connection's start or the previous
    /// response (so an idle connection is closed after it too).
    pub header_read_timeout: Duration,
    /// Most HTTP connections at once; further ones are answered 503 and closed. (A WebSocket
    /// leaves this count when it is upgraded; sessions are bounded by `max_sessions`.)
    pub max_connections: usize,
}

impl Default for ConsoleConfig {
    /// `sessions/`, 4 sessions, default sessions without controllers, the page's own origin,
    /// [`HEADER_READ_TIMEOUT`], [`MAX_CONNECTIONS`].
    fn default() -> Self {
        ConsoleConfig {
            sessions_dir: PathBuf::from("sessions"),
            max_sessions: 4,
            session: SessionConfig::default(),
            controllers: Vec::new(),
            allowed_origins: Vec::new(),
            header_read_timeout: HEADER_READ_TIMEOUT,
            max_connections: MAX_CONNECTIONS,
        }
    }
}

struct SessionEntry {
    id: String,
    stats: Arc<Mutex<LoopStats>>,
    running: bool,
}

/// The sessions of `/api/status`: every running one and the last finished ones.
#[derive(Default)]
struct SessionList {
    entries: VecDeque<SessionEntry>,
    /// Timing of the sessions that left the list.
    retired: LoopStats,
}

impl SessionList {
    fn finish(&mut self, id: &str) {
        if let Some(e) = self.entries.iter_mut().find(|e| e.id == id) {
            e.running = false;
        }
        let mut finished = self.entries.iter().filter(|e| !e.running).count();
        while finished > KEPT_FINISHED_SESSIONS {
            let Some(i) = self.entries.iter().position(|e| !e.running) else {
                break;
            };
            if let Some(old) = self.entries.remove(i) {
                let st = old.stats.lock().unwrap_or_else(|e| e.into_inner());
                self.retired.merge(&st);
            }
            finished -= 1;
        }
    }
}

/// Counters of the HTTP layer, for `/api/status`.
#[derive(Default)]
pub struct HttpCounters {
    /// Requests turned away for their `Host`.
    pub denied_host: AtomicU64,
    /// Requests turned away for their `Origin`.
    pub denied_origin: AtomicU64,
    /// Connections over `max_connections`, answered 503.
    pub refused_connections: AtomicU64,
}

/// Shared state of the server.
pub struct App {
    cfg: ConsoleConfig,
    active: AtomicUsize,
    started: AtomicU64,
    refused: AtomicU64,
    rejected: [AtomicU64; Rejection::ALL.len()],
    coalesced: AtomicU64,
    stalled: AtomicU64,
    sessions: Mutex<SessionList>,
    shutdown: watch::Receiver<bool>,
    /// Counters of the HTTP layer.
    pub http: HttpCounters,
}

impl App {
    fn reject(&self, r: Rejection) -> u64 {
        let i = Rejection::ALL.iter().position(|&k| k == r).unwrap_or(0);
        self.rejected[i].fetch_add(1, Ordering::Relaxed) + 1
    }

    fn sessions(&self) -> std::sync::MutexGuard<'_, SessionList> {
        self.sessions.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The server's settings.
    pub fn config(&self) -> &ConsoleConfig {
        &self.cfg
    }

    /// Sessions running now.
    pub fn active_sessions(&self) -> usize {
        self.active.load(Ordering::SeqCst)
    }

    /// The `/api/status` document.
    pub fn status(&self) -> Value {
        let sessions = self.sessions();
        let mut all = sessions.retired.clone();
        let list: Vec<Value> = sessions
            .entries
            .iter()
            .map(|s| {
                let st = s.stats.lock().map(|g| g.clone()).unwrap_or_default();
                all.merge(&st);
                json!({"id": s.id, "running": s.running, "loop": st.to_json()})
            })
            .collect();
        drop(sessions);
        let mut rejected = serde_json::Map::new();
        let mut total = 0;
        for (k, n) in Rejection::ALL.iter().zip(&self.rejected) {
            let n = n.load(Ordering::Relaxed);
            total += n;
            rejected.insert(k.name().into(), n.into());
        }
        rejected.insert("total".into(), total.into());
        let c = |a: &AtomicU64| a.load(Ordering::Relaxed);
        json!({
            "sessions_active": self.active.load(Ordering::Relaxed),
            "sessions_started": c(&self.started),
            "sessions_refused": c(&self.refused),
            "sessions_stalled": c(&self.stalled),
            "max_sessions": self.cfg.max_sessions,
            "rejected": rejected,
            "commands_coalesced": c(&self.coalesced),
            "denied": {"host": c(&self.http.denied_host), "origin": c(&self.http.denied_origin),
                       "connections": c(&self.http.refused_connections)},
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
        coalesced: AtomicU64::new(0),
        stalled: AtomicU64::new(0),
        sessions: Mutex::new(SessionList::default()),
        shutdown,
        http: HttpCounters::default(),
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
        Err(_) => (
            StatusCode::NOT_FOUND,
            "no such session file (a session's files are created when it starts recording or balancing)\n",
        )
            .into_response(),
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

/// Sends `v`; false when the page is gone or has not taken anything for [`SEND_TIMEOUT`].
async fn send_json(tx: &mut SplitSink<WebSocket, Message>, v: &Value, app: &App) -> bool {
    match tokio::time::timeout(SEND_TIMEOUT, tx.send(Message::Text(v.to_string().into()))).await {
        Ok(r) => r.is_ok(),
        Err(_) => {
            app.stalled.fetch_add(1, Ordering::Relaxed);
            false
        }
    }
}

/// Sends `v` if the page takes it within a second (a refusal, a farewell): false otherwise.
async fn send_briefly(tx: &mut SplitSink<WebSocket, Message>, v: &Value) -> bool {
    let send = tx.send(Message::Text(v.to_string().into()));
    matches!(tokio::time::timeout(Duration::from_secs(1), send).await, Ok(Ok(())))
}

/// Closes the inbox when the connection task ends, however it ends.
struct CloseOnDrop(Arc<Inbox>);

impl Drop for CloseOnDrop {
    fn drop(&mut self) {
        self.0.close();
    }
}

/// A token bucket: [`MAX_MESSAGES_PER_SECOND`], bursts of [`MESSAGE_BURST`].
struct Pace {
    tokens: f64,
    last: Instant,
}

impl Pace {
    fn new() -> Pace {
        Pace {
            tokens: MESSAGE_BURST,
            last: Instant::now(),
        }
    }

    /// Takes a token; returns how long to wait before reading the next message.
    fn take(&mut self) -> Option<Duration> {
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + dt * MAX_MESSAGES_PER_SECOND).min(MESSAGE_BURST) - 1.0;
        (self.tokens < 0.0).then(|| Duration::from_secs_f64(-self.tokens / MAX_MESSAGES_PER_SECOND))
    }
}

/// Reads the page's messages into the inbox until the socket closes; the `rejected` answers go
/// to `replies` (never waited on).
async fn read_messages(mut rx: SplitStream<WebSocket>, inbox: Arc<Inbox>, replies: mpsc::Sender<Value>, app: Arc<App>) {
    let mut pace = Pace::new();
    while let Some(msg) = rx.next().await {
        let parsed = match msg {
            Ok(Message::Text(t)) => protocol::parse(t.as_str()).map(Some),
            Ok(Message::Binary(b)) => Err(ParseError::Binary(b.len())),
            Ok(Message::Ping(_) | Message::Pong(_)) => Ok(None),
            Ok(Message::Close(_)) => return,
            Err(e) => {
                // A frame over MAX_FRAME_BYTES (or a broken frame) ends the connection.
                app.reject(if is_capacity_error(e) {
                    Rejection::Oversized
                } else {
                    Rejection::Malformed
                });
                return;
            }
        };
        let refusal = match parsed {
            Ok(Some(m)) => match inbox.push(m) {
                Queued::Queued => None,
                Queued::Coalesced => {
                    app.coalesced.fetch_add(1, Ordering::Relaxed);
                    None
                }
                Queued::Full => Some((
                    Rejection::Overflow,
                    format!("{MAX_QUEUED_COMMANDS} commands are already waiting for the session: dropped"),
                )),
            },
            Ok(None) => None,
            Err(e) => Some((e.kind(), e.to_string())),
        };
        if let Some((kind, why)) = refusal {
            let n = app.reject(kind);
            let _ = replies.try_send(json!({"type": "rejected", "kind": kind.name(), "reason": why, "count": n}));
        }
        if let Some(wait) = pace.take() {
            tokio::time::sleep(wait).await;
        }
    }
}

/// One page: admission, a session thread, a reader of the page's messages, and the relay of
/// the thread's messages to the page.
async fn connection(socket: WebSocket, app: Arc<App>) {
    let (mut tx, rx) = socket.split();
    let max = app.cfg.max_sessions;
    if app.active.fetch_add(1, Ordering::SeqCst) >= max {
        app.active.fetch_sub(1, Ordering::SeqCst);
        app.refused.fetch_add(1, Ordering::Relaxed);
        let why = format!(
            "{max} session(s) are already running on this server (the limit of --max-sessions); \
             close another tab or restart with a higher limit"
        );
        if send_briefly(&mut tx, &json!({"type": "refused", "reason": why})).await {
            let _ = tokio::time::timeout(Duration::from_secs(1), tx.send(Message::Close(None))).await;
        }
        return;
    }
    let number = app.started.fetch_add(1, Ordering::SeqCst) + 1;
    let id = recorder::session_id(number);
    let mut scfg = app.cfg.session.clone();
    scfg.seed = scfg.seed.wrapping_add(number);
    let session = Session::new(scfg.clone(), app.cfg.controllers.clone());
    let stats = Arc::new(Mutex::new(LoopStats::default()));
    app.sessions().entries.push_back(SessionEntry {
        id: id.clone(),
        stats: stats.clone(),
        running: true,
    });
    let inbox = Arc::new(Inbox::default());
    let closer = CloseOnDrop(inbox.clone());
    let (samples_tx, mut samples_rx) = mpsc::channel::<Value>(256);
    let (events_tx, mut events_rx) = mpsc::channel::<Value>(EVENTS_CAPACITY);
    let (replies_tx, mut replies_rx) = mpsc::channel::<Value>(PENDING_REPLIES);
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
        commands: inbox.clone(),
        samples: samples_tx,
        events: events_tx,
        sessions_dir: app.cfg.sessions_dir.clone(),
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
            app.sessions().finish(&id);
            app.active.fetch_sub(1, Ordering::SeqCst);
            let why = format!("cannot start the session thread: {e}");
            let _ = send_briefly(&mut tx, &json!({"type": "refused", "reason": why})).await;
            return;
        }
    };
    let mut reader = tokio::spawn(read_messages(rx, inbox.clone(), replies_tx, app.clone()));
    let mut shutdown = app.shutdown.clone();
    let mut open = !*shutdown.borrow() && send_json(&mut tx, &hello, &app).await;
    while open {
        tokio::select! {
            _ = &mut reader => open = false,
            Some(v) = replies_rx.recv() => open = send_json(&mut tx, &v, &app).await,
            Some(v) = events_rx.recv() => open = send_json(&mut tx, &v, &app).await,
            Some(v) = samples_rx.recv() => open = send_json(&mut tx, &v, &app).await,
            _ = shutdown.changed() => {
                let bye = json!({"type": "notice", "level": "warn", "text": "the server is shutting down; the session file is complete"});
                let _ = send_briefly(&mut tx, &bye).await;
                open = false;
            }
        }
    }
    reader.abort();
    drop(closer);
    let _ = tokio::task::spawn_blocking(move || worker.join()).await;
    // The thread has written its last rows and metrics; tell the page if it is still there
    // (briefly: it may be the page that stopped reading).
    let flush = async {
        while let Ok(v) = events_rx.try_recv() {
            if tx.send(Message::Text(v.to_string().into())).await.is_err() {
                return;
            }
        }
        let _ = tx.send(Message::Close(None)).await;
    };
    let _ = tokio::time::timeout(Duration::from_secs(1), flush).await;
    app.sessions().finish(&id);
    app.active.fetch_sub(1, Ordering::SeqCst);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_session_list_keeps_the_running_and_the_last_finished_sessions() {
        let mut list = SessionList::default();
        let n = KEPT_FINISHED_SESSIONS + 10;
        for k in 0..n {
            let mut st = LoopStats::default();
            st.record(0.1);
            list.entries.push_back(SessionEntry {
                id: k.to_string(),
                stats: Arc::new(Mutex::new(st)),
                running: true,
            });
        }
        for k in (0..n).filter(|k| k % 7 != 3) {
            list.finish(&k.to_string());
        }
        let running = (0..n).filter(|k| k % 7 == 3).count();
        assert_eq!(list.entries.len(), KEPT_FINISHED_SESSIONS + running);
        assert!(
            list.entries.iter().any(|e| e.id == "3" && e.running),
            "running ones stay"
        );
        assert!(
            !list.entries.iter().any(|e| e.id == "0"),
            "the oldest finished one left"
        );
        assert_eq!(list.entries.back().map(|e| e.id.clone()), Some((n - 1).to_string()));
        // What left the list still counts in the server-wide timing.
        assert_eq!(list.retired.ticks as usize, n - list.entries.len());
    }
}
