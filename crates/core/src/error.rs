//! The one error type of the core library.
//!
//! Every fallible routine returns [`Result`]; nothing in the core panics on user input.
//! Variants carry the numbers a user needs to see *why* (a distance, a condition estimate,
//! the offending pole), so the command line can print one line that explains the refusal.

use nalgebra::Complex;

/// Errors of the core library.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Matrix or vector sizes do not fit together.
    #[error("dimension mismatch: {0}")]
    Dimension(String),
    /// A NaN or an infinity where a finite number is required.
    #[error("non-finite value (NaN or Inf) in {0}")]
    NonFinite(String),
    /// A sampling time that is not a positive finite number, or two systems with different ones.
    #[error("sampling time: {0}")]
    SamplingTime(String),
    /// An operation defined only for continuous (or only for discrete) systems.
    #[error("wrong time domain: {0}")]
    Domain(String),
    /// A matrix that must be inverted is singular or too ill-conditioned to trust.
    #[error("singular matrix: {what} (reciprocal condition {rcond:.3e})")]
    Singular { what: String, rcond: f64 },
    /// Theorems 1/2: no washout controller exists when A (continuous) or I − A (discrete)
    /// is singular, i.e. the plant has a pole at s = 0 / z = 1; near-singular is rejected too.
    #[error(
        "no washout controller exists: the plant has a pole at {at} (distance {distance:.3e}, tolerance {tol:.1e})"
    )]
    NoWashout { at: &'static str, distance: f64, tol: f64 },
    /// A pole list with a complex pole whose conjugate is missing.
    #[error("pole list is not closed under conjugation: {0} has no conjugate partner")]
    NonConjugate(Complex<f64>),
    /// A requested pole that is not stable in the system's time domain.
    #[error("requested pole {pole} is not stable ({why})")]
    UnstablePole { pole: Complex<f64>, why: &'static str },
    /// A pole requested more often than the number of inputs (outputs) allows.
    #[error("pole {pole} requested {count} times, at most {max} (the rank of B) can be placed")]
    Multiplicity {
        pole: Complex<f64>,
        count: usize,
        max: usize,
    },
    /// An uncontrollable (unobservable) mode that the request would have to move.
    #[error("{kind} mode at {pole} cannot be moved, but the requested poles do not include it")]
    CannotMove { kind: &'static str, pole: Complex<f64> },
    /// The feedback interconnection is not well posed (I − D₁D₂ singular), or I + Q′D is.
    #[error("ill-posed interconnection: {0}")]
    IllPosed(String),
    /// A matrix the design must invert is singular in absolute terms: its smallest singular
    /// value is below `tol` times the size of the terms it is made of (so rounding in those
    /// terms could make it singular). Used for the well-posedness of Theorems 1/2: I + Q′D,
    /// R = I − A + LDF (R₄ = A − LDF) and I − D̂D.
    #[error(
        "ill-posed: σ_min({what}) = {sigma_min:.3e} against {scale:.3e} for its terms \
         (relative {:.1e}, limit {tol:.0e})",
        sigma_min / scale
    )]
    NearlySingular {
        what: &'static str,
        sigma_min: f64,
        scale: f64,
        tol: f64,
    },
    /// A design that the acceptance policy refuses (see [`crate::washout::acceptance`]).
    #[error("design refused: {0}")]
    Rejected(crate::washout::acceptance::Rejection),
    /// An iteration that did not converge.
    #[error("{what} did not converge after {iterations} iterations")]
    NoConvergence { what: &'static str, iterations: usize },
    /// The Riccati equation has no stabilizing solution (e.g. not stabilizable/detectable).
    #[error("no stabilizing solution: {0}")]
    NotStabilizing(String),
    /// Any other invalid argument, described in words.
    #[error("invalid argument: {0}")]
    Invalid(String),
    /// A malformed model file (JSON of docs/formats.md).
    #[error("model format: {0}")]
    Format(String),
}

/// Text from a user (a file, a flag, a message) as an error quotes it: control characters
/// escaped, so no line break or terminal sequence reaches a one-line error, and at most
/// `max_chars` characters (then `…`).
pub fn quoted(text: &str, max_chars: usize) -> String {
    let mut out = String::new();
    for (i, c) in text.chars().enumerate() {
        if i == max_chars {
            out.push('…');
            break;
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// Result type of the core library.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Whether the mathematics says no (no washout controller, a refused design, a singular
    /// or ill-posed problem, an iteration that failed, an overflow in the computation) rather
    /// than the input being unusable: the command line's exit status 1 against 2, Python's
    /// `NumericalError` against `InputError`.
    pub fn is_numerical(&self) -> bool {
        matches!(
            self,
            Error::NonFinite(_)
                | Error::Singular { .. }
                | Error::NoWashout { .. }
                | Error::CannotMove { .. }
                | Error::IllPosed(_)
                | Error::NearlySingular { .. }
                | Error::Rejected(_)
                | Error::NoConvergence { .. }
                | Error::NotStabilizing(_)
        )
    }
}
