//! The simulator's environments as the controller's plants (the glue between `sim` and
//! `controller`, which do not know each other).

use auc_controller::ControllerError;
use auc_controller::behaviour::VelocityPlant;
use auc_controller::sac::{ControlEnv, EnvStep};
use auc_controller::safety::{SafetyTask, SwarmStepOutcome, safety_observation, safety_reward};
use auc_sim::dmc::DmcEnv;
use auc_sim::swarm::SwarmEnv;
use auc_sim::{Env, Step};

/// The simulator's failure as the controller's plant reports it.
pub fn sim_error(e: auc_sim::SimError) -> ControllerError {
    ControllerError::external("simulator", e)
}

/// A DeepMind Control task as a velocity plant.
#[derive(Debug)]
pub struct DmcPlant(pub DmcEnv);

impl VelocityPlant for DmcPlant {
    fn observation_dim(&self) -> usize {
        self.0.spec().observation_dim
    }

    fn action_bounds(&self) -> Vec<(f64, f64)> {
        self.0.spec().action_bounds.clone()
    }

    fn control_timestep(&self) -> f64 {
        self.0.spec().control_timestep
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError> {
        self.0.reset(seed % (1 << 32)).map_err(sim_error)
    }

    fn step(&mut self, action: &[f64]) -> Result<(Vec<f64>, bool), ControllerError> {
        let step = self.0.step(action).map_err(sim_error)?;
        Ok((step.observation, step.done))
    }

    fn posture(&self) -> f64 {
        self.0.posture()
    }

    fn forward_speed(&self) -> f64 {
        self.0.forward_speed()
    }
}

/// What a swarm step gives the safety reward.
pub fn swarm_outcome(env: &SwarmEnv, step: &Step) -> SwarmStepOutcome {
    SwarmStepOutcome {
        reward: step.reward,
        collision_penalty: env.config().collision_penalty,
        min_agent_distance: step.safety.min_agent_distance,
        min_obstacle_distance: step.safety.min_obstacle_distance,
        collisions: step.safety.collisions,
    }
}

/// The drone swarm as the safety model's environment: actions in `[-1, 1]` map onto the PDP
/// ranges and are held for [`SafetyTask::action_repeat`] control steps; the reward is the sum of
/// [`auc_controller::behaviour::SafetyReward`] over those steps.
#[derive(Debug)]
pub struct SafetyEnv {
    /// The swarm.
    pub env: SwarmEnv,
    /// The task.
    pub task: SafetyTask,
}

impl SafetyEnv {
    /// Maps an action in `[-1, 1]⁴` onto the PDP ranges.
    pub fn pdps(&self, action: &[f64]) -> Vec<f64> {
        auc_ipc::pdp::action_to_pdps(action, &self.env.spec().pdps)
    }

    fn observe(&self, observation: &[f64]) -> Result<Vec<f64>, ControllerError> {
        safety_observation(observation, &self.env.config().layout)
    }
}

impl ControlEnv for SafetyEnv {
    fn observation_dim(&self) -> usize {
        self.env.spec().observation_dim + 2 * self.env.config().layout.n_drones
    }

    fn action_dim(&self) -> usize {
        self.env.spec().pdps.len()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError> {
        let observation = self.env.reset(seed % (1 << 32)).map_err(sim_error)?;
        self.observe(&observation)
    }

    fn step(&mut self, action: &[f64]) -> Result<EnvStep, ControllerError> {
        let pdps = self.pdps(action);
        self.step_pdps(&pdps)
    }
}

impl SafetyEnv {
    /// A step holding `pdps` (as applied) for [`SafetyTask::action_repeat`] control steps.
    ///
    /// # Errors
    /// Whatever the simulator reports.
    pub fn step_pdps(&mut self, pdps: &[f64]) -> Result<EnvStep, ControllerError> {
        let mut reward = 0.0;
        let mut held = 0;
        loop {
            let step = self.env.step(pdps).map_err(sim_error)?;
            reward += safety_reward(&self.task.reward, &swarm_outcome(&self.env, &step));
            held += 1;
            if step.done || held >= self.task.action_repeat.max(1) {
                // Arrival ends the task (nothing more to gain); running out of time does not.
                let arrived = step.done && self.env.arrived();
                return Ok(EnvStep {
                    observation: self.observe(&step.observation)?,
                    reward,
                    terminal: arrived,
                    truncated: step.done && !arrived,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use auc_sim::swarm::SwarmConfig;

    #[test]
    fn a_safety_step_holds_the_pdps_for_the_action_repeat_and_sums_the_reward() {
        let config = SwarmConfig::default();
        let mut held = SafetyEnv {
            env: SwarmEnv::new(config.clone()).unwrap(),
            task: SafetyTask {
                action_repeat: 4,
                ..SafetyTask::default()
            },
        };
        let mut single = SafetyEnv {
            env: SwarmEnv::new(config).unwrap(),
            task: SafetyTask {
                action_repeat: 1,
                ..SafetyTask::default()
            },
        };
        let action = [0.3, -0.2, 0.1, 0.0];
        assert_eq!(held.reset(5).unwrap(), single.reset(5).unwrap());
        let step = held.step(&action).unwrap();
        let mut reward = 0.0;
        let mut last = None;
        for _ in 0..4 {
            let s = single.step(&action).unwrap();
            reward += s.reward;
            last = Some(s);
        }
        let last = last.unwrap();
        assert_eq!(step.observation, last.observation);
        assert!((step.reward - reward).abs() < 1e-12);
        assert_eq!(held.observation_dim(), step.observation.len());
        assert!(!step.terminal && !step.truncated);
    }
}
