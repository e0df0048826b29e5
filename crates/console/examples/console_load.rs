//! Timing of the real-time loops under load: a console server with `SESSIONS` sessions driven
//! by the simulated operator with support on and recording, `HOGS` threads spinning on the
//! CPU beside them, for `SECONDS`; prints the lateness statistics of every loop.
//!
//! `cargo run --release -p washout-console --example console_load -- [SESSIONS] [HOGS] [SECONDS]`
//! (defaults 4, 2, 60).

#[path = "../tests/common/mod.rs"]
mod common;

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;
use washout_console::{bootstrap_force_controller, ConsoleConfig, Driver, RedesignConfig, SessionConfig};

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let args: Vec<f64> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let sessions = args.first().copied().unwrap_or(4.0) as usize;
    let hogs = args.get(1).copied().unwrap_or(2.0) as usize;
    let seconds = args.get(2).copied().unwrap_or(60.0);
    let dir = tempfile::tempdir().unwrap();
    let boot = bootstrap_force_controller(0, &RedesignConfig::default()).expect("initial controller");
    let cfg = ConsoleConfig {
        sessions_dir: dir.path().to_path_buf(),
        max_sessions: sessions,
        session: SessionConfig {
            driver: Driver::Simulated,
            ..Default::default()
        },
        controllers: vec![Arc::new(boot)],
        ..Default::default()
    };
    let server = common::Server::start(cfg).await;
    let addr = server.addr;
    let spin = Arc::new(AtomicBool::new(true));
    let hog_threads: Vec<_> = (0..hogs)
        .map(|_| {
            let spin = spin.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while spin.load(Ordering::Relaxed) {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                }
                x
            })
        })
        .collect();
    let mut clients = Vec::new();
    for _ in 0..sessions {
        let url = format!("ws://{addr}/ws");
        clients.push(tokio::spawn(async move {
            let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
            for m in [r#"{"type":"support","on":true}"#, r#"{"type":"record","on":true}"#] {
                ws.send(Message::Text(m.into())).await.unwrap();
            }
            let end = tokio::time::Instant::now() + Duration::from_secs_f64(seconds);
            let mut rows = 0usize;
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
        }));
    }
    let mut shown = 0;
    for c in clients {
        shown += c.await.unwrap();
    }
    spin.store(false, Ordering::Relaxed);
    for h in hog_threads {
        let _ = h.join();
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let status = common::status(addr).await;
    server.stop().await;
    println!("{sessions} sessions, {hogs} spinning threads, {seconds} s; rows shown on the pages: {shown}");
    println!("all loops: {}", status["loop"]);
    for s in status["sessions"].as_array().unwrap() {
        let l = &s["loop"];
        println!(
            "  {}: ticks {} late p50 {} ms p99 {} ms p99.9 {} ms max {:.2} ms, >2 ms {}, caught up {}, lost {}, work mean {:.0} µs max {:.0} µs",
            s["id"], l["ticks"], l["late_p50_ms"], l["late_p99_ms"], l["late_p999_ms"], l["late_max_ms"].as_f64().unwrap(),
            l["late_over_2ms"], l["caught_up"], l["lost"], l["work_mean_us"].as_f64().unwrap(), l["work_max_us"].as_f64().unwrap()
        );
    }
}
