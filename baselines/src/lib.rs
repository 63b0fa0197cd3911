//! The preference-based RL baselines of the thesis's comparison (§4, §5), after
//! `../shared/PBRL.md` (B-Pref, SURF and Meta-Reward-Net's repositories, value by value).
//!
//! * [`teacher`]: B-Pref's scripted teacher — segment pairs labelled by their return with the
//!   skip and equal thresholds, myopic weights, a rational or Bradley–Terry choice and mistakes,
//!   every query counted — judging the return **biased toward the user**: the task reward less
//!   the squared distance of the PDPs the behaviour shows from the simulated user's target.
//! * [`reward`]: the learned reward — an ensemble of MLPs on (observation, action) trained by
//!   the Bradley–Terry cross-entropy over summed segment rewards — with query selection
//!   (uniform, disagreement, entropy), SURF's pool of unlabelled pairs and its checkpoint.
//! * [`pbrl`]: B-Pref's training loop, and the methods on it — PEBBLE, SURF, Meta-Reward-Net
//!   and SAC on the task reward — each one [`PbrlMethod`].
//! * [`biased`]: the environment the teacher judges, biased toward the user's target.
//!
//! Plain structs and functions, seeded and deterministic.

pub mod biased;
pub mod checkpoint;
pub mod entropy;
pub mod mrn;
pub mod pbrl;
pub mod reward;
pub mod teacher;

pub use pbrl::{
    EpisodeLog, Evaluation, Method, MrnConfig, Pbrl, PbrlConfig, PbrlMethod, PreferenceEnv,
    RunProgress, TimeSplit,
};
pub use reward::{LearnReport, RewardConfig, RewardModel, Selection, SurfConfig};
pub use teacher::{Label, Labelled, Segment, Teacher, TeacherConfig, TeacherCounts};

/// What can go wrong in a baseline.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BaselineError {
    /// A setting that cannot be used: its key, its value and what it must be.
    #[error("{0}")]
    Setting(#[from] auc_ipc::SettingError),
    /// Two things that must agree in size do not.
    #[error("{what}: {expected} expected, {got} given")]
    Mismatch {
        /// What is counted, and where.
        what: String,
        /// The size the other side has.
        expected: usize,
        /// The size given.
        got: usize,
    },
    /// An input value that is not a finite number (a distance: not a finite number ≥ 0).
    #[error("{what} is {value}")]
    NotFinite {
        /// Which value.
        what: String,
        /// The value.
        value: f64,
    },
    /// A rule an input breaks.
    #[error("{0}")]
    Rule(&'static str),
    /// A method name no method has.
    #[error("unknown method {0:?}: expected pebble, surf, mrn or sac")]
    UnknownMethod(String),
    /// An error of one part of an input (a pair, a query, an episode of a checkpoint).
    #[error("{part}: {error}")]
    In {
        /// The part.
        part: String,
        /// What is wrong with it.
        error: Box<BaselineError>,
    },
    /// A file whose contents cannot be used: the file, and what is wrong in it.
    #[error("{}: {problem}", path.display())]
    BadFile {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong, naming the field.
        problem: String,
    },
    /// A file that cannot be read or written.
    #[error("{action} {}: {message}", path.display())]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file.
        path: std::path::PathBuf,
        /// The system's message.
        message: String,
    },
    /// A numerical failure in a network, or the agent's.
    #[error("numerical failure: {0}")]
    Numerical(String),
}

impl BaselineError {
    /// This error, as one of part `part` of an input.
    #[must_use]
    pub fn within(self, part: impl Into<String>) -> Self {
        Self::In {
            part: part.into(),
            error: Box::new(self),
        }
    }

    /// Sizes that should agree and do not.
    pub fn mismatch(what: impl Into<String>, expected: usize, got: usize) -> Self {
        Self::Mismatch {
            what: what.into(),
            expected,
            got,
        }
    }

    /// A value that is not finite.
    pub fn not_finite(what: impl Into<String>, value: impl Into<f64>) -> Self {
        Self::NotFinite {
            what: what.into(),
            value: value.into(),
        }
    }

    /// The file `path` holds something unusable.
    pub fn bad_file(path: &std::path::Path, problem: impl std::fmt::Display) -> Self {
        Self::BadFile {
            path: path.to_path_buf(),
            problem: problem.to_string(),
        }
    }
}

impl From<candle_core::Error> for BaselineError {
    fn from(error: candle_core::Error) -> Self {
        Self::Numerical(error.to_string())
    }
}
