//! `washout experiment [--runs N] [--seed S] [--out DIR]`: Section IV.B/V in simulation.
//!
//! Writes `DIR/metrics.json` (every run, every phase; and medians with quartiles), the traces
//! of run 0 as CSV (`trace_<phase>.csv`), and the Fig. 5-style time responses of run 0
//! (`fig5.png`, `fig5.svg`); prints a summary table. Files in DIR are replaced (each is
//! listed as it is written).

use crate::fail::Failure;
use crate::files;
use clap::Args;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::PathBuf;
use washout_sim::experiment::{monte_carlo, ExperimentConfig, Phase, RunOutcome};

#[derive(Args)]
pub struct ExperimentArgs {
    /// Number of Monte Carlo runs (seeds and operator scatter), run in parallel.
    #[arg(long, default_value_t = 20)]
    pub runs: usize,
    /// Base seed; run i uses streams derived from (seed, i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Operator parameters (JSON; any subset of the fields of docs/operator.md, e.g.
    /// `{"delay": 0.2, "k_phi": 5.0}`; the others keep their defaults).
    #[arg(long, value_name = "FILE.json")]
    pub operator: Option<PathBuf>,
    /// Relative scatter of the operator's gains per run.
    #[arg(long, default_value_t = 0.1)]
    pub scatter: f64,
}

const PHASES: [&str; 9] = [
    "manual",
    "initial",
    "tuned",
    "conventional",
    "washout_filter",
    "delayed_feedback",
    "manual_drift",
    "tuned_drift",
    "conventional_drift",
];

/// A summarized quantity of a phase.
type Metric = fn(&Phase) -> f64;

fn phase_json(p: &Phase) -> Value {
    let m = &p.metrics;
    json!({
        "rms_theta_dev": m.rms_theta_dev, "std_v": m.std_v, "mean_u_last30": m.mean_u_last30,
        "mean_v_shift": p.mean_v_shift, "dominant_freq_hz": m.dominant_freq_hz,
        "damping": if m.damping.is_finite() { json!(m.damping) } else { Value::Null },
        "fell": m.fell, "fell_with_support": m.fell_with_support, "max_abs_x": m.max_abs_x, "interventions": m.interventions,
        "k1_residual": p.k1_residual, "slowest_pole_distance": p.slowest_pole_distance,
    })
}

fn quartiles(mut v: Vec<f64>) -> Option<(f64, f64, f64)> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let q = |f: f64| {
        let pos = f * (v.len() - 1) as f64;
        let (i, t) = (pos.floor() as usize, pos - pos.floor());
        v[i] + t * (v[(i + 1).min(v.len() - 1)] - v[i])
    };
    Some((q(0.25), q(0.5), q(0.75)))
}

fn values(runs: &[RunOutcome], phase: &str, f: impl Fn(&Phase) -> f64) -> Vec<f64> {
    runs.iter()
        .filter_map(|r| r.phases.iter().find(|p| p.name == phase))
        .map(f)
        .collect()
}

/// Runs that reached a phase, and how many of them fell (with support on) or needed the
/// supervisor.
struct Counts {
    runs: usize,
    fell: usize,
    fell_with_support: usize,
    interventions: usize,
}

fn counts(runs: &[RunOutcome], phase: &str) -> Counts {
    let ps: Vec<&Phase> = runs
        .iter()
        .filter_map(|r| r.phases.iter().find(|p| p.name == phase))
        .collect();
    Counts {
        runs: ps.len(),
        fell: ps.iter().filter(|p| p.metrics.fell).count(),
        fell_with_support: ps.iter().filter(|p| p.metrics.fell_with_support).count(),
        interventions: ps.iter().map(|p| p.metrics.interventions).sum(),
    }
}

pub fn run(args: ExperimentArgs) -> Result<(), Failure> {
    if args.runs == 0 {
        return Err(Failure::input("--runs must be at least 1"));
    }
    if !(0.0..1.0).contains(&args.scatter) {
        return Err(Failure::input(format!(
            "--scatter must be in [0, 1), got {}",
            args.scatter
        )));
    }
    let operator = match &args.operator {
        None => Default::default(),
        Some(p) => {
            let text =
                std::fs::read_to_string(p).map_err(|e| Failure::input(format!("cannot read {}: {e}", p.display())))?;
            serde_json::from_str(&text).map_err(|e| Failure::input(format!("{}: {e}", p.display())))?
        }
    };
    let cfg = ExperimentConfig {
        seed: args.seed,
        scatter: args.scatter,
        operator,
        ..Default::default()
    };
    let bar = indicatif::ProgressBar::new(args.runs as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let t0 = std::time::Instant::now();
    let runs = monte_carlo(&cfg, args.runs, &|| bar.inc(1));
    bar.finish_and_clear();
    let elapsed = t0.elapsed().as_secs_f64();

    // metrics.json
    let per_run: Vec<Value> = runs
        .iter()
        .map(|r| {
            let mut o = serde_json::Map::new();
            o.insert("index".into(), json!(r.index));
            for p in &r.phases {
                o.insert(p.name.into(), phase_json(p));
            }
            o.insert("notes".into(), json!(r.notes));
            Value::Object(o)
        })
        .collect();
    let metric_fns: [(&str, Metric); 6] = [
        ("rms_theta_dev", |p| p.metrics.rms_theta_dev),
        ("std_v", |p| p.metrics.std_v),
        ("abs_mean_u_last30", |p| p.metrics.mean_u_last30.abs()),
        ("abs_mean_v_shift", |p| p.mean_v_shift.abs()),
        ("dominant_freq_hz", |p| p.metrics.dominant_freq_hz),
        ("damping", |p| p.metrics.damping),
    ];
    let mut summary = serde_json::Map::new();
    for ph in PHASES {
        let mut o = serde_json::Map::new();
        for (name, f) in metric_fns {
            if let Some((q1, med, q3)) = quartiles(values(&runs, ph, f)) {
                o.insert(name.into(), json!({"q1": q1, "median": med, "q3": q3}));
            }
        }
        let c = counts(&runs, ph);
        o.insert("runs".into(), json!(c.runs));
        o.insert("fell".into(), json!(c.fell));
        o.insert("fell_with_support".into(), json!(c.fell_with_support));
        o.insert("interventions".into(), json!(c.interventions));
        summary.insert(ph.into(), Value::Object(o));
    }
    let doc = json!({
        "config": {"runs": args.runs, "seed": args.seed, "duration_s": cfg.duration, "ident_duration_s": cfg.ident_duration,
                   "excitation_n": cfg.excitation, "order": cfg.order, "past": cfg.past, "future": cfg.future, "scatter": cfg.scatter, "keep": cfg.keep, "operator": serde_json::to_value(cfg.operator).unwrap_or(Value::Null)},
        "summary": summary, "runs": per_run, "elapsed_s": elapsed,
    });
    let out = &args.out;
    let mut written = Vec::new();
    let json_path = out.join("metrics.json");
    files::write_atomic(&json_path, &serde_json::to_string_pretty(&doc).unwrap_or_default())?;
    written.push(json_path);
    // Traces and the figure of run 0.
    if let Some(r0) = runs.first() {
        for p in &r0.phases {
            let tr = &p.result.trace;
            let mut s = String::from("t,theta,x,v,u,alpha,gain\n");
            for k in 0..tr.t.len() {
                let _ = writeln!(
                    s,
                    "{:.2},{},{},{},{},{},{}",
                    tr.t[k], tr.theta[k], tr.x[k], tr.v[k], tr.u[k], tr.alpha[k], tr.gain[k]
                );
            }
            let path = out.join(format!("trace_{}.csv", p.name));
            files::write_atomic(&path, &s)?;
            written.push(path);
        }
        let series = |f: &dyn Fn(&washout_sim::sampled::Trace, usize) -> f64| -> Vec<washout_plot::Series> {
            r0.phases
                .iter()
                .filter(|p| p.name != "conventional")
                .map(|p| washout_plot::Series {
                    label: p.name.to_string(),
                    x: p.result.trace.t.clone(),
                    y: (0..p.result.trace.t.len()).map(|k| f(&p.result.trace, k)).collect(),
                })
                .collect()
        };
        let panels = vec![
            washout_plot::Panel {
                title: "pendulum angle θ − α".into(),
                ylabel: "rad".into(),
                series: series(&|t, k| t.theta[k] - t.alpha[k]),
            },
            washout_plot::Panel {
                title: "operator's input v".into(),
                ylabel: "N".into(),
                series: series(&|t, k| t.v[k]),
            },
            washout_plot::Panel {
                title: "support input u".into(),
                ylabel: "N".into(),
                series: series(&|t, k| t.u[k]),
            },
        ];
        // Spectra of θ − α and v (Welch), and the pole maps of the models and controllers.
        let freqs: Vec<f64> = (0..=300).map(|i| 0.05 + i as f64 * 0.01).collect();
        let spectrum = |f: &dyn Fn(&washout_sim::sampled::Trace, usize) -> f64| -> Vec<washout_plot::Series> {
            r0.phases
                .iter()
                .filter(|p| ["manual", "initial", "tuned"].contains(&p.name))
                .map(|p| {
                    let tr = &p.result.trace;
                    let k0 = 500.min(tr.t.len());
                    let x: Vec<f64> = (k0..tr.t.len()).map(|k| f(tr, k)).collect();
                    let psd = washout_sim::metrics::welch(&x, 0.02, 1024, &freqs);
                    let y = psd.iter().map(|v| v.max(1e-300).log10()).collect();
                    washout_plot::Series {
                        label: p.name.to_string(),
                        x: freqs.clone(),
                        y,
                    }
                })
                .collect()
        };
        let spectra = vec![
            washout_plot::Panel {
                title: "spectrum of θ − α (after 10 s)".into(),
                ylabel: "log10 power".into(),
                series: spectrum(&|t, k| t.theta[k] - t.alpha[k]),
            },
            washout_plot::Panel {
                title: "spectrum of v".into(),
                ylabel: "log10 power".into(),
                series: spectrum(&|t, k| t.v[k]),
            },
        ];
        let pole_sets: Vec<washout_plot::PoleSet> = r0
            .models
            .iter()
            .map(|(label, ps)| washout_plot::PoleSet {
                label: label.clone(),
                poles: ps.iter().map(|z| (z.re, z.im)).collect(),
            })
            .collect();
        let plot_err = |e: washout_plot::PlotError| Failure {
            message: e.to_string(),
            code: 1,
        };
        for ext in ["png", "svg"] {
            let path = out.join(format!("spectra.{ext}"));
            washout_plot::time_panels(&path, "spectra (run 0)", "frequency (Hz)", &spectra).map_err(plot_err)?;
            written.push(path);
            if !pole_sets.is_empty() {
                let path = out.join(format!("poles.{ext}"));
                washout_plot::pole_map(
                    &path,
                    "poles of the identified models and controllers (run 0)",
                    &pole_sets,
                    true,
                )
                .map_err(plot_err)?;
                written.push(path);
            }
        }
        for ext in ["png", "svg"] {
            let path = out.join(format!("fig5.{ext}"));
            washout_plot::time_panels(
                &path,
                "manual control only / initial / tuned washout controller (run 0)",
                "time (s)",
                &panels,
            )
            .map_err(|e| Failure {
                message: e.to_string(),
                code: 1,
            })?;
            written.push(path);
        }
    }
    // Summary table.
    println!(
        "{} runs in {elapsed:.1} s (seed {}); medians [quartiles]",
        args.runs, args.seed
    );
    println!(
        "{:<19} {:>26} {:>26} {:>22} {:>22} {:>5} {:>6} {:>5}",
        "phase", "RMS(θ−α) rad", "std(v) N", "|mean u| last 30 s N", "|mean v shift| N", "fell", "w/supp", "supv"
    );
    let fmt = |q: Option<(f64, f64, f64)>| q.map_or("-".to_string(), |(a, m, b)| format!("{m:.4} [{a:.4}, {b:.4}]"));
    let fmt_small =
        |q: Option<(f64, f64, f64)>| q.map_or("-".to_string(), |(a, m, b)| format!("{m:.1e} [{a:.0e}, {b:.0e}]"));
    for ph in PHASES {
        let c = counts(&runs, ph);
        if c.runs == 0 {
            continue;
        }
        println!(
            "{:<19} {:>26} {:>26} {:>22} {:>22} {:>5} {:>6} {:>5}",
            ph,
            fmt(quartiles(values(&runs, ph, |p| p.metrics.rms_theta_dev))),
            fmt(quartiles(values(&runs, ph, |p| p.metrics.std_v))),
            fmt_small(quartiles(values(&runs, ph, |p| p.metrics.mean_u_last30.abs()))),
            fmt_small(quartiles(values(&runs, ph, |p| p.mean_v_shift.abs()))),
            c.fell,
            c.fell_with_support,
            c.interventions,
        );
    }
    let notes: usize = runs.iter().map(|r| r.notes.len()).sum();
    if notes > 0 {
        println!("{notes} notes (weakened or skipped designs) in metrics.json");
    }
    for w in written {
        println!("wrote {}", w.display());
    }
    Ok(())
}
