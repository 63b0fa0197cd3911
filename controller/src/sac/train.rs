//! The training loop: whole episodes, one gradient step per environment step.

use serde::{Deserialize, Serialize};

use super::{ControlEnv, Sac};
use crate::ControllerError;

/// Where a training run is, between episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TrainerState {
    /// Environment steps taken.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
}

/// What an episode of training produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeReport {
    /// Episode index.
    pub episode: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Undiscounted return.
    pub episode_return: f64,
    /// Steps in the episode.
    pub length: usize,
    /// The environment's [`ControlEnv::episode_summary`].
    pub summary: Option<f64>,
}

/// Trains whole episodes until at least `total_steps` environment steps have been taken (one
/// gradient step per environment step once learning has started), calling `on_episode` after
/// each. Episode `k` starts from `env.reset(seed + k)`.
///
/// # Errors
/// Whatever the environment or an update reports.
pub fn train(
    agent: &mut Sac,
    env: &mut dyn ControlEnv,
    state: &mut TrainerState,
    total_steps: u64,
    on_episode: &mut dyn FnMut(&EpisodeReport, &Sac, &TrainerState) -> Result<(), ControllerError>,
) -> Result<(), ControllerError> {
    if env.observation_dim() != agent.obs_dim || env.action_dim() != agent.act_dim {
        return Err(ControllerError::Shape(
            "the environment's sizes differ from the agent's".into(),
        ));
    }
    while state.env_steps < total_steps {
        let mut obs = env.reset(agent.config.seed.wrapping_add(state.episodes))?;
        let (mut episode_return, mut length) = (0.0, 0usize);
        loop {
            let action = if (state.env_steps as usize) < agent.config.learning_starts {
                agent.random_action()
            } else {
                agent.act(&obs, false)?
            };
            let step = env.step(&action)?;
            agent.observe(&obs, &action, step.reward, &step.observation, step.terminal);
            state.env_steps += 1;
            episode_return += step.reward;
            length += 1;
            if state.env_steps as usize >= agent.config.learning_starts
                && agent.buffer.len >= agent.config.batch_size
            {
                agent.update()?;
            }
            obs = step.observation;
            if step.terminal || step.truncated {
                break;
            }
        }
        state.episodes += 1;
        let report = EpisodeReport {
            episode: state.episodes - 1,
            env_steps: state.env_steps,
            episode_return,
            length,
            summary: env.episode_summary(),
        };
        on_episode(&report, agent, state)?;
    }
    Ok(())
}
