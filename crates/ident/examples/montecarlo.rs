//! Monte Carlo of closed-loop identification accuracy: SSARX, SSARX refined by prediction-error
//! minimization (`SSARX+PEM`, [`washout_ident::pem`], K free) and the open-loop CVA on the
//! same closed-loop data, for three cases (see `src/benchmarks.rs`): Verhaegen's (1993)
//! closed-loop example, a lightly damped MIMO plant under static output feedback, and a
//! manual-control-like plant under a washout controller.
//!
//! ```text
//! cargo run --release -p washout-ident --example montecarlo -- [RUNS] [--csv PATH] [--seed S]
//!     [--horizons P1:F1,P2:F2,P3:F3] [--cases verhaegen,mimo,washout] [--long FACTOR]
//! ```
//! RUNS (default 50) Monte Carlo runs per case; run k of case c uses its own
//! `ChaCha8Rng::seed_from_u64(S + 1_000_000·c + k)` stream (S default 2024). With `--long F`
//! (default 10; 0 or 1 turns it off) every case is repeated with F times the data (key
//! `<case>-N<samples>`, seeds S + 1_000_000·c + 500_000 + k): a bias that is a finite-sample
//! effect shrinks like 1/N there, an asymptotic (feedback) bias does not. Writes one
//! markdown table to stdout (and CSV to PATH): per case, method and true pole (conjugates
//! omitted), the mean and standard deviation of the matched estimates, the bias, the bias in
//! units of the Monte Carlo standard error std/√runs, and the RMS pole error.

use washout_ident::benchmarks;

use benchmarks::{Case, Estimator};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use washout_ident::subspace::Method;

/// Standard normal numbers by Box–Muller from one ChaCha8 stream.
struct Normal {
    rng: ChaCha8Rng,
    spare: Option<f64>,
}

impl Normal {
    fn new(seed: u64) -> Self {
        Normal {
            rng: ChaCha8Rng::seed_from_u64(seed),
            spare: None,
        }
    }
    fn sample(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let u1 = 1.0 - self.rng.random::<f64>(); // (0, 1]
        let u2: f64 = self.rng.random();
        let rad = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare = Some(rad * s);
        rad * c
    }
}

struct Args {
    runs: usize,
    csv: Option<String>,
    seed: u64,
    horizons: [(usize, usize); 3],
    cases: Vec<String>,
    long: usize,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        runs: 50,
        csv: None,
        seed: 2024,
        horizons: benchmarks::DEFAULT_HORIZONS,
        cases: vec!["verhaegen".into(), "mimo".into(), "washout".into()],
        long: 10,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match arg.as_str() {
            "--runs" => a.runs = value("--runs")?.parse().map_err(|e| format!("--runs: {e}"))?,
            "--csv" => a.csv = Some(value("--csv")?),
            "--long" => a.long = value("--long")?.parse().map_err(|e| format!("--long: {e}"))?,
            "--seed" => a.seed = value("--seed")?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--cases" => a.cases = value("--cases")?.split(',').map(|s| s.trim().to_string()).collect(),
            "--horizons" => {
                let v = value("--horizons")?;
                let parts: Vec<&str> = v.split(',').collect();
                if parts.len() != 3 {
                    return Err("--horizons needs three past:future pairs".into());
                }
                for (i, p) in parts.iter().enumerate() {
                    let (pp, ff) = p.split_once(':').ok_or("--horizons: pairs are past:future")?;
                    a.horizons[i] = (
                        pp.parse().map_err(|e| format!("--horizons: {e}"))?,
                        ff.parse().map_err(|e| format!("--horizons: {e}"))?,
                    );
                }
            }
            "-h" | "--help" => {
                println!("usage: montecarlo [RUNS] [--runs N] [--csv PATH] [--seed S] [--horizons P1:F1,P2:F2,P3:F3] [--cases verhaegen,mimo,washout] [--long FACTOR]");
                std::process::exit(0);
            }
            s if !s.starts_with('-') => a.runs = s.parse().map_err(|e| format!("RUNS: {e}"))?,
            s => return Err(format!("unknown option {s}")),
        }
    }
    if a.runs < 2 {
        return Err("at least 2 runs are needed for a standard deviation".into());
    }
    Ok(a)
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let cases = match benchmarks::all_cases_with(&args.horizons) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: building the cases: {e}");
            std::process::exit(1);
        }
    };
    let ssarx = |c: &Case, u: &DMatrix<f64>, y: &DMatrix<f64>| benchmarks::estimate_poles(Method::Ssarx, c, u, y);
    let cva = |c: &Case, u: &DMatrix<f64>, y: &DMatrix<f64>| benchmarks::estimate_poles(Method::Cva, c, u, y);
    let refined = |c: &Case, u: &DMatrix<f64>, y: &DMatrix<f64>| benchmarks::estimate_refined_poles(c, u, y);
    let estimators: [Estimator<'_>; 3] = [("SSARX", &ssarx), ("SSARX+PEM", &refined), ("CVA", &cva)];

    let start = Instant::now();
    let mut md = vec![benchmarks::markdown_header()];
    let mut csv = vec![benchmarks::CSV_HEADER.to_string()];
    let mut notes = Vec::new();
    let mut summary = Vec::new();
    let mut jobs: Vec<(Case, u64)> = Vec::new();
    for (ci, case) in cases.iter().enumerate() {
        if !args.cases.contains(&case.key) {
            continue;
        }
        let base = args.seed + 1_000_000 * ci as u64;
        jobs.push((case.clone(), base));
        if args.long > 1 {
            jobs.push((case.with_samples(case.samples * args.long), base + 500_000));
        }
    }
    for (case, base) in &jobs {
        let (case, base) = (case, *base);
        let t0 = Instant::now();
        let results = match benchmarks::monte_carlo(
            case,
            args.runs,
            |run| {
                let mut n = Normal::new(base + run as u64);
                move || n.sample()
            },
            &estimators,
        ) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("error: case {}: {e}", case.key);
                std::process::exit(1);
            }
        };
        let secs = t0.elapsed().as_secs_f64();
        eprintln!("case {} done in {secs:.1} s", case.key);
        md.extend(benchmarks::markdown_rows(case, &results, args.runs));
        csv.extend(benchmarks::csv_rows(case, &results, args.runs));
        notes.push(format!(
            "- **{}** ({}; seeds {}..{}; {:.1} s)",
            case.title,
            case.key,
            base,
            base + args.runs as u64 - 1,
            secs
        ));
        for n in &case.notes {
            notes.push(format!("  - {n}"));
        }
        for r in &results {
            summary.push(format!(
                "| {} | {} | {}/{} | {:.2e} | {:.2e} | {:.1} |",
                case.key,
                r.method,
                r.runs.len(),
                args.runs,
                r.mean_abs_bias(),
                r.mean_rms(),
                r.max_bias_over_se()
            ));
            for (run, e) in r.failures.iter().take(3) {
                notes.push(format!("  - {} failed on run {run}: {e}", r.method));
            }
        }
    }
    let total = start.elapsed().as_secs_f64();
    println!("# Closed-loop identification Monte Carlo: SSARX, SSARX+PEM and open-loop CVA on the same data\n");
    println!("{} runs per case, order and horizons as listed (past p = ARX order, future f), D = 0 known; total {total:.1} s.\n", args.runs);
    for n in &notes {
        println!("{n}");
    }
    println!("\nPer case and method: mean |bias| over poles, mean RMS pole error over poles, largest bias/SE.\n");
    println!("| case | method | runs | mean abs bias | mean RMS error | max bias/SE |\n|---|---|---|---|---|---|");
    for s in &summary {
        println!("{s}");
    }
    println!("\nPer true pole (conjugates omitted): mean and std of the matched estimates, bias = mean - truth, bias/SE = |bias| / (std/sqrt(runs)) (per part, combined), RMS error = sqrt(mean |estimate - truth|^2).\n");
    for row in &md {
        println!("{row}");
    }
    if let Some(path) = &args.csv {
        let text = csv.join("\n") + "\n";
        let tmp = format!("{path}.tmp");
        if let Err(e) = std::fs::write(&tmp, text).and_then(|_| std::fs::rename(&tmp, path)) {
            eprintln!("error: writing {path}: {e}");
            std::process::exit(1);
        }
        eprintln!("wrote {path}");
    }
}
