//! Runs washout-core's Riccati designs, eigenvalues and pole placement on the cases of a JSON
//! file written by `bench/numerics_vs_scipy.py` and prints our results as JSON (compared with
//! scipy by that script).
//!
//! Input (file argument, or stdin when none): `{"cases": [case, …]}`, each case
//! `{"id": …, "kind": "lqr" | "kalman" | "eig" | "place", "domain": "c" | "d", "a": [[…]], …}` with
//! `b, q, r` (lqr), `c, qn, rn` (kalman), `b, poles: [[re, im], …]` (place).
//! Output: `{"results": [{"id", "ok", "error", "x", "gain", "f", "l", "residual", "eig",
//! "achieved"}, …]}`: for lqr `x` = X and `f` = F (A + B F stable); for kalman `x` = P and `l` = L
//! (A + L C stable); `residual` is the solver's own relative residual; `eig` the poles of
//! `StateSpace::poles`; for place `f` and the achieved poles.
//!
//! Run: `cargo run --release -p washout-core --example numerics_cases -- FILE`.

use nalgebra::DMatrix;
use serde_json::{json, Value};
use std::io::Read;
use washout_core::mateqn::{dkalman, dlqr, kalman, lqr};
use washout_core::place::{place, PlaceOptions};
use washout_core::{StateSpace, C64};

fn matrix(v: &Value) -> Result<DMatrix<f64>, String> {
    let rows = v.as_array().ok_or("matrix must be an array of rows")?;
    let data: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| {
            r.as_array()
                .ok_or("row must be an array")?
                .iter()
                .map(|x| x.as_f64().ok_or("entry must be a number"))
                .collect::<Result<Vec<f64>, _>>()
        })
        .collect::<Result<_, _>>()?;
    let ncols = data.first().map_or(0, Vec::len);
    if data.iter().any(|r| r.len() != ncols) {
        return Err("ragged matrix".into());
    }
    Ok(DMatrix::from_fn(data.len(), ncols, |i, j| data[i][j]))
}

fn field(case: &Value, key: &str) -> Result<DMatrix<f64>, String> {
    matrix(&case[key]).map_err(|e| format!("{key}: {e}"))
}

fn rows(m: &DMatrix<f64>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|i| Value::Array((0..m.ncols()).map(|j| json!(m[(i, j)])).collect()))
            .collect(),
    )
}

fn complex_list(p: &[C64]) -> Value {
    Value::Array(p.iter().map(|z| json!([z.re, z.im])).collect())
}

fn poles(v: &Value) -> Result<Vec<C64>, String> {
    v.as_array()
        .ok_or("poles must be an array")?
        .iter()
        .map(|p| {
            match p
                .as_array()
                .map(|a| (a.first().and_then(Value::as_f64), a.get(1).and_then(Value::as_f64)))
            {
                Some((Some(re), Some(im))) => Ok(C64::new(re, im)),
                _ => Err("pole must be [re, im]".to_string()),
            }
        })
        .collect()
}

fn run(case: &Value) -> Result<Value, String> {
    let kind = case["kind"].as_str().ok_or("kind")?;
    let discrete = case["domain"] == "d";
    let a = field(case, "a")?;
    match kind {
        "lqr" => {
            let (b, q, r) = (field(case, "b")?, field(case, "q")?, field(case, "r")?);
            let res = if discrete {
                dlqr(&a, &b, &q, &r, None)
            } else {
                lqr(&a, &b, &q, &r, None)
            };
            Ok(match res {
                Ok(d) => json!({"ok": true, "x": rows(&d.riccati.x), "gain": rows(&d.riccati.gain),
                    "f": rows(&d.f), "residual": d.riccati.residual_norm}),
                Err(e) => json!({"ok": false, "error": e.to_string()}),
            })
        }
        "kalman" => {
            let (c, qn, rn) = (field(case, "c")?, field(case, "qn")?, field(case, "rn")?);
            let res = if discrete {
                dkalman(&a, &c, &qn, &rn, None)
            } else {
                kalman(&a, &c, &qn, &rn, None)
            };
            Ok(match res {
                Ok(k) => json!({"ok": true, "x": rows(&k.p), "gain": rows(&k.riccati.gain),
                    "l": rows(&k.l), "residual": k.riccati.residual_norm}),
                Err(e) => json!({"ok": false, "error": e.to_string()}),
            })
        }
        "eig" => {
            let n = a.nrows();
            let sys = if discrete {
                StateSpace::discrete(a, DMatrix::zeros(n, 0), DMatrix::zeros(0, n), DMatrix::zeros(0, 0), 1.0)
            } else {
                StateSpace::continuous(a, DMatrix::zeros(n, 0), DMatrix::zeros(0, n), DMatrix::zeros(0, 0))
            }
            .map_err(|e| e.to_string())?;
            Ok(match sys.poles() {
                Ok(p) => json!({"ok": true, "eig": complex_list(&p)}),
                Err(e) => json!({"ok": false, "error": e.to_string()}),
            })
        }
        "place" => {
            let b = field(case, "b")?;
            let p = poles(&case["poles"])?;
            Ok(match place(&a, &b, &p, &PlaceOptions::default()) {
                Ok(pl) => json!({"ok": true, "f": rows(&pl.gain), "achieved": complex_list(&pl.achieved)}),
                Err(e) => json!({"ok": false, "error": e.to_string()}),
            })
        }
        other => Err(format!("unknown kind {other}")),
    }
}

fn main() -> Result<(), String> {
    let mut text = String::new();
    match std::env::args().nth(1) {
        Some(path) => text = std::fs::read_to_string(&path).map_err(|e| format!("{path}: {e}"))?,
        None => {
            std::io::stdin().read_to_string(&mut text).map_err(|e| e.to_string())?;
        }
    }
    let doc: Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let cases = doc["cases"].as_array().ok_or("no cases")?;
    let mut out = Vec::with_capacity(cases.len());
    for case in cases {
        let mut v = run(case).unwrap_or_else(|e| json!({"ok": false, "error": format!("bad case: {e}")}));
        v["id"] = case["id"].clone();
        out.push(v);
    }
    println!("{}", json!({ "results": out }));
    Ok(())
}
