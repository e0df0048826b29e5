//! End-to-end tests of `washout identify` on CSV files written by the test.

use std::path::{Path, PathBuf};
use std::process::Command;
use washout_core::format::ModelFile;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_washout"))
}

/// A closed loop: 2nd-order plant in innovation form (poles 0.75 ± 0.371i) under u = −0.4 y + r,
/// with a deterministic pseudo-random excitation and noise (an LCG: no test dependency).
fn closed_loop_csv(dir: &Path, n: usize, offset: f64) -> PathBuf {
    plant_csv(dir, "data.csv", n, offset, 0.4)
}

/// The plant of [`closed_loop_csv`] under u = −gain·y + r (gain 0: open loop), in `dir/name`.
fn plant_csv(dir: &Path, name: &str, n: usize, offset: f64, gain: f64) -> PathBuf {
    let mut state: u64 = 12345;
    let mut rnd = || {
        // Sum of 4 uniforms, centered and scaled to unit variance: close enough to Gaussian.
        let mut s = 0.0;
        for _ in 0..4 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            s += (state >> 11) as f64 / (1u64 << 53) as f64;
        }
        (s - 2.0) * 3f64.sqrt()
    };
    let mut x = [0.0f64; 2];
    let mut text = String::from("t,u,theta\n");
    for k in 0..n {
        let e = 0.5 * rnd();
        let y = x[0] + 0.5 * x[1] + e;
        let u = -gain * y + rnd();
        x = [1.5 * x[0] - 0.7 * x[1] + u + 0.8 * e, x[0] + 0.3 * e];
        text.push_str(&format!("{},{u},{}\n", k as f64 * 0.02, y + offset));
    }
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn run(args: &[&str]) -> (i32, String, String) {
    let out = bin().args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `washout identify DATA --input u --output theta -o MODEL` with `extra` flags.
fn identify(data: &Path, model: &Path, extra: &[&str]) -> (i32, String, String) {
    let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
    let mut args = vec!["identify", d, "--input", "u", "--output", "theta", "-o", m];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn identifies_a_closed_loop_and_writes_model_report_plot() {
    let dir = tempfile::tempdir().unwrap();
    let data = closed_loop_csv(dir.path(), 6000, 0.18);
    let model = dir.path().join("m.json");
    let (code, out, err) = identify(&data, &model, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("canonical correlations") && out.contains("order: 2"),
        "{out}"
    );
    let m = ModelFile::from_json(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(m.system.dt(), Some(0.02));
    assert_eq!(m.system.nstates(), 2);
    assert!(m.k.is_some() && m.noise_cov.is_some());
    let nc = m.noise_cov.unwrap()[(0, 0)];
    assert!((nc - 0.25).abs() < 0.05, "innovation variance {nc} vs 0.25");
    let truth = washout_core::C64::new(0.75, (0.7f64 - 0.5625).sqrt());
    for p in m.system.poles().unwrap() {
        let d = (p - truth).norm().min((p - truth.conj()).norm());
        assert!(d < 0.03, "pole {p} vs {truth}");
    }
    // The report gives the regression's condition number (square-root form, and the squared
    // value normal equations would have) and the automatic past with rho(A - KC)^p < 0.02.
    let report = std::fs::read_to_string(dir.path().join("m.report.txt")).unwrap();
    assert!(out.contains(report.lines().next().unwrap()), "printed report = file");
    let number_after = |text: &str, key: &str| -> f64 {
        let rest = &text[text.find(key).unwrap_or_else(|| panic!("no `{key}` in {text}")) + key.len()..];
        let end = rest
            .find(|c: char| !(c.is_ascii_digit() || "+-.e".contains(c)))
            .unwrap_or(rest.len());
        rest[..end]
            .parse()
            .unwrap_or_else(|e| panic!("`{}` after `{key}`: {e}", &rest[..end]))
    };
    let kappa = number_after(&report, "regression data condition number ");
    let squared = number_after(&report, "(the normal equations would have ");
    assert!(kappa > 1.0 && kappa < 1e8, "condition number {kappa}");
    assert!((squared / (kappa * kappa) - 1.0).abs() < 0.01, "{squared} vs {kappa}^2");
    // How the window factor was computed: this well-conditioned loop takes the Gram route,
    // whose error bound the line states.
    let acc = report
        .lines()
        .find(|l| l.starts_with("accumulation: "))
        .expect("an accumulation line");
    assert!(acc.contains("Gram matrix of lagged products"), "{acc}");
    assert!(number_after(acc, "kappa^2 u g = ") <= 1e-8, "{acc}");
    // The past is chosen on held-out data among candidates that include the past of the
    // rho(A - KC)^p < 0.02 rule, which the line reports with its rho and rho^p.
    let past_line = report.lines().find(|l| l.starts_with("past: ")).expect("a past line");
    assert!(past_line.contains("the smallest held-out"), "{past_line}");
    let rule = &past_line[past_line.find("rule gives past ").expect("the rule's past")..];
    let rho = number_after(rule, "rho = ");
    let rho_p = number_after(rule, "rho^p = ");
    let rule_past = number_after(rule, "rule gives past ") as i32;
    assert!(
        rho_p < 0.02 && (rho.powi(rule_past) - rho_p).abs() < 0.01 * rho_p,
        "{past_line}"
    );
    let past = number_after(past_line, "past: past ") as usize;
    let tried = &past_line[past_line.find("best error: ").expect("the pasts tried")..];
    assert!(tried.contains(&format!(" {past}: ")), "{past_line}");
    // The true predictor A − KC = [0.7 −1.1; 0.7 −0.15] has eigenvalues 0.275 ± 0.768i
    // (|z| = 0.8155): the identified rho is close, and the true rho^p is below 0.02 too.
    assert!((rho - 0.8155).abs() < 0.03, "{past_line}");
    assert!(0.8155f64.powi(rule_past) < 0.02, "{past_line}");
    let svg = std::fs::read_to_string(dir.path().join("m.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("measured"));
    // Existing outputs are not replaced without --force.
    let (code, _, err) = identify(&data, &model, &[]);
    assert_eq!(code, 2);
    assert!(err.starts_with("error: ") && err.contains("--force"), "{err}");
    // CVA runs on the same data, with an explicit order and horizons.
    let (code, out, err) = identify(
        &data,
        &dir.path().join("cva.json"),
        &["--method", "cva", "--order", "2", "--past", "15", "--future", "10"],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("CVA"));
}

/// `--method moesp` and `--method cva` on open-loop data recover the plant poles
/// 0.75 ± 0.371i (the subspace estimates alone, `--refine none`); a future horizon too short
/// for the shift invariance is a usage error.
#[test]
fn open_loop_methods_recover_the_plant() {
    let dir = tempfile::tempdir().unwrap();
    let data = plant_csv(dir.path(), "open.csv", 4000, 3.0, 0.0);
    let truth = [
        washout_core::C64::new(0.75, 0.37081),
        washout_core::C64::new(0.75, -0.37081),
    ];
    for (method, name) in [("moesp", "PO-MOESP (open-loop)"), ("cva", "CVA (open-loop)")] {
        let model = dir.path().join(format!("{method}.json"));
        let (code, out, err) = identify(
            &data,
            &model,
            &[
                "--method",
                method,
                "--order",
                "2",
                "--refine",
                "none",
                "--no-feedthrough",
            ],
        );
        assert_eq!(code, 0, "{err}");
        assert!(out.contains(&format!("method: {name}")), "{out}");
        let mf = ModelFile::from_json(&std::fs::read_to_string(&model).unwrap()).unwrap();
        let poles = mf.system.poles().unwrap();
        let d = washout_core::linalg::pole_distance(&poles, &truth);
        assert!(d < 0.03, "{method}: poles {poles:?}");
    }
    let (code, _, err) = identify(
        &data,
        &dir.path().join("short.json"),
        &["--method", "moesp", "--order", "1", "--past", "5", "--future", "1"],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.starts_with("error: ") && err.contains("future horizon"), "{err}");
}

#[test]
fn bad_data_gives_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let write = |name: &str, text: &str| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let good = closed_loop_csv(d, 3000, 0.0);
    let mut bad = String::from("u,y\n");
    for k in 0..3000 {
        bad.push_str(&if k == 1499 {
            "1,abc\n".to_string()
        } else {
            format!("{},{}\n", (k as f64).sin(), (k as f64 * 0.7).cos())
        });
    }
    let good = good.to_str().unwrap();
    let out = d.join("o.json");
    let o = out.to_str().unwrap();
    let cases: Vec<(Vec<String>, i32, &str)> = vec![
        (
            vec![
                good.into(),
                "--input".into(),
                "v".into(),
                "--output".into(),
                "theta".into(),
            ],
            2,
            "no column `v`",
        ),
        (
            vec![
                write("bad.csv", &bad),
                "--input".into(),
                "u".into(),
                "--output".into(),
                "y".into(),
            ],
            2,
            "row 1501, column `y`: `abc`",
        ),
        (
            vec![
                write("short.csv", "u,y\n1,2\n3,4\n4,5\n5,1\n"),
                "--input".into(),
                "u".into(),
                "--output".into(),
                "y".into(),
            ],
            2,
            "needed",
        ),
        (
            vec![
                good.into(),
                "--input".into(),
                "u".into(),
                "--output".into(),
                "theta".into(),
                "--order".into(),
                "50".into(),
                "--past".into(),
                "10".into(),
                "--future".into(),
                "5".into(),
            ],
            2,
            "order 50 is not possible",
        ),
        (
            vec![
                good.into(),
                "--input".into(),
                "u".into(),
                "--output".into(),
                "theta".into(),
                "--past".into(),
                "5".into(),
                "--future".into(),
                "10".into(),
            ],
            2,
            "exceeds past horizon",
        ),
        (
            vec![
                d.join("missing.csv").to_str().unwrap().into(),
                "--input".into(),
                "u".into(),
                "--output".into(),
                "y".into(),
            ],
            2,
            "cannot open",
        ),
    ];
    for (mut args, code, needle) in cases {
        let mut full = vec!["identify".to_string()];
        full.append(&mut args);
        full.extend(["-o".to_string(), o.to_string()]);
        let refs: Vec<&str> = full.iter().map(|s| s.as_str()).collect();
        let (c, _, err) = run(&refs);
        assert_eq!(c, code, "{full:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.trim_end().lines().count() == 1,
            "{full:?}: {err}"
        );
        assert!(err.contains(needle), "{full:?}: expected `{needle}` in {err}");
        assert!(!out.exists(), "{full:?}: output written on error");
    }
    // A constant input.
    let mut text = String::from("u,y\n");
    for k in 0..2000 {
        text.push_str(&format!("1.5,{}\n", (k as f64 * 0.3).sin()));
    }
    let c = write("const.csv", &text);
    let (code, _, err) = run(&["identify", &c, "--input", "u", "--output", "y", "-o", o]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("`u` is constant"), "{err}");
    assert!(!out.exists());
}

/// `washout compare`, in this binary: tests/compare/mod.rs.
mod compare;
