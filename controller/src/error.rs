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
    /// A setting that cannot be used: its key, its value and what it must be.
    #[error("invalid setting: {0}")]
    Setting(#[from] auc_ipc::SettingError),
    /// Two things that must agree in size do not.
    #[error("{what}: {expected} expected, {got} given")]
    Mismatch {
        /// What is counted (PDPs, actuators, PDP ranges).
        what: &'static str,
        /// The count the other side has.
        expected: usize,
        /// The count given.
        got: usize,
    },
    /// An input entry that is not a finite number.
    #[error("{what}[{index}] = {value} is not finite")]
    NotFinite {
        /// The input.
        what: &'static str,
        /// The entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A trajectory or command profile that cannot be followed (the rule it breaks).
    #[error("the trajectory cannot be followed: {0}")]
    Trajectory(&'static str),
    /// Fewer transitions in the replay buffer than a batch takes.
    #[error("the buffer holds {have} transitions, a batch needs {need}")]
    TooFewTransitions {
        /// Transitions held.
        have: usize,
        /// The batch size.
        need: usize,
    },
    /// What a plant or a reward the controller was handed reported (the simulator behind a
    /// plant, a learned reward).
    #[error("{what}: {source}")]
    External {
        /// Who reported it.
        what: &'static str,
        /// Its error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A value that cannot be written as JSON.
    #[error("writing JSON: {0}")]
    Json(#[from] serde_json::Error),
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

impl ControllerError {
    /// What `what` (a plant's simulator, a learned reward) reported.
    pub fn external(
        what: &'static str,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Self::External {
            what,
            source: Box::new(source),
        }
    }
}
