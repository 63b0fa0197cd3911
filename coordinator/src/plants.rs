//! The simulator's environments as the controller's plants (the glue between `sim` and
//! `controller`, which do not know each other).

use auc_controller::ControllerError;
use auc_controller::behaviour::{CommandRange, SafetyReward, VelocityPlant};
use auc_controller::sac::{ControlEnv, EnvStep};
use auc_dm_assets::DmcTask;
use auc_sim::Env;
use auc_sim::dmc::DmcEnv;
use auc_sim::swarm::SwarmEnv;

fn sim_error(e: auc_sim::SimError) -> ControllerError {
    ControllerError::Config(format!("simulator: {e}"))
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

/// The commands each task's behaviour policy is trained to follow.
pub fn command_range(task: DmcTask) -> CommandRange {
    match task {
        DmcTask::WalkerWalk => CommandRange {
            low: 0.0,
            high: 2.0,
            mean_hold: 5.0,
            margin: 0.5,
        },
        DmcTask::CheetahRun => CommandRange {
            low: 0.0,
            high: 6.0,
            mean_hold: 3.0,
            margin: 1.0,
        },
        DmcTask::QuadrupedWalk => CommandRange {
            low: 0.0,
            high: 1.0,
            mean_hold: 5.0,
            margin: 0.25,
        },
    }
}

/// The drone swarm as the safety model's environment: actions in `[-1, 1]` map onto the PDP
/// ranges, the reward is [`SafetyReward`] of the step's progress and safety metrics.
#[derive(Debug)]
pub struct SafetyEnv {
    /// The swarm.
    pub env: SwarmEnv,
    /// The reward.
    pub reward: SafetyReward,
}

impl SafetyEnv {
    /// Maps an action in `[-1, 1]⁴` onto the PDP ranges.
    pub fn pdps(&self, action: &[f64]) -> Vec<f64> {
        crate::safety::action_to_pdps(action, &self.env.spec().pdps)
    }
}

impl ControlEnv for SafetyEnv {
    fn observation_dim(&self) -> usize {
        self.env.spec().observation_dim
    }

    fn action_dim(&self) -> usize {
        self.env.spec().pdps.len()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError> {
        self.env.reset(seed % (1 << 32)).map_err(sim_error)
    }

    fn step(&mut self, action: &[f64]) -> Result<EnvStep, ControllerError> {
        let pdps = self.pdps(action);
        let step = self.env.step(&pdps).map_err(sim_error)?;
        let s = step.safety;
        let reward = self.reward.reward(
            step.reward + self.env.config().collision_penalty * f64::from(s.collisions),
            s.min_agent_distance,
            s.min_obstacle_distance,
            s.collisions,
        );
        Ok(EnvStep {
            observation: step.observation,
            reward,
            terminal: false,
            truncated: step.done,
        })
    }
}
