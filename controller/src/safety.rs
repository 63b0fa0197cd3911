//! The drone swarm's safety model (thesis §5.1): SAC whose actions are the swarm's PDPs, trained
//! on [`SafetyReward`], read as `p_safe(state)` for the learner's safety term.
//!
//! The swarm is reached through its layout (the geometry the observation is measured against)
//! and plain numbers, so this crate does not depend on `sim`; the coordinator adapts the
//! simulator's swarm to [`crate::sac::ControlEnv`] with these pieces.

use auc_dm_assets::SwarmLayout;
use auc_ipc::pdp::{self, PdpSpec};
use auc_ipc::{SettingError, setting};
use serde::{Deserialize, Serialize};

use crate::ControllerError;
use crate::behaviour::SafetyReward;
use crate::sac::policy::Policy;

/// The safety model's task: how often it chooses PDPs and what it is rewarded for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyTask {
    /// Control steps each choice of PDPs is held for (the potential fields need time to act:
    /// PDPs that change every step only shake the swarm).
    pub action_repeat: usize,
    /// The reward.
    pub reward: SafetyReward,
    /// On the pipeline (drone swarm): the committed safety model's `p_safe` at the last
    /// episode's states enters the learner's objective as its safety term.
    pub enabled: bool,
    /// The term's weight λ.
    pub lambda: f64,
    /// The deviation ε from `p_safe` that costs nothing more than ε (PDP units).
    pub epsilon: f64,
    /// Seconds between the states the term is anchored at.
    pub anchor_every: f64,
    /// `[drone–drone, drone–obstacle]` clearances (m): where given, the term is anchored only at
    /// states whose smallest clearance of either kind is under its threshold (the swarm came
    /// close to a collision there); absent, at every state.
    pub anchor_below: Option<[f64; 2]>,
    /// `[safety.shield]`, on by default (the swarm's; the other domains have no clearances to
    /// keep): within its margins of a collision, every applied PDP at least its default
    /// ([`crate::shield`]), and the learner taking answers relative to the PDPs applied.
    pub shield: crate::shield::ShieldSettings,
}

impl Default for SafetyTask {
    fn default() -> Self {
        Self {
            action_repeat: 10,
            reward: SafetyReward::default(),
            enabled: false,
            lambda: 0.1,
            epsilon: 0.05,
            anchor_every: 1.0,
            anchor_below: None,
            shield: crate::shield::ShieldSettings::default(),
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
        setting::positive("lambda", self.lambda)?;
        setting::positive("epsilon", self.epsilon)?;
        setting::positive("anchor_every", self.anchor_every)?;
        if let Some([agents, obstacles]) = self.anchor_below {
            setting::positive("anchor_below[0]", agents)?;
            setting::positive("anchor_below[1]", obstacles)?;
        }
        self.shield.validate().map_err(|e| e.within("shield"))?;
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

/// What one swarm step gives the safety reward: the swarm's own reward, its collision penalty
/// per colliding pair, and the step's safety metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwarmStepOutcome {
    /// The swarm's reward (progress minus the collision penalty).
    pub reward: f64,
    /// The swarm's penalty per colliding pair.
    pub collision_penalty: f64,
    /// Smallest drone–drone clearance (m).
    pub min_agent_distance: f64,
    /// Smallest drone–obstacle clearance (m).
    pub min_obstacle_distance: f64,
    /// Colliding pairs.
    pub collisions: u32,
}

/// The safety reward of one swarm step: the step's progress (the swarm's own reward without its
/// collision penalty) and its safety metrics.
pub fn safety_reward(reward: &SafetyReward, step: &SwarmStepOutcome) -> f64 {
    let progress = step.reward + step.collision_penalty * f64::from(step.collisions);
    reward.reward(
        progress,
        step.min_agent_distance,
        step.min_obstacle_distance,
        step.collisions,
    )
}

/// A time and the safe value of each PDP there (`None` where the model says nothing): what the
/// learner's safety term is anchored at.
pub type SafetyAnchor = (f64, Vec<Option<f64>>);

/// A trained safety policy: the swarm's observation in, safe PDPs out.
#[derive(Debug)]
pub struct SafetyModel {
    policy: Policy,
    specs: Vec<PdpSpec>,
    layout: SwarmLayout,
}

impl SafetyModel {
    /// The safety model `policy` (as `auc train --domain drone-swarm` writes it) for the swarm
    /// of `layout`.
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for a policy trained on another swarm.
    pub fn new(policy: Policy, layout: &SwarmLayout) -> Result<Self, ControllerError> {
        let n = layout.n_drones;
        let specs = auc_domains::drone_swarm::specs(n);
        let wanted = (6 * n, specs.len());
        if policy.dims() != wanted {
            return Err(ControllerError::Shape(format!(
                "the safety model takes {:?} (observation, PDPs), a swarm of {n} drones {wanted:?}",
                policy.dims(),
            )));
        }
        Ok(Self {
            policy,
            specs,
            layout: layout.clone(),
        })
    }

    /// The PDPs the safety model would fly with in the swarm state `observation` (the swarm's
    /// own observation: each drone's `x, y, vx, vy`).
    ///
    /// # Errors
    /// An observation of the wrong size or with non-finite entries.
    pub fn p_safe(&self, observation: &[f64]) -> Result<Vec<f64>, ControllerError> {
        let input = safety_observation(observation, &self.layout)?;
        let action = self.policy.act(&input)?;
        Ok(pdp::action_to_pdps(&action, &self.specs))
    }

    /// `p_safe` at each recorded `(time, observation)`, every PDP given: the anchors of the
    /// learner's safety term.
    ///
    /// # Errors
    /// As [`Self::p_safe`].
    pub fn anchors(
        &self,
        states: &[(f64, Vec<f64>)],
    ) -> Result<Vec<SafetyAnchor>, ControllerError> {
        states
            .iter()
            .map(|(t, observation)| {
                Ok((
                    *t,
                    self.p_safe(observation)?.into_iter().map(Some).collect(),
                ))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use auc_dm_assets::Obstacle;

    #[test]
    fn anchor_thresholds_must_be_positive_and_are_named_when_not() {
        let mut task = SafetyTask {
            anchor_below: Some([0.05, 0.1]),
            ..SafetyTask::default()
        };
        task.validate().unwrap();
        task.anchor_below = Some([0.05, -0.1]);
        let e = task.validate().unwrap_err().to_string();
        assert!(e.contains("anchor_below[1]"), "{e}");
        task.anchor_below = Some([f64::NAN, 0.1]);
        let e = task.validate().unwrap_err().to_string();
        assert!(e.contains("anchor_below[0]"), "{e}");
    }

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
    fn the_safety_reward_takes_the_collision_penalty_back_out_of_the_progress() {
        let sut = SafetyReward::default();
        let step = SwarmStepOutcome {
            reward: 0.05 - 2.0,
            collision_penalty: 1.0,
            min_agent_distance: 1.0,
            min_obstacle_distance: 1.0,
            collisions: 2,
        };
        assert!((safety_reward(&sut, &step) - sut.reward(0.05, 1.0, 1.0, 2)).abs() < 1e-15);
    }
}
