//! End to end in a real browser: headless Chromium (Debian's `chromium` and `chromium-driver`,
//! installed by `.ci/run`) drives the page over WebDriver. It loads the page, moves the mouse
//! over the rail, switches to the simulated operator, switches support on, checks that the
//! charts receive and draw data and that the session CSV grows, records, clicks "identify and
//! redesign", checks that a new controller is applied, and saves a screenshot.
//!
//! Skips (with a message saying so) only when no Chromium/ChromeDriver is installed, and fails
//! instead when WASHOUT_REQUIRE_BROWSER is set (as `.ci/run` does after installing them); the
//! paths can be given by WASHOUT_CHROMIUM and WASHOUT_CHROMEDRIVER.

use crate::common::{status, Server};
use fantoccini::actions::{InputSource, MouseActions, PointerAction};
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};
use washout_console::{bootstrap_force_controller, ConsoleConfig, RedesignConfig, SessionConfig};

fn find(var: &str, candidates: &[&str]) -> Option<PathBuf> {
    if let Ok(p) = std::env::var(var) {
        return Some(PathBuf::from(p)).filter(|p| p.exists());
    }
    candidates.iter().map(PathBuf::from).find(|p| p.exists())
}

struct Driver(Child);
impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

async fn js(c: &Client, script: &str) -> Value {
    c.execute(script, vec![]).await.expect("script runs")
}

/// Polls `script` (a JS expression) until it is truthy, or fails after `secs`.
async fn wait_js(c: &Client, script: &str, secs: f64, what: &str) -> Value {
    let start = Instant::now();
    loop {
        let v = js(c, &format!("return ({script});")).await;
        let truthy = match &v {
            Value::Null => false,
            Value::Bool(b) => *b,
            Value::Number(n) => n.as_f64() != Some(0.0),
            Value::String(s) => !s.is_empty(),
            _ => true,
        };
        if truthy {
            return v;
        }
        if start.elapsed().as_secs_f64() > secs {
            let notices = js(c, "return JSON.stringify(window.washout.notices);").await;
            panic!("timed out after {secs} s waiting for {what} ({script}); notices: {notices}");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_balances_records_and_redesigns_in_headless_chromium() {
    let (Some(chromium), Some(chromedriver)) = (
        find("WASHOUT_CHROMIUM", &["/usr/bin/chromium", "/usr/bin/chromium-browser"]),
        find("WASHOUT_CHROMEDRIVER", &["/usr/bin/chromedriver"]),
    ) else {
        // .ci/run sets this once it has installed the browser: then a missing one is a failure.
        assert!(
            std::env::var_os("WASHOUT_REQUIRE_BROWSER").is_none(),
            "WASHOUT_REQUIRE_BROWSER is set but no Chromium/ChromeDriver was found"
        );
        eprintln!(
            "SKIPPED: no Chromium/ChromeDriver found (install Debian's chromium and chromium-driver, \
             as .ci/run does, or set WASHOUT_CHROMIUM and WASHOUT_CHROMEDRIVER)"
        );
        return;
    };
    let _serial = crate::SERIAL.lock().await;

    // The server, on a free loopback port.
    let dir = tempfile::tempdir().unwrap();
    let redesign = RedesignConfig::default();
    let boot = bootstrap_force_controller(0, &redesign).expect("initial controller");
    let cfg = ConsoleConfig {
        sessions_dir: dir.path().to_path_buf(),
        max_sessions: 2,
        session: SessionConfig {
            redesign,
            ..Default::default()
        },
        controllers: vec![Arc::new(boot)],
        ..Default::default()
    };
    let server = Server::start(cfg).await;
    let url = format!("http://{}/", server.addr);

    // ChromeDriver and a headless Chromium with an empty profile and no background networking.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let _driver = Driver(
        Command::new(&chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts"),
    );
    let profile = tempfile::tempdir().unwrap();
    let caps = json!({
        "goog:chromeOptions": {
            "binary": chromium,
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--disable-dev-shm-usage", "--window-size=1300,1100",
                     format!("--user-data-dir={}", profile.path().display())]
        }
    });
    let caps: fantoccini::wd::Capabilities = caps.as_object().unwrap().clone();
    let start = Instant::now();
    let c = loop {
        let mut b = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new());
        b.capabilities(caps.clone());
        match b.connect(&format!("http://127.0.0.1:{port}")).await {
            Ok(c) => break c,
            Err(e) if start.elapsed() < Duration::from_secs(30) => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Err(e) => panic!(
                "cannot start a Chromium session through {}: {e}",
                chromedriver.display()
            ),
        }
    };

    c.goto(&url).await.expect("page loads");
    let session = wait_js(
        &c,
        "window.washout.connected && window.washout.session",
        10.0,
        "the WebSocket",
    )
    .await;
    let session = session.as_str().unwrap().to_string();
    let csv = dir.path().join(format!("{session}.csv"));

    // The person moves the mouse over the rail (servo: the cart follows it).
    let scene = c.find(Locator::Id("scene")).await.unwrap();
    let mut mouse = MouseActions::new("mouse".into());
    for k in 0..30 {
        let x = 150.0 * ((k as f64) * 0.3).sin();
        mouse = mouse.then(PointerAction::MoveToElement {
            element: scene.clone(),
            duration: Some(Duration::from_millis(30)),
            x,
            y: 0.0,
        });
    }
    c.perform_actions(mouse).await.expect("mouse moves");
    wait_js(&c, "window.washout.mouseSent >= 3", 5.0, "mouse messages").await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let moved = csv_rows(&csv)
        .iter()
        .filter(|r| r[4].parse::<f64>().unwrap_or(0.0).abs() > 0.05)
        .count();
    assert!(moved > 0, "the CSV shows the mouse command");

    // The simulated operator takes over; the initial controller is there; support on.
    c.find(Locator::Id("driver-simulated"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_js(
        &c,
        "window.washout.state.driver === 'simulated' && window.washout.controller.id === 1",
        5.0,
        "simulated operator with controller #1",
    )
    .await;
    // Identify and redesign before anything is recorded: refused, with the reason on the page.
    c.find(Locator::Id("redesign")).await.unwrap().click().await.unwrap();
    wait_js(
        &c,
        "window.washout.notices.some(n => n.text.includes('refused') && n.text.includes('nothing recorded'))",
        5.0,
        "the refusal explained",
    )
    .await;
    // Some manual control first, so the metrics compare with and without support.
    tokio::time::sleep(Duration::from_secs(6)).await;
    c.find(Locator::Id("support")).await.unwrap().click().await.unwrap();
    wait_js(
        &c,
        "window.washout.state.support && window.washout.rows.length && window.washout.rows[window.washout.rows.length-1][7] >= 1",
        5.0,
        "support faded in",
    )
    .await;

    // The charts receive data and draw it.
    let received0 = js(&c, "return window.washout.received;").await.as_f64().unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let received1 = js(&c, "return window.washout.received;").await.as_f64().unwrap();
    assert!(
        received1 - received0 >= 40.0,
        "about 50 samples a second: {received0} → {received1}"
    );
    for id in ["chart-phi", "chart-v", "chart-u", "scene"] {
        let inked = js(
            &c,
            &format!(
                "const cv = document.getElementById('{id}'); const d = cv.getContext('2d').getImageData(0, 0, cv.width, cv.height).data; \
                 let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++; return n;"
            ),
        )
        .await;
        assert!(inked.as_f64().unwrap() > 200.0, "{id} is drawn: {inked} pixels");
    }

    // The session CSV grows while it runs.
    let n0 = std::fs::metadata(&csv).unwrap().len();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let n1 = std::fs::metadata(&csv).unwrap().len();
    assert!(n1 > n0, "the CSV grows: {n0} → {n1} bytes");

    // Record closed-loop data, then identify and redesign.
    c.find(Locator::Id("record")).await.unwrap().click().await.unwrap();
    wait_js(&c, "window.washout.state.recorded_s >= 24", 40.0, "24 s recorded").await;
    c.find(Locator::Id("redesign")).await.unwrap().click().await.unwrap();
    wait_js(&c, "window.washout.controller.id === 2", 30.0, "controller #2 applied").await;
    let label = js(&c, "return window.washout.controller.label;").await;
    assert!(
        label.as_str().unwrap().contains("closed loop with controller #1"),
        "{label}"
    );
    let shown = js(&c, "return document.getElementById('controller-id').dataset.id;").await;
    assert_eq!(shown, json!("2"), "the panel shows the new controller");
    let applied = js(
        &c,
        "return window.washout.notices.some(n => n.text.includes('controller #2 applied'));",
    )
    .await;
    assert_eq!(applied, json!(true));
    wait_js(
        &c,
        "window.washout.rows[window.washout.rows.length-1][7] >= 1",
        5.0,
        "new controller faded in",
    )
    .await;
    tokio::time::sleep(Duration::from_secs(4)).await;
    let table = js(&c, "return document.getElementById('metrics').innerText;").await;
    let table = table.as_str().unwrap();
    assert!(table.contains("manual") && table.contains("support #1"), "{table}");
    let loop_badge = js(&c, "return document.getElementById('loop').textContent;").await;
    println!("loop badge: {loop_badge}");

    // The screenshot.
    let png = c.screenshot().await.expect("screenshot");
    let shot = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("console-e2e.png");
    std::fs::write(&shot, &png).unwrap();
    assert!(png.len() > 10_000 && png.starts_with(b"\x89PNG"));
    println!("screenshot: {}", shot.display());

    c.close().await.unwrap();
    // The closed tab ended the session: the CSV is complete and every row has every column.
    let header_cols = washout_console::recorder::HEADER.split(',').count();
    let start = Instant::now();
    let metrics = dir.path().join(format!("{session}-metrics.json"));
    loop {
        let status = status(server.addr).await;
        if status["sessions_active"] == json!(0) || start.elapsed() > Duration::from_secs(10) {
            assert_eq!(status["sessions_active"], json!(0), "{status}");
            println!("server status: {status}");
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let rows = csv_rows(&csv);
    assert!(rows.len() > 1500, "{} rows", rows.len());
    assert!(rows.iter().all(|r| r.len() == header_cols));
    let m: Value = serde_json::from_str(&std::fs::read_to_string(&metrics).unwrap()).unwrap();
    assert_eq!(
        m["rows"].as_u64().unwrap() as usize,
        rows.len(),
        "metrics count every row"
    );
    println!("metrics: {}", m["conditions"]);
    server.stop().await;
}
