//! What pages can make the server do: a page flooding commands while not reading does not make
//! its loop late, pages that come and go leave no files and a bounded session list, a session's
//! files appear when it records or balances, and 50 sessions keep p99 lateness under 5 ms.

use super::{check_csv, next_of, wait_inactive};
use crate::common::{status, Server};
use crate::SERIAL;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;
use washout_console::server::KEPT_FINISHED_SESSIONS;
use washout_console::{bootstrap_force_controller, ConsoleConfig, Driver, RedesignConfig, SessionConfig};

fn simulated(dir: &tempfile::TempDir) -> ConsoleConfig {
    ConsoleConfig {
        sessions_dir: dir.path().to_path_buf(),
        session: SessionConfig {
            driver: Driver::Simulated,
            ..Default::default()
        },
        ..Default::default()
    }
}

fn text(m: &str) -> Message {
    Message::Text(m.to_string().into())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_page_flooding_commands_without_reading_does_not_make_its_loop_late() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(simulated(&dir)).await;
    let addr = server.addr;
    // A quiet session beside it, read all along, shows how late the machine itself makes a loop.
    let (mut quiet, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let id_quiet = next_of(&mut quiet, "hello", 5).await.unwrap()["session"].clone();
    let quiet = tokio::spawn(async move { while let Some(Ok(_)) = quiet.next().await {} });
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let id = next_of(&mut ws, "hello", 5).await.unwrap()["session"]
        .as_str()
        .unwrap()
        .to_string();
    // Every kind of command, mouse moves between them; never a read for 3 s.
    let commands = [
        r#"{"type":"reset"}"#,
        r#"{"type":"record","on":true}"#,
        r#"{"type":"support","on":true}"#,
        r#"{"type":"redesign"}"#,
        r#"{"type":"alpha","value":0.1}"#,
        r#"{"type":"alpha"}"#,
        r#"{"type":"actuator","value":"force"}"#,
        r#"{"type":"driver","value":"simulated"}"#,
        r#"{"type":"record","on":false}"#,
    ];
    let end = Instant::now() + Duration::from_secs(3);
    let (mut sent, mut k) = (0u64, 0usize);
    while Instant::now() < end {
        for _ in 0..64 {
            k += 1;
            let m = if k % 2 == 0 {
                format!(r#"{{"type":"mouse","x":{}}}"#, (k % 100) as f64 * 1e-3)
            } else {
                commands[k / 2 % commands.len()].to_string()
            };
            // The server reads at most MAX_MESSAGES_PER_SECOND: the socket fills up.
            match tokio::time::timeout(Duration::from_millis(50), ws.feed(text(&m))).await {
                Ok(r) => {
                    r.unwrap();
                    sent += 1;
                }
                Err(_) => break,
            }
        }
        let _ = tokio::time::timeout(Duration::from_millis(50), ws.flush()).await;
    }
    let st = status(addr).await;
    let of = |id: &Value| {
        let list = st["sessions"].as_array().unwrap();
        list.iter().find(|s| s["id"] == *id).unwrap()["loop"].clone()
    };
    let (l, q) = (of(&json!(id)), of(&id_quiet));
    println!(
        "flood: {sent} messages sent in 3 s; loop {l}; quiet session {q}; rejected {}",
        st["rejected"]
    );
    assert!(sent > 2000, "{sent} messages");
    assert!(l["ticks"].as_u64().unwrap() >= 140, "{l}");
    // Under 5 ms, unless a busy machine makes the quiet loop late too: then no later than it.
    let p99 = |l: &Value| l["late_p99_ms"].as_f64().unwrap();
    assert!(p99(&l) < 5.0f64.max(p99(&q) + 1.0), "flooded {l}, quiet {q}");
    assert_eq!(l["lost"], json!(0), "{l}");
    assert!(st["rejected"]["overflow"].as_u64().unwrap() > 0, "{st}");
    assert!(st["commands_coalesced"].as_u64().unwrap() > 0, "{st}");
    // The page reads again: the session is alive. (Its close would wait behind the backlog it
    // sent, read at the paced rate; the page goes away instead, which the next sample shows.)
    assert!(next_of(&mut ws, "samples", 10).await.is_some());
    drop(ws);
    quiet.abort();
    wait_inactive(addr).await;
    server.stop().await;
    let rows = check_csv(&dir.path().join(format!("{id}.csv")));
    assert!(rows >= 140, "{rows} rows");
}

/// Opens a session, waits for its hello, closes it and waits for the server's close.
async fn come_and_go(url: String) {
    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    assert!(next_of(&mut ws, "hello", 5).await.is_some());
    ws.close(None).await.unwrap();
    while let Some(Ok(_)) = ws.next().await {}
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pages_that_come_and_go_leave_no_files_and_a_bounded_session_list() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let cfg = ConsoleConfig {
        sessions_dir: dir.path().to_path_buf(),
        max_sessions: 8,
        ..Default::default()
    };
    let server = Server::start(cfg).await;
    let addr = server.addr;
    let url = format!("ws://{addr}/ws");
    let n = KEPT_FINISHED_SESSIONS + 40;
    for _ in 0..n / 4 {
        let batch: Vec<_> = (0..4).map(|_| tokio::spawn(come_and_go(url.clone()))).collect();
        for b in batch {
            b.await.unwrap();
        }
    }
    let st = wait_inactive(addr).await;
    assert_eq!(st["sessions_started"], json!(n), "{st}");
    assert_eq!(st["sessions_refused"], json!(0), "{st}");
    let list = st["sessions"].as_array().unwrap();
    assert_eq!(list.len(), KEPT_FINISHED_SESSIONS, "{st}");
    let size = serde_json::to_string(&st).unwrap().len();
    assert!(size < 20 * 1024, "/api/status is {size} bytes");
    let files: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(
        files.is_empty(),
        "files of sessions that neither recorded nor balanced: {files:?}"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sessions_files_appear_when_it_records_or_balances() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = ConsoleConfig {
        sessions_dir: dir.path().to_path_buf(),
        ..Default::default()
    };
    let server = Server::start(cfg).await;
    let addr = server.addr;
    let url = format!("ws://{addr}/ws");
    let csv = |id: &str| dir.path().join(format!("{id}.csv"));
    let metrics = |id: &str| dir.path().join(format!("{id}-metrics.json"));

    // A person's trial waits for the mouse: nothing is written until recording starts.
    let (mut a, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let id_a = next_of(&mut a, "hello", 5).await.unwrap()["session"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(next_of(&mut a, "stats", 5).await.is_some(), "the loop ticks");
    assert!(!csv(&id_a).exists() && !metrics(&id_a).exists());
    a.send(text(r#"{"type":"record","on":true}"#)).await.unwrap();
    loop {
        let s = next_of(&mut a, "state", 5).await.unwrap();
        if s["recording"] == json!(true) {
            break;
        }
    }
    assert_eq!(
        std::fs::read_to_string(csv(&id_a)).unwrap(),
        format!("{}\n", washout_console::recorder::HEADER),
        "created with the recording, no row yet"
    );
    a.close(None).await.unwrap();
    while let Some(Ok(_)) = a.next().await {}

    // Balancing (the mouse at the cart starts the trial) creates them too.
    let (mut b, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let id_b = next_of(&mut b, "hello", 5).await.unwrap()["session"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(!csv(&id_b).exists());
    b.send(text(r#"{"type":"mouse","x":0.0}"#)).await.unwrap();
    assert!(next_of(&mut b, "samples", 5).await.is_some());
    assert!(csv(&id_b).exists(), "written before it is shown");
    b.close(None).await.unwrap();
    while let Some(Ok(_)) = b.next().await {}
    wait_inactive(addr).await;
    server.stop().await;
    let m: Value = serde_json::from_str(&std::fs::read_to_string(metrics(&id_a)).unwrap()).unwrap();
    assert_eq!(m["rows"], json!(0));
    let rows = check_csv(&csv(&id_b));
    let m: Value = serde_json::from_str(&std::fs::read_to_string(metrics(&id_b)).unwrap()).unwrap();
    assert_eq!(m["rows"], json!(rows));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 4);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifty_sessions_keep_p99_lateness_under_5_ms() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let boot = bootstrap_force_controller(0, &RedesignConfig::default()).expect("initial controller");
    let sessions = 50;
    let cfg = ConsoleConfig {
        max_sessions: sessions,
        controllers: vec![Arc::new(boot)],
        ..simulated(&dir)
    };
    let server = Server::start(cfg).await;
    let addr = server.addr;
    let clients: Vec<_> = (0..sessions)
        .map(|_| {
            let url = format!("ws://{addr}/ws");
            tokio::spawn(async move {
                let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
                for m in [r#"{"type":"support","on":true}"#, r#"{"type":"record","on":true}"#] {
                    ws.send(text(m)).await.unwrap();
                }
                let end = tokio::time::Instant::now() + Duration::from_secs(4);
                let mut rows = 0;
                while let Ok(Some(Ok(m))) = tokio::time::timeout_at(end, ws.next()).await {
                    if let Message::Text(t) = m {
                        let v: Value = serde_json::from_str(t.as_str()).unwrap();
                        if v["type"] == "samples" {
                            rows += v["rows"].as_array().map_or(0, |r| r.len());
                        }
                    }
                }
                let _ = ws.close(None).await;
                rows
            })
        })
        .collect();
    let mut shown = 0;
    for c in clients {
        shown += c.await.unwrap();
    }
    let st = wait_inactive(addr).await;
    server.stop().await;
    let l = &st["loop"];
    println!("{sessions} sessions for 4 s: {shown} rows shown; all loops {l}");
    assert_eq!(st["sessions_started"], json!(sessions), "{st}");
    assert!(shown >= sessions * 150, "{shown} rows shown");
    assert!(l["late_p99_ms"].as_f64().unwrap() < 5.0, "{l}");
    assert_eq!(l["lost"], json!(0), "{l}");
}
