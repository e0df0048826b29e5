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

/// `washout compare`: identify/compare.rs.
mod compare;

/// Runs `washout ARGS` and checks a refusal: exit 2, one line `error: …` containing `needle`,
/// within `limit` (sizes are checked before anything is allocated or read), no output file.
fn refused(args: &[&str], needle: &str, limit: std::time::Duration, out: &Path) {
    let start = std::time::Instant::now();
    let (code, _, err) = run(args);
    let took = start.elapsed();
    assert_eq!(code, 2, "{args:?}: {err}");
    assert!(
        err.starts_with("error: ") && err.trim_end().lines().count() == 1,
        "{args:?}: {err}"
    );
    assert!(err.contains(needle), "{args:?}: expected `{needle}` in {err}");
    assert!(!err.contains("panick"), "{args:?}: {err}");
    assert!(took < limit, "{args:?}: {took:?}");
    assert!(!out.exists(), "{args:?}: output written on error");
}

/// Numbers too large for the data or for memory are refused at once (before the data are
/// accumulated, with checked arithmetic), and every count, horizon, order, sampling time and
/// threshold flag refuses 0, negative numbers, NaN and infinities with one line naming it.
#[test]
fn settings_out_of_range_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let data = plant_csv(dir.path(), "base.csv", 3000, 0.0, 0.4);
    let (d, o) = (data.to_str().unwrap(), dir.path().join("m.json"));
    let os = o.to_str().unwrap();
    let quick = std::time::Duration::from_secs(2);
    let base = ["identify", d, "--input", "u", "--output", "theta", "-o", os];
    let cases: &[(&[&str], &str)] = &[
        (&["--past", "1000000000"], "past 1000000000"),
        (
            &["--past", "4611686018427387904", "--future", "4611686018427387904"],
            "beyond the range of integers",
        ),
        (
            &["--past", "18446744073709551615", "--future", "18446744073709551615"],
            "beyond the range of integers",
        ),
        (&["--past", "20000"], "past 20000"),
        (&["--future", "100000"], "future 100000"),
        (&["--order", "1000000000"], "the order is 1000000000"),
        (&["--max-order", "18446744073709551615"], "the largest order"),
        (&["--past", "900", "--future", "10"], "too few samples"),
        (&["--lags", "0"], "--lags"),
        (&["--lags", "1000000000"], "residual lags"),
        (&["--order", "0"], "--order"),
        (&["--past", "0"], "--past"),
        (&["--future", "0"], "--future"),
        (&["--max-order", "0"], "--max-order"),
        (&["--past", "-1"], "-1"),
        (&["--past", "1.5"], "--past"),
        (&["--past", "99999999999999999999999"], "--past"),
        (&["--dt", "0"], "--dt"),
        (&["--dt", "-1"], "-1"),
        (&["--dt=-1"], "--dt"),
        (&["--dt", "NaN"], "--dt"),
        (&["--dt", "inf"], "--dt"),
        (&["--holdout", "0"], "--holdout"),
        (&["--holdout", "1"], "--holdout"),
        (&["--holdout", "nan"], "--holdout"),
        (&["--ridge", "NaN"], "--ridge"),
        (&["--ridge=-1"], "--ridge"),
        (&["--ridge", "inf"], "--ridge"),
        (&["--validate", d, "--horizon", "0"], "--horizon"),
        (
            &["--validate", d, "--horizon", "1000000000"],
            "--horizon: the prediction horizon is 1000000000",
        ),
    ];
    for (extra, needle) in cases {
        let mut args: Vec<&str> = base.to_vec();
        args.extend_from_slice(extra);
        refused(&args, needle, quick, &o);
    }
}

/// Data files that cannot be a CSV table are refused with one line, before they are opened
/// when their metadata tells (a FIFO without a writer would block an open): a directory, a
/// FIFO, /dev/zero, a file of one endless line, an empty file, a header without rows,
/// duplicate selected names, a name selected twice, missing columns, NaN cells, ragged rows.
#[test]
fn data_files_that_cannot_be_read_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = d.join("m.json");
    let os = o.to_str().unwrap();
    let write = |name: &str, text: &[u8]| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let fifo = d.join("fifo.csv");
    let have_fifo = Command::new("mkfifo").arg(&fifo).status().is_ok_and(|s| s.success());
    let folder = d.join("folder.csv");
    std::fs::create_dir(&folder).unwrap();
    let mut rows = String::from("t,u,y\n");
    for k in 0..400 {
        rows.push_str(&format!("{k},{},{}\n", (k as f64 * 0.7).sin(), (k as f64 * 0.3).cos()));
    }
    let with_nan: Vec<String> = rows
        .lines()
        .map(|l| {
            if l.starts_with("51,") {
                "51,NaN,0.5".to_string()
            } else {
                l.to_string()
            }
        })
        .collect();
    let nan = write("nan.csv", (with_nan.join("\n") + "\n").as_bytes());
    let mut cases: Vec<(String, Vec<&str>, &str)> = vec![
        (folder.to_str().unwrap().into(), vec![], "not a regular file (a folder)"),
        ("/dev/zero".into(), vec![], "not a regular file (a device)"),
        (
            write("endless.csv", &vec![b'1'; 3 << 20]),
            vec![],
            "row 1 is longer than 1048576 bytes",
        ),
        (
            write(
                "endless_row.csv",
                &[b"t,u,y\n0,1,2\n".as_slice(), &vec![b'3'; 3 << 20]].concat(),
            ),
            vec![],
            "row 3 is longer than",
        ),
        (write("empty.csv", b""), vec![], "empty or has no header"),
        (write("header.csv", b"t,u,y\n"), vec![], "too few samples: 0 given"),
        (
            write("dup.csv", b"t,u,y,y\n0,1,2,3\n"),
            vec![],
            "column `y` appears twice in the header (columns 3 and 4)",
        ),
        (
            write("dupt.csv", b"t,u,y,t\n0,1,2,0\n"),
            vec![],
            "column `t` appears twice",
        ),
        (
            write("cols.csv", rows.as_bytes()),
            vec!["--input", "y"],
            "column `y` is selected twice",
        ),
        (write("missing.csv", b"t,v,y\n0,1,2\n"), vec![], "no column `u`"),
        (nan, vec![], "row 53, column `u`: `NaN` is not finite"),
        (
            write("ragged.csv", rows.replacen("\n51,", "\n51,1,", 1).as_bytes()),
            vec![],
            "row 53: 4 fields, the header has 3",
        ),
    ];
    if have_fifo {
        cases.push((fifo.to_str().unwrap().into(), vec![], "not a regular file (a FIFO)"));
    }
    for (file, extra, needle) in &cases {
        let mut args = vec!["identify", file.as_str(), "--input", "u", "--output", "y", "-o", os];
        args.extend_from_slice(extra);
        refused(&args, needle, std::time::Duration::from_secs(10), &o);
        // The same files for `washout compare` and `identify --validate`.
        if extra.is_empty() {
            let good = plant_csv(d, "good.csv", 2000, 0.0, 0.4);
            let text = std::fs::read_to_string(&good).unwrap().replacen("theta", "y", 1);
            std::fs::write(&good, text).unwrap();
            let g = good.to_str().unwrap();
            let args = [
                "identify",
                g,
                "--input",
                "u",
                "--output",
                "y",
                "-o",
                os,
                "--validate",
                file.as_str(),
            ];
            refused(
                &args,
                needle.split(':').next().unwrap(),
                std::time::Duration::from_secs(20),
                &o,
            );
        }
    }
}

/// Data in units of 1e160 or 1e-300 (squares beyond the range of doubles) are identified as
/// the same data in their own units: the same order and poles (to 1e-9), the model in the
/// data's units, and `noise_cov` left out with a warning when it cannot be written (1e320).
/// The reference is the identification of the unscaled file.
#[test]
fn scaled_data_give_the_same_model() {
    let dir = tempfile::tempdir().unwrap();
    let base = plant_csv(dir.path(), "base.csv", 3000, 0.5, 0.4);
    let text = std::fs::read_to_string(&base).unwrap();
    let scaled = |f: f64, name: &str| {
        let mut out = String::from("t,u,theta\n");
        for line in text.lines().skip(1) {
            let v: Vec<f64> = line.split(',').map(|c| c.parse().unwrap()).collect();
            out.push_str(&format!("{},{:e},{:e}\n", v[0], v[1] * f, v[2] * f));
        }
        let p = dir.path().join(name);
        std::fs::write(&p, out).unwrap();
        p
    };
    let model_of = |data: &Path, name: &str| {
        let m = dir.path().join(name);
        let (code, out, err) = identify(data, &m, &[]);
        assert_eq!(code, 0, "{}: {err}", data.display());
        let file = ModelFile::from_json(&std::fs::read_to_string(&m).unwrap()).unwrap();
        let order = out.lines().find(|l| l.starts_with("order: ")).unwrap().to_string();
        (file, order, err)
    };
    let (m0, order0, err0) = model_of(&base, "m0.json");
    assert!(m0.noise_cov.is_some() && err0.is_empty(), "{err0}");
    let mut poles0 = m0.system.poles().unwrap();
    poles0.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    for (f, name) in [(1e160, "big.csv"), (1e-300, "tiny.csv")] {
        let (m, order, err) = model_of(&scaled(f, name), &format!("{name}.json"));
        assert_eq!(order, order0, "x{f:e}");
        let mut poles = m.system.poles().unwrap();
        poles.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        for (p, q) in poles.iter().zip(&poles0) {
            assert!((p - q).norm() < 1e-9 * q.norm(), "x{f:e}: pole {p} vs {q}");
        }
        // The same transfer function (u and y scaled alike): C B and D unchanged.
        let g = |m: &ModelFile| (m.system.c() * m.system.b())[(0, 0)];
        assert!(
            (g(&m) - g(&m0)).abs() < 1e-8 * g(&m0).abs(),
            "x{f:e}: CB {} vs {}",
            g(&m),
            g(&m0)
        );
        // 0.25 f² is beyond doubles for both: left out, with one warning line.
        assert!(m.noise_cov.is_none() && m.k.is_some(), "x{f:e}");
        assert!(
            err.starts_with("warning: ") && err.lines().count() == 1,
            "x{f:e}: {err}"
        );
    }
}

/// Column lists: `--input a,b` is `--input a --input b` (the same model file), and a model
/// without `--input` says loudly that it is a time-series model.
#[test]
fn column_lists_and_a_missing_input() {
    let dir = tempfile::tempdir().unwrap();
    // The closed-loop record with a second, white input column w (splitmix64 of the row number).
    let base = std::fs::read_to_string(closed_loop_csv(dir.path(), 3000, 0.0)).unwrap();
    let mut text = String::new();
    for (k, line) in base.lines().enumerate() {
        // splitmix64 of the row number: white, reproducible.
        let mut z = (k as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        let w = ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        text.push_str(&if k == 0 {
            format!("{line},w\n")
        } else {
            format!("{line},{w}\n")
        });
    }
    let data = dir.path().join("two_inputs.csv");
    std::fs::write(&data, text).unwrap();
    let d = data.to_str().unwrap();
    let (m1, m2, m3) = (
        dir.path().join("m1.json"),
        dir.path().join("m2.json"),
        dir.path().join("m3.json"),
    );
    let common = ["--output", "theta", "--order", "2", "--refine", "none"];
    let mut a = vec!["identify", d, "--input", "u,w", "-o", m1.to_str().unwrap()];
    a.extend(common);
    let mut b = vec![
        "identify",
        d,
        "--input",
        "u",
        "--input",
        "w",
        "-o",
        m2.to_str().unwrap(),
    ];
    b.extend(common);
    let ((ca, _, ea), (cb, _, eb)) = (run(&a), run(&b));
    assert_eq!((ca, cb), (0, 0), "{ea}\n{eb}");
    let (fa, fb) = (std::fs::read(&m1).unwrap(), std::fs::read(&m2).unwrap());
    assert_eq!(fa, fb, "the comma list and the repeated flag give different models");
    let model = ModelFile::from_json(std::str::from_utf8(&fa).unwrap()).unwrap();
    assert_eq!(model.system.ninputs(), 2);
    assert!(!ea.contains("no --input"), "{ea}");
    let mut c = vec!["identify", d, "-o", m3.to_str().unwrap()];
    c.extend(common);
    let (cc, _, ec) = run(&c);
    assert_eq!(cc, 0, "{ec}");
    assert!(
        ec.contains("warning: no --input given: this is a time-series model"),
        "{ec}"
    );
}
