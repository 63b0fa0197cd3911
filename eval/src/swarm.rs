//! Episode metrics of the drone swarm: one episode flown on PDPs chosen by whoever flies it
//! (fixed defaults, the safety model), and the safety model compared with the defaults over the
//! same seeds. `auc demo` and `auc policy eval` report these.

use auc_controller::behaviour::SafetyReward;
use auc_controller::safety::{SafetyModel, safety_reward};
use auc_sim::Env as _;
use auc_sim::swarm::SwarmEnv;
use serde::Serialize;

use crate::plants::{SafetyEnv, swarm_outcome};

/// What one swarm episode did to safety and progress.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SwarmEpisode {
    /// Colliding drone pairs summed over the episode's steps.
    pub collisions: u32,
    /// Steps on which some clearance was below the safety reward's minimum.
    pub unsafe_steps: u32,
    /// The smallest drone–drone clearance of the episode (m).
    pub min_agent_clearance: f64,
    /// The smallest drone–obstacle clearance of the episode (m).
    pub min_obstacle_clearance: f64,
    /// The drones' mean distance to the goal at the end (m).
    pub final_goal_distance: f64,
    /// The episode's return under the safety reward.
    pub safety_return: f64,
    /// The episode's return under the swarm's own reward.
    pub swarm_return: f64,
    /// Drones within the goal radius at the end.
    pub arrived: usize,
    /// Steps flown.
    pub steps: usize,
}

/// Flies one episode of `env` from `seed`, asking `pdps` for the PDPs every `hold` steps.
///
/// # Errors
/// A simulator failure or PDPs the swarm refuses.
pub fn fly(
    env: &mut SwarmEnv,
    reward: &SafetyReward,
    seed: u64,
    hold: usize,
    mut pdps: impl FnMut(&[f64]) -> anyhow::Result<Vec<f64>>,
) -> anyhow::Result<SwarmEpisode> {
    let mut observation = env.reset(seed)?;
    let mut episode = SwarmEpisode {
        collisions: 0,
        unsafe_steps: 0,
        min_agent_clearance: f64::INFINITY,
        min_obstacle_clearance: f64::INFINITY,
        final_goal_distance: f64::NAN,
        safety_return: 0.0,
        swarm_return: 0.0,
        arrived: 0,
        steps: 0,
    };
    let mut applied = Vec::new();
    loop {
        if episode.steps.is_multiple_of(hold.max(1)) {
            applied = pdps(&observation)?;
        }
        let step = env.step(&applied)?;
        let s = step.safety;
        episode.collisions += s.collisions;
        episode.unsafe_steps += u32::from(
            s.min_agent_distance < reward.min_agent_distance
                || s.min_obstacle_distance < reward.min_obstacle_distance,
        );
        episode.min_agent_clearance = episode.min_agent_clearance.min(s.min_agent_distance);
        episode.min_obstacle_clearance =
            episode.min_obstacle_clearance.min(s.min_obstacle_distance);
        episode.safety_return += safety_reward(reward, &swarm_outcome(env, &step));
        episode.swarm_return += step.reward;
        episode.steps += 1;
        observation = step.observation;
        if step.done {
            break;
        }
    }
    let goal = env.config().layout.goal;
    let positions = env.positions();
    episode.final_goal_distance = positions
        .iter()
        .map(|p| (goal[0] - p[0]).hypot(goal[1] - p[1]))
        .sum::<f64>()
        / positions.len() as f64;
    episode.arrived = env.drones_at_goal();
    Ok(episode)
}

/// The safety model's episodes beside the same episodes flown on the swarm's default PDPs.
#[derive(Debug, Clone, Serialize)]
pub struct SafetyComparison {
    /// Seeds flown.
    pub seeds: Vec<u64>,
    /// The safety model's episodes.
    pub safety_model: Vec<SwarmEpisode>,
    /// The default PDPs' episodes.
    pub default_pdps: Vec<SwarmEpisode>,
}

/// Flies `episodes` episodes (seeds `0..episodes`) with the safety model and with the default
/// PDPs.
///
/// # Errors
/// As [`fly`].
pub fn compare(
    task: &mut SafetyEnv,
    model: &SafetyModel,
    episodes: u64,
) -> anyhow::Result<SafetyComparison> {
    let defaults = auc_ipc::pdp::defaults(&task.env.spec().pdps);
    let (reward, hold) = (task.task.reward, task.task.action_repeat);
    let mut comparison = SafetyComparison {
        seeds: (0..episodes).collect(),
        safety_model: Vec::new(),
        default_pdps: Vec::new(),
    };
    for seed in 0..episodes {
        comparison
            .safety_model
            .push(fly(&mut task.env, &reward, seed, hold, |o| {
                Ok(model.p_safe(o)?)
            })?);
        comparison
            .default_pdps
            .push(fly(&mut task.env, &reward, seed, hold, |_| {
                Ok(defaults.clone())
            })?);
    }
    Ok(comparison)
}
