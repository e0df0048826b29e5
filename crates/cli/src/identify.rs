//! `washout identify DATA.csv… --input NAME… --output NAME… [--order N] -o MODEL.json`
//!
//! Reads the files once (one experiment each, `files::read_experiments`: a CSV record whose
//! passes replay the parsed samples, memory bounded whatever the length), then
//! `washout_ident::estimate`: the SSARX estimate, the order and feedthrough chosen on held-out
//! data unless given, and the prediction-error refinement (`--focus`, `--refine`); then the
//! validation on the estimation data (`Estimate::validation`: no further pass when the final
//! model is one the feedback check validated), and `--validate` files through the report of
//! `washout compare`. Without `--past` the past horizon is chosen so that ρ(A − KC)^p < 0.02
//! (`washout_ident::subspace::identify_auto_past`). Writes the model JSON (with `k` and
//! `noise_cov`), a text report and a plot of measured vs predicted output.

use crate::fail::{ident, Failure};
use crate::files;
use crate::numbers;
use crate::report::yes;
use clap::{Args, ValueEnum};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use washout_core::format::ModelFile;
use washout_ident::csvio::CsvRecord;
use washout_ident::estimate::{self, Estimate, EstimateOptions, Feedthrough};
use washout_ident::pem::{Focus, Status};
use washout_ident::subspace::{Method, Options};
use washout_ident::validate::Validation;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// SSARX: closed-loop capable (Jansson 2003), the paper's method.
    Ssarx,
    /// Canonical variate analysis: open-loop N4SID-family comparator, biased under feedback.
    Cva,
    /// PO-MOESP (Verhaegen 1994): open-loop N4SID-family comparator, biased under feedback.
    Moesp,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FocusArg {
    /// Prediction when the data look closed-loop, else simulation.
    Auto,
    /// One-step prediction error, K free (consistent under feedback).
    Prediction,
    /// Simulation (output) error, K = 0 (open-loop data).
    Simulation,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RefineArg {
    /// Levenberg-Marquardt on the prediction or simulation error.
    Pem,
    /// Keep the subspace estimate.
    None,
}

#[derive(Args)]
pub struct IdentifyArgs {
    /// Data files (CSV with a header row); several files are separate experiments.
    #[arg(required = true)]
    pub data: Vec<PathBuf>,
    /// Input column(s) (the support input u of the manual control system).
    /// Repeat the flag or give a comma-separated list (`--input u1,u2`).
    #[arg(long = "input", value_name = "NAME", value_delimiter = ',')]
    pub inputs: Vec<String>,
    /// Output column(s) (e.g. theta).
    /// Repeat the flag or give a comma-separated list (`--output y1,y2`).
    #[arg(long = "output", value_name = "NAME", required = true, value_delimiter = ',')]
    pub outputs: Vec<String>,
    /// Model order; without it the order is chosen from the canonical correlations.
    #[arg(long, value_parser = numbers::count)]
    pub order: Option<usize>,
    /// Past horizon (also the ARX order); default: chosen so that rho(A - KC)^past < 0.02,
    /// within what the data size allows.
    #[arg(long, value_parser = numbers::count)]
    pub past: Option<usize>,
    /// Future horizon; default from the data size.
    #[arg(long, value_parser = numbers::count)]
    pub future: Option<usize>,
    #[arg(long, value_enum, default_value_t = MethodArg::Ssarx)]
    pub method: MethodArg,
    /// Sampling time (s); default from the `t` column, else 1.
    #[arg(long, value_parser = crate::numbers::positive)]
    pub dt: Option<f64>,
    /// Estimate a direct term D (default: chosen on held-out data, and D = 0 on closed-loop
    /// data whose input responds within the sample).
    #[arg(long, conflicts_with = "no_feedthrough")]
    pub feedthrough: bool,
    /// Force D = 0.
    #[arg(long)]
    pub no_feedthrough: bool,
    /// What the refinement minimizes: the one-step prediction error with K free
    /// (closed-loop data) or the simulation error with K = 0 (open-loop data); `auto` (the
    /// default) takes prediction when the input is correlated with past residuals, else
    /// simulation, and says which.
    #[arg(long, value_enum, default_value_t = FocusArg::Auto)]
    pub focus: FocusArg,
    /// Refinement after the subspace step: prediction-error minimization (`pem`) or `none`
    /// (the pure subspace estimate).
    #[arg(long, value_enum, default_value_t = RefineArg::Pem)]
    pub refine: RefineArg,
    /// Fraction of a single record held out to choose the order and the feedthrough (with
    /// several files the last file is held out).
    #[arg(long, default_value_t = 1.0 / 3.0, value_parser = numbers::open_fraction)]
    pub holdout: f64,
    /// Ridge regularization of the least squares, relative to the mean regressor variance.
    #[arg(long, default_value_t = 0.0, value_parser = crate::numbers::non_negative)]
    pub ridge: f64,
    /// Largest order the automatic choice considers.
    #[arg(long, default_value_t = 10, value_parser = numbers::count)]
    pub max_order: usize,
    /// Lags of the residual tests.
    #[arg(long, default_value_t = 25, value_parser = numbers::count)]
    pub lags: usize,
    /// Output model file (JSON).
    #[arg(short = 'o', long = "output-file", visible_alias = "out")]
    pub model: PathBuf,
    /// Validation report (default: beside the model, `.report.txt`).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Plot of measured vs predicted output, .svg or .png (default: beside the model, `.svg`).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Validate the model on other data right after identifying (the report of `washout
    /// compare`, with the same --input/--output columns); several files are experiments.
    #[arg(long, value_name = "FILE")]
    pub validate: Vec<PathBuf>,
    /// Prediction horizons of the --validate report (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1", value_parser = numbers::count)]
    pub horizon: Vec<usize>,
    /// Replace existing output files.
    #[arg(long)]
    pub force: bool,
}

fn beside(model: &Path, suffix: &str) -> PathBuf {
    let stem = model
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    model.with_file_name(format!("{stem}{suffix}"))
}

/// The data files (one experiment per file) and the sampling time (`--dt`, else the `t`
/// column, else 1).
fn read_record(paths: &[PathBuf], args: &IdentifyArgs) -> Result<(CsvRecord, f64), Failure> {
    let data = files::read_experiments(paths, &args.inputs, &args.outputs, args.dt)?;
    let dt = args.dt.or(data.dt_from_t.map(|(dt, _)| dt)).unwrap_or(1.0);
    Ok((data.record, dt))
}

/// The estimation options the flags ask for.
fn options(args: &IdentifyArgs) -> EstimateOptions {
    EstimateOptions {
        subspace: Options {
            method: match args.method {
                MethodArg::Ssarx => Method::Ssarx,
                MethodArg::Cva => Method::Cva,
                MethodArg::Moesp => Method::Moesp,
            },
            order: args.order,
            past: args.past,
            future: args.future,
            feedthrough: false,
            ridge: args.ridge,
            max_order: args.max_order,
        },
        feedthrough: if args.feedthrough {
            Feedthrough::Estimate
        } else if args.no_feedthrough {
            Feedthrough::Zero
        } else {
            Feedthrough::Auto
        },
        focus: match args.focus {
            FocusArg::Auto => None,
            FocusArg::Prediction => Some(Focus::Prediction),
            FocusArg::Simulation => Some(Focus::Simulation),
        },
        refine: args.refine == RefineArg::Pem,
        holdout: args.holdout,
    }
}

/// What can be refused before any file is read or any output planned: the settings against
/// the limits of the library (window size, lags, horizons; no overflow), the selected
/// columns, and data files that are not regular files (a FIFO is refused from its metadata,
/// without being opened).
fn check_before_reading(args: &IdentifyArgs, opts: &EstimateOptions) -> Result<(), Failure> {
    washout_ident::subspace::check_options(args.outputs.len(), args.inputs.len(), &opts.subspace).map_err(ident)?;
    washout_ident::validate::check_lags(args.lags).map_err(ident)?;
    crate::compare::check_horizons(&args.horizon)?;
    washout_ident::csvio::check_selection(&args.inputs, &args.outputs).map_err(ident)?;
    files::refuse_special_files(args.data.iter().chain(&args.validate))
}

pub fn run(args: IdentifyArgs) -> Result<(), Failure> {
    let opts = options(&args);
    check_before_reading(&args, &opts)?;
    let report_path = args
        .report
        .clone()
        .unwrap_or_else(|| beside(&args.model, ".report.txt"));
    let plot_path = args.plot.clone().unwrap_or_else(|| beside(&args.model, ".svg"));
    let inputs: Vec<&Path> = args.data.iter().chain(&args.validate).map(|p| p.as_path()).collect();
    let mut outputs = files::Outputs::new(&inputs, args.force);
    outputs.plan("-o", &args.model, &[])?;
    outputs.plan("--report", &report_path, &[])?;
    outputs.plan("--plot", &plot_path, &["svg", "png"])?;
    // Staged now, so that an output folder that cannot be written fails before the work.
    let staged = outputs.stage()?;
    let (record, dt) = read_record(&args.data, &args)?;
    let est = estimate::estimate(&record, dt, &opts).map_err(ident)?;
    let (model, k, _) = est.model();
    // Validation pass on the estimation data (the report's residual tests and plot).
    let v = est
        .validation(&record, args.lags, estimate::REPORT_TAIL)
        .map_err(ident)?;
    let mut out = ModelFile::new(model.clone());
    out.k = Some(k.clone());
    // Data near 1e160 have an innovation covariance near 1e320, beyond doubles: left out.
    out.noise_cov = est.representable_noise_cov().cloned();
    let mut text = report(&args, &est, &v, dt);
    if !args.validate.is_empty() {
        let (vrec, _) = read_record(&args.validate, &args)?;
        let copts = washout_ident::compare::CompareOptions {
            horizons: args.horizon.clone(),
            lags: args.lags,
            ..Default::default()
        };
        let rep = crate::compare::compare_report(&out, &vrec, &args.inputs, &args.outputs, &copts)?;
        let names: Vec<String> = args.validate.iter().map(|p| p.display().to_string()).collect();
        let _ = writeln!(
            text,
            "validation on {} (held-out data, each channel centred on its own mean, initial state estimated):",
            names.join(", ")
        );
        for line in rep.text.lines() {
            let _ = writeln!(text, "  {line}");
        }
    }
    staged.write(&args.model, out.to_json().as_bytes())?;
    staged.write(&report_path, text.as_bytes())?;
    plot(&staged.path(&plot_path), &args, &v).map_err(|e| Failure {
        message: e.to_string(),
        code: 1,
    })?;
    staged.commit()?;
    // Printed once the files are in place (a closed pipe cannot interrupt the commit).
    if args.inputs.is_empty() {
        eprintln!("warning: {NO_INPUT}");
    }
    if out.noise_cov.is_none() {
        eprintln!("warning: {NOISE_OUT_OF_RANGE}; the model file has no noise_cov");
    }
    print!("{text}");
    println!(
        "wrote {}, {}, {}",
        args.model.display(),
        report_path.display(),
        plot_path.display()
    );
    Ok(())
}

fn fit_list(f: &[f64]) -> String {
    f.iter().map(|v| format!("{v:.1} %")).collect::<Vec<_>>().join(", ")
}

fn report(args: &IdentifyArgs, est: &Estimate, v: &Validation, dt: f64) -> String {
    let id = &est.subspace;
    let mut o = String::new();
    let method = match id.method {
        Method::Ssarx => "SSARX (closed-loop)",
        Method::Cva => "CVA (open-loop)",
        Method::Moesp => "PO-MOESP (open-loop)",
    };
    let _ = writeln!(
        o,
        "data: {} samples in {} experiment(s), dt = {dt} s, inputs [{}], outputs [{}]",
        v.samples,
        id.means.len(),
        args.inputs.join(", "),
        args.outputs.join(", ")
    );
    let _ = writeln!(
        o,
        "method: {method}, past {} / future {} horizons, {} windows, D {}",
        id.past,
        id.future,
        id.windows,
        if est.feedthrough { "estimated" } else { "= 0" }
    );
    let cc: Vec<String> = id
        .canonical_correlations
        .iter()
        .take(12)
        .map(|c| format!("{c:.4}"))
        .collect();
    let _ = writeln!(o, "canonical correlations: {}", cc.join(", "));
    let _ = writeln!(o, "focus: {}", est.choice.focus);
    let _ = writeln!(o, "order: {} — {}", id.order, id.order_choice.explanation);
    if !est.choice.candidates.is_empty() {
        let _ = writeln!(
            o,
            "held-out {} fits ({}; % per output, subspace -> refined; paired squared-error difference to the best ± its standard error):",
            match est.choice.score_focus {
                Focus::Prediction => "one-step prediction",
                Focus::Simulation => "simulation",
            },
            est.choice.holdout
        );
        for c in &est.choice.candidates {
            let sub = c.subspace.as_ref().map_or("unstable".into(), |e| fit_list(&e.fit));
            let refd = c
                .refined
                .as_ref()
                .map_or(String::new(), |e| format!(" -> {}", fit_list(&e.fit)));
            let svc = c.svc.map_or(String::new(), |s| format!(", SVC {s:.4}"));
            let paired = c
                .versus_best
                .map_or(String::new(), |p| format!(", {:+.2e} ± {:.2e}", p.mean, p.std_error));
            let _ = writeln!(
                o,
                "  order {:>2}, D {}: {sub}{refd}{svc}{paired}",
                c.order,
                if c.feedthrough { "free" } else { "= 0" }
            );
        }
    }
    let _ = writeln!(o, "feedthrough: {}", est.choice.feedthrough);
    let _ = writeln!(o, "past: {}", id.past_choice.explanation);
    let c = &id.conditioning;
    let _ = writeln!(
        o,
        "conditioning (square-root form): regression data condition number {:.2e} (the normal equations would have {:.2e}); past data of the canonical correlations {:.2e}",
        c.regression,
        c.regression * c.regression,
        c.past
    );
    let _ = writeln!(o, "accumulation: {}", id.accumulation);
    if let Some(rc) = id.input_rcond {
        if rc < 1e-8 {
            let _ = writeln!(o, "warning: the input is not persistently exciting of order {} (rcond of its covariance {rc:.1e}); the estimate may be unreliable", id.past + id.future);
        }
    }
    match &est.refined {
        None => {
            let _ = writeln!(o, "refinement: none (--refine none): the subspace estimate");
        }
        Some(r) => {
            let focus = match r.focus {
                Focus::Prediction => "prediction focus (one-step error, K free)",
                Focus::Simulation => "simulation focus (output error, K = 0)",
            };
            let before = r
                .fit_before
                .as_ref()
                .map_or("n/a (the subspace model is unstable in this sense)".into(), |f| {
                    fit_list(f)
                });
            match &r.status {
                Status::Kept(why) => {
                    let _ = writeln!(o, "refinement ({focus}): kept the subspace model: {why}");
                }
                st => {
                    let _ = writeln!(
                        o,
                        "refinement ({focus}): fit on the estimation data {before} -> {} in {} iterations ({} passes){}",
                        fit_list(&r.fit_after),
                        r.iterations,
                        r.passes,
                        if *st == Status::IterationLimit { "; iteration limit reached" } else { "" }
                    );
                }
            }
            if !est.choice.start.is_empty() {
                let _ = writeln!(o, "refinement start: {}", est.choice.start);
            }
            if let Some(w) = &r.feedback_warning {
                let _ = writeln!(o, "warning: {w}");
            }
        }
    }
    let (model, _, noise) = est.model();
    let poles = model.poles().unwrap_or_default();
    let ps: Vec<String> = poles.iter().map(|p| crate::report::pole(*p)).collect();
    let _ = writeln!(o, "poles: {}", ps.join(", "));
    let predictor_stable = est.predictor_stable();
    let _ = writeln!(
        o,
        "model stable: {}; predictor A - KC stable: {}",
        yes(v.model_stable),
        yes(predictor_stable)
    );
    for (i, name) in args.outputs.iter().enumerate() {
        let sim = if v.model_stable && v.fit_simulation[i].is_finite() {
            format!("{:.1} %", v.fit_simulation[i])
        } else {
            "n/a (model unstable)".into()
        };
        let _ = writeln!(
            o,
            "fit of {name} (estimation data, zero initial state): one-step prediction {:.1} %, simulation {sim}",
            v.fit_prediction[i]
        );
        let _ = writeln!(o, "{}", crate::report::residual_line(name, &v.tests, i));
    }
    let _ = writeln!(o, "{}", crate::report::residual_verdict(&v.tests));
    if est.representable_noise_cov().is_some() {
        let _ = writeln!(
            o,
            "innovation covariance: {:?}",
            noise.iter().map(|v| format!("{v:.3e}")).collect::<Vec<_>>()
        );
    } else {
        let _ = writeln!(
            o,
            "innovation covariance: {NOISE_OUT_OF_RANGE} (left out of the model file)"
        );
    }
    o
}

/// What a model without `--input` is.
const NO_INPUT: &str = "no --input given: this is a time-series model (x+ = A x + K e, y = C x + e) with no inputs; give --input NAME for the support input";

/// Why a model file has no `noise_cov` (data near 1e160: a covariance near 1e320).
const NOISE_OUT_OF_RANGE: &str = "the innovation covariance is beyond the range of doubles in the data's units";

fn plot(path: &Path, args: &IdentifyArgs, v: &Validation) -> Result<(), washout_plot::PlotError> {
    use washout_plot::{Panel, Series};
    let t: Vec<f64> = v.tail.iter().map(|s| s.0).collect();
    let panels: Vec<Panel> = args
        .outputs
        .iter()
        .enumerate()
        .map(|(i, name)| Panel {
            title: format!(
                "{name}: measured and one-step prediction (fit {:.1} %)",
                v.fit_prediction[i]
            ),
            ylabel: name.clone(),
            series: vec![
                Series {
                    label: "measured".into(),
                    x: t.clone(),
                    y: v.tail.iter().map(|s| s.1[i]).collect(),
                },
                Series {
                    label: "predicted".into(),
                    x: t.clone(),
                    y: v.tail.iter().map(|s| s.2[i]).collect(),
                },
            ],
        })
        .collect();
    washout_plot::time_panels(path, "washout identify: validation (last samples)", "time (s)", &panels)
}
