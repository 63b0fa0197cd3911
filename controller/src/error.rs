//! Errors of the controller.

/// What can go wrong building or running a controller.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ControllerError {
    /// Matrices or vectors that do not fit together.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// A reference model whose `−Am` is not Hurwitz (the slowest eigenvalue's real part).
    #[error("the reference model is not stable: min Re λ(Am) = {0}")]
    Unstable(f64),
    /// The adaptive loop's state left the finite numbers (the value says where); the step was
    /// not taken.
    #[error("the adaptive loop diverged {0}: its state is no longer finite")]
    Diverged(String),
    /// Settings that cannot be used.
    #[error("invalid setting: {0}")]
    Config(String),
    /// A tensor failure inside a network.
    #[error("numerical failure: {0}")]
    Numerical(#[from] candle_core::Error),
    /// A file whose contents cannot be used: a field that does not fit the others.
    #[error("{path}: {problem}")]
    BadFile {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong, naming the field.
        problem: String,
    },
    /// Reading or writing a file failed.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file.
        path: std::path::PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}
