//! Mapping of errors to the one-line message and exit status of docs/formats.md.

use washout_core::Error;

/// A failure to report: the message (one line) and the exit status.
#[derive(Debug)]
pub struct Failure {
    pub message: String,
    pub code: i32,
}

impl Failure {
    /// Bad usage or bad input: exit status 2.
    pub fn input(message: impl Into<String>) -> Self {
        Failure {
            message: one_line(message.into()),
            code: 2,
        }
    }
}

fn one_line(s: String) -> String {
    s.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

impl From<Error> for Failure {
    fn from(e: Error) -> Self {
        // The numbers are fine, the mathematics says no: exit 1. NonFinite too: model files
        // (JSON) and pole lists are finite by the time they reach the core, so a NaN/Inf there
        // is an overflow in the computation, not bad input.
        let code = if e.is_numerical() { 1 } else { 2 };
        Failure {
            message: one_line(e.to_string()),
            code,
        }
    }
}

/// Adds the file name to a core error.
pub fn in_file(path: &std::path::Path, e: Error) -> Failure {
    let mut f = Failure::from(e);
    f.message = format!("{}: {}", path.display(), f.message);
    f
}

/// Maps an identification error: a singular covariance is the mathematics saying no (exit 1),
/// everything else is about the input (exit 2); core errors keep their own mapping.
pub fn ident(e: washout_ident::IdentError) -> Failure {
    if let washout_ident::IdentError::Core(c) = e {
        return Failure::from(c);
    }
    let code = if e.is_numerical() { 1 } else { 2 };
    Failure {
        message: one_line(e.to_string()),
        code,
    }
}
