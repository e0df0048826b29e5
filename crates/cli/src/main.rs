//! The `washout` command-line tool: a thin shell over `washout-core` (docs/formats.md).
//!
//! Errors go to stderr as one line `error: …`; exit status 2 for bad usage or bad input,
//! 1 for a numerical failure, 0 on success. Output files are written atomically.

mod compare;
mod console;
mod design;
mod experiment;
mod fail;
mod files;
mod identify;
mod inspect;
mod numbers;
mod poles;
mod report;

use clap::{Parser, Subcommand};

/// Washout controllers for operator-support control.
#[derive(Parser)]
#[command(name = "washout", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Design a washout controller for a plant model (Theorems 1/2 of the paper).
    Design(design::DesignArgs),
    /// Identify a model from input-output data (CSV) with SSARX, closed-loop capable
    /// (paper Section IV.A), and validate it.
    Identify(identify::IdentifyArgs),
    /// Validate a model on held-out data: simulation fit from least-squares initial states,
    /// K-step prediction fits, residual tests, and a plot.
    Compare(compare::CompareArgs),
    /// The paper's Section V in simulation: manual control, initial and tuned washout
    /// controllers (and the conventional comparator), over a Monte Carlo of runs.
    Experiment(experiment::ExperimentArgs),
    /// The operator console: balance the pendulum in the browser with washout support, record,
    /// identify and redesign (a local web server).
    Console(console::ConsoleArgs),
    /// Show poles, DC gain and the washout check of a model or controller (with --plant: the
    /// loop diagnostics too).
    Inspect(inspect::InspectArgs),
}

/// Restores the default SIGPIPE action, so that `washout … | head` ends quietly instead of
/// panicking on a closed pipe (Rust ignores SIGPIPE by default).
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: setting a signal disposition to SIG_DFL at startup, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() {
    default_sigpipe();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                let _ = e.print();
                std::process::exit(if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                    2
                } else {
                    0
                });
            }
            // clap puts the details on the following lines (e.g. the names of the missing
            // arguments, a "tip:"): keep everything before the usage block, as one line.
            let text = e.to_string();
            let parts: Vec<&str> = text
                .lines()
                .map(str::trim)
                .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
                .filter(|l| !l.is_empty())
                .collect();
            let joined = parts.join(" ");
            let msg = joined.trim_start_matches("error: ");
            let msg = if msg.is_empty() { "invalid arguments" } else { msg };
            eprintln!("error: {msg} (see --help)");
            std::process::exit(2);
        }
    };
    let result = match cli.command {
        Command::Design(args) => design::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Identify(args) => identify::run(args),
        Command::Compare(args) => compare::run(args),
        Command::Experiment(args) => experiment::run(args),
        Command::Console(args) => console::run(args),
    };
    if let Err(f) = result {
        eprintln!("error: {}", f.message);
        std::process::exit(f.code);
    }
}
