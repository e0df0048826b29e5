//! `washout experiment [--runs N] [--seed S] [--out DIR]`: Section IV.B/V in simulation.
//!
//! Writes `DIR/metrics.json` (every run, every phase; and medians with quartiles), the traces
//! of run 0 as CSV (`trace_<phase>.csv`), and the Fig. 5-style time responses of run 0
//! (`fig5.png`, `fig5.svg`); prints a summary table. A folder that is not empty is written
//! into only with `--force`; all files appear together at the end or none does
//! ([`files::Outputs`]). Runs are streamed: each run's record goes to an anonymous scratch
//! file as its batch completes, and only run 0 keeps its traces, so memory does not grow with
//! the traces of `--runs` (what stays per run are the metrics the summaries need).

use crate::fail::Failure;
use crate::{files, numbers};
use clap::Args;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::PathBuf;
use washout_sim::experiment::{phase_names, ExperimentConfig, Phase, RunOutcome, FAMILIES};
use washout_sim::stats;

#[derive(Args)]
pub struct ExperimentArgs {
    /// Number of Monte Carlo runs (seeds and operator scatter), run in parallel.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..=MAX_RUNS as i64))]
    pub runs: u32,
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
    #[arg(long, default_value_t = 0.1, value_parser = numbers::fraction)]
    pub scatter: f64,
    /// ρ of the design objective J = var θ + ρ var u (rad²/N²) every family is tuned for.
    #[arg(long, default_value_t = washout_sim::experiment::EFFORT_WEIGHT, value_parser = numbers::non_negative)]
    pub effort_weight: f64,
    /// Write into a folder that is not empty, replacing the files of the same names.
    #[arg(long)]
    pub force: bool,
}

/// The most runs one command does (about 2.5 CPU-seconds each): enough for any interval this
/// experiment reports, and a bound on the per-run metrics kept for them.
pub const MAX_RUNS: u32 = 10_000;

/// The operator file's size limit: a few hundred bytes are enough.
const MAX_OPERATOR_BYTES: u64 = 1 << 16;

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
        "excitation_n": p.excitation,
    })
}

/// A number for JSON: finite, or the strings "inf" / "-inf" (JSON has no infinity).
fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else if v.is_nan() {
        Value::Null
    } else if v > 0.0 {
        json!("inf")
    } else {
        json!("-inf")
    }
}

fn quartiles(mut v: Vec<f64>) -> Option<(f64, f64, f64)> {
    v.retain(|x| !x.is_nan());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let q = |f: f64| {
        let pos = f * (v.len() - 1) as f64;
        let (i, t) = (pos.floor() as usize, pos - pos.floor());
        let (a, b) = (v[i], v[(i + 1).min(v.len() - 1)]);
        if t == 0.0 || a == b {
            a
        } else {
            a + t * (b - a)
        }
    };
    Some((q(0.25), q(0.5), q(0.75)))
}

fn phase_of<'a>(r: &'a RunOutcome, phase: &str) -> Option<&'a Phase> {
    r.phases.iter().find(|p| p.name == phase)
}

/// A phase's value of a metric: the metric, or +∞ if the pendulum fell in that phase (a fall
/// is the worst outcome and never dropped; `washout_sim::stats`).
fn outcome(p: &Phase, f: Metric) -> f64 {
    if p.metrics.fell {
        f64::INFINITY
    } else {
        f(p)
    }
}

fn values(runs: &[RunOutcome], phase: &str, f: Metric) -> Vec<f64> {
    runs.iter()
        .filter_map(|r| phase_of(r, phase))
        .map(|p| outcome(p, f))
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
    let ps: Vec<&Phase> = runs.iter().filter_map(|r| phase_of(r, phase)).collect();
    Counts {
        runs: ps.len(),
        fell: ps.iter().filter(|p| p.metrics.fell).count(),
        fell_with_support: ps.iter().filter(|p| p.metrics.fell_with_support).count(),
        interventions: ps.iter().map(|p| p.metrics.interventions).sum(),
    }
}

/// The paired comparisons of the summary: (numerator, denominator).
const PAIRS: [(&str, &str); 11] = [
    ("tuned", "manual"),
    ("tuned", "initial"),
    ("tuned", "conventional"),
    ("tuned", "washout_filter"),
    ("tuned", "delayed_feedback"),
    ("double_zero", "tuned"),
    ("tuned_ramp", "manual_ramp"),
    ("double_zero_ramp", "tuned_ramp"),
    ("tuned_drift", "manual_drift"),
    ("double_zero_drift", "tuned_drift"),
    ("initial", "manual"),
];

/// Metrics of the paired ratios.
const RATIO_METRICS: [(&str, Metric); 3] = [
    ("rms_theta_dev", |p| p.metrics.rms_theta_dev),
    ("std_v", |p| p.metrics.std_v),
    ("abs_mean_u_last30", |p| p.metrics.mean_u_last30.abs()),
];

/// Per-run ratios num/den of a metric over the runs that have both phases (falls: module docs
/// of `washout_sim::stats`).
fn ratios(runs: &[RunOutcome], num: &str, den: &str, f: Metric) -> Vec<f64> {
    runs.iter()
        .filter_map(|r| Some((phase_of(r, num)?, phase_of(r, den)?)))
        .map(|(a, b)| stats::paired_ratio(outcome(a, f), outcome(b, f)))
        .collect()
}

/// The summaries of [`PAIRS`] × [`RATIO_METRICS`], computed once for the file and the table:
/// None where there are no pairs, or for |mean u| against manual control (no support input,
/// the ratio says nothing). Every cell has its own bootstrap stream from `seed`.
fn paired_summaries(runs: &[RunOutcome], seed: u64) -> Vec<Vec<Option<stats::Summary>>> {
    PAIRS
        .iter()
        .enumerate()
        .map(|(k, (a, b))| {
            RATIO_METRICS
                .iter()
                .enumerate()
                .map(|(j, (name, f))| {
                    if *name == "abs_mean_u_last30" && b.starts_with("manual") {
                        return None;
                    }
                    let stream = seed.wrapping_mul(7919).wrapping_add((k * 16 + j) as u64);
                    stats::summarize(&ratios(runs, a, b, *f), stream)
                })
                .collect()
        })
        .collect()
}

/// J on the closed-loop model of a family's designs, over the runs that have one (`modal`: the
/// modal design the tuned controller was compared with).
fn design_costs(runs: &[RunOutcome], family: &str, modal: bool) -> Vec<f64> {
    runs.iter()
        .filter_map(|r| {
            let d = r.designs.iter().find(|d| d.phase == family)?;
            if modal { d.modal_cost } else { d.cost }.map(|c| c.total)
        })
        .collect()
}

fn summary_json(s: &stats::Summary) -> Value {
    json!({"n": s.n, "median": num(s.median), "ci95": [num(s.ci95.0), num(s.ci95.1)]})
}

/// The record of one run in `metrics.json`.
fn run_json(r: &RunOutcome) -> Value {
    let mut o = serde_json::Map::new();
    o.insert("index".into(), json!(r.index));
    for p in &r.phases {
        o.insert(p.name.into(), phase_json(p));
    }
    let ident: serde_json::Map<String, Value> = r
        .identification
        .iter()
        .map(|i| {
            (
                i.name.to_string(),
                json!({"duration_s": i.duration, "excitation_n": i.excitation, "samples": i.samples,
                       "fell": i.metrics.fell, "rms_theta_dev": i.metrics.rms_theta_dev, "std_v": i.metrics.std_v}),
            )
        })
        .collect();
    o.insert("identification".into(), Value::Object(ident));
    let designs: serde_json::Map<String, Value> = r
        .designs
        .iter()
        .map(|d| {
            (
                d.phase.to_string(),
                json!({"cost": d.cost.map(|c| c.total), "output_variance": d.cost.map(|c| c.output),
                       "effort_variance": d.cost.map(|c| c.effort), "detail": d.detail,
                       "modal_cost": d.modal_cost.map(|c| c.total)}),
            )
        })
        .collect();
    o.insert("designs".into(), Value::Object(designs));
    o.insert("notes".into(), json!(r.notes));
    Value::Object(o)
}

/// The operator file: a regular file, small, every key known, and parameters that describe an
/// operator (checked with the rest of the configuration).
fn read_operator(p: &std::path::Path) -> Result<washout_sim::operator::OperatorParams, Failure> {
    let text = files::read_capped(p, MAX_OPERATOR_BYTES, "an operator file")?;
    let bad = |e: serde_json::Error| Failure::input(format!("{}: {e}", p.display()));
    let value: Value = serde_json::from_str(&text).map_err(bad)?;
    if !value.is_object() {
        return Err(Failure::input(format!(
            "{}: an operator file is a JSON object of parameters, e.g. {{\"delay\": 0.2}}",
            p.display()
        )));
    }
    serde_json::from_value(value).map_err(bad)
}

/// The files the command writes into `out` (the pole map only when run 0 has poles to show,
/// traces only for the phases run 0 reached).
fn plan_outputs(args: &ExperimentArgs, inputs: &[&std::path::Path]) -> Result<files::Outputs, Failure> {
    let out = &args.out;
    // A symbolic link to a folder is a folder here; the files inside must be regular ones.
    match std::fs::metadata(out) {
        Ok(m) if !m.is_dir() => {
            return Err(Failure::input(format!(
                "--out {} exists and is not a folder",
                out.display()
            )));
        }
        Ok(_) => {
            let busy = std::fs::read_dir(out)
                .map_err(|e| Failure::input(format!("cannot read the folder {}: {e}", out.display())))?
                .next()
                .is_some();
            if busy && !args.force {
                return Err(Failure::input(format!(
                    "--out {} is not empty; pass --force to replace the files of the same names in it",
                    out.display()
                )));
            }
        }
        Err(_) => {}
    }
    let mut plan = files::Outputs::new(inputs, args.force);
    plan.plan("--out", &out.join("metrics.json"), &[])?;
    for ph in phase_names() {
        plan.plan_optional("--out", &out.join(format!("trace_{ph}.csv")), &[])?;
    }
    for ext in ["png", "svg"] {
        plan.plan("--out", &out.join(format!("fig5.{ext}")), &[])?;
        plan.plan("--out", &out.join(format!("spectra.{ext}")), &[])?;
        plan.plan_optional("--out", &out.join(format!("poles.{ext}")), &[])?;
    }
    Ok(plan)
}

/// The trace of a phase as CSV.
fn trace_csv(tr: &washout_sim::sampled::Trace) -> String {
    let mut s = String::from("t,theta,x,v,u,alpha,gain\n");
    for k in 0..tr.t.len() {
        let _ = writeln!(
            s,
            "{:.2},{},{},{},{},{},{}",
            tr.t[k], tr.theta[k], tr.x[k], tr.v[k], tr.u[k], tr.alpha[k], tr.gain[k]
        );
    }
    s
}

/// Writes `metrics.json` to `path`: `doc` with the per-run records of `scratch` (comma-separated
/// JSON objects) as its `runs` array.
fn write_metrics(path: &std::path::Path, doc: &Value, mut scratch: std::fs::File) -> std::io::Result<()> {
    use std::io::{Seek as _, Write as _};
    let head = serde_json::to_string_pretty(doc).map_err(std::io::Error::other)?;
    let head = head.trim_end().strip_suffix('}').unwrap_or(&head).trim_end();
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    write!(f, "{head},\n  \"runs\": [\n")?;
    scratch.rewind()?;
    std::io::copy(&mut scratch, &mut f)?;
    writeln!(f, "\n  ]\n}}")?;
    f.into_inner().map_err(|e| e.into_error())?.sync_all()
}

pub fn run(args: ExperimentArgs) -> Result<(), Failure> {
    let operator = match &args.operator {
        None => Default::default(),
        Some(p) => read_operator(p)?,
    };
    let cfg = ExperimentConfig {
        seed: args.seed,
        scatter: args.scatter,
        effort_weight: args.effort_weight,
        operator,
        ..Default::default()
    };
    cfg.validate().map_err(|e| match &args.operator {
        Some(p) => Failure::input(format!("{}: {e}", p.display())),
        None => Failure::input(e.to_string()),
    })?;
    let inputs: Vec<&std::path::Path> = args.operator.iter().map(|p| p.as_path()).collect();
    let staged = plan_outputs(&args, &inputs)?.stage()?;
    let nruns = args.runs as usize;
    let bar = indicatif::ProgressBar::new(nruns as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let t0 = std::time::Instant::now();
    // Each run's record goes to an anonymous scratch file (gone with the process, whatever
    // happens); only run 0 keeps its traces, and the others keep what the summaries need.
    let scratch = tempfile::tempfile().map_err(|e| Failure::input(format!("cannot create a scratch file: {e}")))?;
    let mut scratch = std::io::BufWriter::new(scratch);
    let mut scratch_err = None;
    let mut runs: Vec<RunOutcome> = Vec::with_capacity(nruns);
    washout_sim::experiment::monte_carlo_streamed(&cfg, nruns, &|i| i == 0, &|| bar.inc(1), &mut |mut r| {
        use std::io::Write as _;
        let sep = if r.index == 0 { "" } else { ",\n" };
        if let Err(e) = write!(scratch, "{sep}{}", run_json(&r)) {
            scratch_err.get_or_insert(e);
        }
        if r.index != 0 {
            r.models = Vec::new();
            r.notes.shrink_to_fit();
        }
        runs.push(r);
    });
    bar.finish_and_clear();
    let elapsed = t0.elapsed().as_secs_f64();
    if let Some(e) = scratch_err {
        return Err(Failure::input(format!("cannot write the scratch file: {e}")));
    }
    let scratch = scratch
        .into_inner()
        .map_err(|e| Failure::input(format!("cannot write the scratch file: {}", e.error())))?;

    let metric_fns: [(&str, Metric); 6] = [
        ("rms_theta_dev", |p| p.metrics.rms_theta_dev),
        ("std_v", |p| p.metrics.std_v),
        ("abs_mean_u_last30", |p| p.metrics.mean_u_last30.abs()),
        ("abs_mean_v_shift", |p| p.mean_v_shift.abs()),
        ("dominant_freq_hz", |p| p.metrics.dominant_freq_hz),
        ("damping", |p| p.metrics.damping),
    ];
    let phases = phase_names();
    let mut summary = serde_json::Map::new();
    for &ph in &phases {
        let mut o = serde_json::Map::new();
        for (name, f) in metric_fns {
            if let Some((q1, med, q3)) = quartiles(values(&runs, ph, f)) {
                o.insert(name.into(), json!({"q1": num(q1), "median": num(med), "q3": num(q3)}));
            }
        }
        let c = counts(&runs, ph);
        o.insert("runs".into(), json!(c.runs));
        o.insert("fell".into(), json!(c.fell));
        o.insert("fell_with_support".into(), json!(c.fell_with_support));
        o.insert("interventions".into(), json!(c.interventions));
        o.insert("excitation_n".into(), json!(0.0));
        summary.insert(ph.into(), Value::Object(o));
    }
    let paired_cells = paired_summaries(&runs, args.seed);
    let mut paired = serde_json::Map::new();
    for ((a, b), cells) in PAIRS.iter().zip(&paired_cells) {
        let o: serde_json::Map<String, Value> = RATIO_METRICS
            .iter()
            .zip(cells)
            .filter_map(|((name, _), c)| c.as_ref().map(|sm| ((*name).to_string(), summary_json(sm))))
            .collect();
        paired.insert(format!("{a}/{b}"), Value::Object(o));
    }
    let costs: Vec<(&str, Vec<f64>)> = FAMILIES
        .iter()
        .map(|fam| (*fam, design_costs(&runs, fam, false)))
        .collect();
    let costs_json: serde_json::Map<String, Value> = costs
        .iter()
        .map(|(fam, v)| {
            let q = quartiles(v.clone());
            (
                fam.to_string(),
                json!({"runs": v.len(), "median": q.map(|q| q.1), "q1": q.map(|q| q.0), "q3": q.map(|q| q.2)}),
            )
        })
        .collect();
    let doc = json!({
        "config": {"runs": args.runs, "seed": args.seed, "duration_s": cfg.duration, "ident_duration_s": cfg.ident_duration,
                   "excitation_n": cfg.excitation, "scored_excitation_n": washout_sim::experiment::SCORED_EXCITATION, "order": cfg.order, "past": cfg.past,
                   "future": cfg.future, "scatter": cfg.scatter, "keep": cfg.keep, "effort_weight": cfg.effort_weight,
                   "ramp_rad_per_s": cfg.ramp, "drift": {"amplitude_rad": cfg.drift.0, "period_s": cfg.drift.1},
                   "bootstrap_resamples": stats::RESAMPLES,
                   "operator": serde_json::to_value(cfg.operator).unwrap_or(Value::Null)},
        "summary": summary, "paired": paired, "design_cost": costs_json, "elapsed_s": elapsed,
    });
    let out = &args.out;
    write_metrics(&staged.path(&out.join("metrics.json")), &doc, scratch)
        .map_err(|e| Failure::input(format!("cannot write {}: {e}", out.join("metrics.json").display())))?;
    // Traces and the figure of run 0.
    if let Some(r0) = runs.first() {
        for p in &r0.phases {
            staged.write(
                &out.join(format!("trace_{}.csv", p.name)),
                trace_csv(&p.result.trace).as_bytes(),
            )?;
        }
        let series = |f: &dyn Fn(&washout_sim::sampled::Trace, usize) -> f64| -> Vec<washout_plot::Series> {
            r0.phases
                .iter()
                .filter(|p| ["manual", "initial", "tuned"].contains(&p.name))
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
            let path = staged.path(&out.join(format!("spectra.{ext}")));
            washout_plot::time_panels(&path, "spectra (run 0)", "frequency (Hz)", &spectra).map_err(plot_err)?;
            if !pole_sets.is_empty() {
                let path = staged.path(&out.join(format!("poles.{ext}")));
                washout_plot::pole_map(
                    &path,
                    "poles of the identified models and controllers (run 0)",
                    &pole_sets,
                    true,
                )
                .map_err(plot_err)?;
            }
        }
        for ext in ["png", "svg"] {
            let path = staged.path(&out.join(format!("fig5.{ext}")));
            washout_plot::time_panels(
                &path,
                "manual control only / initial / tuned washout controller (run 0)",
                "time (s)",
                &panels,
            )
            .map_err(plot_err)?;
        }
    }
    let written = staged.commit()?;
    // Summary tables.
    println!(
        "{} runs in {elapsed:.1} s (seed {}); every phase scored without excitation; a fall counts as the worst outcome (inf)",
        nruns, args.seed
    );
    println!(
        "{:<22} {:>4} {:>4} {:>6} {:>4}  {:>26} {:>26} {:>22} {:>22}",
        "phase",
        "runs",
        "fell",
        "w/supp",
        "supv",
        "RMS(θ−α) rad: med [q1, q3]",
        "std(v) N: med [q1, q3]",
        "|mean u| 30 s N: med",
        "|mean v shift| N: med"
    );
    let show = |v: f64, prec: usize| {
        if v.is_infinite() {
            "inf".to_string()
        } else {
            format!("{v:.prec$}")
        }
    };
    let fmt = |q: Option<(f64, f64, f64)>| {
        q.map_or("-".to_string(), |(a, m, b)| {
            format!("{} [{}, {}]", show(m, 4), show(a, 4), show(b, 4))
        })
    };
    let fmt_small = |q: Option<(f64, f64, f64)>| {
        q.map_or("-".to_string(), |(_, m, _)| {
            if m.is_infinite() {
                "inf".into()
            } else {
                format!("{m:.1e}")
            }
        })
    };
    for &ph in &phases {
        let c = counts(&runs, ph);
        if c.runs == 0 {
            continue;
        }
        println!(
            "{:<22} {:>4} {:>4} {:>6} {:>4}  {:>26} {:>26} {:>22} {:>22}",
            ph,
            c.runs,
            c.fell,
            c.fell_with_support,
            c.interventions,
            fmt(quartiles(values(&runs, ph, |p| p.metrics.rms_theta_dev))),
            fmt(quartiles(values(&runs, ph, |p| p.metrics.std_v))),
            fmt_small(quartiles(values(&runs, ph, |p| p.metrics.mean_u_last30.abs()))),
            fmt_small(quartiles(values(&runs, ph, |p| p.mean_v_shift.abs()))),
        );
    }
    println!();
    println!(
        "{:<36} {:>5}  {:>30} {:>30} {:>30}",
        "paired ratio (per run, a / b)",
        "pairs",
        "RMS(θ−α): median [95 % CI]",
        "std(v): median [95 % CI]",
        "|mean u| 30 s: median [95 % CI]"
    );
    for ((a, b), summaries) in PAIRS.iter().zip(&paired_cells) {
        let cells: Vec<(usize, String)> = summaries
            .iter()
            .map(|c| {
                c.map_or((0, "-".into()), |s| {
                    (
                        s.n,
                        format!("{} [{}, {}]", show(s.median, 3), show(s.ci95.0, 3), show(s.ci95.1, 3)),
                    )
                })
            })
            .collect();
        println!(
            "{:<36} {:>5}  {:>30} {:>30} {:>30}",
            format!("{a} / {b}"),
            cells[0].0,
            cells[0].1,
            cells[1].1,
            cells[2].1
        );
    }
    println!();
    println!(
        "design objective J = var θ + {} var u on the closed-loop model (median over runs):",
        cfg.effort_weight
    );
    for (fam, v) in &costs {
        let med = stats::median(v).map_or("-".to_string(), |m| format!("{m:.4e}"));
        println!("  {fam:<18} {med} ({} runs)", v.len());
    }
    let modal = design_costs(&runs, "tuned", true);
    let med = stats::median(&modal).map_or("-".to_string(), |m| format!("{m:.4e}"));
    println!(
        "  {:<18} {med} ({} runs; the modal washout design the tuned one was compared with)",
        "modal",
        modal.len()
    );
    let notes: usize = runs.iter().map(|r| r.notes.len()).sum();
    if notes > 0 {
        println!("{notes} notes (weakened or skipped designs) in metrics.json");
    }
    for w in written {
        println!("wrote {}", w.display());
    }
    Ok(())
}
