//! `washout experiment` end to end on a small Monte Carlo.

use std::process::Command;

#[test]
fn experiment_writes_metrics_traces_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_washout"))
        .args(["experiment", "--runs", "3", "--seed", "5", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        stdout.contains("manual") && stdout.contains("tuned") && stdout.contains("conventional"),
        "{stdout}"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("metrics.json")).unwrap()).unwrap();
    let runs = doc["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3);
    for key in [
        "rms_theta_dev",
        "std_v",
        "mean_u_last30",
        "mean_v_shift",
        "dominant_freq_hz",
        "fell",
        "max_abs_x",
    ] {
        assert!(runs[0]["manual"].get(key).is_some(), "missing {key}");
    }
    // Scored phases have no excitation; the identification runs, reported apart, have it.
    for r in runs {
        for (name, phase) in r.as_object().unwrap() {
            if phase.get("rms_theta_dev").is_some() {
                assert_eq!(phase["excitation_n"], 0.0, "run {} phase {name}", r["index"]);
            }
        }
        for id in ["initial", "closed_loop"] {
            assert_eq!(r["identification"][id]["excitation_n"], 0.05, "{id}");
        }
        let t = &r["designs"]["tuned"];
        assert!(t["detail"].is_string(), "{t}");
    }
    // Every phase of the summary says how many runs are behind it, and the paired ratios carry
    // their interval, ordered.
    for (name, s) in doc["summary"].as_object().unwrap() {
        assert!(s["runs"].as_u64().is_some(), "{name}");
    }
    let p = &doc["paired"]["tuned/manual"]["rms_theta_dev"];
    let (lo, med, hi) = (
        p["ci95"][0].as_f64().unwrap(),
        p["median"].as_f64().unwrap(),
        p["ci95"][1].as_f64().unwrap(),
    );
    assert!(lo <= med && med <= hi && p["n"].as_u64().unwrap() >= 1, "{p}");
    assert!(stdout.contains("pairs") && stdout.contains("95 % CI"), "{stdout}");
    for f in ["fig5.png", "fig5.svg", "spectra.png", "poles.svg", "trace_manual.csv"] {
        assert!(
            std::fs::metadata(dir.path().join(f))
                .map(|m| m.len() > 100)
                .unwrap_or(false),
            "{f}"
        );
    }
    // The same seed gives the same numbers.
    let dir2 = tempfile::tempdir().unwrap();
    let out2 = Command::new(env!("CARGO_BIN_EXE_washout"))
        .args(["experiment", "--runs", "3", "--seed", "5", "--out"])
        .arg(dir2.path())
        .output()
        .unwrap();
    assert!(out2.status.success());
    let doc2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir2.path().join("metrics.json")).unwrap()).unwrap();
    assert_eq!(doc["runs"], doc2["runs"]);
    // Bad operator files are one clear line, exit 2.
    let bad = dir.path().join("op.json");
    std::fs::write(&bad, r#"{"dealy": 0.2}"#).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_washout"))
        .args(["experiment", "--runs", "1", "--operator"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.starts_with("error: ") && err.contains("unknown field `dealy`"),
        "{err}"
    );
}
