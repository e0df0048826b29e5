//! Errors of the identification crate.

/// Identification errors: each names what is wrong and, where it helps, what is needed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IdentError {
    /// Not enough samples for the horizons (or the order).
    #[error("too few samples: {have} given, {need} needed ({why})")]
    TooShort { have: usize, need: usize, why: String },
    /// A channel that does not vary (after removing its mean).
    #[error("channel `{0}` is constant: nothing to identify from it")]
    Constant(String),
    /// A NaN or infinity in the data.
    #[error("non-finite value in `{column}` at sample {sample}")]
    NonFinite { column: String, sample: usize },
    /// A size beyond what the crate accepts before allocating for it (memory and time grow
    /// with it): `what` is `value`, at most `limit` allowed.
    #[error("{what} is {value}, more than the limit {limit} ({why})")]
    TooLarge {
        what: String,
        value: String,
        limit: usize,
        why: String,
    },
    /// Requested order or horizons that do not fit together.
    #[error("invalid settings: {0}")]
    Settings(String),
    /// A covariance that should be positive definite is not (e.g. input not exciting).
    #[error("singular covariance: {0}")]
    SingularCovariance(String),
    /// Sizes of inputs/outputs that do not match.
    #[error("dimension mismatch: {0}")]
    Dimension(String),
    /// A CSV file problem, with the row (1-based, header = row 1) and column where known.
    #[error("{0}")]
    Csv(String),
    /// A failure inside the crate that is not about the data (a worker thread that stopped).
    #[error("internal error: {0}")]
    Internal(String),
    /// An error of the core library.
    #[error(transparent)]
    Core(#[from] washout_core::Error),
}

pub type Result<T> = std::result::Result<T, IdentError>;

impl IdentError {
    /// Whether the mathematics says no (a singular covariance, or a core error that is
    /// [`washout_core::Error::is_numerical`]) rather than the input being unusable: the command
    /// line's exit status 1 against 2, Python's `NumericalError` against `InputError`.
    pub fn is_numerical(&self) -> bool {
        match self {
            IdentError::Core(c) => c.is_numerical(),
            IdentError::SingularCovariance(_) => true,
            _ => false,
        }
    }
}
