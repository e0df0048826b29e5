//! End-to-end tests of `washout compare` (a module of `identify`): the JSON keys
//! and its numbers against the numpy reference of washout-ident
//! (`crates/ident/tests/fixtures/compare.json`, written by `gen_compare.py` there), the exit
//! status 2 for a model whose channel counts do not match, the unstable-model message, and the
//! plot file rules.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_washout")).args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn fixture() -> Value {
    serde_json::from_str(include_str!("../../../../ident/tests/fixtures/compare.json")).unwrap()
}

fn case<'a>(doc: &'a Value, name: &str) -> &'a Value {
    doc["cases"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap()
}

/// Writes the case's model and one CSV per experiment (`t`, inputs `u1…`, outputs `y1…`, the
/// columns in an order different from the model's to exercise the lookup by name); returns
/// the model path, the CSV paths and the column flags.
fn write_case(dir: &Path, c: &Value) -> (PathBuf, Vec<PathBuf>, Vec<String>) {
    let model = dir.join(format!("{}.json", c["name"].as_str().unwrap()));
    std::fs::write(&model, c["model"].to_string()).unwrap();
    let dt = c["model"]["dt"].as_f64().unwrap();
    let mut files = Vec::new();
    let (mut m, mut r) = (0, 0);
    for (i, e) in c["experiments"].as_array().unwrap().iter().enumerate() {
        let ys = e["y"].as_array().unwrap();
        let us = e["u"].as_array().unwrap();
        m = ys[0].as_array().unwrap().len();
        r = us[0].as_array().unwrap().len();
        let mut head: Vec<String> = vec!["t".into()];
        head.extend((1..=m).rev().map(|j| format!("y{j}")));
        head.extend((1..=r).map(|j| format!("u{j}")));
        let mut text = head.join(",") + "\n";
        for (k, (y, u)) in ys.iter().zip(us).enumerate() {
            let y: Vec<f64> = serde_json::from_value(y.clone()).unwrap();
            let u: Vec<f64> = serde_json::from_value(u.clone()).unwrap();
            let mut row = vec![format!("{}", k as f64 * dt)];
            row.extend(y.iter().rev().map(|v| format!("{v}")));
            row.extend(u.iter().map(|v| format!("{v}")));
            text += &(row.join(",") + "\n");
        }
        let p = dir.join(format!("{}_{i}.csv", c["name"].as_str().unwrap()));
        std::fs::write(&p, text).unwrap();
        files.push(p);
    }
    let mut flags = Vec::new();
    for j in 1..=r {
        flags.extend(["--input".to_string(), format!("u{j}")]);
    }
    for j in 1..=m {
        flags.extend(["--output".to_string(), format!("y{j}")]);
    }
    (model, files, flags)
}

fn args<'a>(model: &'a Path, files: &'a [PathBuf], flags: &'a [String], extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec!["compare", model.to_str().unwrap()];
    a.extend(files.iter().map(|p| p.to_str().unwrap()));
    a.extend(flags.iter().map(String::as_str));
    a.extend_from_slice(extra);
    a
}

fn assert_close(what: &str, got: &Value, want: &Value) {
    let (g, w) = (got.as_f64().unwrap(), want.as_f64().unwrap());
    assert!((g - w).abs() <= 1e-8 * w.abs().max(1.0), "{what}: {g} vs numpy {w}");
}

#[test]
fn compare_json_has_the_documented_keys_and_the_reference_numbers() {
    let doc = fixture();
    let dir = tempfile::tempdir().unwrap();
    for name in ["siso_k", "mimo"] {
        let c = case(&doc, name);
        let (model, files, flags) = write_case(dir.path(), c);
        let (code, out, err) = run(&args(
            &model,
            &files,
            &flags,
            &["--json", "--horizon", "1,3", "--lags", "10"],
        ));
        assert_eq!(code, 0, "{err}");
        let j: Value = serde_json::from_str(&out).expect("stdout is JSON");
        let keys: Vec<&str> = j.as_object().unwrap().keys().map(String::as_str).collect();
        for key in [
            "outputs",
            "simulation_fit",
            "prediction_fit",
            "samples",
            "model_stable",
            "residual_white",
            "x0",
            "x0_predictor",
        ] {
            assert!(keys.contains(&key), "{name}: no `{key}` in {keys:?}");
        }
        let m = c["expected"]["simulation_fit"].as_array().unwrap().len();
        let outputs: Vec<String> = (1..=m).map(|i| format!("y{i}")).collect();
        assert_eq!(j["outputs"], serde_json::json!(outputs));
        assert_eq!(j["samples"], c["expected"]["samples"]);
        let horizons: Vec<&String> = j["prediction_fit"].as_object().unwrap().keys().collect();
        assert_eq!(horizons, ["1", "3"]);
        let ex = &c["expected"];
        for i in 0..m {
            assert_close("simulation fit", &j["simulation_fit"][i], &ex["simulation_fit"][i]);
            for h in ["1", "3"] {
                assert_close(
                    &format!("{h}-step fit"),
                    &j["prediction_fit"][h][i],
                    &ex["prediction_fit"][h][i],
                );
            }
        }
        assert_eq!(j["x0"].as_array().unwrap().len(), files.len());
        for (e, x0) in ex["x0"].as_array().unwrap().iter().enumerate() {
            for (s, v) in x0.as_array().unwrap().iter().enumerate() {
                assert_close("x0", &j["x0"][e][s], v);
            }
        }
    }
}

#[test]
fn compare_text_says_unstable_model_and_json_has_null() {
    let doc = fixture();
    let dir = tempfile::tempdir().unwrap();
    let (model, files, flags) = write_case(dir.path(), case(&doc, "unstable"));
    let (code, out, err) = run(&args(&model, &files, &flags, &["--lags", "10"]));
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("simulation n/a (unstable model)"), "{out}");
    assert!(out.contains("one-step prediction 83.2 %"), "{out}");
    assert!(!out.to_lowercase().contains("nan"), "{out}");
    let (code, out, _) = run(&args(&model, &files, &flags, &["--json", "--lags", "10"]));
    assert_eq!(code, 0);
    let j: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["simulation_fit"], serde_json::json!([null]));
    assert_eq!(j["x0"], Value::Null);
    assert_eq!(j["model_stable"], false);
    assert!(j["prediction_fit"]["1"][0].is_f64());
    // Without K the predictor is the unstable model too: nothing but n/a, still no NaN.
    let mut bare = c_model(&doc, "unstable");
    bare.as_object_mut().unwrap().remove("k");
    std::fs::write(&model, bare.to_string()).unwrap();
    let (code, out, err) = run(&args(&model, &files, &flags, &["--lags", "10"]));
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("no k in the model file") && out.contains("n/a (unstable predictor)"),
        "{out}"
    );
    assert!(!out.to_lowercase().contains("nan"), "{out}");
}

fn c_model(doc: &Value, name: &str) -> Value {
    case(doc, name)["model"].clone()
}

#[test]
fn compare_refuses_a_model_whose_channel_counts_do_not_match() {
    let doc = fixture();
    let dir = tempfile::tempdir().unwrap();
    let (model, files, _) = write_case(dir.path(), case(&doc, "siso_k"));
    let flags: Vec<String> = ["--input", "u1", "--input", "y1", "--output", "y1"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let (code, out, err) = run(&args(&model, &files, &flags, &[]));
    assert_eq!(code, 2, "{out}{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: ") && err.contains("1 input(s)") && err.contains("2 --input"),
        "{err}"
    );
    // A sampling time that is not the model's (0.05 s) is refused too.
    let flags: Vec<String> = ["--input", "u1", "--output", "y1"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let (code, _, err) = run(&args(&model, &files, &flags, &["--dt", "0.1"]));
    assert_eq!(code, 2);
    assert!(err.contains("not the model's 0.05 s"), "{err}");
}

#[test]
fn compare_plot_is_written_and_not_replaced_without_force() {
    let doc = fixture();
    let dir = tempfile::tempdir().unwrap();
    let (model, files, flags) = write_case(dir.path(), case(&doc, "mimo"));
    let plot = dir.path().join("cmp.png");
    let p = plot.to_str().unwrap();
    let (code, out, err) = run(&args(&model, &files, &flags, &["--plot", p, "--horizon", "1,5"]));
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("wrote"), "{out}");
    let bytes = std::fs::read(&plot).unwrap();
    assert!(bytes.starts_with(b"\x89PNG"), "a PNG file");
    let (code, _, err) = run(&args(&model, &files, &flags, &["--plot", p]));
    assert_eq!(code, 2);
    assert!(err.contains("exists; pass --force"), "{err}");
    let (code, _, err) = run(&args(&model, &files, &flags, &["--plot", p, "--force"]));
    assert_eq!(code, 0, "{err}");
    // A bad extension is refused before anything is read (here: a model that does not exist).
    let missing = dir.path().join("missing.json");
    let bad = dir.path().join("cmp.pdf");
    let (code, _, err) = run(&args(&missing, &files, &flags, &["--plot", bad.to_str().unwrap()]));
    assert_eq!(code, 2);
    assert!(err.contains("extension"), "{err}");
    assert!(!bad.exists());
}

/// Counts, horizons and sampling times of 0, NaN or beyond the limits, and data or model
/// paths that are not regular files, are refused at once with exit 2 and one line.
#[test]
fn compare_refuses_bad_numbers_and_files_at_once() {
    let doc = fixture();
    let dir = tempfile::tempdir().unwrap();
    let (model, files, flags) = write_case(dir.path(), case(&doc, "siso_k"));
    let fifo = dir.path().join("fifo.csv");
    let have_fifo = Command::new("mkfifo").arg(&fifo).status().is_ok_and(|s| s.success());
    let folder = dir.path().to_path_buf();
    let dup = dir.path().join("dup.csv");
    std::fs::write(&dup, "t,u1,y1,y1\n0,1,2,3\n").unwrap();
    let mut cases: Vec<(Vec<&str>, &str)> = vec![
        (args(&model, &files, &flags, &["--lags", "0"]), "--lags"),
        (args(&model, &files, &flags, &["--lags", "1000000000"]), "residual lags"),
        (args(&model, &files, &flags, &["--horizon", "0"]), "--horizon"),
        (
            args(&model, &files, &flags, &["--horizon", "1,1000000000"]),
            "--horizon: the prediction horizon is 1000000000",
        ),
        (args(&model, &files, &flags, &["--horizon", "-3"]), "-3"),
        (args(&model, &files, &flags, &["--dt", "0"]), "--dt"),
        (args(&model, &files, &flags, &["--dt", "NaN"]), "--dt"),
        (args(&model, &files, &flags, &["--dt=-1"]), "--dt"),
        (args(&folder, &files, &flags, &[]), "not a regular file"),
    ];
    let devzero = [PathBuf::from("/dev/zero")];
    let folders = [folder.clone()];
    let dups = [dup.clone()];
    let fifos = [fifo.clone()];
    cases.push((args(&model, &devzero, &flags, &[]), "not a regular file (a device)"));
    cases.push((args(&model, &folders, &flags, &[]), "not a regular file (a folder)"));
    cases.push((
        args(&model, &dups, &flags, &[]),
        "column `y1` appears twice in the header (columns 3 and 4)",
    ));
    if have_fifo {
        cases.push((args(&model, &fifos, &flags, &[]), "not a regular file (a FIFO)"));
    }
    for (a, needle) in cases {
        let start = std::time::Instant::now();
        let (code, _, err) = run(&a);
        assert_eq!(code, 2, "{a:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.trim_end().lines().count() == 1,
            "{a:?}: {err}"
        );
        assert!(err.contains(needle), "{a:?}: expected `{needle}` in {err}");
        assert!(start.elapsed() < std::time::Duration::from_secs(5), "{a:?}");
    }
}

/// The same model on its data in units 1e160 times larger (u and y alike: the same transfer
/// functions) gives the same fits as on the data as they are (the reference), and the means
/// and initial states 1e160 times larger; the same for 1e-300.
#[test]
fn compare_on_scaled_data_gives_the_same_fits() {
    let doc = fixture();
    let dir = tempfile::tempdir().unwrap();
    let (model, files, flags) = write_case(dir.path(), case(&doc, "siso_k"));
    let json = |files: &[PathBuf]| -> Value {
        let (code, out, err) = run(&args(&model, files, &flags, &["--json", "--horizon", "1,3"]));
        assert_eq!(code, 0, "{err}");
        serde_json::from_str(&out).unwrap()
    };
    let base = json(&files);
    for f in [1e160, 1e-300] {
        let scaled: Vec<PathBuf> = files
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let text = std::fs::read_to_string(p).unwrap();
                let mut lines = text.lines();
                let mut out = format!("{}\n", lines.next().unwrap());
                for l in lines {
                    let v: Vec<f64> = l.split(',').map(|c| c.parse().unwrap()).collect();
                    let cells: Vec<String> = std::iter::once(format!("{}", v[0]))
                        .chain(v[1..].iter().map(|x| format!("{:e}", x * f)))
                        .collect();
                    out.push_str(&(cells.join(",") + "\n"));
                }
                let q = dir.path().join(format!("scaled_{i}.csv"));
                std::fs::write(&q, out).unwrap();
                q
            })
            .collect();
        let j = json(&scaled);
        let num = |v: &Value| v.as_f64().unwrap();
        assert!(
            (num(&j["simulation_fit"][0]) - num(&base["simulation_fit"][0])).abs() < 1e-7,
            "x{f:e}"
        );
        for h in ["1", "3"] {
            let (a, b) = (num(&j["prediction_fit"][h][0]), num(&base["prediction_fit"][h][0]));
            assert!((a - b).abs() < 1e-7, "x{f:e}: {h}-step {a} vs {b}");
        }
        assert_eq!(j["residual_white"], base["residual_white"]);
        let (m, m0) = (num(&j["means"][0][0]), num(&base["means"][0][0]));
        assert!(
            (m / f - m0).abs() < 1e-9 * m0.abs().max(1e-3),
            "x{f:e}: mean {m} vs {m0}"
        );
        let (x, x0) = (num(&j["x0"][0][0]), num(&base["x0"][0][0]));
        assert!((x / f - x0).abs() < 1e-6 * x0.abs().max(1.0), "x{f:e}: x0 {x} vs {x0}");
    }
}
