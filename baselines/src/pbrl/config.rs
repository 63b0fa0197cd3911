//! A run's settings: the method, the schedule of B-Pref's loop, and each part's own settings.

use auc_controller::sac::SacConfig;
use auc_ipc::setting;
use serde::{Deserialize, Serialize};

use crate::BaselineError;
use crate::reward::{RewardConfig, Selection, SurfConfig};
use crate::teacher::TeacherConfig;

/// Which baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// PEBBLE (Lee et al. 2021).
    Pebble,
    /// SURF (Park et al. 2022): PEBBLE with pseudo-labels and temporal cropping.
    Surf,
    /// Meta-Reward-Net (Liu et al. 2022): PEBBLE with the bi-level reward update.
    Mrn,
    /// The reference: SAC on the environment's task reward, no teacher (random actions for
    /// the seed steps, then one update per step).
    Sac,
}

impl std::str::FromStr for Method {
    type Err = BaselineError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pebble" => Ok(Self::Pebble),
            "surf" => Ok(Self::Surf),
            "mrn" => Ok(Self::Mrn),
            "sac" => Ok(Self::Sac),
            other => Err(BaselineError::UnknownMethod(other.to_string())),
        }
    }
}

/// MRN's settings (PBRL.md §5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MrnConfig {
    /// A bi-level update every this many steps (walker: 1000).
    pub meta_steps: u64,
    /// Weight of the outer cross-entropy.
    pub outer_weight: f64,
}

impl Default for MrnConfig {
    fn default() -> Self {
        Self {
            meta_steps: 1000,
            outer_weight: 0.1,
        }
    }
}

/// A run's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PbrlConfig {
    /// The method.
    pub method: Method,
    /// Seed of every random draw (SAC, reward model, teacher, queries, episodes).
    pub seed: u64,
    /// Steps of uniform random actions.
    pub seed_steps: u64,
    /// Steps of state-entropy pre-training after them.
    pub unsup_steps: u64,
    /// Steps per judged segment (B-Pref's `size_segment`).
    pub segment: usize,
    /// Queries the run may ask in all (B-Pref's `max_feedback`).
    pub feedback_budget: u64,
    /// Queries per round (B-Pref's `reward_batch`).
    pub per_round: usize,
    /// Steps between feedback rounds (B-Pref's `num_interact`).
    pub interact: u64,
    /// How queries are picked after the first round.
    pub selection: Selection,
    /// Candidates per query for the informed schemes.
    pub large_batch: usize,
    /// Pre-train on the state-entropy reward between the seed steps and the first feedback
    /// (PEBBLE); without it those steps only collect experience with the agent's policy (a run
    /// that fine-tunes a trained agent).
    pub unsupervised: bool,
    /// Neighbour rank of the state-entropy estimate.
    pub knn_k: usize,
    /// SAC updates right after the critics' reset.
    pub reset_updates: usize,
    /// Training episodes kept to draw segments from.
    pub kept_episodes: usize,
    /// The reward ensemble.
    pub reward: RewardConfig,
    /// SURF's settings (used by SURF only).
    pub surf: SurfConfig,
    /// MRN's settings (used by MRN only).
    pub mrn: MrnConfig,
    /// The agent.
    pub sac: SacConfig,
    /// The scripted teacher.
    pub teacher: TeacherConfig,
}

impl Default for PbrlConfig {
    fn default() -> Self {
        Self {
            method: Method::Pebble,
            seed: 0,
            seed_steps: 1000,
            unsup_steps: 9000,
            segment: 50,
            feedback_budget: 100,
            per_round: 10,
            interact: 20_000,
            selection: Selection::Disagreement,
            large_batch: 10,
            unsupervised: true,
            knn_k: 5,
            reset_updates: 100,
            kept_episodes: 100,
            reward: RewardConfig::default(),
            surf: SurfConfig::default(),
            mrn: MrnConfig::default(),
            // B-Pref's walker settings where one CPU core affords them: lr 5e-4, the
            // temperature's 1e-4, α₀ = 0.1; the controller's 2×256 networks and batch 256
            // instead of 2×1024 and 1024.
            sac: SacConfig {
                learning_rate: 5e-4,
                alpha_learning_rate: Some(1e-4),
                initial_alpha: 0.1,
                ..SacConfig::default()
            },
            teacher: TeacherConfig::oracle(),
        }
    }
}

impl PbrlConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`BaselineError::Setting`] naming the setting.
    pub fn validate(&self) -> Result<(), BaselineError> {
        let positive = [
            ("segment", self.segment as u64),
            ("per_round", self.per_round as u64),
            ("interact", self.interact),
            ("large_batch", self.large_batch as u64),
            ("knn_k", self.knn_k as u64),
            ("kept_episodes", self.kept_episodes as u64),
            ("mrn.meta_steps", self.mrn.meta_steps),
        ];
        for (name, value) in positive {
            setting::at_least(name, value as usize, 1)?;
        }
        setting::non_negative("mrn.outer_weight", self.mrn.outer_weight)?;
        self.method.implementation().validate(self)?;
        self.teacher.validate()?;
        Ok(self.sac.validate().map_err(|e| e.within("sac"))?)
    }

    /// Steps per stored segment: the judged `segment` and the method's margin on each side.
    pub fn stored_segment(&self) -> usize {
        self.segment + 2 * self.window()
    }

    /// Steps before the window of the judged segment inside a stored one.
    pub fn window(&self) -> usize {
        self.method.implementation().window(self)
    }
}
