//! The partial-preference teacher: a simulated user's feedback.
//!
//! It watches the episode — at every control step, the PDPs the behaviour shows (the applied
//! PDPs for the drone swarm, the measured forward velocity for the DMC tasks) — and about every
//! `interval` seconds of episode time (0.5 to 1.5 intervals apart, drawn) it is asked (a query). It names each PDP `i` with
//! probability `name_probability[i]`, independently (a query that names none goes unanswered);
//! for a named PDP it says the direction from what it sees toward its target at that moment,
//! or "keep" when the gap is within `tolerance` of the PDP's range. B-Pref's irrationalities
//! (Lee et al. 2021), per query: with probability `ε_skip` it does not answer at all; per named
//! PDP, with probability `ε_mistake` it says the opposite direction (a "keep" stays a keep).

use auc_ipc::message::{Direction, Preference};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::UserError;
use crate::target::TargetTrajectory;

/// How the teacher answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PartialTeacherConfig {
    /// Episode time between queries (s).
    pub interval: f64,
    /// Per PDP, the probability of naming it in an answer (at most the PDPs' count; missing
    /// ones take the last value).
    pub name_probability: Vec<f64>,
    /// The gap, as a fraction of the PDP's range, within which it says "keep".
    pub tolerance: f64,
    /// Probability of saying the wrong direction about a named PDP.
    pub mistake: f64,
    /// Probability of not answering a query.
    pub skip: f64,
    /// No query before this episode time (s): a person waits for the robot to get going (a
    /// walker standing up from rest is slow for its first seconds, whatever it is asked).
    pub settle: f64,
}

impl Default for PartialTeacherConfig {
    fn default() -> Self {
        Self {
            interval: 2.0,
            name_probability: vec![0.6, 0.4, 0.5, 0.3],
            tolerance: 0.03,
            mistake: 0.1,
            skip: 0.1,
            settle: 0.0,
        }
    }
}

impl PartialTeacherConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`UserError::Invalid`] naming the setting.
    pub fn validate(&self) -> Result<(), UserError> {
        if !(self.interval.is_finite() && self.interval > 0.0) {
            return Err(UserError::Invalid(format!(
                "interval = {}: must be a positive finite number",
                self.interval
            )));
        }
        if self.name_probability.is_empty() {
            return Err(UserError::Invalid(
                "name_probability needs at least one entry".into(),
            ));
        }
        let probability = |key: String, p: f64| {
            if (0.0..=1.0).contains(&p) {
                Ok(())
            } else {
                Err(UserError::Invalid(format!(
                    "{key} = {p}: must lie in [0, 1]"
                )))
            }
        };
        for (i, &p) in self.name_probability.iter().enumerate() {
            probability(format!("name_probability[{i}]"), p)?;
        }
        probability("mistake".into(), self.mistake)?;
        probability("skip".into(), self.skip)?;
        if !(self.settle.is_finite() && self.settle >= 0.0) {
            return Err(UserError::Invalid(format!(
                "settle = {}: must be a finite number ≥ 0",
                self.settle
            )));
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(UserError::Invalid(format!(
                "tolerance = {}: must be a finite number ≥ 0",
                self.tolerance
            )));
        }
        Ok(())
    }

    fn probability_of(&self, pdp: usize) -> f64 {
        self.name_probability
            .get(pdp)
            .or(self.name_probability.last())
            .copied()
            .unwrap_or(0.0)
    }
}

/// What the teacher has done so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TeacherCounts {
    /// Queries asked.
    pub queries: u64,
    /// Queries answered (each answer is one feedback message).
    pub answered: u64,
    /// Queries skipped (`ε_skip`).
    pub skipped: u64,
    /// Queries whose draw named no PDP.
    pub named_none: u64,
    /// PDPs named, over all answers.
    pub named: u64,
    /// Named PDPs said the wrong way round (`ε_mistake`).
    pub mistakes: u64,
}

/// A simulated user's partial-preference teacher.
#[derive(Debug, Clone)]
pub struct PartialTeacher {
    user: TargetTrajectory,
    config: PartialTeacherConfig,
    rng: ChaCha8Rng,
    next_query: f64,
    counts: TeacherCounts,
}

impl PartialTeacher {
    /// The teacher of `user`; its draws come from `seed` (derive it from the run seed and the
    /// episode so every episode's answers are fixed).
    ///
    /// # Errors
    /// [`UserError::Invalid`] for settings that cannot be used.
    pub fn new(
        user: TargetTrajectory,
        config: PartialTeacherConfig,
        seed: u64,
    ) -> Result<Self, UserError> {
        config.validate()?;
        Ok(Self {
            next_query: config.interval,
            user,
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            counts: TeacherCounts::default(),
        })
    }

    /// Starts a new episode: the first query comes 0.5 to 1.5 intervals into it; the draws go
    /// on.
    pub fn start_episode(&mut self) {
        self.next_query =
            (self.config.interval * self.rng.random_range(0.5..1.5)).max(self.config.settle);
    }

    /// The user being simulated.
    pub fn user(&self) -> &TargetTrajectory {
        &self.user
    }

    /// What the teacher has done so far.
    pub fn counts(&self) -> TeacherCounts {
        self.counts
    }

    /// Sees the behaviour at episode time `t` showing `shown` (one value per PDP); when a query
    /// falls due, returns the answer — the PDPs it names and what it says of each — or `None`
    /// (no query due, skipped, or naming none).
    pub fn observe(&mut self, t: f64, shown: &[f64]) -> Option<Vec<(usize, Preference)>> {
        self.observe_on(t, t, shown)
    }

    /// [`Self::observe`] with the schedule on another clock: the user has watched for `clock`
    /// seconds and sees the moment `t` of the episode (segments of an episode shown one after
    /// another: the queries come as often as over a whole episode, each about the moment shown).
    pub fn observe_on(
        &mut self,
        clock: f64,
        t: f64,
        shown: &[f64],
    ) -> Option<Vec<(usize, Preference)>> {
        if clock + 1e-9 < self.next_query {
            return None;
        }
        // A person does not answer on a grid: the next query comes after 0.5 to 1.5 intervals.
        self.next_query += self.config.interval * self.rng.random_range(0.5..1.5);
        self.answer(t, shown)
    }

    /// Answers a query at `t` about `shown` now, whatever the schedule (for a person's prompt,
    /// or tests).
    pub fn answer(&mut self, t: f64, shown: &[f64]) -> Option<Vec<(usize, Preference)>> {
        self.counts.queries += 1;
        // Every draw is made whatever the outcome, so one answer's randomness does not shift the
        // next's.
        let skip = self.rng.random::<f64>() < self.config.skip;
        let target = self.user.at(t);
        let specs = self.user.specs();
        let mut said = Vec::new();
        for (i, ((&value, goal), spec)) in shown.iter().zip(&target).zip(specs).enumerate() {
            let named = self.rng.random::<f64>() < self.config.probability_of(i);
            let mistaken = self.rng.random::<f64>() < self.config.mistake;
            if !named {
                continue;
            }
            let gap = goal - value;
            let tolerance = self.config.tolerance * (spec.high - spec.low);
            let mut what = if gap.abs() <= tolerance {
                Preference::Direction(Direction::Keep)
            } else if gap > 0.0 {
                Preference::Direction(Direction::Increase)
            } else {
                Preference::Direction(Direction::Decrease)
            };
            if mistaken && what != Preference::Direction(Direction::Keep) {
                what = if what == Preference::Direction(Direction::Increase) {
                    Preference::Direction(Direction::Decrease)
                } else {
                    Preference::Direction(Direction::Increase)
                };
                if !skip {
                    self.counts.mistakes += 1;
                }
            }
            said.push((i, what));
        }
        if skip {
            self.counts.skipped += 1;
            return None;
        }
        if said.is_empty() {
            self.counts.named_none += 1;
            return None;
        }
        self.counts.answered += 1;
        self.counts.named += said.len() as u64;
        Some(said)
    }
}
