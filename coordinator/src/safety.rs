//! The drone swarm's safety model (thesis §5.1): a trained SAC policy whose actions are the
//! swarm's PDPs, read as `p_safe(state)` for the learner's safety term, and the episode metrics
//! that compare it with flying on fixed PDPs.

use anyhow::bail;
use auc_controller::behaviour::SafetyReward;
use auc_controller::sac::policy::Policy;
use auc_dm_assets::SwarmLayout;
use auc_learner::SafetyTerm;
use auc_sim::swarm::{SwarmConfig, SwarmEnv, pdp_specs};
use auc_sim::{Env as _, PdpSpec};
use serde::Serialize;

use crate::plants::{SafetyEnv, safety_observation, safety_reward};

/// Maps an action in `[-1, 1]ⁿ` onto the PDP ranges (integer PDPs rounded, as the plant
/// applies them).
pub fn action_to_pdps(action: &[f64], specs: &[PdpSpec]) -> Vec<f64> {
    action
        .iter()
        .zip(specs)
        .map(|(a, p)| {
            let value = p.low + (a.clamp(-1.0, 1.0) + 1.0) * 0.5 * (p.high - p.low);
            if p.integer { value.round() } else { value }
        })
        .collect()
}

/// A trained safety policy: the swarm's observation in, safe PDPs out.
#[derive(Debug)]
pub struct SafetyModel {
    policy: Policy,
    specs: Vec<PdpSpec>,
    layout: SwarmLayout,
}

impl SafetyModel {
    /// The safety model `policy` (as [`crate::commands::train::load_policy`] reads it from the
    /// folder `auc train --domain drone-swarm` wrote) for the swarm `swarm`.
    ///
    /// # Errors
    /// A policy trained on another swarm.
    pub fn new(policy: Policy, swarm: &SwarmConfig) -> anyhow::Result<Self> {
        let n = swarm.layout.n_drones;
        let specs = pdp_specs(n);
        let wanted = (6 * n, specs.len());
        if policy.dims() != wanted {
            bail!(
                "the safety model takes {:?} (observation, PDPs), a swarm of {n} drones {wanted:?}",
                policy.dims(),
            );
        }
        Ok(Self {
            policy,
            specs,
            layout: swarm.layout.clone(),
        })
    }

    /// The PDPs the safety model would fly with in the swarm state `observation` (the swarm's
    /// own observation: each drone's `x, y, vx, vy`).
    ///
    /// # Errors
    /// An observation of the wrong size or with non-finite entries.
    pub fn p_safe(&self, observation: &[f64]) -> anyhow::Result<Vec<f64>> {
        let input = safety_observation(observation, &self.layout)?;
        let action = self.policy.act(&input)?;
        Ok(action_to_pdps(&action, &self.specs))
    }

    /// The learner's safety term anchored at recorded `(time, observation)` states: `p_safe` at
    /// each, for every PDP.
    ///
    /// # Errors
    /// As [`Self::p_safe`].
    pub fn term(
        &self,
        states: &[(f64, Vec<f64>)],
        lambda: f64,
        epsilon: f64,
    ) -> anyhow::Result<SafetyTerm> {
        let anchors = states
            .iter()
            .map(|(t, observation)| {
                Ok((
                    *t,
                    self.p_safe(observation)?.into_iter().map(Some).collect(),
                ))
            })
            .collect::<anyhow::Result<_>>()?;
        Ok(SafetyTerm {
            lambda,
            epsilon,
            anchors,
        })
    }
}

/// What one swarm episode did to safety and progress.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SafetyEpisode {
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
) -> anyhow::Result<SafetyEpisode> {
    let mut observation = env.reset(seed)?;
    let mut episode = SafetyEpisode {
        collisions: 0,
        unsafe_steps: 0,
        min_agent_clearance: f64::INFINITY,
        min_obstacle_clearance: f64::INFINITY,
        final_goal_distance: f64::NAN,
        safety_return: 0.0,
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
        episode.safety_return += safety_reward(reward, env, &step);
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
    Ok(episode)
}

/// The safety model's episodes beside the same episodes flown on the swarm's default PDPs.
#[derive(Debug, Clone, Serialize)]
pub struct SafetyComparison {
    /// Seeds flown.
    pub seeds: Vec<u64>,
    /// The safety model's episodes.
    pub safety_model: Vec<SafetyEpisode>,
    /// The default PDPs' episodes.
    pub default_pdps: Vec<SafetyEpisode>,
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
    let defaults: Vec<f64> = task.env.spec().pdps.iter().map(|p| p.default).collect();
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
                model.p_safe(o)
            })?);
        comparison
            .default_pdps
            .push(fly(&mut task.env, &reward, seed, hold, |_| {
                Ok(defaults.clone())
            })?);
    }
    Ok(comparison)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_map_onto_the_pdp_ranges_with_integer_pdps_rounded() {
        let specs = auc_sim::swarm::pdp_specs(12);
        let low = action_to_pdps(&[-1.0; 4], &specs);
        let high = action_to_pdps(&[1.0; 4], &specs);
        for ((l, h), spec) in low.iter().zip(&high).zip(&specs) {
            assert_eq!((*l, *h), (spec.low, spec.high), "{}", spec.name);
        }
        // Out-of-range actions are clamped; the cluster size lands on a whole drone count.
        assert_eq!(
            action_to_pdps(&[5.0, -5.0, 0.0, 0.1], &specs)[..2],
            [4.0, 0.1]
        );
        let cluster = action_to_pdps(&[0.0, 0.0, 0.0, 0.1], &specs)[3];
        assert_eq!(cluster, cluster.round());
        assert_eq!(cluster, (1.0 + 1.1 * 0.5 * 11.0_f64).round());
    }
}
