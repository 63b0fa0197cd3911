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
    /// Settings that cannot be used.
    #[error("invalid setting: {0}")]
    Config(String),
    /// A tensor failure inside a network.
    #[error("numerical failure: {0}")]
    Numerical(#[from] candle_core::Error),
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
