//! `washout console` as a process: it prints the URL, serves the page, refuses bad options in
//! one line, and on Ctrl-C (SIGINT) or SIGTERM ends its sessions with complete files and exits 0.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::Duration;

fn washout() -> Command {
    Command::new(env!("CARGO_BIN_EXE_washout"))
}

#[test]
fn bad_options_are_one_line_errors() {
    for args in [
        vec!["console", "--alpha", "2"],
        vec!["console", "--max-sessions", "0"],
        vec!["console", "--host", "not-an-address"],
        vec!["console", "--controller", "/nonexistent/controller.json"],
        vec!["console", "--allow-origin", "localhost:3000"],
        vec!["console", "--allow-origin", "ftp://tools.example"],
        vec!["console", "--allow-origin", "http://tools.example:0"],
        vec!["console", "--header-timeout", "0"],
    ] {
        let out = washout().args(&args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{err}");
    }
}

#[test]
fn a_sessions_path_that_is_not_a_writable_folder_is_refused_at_startup() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("sessions.txt");
    std::fs::write(&file, "mine\n").unwrap();
    for path in [file.clone(), file.join("sub")] {
        let out = washout()
            .args(["console", "--port", "0", "--sessions"])
            .arg(&path)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{path:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.lines().count(), 1, "{path:?}: {err}");
        assert!(
            err.starts_with("error: --sessions ") && err.contains("not a folder"),
            "{err}"
        );
        assert!(out.stdout.is_empty(), "it never served");
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine\n");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[cfg(unix)]
#[test]
fn serves_the_page_and_ctrl_c_leaves_complete_session_files() {
    serve_then_stop_with(libc::SIGINT);
}

#[cfg(unix)]
#[test]
fn sigterm_stops_the_server_as_gracefully_as_ctrl_c() {
    serve_then_stop_with(libc::SIGTERM);
}

#[cfg(unix)]
fn serve_then_stop_with(sig: i32) {
    let dir = tempfile::tempdir().unwrap();
    let sessions = dir.path().join("sessions");
    let mut child = washout()
        .args(["console", "--port", "0", "--operator", "simulated", "--sessions"])
        .arg(&sessions)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .expect(&line)
        .to_string();
    let host = url.trim_start_matches("http://").trim_end_matches('/').to_string();

    let mut page = String::new();
    let mut s = TcpStream::connect(&host).unwrap();
    write!(s, "GET / HTTP/1.0\r\nHost: {host}\r\n\r\n").unwrap();
    s.read_to_string(&mut page).unwrap();
    assert!(
        page.starts_with("HTTP/1.0 200") || page.starts_with("HTTP/1.1 200"),
        "{page}"
    );
    assert!(page.contains("identify and redesign"));
    assert!(sessions.is_dir(), "the sessions folder is made at startup");
    // Another name for this address (a DNS-rebinding page's) gets nothing.
    let mut refused = String::new();
    let mut s = TcpStream::connect(&host).unwrap();
    write!(s, "GET /api/status HTTP/1.0\r\nHost: evil.example\r\n\r\n").unwrap();
    s.read_to_string(&mut refused).unwrap();
    assert!(
        refused.starts_with("HTTP/1.0 403") || refused.starts_with("HTTP/1.1 403"),
        "{refused}"
    );

    // A WebSocket session by hand (RFC 6455 handshake); the frames themselves are not read.
    let mut ws = TcpStream::connect(&host).unwrap();
    write!(
        ws,
        "GET /ws HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    .unwrap();
    let mut head = [0u8; 12];
    ws.read_exact(&mut head).unwrap();
    assert_eq!(&head, b"HTTP/1.1 101");
    std::thread::sleep(Duration::from_millis(1500));

    // SAFETY: sending a signal to our own child process.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    let csv = std::fs::read_dir(&sessions)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "csv"))
        .expect("a session CSV");
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows = text.lines().count() - 1;
    assert!(rows >= 50, "{rows} rows in 1.5 s");
    assert!(text.ends_with('\n'));
    let metrics = csv.with_file_name(format!("{}-metrics.json", csv.file_stem().unwrap().to_string_lossy()));
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(metrics).unwrap()).unwrap();
    assert_eq!(
        m["rows"].as_u64(),
        Some(rows as u64),
        "the final metrics count every row"
    );
}
