//! `washout console`: the operator console in the browser (a thin shell over washout-console).

use crate::fail::Failure;
use crate::files;
use clap::{Args, ValueEnum};
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use washout_console::{bootstrap_force_controller, ActuatorKind, ConsoleConfig, ControllerInfo, Driver, SessionConfig};

#[derive(Clone, Copy, ValueEnum)]
pub enum ActuatorArg {
    /// The mouse position is the cart's position command.
    Servo,
    /// The mouse position is a force along the rail (the paper's experiment).
    Force,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum OperatorArg {
    /// The person at the mouse.
    Human,
    /// The reference simulated operator of docs/operator.md (force actuator).
    Simulated,
}

#[derive(Args)]
pub struct ConsoleArgs {
    /// Address to listen on (loopback by default: only this machine can connect).
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// Port to listen on (0 picks a free one).
    #[arg(long, default_value_t = 8050)]
    port: u16,
    /// Folder of the session files (CSV of every sample, metrics JSON).
    #[arg(long, default_value = "sessions")]
    sessions: PathBuf,
    /// Most sessions (browser tabs) at once; further tabs are refused with a message.
    #[arg(long, default_value_t = 4)]
    max_sessions: usize,
    /// Seed of the random streams (session k uses seed + k).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Actuator a session starts with.
    #[arg(long, value_enum, default_value = "servo")]
    actuator: ActuatorArg,
    /// Who operates when a session starts.
    #[arg(long, value_enum, default_value = "human")]
    operator: OperatorArg,
    /// Rail angle α a session starts with (rad).
    #[arg(long, default_value_t = 0.18, allow_negative_numbers = true)]
    alpha: f64,
    /// A washout controller (JSON, dt = 0.02, θ in, u out, designed for --actuator) that
    /// sessions start with.
    #[arg(long, value_name = "FILE")]
    controller: Option<PathBuf>,
    /// Least recorded time for identify and redesign (s).
    #[arg(long, default_value_t = 20.0)]
    min_record: f64,
    /// A web origin (scheme://host[:port]) besides the console's own whose pages may open
    /// sessions; repeatable. Requests from any other page's origin are refused.
    #[arg(long, value_name = "URL")]
    allow_origin: Vec<String>,
    /// Longest wait for a request's headers (s); a connection that sends half a request, or
    /// nothing, is closed after it.
    #[arg(long, default_value_t = 5.0, value_name = "SECONDS")]
    header_timeout: f64,
}

pub fn run(args: ConsoleArgs) -> Result<(), Failure> {
    #[cfg(unix)]
    // SAFETY: setting a signal disposition at startup, before the server's threads exist.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_IGN);
    }
    if !(args.alpha.is_finite() && args.alpha.abs() <= 0.5) {
        return Err(Failure::input(format!("--alpha {} is outside ±0.5 rad", args.alpha)));
    }
    if args.max_sessions == 0 {
        return Err(Failure::input("--max-sessions must be at least 1"));
    }
    if !(args.min_record.is_finite() && (2.0..=600.0).contains(&args.min_record)) {
        return Err(Failure::input("--min-record must be between 2 and 600 s"));
    }
    if !(args.header_timeout.is_finite() && (0.1..=600.0).contains(&args.header_timeout)) {
        return Err(Failure::input("--header-timeout must be between 0.1 and 600 s"));
    }
    let allowed_origins = args
        .allow_origin
        .iter()
        .map(|o| washout_console::access::parse_origin(o))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| Failure::input(e.to_string()))?;
    let mut session = SessionConfig {
        actuator: match args.actuator {
            ActuatorArg::Servo => ActuatorKind::Servo,
            ActuatorArg::Force => ActuatorKind::Force,
        },
        driver: match args.operator {
            OperatorArg::Human => Driver::Human,
            OperatorArg::Simulated => Driver::Simulated,
        },
        alpha: args.alpha,
        seed: args.seed,
        ..Default::default()
    };
    session.redesign.min_record_s = args.min_record;
    let mut controllers = Vec::new();
    match bootstrap_force_controller(args.seed, &session.redesign) {
        Ok(c) => controllers.push(Arc::new(c)),
        Err(e) => eprintln!("warning: no initial controller for the simulated operator: {e}"),
    }
    if let Some(path) = &args.controller {
        let file = files::read_model(path)?;
        let c = ControllerInfo::from_controller(
            file.system,
            session.actuator,
            format!("from {}", path.display()),
            session.h,
        )
        .map_err(|e| Failure::input(format!("{}: {e}", path.display())))?;
        controllers.push(Arc::new(c));
    }
    // Last of the checks: it creates the folder when it is missing.
    // The folders it creates (the missing ancestors too) are removed again on a failed start.
    let mut created = Vec::new();
    let mut d = args.sessions.as_path();
    while !d.as_os_str().is_empty() && std::fs::symlink_metadata(d).is_err() {
        created.push(d.to_path_buf());
        d = d.parent().unwrap_or(Path::new(""));
    }
    let remove_created = move || {
        for d in &created {
            let _ = std::fs::remove_dir(d);
        }
    };
    if let Err(e) = washout_console::recorder::prepare_dir(&args.sessions) {
        remove_created();
        return Err(Failure::input(format!("--sessions {}: {e}", args.sessions.display())));
    }
    let cfg = ConsoleConfig {
        sessions_dir: args.sessions.clone(),
        max_sessions: args.max_sessions,
        session,
        controllers,
        allowed_origins,
        header_read_timeout: std::time::Duration::from_secs_f64(args.header_timeout),
        ..Default::default()
    };
    let addr = SocketAddr::new(args.host, args.port);
    let sessions = args.sessions.display().to_string();
    let loopback = args.host.is_loopback();
    washout_console::run_blocking(addr, cfg, move |bound| {
        if !loopback {
            eprintln!("warning: listening on {bound}: anyone who can reach this address can drive sessions");
        }
        println!(
            "washout console: open http://{bound}/ in a browser (sessions are written to {sessions}/; Ctrl-C stops)"
        );
    })
    .map_err(|e| {
        // Leave no empty folder behind a failed start.
        remove_created();
        Failure::input(format!("cannot serve on {addr}: {e}"))
    })
}
