//! A scripted simulated-operator session through the real server, in real time: manual
//! control, support with the initial controller while recording, identify and redesign, then
//! support with the new controller. Prints the session metrics (with and without support) and
//! the loop timing, and leaves the session files in the folder given (default `sessions`).
//!
//! `cargo run --release -p washout-console --example console_demo -- [MANUAL_S] [RECORD_S] [TUNED_S] [DIR] [SEED]`
//! (defaults 60 60 60 sessions 0).

#[path = "../tests/common/mod.rs"]
mod common;

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use std::sync::Arc;
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;
use washout_console::{bootstrap_force_controller, ConsoleConfig, Driver, RedesignConfig, SessionConfig};

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Reads messages for `secs`, printing notices; returns the last controller id seen.
async fn run_for(ws: &mut Ws, secs: f64, last: &mut Value) -> u64 {
    let end = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
    let mut controller = 0;
    while let Ok(Some(Ok(m))) = tokio::time::timeout_at(end, ws.next()).await {
        if let Message::Text(t) = m {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            match v["type"].as_str() {
                Some("notice") => println!(
                    "  [{}] {}",
                    v["level"].as_str().unwrap_or(""),
                    v["text"].as_str().unwrap_or("")
                ),
                Some("controller") => controller = v["id"].as_u64().unwrap_or(0),
                Some("metrics") => *last = v,
                _ => {}
            }
        }
    }
    controller
}

async fn send(ws: &mut Ws, m: &str) {
    ws.send(Message::Text(m.into())).await.unwrap();
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize, d: f64| args.get(i).and_then(|a| a.parse().ok()).unwrap_or(d);
    let (manual, record, tuned) = (num(0, 60.0), num(1, 60.0), num(2, 60.0));
    let dir = std::path::PathBuf::from(args.get(3).cloned().unwrap_or_else(|| "sessions".into()));
    let seed = num(4, 0.0) as u64;
    let boot = bootstrap_force_controller(seed, &RedesignConfig::default()).expect("initial controller");
    let cfg = ConsoleConfig {
        sessions_dir: dir.clone(),
        max_sessions: 1,
        session: SessionConfig {
            driver: Driver::Simulated,
            seed,
            ..Default::default()
        },
        controllers: vec![Arc::new(boot)],
        ..Default::default()
    };
    let server = common::Server::start(cfg).await;
    let addr = server.addr;
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let mut metrics = Value::Null;
    println!("manual control, {manual} s");
    run_for(&mut ws, manual, &mut metrics).await;
    println!("support with controller #1 and recording, {record} s");
    send(&mut ws, r#"{"type":"support","on":true}"#).await;
    send(&mut ws, r#"{"type":"record","on":true}"#).await;
    run_for(&mut ws, record, &mut metrics).await;
    println!("identify and redesign");
    send(&mut ws, r#"{"type":"redesign"}"#).await;
    send(&mut ws, r#"{"type":"record","on":false}"#).await;
    let id = run_for(&mut ws, 5.0, &mut metrics).await;
    println!("support with controller #{id}, {tuned} s");
    run_for(&mut ws, tuned, &mut metrics).await;
    let _ = ws.close(None).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    server.stop().await;
    let session = metrics["session"].as_str().unwrap_or("?").to_string();
    let file = dir.join(format!("{session}-metrics.json"));
    let m: Value = std::fs::read_to_string(&file)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(metrics);
    println!(
        "\nsession {session}: {} rows, {:.1} s",
        m["rows"],
        m["duration_s"].as_f64().unwrap_or(0.0)
    );
    println!(
        "{:<12} {:>7} {:>11} {:>9} {:>11} {:>11} {:>9}",
        "condition", "s", "RMS(θ−α)", "std v", "mean u", "RMS ratio", "v ratio"
    );
    for c in m["conditions"].as_array().into_iter().flatten() {
        let f = |k: &str| c[k].as_f64().map_or("–".to_string(), |x| format!("{x:.4}"));
        println!(
            "{:<12} {:>7.1} {:>11} {:>9} {:>11} {:>11} {:>9}",
            c["condition"].as_str().unwrap_or(""),
            c["seconds"].as_f64().unwrap_or(0.0),
            f("rms_theta"),
            f("std_v"),
            c["mean_u"].as_f64().map_or("–".into(), |x| format!("{x:.2e}")),
            f("rms_theta_ratio"),
            f("std_v_ratio")
        );
    }
    println!("loop: {}", m["loop"]);
    println!("metrics file: {}", file.display());
}
