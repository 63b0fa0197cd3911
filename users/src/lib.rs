//! Simulated users: what a person watching the robot would want, and how they would say it.
//!
//! * [`target`]: a seeded user is a target PDP trajectory over the episode — smooth, inside
//!   each PDP's range, and correlated across PDPs the way one person's wishes are (one mood
//!   moves several PDPs together).
//! * [`teacher`]: the partial-preference teacher watches the episode and, at moments it picks,
//!   names *some* PDPs, each with its own probability, saying increase / keep / decrease
//!   toward its target, with B-Pref's irrationalities (a wrong direction with probability
//!   `ε_mistake`, no answer with probability `ε_skip`, "keep" inside a tolerance).
//!
//! Plain structs and functions, seeded and deterministic; the user node that moves their
//! feedback over the pipeline is a thin adapter elsewhere.

pub mod node;
pub mod target;
pub mod teacher;

pub use target::{TargetTrajectory, Wish};
pub use teacher::{PartialTeacher, PartialTeacherConfig, TeacherCounts};

/// What can go wrong building a user.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UserError {
    /// A wish or setting that cannot be used.
    #[error("{0}")]
    Invalid(String),
}
