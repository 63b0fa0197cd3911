//! The simulator's environments as the controller's plants (the glue between `sim` and
//! `controller`, which do not know each other).

use auc_controller::ControllerError;
use auc_controller::behaviour::{CommandRange, SafetyReward, VelocityPlant};
use auc_controller::sac::{ControlEnv, EnvStep};
use auc_dm_assets::{DmcTask, SwarmLayout};
use auc_ipc::{SettingError, setting};
use auc_sim::dmc::DmcEnv;
use auc_sim::swarm::SwarmEnv;
use auc_sim::{Env, Step};
use serde::{Deserialize, Serialize};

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
        // Up to 4 m/s: SAC's cheetah reaches 6 m/s only after several hundred thousand steps,
        // and commands it cannot reach give a tracking reward of ~0 (no gradient).
        DmcTask::CheetahRun => CommandRange {
            low: 0.0,
            high: 4.0,
            mean_hold: 3.0,
            margin: 1.5,
        },
        DmcTask::QuadrupedWalk => CommandRange {
            low: 0.0,
            high: 1.0,
            mean_hold: 5.0,
            margin: 0.25,
        },
    }
}

/// The safety model's task: how often it chooses PDPs and what it is rewarded for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyTask {
    /// Control steps each choice of PDPs is held for (the potential fields need time to act:
    /// PDPs that change every step only shake the swarm).
    pub action_repeat: usize,
    /// The reward.
    pub reward: SafetyReward,
}

impl Default for SafetyTask {
    fn default() -> Self {
        Self {
            action_repeat: 10,
            reward: SafetyReward::default(),
        }
    }
}

impl SafetyTask {
    /// Checks the section (keys relative to `[safety]`).
    ///
    /// # Errors
    /// The first setting that cannot be used.
    pub fn validate(&self) -> Result<(), SettingError> {
        setting::at_least("action_repeat", self.action_repeat, 1)?;
        self.reward.validate().map_err(|e| e.within("reward"))
    }
}

/// The safety model's observation of the swarm: the swarm's own observation (each drone's
/// `x, y, vx, vy`) followed by each drone's clearance to its nearest neighbour and to the
/// nearest obstacle (m, capped at 5) — computed from the positions in the observation, so a
/// recorded observation gives the same input as a live one.
///
/// # Errors
/// An observation whose length does not match the layout's drones.
pub fn safety_observation(
    observation: &[f64],
    layout: &SwarmLayout,
) -> Result<Vec<f64>, ControllerError> {
    let n = layout.n_drones;
    if observation.len() != 4 * n {
        return Err(ControllerError::Shape(format!(
            "a swarm observation of {n} drones has {} entries, got {}",
            4 * n,
            observation.len()
        )));
    }
    const CAP: f64 = 5.0;
    let r = layout.drone_radius;
    let position = |i: usize| [observation[4 * i], observation[4 * i + 1]];
    let mut out = observation.to_vec();
    for i in 0..n {
        let p = position(i);
        let neighbour = (0..n)
            .filter(|&j| j != i)
            .map(|j| {
                let q = position(j);
                (p[0] - q[0]).hypot(p[1] - q[1]) - 2.0 * r
            })
            .fold(CAP, f64::min);
        out.push(neighbour);
    }
    for i in 0..n {
        let p = position(i);
        let obstacle = layout
            .obstacles
            .iter()
            .map(|o| (p[0] - o.x).hypot(p[1] - o.y) - o.radius - r)
            .fold(CAP, f64::min);
        out.push(obstacle);
    }
    Ok(out)
}

/// The safety reward of one swarm step: the step's progress (the swarm's own reward without its
/// collision penalty) and its safety metrics.
pub fn safety_reward(reward: &SafetyReward, env: &SwarmEnv, step: &Step) -> f64 {
    let s = step.safety;
    let progress = step.reward + env.config().collision_penalty * f64::from(s.collisions);
    reward.reward(
        progress,
        s.min_agent_distance,
        s.min_obstacle_distance,
        s.collisions,
    )
}

/// The drone swarm as the safety model's environment: actions in `[-1, 1]` map onto the PDP
/// ranges and are held for [`SafetyTask::action_repeat`] control steps; the reward is the sum of
/// [`SafetyReward`] over those steps.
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
        crate::safety::action_to_pdps(action, &self.env.spec().pdps)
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
        let mut reward = 0.0;
        let mut held = 0;
        loop {
            let step = self.env.step(&pdps).map_err(sim_error)?;
            reward += safety_reward(&self.task.reward, &self.env, &step);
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
    use auc_dm_assets::Obstacle;
    use auc_sim::swarm::SwarmConfig;

    #[test]
    fn the_safety_observation_adds_each_drones_clearances() {
        let layout = SwarmLayout {
            n_drones: 3,
            drone_radius: 0.1,
            obstacles: vec![Obstacle {
                x: 0.0,
                y: 2.0,
                radius: 0.5,
            }],
            ..SwarmLayout::default()
        };
        let observation = [0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0];
        let got = safety_observation(&observation, &layout).unwrap();
        assert_eq!(got[..12], observation);
        // Neighbour clearances: 1 − 0.2 for the two close drones, capped at 5 for the far one.
        assert_eq!(got[12..15], [0.8, 0.8, 5.0]);
        // Obstacle clearances: 2 − 0.6; √5 − 0.6; capped.
        assert!((got[15] - 1.4).abs() < 1e-12);
        assert!((got[16] - (5.0f64.sqrt() - 0.6)).abs() < 1e-12);
        assert_eq!(got[17], 5.0);
        let short = safety_observation(&observation[..8], &layout).unwrap_err();
        assert!(
            short.to_string().contains("has 12 entries, got 8"),
            "{short}"
        );
    }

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
