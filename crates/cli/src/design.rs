//! `washout design PLANT.json … -o CONTROLLER.json`

use crate::fail::{in_file, Failure};
use crate::{files, numbers, poles, report};
use clap::{Args, ValueEnum};
use nalgebra::DMatrix;
use std::path::PathBuf;
use washout_core::format::{MarginRecord, ModelFile};
use washout_core::washout::{
    self, acceptance, DesignSpec, ModalSpec, ModalTarget, ModeSelection, ObserverChoice, StateFeedbackChoice,
};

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
    #[arg(long, default_value_t = washout_sim::experiment::EFFORT_WEIGHT, value_parser = numbers::non_negative)]
    pub effort_weight: f64,
    /// H2: a single or a double steady-state blocking zero.
    #[arg(long, value_enum, default_value_t = BlockingArg::Single)]
    pub blocking: BlockingArg,
    /// Replace the output file if it exists.
    #[arg(long)]
    pub force: bool,
}

fn spec(args: &DesignArgs, plant: &washout_core::StateSpace) -> Result<DesignSpec, Failure> {
    let method = args
        .method
        .unwrap_or(if args.state_poles.is_some() || args.observer_poles.is_some() {
            Method::Poles
        } else {
            Method::Lqr
        });
    let (n, r, m) = (plant.nstates(), plant.ninputs(), plant.noutputs());
    let q = args.state_weight;
    let qy = args.output_weight;
    let rw = args.input_weight;
    let qn = args.process_noise;
    let rn = args.measurement_noise;
    Ok(match method {
        Method::Poles => {
            let parse = |s: &Option<String>, flag: &str| -> Result<Vec<washout_core::C64>, Failure> {
                let s = s
                    .as_ref()
                    .ok_or_else(|| Failure::input(format!("--method poles needs --{flag}")))?;
                poles::parse_list(s).map_err(|e| Failure::input(format!("--{flag}: {e}")))
            };
            DesignSpec {
                state_feedback: StateFeedbackChoice::Poles(parse(&args.state_poles, "state-poles")?),
                observer: ObserverChoice::Poles(parse(&args.observer_poles, "observer-poles")?),
            }
        }
        Method::Lqr => {
            if rw <= 0.0 || rn <= 0.0 {
                return Err(Failure::input("--input-weight and --measurement-noise must be > 0"));
            }
            let qm = DMatrix::identity(n, n) * q + plant.c().transpose() * plant.c() * qy;
            DesignSpec {
                state_feedback: StateFeedbackChoice::Lqr {
                    q: qm,
                    r: DMatrix::identity(r, r) * rw,
                },
                observer: ObserverChoice::Kalman {
                    qn: DMatrix::identity(n, n) * qn,
                    rn: DMatrix::identity(m, m) * rn,
                },
            }
        }
        Method::Modal | Method::H2 => {
            let select = ModeSelection {
                keep_near_steady_state: args.keep,
                max_damping: args.max_damping,
            };
            let (tf, to) = match args.zeta {
                Some(z) if (0.0..=1.0).contains(&z) && z > 0.0 => (ModalTarget::Damping(z), ModalTarget::Damping(z)),
                Some(z) => return Err(Failure::input(format!("--zeta must be in (0, 1], got {z}"))),
                None => {
                    if q <= 0.0 || rw <= 0.0 || qn <= 0.0 || rn <= 0.0 {
                        return Err(Failure::input("modal LQR needs positive --state-weight, --input-weight, --process-noise, --measurement-noise"));
                    }
                    (ModalTarget::Lqr { q, r: rw }, ModalTarget::Lqr { q: qn, r: rn })
                }
            };
            DesignSpec {
                state_feedback: StateFeedbackChoice::Modal(ModalSpec {
                    select: select.clone(),
                    target: tf,
                }),
                observer: ObserverChoice::Modal(ModalSpec { select, target: to }),
            }
        }
    })
}

/// The most plant states `design` takes: a design's margin and frequency sweeps grow as n³
/// per frequency (about 10 s at this size on one core, and minutes at twice it), while model
/// files may hold up to [`washout_core::format::MAX_STATES`] states for `inspect`.
pub const MAX_DESIGN_STATES: usize = 200;

/// Reads the plant of a design, refusing one too large to design for in reasonable time.
fn design_plant(path: &std::path::Path) -> Result<ModelFile, Failure> {
    let file = files::read_model(path)?;
    let n = file.system.nstates();
    if n > MAX_DESIGN_STATES {
        return Err(Failure::input(format!(
            "{}: the plant has {n} states; design takes at most {MAX_DESIGN_STATES} (reduce the model first)",
            path.display()
        )));
    }
    Ok(file)
}

/// Writes the controller file (all-or-nothing, [`files::Outputs`]).
fn write_controller(staged: files::Staged, path: &std::path::Path, out: &ModelFile) -> Result<(), Failure> {
    staged.write(path, out.to_json().as_bytes())?;
    staged.commit().map(|_| ())
}

/// [`washout::design`] step by step, so that an error names the part it comes from.
fn design_named(
    plant: &washout_core::StateSpace,
    spec: &DesignSpec,
) -> Result<washout::WashoutDesign, (&'static str, washout_core::Error)> {
    washout::existence(plant).map_err(|e| ("plant", e))?;
    washout::stabilizable_and_detectable(plant).map_err(|e| ("plant", e))?;
    let f = washout::gains::state_feedback(plant, &spec.state_feedback)
        .map_err(|e| ("state feedback F (--state-poles / LQR weights)", e))?;
    let l = washout::gains::observer(plant, &spec.observer)
        .map_err(|e| ("observer L (--observer-poles / noise covariances)", e))?;
    washout::design_from_gains(plant, f, l).map_err(|e| ("controller", e))
}

pub fn run(args: DesignArgs) -> Result<(), Failure> {
    let mut outputs = files::Outputs::new(&[&args.plant], args.force);
    outputs.plan("-o", &args.output, &[])?;
    let staged = outputs.stage()?;
    if args.method == Some(Method::H2) {
        return run_h2(&args, staged);
    }
    let plant = design_plant(&args.plant)?.system;
    let spec = spec(&args, &plant)?;
    let d = design_named(&plant, &spec).map_err(|(part, e)| {
        let mut f = in_file(&args.plant, e);
        f.message = format!("{part}: {}", f.message);
        f
    })?;
    // The acceptance policy of the command: refuse what is numerically wrong, warn about what
    // is fragile (a small modulus margin, a slow mode moved next to the blocking zero).
    let policy = acceptance::Policy::numerical().with_keep(args.keep);
    let mut verdict = acceptance::assess(&plant, &d.diagnostics, Some((&d.f, &d.l)), &policy);
    verdict
        .rejections
        .extend(acceptance::requested_mismatch(&plant, &d, &spec, &policy));
    if let Some(r) = verdict.rejections.into_iter().next() {
        return Err(in_file(&args.plant, washout_core::Error::Rejected(r)));
    }
    let warnings: Vec<String> = verdict.warnings.iter().map(|w| w.to_string()).collect();
    let mut out = ModelFile::new(d.controller.clone());
    out.f = Some(d.f.clone());
    out.l = Some(d.l.clone());
    out.kind = Some("washout".into());
    out.margins = Some(MarginRecord::new(
        &d.diagnostics.margins,
        d.diagnostics.peak_gain,
        warnings,
    ));
    write_controller(staged, &args.output, &out)?;
    // Printed once the file is in place (a closed pipe cannot interrupt the commit).
    for w in out.margins.iter().flat_map(|m| &m.warnings) {
        eprintln!("warning: {w}");
    }
    print!("{}", report::design(&plant, &d));
    println!("wrote {}", args.output.display());
    Ok(())
}

/// `--method h2`: the modal design (the command's modal options) and LQR with the model's
/// predictor gain as starts, BFGS on J inside `Policy::apply` (washout_core::washout::h2).
fn run_h2(args: &DesignArgs, staged: files::Staged) -> Result<(), Failure> {
    use washout_core::washout::h2::{self, Blocking, Disturbance};
    let file = design_plant(&args.plant)?;
    let plant = file.system;
    let rho = args.effort_weight;
    let (Some(k), Some(noise_cov)) = (file.k, file.noise_cov) else {
        return Err(Failure::input(format!(
            "{}: --method h2 needs an identified model with `k` and `noise_cov` (washout identify writes them)",
            args.plant.display()
        )));
    };
    if !plant.is_discrete() {
        return Err(Failure::input(format!(
            "{}: --method h2 designs for discrete-time models",
            args.plant.display()
        )));
    }
    let dist = Disturbance { k, noise_cov };
    let blocking = match args.blocking {
        BlockingArg::Single => Blocking::Single,
        BlockingArg::Double => Blocking::Double,
    };
    let policy = acceptance::Policy::apply();
    let modal = design_named(&plant, &spec(args, &plant)?);
    let mut starts = Vec::new();
    let mut modal_cost = None;
    if let Ok(d) = &modal {
        modal_cost = h2::loop_cost(&plant, &dist, rho, &d.controller).ok();
        starts.push(h2::Start {
            name: "modal".into(),
            f: d.f.clone(),
            l: d.l.clone(),
        });
    }
    if let Ok(s) = h2::lqr_start(&plant, &dist, rho) {
        starts.push(s);
    }
    // The double zero amplifies high frequencies more for the same gains (Q₁ ~ (I − A)⁻²):
    // as in the experiment, its modal start has the state weight cut 3× until it passes.
    let h2_spec = h2::Spec::new(rho, blocking).with_policy(policy);
    if blocking == Blocking::Double {
        let base = spec(args, &plant)?;
        if let StateFeedbackChoice::Modal(ModalSpec {
            select,
            target: ModalTarget::Lqr { q, r },
        }) = &base.state_feedback
        {
            let cut_modal = (1..9).filter_map(|k| {
                let weight = q * 3f64.powi(-k);
                let cut = DesignSpec {
                    state_feedback: StateFeedbackChoice::Modal(ModalSpec {
                        select: select.clone(),
                        target: ModalTarget::Lqr { q: weight, r: *r },
                    }),
                    observer: base.observer.clone(),
                };
                design_named(&plant, &cut).ok().map(|d| h2::Start {
                    name: format!("modal, state weight {weight:.3}"),
                    f: d.f,
                    l: d.l,
                })
            });
            starts.extend(h2::first_admissible(&plant, &dist, &h2_spec, cut_modal));
        }
    }
    let d = h2::design(&plant, &dist, &h2_spec, &starts).map_err(|e| in_file(&args.plant, e))?;
    let mut out = ModelFile::new(d.controller.clone());
    out.f = Some(d.f.clone());
    out.l = Some(d.l.clone());
    out.kind = Some("washout".into());
    out.margins = Some(MarginRecord::new(
        &d.diagnostics.margins,
        d.diagnostics.peak_gain,
        Vec::new(),
    ));
    write_controller(staged, &args.output, &out)?;
    let wd = washout::WashoutDesign {
        controller: d.controller.clone(),
        f: d.f.clone(),
        l: d.l.clone(),
        diagnostics: d.diagnostics.clone(),
    };
    print!("{}", report::design(&plant, &wd));
    println!(
        "H2 design ({}), rho = {rho}: J = var y + rho var u = {:.4e} (var y {:.4e}, var u {:.4e}) from the {} start",
        blocking.name(),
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
    match (&modal, modal_cost) {
        (Ok(_), Some(c)) => println!(
            "modal washout design, K(1) = 0 (the command's modal options): J = {:.4e} (var y {:.4e}, var u {:.4e})",
            c.total, c.output, c.effort
        ),
        (Err((part, e)), _) => println!("modal design: {part}: {e}"),
        _ => println!("modal design: its closed loop is not stable, J is infinite"),
    }
    println!("wrote {}", args.output.display());
    Ok(())
}
