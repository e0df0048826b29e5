//! `washout identify DATA.csv… --input NAME… --output NAME… [--order N] -o MODEL.json`
//!
//! Two streaming passes over the files (memory independent of their length): the first
//! accumulates the square-root factor of the stacked window data and identifies, the second
//! validates. Without `--past` the past horizon is chosen so that ρ(A − KC)^p < 0.02, from the
//! factor of the first pass when the chosen past fits in it, else with one more pass (see
//! `washout_ident::subspace::identify_auto_past`). Writes the model JSON (with `k` and
//! `noise_cov`), a text report (with the condition numbers of the regressions and ρ^p) and a
//! plot of measured vs predicted output.

use crate::fail::Failure;
use crate::files;
use clap::{Args, ValueEnum};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use washout_core::format::ModelFile;
use washout_ident::cov::Accumulator;
use washout_ident::csvio::CsvStream;
use washout_ident::subspace::{self, AutoPast, Method, Options};
use washout_ident::validate::{Validation, Validator};
use washout_ident::IdentError;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// SSARX: closed-loop capable (Jansson 2003), the paper's method.
    Ssarx,
    /// Canonical variate analysis: open-loop N4SID-family comparator, biased under feedback.
    Cva,
}

#[derive(Args)]
pub struct IdentifyArgs {
    /// Data files (CSV with a header row); several files are separate experiments.
    #[arg(required = true)]
    pub data: Vec<PathBuf>,
    /// Input column(s) (the support input u of the manual control system).
    #[arg(long = "input", value_name = "NAME")]
    pub inputs: Vec<String>,
    /// Output column(s) (e.g. theta).
    #[arg(long = "output", value_name = "NAME", required = true)]
    pub outputs: Vec<String>,
    /// Model order; without it the order is chosen from the canonical correlations.
    #[arg(long)]
    pub order: Option<usize>,
    /// Past horizon (also the ARX order); default: chosen so that rho(A - KC)^past < 0.02,
    /// within what the data size allows.
    #[arg(long)]
    pub past: Option<usize>,
    /// Future horizon; default from the data size.
    #[arg(long)]
    pub future: Option<usize>,
    #[arg(long, value_enum, default_value_t = MethodArg::Ssarx)]
    pub method: MethodArg,
    /// Sampling time (s); default from the `t` column, else 1.
    #[arg(long)]
    pub dt: Option<f64>,
    /// Estimate a direct term D (default D = 0).
    #[arg(long)]
    pub feedthrough: bool,
    /// Ridge regularization of the least squares, relative to the mean regressor variance.
    #[arg(long, default_value_t = 0.0)]
    pub ridge: f64,
    /// Largest order the automatic choice considers.
    #[arg(long, default_value_t = 10)]
    pub max_order: usize,
    /// Lags of the residual tests.
    #[arg(long, default_value_t = 25)]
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
    /// Replace existing output files.
    #[arg(long)]
    pub force: bool,
}

fn ident(e: IdentError) -> Failure {
    let code = match &e {
        IdentError::Core(c) => return Failure::from(c.clone()),
        IdentError::SingularCovariance(_) => 1,
        _ => 2,
    };
    Failure {
        message: e.to_string(),
        code,
    }
}

/// What a pass over the data feeds: samples, and the end of each experiment (file).
trait SampleSink {
    fn sample(&mut self, y: &[f64], u: &[f64]) -> Result<(), IdentError>;
    fn end(&mut self) -> Result<(), IdentError>;
}

impl SampleSink for Accumulator {
    fn sample(&mut self, y: &[f64], u: &[f64]) -> Result<(), IdentError> {
        self.push(y, u)
    }
    fn end(&mut self) -> Result<(), IdentError> {
        self.end_experiment()
    }
}

impl SampleSink for Validator {
    fn sample(&mut self, y: &[f64], u: &[f64]) -> Result<(), IdentError> {
        self.push(y, u)
    }
    fn end(&mut self) -> Result<(), IdentError> {
        self.end_experiment();
        Ok(())
    }
}

/// Feeds every sample of every file to `sink`, one experiment per file; returns the dt found.
fn stream(args: &IdentifyArgs, sink: &mut dyn SampleSink) -> Result<Option<f64>, Failure> {
    let (m, r) = (args.outputs.len(), args.inputs.len());
    let (mut y, mut u) = (vec![0.0; m], vec![0.0; r]);
    let mut dt: Option<f64> = None;
    for path in &args.data {
        let mut s = CsvStream::open(path, &args.inputs, &args.outputs).map_err(ident)?;
        while s.next_sample(&mut y, &mut u).map_err(ident)? {
            sink.sample(&y, &u).map_err(ident)?;
        }
        sink.end().map_err(ident)?;
        if args.dt.is_none() {
            if let Some(d) = s.dt().map_err(ident)? {
                if let Some(prev) = dt {
                    if (prev - d).abs() > 1e-6 * prev {
                        return Err(Failure::input(format!(
                            "{}: sampling time {d} s differs from {prev} s of the first file",
                            path.display()
                        )));
                    }
                }
                dt = Some(d);
            }
        }
    }
    Ok(dt)
}

/// Rows of the CSV files, estimated from their sizes and the mean length of their first 1000
/// lines (exact for files of up to 1000 rows).
fn estimate_rows(paths: &[PathBuf]) -> Result<usize, Failure> {
    use std::io::BufRead;
    let mut total = 0usize;
    for p in paths {
        let f = std::fs::File::open(p).map_err(|e| Failure::input(format!("cannot open {}: {e}", p.display())))?;
        let size = f.metadata().map(|m| m.len() as usize).unwrap_or(0);
        let mut lines = std::io::BufReader::new(f).lines();
        let header = lines.next().and_then(|l| l.ok()).map_or(0, |l| l.len() + 1);
        let (mut n, mut bytes) = (0usize, 0usize);
        for l in lines.take(1000) {
            let l = l.map_err(|e| Failure::input(format!("cannot read {}: {e}", p.display())))?;
            if !l.trim().is_empty() {
                n += 1;
            }
            bytes += l.len() + 1;
        }
        total += if n < 1000 {
            n
        } else {
            (size.saturating_sub(header)) * n / bytes.max(1)
        };
    }
    Ok(total)
}

fn beside(model: &Path, suffix: &str) -> PathBuf {
    let stem = model
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    model.with_file_name(format!("{stem}{suffix}"))
}

pub fn run(args: IdentifyArgs) -> Result<(), Failure> {
    if let Some(dt) = args.dt {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Failure::input(format!("--dt must be positive, got {dt}")));
        }
    }
    if !(args.ridge >= 0.0 && args.ridge.is_finite()) {
        return Err(Failure::input("--ridge must be >= 0"));
    }
    let report_path = args
        .report
        .clone()
        .unwrap_or_else(|| beside(&args.model, ".report.txt"));
    let plot_path = args.plot.clone().unwrap_or_else(|| beside(&args.model, ".svg"));
    let inputs: Vec<&Path> = args.data.iter().map(|p| p.as_path()).collect();
    for out in [&args.model, &report_path, &plot_path] {
        files::check_output(out, &inputs, args.force)?;
    }
    let (m, r) = (args.outputs.len(), args.inputs.len());
    let opts = Options {
        method: match args.method {
            MethodArg::Ssarx => Method::Ssarx,
            MethodArg::Cva => Method::Cva,
        },
        order: args.order,
        past: args.past,
        future: args.future,
        feedthrough: args.feedthrough,
        ridge: args.ridge,
        max_order: args.max_order,
    };
    // Default horizons need the sample count: estimated from the file sizes and the length of
    // the first lines, so that the data is read only twice (identify, validate).
    let samples = if args.past.is_some() && args.future.is_some() {
        0
    } else {
        estimate_rows(&args.data)?
    };
    let (p, f) = subspace::horizons(samples.max(1), m, r, &opts).map_err(ident)?;
    let names: Vec<String> = args.outputs.iter().chain(&args.inputs).cloned().collect();
    let build = if args.past.is_some() {
        p
    } else {
        subspace::auto_build_past(samples, m, r, p, f)
    };
    let mut acc = Accumulator::new(m, r, build, f, names.clone()).map_err(ident)?;
    let dt_found = stream(&args, &mut acc)?;
    let dt = args.dt.or(dt_found).unwrap_or(1.0);
    let mut cov = acc.finish().map_err(ident)?;
    let id = if args.past.is_some() {
        subspace::identify_cov(&cov, dt, &opts).map_err(ident)?
    } else {
        let limit = subspace::past_limit(cov.samples, m, r, f);
        match subspace::identify_auto_past(&cov, dt, &opts, p, limit, Vec::new(), true).map_err(ident)? {
            AutoPast::Done(id) => *id,
            AutoPast::NeedPast { build, first, id } => {
                // One more pass, with the factor for the chosen past.
                let mut acc = Accumulator::new(m, r, build, f, names).map_err(ident)?;
                stream(&args, &mut acc)?;
                cov = acc.finish().map_err(ident)?;
                match subspace::identify_auto_past(&cov, dt, &opts, first, limit, id.past_choice.tried, false)
                    .map_err(ident)?
                {
                    AutoPast::Done(id) | AutoPast::NeedPast { id, .. } => *id,
                }
            }
        }
    };
    let excitation = input_excitation(&cov.with_past(id.past).map_err(ident)?);
    // Validation pass.
    let mut val = Validator::new(&id.model, &id.k, id.means.clone(), args.lags, 500).map_err(ident)?;
    val.expect_samples(cov.samples);
    stream(&args, &mut val)?;
    let v = val.finish().map_err(ident)?;
    let mut out = ModelFile::new(id.model.clone());
    out.k = Some(id.k.clone());
    out.noise_cov = Some(id.noise_cov.clone());
    let text = report(&args, &id, &v, excitation, dt, &cov);
    files::write_atomic(&args.model, &out.to_json())?;
    files::write_atomic(&report_path, &text)?;
    plot(&plot_path, &args, &v).map_err(|e| Failure {
        message: e.to_string(),
        code: 2,
    })?;
    print!("{text}");
    println!(
        "wrote {}, {}, {}",
        args.model.display(),
        report_path.display(),
        plot_path.display()
    );
    Ok(())
}

/// Reciprocal condition of the input-only block of the window covariance (order p + f): small
/// means the input is not persistently exciting of that order. From the square-root data of
/// the input columns, R Sᵀ: rcond(S Φ Sᵀ) = rcond(R Sᵀ)².
fn input_excitation(cov: &washout_ident::cov::StackFactor) -> Option<f64> {
    if cov.r == 0 {
        return None;
    }
    let cols: Vec<usize> = (-(cov.past as isize)..cov.future as isize)
        .flat_map(|o| (cov.m..cov.d()).map(move |c| (o, c)))
        .map(|(o, c)| cov.index(o, c))
        .collect();
    let q = cov.factor.nrows();
    let sub = nalgebra::DMatrix::from_fn(q, cols.len(), |i, j| cov.factor[(i, cols[j])]);
    Some(washout_core::linalg::rcond(&sub).powi(2))
}

fn report(
    args: &IdentifyArgs,
    id: &subspace::Identified,
    v: &Validation,
    excitation: Option<f64>,
    dt: f64,
    cov: &washout_ident::cov::StackFactor,
) -> String {
    let mut o = String::new();
    let method = match id.method {
        Method::Ssarx => "SSARX (closed-loop)",
        Method::Cva => "CVA (open-loop)",
    };
    let _ = writeln!(
        o,
        "data: {} samples in {} experiment(s), dt = {dt} s, inputs [{}], outputs [{}]",
        cov.samples,
        cov.means.len(),
        args.inputs.join(", "),
        args.outputs.join(", ")
    );
    let _ = writeln!(
        o,
        "method: {method}, past {} / future {} horizons, {} windows, D {}",
        id.past,
        id.future,
        id.windows,
        if args.feedthrough { "estimated" } else { "= 0" }
    );
    let cc: Vec<String> = id
        .canonical_correlations
        .iter()
        .take(12)
        .map(|c| format!("{c:.4}"))
        .collect();
    let _ = writeln!(o, "canonical correlations: {}", cc.join(", "));
    let _ = writeln!(o, "order: {} — {}", id.order, id.order_choice.explanation);
    let _ = writeln!(o, "past: {}", id.past_choice.explanation);
    let c = &id.conditioning;
    let _ = writeln!(
        o,
        "conditioning (square-root form): regression data condition number {:.2e} (the normal equations would have {:.2e}); past data of the canonical correlations {:.2e}",
        c.regression,
        c.regression * c.regression,
        c.past
    );
    if let Some(rc) = excitation {
        if rc < 1e-8 {
            let _ = writeln!(o, "warning: the input is not persistently exciting of order {} (rcond of its covariance {rc:.1e}); the estimate may be unreliable", id.past + id.future);
        }
    }
    let poles = id.model.poles().unwrap_or_default();
    let ps: Vec<String> = poles.iter().map(|p| crate::report::pole(*p)).collect();
    let _ = writeln!(o, "poles: {}", ps.join(", "));
    let _ = writeln!(
        o,
        "model stable: {}; predictor A - KC stable: {}",
        yes(v.model_stable),
        yes(id.predictor_stable)
    );
    for (i, name) in args.outputs.iter().enumerate() {
        let sim = if v.model_stable && v.fit_simulation[i].is_finite() {
            format!("{:.1} %", v.fit_simulation[i])
        } else {
            "n/a (model unstable)".into()
        };
        let _ = writeln!(
            o,
            "fit of {name}: one-step prediction {:.1} %, simulation {sim}",
            v.fit_prediction[i]
        );
        let (q, crit) = v.ljung_box[i];
        let outside = v.residual_acf[i].iter().filter(|r| r.abs() > v.band).count();
        let _ = writeln!(o, "residual of {name}: Ljung-Box Q = {q:.1} (99 % limit {crit:.1}), {outside} of {} autocorrelations outside ±{:.4}", v.residual_acf[i].len(), v.band);
    }
    let _ = writeln!(
        o,
        "residuals white: {}; past inputs uncorrelated with residuals: {}",
        yes(v.residual_white),
        yes(v.cross_ok)
    );
    let _ = writeln!(
        o,
        "innovation covariance: {:?}",
        id.noise_cov.iter().map(|v| format!("{v:.3e}")).collect::<Vec<_>>()
    );
    o
}

fn yes(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "NO"
    }
}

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
