//! The plant dynamic parameters of a domain, as the learner sees them.

use auc_ipc::PdpSpec;
use serde::{Deserialize, Serialize};

use crate::LearnerError;

/// The PDPs of a domain and the episode feedback refers to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PdpSpace {
    /// The PDPs, by index.
    pub axes: Vec<PdpSpec>,
    /// Length of the episode (s); feedback times lie in `[0, duration]`.
    pub episode_duration: f64,
}

impl PdpSpace {
    /// A space of `dims` unnamed, unbounded PDPs (`pdp0`, `pdp1`, ...) with unit steps.
    pub fn unbounded(dims: usize, episode_duration: f64) -> Self {
        Self {
            axes: (0..dims).map(PdpSpec::unbounded).collect(),
            episode_duration,
        }
    }

    /// Number of PDPs.
    pub fn dims(&self) -> usize {
        self.axes.len()
    }

    /// Checks that the space is usable.
    ///
    /// # Errors
    /// [`LearnerError::Space`] naming the problem.
    pub fn validate(&self) -> Result<(), LearnerError> {
        if self.axes.is_empty() {
            return Err(LearnerError::Space("no PDPs".into()));
        }
        if !(self.episode_duration.is_finite() && self.episode_duration > 0.0) {
            return Err(LearnerError::Space(format!(
                "episode duration must be positive and finite, got {}",
                self.episode_duration
            )));
        }
        for (i, a) in self.axes.iter().enumerate() {
            if a.low.is_nan() || a.high.is_nan() || a.low >= a.high {
                return Err(LearnerError::Space(format!(
                    "PDP {i} ({}) has an empty range [{}, {}]",
                    a.name, a.low, a.high
                )));
            }
            if !(a.step.is_finite() && a.step > 0.0 && a.default.is_finite()) {
                return Err(LearnerError::Space(format!(
                    "PDP {i} ({}) needs a positive finite step and a finite default",
                    a.name
                )));
            }
        }
        Ok(())
    }
}
