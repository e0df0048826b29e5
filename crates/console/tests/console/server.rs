//! The server over real sockets: bad messages are rejected and counted without ending the
//! session, a tab beyond the limit gets a clear refusal, an oversized frame ends only its own
//! connection, the session files are complete after a dropped connection and after shutdown.
//! The modules: who may connect ([`doors`]), what a page can make the server do ([`pages`]),
//! the message parser under random input ([`parser`]).

mod doors;
mod pages;
mod parser;

use crate::common::{get, status, Server};
use crate::SERIAL;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;
use washout_console::{ConsoleConfig, SessionConfig};

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Next JSON message of the given type (skipping others), or None when the socket closes.
async fn next_of(ws: &mut Ws, kind: &str, secs: u64) -> Option<Value> {
    let deadline = Instant::now() + Duration::from_secs(secs);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => {
                let v: Value = serde_json::from_str(t.as_str()).expect("server sends JSON");
                if v["type"] == kind {
                    return Some(v);
                }
            }
            Ok(Some(Ok(Message::Close(_)))) | Ok(None) | Ok(Some(Err(_))) => return None,
            Ok(Some(Ok(_))) => {}
            Err(_) => panic!("no {kind} message within {secs} s"),
        }
    }
}

async fn wait_inactive(addr: std::net::SocketAddr) -> Value {
    let start = Instant::now();
    loop {
        let s = status(addr).await;
        if s["sessions_active"] == json!(0) {
            return s;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "sessions still active: {s}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn check_csv(path: &std::path::Path) -> usize {
    let text = std::fs::read_to_string(path).unwrap();
    let cols = washout_console::recorder::HEADER.split(',').count();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(washout_console::recorder::HEADER));
    let mut n = 0;
    for l in lines {
        assert_eq!(l.split(',').count(), cols, "row {n}: {l}");
        let t: f64 = l.split(',').next().unwrap().parse().unwrap();
        assert!(
            (t - n as f64 * 0.02).abs() < 1e-6,
            "row {n} at t = {t}: every sample, in order"
        );
        n += 1;
    }
    assert!(text.ends_with('\n'), "no partial row");
    n
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_messages_are_counted_a_second_tab_is_refused_and_files_survive() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let cfg = ConsoleConfig {
        sessions_dir: dir.path().to_path_buf(),
        max_sessions: 1,
        // The simulated operator keeps the pendulum up, so samples keep flowing.
        session: SessionConfig {
            driver: washout_console::Driver::Simulated,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut server = Server::start(cfg).await;
    let addr = server.addr;
    let url = format!("ws://{addr}/ws");

    let (mut a, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let hello = next_of(&mut a, "hello", 5).await.unwrap();
    let id_a = hello["session"].as_str().unwrap().to_string();
    assert!(next_of(&mut a, "samples", 5).await.is_some(), "samples flow");

    // Bad messages: each gets a `rejected` reply with its kind; the session goes on.
    let bad: Vec<(Message, &str)> = vec![
        (Message::Text("not json".into()), "malformed"),
        (Message::Text(r#"{"type":"launch"}"#.into()), "malformed"),
        (Message::Text(r#"{"type":"mouse","x":"left"}"#.into()), "malformed"),
        (Message::Text(r#"{"type":"mouse","x":1e300}"#.into()), "out_of_range"),
        (
            Message::Text(format!(r#"{{"type":"reset","pad":"{}"}}"#, "x".repeat(4000)).into()),
            "oversized",
        ),
        (Message::Binary(vec![0u8; 64].into()), "binary"),
    ];
    for (m, kind) in bad {
        a.send(m).await.unwrap();
        let r = next_of(&mut a, "rejected", 5).await.expect("still connected");
        assert_eq!(r["kind"], kind, "{r}");
    }
    a.send(Message::Text(r#"{"type":"mouse","x":0.2}"#.into()))
        .await
        .unwrap();
    // The session survived: a second of samples (50 rows) arrives.
    let mut got = 0;
    while got < 50 {
        let m = next_of(&mut a, "samples", 5).await.expect("the session survived");
        got += m["rows"].as_array().unwrap().len();
    }

    // A second tab beyond --max-sessions 1: a refusal that says why, then the close.
    let (mut b, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let refused = next_of(&mut b, "refused", 5).await.expect("refusal");
    assert!(
        refused["reason"].as_str().unwrap().contains("max-sessions"),
        "{refused}"
    );
    assert!(next_of(&mut b, "hello", 2).await.is_none(), "closed after the refusal");

    // An oversized frame (over the 64 KiB protocol limit) ends that connection only.
    let _ = a.send(Message::Text("y".repeat(100_000).into())).await;
    assert!(next_of(&mut a, "never", 5).await.is_none(), "connection closed");
    let st = wait_inactive(addr).await;
    assert_eq!(st["rejected"]["malformed"], json!(3), "{st}");
    assert_eq!(st["rejected"]["out_of_range"], json!(1));
    assert_eq!(st["rejected"]["binary"], json!(1));
    assert_eq!(st["rejected"]["oversized"], json!(2));
    assert_eq!(st["sessions_refused"], json!(1));
    let csv_a = dir.path().join(format!("{id_a}.csv"));
    let rows_a = check_csv(&csv_a);
    assert!(rows_a >= 50, "{rows_a} rows");
    // Every column is a number: the identification reader takes the file as it is.
    // (u as the input, every other column as an output; a column may be selected once.)
    let others: Vec<String> = washout_console::recorder::HEADER
        .split(',')
        .filter(|c| *c != "u")
        .map(String::from)
        .collect();
    let data = washout_ident::csvio::read_csv(&csv_a, &["u".to_string()], &others, None).expect("numeric CSV");
    assert_eq!(data.len(), rows_a);
    let m: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(format!("{id_a}-metrics.json"))).unwrap())
            .unwrap();
    assert_eq!(m["rows"], json!(rows_a));

    // The download route serves the CSV and nothing outside the sessions folder.
    let (code, body) = get(addr, &format!("/sessions/{id_a}.csv")).await;
    assert_eq!(code, 200);
    assert_eq!(body.lines().count(), rows_a + 1);
    assert_eq!(get(addr, "/sessions/..%2Fsecret.csv").await.0, 404);
    assert_eq!(get(addr, "/sessions/nope.txt").await.0, 404);
    assert_eq!(get(addr, "/").await.0, 200);
    assert!(get(addr, "/console.js").await.1.contains("WebSocket"));

    // The slot is free again; a new tab is served; shutdown ends it with complete files.
    let (mut c, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let id_c = next_of(&mut c, "hello", 5).await.unwrap()["session"]
        .as_str()
        .unwrap()
        .to_string();
    assert_ne!(id_c, id_a);
    assert!(next_of(&mut c, "samples", 5).await.is_some());
    server.signal_stop();
    let bye = next_of(&mut c, "notice", 5).await.expect("shutdown notice");
    assert!(bye["text"].as_str().unwrap().contains("shutting down"), "{bye}");
    tokio::time::timeout(Duration::from_secs(10), server.stop())
        .await
        .unwrap();
    let rows_c = check_csv(&dir.path().join(format!("{id_c}.csv")));
    let m: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(format!("{id_c}-metrics.json"))).unwrap())
            .unwrap();
    assert_eq!(m["rows"], json!(rows_c));
}
