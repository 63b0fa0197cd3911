//! PDP-conditioned behaviour policies (thesis Fig. 3.3): SAC whose observation is augmented with
//! the commanded PDP — here a forward velocity — and whose reward is the task's posture terms
//! times a term for tracking that command; and the drone-swarm safety model (thesis §5.1), SAC
//! whose actions are PDPs and whose reward penalises unsafe distances and collisions.
//!
//! The plants are reached through small traits the coordinator implements for the simulator's
//! environments, so this crate does not depend on `sim`.

use auc_ipc::{SettingError, setting};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::ControllerError;
use crate::sac::{ControlEnv, EnvStep};

/// A plant whose forward velocity a policy can be asked to track.
pub trait VelocityPlant {
    /// Observation width of the plant itself.
    fn observation_dim(&self) -> usize;
    /// Action bounds (low, high) per actuator.
    fn action_bounds(&self) -> Vec<(f64, f64)>;
    /// Control time step (s).
    fn control_timestep(&self) -> f64;
    /// Starts an episode.
    ///
    /// # Errors
    /// Whatever the plant reports.
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError>;
    /// Applies actuator values; returns the observation and whether the episode ended.
    ///
    /// # Errors
    /// Whatever the plant reports.
    fn step(&mut self, action: &[f64]) -> Result<(Vec<f64>, bool), ControllerError>;
    /// The task reward's posture factor in `[0, 1]`.
    fn posture(&self) -> f64;
    /// The forward velocity (m/s).
    fn forward_speed(&self) -> f64;
}

/// The commands a behaviour policy is trained to follow (its domain says).
pub use auc_domains::CommandRange;

/// A piecewise-constant command over an episode: `(start time, command)`, starts ascending.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandProfile(pub Vec<(f64, f64)>);

impl CommandProfile {
    /// A profile drawn from `range` over `duration` seconds.
    pub fn random(range: &CommandRange, duration: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut pieces = Vec::new();
        let mut t = 0.0;
        while t < duration {
            pieces.push((t, rng.random_range(range.low..=range.high)));
            let u: f64 = rng.random_range(f64::EPSILON..1.0);
            t += -range.mean_hold * u.ln();
        }
        Self(pieces)
    }

    /// The command at time `t`.
    pub fn at(&self, t: f64) -> f64 {
        self.0
            .iter()
            .rev()
            .find(|(start, _)| *start <= t)
            .or(self.0.first())
            .map_or(0.0, |p| p.1)
    }

    /// Checks the profile: at least one piece, finite values, ascending starts from 0.
    ///
    /// # Errors
    /// [`ControllerError::Trajectory`] naming the rule broken, [`ControllerError::Setting`] for a
    /// first piece that does not start at 0.
    pub fn validate(&self) -> Result<(), ControllerError> {
        if self.0.is_empty() {
            return Err(ControllerError::Trajectory(
                "a command profile needs at least one piece",
            ));
        }
        if self.0.iter().any(|(t, v)| !t.is_finite() || !v.is_finite()) {
            return Err(ControllerError::Trajectory(
                "command profile entries must be finite",
            ));
        }
        if self.0[0].0 != 0.0 {
            return Err(auc_ipc::SettingError::new(
                "command profile start",
                self.0[0].0,
                "a command profile starts at t = 0",
            )
            .into());
        }
        if self.0.windows(2).any(|w| w[1].0 <= w[0].0) {
            return Err(ControllerError::Trajectory(
                "command profile start times must increase",
            ));
        }
        Ok(())
    }
}

/// A policy's action in `[-1, 1]` (clamped) mapped onto the actuators' `bounds`.
pub fn scale_action(action: &[f64], bounds: &[(f64, f64)]) -> Vec<f64> {
    action
        .iter()
        .zip(bounds)
        .map(|(a, bound)| auc_ipc::pdp::from_unit(*a, *bound))
        .collect()
}

/// The tracking reward: `posture · exp(−½ ((v − command)/margin)²)`.
pub fn tracking_reward(posture: f64, speed: f64, command: f64, margin: f64) -> f64 {
    posture * (-0.5 * ((speed - command) / margin).powi(2)).exp()
}

/// A velocity plant with a commanded velocity: the policy sees the plant's observation plus
/// the command; actions in `[-1, 1]` are mapped onto the actuators' ranges.
#[derive(Debug)]
pub struct PdpConditioned<P> {
    /// The plant.
    pub plant: P,
    /// Where commands are drawn from.
    pub range: CommandRange,
    /// Episode length used to draw profiles (s).
    pub episode_duration: f64,
    profile: CommandProfile,
    fixed: Option<CommandProfile>,
    t: f64,
    /// Absolute tracking errors of the current episode.
    pub errors: Vec<f64>,
}

impl<P: VelocityPlant> PdpConditioned<P> {
    /// Wraps `plant`; each episode draws its own profile from `range`.
    pub fn new(plant: P, range: CommandRange, episode_duration: f64) -> Self {
        Self {
            plant,
            range,
            episode_duration,
            profile: CommandProfile(vec![(0.0, range.low)]),
            fixed: None,
            t: 0.0,
            errors: Vec::new(),
        }
    }

    /// Uses `profile` for every episode instead of drawing one (for evaluation).
    pub fn with_profile(mut self, profile: CommandProfile) -> Self {
        self.fixed = Some(profile);
        self
    }

    /// The current command.
    pub fn command(&self) -> f64 {
        self.profile.at(self.t)
    }

    fn observation(&self, plant_obs: Vec<f64>) -> Vec<f64> {
        let mut obs = plant_obs;
        obs.push(self.command());
        obs
    }
}

impl<P: VelocityPlant> ControlEnv for PdpConditioned<P> {
    fn observation_dim(&self) -> usize {
        self.plant.observation_dim() + 1
    }

    fn action_dim(&self) -> usize {
        self.plant.action_bounds().len()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_c0de);
        self.profile = match &self.fixed {
            Some(p) => p.clone(),
            None => CommandProfile::random(&self.range, self.episode_duration, &mut rng),
        };
        self.t = 0.0;
        self.errors.clear();
        let obs = self.plant.reset(seed)?;
        Ok(self.observation(obs))
    }

    fn step(&mut self, action: &[f64]) -> Result<EnvStep, ControllerError> {
        let scaled = scale_action(action, &self.plant.action_bounds());
        let command = self.command();
        let (obs, done) = self.plant.step(&scaled)?;
        let speed = self.plant.forward_speed();
        self.errors.push((speed - command).abs());
        let reward = tracking_reward(self.plant.posture(), speed, command, self.range.margin);
        self.t += self.plant.control_timestep();
        Ok(EnvStep {
            observation: self.observation(obs),
            reward,
            terminal: false,
            truncated: done,
        })
    }

    fn episode_summary(&self) -> Option<f64> {
        Some(crate::sac::mean(&self.errors))
    }
}

/// The safety model's reward: progress towards the goal, minus penalties for clearances under
/// the minima (linear in the shortfall) and for collisions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyReward {
    /// Smallest acceptable drone–drone clearance (m).
    pub min_agent_distance: f64,
    /// Smallest acceptable drone–obstacle clearance (m).
    pub min_obstacle_distance: f64,
    /// Penalty per metre of shortfall.
    pub shortfall_weight: f64,
    /// Penalty per colliding pair.
    pub collision_weight: f64,
    /// Weight of the progress term.
    pub progress_weight: f64,
}

impl Default for SafetyReward {
    fn default() -> Self {
        Self {
            min_agent_distance: 0.1,
            min_obstacle_distance: 0.3,
            shortfall_weight: 10.0,
            collision_weight: 1.0,
            progress_weight: 1.0,
        }
    }
}

impl SafetyReward {
    /// Checks every weight and minimum (keys relative to the reward's section): each a finite
    /// number ≥ 0.
    ///
    /// # Errors
    /// The first that cannot be used.
    pub fn validate(&self) -> Result<(), SettingError> {
        for (key, value) in [
            ("min_agent_distance", self.min_agent_distance),
            ("min_obstacle_distance", self.min_obstacle_distance),
            ("shortfall_weight", self.shortfall_weight),
            ("collision_weight", self.collision_weight),
            ("progress_weight", self.progress_weight),
        ] {
            setting::non_negative(key, value)?;
        }
        Ok(())
    }

    /// The reward of one step.
    pub fn reward(&self, progress: f64, min_agent: f64, min_obstacle: f64, collisions: u32) -> f64 {
        let shortfall = (self.min_agent_distance - min_agent).max(0.0)
            + (self.min_obstacle_distance - min_obstacle).max(0.0);
        self.progress_weight * progress
            - self.shortfall_weight * shortfall
            - self.collision_weight * f64::from(collisions)
    }
}
