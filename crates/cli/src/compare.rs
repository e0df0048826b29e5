//! `washout compare MODEL.json DATA.csv… --input NAME… --output NAME… [--horizon K[,K…]]
//! [--lags L] [--json] [--plot FILE.svg|png] [--dt S] [--force]`
//!
//! Held-out validation of a model on data it was not identified from
//! (`washout_ident::compare`, definitions in docs/formats.md): the simulation fit from a
//! least-squares initial state per experiment, the K-step prediction fits of the innovation
//! predictor (with the model's `k`; without one K = 0 and they equal the simulation fit), the
//! residual tests of the one-step residuals, and optionally a plot of measured, simulated and
//! K-step predicted outputs (largest K). Each file is an experiment, detrended by its own means.
//! [`compare_report`] is the part other commands can reuse on any `Record`.

use crate::fail::{self, Failure};
use crate::files;
use clap::Args;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use washout_core::format::ModelFile;
use washout_ident::compare::{self, CompareOptions, Comparison};
use washout_ident::Record;

#[derive(Args)]
pub struct CompareArgs {
    /// Model file (JSON); its `k` is used for the predictions when present.
    pub model: PathBuf,
    /// Data files (CSV with a header row); several files are separate experiments.
    #[arg(required = true)]
    pub data: Vec<PathBuf>,
    /// Input column(s), in the order of the model's inputs.
    /// Repeat the flag or give a comma-separated list (`--input u1,u2`).
    #[arg(long = "input", value_name = "NAME", value_delimiter = ',')]
    pub inputs: Vec<String>,
    /// Output column(s), in the order of the model's outputs.
    /// Repeat the flag or give a comma-separated list (`--output y1,y2`).
    #[arg(long = "output", value_name = "NAME", required = true, value_delimiter = ',')]
    pub outputs: Vec<String>,
    /// Prediction horizons K in samples, comma-separated (1 = one-step prediction).
    #[arg(long, value_name = "K", value_delimiter = ',', default_value = "1", value_parser = crate::numbers::count)]
    pub horizon: Vec<usize>,
    /// Lags of the residual tests.
    #[arg(long, default_value_t = 25, value_parser = crate::numbers::count)]
    pub lags: usize,
    /// Print the results as JSON (docs/formats.md) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Plot of measured, simulated and K-step predicted outputs (last samples), .svg or .png.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Sampling time of the data (s), instead of their `t` column; it must be the model's.
    #[arg(long, value_parser = crate::numbers::positive)]
    pub dt: Option<f64>,
    /// Replace an existing plot file.
    #[arg(long)]
    pub force: bool,
}

/// Samples kept for the plot.
const PLOT_SAMPLES: usize = 2000;

/// The text and JSON reports of a comparison, and the comparison itself.
pub struct CompareReport {
    pub text: String,
    /// The JSON report (`serde_json::to_value(&report.json)` for a `Value`).
    pub json: Ordered,
    pub comparison: Comparison,
}

pub fn run(args: CompareArgs) -> Result<(), Failure> {
    // Refused before anything is read or planned: lags and horizons beyond the library's
    // limits, data or model files that exist and are not regular files (a FIFO from its
    // metadata, never opened).
    washout_ident::validate::check_lags(args.lags).map_err(fail::ident)?;
    check_horizons(&args.horizon)?;
    files::refuse_special_files(std::iter::once(&args.model).chain(&args.data))?;
    let inputs: Vec<&Path> = std::iter::once(args.model.as_path())
        .chain(args.data.iter().map(|p| p.as_path()))
        .collect();
    let mut outputs = files::Outputs::new(&inputs, args.force);
    if let Some(plot) = &args.plot {
        outputs.plan("--plot", plot, &["svg", "png"])?;
    }
    let staged = outputs.stage()?;
    let model = files::read_model(&args.model)?;
    check_counts(&model, &args.inputs, &args.outputs)?;
    let Some(model_dt) = model.system.dt() else {
        return Err(Failure::input(format!(
            "{}: a continuous-time model (no dt); compare needs the discrete-time model of the data",
            args.model.display()
        )));
    };
    let data = files::read_experiments(&args.data, &args.inputs, &args.outputs, args.dt)?;
    let dt = check_sampling(&args, &data, model_dt)?;
    let opts = CompareOptions {
        horizons: args.horizon.clone(),
        lags: args.lags,
        plot_samples: if args.plot.is_some() { PLOT_SAMPLES } else { 0 },
    };
    let report = compare_report(&model, &data.record, &args.inputs, &args.outputs, &opts)?;
    // The plot is in place before anything is printed (a closed pipe cannot interrupt it).
    if let Some(plot) = &args.plot {
        plot_comparison(&staged.path(plot), &args.outputs, &report.comparison, dt)?;
    }
    staged.commit()?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report.json).unwrap_or_default());
    } else {
        print!("{}", report.text);
    }
    if let (Some(plot), false) = (&args.plot, args.json) {
        println!("wrote {}", plot.display());
    }
    Ok(())
}

/// Prediction horizons: each at least 1 (the value parser) and at most
/// `washout_ident::compare::MAX_HORIZON`.
pub(crate) fn check_horizons(horizons: &[usize]) -> Result<(), Failure> {
    washout_ident::compare::check_horizons(horizons).map_err(|e| Failure::input(format!("--horizon: {e}")))
}

/// The model's input and output counts against the columns asked for.
fn check_counts(model: &ModelFile, inputs: &[String], outputs: &[String]) -> Result<(), Failure> {
    let s = &model.system;
    if s.ninputs() != inputs.len() || s.noutputs() != outputs.len() {
        return Err(Failure::input(format!(
            "the model has {} input(s) and {} output(s), but {} --input and {} --output column(s) were given",
            s.ninputs(),
            s.noutputs(),
            inputs.len(),
            outputs.len()
        )));
    }
    Ok(())
}

/// The data's sampling time (--dt, else the `t` columns, else the model's), which must be the
/// model's.
fn check_sampling(args: &CompareArgs, data: &files::Experiments, model_dt: f64) -> Result<f64, Failure> {
    let (dt, source) = match (args.dt, &data.dt_from_t) {
        (Some(dt), _) => (dt, "--dt".to_string()),
        (None, Some((dt, p))) => (*dt, format!("the `t` column of {}", p.display())),
        (None, None) => return Ok(model_dt),
    };
    if (dt - model_dt).abs() > 1e-6 * model_dt {
        return Err(Failure::input(format!(
            "the data's sampling time {dt} s ({source}) is not the model's {model_dt} s"
        )));
    }
    Ok(dt)
}

/// Compares `model` with `record` (its channels in the order of `inputs` and `outputs`) and
/// writes the text and JSON reports of docs/formats.md.
pub fn compare_report(
    model: &ModelFile,
    record: &dyn Record,
    inputs: &[String],
    outputs: &[String],
    opts: &CompareOptions,
) -> Result<CompareReport, Failure> {
    check_counts(model, inputs, outputs)?;
    let c = compare::compare(&model.system, model.k.as_ref(), record, opts).map_err(fail::ident)?;
    Ok(CompareReport {
        text: text(&c, inputs, outputs),
        json: json(&c, inputs, outputs, opts.lags),
        comparison: c,
    })
}

fn pct(f: Option<f64>) -> String {
    f.map_or("n/a".into(), |v| format!("{v:.1} %"))
}

fn vector(v: &nalgebra::DVector<f64>) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:.4e}")).collect();
    format!("[{}]", items.join(", "))
}

fn text(c: &Comparison, inputs: &[String], outputs: &[String]) -> String {
    let mut o = String::new();
    let lens: Vec<String> = c.lengths.iter().map(|l| l.to_string()).collect();
    let _ = writeln!(
        o,
        "data: {} samples in {} experiment(s) ({}), each detrended by its own means; inputs [{}], outputs [{}]",
        c.samples,
        c.lengths.len(),
        lens.join(", "),
        inputs.join(", "),
        outputs.join(", ")
    );
    let _ = writeln!(
        o,
        "model: spectral radius of A {:.4} ({}); of the predictor A - KC {:.4} ({})",
        c.spectral_radius,
        if c.model_stable { "stable" } else { "unstable model" },
        c.predictor_spectral_radius,
        if c.predictor_stable {
            "stable"
        } else {
            "unstable predictor"
        }
    );
    if !c.innovation_gain {
        let _ = writeln!(
            o,
            "no k in the model file: K = 0, so the prediction fits equal the simulation fit"
        );
    }
    for (i, name) in outputs.iter().enumerate() {
        let sim = match c.simulation_fit[i] {
            Some(f) => format!("{f:.1} %"),
            None if !c.model_stable => "n/a (unstable model)".into(),
            None => "n/a".into(),
        };
        let preds: Vec<String> = c
            .prediction_fit
            .iter()
            .map(|h| {
                let what = if h.horizon == 1 {
                    "one-step prediction".to_string()
                } else {
                    format!("{}-step prediction", h.horizon)
                };
                let val = match h.fit[i] {
                    Some(_) => pct(h.fit[i]),
                    None if !c.predictor_stable => "n/a (unstable predictor)".into(),
                    None => "n/a".into(),
                };
                format!("{what} {val}")
            })
            .collect();
        let _ = writeln!(o, "fit of {name}: simulation {sim}, {}", preds.join(", "));
    }
    match &c.residuals {
        Some(t) => {
            for (i, name) in outputs.iter().enumerate() {
                let _ = writeln!(o, "{}", crate::report::residual_line(name, t, i));
            }
            let _ = writeln!(o, "{}", crate::report::residual_verdict(t));
        }
        None => {
            let _ = writeln!(o, "residual tests: n/a (unstable predictor)");
        }
    }
    let _ = writeln!(
        o,
        "initial states: least squares per experiment, in deviations from the experiment's means (x0 of the simulation, x0_pred of the predictor)"
    );
    for e in 0..c.lengths.len() {
        let x0 = c.x0.as_ref().map_or("n/a".into(), |x| vector(&x[e]));
        let xp = c.x0_predictor.as_ref().map_or("n/a".into(), |x| vector(&x[e]));
        let _ = writeln!(o, "  experiment {}: x0 = {x0}, x0_pred = {xp}", e + 1);
    }
    o
}

fn fits(v: &[Option<f64>]) -> Value {
    Value::Array(v.iter().map(|f| f.map_or(Value::Null, |x| json!(x))).collect())
}

/// JSON whose objects keep the order their keys were inserted in when printed (the
/// `serde_json::Value` maps of this build sort them); `serde_json::to_value` gives a `Value`.
pub enum Ordered {
    Value(Value),
    Object(Vec<(String, Ordered)>),
}

impl serde::Serialize for Ordered {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        match self {
            Ordered::Value(v) => v.serialize(s),
            Ordered::Object(items) => {
                let mut map = s.serialize_map(Some(items.len()))?;
                for (k, v) in items {
                    map.serialize_entry(k, v)?;
                }
                map.end()
            }
        }
    }
}

/// The JSON report of docs/formats.md, keys in the documented order.
fn json(c: &Comparison, inputs: &[String], outputs: &[String], lags: usize) -> Ordered {
    let pred = c
        .prediction_fit
        .iter()
        .map(|h| (h.horizon.to_string(), Ordered::Value(fits(&h.fit))))
        .collect();
    let states = |x: &Option<Vec<nalgebra::DVector<f64>>>| {
        x.as_ref().map_or(Value::Null, |v| {
            json!(v
                .iter()
                .map(|s| s.iter().copied().collect::<Vec<f64>>())
                .collect::<Vec<_>>())
        })
    };
    let (white, uncorrelated, lb) = match &c.residuals {
        Some(t) => (
            json!(t.residual_white),
            json!(t.cross_ok),
            json!(t
                .ljung_box
                .iter()
                .map(|(q, lim)| json!({"q": q, "limit": lim}))
                .collect::<Vec<_>>()),
        ),
        None => (Value::Null, Value::Null, Value::Null),
    };
    let v = |k: &str, v: Value| (k.to_string(), Ordered::Value(v));
    Ordered::Object(vec![
        v("outputs", json!(outputs)),
        v("simulation_fit", fits(&c.simulation_fit)),
        ("prediction_fit".into(), Ordered::Object(pred)),
        v("inputs", json!(inputs)),
        v("samples", json!(c.samples)),
        v("experiments", json!(c.lengths)),
        v("model_stable", json!(c.model_stable)),
        v("spectral_radius", json!(c.spectral_radius)),
        v("predictor_stable", json!(c.predictor_stable)),
        v("predictor_spectral_radius", json!(c.predictor_spectral_radius)),
        v("innovation_gain", json!(c.innovation_gain)),
        v("residual_white", white),
        v("inputs_uncorrelated", uncorrelated),
        v("ljung_box", lb),
        v("lags", json!(lags)),
        v("x0", states(&c.x0)),
        v("x0_predictor", states(&c.x0_predictor)),
        v("means", json!(c.means)),
    ])
}

/// Measured, simulated and K-step predicted outputs (largest K) of the last samples, one
/// panel per output, against time (samples × `dt`, experiments end to end).
pub fn plot_comparison(path: &Path, outputs: &[String], c: &Comparison, dt: f64) -> Result<(), Failure> {
    use washout_plot::{Panel, Series};
    let t: Vec<f64> = c.tail.iter().map(|s| s.index as f64 * dt).collect();
    let series = |label: String, f: &dyn Fn(&compare::PlotSample) -> Option<f64>| -> Option<Series> {
        let y: Option<Vec<f64>> = c.tail.iter().map(f).collect();
        y.map(|y| Series { label, x: t.clone(), y })
    };
    let k = c.plot_horizon;
    let panels: Vec<Panel> = outputs
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let kfit = c.prediction_fit.iter().find(|h| h.horizon == k).and_then(|h| h.fit[i]);
            let list = [
                series("measured".into(), &|s| Some(s.measured[i])),
                series(format!("simulated (fit {})", pct(c.simulation_fit[i])), &|s| {
                    s.simulated.as_ref().map(|v| v[i])
                }),
                series(format!("{k}-step predicted (fit {})", pct(kfit)), &|s| {
                    s.predicted.as_ref().map(|v| v[i])
                }),
            ];
            let mut parts = vec!["measured".to_string()];
            if c.model_stable {
                parts.push("simulated".into());
            }
            if c.predictor_stable {
                parts.push(format!("{k}-step predicted"));
            }
            let mut title = format!("{name}: {}", parts.join(", "));
            if !c.model_stable {
                title.push_str(" (unstable model: no simulation)");
            }
            if !c.predictor_stable {
                title.push_str(" (unstable predictor: no prediction)");
            }
            Panel {
                title,
                ylabel: name.clone(),
                series: list.into_iter().flatten().collect(),
            }
        })
        .collect();
    let experiments = c.tail.first().map_or(0, |s| s.experiment) != c.tail.last().map_or(0, |s| s.experiment);
    let title = format!(
        "washout compare: last {} samples{}",
        c.tail.len(),
        if experiments { " (experiments end to end)" } else { "" }
    );
    washout_plot::time_panels(path, &title, "time (s)", &panels).map_err(|e| Failure::input(e.to_string()))
}
