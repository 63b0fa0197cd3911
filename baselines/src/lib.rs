//! The preference-based RL baselines of the thesis's comparison (§4, §5), after
//! `../shared/PBRL.md` (B-Pref, SURF and Meta-Reward-Net's repositories, value by value).
//!
//! * [`teacher`]: B-Pref's scripted teacher — segment pairs labelled by their return with the
//!   skip and equal thresholds, myopic weights, a rational or Bradley–Terry choice and mistakes,
//!   every query counted — judging the return **biased toward the user**: the task reward less
//!   the squared distance of the PDPs the behaviour shows from the simulated user's target.
//!
//! Plain structs and functions, seeded and deterministic.

pub mod teacher;

pub use teacher::{Label, Labelled, Segment, Teacher, TeacherConfig};

/// What can go wrong in a baseline.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BaselineError {
    /// A setting or an input that cannot be used, named.
    #[error("{0}")]
    Invalid(String),
}
