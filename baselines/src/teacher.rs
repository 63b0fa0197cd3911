//! B-Pref's scripted teacher (`../shared/PBRL.md` §1, after `BPref reward_model.py:372-422`),
//! judging the return biased toward the user (thesis §4).
//!
//! A query is a pair of segments (50 steps in B-Pref) of the agent's own behaviour. Per pair,
//! in B-Pref's order:
//! 1. the undiscounted returns `R1`, `R2`;
//! 2. **skip**: with a positive skip threshold only pairs with `max(R1, R2) > thres_skip` are
//!    labelled, the others are counted as skipped;
//! 3. **equal**: a pair with `|R1 − R2| < thres_equal` (undiscounted) will be labelled 0.5/0.5;
//! 4. **myopic** weights: step `t` of `H` counts `γ^(H−1−t)`, the last step fully;
//! 5. the choice on the weighted returns: rational (`R1γ < R2γ` prefers the second, a tie the
//!    first) or, with `β > 0`, Bradley–Terry: the second with probability `σ(β (R2γ − R1γ))`;
//! 6. **mistakes**: each label flips with probability `ε_mistake`;
//! 7. equal pairs become [`Label::Equal`], overriding the flips.
//!
//! **The user-biased return.** Each step's reward is `r_task(t) − Σ_i (p_target,i(t) − p_i(t))²`,
//! `p_target` the simulated user's target and `p(t)` the PDPs the behaviour shows at that step
//! (the applied PDPs for the swarm, the measured forward velocity for the DMC tasks). With the
//! bias off the teacher is B-Pref's, judging the task reward alone.
//!
//! **Thresholds.** Before each feedback round the caller gives the mean return of the recent
//! training episodes; `margin = |mean| · H / episode steps` and `thres = margin · ε`. Two
//! deviations from B-Pref's code, both on purpose:
//! * B-Pref multiplies by `ε` twice after the first round (the caller passes `margin · ε` and the
//!   setter multiplies again: `margin · ε²`, PBRL.md §1). Its README and paper describe
//!   `margin · ε`; we use that in every round. [`TeacherConfig::squared_thresholds`] restores the
//!   quirk for a run that must match B-Pref's code.
//! * The margin is taken from the return **as this teacher judges it** (user-biased when the
//!   bias is on; B-Pref's is the true return) and by magnitude: a user-biased return can be
//!   negative, and a negative threshold would switch skipping and equal labels off silently.

use auc_ipc::{SettingError, setting};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::BaselineError;

/// The teacher's irrationalities (B-Pref's table, PBRL.md §1) and whether it is biased toward
/// the user.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeacherConfig {
    /// Bradley–Terry rationality `β`; `β ≤ 0` is perfectly rational (B-Pref's `-1`).
    pub beta: f64,
    /// Myopic discount `γ` in `(0, 1]`: step `t` of `H` weighs `γ^(H−1−t)`.
    pub gamma: f64,
    /// Probability that a label is flipped.
    pub eps_mistake: f64,
    /// Fraction of the margin under which a pair whose better segment returns no more is
    /// skipped.
    pub eps_skip: f64,
    /// Fraction of the margin under which a pair is labelled equal.
    pub eps_equal: f64,
    /// Whether the return is biased toward the user (thesis §4): the task reward less `w` times
    /// the squared distance of the shown PDPs from the user's target, per step.
    pub user_bias: bool,
    /// The weight `w` of that distance (the evaluation's `w_d = |r̄_task| / (D τ_d²)`: an RMS
    /// error of `τ_d` then costs as much as the task reward; 1 by default).
    pub bias_weight: f64,
    /// B-Pref's code quirk: thresholds of `margin · ε²` after the first round.
    pub squared_thresholds: bool,
}

impl Default for TeacherConfig {
    /// The oracle, biased toward the user.
    fn default() -> Self {
        Self {
            beta: -1.0,
            gamma: 1.0,
            eps_mistake: 0.0,
            eps_skip: 0.0,
            eps_equal: 0.0,
            user_bias: true,
            bias_weight: 1.0,
            squared_thresholds: false,
        }
    }
}

impl TeacherConfig {
    /// B-Pref's "Oracle": perfectly rational, no irrationality.
    pub fn oracle() -> Self {
        Self::default()
    }

    /// B-Pref's "Mistake": 10 % of the labels flipped.
    pub fn mistake() -> Self {
        Self {
            eps_mistake: 0.1,
            ..Self::default()
        }
    }

    /// B-Pref's "Noisy": Bradley–Terry with `β = 1`.
    pub fn noisy() -> Self {
        Self {
            beta: 1.0,
            ..Self::default()
        }
    }

    /// B-Pref's "Skip": pairs under a tenth of the margin skipped.
    pub fn skip() -> Self {
        Self {
            eps_skip: 0.1,
            ..Self::default()
        }
    }

    /// B-Pref's "Myopic": `γ = 0.9`.
    pub fn myopic() -> Self {
        Self {
            gamma: 0.9,
            ..Self::default()
        }
    }

    /// B-Pref's "Equal": pairs within a tenth of the margin labelled equal.
    pub fn equal() -> Self {
        Self {
            eps_equal: 0.1,
            ..Self::default()
        }
    }

    /// The same teacher judging the task reward alone.
    #[must_use]
    pub fn unbiased(self) -> Self {
        Self {
            user_bias: false,
            ..self
        }
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`BaselineError::Setting`] naming the first setting out of range.
    pub fn validate(&self) -> Result<(), BaselineError> {
        if !self.beta.is_finite() {
            return Err(SettingError::new("teacher.beta", self.beta, "must be finite").into());
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(SettingError::new("teacher.gamma", self.gamma, "must be in (0, 1]").into());
        }
        setting::non_negative("teacher.bias_weight", self.bias_weight)?;
        for (key, value) in [
            ("eps_mistake", self.eps_mistake),
            ("eps_skip", self.eps_skip),
            ("eps_equal", self.eps_equal),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(SettingError::new(
                    format!("teacher.{key}"),
                    value,
                    "must be in [0, 1]",
                )
                .into());
            }
        }
        Ok(())
    }
}

/// A segment of behaviour, step by step: the task reward and the squared distance
/// `Σ_i (p_target,i − p_i)²` of the shown PDPs from the user's target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    rewards: Vec<f64>,
    pdp_error: Vec<f64>,
}

impl Segment {
    /// A segment from its per-step task rewards and squared PDP distances.
    ///
    /// # Errors
    /// [`BaselineError::Rule`] for an empty segment, [`BaselineError::Mismatch`] for lengths
    /// that differ, [`BaselineError::NotFinite`] for a non-finite value or a negative distance.
    pub fn new(rewards: Vec<f64>, pdp_error: Vec<f64>) -> Result<Self, BaselineError> {
        if rewards.is_empty() {
            return Err(BaselineError::Rule("a segment needs at least one step"));
        }
        if rewards.len() != pdp_error.len() {
            return Err(BaselineError::mismatch(
                "a segment's PDP distances, one per reward",
                rewards.len(),
                pdp_error.len(),
            ));
        }
        if let Some((t, r)) = rewards.iter().enumerate().find(|(_, r)| !r.is_finite()) {
            return Err(BaselineError::not_finite(
                format!("segment reward at step {t}"),
                *r,
            ));
        }
        if let Some((t, e)) = pdp_error
            .iter()
            .enumerate()
            .find(|(_, e)| !(e.is_finite() && **e >= 0.0))
        {
            return Err(BaselineError::not_finite(
                format!("segment PDP distance at step {t} (finite, ≥ 0)"),
                *e,
            ));
        }
        Ok(Self { rewards, pdp_error })
    }

    /// A segment from its per-step task rewards, the user's target PDPs and the PDPs shown at
    /// each step (`[H][PDPs]` both).
    ///
    /// # Errors
    /// As [`Self::new`], and for target and shown PDPs of different shapes.
    pub fn from_pdps(
        rewards: Vec<f64>,
        targets: &[Vec<f64>],
        shown: &[Vec<f64>],
    ) -> Result<Self, BaselineError> {
        for (what, rows) in [("target PDPs", targets.len()), ("shown PDPs", shown.len())] {
            if rows != rewards.len() {
                return Err(BaselineError::mismatch(
                    format!("a segment's {what}, one row per reward"),
                    rewards.len(),
                    rows,
                ));
            }
        }
        let mut pdp_error = Vec::with_capacity(rewards.len());
        for (t, (target, shown)) in targets.iter().zip(shown).enumerate() {
            if target.len() != shown.len() {
                return Err(BaselineError::mismatch(
                    format!("step {t}: PDPs shown for the target's"),
                    target.len(),
                    shown.len(),
                ));
            }
            pdp_error.push(target.iter().zip(shown).map(|(a, b)| (a - b).powi(2)).sum());
        }
        Self::new(rewards, pdp_error)
    }

    /// Steps `H`.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether the segment has no steps (never: [`Self::new`] refuses it).
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The task rewards.
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }

    /// The squared PDP distances from the user's target.
    pub fn pdp_error(&self) -> &[f64] {
        &self.pdp_error
    }
}

/// A teacher's answer to one query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Label {
    /// The first segment is preferred (B-Pref's 0).
    First,
    /// The second segment is preferred (B-Pref's 1).
    Second,
    /// Neither (B-Pref's −1): the soft target 0.5/0.5.
    Equal,
}

impl Label {
    /// The cross-entropy target over (first, second).
    pub fn target(self) -> [f64; 2] {
        match self {
            Self::First => [1.0, 0.0],
            Self::Second => [0.0, 1.0],
            Self::Equal => [0.5, 0.5],
        }
    }
}

/// The labels of one feedback round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Labelled {
    /// `(index of the pair in the query, label)` for every pair that was labelled, in order.
    pub labels: Vec<(usize, Label)>,
    /// Queries asked (every pair, labelled or skipped: what the budget counts).
    pub asked: usize,
    /// Queries skipped.
    pub skipped: usize,
}

/// Queries asked, labelled and skipped over a teacher's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TeacherCounts {
    /// Queries asked.
    pub asked: u64,
    /// Queries labelled (equal ones included).
    pub labelled: u64,
    /// Queries skipped.
    pub skipped: u64,
}

/// B-Pref's scripted teacher, seeded.
#[derive(Debug, Clone)]
pub struct Teacher {
    config: TeacherConfig,
    rng: ChaCha8Rng,
    thres_skip: f64,
    thres_equal: f64,
    margins_set: usize,
    counts: TeacherCounts,
}

impl Teacher {
    /// A teacher with no thresholds yet (no skips, no equal labels until [`Self::set_margin`]).
    ///
    /// # Errors
    /// [`BaselineError::Setting`] for a setting out of range.
    pub fn new(config: TeacherConfig, seed: u64) -> Result<Self, BaselineError> {
        config.validate()?;
        Ok(Self {
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            thres_skip: 0.0,
            thres_equal: 0.0,
            margins_set: 0,
            counts: TeacherCounts::default(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &TeacherConfig {
        &self.config
    }

    /// Sets the thresholds before a feedback round from the mean return of the recent training
    /// episodes (as this teacher judges it), the segment length and the episode length, both
    /// in steps.
    ///
    /// # Errors
    /// [`BaselineError::NotFinite`] for a non-finite return, [`BaselineError::Rule`] for a zero
    /// episode length.
    pub fn set_margin(
        &mut self,
        mean_recent_return: f64,
        segment: usize,
        episode_steps: usize,
    ) -> Result<(), BaselineError> {
        if !mean_recent_return.is_finite() {
            return Err(BaselineError::not_finite(
                "the mean recent return",
                mean_recent_return,
            ));
        }
        if episode_steps == 0 {
            return Err(BaselineError::Rule("an episode is at least one step long"));
        }
        let margin = mean_recent_return.abs() * segment as f64 / episode_steps as f64;
        let squared = self.config.squared_thresholds && self.margins_set > 0;
        let factor = |eps: f64| if squared { eps * eps } else { eps };
        self.thres_skip = margin * factor(self.config.eps_skip);
        self.thres_equal = margin * factor(self.config.eps_equal);
        self.margins_set += 1;
        Ok(())
    }

    /// The current skip and equal thresholds.
    pub fn thresholds(&self) -> (f64, f64) {
        (self.thres_skip, self.thres_equal)
    }

    /// Queries asked, labelled and skipped so far.
    pub fn counts(&self) -> TeacherCounts {
        self.counts
    }

    /// The reward this teacher judges at each step of `segment`.
    pub fn step_rewards(&self, segment: &Segment) -> Vec<f64> {
        segment
            .rewards
            .iter()
            .zip(&segment.pdp_error)
            .map(|(r, e)| {
                if self.config.user_bias {
                    r - self.config.bias_weight * e
                } else {
                    *r
                }
            })
            .collect()
    }

    /// The undiscounted return this teacher judges.
    pub fn segment_return(&self, segment: &Segment) -> f64 {
        self.step_rewards(segment).iter().sum()
    }

    /// The myopically weighted return: step `t` of `H` weighs `γ^(H−1−t)`.
    pub fn weighted_return(&self, segment: &Segment) -> f64 {
        let rewards = self.step_rewards(segment);
        let h = rewards.len();
        rewards
            .iter()
            .enumerate()
            .map(|(t, r)| r * self.config.gamma.powi((h - 1 - t) as i32))
            .sum()
    }

    /// Labels one round of queries (B-Pref's `get_label`), counting every pair.
    ///
    /// # Errors
    /// [`BaselineError::Mismatch`] for a pair whose segments differ in length; nothing is
    /// counted then.
    pub fn label(&mut self, pairs: &[(Segment, Segment)]) -> Result<Labelled, BaselineError> {
        if let Some((k, (a, b))) = pairs
            .iter()
            .enumerate()
            .find(|(_, (a, b))| a.len() != b.len())
        {
            return Err(BaselineError::mismatch(
                format!("query {k}: the second segment's steps"),
                a.len(),
                b.len(),
            ));
        }
        let mut labels = Vec::with_capacity(pairs.len());
        let mut skipped = 0;
        for (k, (first, second)) in pairs.iter().enumerate() {
            let (r1, r2) = (self.segment_return(first), self.segment_return(second));
            if self.thres_skip > 0.0 && r1.max(r2) <= self.thres_skip {
                skipped += 1;
                continue;
            }
            let equal = (r1 - r2).abs() < self.thres_equal;
            let (w1, w2) = (self.weighted_return(first), self.weighted_return(second));
            let mut prefers_second = if self.config.beta > 0.0 {
                let p = 1.0 / (1.0 + (-self.config.beta * (w2 - w1)).exp());
                self.rng.random::<f64>() < p
            } else {
                w1 < w2
            };
            if self.config.eps_mistake > 0.0 && self.rng.random::<f64>() <= self.config.eps_mistake
            {
                prefers_second = !prefers_second;
            }
            let label = if equal {
                Label::Equal
            } else if prefers_second {
                Label::Second
            } else {
                Label::First
            };
            labels.push((k, label));
        }
        self.counts.asked += pairs.len() as u64;
        self.counts.labelled += labels.len() as u64;
        self.counts.skipped += skipped as u64;
        Ok(Labelled {
            labels,
            asked: pairs.len(),
            skipped,
        })
    }
}

/// A teacher's state, for a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeacherState {
    config: TeacherConfig,
    rng: crate::checkpoint::RngState,
    thres_skip: f64,
    thres_equal: f64,
    margins_set: usize,
    counts: TeacherCounts,
}

impl Teacher {
    /// Everything needed to continue labelling as this teacher would.
    pub fn state(&self) -> TeacherState {
        TeacherState {
            config: self.config,
            rng: crate::checkpoint::RngState::of(&self.rng),
            thres_skip: self.thres_skip,
            thres_equal: self.thres_equal,
            margins_set: self.margins_set,
            counts: self.counts,
        }
    }

    /// The teacher a [`Self::state`] describes.
    ///
    /// # Errors
    /// [`BaselineError::Setting`] for settings out of range, non-finite thresholds or a
    /// malformed generator position.
    pub fn from_state(state: TeacherState) -> Result<Self, BaselineError> {
        state.config.validate()?;
        for (name, value) in [
            ("thres_skip", state.thres_skip),
            ("thres_equal", state.thres_equal),
        ] {
            setting::non_negative(&format!("teacher.{name}"), value)?;
        }
        Ok(Self {
            config: state.config,
            rng: state.rng.restore()?,
            thres_skip: state.thres_skip,
            thres_equal: state.thres_equal,
            margins_set: state.margins_set,
            counts: state.counts,
        })
    }
}
