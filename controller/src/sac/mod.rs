//! Soft actor-critic (Haarnoja et al. 2018, with the automatic temperature of the 2019 version):
//! a tanh-squashed Gaussian actor, twin Q critics with Polyak-averaged targets, a learned
//! temperature, a replay buffer and running observation normalisation.
//!
//! Everything random comes from one seeded ChaCha generator (network initialisation, action
//! noise, minibatches), so a run is reproducible for a seed; a checkpoint holds the networks,
//! the optimisers' moments, the replay buffer, the normaliser and the generator's position, so
//! training resumed from it continues exactly as the uninterrupted run would.

mod agent;
pub mod buffer;
mod checkpoint;
pub mod nets;
pub mod point_mass;
pub mod policy;
mod train;

pub use agent::{Batch, Relabel, UpdateStats};
pub(crate) use checkpoint::{create_dir, read_json, write_json};
pub use train::{EpisodeReport, TrainerState, train};

use auc_ipc::SettingError;
use auc_ipc::setting;
use candle_core::{Device, Var};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::ControllerError;
use buffer::{ReplayBuffer, RunningNorm};
use nets::{Adam, Mlp};

/// An environment SAC can train on: actions are in `[-1, 1]` per entry (the environment maps
/// them to its own ranges).
pub trait ControlEnv {
    /// Observation width.
    fn observation_dim(&self) -> usize;
    /// Action width.
    fn action_dim(&self) -> usize;
    /// Starts an episode.
    ///
    /// # Errors
    /// Whatever the environment reports.
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError>;
    /// Applies an action.
    ///
    /// # Errors
    /// Whatever the environment reports.
    fn step(&mut self, action: &[f64]) -> Result<EnvStep, ControllerError>;
    /// A task-specific figure of the episode just finished, for reports (the behaviour tasks:
    /// the mean absolute velocity-tracking error).
    fn episode_summary(&self) -> Option<f64> {
        None
    }
}

/// One environment step.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvStep {
    /// The next observation.
    pub observation: Vec<f64>,
    /// The reward.
    pub reward: f64,
    /// The episode reached a terminal state (no bootstrapping from it).
    pub terminal: bool,
    /// The episode was cut by a time limit (bootstrapping continues).
    pub truncated: bool,
}

/// SAC's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Hidden layer widths of every network.
    pub hidden: Vec<usize>,
    /// Minibatch size.
    pub batch_size: usize,
    /// Replay capacity (transitions).
    pub buffer_capacity: usize,
    /// Discount.
    pub gamma: f64,
    /// Polyak coefficient of the target critics.
    pub tau: f64,
    /// Step size of the actor and critics (and of the temperature unless
    /// `alpha_learning_rate` is set).
    pub learning_rate: f64,
    /// Step size of the temperature (B-Pref's `alpha_lr`); `None`: `learning_rate`.
    pub alpha_learning_rate: Option<f64>,
    /// Initial temperature α.
    pub initial_alpha: f64,
    /// Target entropy (default `−action_dim`).
    pub target_entropy: Option<f64>,
    /// Environment steps with uniform random actions before learning starts.
    pub learning_starts: usize,
    /// Normalise observations with running statistics.
    pub normalize_observations: bool,
    /// Clip of normalised observations.
    pub observation_clip: f64,
    /// Seed of every random draw.
    pub seed: u64,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            batch_size: 256,
            buffer_capacity: 1_000_000,
            gamma: 0.99,
            tau: 0.005,
            learning_rate: 3e-4,
            alpha_learning_rate: None,
            initial_alpha: 1.0,
            target_entropy: None,
            learning_starts: 1000,
            normalize_observations: true,
            observation_clip: 10.0,
            seed: 0,
        }
    }
}

impl SacConfig {
    /// The temperature's step size: `alpha_learning_rate`, or the networks' `learning_rate`.
    pub fn temperature_learning_rate(&self) -> f64 {
        self.alpha_learning_rate.unwrap_or(self.learning_rate)
    }

    /// Checks every setting (keys relative to the `[sac]` section).
    ///
    /// # Errors
    /// The first setting that cannot be used.
    pub fn validate(&self) -> Result<(), SettingError> {
        for (i, &width) in self.hidden.iter().enumerate() {
            let key = format!("hidden[{i}]");
            setting::at_least(&key, width, 1)?;
            if width > MAX_HIDDEN_WIDTH {
                return Err(SettingError::new(
                    key,
                    width,
                    format!("must be at most {MAX_HIDDEN_WIDTH}"),
                ));
            }
        }
        setting::at_least("batch_size", self.batch_size, 1)?;
        setting::at_least("buffer_capacity", self.buffer_capacity, self.batch_size)?;
        setting::within("gamma", self.gamma, 0.0, 1.0)?;
        setting::fraction("tau", self.tau)?;
        setting::positive("learning_rate", self.learning_rate)?;
        if let Some(rate) = self.alpha_learning_rate {
            setting::positive("alpha_learning_rate", rate)?;
        }
        setting::positive("initial_alpha", self.initial_alpha)?;
        if let Some(entropy) = self.target_entropy {
            setting::finite("target_entropy", entropy)?;
        }
        setting::positive("observation_clip", self.observation_clip)?;
        Ok(())
    }
}

/// The agent.
#[derive(Debug)]
pub struct Sac {
    config: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    actor: Mlp,
    q1: Mlp,
    q2: Mlp,
    q1_target: Mlp,
    q2_target: Mlp,
    log_alpha: Var,
    actor_opt: Adam,
    critic_opt: Adam,
    alpha_opt: Adam,
    buffer: ReplayBuffer,
    norm: RunningNorm,
    rng: ChaCha8Rng,
    updates: u64,
    device: Device,
}

const GIB: f64 = (1u64 << 30) as f64;
/// The most memory a replay buffer may take (`buffer_capacity` × the transition's size).
pub const MAX_REPLAY_BYTES: f64 = 16.0 * GIB;
/// The widest hidden layer the settings accept.
pub const MAX_HIDDEN_WIDTH: usize = 16_384;

const LOG_STD_MIN: f64 = -20.0;
const LOG_STD_MAX: f64 = 2.0;

/// The mean of a value over a slice, for reports.
pub fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        0.0
    } else {
        values.iter().sum::<f64>() / values.len() as f64
    }
}
