//! `washout design PLANT.json … -o CONTROLLER.json`

use crate::fail::{in_file, Failure};
use crate::{files, numbers, poles, report};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use washout_core::format::{MarginRecord, ModelFile};
use washout_core::washout::h2::{Blocking, Disturbance};
use washout_core::washout::options::{self, DesignError, DesignOptions};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// F and L from pole lists (--state-poles, --observer-poles).
    Poles,
    /// F from LQR weights, L from Kalman noise covariances.
    Lqr,
    /// Move only selected modes (lightly damped or unstable ones), leave the modes near
    /// z = 1 / s = 0 where they are; targets by --zeta, or LQR/Kalman on the modal coordinates.
    Modal,
    /// F and L that minimize var y + ρ var u in closed loop with the identified innovation
    /// model (its `k` and `noise_cov`), inside the acceptance policy of the experiment, from the
    /// modal and LQR starts (docs/optimal-design.md).
    H2,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BlockingArg {
    /// K(1) = 0 (Theorem 2).
    Single,
    /// K(1) = K'(1) = 0: no bias under a ramping operating point (n + m states).
    Double,
}

#[derive(Args)]
pub struct DesignArgs {
    /// Plant model (JSON, docs/formats.md).
    pub plant: PathBuf,
    /// Output controller file (JSON).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// How F and L are chosen (default: poles when pole lists are given, else lqr).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Poles of A+BF, comma-separated, complex as 0.5+0.2i.
    #[arg(long, allow_hyphen_values = true, value_name = "LIST")]
    pub state_poles: Option<String>,
    /// Poles of A+LC, comma-separated.
    #[arg(long, allow_hyphen_values = true, value_name = "LIST")]
    pub observer_poles: Option<String>,
    /// LQR: Q = q·I (+ the output weight).
    #[arg(long, default_value_t = 1.0, value_parser = numbers::non_negative)]
    pub state_weight: f64,
    /// LQR: adds w·CᵀC to Q (weights the measured output).
    #[arg(long, default_value_t = 0.0, value_parser = numbers::non_negative)]
    pub output_weight: f64,
    /// LQR: R = r·I.
    #[arg(long, default_value_t = 1.0, value_parser = numbers::non_negative)]
    pub input_weight: f64,
    /// Kalman: process noise covariance qn·I (on the state).
    #[arg(long, default_value_t = 1.0, value_parser = numbers::non_negative)]
    pub process_noise: f64,
    /// Kalman: measurement noise covariance rn·I.
    #[arg(long, default_value_t = 1.0, value_parser = numbers::non_negative)]
    pub measurement_noise: f64,
    /// Modal: raise the damping of the selected modes to this ratio (else modal LQR/Kalman).
    #[arg(long, value_parser = numbers::damping)]
    pub zeta: Option<f64>,
    /// Modal: move only modes with damping below this ratio (unstable ones always move).
    #[arg(long, value_parser = numbers::non_negative)]
    pub max_damping: Option<f64>,
    /// Modal: never move modes closer than this to z = 1 (s = 0).
    #[arg(long, default_value_t = 0.03, value_parser = numbers::non_negative)]
    pub keep: f64,
    /// H2: the weight ρ of var u against var y.
    #[arg(long, default_value_t = washout_core::washout::options::EFFORT_WEIGHT, value_parser = numbers::non_negative)]
    pub effort_weight: f64,
    /// H2: a single or a double steady-state blocking zero.
    #[arg(long, value_enum, default_value_t = BlockingArg::Single)]
    pub blocking: BlockingArg,
    /// Replace the output file if it exists.
    #[arg(long)]
    pub force: bool,
}

/// The settings of the command as the core's [`DesignOptions`] (the same names).
fn options(args: &DesignArgs) -> Result<DesignOptions, Failure> {
    let list = |s: &Option<String>, flag: &str| -> Result<Option<Vec<washout_core::C64>>, Failure> {
        s.as_ref()
            .map(|s| poles::parse_list(s).map_err(|e| Failure::input(format!("--{flag}: {e}"))))
            .transpose()
    };
    let mut o = DesignOptions::default();
    o.method = args.method.map(|m| match m {
        Method::Poles => options::Method::Poles,
        Method::Lqr => options::Method::Lqr,
        Method::Modal => options::Method::Modal,
        Method::H2 => options::Method::H2,
    });
    o.state_poles = list(&args.state_poles, "state-poles")?;
    o.observer_poles = list(&args.observer_poles, "observer-poles")?;
    o.state_weight = args.state_weight;
    o.output_weight = args.output_weight;
    o.input_weight = args.input_weight;
    o.process_noise = args.process_noise;
    o.measurement_noise = args.measurement_noise;
    o.zeta = args.zeta;
    o.max_damping = args.max_damping;
    o.keep = args.keep;
    o.effort_weight = args.effort_weight;
    o.blocking = match args.blocking {
        BlockingArg::Single => Blocking::Single,
        BlockingArg::Double => Blocking::Double,
    };
    Ok(o)
}

/// The settings' names in a message written as this command's flags (`state_poles` →
/// `--state-poles`, `method h2` → `--method h2`): identifier-shaped words only.
fn as_flags(message: &str) -> String {
    const NAMES: [&str; 12] = [
        "method",
        "state_poles",
        "observer_poles",
        "state_weight",
        "output_weight",
        "input_weight",
        "process_noise",
        "measurement_noise",
        "zeta",
        "max_damping",
        "keep",
        "effort_weight",
    ];
    let mut out = String::with_capacity(message.len() + 16);
    let mut word = String::new();
    let flush = |word: &mut String, out: &mut String| {
        match NAMES.iter().find(|n| **n == word.as_str()) {
            Some(n) => {
                out.push_str("--");
                out.push_str(&n.replace('_', "-"));
            }
            None => out.push_str(word),
        }
        word.clear();
    };
    for ch in message.chars() {
        if ch.is_ascii_alphanumeric() || ch == '_' {
            word.push(ch);
        } else {
            flush(&mut word, &mut out);
            out.push(ch);
        }
    }
    flush(&mut word, &mut out);
    out
}

/// A design error as the command reports it: a settings error as a usage error about its
/// flags (exit 2, no file named), the others with the plant's file and the part of the design.
fn design_failure(plant: &std::path::Path, e: DesignError) -> Failure {
    if e.part == "settings" {
        if let washout_core::Error::Invalid(msg) = &e.error {
            return Failure::input(as_flags(msg));
        }
    }
    let part = match e.part {
        "state feedback F" => Some("state feedback F (--state-poles / LQR weights)"),
        "observer L" => Some("observer L (--observer-poles / noise covariances)"),
        "controller" => Some("controller"),
        _ => None,
    };
    let mut f = in_file(plant, e.error);
    if let Some(part) = part {
        f.message = format!("{part}: {}", f.message);
    }
    f
}

/// Reads the plant of a design, refusing one too large to design for in reasonable time.
fn design_plant(path: &std::path::Path) -> Result<ModelFile, Failure> {
    let file = files::read_model(path)?;
    let n = file.system.nstates();
    if n > options::MAX_DESIGN_STATES {
        return Err(Failure::input(format!(
            "{}: the plant has {n} states; design takes at most {} (reduce the model first)",
            path.display(),
            options::MAX_DESIGN_STATES
        )));
    }
    Ok(file)
}

/// Writes the controller file (all-or-nothing, [`files::Outputs`]).
fn write_controller(staged: files::Staged, path: &std::path::Path, out: &ModelFile) -> Result<(), Failure> {
    staged.write(path, out.to_json().as_bytes())?;
    staged.commit().map(|_| ())
}

pub fn run(args: DesignArgs) -> Result<(), Failure> {
    let mut outputs = files::Outputs::new(&[&args.plant], args.force);
    outputs.plan("-o", &args.output, &[])?;
    let staged = outputs.stage()?;
    let file = design_plant(&args.plant)?;
    let opts = options(&args)?;
    let dist = match (&file.k, &file.noise_cov) {
        (Some(k), Some(noise_cov)) => Some(Disturbance {
            k: k.clone(),
            noise_cov: noise_cov.clone(),
        }),
        _ => None,
    };
    let plant = file.system;
    let designed = options::design(&plant, dist.as_ref(), &opts).map_err(|e| design_failure(&args.plant, e))?;
    let d = &designed.design;
    let mut out = ModelFile::new(d.controller.clone());
    out.f = Some(d.f.clone());
    out.l = Some(d.l.clone());
    out.kind = Some("washout".into());
    out.margins = Some(MarginRecord::new(
        &d.diagnostics.margins,
        d.diagnostics.peak_gain,
        designed.warnings.clone(),
    ));
    write_controller(staged, &args.output, &out)?;
    // Printed once the file is in place (a closed pipe cannot interrupt the commit).
    for w in &designed.warnings {
        eprintln!("warning: {w}");
    }
    print!("{}", report::design(&plant, d));
    if let Some(h) = &designed.h2 {
        print_h2(&opts, h);
    }
    println!("wrote {}", args.output.display());
    Ok(())
}

/// The report of `--method h2`: J, each start's descent, the modal design's J.
fn print_h2(opts: &DesignOptions, h: &options::H2Outcome) {
    let d = &h.design;
    println!(
        "H2 design ({}), rho = {}: J = var y + rho var u = {:.4e} (var y {:.4e}, var u {:.4e}) from the {} start",
        opts.blocking.name(),
        opts.effort_weight,
        d.cost.total,
        d.cost.output,
        d.cost.effort,
        d.start
    );
    for s in &d.starts {
        match (&s.start_cost, &s.cost, &s.refused) {
            (Some(a), Some(b), _) => println!(
                "  start {}: J {:.4e} -> {:.4e} in {} iterations",
                s.name, a.total, b.total, s.iterations
            ),
            (_, _, Some(why)) => println!("  start {}: not used: {why}", s.name),
            _ => {}
        }
    }
    match &h.modal {
        Ok(c) => println!(
            "modal washout design, K(1) = 0 (the command's modal options): J = {:.4e} (var y {:.4e}, var u {:.4e})",
            c.total, c.output, c.effort
        ),
        Err(why) => println!("modal design: {why}"),
    }
}
