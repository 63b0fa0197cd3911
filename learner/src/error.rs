//! Errors of the learner.

use std::path::PathBuf;

/// Why a feedback item was refused. Nothing refused ever reaches the log or the model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FeedbackError {
    /// A number that is NaN or infinite.
    #[error("{field} is {value}, expected a finite number")]
    NotFinite {
        /// The field (`t`, `observed["2"]`).
        field: String,
        /// The value.
        value: f64,
    },
    /// A time outside the episode.
    #[error("t = {t} s is outside the episode [0, {duration}] s")]
    TimeOutsideEpisode {
        /// The time given.
        t: f64,
        /// The episode's duration.
        duration: f64,
    },
    /// A key that is not a PDP index of this domain.
    #[error("observed[\"{key}\"] is not a PDP: this domain has PDPs 0 to {last}")]
    UnknownPdp {
        /// The key given.
        key: String,
        /// The last valid index.
        last: usize,
    },
    /// A target outside its PDP's range.
    #[error("observed[\"{index}\"] ({name}) = {value} is outside its range [{low}, {high}]")]
    OutOfRange {
        /// PDP index.
        index: usize,
        /// PDP name.
        name: String,
        /// The value.
        value: f64,
        /// Lower bound.
        low: f64,
        /// Upper bound.
        high: f64,
    },
    /// An item that names no PDP.
    #[error("the feedback names no PDP")]
    Empty,
    /// A direction (increase/keep/decrease) where the run's PDP values at `t` are unknown.
    #[error(
        "observed[\"{index}\"] is a direction, but the run's PDP values at t = {t} s are unknown"
    )]
    NoRunState {
        /// PDP index.
        index: usize,
        /// The time.
        t: f64,
    },
}

/// What can go wrong with the feedback log, the model or its inputs.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LearnerError {
    /// A feedback item was refused.
    #[error(transparent)]
    Feedback(#[from] FeedbackError),
    /// A line of a feedback file was refused.
    #[error("{path}, line {line}: {reason}")]
    FeedbackLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Why (in the message, not as a source: an error chain would say it twice).
        reason: Box<LearnerError>,
    },
    /// A line that is not the JSON of a feedback item.
    #[error(
        "not a feedback item ({0}); expected {{\"t\": <seconds>, \"observed\": {{\"<PDP index>\": <value or \"increase\"/\"keep\"/\"decrease\">}}}}"
    )]
    Parse(String),
    /// Reading or writing a file failed.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A PDP space that cannot be used.
    #[error("invalid PDP space: {0}")]
    Space(String),
    /// A model setting or input that cannot be used.
    #[error("invalid model input: {0}")]
    Model(String),
    /// A numerical failure inside the model (for example a matrix that lost positive
    /// definiteness).
    #[error("numerical failure: {0}")]
    Numerical(#[from] candle_core::Error),
}

impl LearnerError {
    /// Wraps an I/O error with the action and the file.
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            action,
            path: path.into(),
            source,
        }
    }
}
