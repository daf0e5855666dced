use std::path::PathBuf;

/// Everything that can go wrong when building a model or calling an algorithm with bad input.
/// Numerical outcomes of a solve are reported in status values, not here.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The URDF file could not be read or parsed.
    #[error("cannot read URDF '{path}': {message}")]
    UrdfRead {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The URDF parsed but describes something the model cannot hold.
    #[error("invalid URDF: {0}")]
    Urdf(String),
    /// No frame has this name.
    #[error(
        "unknown frame '{name}' (the model has {known} frames; `preimpact frames` lists them)"
    )]
    UnknownFrame {
        /// The name asked for.
        name: String,
        /// How many frames there are.
        known: usize,
    },
    /// An input has the wrong number of elements.
    #[error("{what}: expected {required} values, got {input}")]
    SizeMismatch {
        /// Which input.
        what: &'static str,
        /// Its length.
        input: usize,
        /// The length required.
        required: usize,
    },
    /// An index past the end of what it indexes.
    #[error("{what} {index} is out of range (there are {len})")]
    IndexOutOfRange {
        /// Which index.
        what: &'static str,
        /// The index given.
        index: usize,
        /// How many there are.
        len: usize,
    },
    /// An input holds NaN or ±∞.
    #[error("{what}[{index}] is not finite ({value})")]
    NotFinite {
        /// Which input.
        what: &'static str,
        /// 0-based element index.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// The mass matrix could not be factorised.
    #[error("mass matrix is not positive definite (pivot {index} is {value})")]
    NotPositiveDefinite {
        /// Row of the failing pivot.
        index: usize,
        /// The pivot's value.
        value: f64,
    },
    /// `M⁻¹` was asked for before the current mass matrix was factorised.
    #[error("the mass matrix has not been factorised since it last changed (call compute_mass_cholesky)")]
    NotFactorised,
    /// A scalar argument outside its domain.
    #[error("{what} is {value}; expected {expected}")]
    OutOfRange {
        /// Which argument.
        what: &'static str,
        /// The value given.
        value: f64,
        /// The domain, in words.
        expected: &'static str,
    },
    /// An optimisation problem or controller set-up that cannot be built as given.
    #[error("invalid problem: {0}")]
    InvalidProblem(String),
    /// A payload that no rigid body can have.
    #[error("invalid payload: {0}")]
    InvalidPayload(String),
    /// A recording file is unreadable or malformed.
    #[error("{path}:{line}: {message}")]
    Recording {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0: the file as a whole).
        line: usize,
        /// What is wrong there.
        message: String,
    },
}
