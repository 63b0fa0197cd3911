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
    /// A setting or an input that cannot be used, named.
    #[error("{0}")]
    Invalid(String),
    /// A numerical failure in a network.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// A file that cannot be read or written, named.
    #[error("{0}")]
    Io(String),
}

impl From<candle_core::Error> for BaselineError {
    fn from(error: candle_core::Error) -> Self {
        Self::Numerical(error.to_string())
    }
}
