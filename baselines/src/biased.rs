//! The environment the baselines learn on (thesis §4): a plant with the episode's phase
//! `t / duration` appended to its observation (the user's target moves over the episode;
//! without the time a policy could not follow it), and at each step the distance between what
//! the user judges and the user's target,
//! `Σ_i ((p_target,i(t) − p_i) / range_i)²` — in units of each PDP's range, as the users' own
//! PDP error measures it (raw units would let the swarm's cluster size, a count, outweigh its
//! distances), and nothing before the settling time — which B-Pref's teacher subtracts from
//! the task reward.

use auc_controller::ControllerError;
use auc_controller::sac::{ControlEnv, EnvStep};
use auc_ipc::setting;
use auc_users::TargetTrajectory;

use crate::pbrl::PreferenceEnv;

/// When in a step the user judges its PDPs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Moment {
    /// At its start: the PDPs the plant holds from then on (the swarm's, as applied).
    Start,
    /// At its end: what was measured once it was taken (a DMC task's forward velocity).
    End,
}

/// A plant whose steps say what its user judges of them.
pub trait JudgedPlant: std::fmt::Debug {
    /// Observation width (without the phase).
    fn observation_dim(&self) -> usize;
    /// Action width.
    fn action_dim(&self) -> usize;
    /// Starts an episode.
    ///
    /// # Errors
    /// Whatever the plant reports.
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError>;
    /// Takes `action` (in `[-1, 1]` per entry): the step, the PDPs the user judges, and when.
    ///
    /// # Errors
    /// Whatever the plant reports.
    fn step(&mut self, action: &[f64]) -> Result<(EnvStep, Vec<f64>, Moment), ControllerError>;
}

/// How the episode runs in time: seconds per step, the episode's length and when judging
/// starts (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeTime {
    /// Seconds per step of the environment.
    pub dt: f64,
    /// The episode's length (s).
    pub duration: f64,
    /// Episode time before which nothing is judged (s).
    pub settle: f64,
}

/// A plant judged against a user's target.
#[derive(Debug)]
pub struct UserBiased<P> {
    plant: P,
    target: TargetTrajectory,
    /// Each PDP's range (`high − low`).
    spans: Vec<f64>,
    time: EpisodeTime,
    steps: usize,
    error: f64,
    /// The last step's judged PDPs and the episode time they were judged at.
    judged: Option<(f64, Vec<f64>)>,
}

impl<P: JudgedPlant> UserBiased<P> {
    /// `plant` judged against `target`, whose PDPs span `spans`.
    ///
    /// # Errors
    /// [`ControllerError::Mismatch`] for spans that are not one per PDP of the target,
    /// [`ControllerError::Setting`] for a span or a time that is not finite and positive (the
    /// settling time: not negative).
    pub fn new(
        plant: P,
        target: TargetTrajectory,
        spans: Vec<f64>,
        time: EpisodeTime,
    ) -> Result<Self, ControllerError> {
        if spans.len() != target.specs().len() {
            return Err(ControllerError::Mismatch {
                what: "PDP ranges for the target's PDPs",
                expected: target.specs().len(),
                got: spans.len(),
            });
        }
        for (i, &span) in spans.iter().enumerate() {
            setting::positive(&format!("span[{i}]"), span)?;
        }
        setting::positive("dt", time.dt)?;
        setting::positive("duration", time.duration)?;
        setting::non_negative("settle", time.settle)?;
        Ok(Self {
            plant,
            target,
            spans,
            time,
            steps: 0,
            error: 0.0,
            judged: None,
        })
    }

    /// What the user judged of the last step, and when (episode time): the swarm's PDPs as
    /// applied from its start, a DMC task's velocity as measured at its end. `None` before an
    /// episode's first step.
    pub fn judged(&self) -> Option<(f64, &[f64])> {
        self.judged.as_ref().map(|(t, p)| (*t, &p[..]))
    }

    /// The plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// How the episode runs in time.
    pub fn time(&self) -> EpisodeTime {
        self.time
    }

    /// The user's target.
    pub fn target(&self) -> &TargetTrajectory {
        &self.target
    }

    /// Each PDP's range.
    pub fn spans(&self) -> &[f64] {
        &self.spans
    }

    /// `Σ_i ((target_i(t) − shown_i) / range_i)²`, 0 before the settling time.
    pub fn distance(&self, t: f64, shown: &[f64]) -> f64 {
        if t < self.time.settle {
            return 0.0;
        }
        self.target
            .at(t)
            .iter()
            .zip(shown)
            .zip(&self.spans)
            .map(|((target, p), span)| ((target - p) / span).powi(2))
            .sum()
    }

    fn with_phase(&self, mut observation: Vec<f64>) -> Vec<f64> {
        observation.push(self.steps as f64 * self.time.dt / self.time.duration);
        observation
    }
}

impl<P: JudgedPlant> ControlEnv for UserBiased<P> {
    fn observation_dim(&self) -> usize {
        1 + self.plant.observation_dim()
    }

    fn action_dim(&self) -> usize {
        self.plant.action_dim()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError> {
        let observation = self.plant.reset(seed)?;
        self.steps = 0;
        self.error = 0.0;
        self.judged = None;
        Ok(self.with_phase(observation))
    }

    fn step(&mut self, action: &[f64]) -> Result<EnvStep, ControllerError> {
        let started = self.steps as f64 * self.time.dt;
        let (step, shown, moment) = self.plant.step(action)?;
        let at = match moment {
            Moment::Start => started,
            Moment::End => started + self.time.dt,
        };
        self.error = self.distance(at, &shown);
        self.judged = Some((at, shown));
        self.steps += 1;
        Ok(EnvStep {
            observation: self.with_phase(step.observation),
            ..step
        })
    }
}

impl<P: JudgedPlant> PreferenceEnv for UserBiased<P> {
    fn pdp_error(&self) -> f64 {
        self.error
    }
}
