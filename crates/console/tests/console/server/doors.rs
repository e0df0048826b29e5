//! Who may talk to the server: a request whose `Host` is not this server is refused on every
//! route (a DNS-rebinding page reads nothing), a WebSocket upgrade from another page's origin
//! opens no session, a half-sent request or an idle connection is closed after the header
//! read timeout while others are served, and connections beyond the limit are answered 503.

use crate::common::{get, raw, status, upgrade, Server};
use crate::SERIAL;
use serde_json::json;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use washout_console::ConsoleConfig;

fn config(dir: &tempfile::TempDir) -> ConsoleConfig {
    ConsoleConfig {
        sessions_dir: dir.path().to_path_buf(),
        ..Default::default()
    }
}

fn request(path: &str, host: &str) -> String {
    format!("GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foreign_host_is_refused_on_every_route_and_a_missing_one_is_a_bad_request() {
    let dir = tempfile::tempdir().unwrap();
    // A recording on disk, as a rebinding page would want it.
    let id = "20260101-000000-1";
    std::fs::write(dir.path().join(format!("{id}.csv")), "t\n0.00\n").unwrap();
    let server = Server::start(config(&dir)).await;
    let (addr, port) = (server.addr, server.addr.port());
    let csv = format!("/sessions/{id}.csv");
    let routes = ["/", "/console.js", "/console.css", "/api/status", csv.as_str(), "/ws"];
    let foreign = [
        format!("evil.example:{port}"),
        format!("127.0.0.1.evil.example:{port}"),
        format!("localhost:{}", port.wrapping_add(1)),
        "localhost".to_string(),
    ];
    for path in routes {
        for host in &foreign {
            let (code, text) = raw(addr, &request(path, host)).await;
            assert_eq!(code, 403, "{path} with Host {host}: {text}");
            assert!(text.contains("not this console") && !text.contains("0.00"), "{text}");
        }
    }
    // The same routes answer under this server's own names (the upgrade needs its headers).
    for host in [
        addr.to_string(),
        format!("localhost:{port}"),
        format!("LocalHost:{port}"),
        format!("[::1]:{port}"),
    ] {
        for path in &routes[..5] {
            let (code, text) = raw(addr, &request(path, &host)).await;
            assert_eq!(code, 200, "{path} with Host {host}: {text}");
        }
    }
    assert_eq!(get(addr, &csv).await.1, "t\n0.00\n");
    // A WebSocket upgrade with a foreign Host, even from the right origin, opens nothing.
    let (code, _) = upgrade(addr, "evil.example", Some(&format!("http://{addr}"))).await;
    assert_eq!(code, 403);
    let (code, text) = raw(addr, "GET /api/status HTTP/1.0\r\n\r\n").await;
    assert_eq!(code, 400, "{text}");
    assert!(text.contains("no Host"), "{text}");
    let (code, _) = raw(addr, &format!("GET / HTTP/1.1\r\nHost: {addr}\r\nHost: {addr}\r\n\r\n")).await;
    assert_eq!(code, 400);
    let st = status(addr).await;
    assert_eq!(st["sessions_started"], json!(0), "{st}");
    let denied = routes.len() * foreign.len() + 3;
    assert_eq!(st["denied"]["host"], json!(denied), "{st}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_upgrades_come_only_from_the_pages_own_origin_or_an_allowed_one() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = ConsoleConfig {
        allowed_origins: vec!["http://tools.example:3000".into()],
        max_sessions: 2,
        ..config(&dir)
    };
    let server = Server::start(cfg).await;
    let (addr, port) = (server.addr, server.addr.port());
    let host = addr.to_string();
    for origin in [
        "http://evil.example".to_string(),
        "null".to_string(),
        format!("https://{addr}"),
        format!("http://localhost:{}", port.wrapping_add(1)),
        format!("http://evil.example:{port}"),
        "http://tools.example:3001".to_string(),
    ] {
        let (code, mut s) = upgrade(addr, &host, Some(&origin)).await;
        assert_eq!(code, 403, "Origin {origin}");
        let mut rest = String::new();
        let _ = s.read_to_string(&mut rest).await;
        assert!(rest.contains("--allow-origin"), "{rest}");
    }
    // Other pages cannot fill the session slots either: a refused upgrade is no session.
    let st = status(addr).await;
    assert_eq!(st["sessions_started"], json!(0), "{st}");
    assert_eq!(st["denied"]["origin"], json!(6), "{st}");
    // The page's own origin under each of the server's names, a listed one, and none at all
    // (not a web page: a browser always sends it with an upgrade).
    for origin in [
        Some(format!("http://{addr}")),
        Some(format!("http://localhost:{port}")),
        Some("http://tools.example:3000".to_string()),
        None,
    ] {
        let (code, mut s) = upgrade(addr, &host, origin.as_deref()).await;
        assert_eq!(code, 101, "Origin {origin:?}");
        let _ = s.shutdown().await;
        drop(s);
        let start = Instant::now();
        while status(addr).await["sessions_active"] != json!(0) {
            assert!(start.elapsed() < Duration::from_secs(5), "the session did not end");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    assert_eq!(status(addr).await["sessions_started"], json!(4));
    // Sessions of the human operator that neither recorded nor balanced left no files.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    server.stop().await;
}

/// Reads until the server closes `s`; the time it took, or None when it is still open after
/// `limit`.
async fn closed_within(mut s: tokio::net::TcpStream, limit: Duration) -> Option<Instant> {
    let deadline = tokio::time::Instant::now() + limit;
    let mut buf = [0u8; 512];
    loop {
        match tokio::time::timeout_at(deadline, s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return Some(Instant::now()),
            Ok(Ok(_)) => {}
            Err(_) => return None,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_sent_requests_and_idle_connections_are_closed_after_the_header_timeout() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let timeout = Duration::from_secs(1);
    let cfg = ConsoleConfig {
        header_read_timeout: timeout,
        ..config(&dir)
    };
    let server = Server::start(cfg).await;
    let addr = server.addr;
    let t0 = Instant::now();
    let mut held = Vec::new();
    for k in 0..200 {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        match k % 4 {
            0 => {} // nothing at all
            1 => s.write_all(b"GET /api/sta").await.unwrap(),
            2 => s
                .write_all(format!("GET / HTTP/1.1\r\nHost: {addr}\r\n").as_bytes())
                .await
                .unwrap(),
            _ => s
                .write_all(format!("GET / HTTP/1.1\r\nHost: {addr}\r\nX-Slow: a").as_bytes())
                .await
                .unwrap(),
        }
        held.push(s);
    }
    // Meanwhile the page and the status are served at once.
    let asked = Instant::now();
    assert_eq!(get(addr, "/").await.0, 200);
    assert_eq!(status(addr).await["sessions_active"], json!(0));
    assert!(asked.elapsed() < timeout / 2, "served in {:?}", asked.elapsed());
    let waits: Vec<_> = held
        .into_iter()
        .map(|s| tokio::spawn(closed_within(s, Duration::from_secs(5))))
        .collect();
    for (k, w) in waits.into_iter().enumerate() {
        let at = w
            .await
            .unwrap()
            .unwrap_or_else(|| panic!("connection {k} still open after 5 s"));
        let after = at.duration_since(t0);
        assert!(
            after >= timeout - Duration::from_millis(100) && after < timeout + Duration::from_secs(2),
            "connection {k} closed after {after:?}"
        );
    }
    // A keep-alive connection is closed once it has been idle for the timeout, too.
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET /console.css HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .await
        .unwrap();
    let served = Instant::now();
    let at = closed_within(s, Duration::from_secs(5)).await.expect("closed");
    assert!(at.duration_since(served) < timeout + Duration::from_secs(2));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_beyond_the_limit_are_answered_503_until_slots_free() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = ConsoleConfig {
        header_read_timeout: Duration::from_millis(600),
        max_connections: 20,
        ..config(&dir)
    };
    let server = Server::start(cfg).await;
    let addr = server.addr;
    let mut held = Vec::new();
    for _ in 0..20 {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(b"GET / HTTP/1.1\r\n").await.unwrap();
        held.push(s);
    }
    // Let the server take all 20 before the next one.
    tokio::time::sleep(Duration::from_millis(100)).await;
    let (code, text) = raw(addr, &request("/", &addr.to_string())).await;
    assert_eq!(code, 503, "{text}");
    assert!(text.contains("too many connections"));
    for s in held {
        assert!(closed_within(s, Duration::from_secs(3)).await.is_some());
    }
    assert_eq!(get(addr, "/").await.0, 200, "served once the slots are free");
    assert_eq!(status(addr).await["denied"]["connections"], json!(1));
    server.stop().await;
}
