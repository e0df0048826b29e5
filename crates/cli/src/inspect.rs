//! `washout inspect FILE.json [--plant PLANT.json]`

use crate::fail::{in_file, Failure};
use crate::{files, report};
use clap::Args;
use std::path::PathBuf;
use washout_core::washout::{self, acceptance};

#[derive(Args)]
pub struct InspectArgs {
    /// Model or controller (JSON).
    pub file: PathBuf,
    /// Treat FILE as a controller for this plant and show the loop diagnostics.
    #[arg(long)]
    pub plant: Option<PathBuf>,
}

pub fn run(args: InspectArgs) -> Result<(), Failure> {
    let model = files::read_model(&args.file)?;
    print!("{}", report::system(&model).map_err(|e| in_file(&args.file, e))?);
    if let Some(p) = &args.plant {
        let plant = files::read_model(p)?.system;
        let gains = match (&model.f, &model.l) {
            (Some(f), Some(l))
                if f.shape() == (plant.ninputs(), plant.nstates())
                    && l.shape() == (plant.nstates(), plant.noutputs()) =>
            {
                Some((f, l))
            }
            _ => None,
        };
        let diag = washout::diagnostics::diagnose(&plant, &model.system, gains).map_err(|e| in_file(p, e))?;
        print!("{}", report::diagnostics(&diag, plant.domain()));
        // The policy of `washout design` (and of applying a controller, stricter), as a verdict
        // on this loop: inspect only reports, it refuses nothing.
        let washout_kind = washout::check(&model.system).is_ok_and(|c| c.is_washout);
        let keep = washout::gains::ModeSelection::default().keep_near_steady_state;
        for (name, policy) in [
            ("design policy", acceptance::Policy::numerical().with_keep(keep)),
            ("apply policy", acceptance::Policy::apply().with_keep(keep)),
        ] {
            let policy = if washout_kind {
                policy
            } else {
                policy.without_blocking_zero()
            };
            let verdict = acceptance::assess(&plant, &diag, gains, &policy);
            print!("{}", report::verdict(name, &verdict));
        }
    }
    Ok(())
}
