//! The preference-based RL loop: PEBBLE, and SURF and Meta-Reward-Net on top of it
//! (`../shared/PBRL.md` §3–5, after `BPref train_PEBBLE.py:168-314`).
//!
//! By environment step `t`:
//! * `t < seed_steps`: uniform random actions, no updates;
//! * `seed_steps < t < seed_steps + unsup_steps`: one SAC update per step on the k-NN
//!   state-entropy reward ([`crate::entropy`]) — or, for a run that fine-tunes a trained agent
//!   (`unsupervised = false`), no updates: the agent's policy collects experience;
//! * `t = seed_steps + unsup_steps`: the first feedback round (uniform queries), the replay
//!   buffer relabelled by the learned reward, the critics reset (actor and temperature kept) and
//!   `reset_updates` SAC updates;
//! * later: a feedback round every `interact` steps while the budget lasts, each followed by
//!   relabelling the whole buffer, and one SAC update per step — for MRN, every `meta_steps`-th
//!   step's update is the bi-level one ([`crate::mrn`]) while the budget lasts, followed by
//!   relabelling.
//!
//! A feedback round: the teacher's thresholds from the mean judged return of the last 10
//! training episodes; `per_round` queries (fewer at the end of the budget), picked from
//! `per_round · large_batch` random candidate pairs by the selection scheme (uniform in the
//! first round); every query counts against the budget, labelled or skipped; the labelled pairs
//! join the reward model, which learns for up to `reward.max_epochs` epochs with the 97 % stop
//! (PEBBLE, MRN) or by SURF's semi-supervised iterations. Segments are drawn from the last
//! `kept_episodes` training episodes (B-Pref's `max_size`), `segment` steps long (SURF: `segment +
//! 2·window`, the teacher judging the central `segment`).
//!
//! Episodes start from `env.reset(seed + k)`; every random draw comes from generators seeded
//! by `seed`, so a run is reproducible for a seed.

use std::collections::{HashMap, VecDeque};
use std::path::Path;
use std::time::Instant;

use auc_controller::ControllerError;
use auc_controller::sac::{ControlEnv, Sac, SacConfig};
use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, RngState};
use crate::entropy::StateEntropy;
use crate::reward::{RewardConfig, RewardModel, Selection, SurfConfig};
use crate::teacher::{Segment, Teacher, TeacherConfig};
use crate::{BaselineError, mrn};

/// An environment the baselines train on: the controller's [`ControlEnv`] and how far the
/// behaviour of the last step is from the user's target.
pub trait PreferenceEnv: ControlEnv {
    /// `Σ_i (p_target,i − p_i)²` for the PDPs the last step showed (0 without a user).
    fn pdp_error(&self) -> f64;
}

impl PreferenceEnv for auc_controller::sac::point_mass::PointMass {
    fn pdp_error(&self) -> f64 {
        0.0
    }
}

/// Which baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// PEBBLE (Lee et al. 2021).
    Pebble,
    /// SURF (Park et al. 2022): PEBBLE with pseudo-labels and temporal cropping.
    Surf,
    /// Meta-Reward-Net (Liu et al. 2022): PEBBLE with the bi-level reward update.
    Mrn,
    /// The reference: SAC on the environment's task reward, no teacher (random actions for
    /// the seed steps, then one update per step).
    Sac,
}

impl std::str::FromStr for Method {
    type Err = BaselineError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pebble" => Ok(Self::Pebble),
            "surf" => Ok(Self::Surf),
            "mrn" => Ok(Self::Mrn),
            "sac" => Ok(Self::Sac),
            other => Err(BaselineError::Invalid(format!(
                "unknown method {other:?}: expected pebble, surf, mrn or sac"
            ))),
        }
    }
}

/// MRN's settings (PBRL.md §5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MrnConfig {
    /// A bi-level update every this many steps (walker: 1000).
    pub meta_steps: u64,
    /// Weight of the outer cross-entropy.
    pub outer_weight: f64,
}

impl Default for MrnConfig {
    fn default() -> Self {
        Self {
            meta_steps: 1000,
            outer_weight: 0.1,
        }
    }
}

/// A run's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PbrlConfig {
    /// The method.
    pub method: Method,
    /// Seed of every random draw (SAC, reward model, teacher, queries, episodes).
    pub seed: u64,
    /// Steps of uniform random actions.
    pub seed_steps: u64,
    /// Steps of state-entropy pre-training after them.
    pub unsup_steps: u64,
    /// Steps per judged segment (B-Pref's `size_segment`).
    pub segment: usize,
    /// Queries the run may ask in all (B-Pref's `max_feedback`).
    pub feedback_budget: u64,
    /// Queries per round (B-Pref's `reward_batch`).
    pub per_round: usize,
    /// Steps between feedback rounds (B-Pref's `num_interact`).
    pub interact: u64,
    /// How queries are picked after the first round.
    pub selection: Selection,
    /// Candidates per query for the informed schemes.
    pub large_batch: usize,
    /// Pre-train on the state-entropy reward between the seed steps and the first feedback
    /// (PEBBLE); without it those steps only collect experience with the agent's policy (a run
    /// that fine-tunes a trained agent).
    pub unsupervised: bool,
    /// Neighbour rank of the state-entropy estimate.
    pub knn_k: usize,
    /// SAC updates right after the critics' reset.
    pub reset_updates: usize,
    /// Training episodes kept to draw segments from.
    pub kept_episodes: usize,
    /// The reward ensemble.
    pub reward: RewardConfig,
    /// SURF's settings (used by SURF only).
    pub surf: SurfConfig,
    /// MRN's settings (used by MRN only).
    pub mrn: MrnConfig,
    /// The agent.
    pub sac: SacConfig,
    /// The scripted teacher.
    pub teacher: TeacherConfig,
}

impl Default for PbrlConfig {
    fn default() -> Self {
        Self {
            method: Method::Pebble,
            seed: 0,
            seed_steps: 1000,
            unsup_steps: 9000,
            segment: 50,
            feedback_budget: 100,
            per_round: 10,
            interact: 20_000,
            selection: Selection::Disagreement,
            large_batch: 10,
            unsupervised: true,
            knn_k: 5,
            reset_updates: 100,
            kept_episodes: 100,
            reward: RewardConfig::default(),
            surf: SurfConfig::default(),
            mrn: MrnConfig::default(),
            // B-Pref's walker settings where one CPU core affords them: lr 5e-4, α₀ = 0.1;
            // the controller's 2×256 networks and batch 256 instead of 2×1024 and 1024.
            sac: SacConfig {
                learning_rate: 5e-4,
                initial_alpha: 0.1,
                ..SacConfig::default()
            },
            teacher: TeacherConfig::oracle(),
        }
    }
}

impl PbrlConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] naming the setting.
    pub fn validate(&self) -> Result<(), BaselineError> {
        let positive = [
            ("segment", self.segment as u64),
            ("per_round", self.per_round as u64),
            ("interact", self.interact),
            ("large_batch", self.large_batch as u64),
            ("knn_k", self.knn_k as u64),
            ("kept_episodes", self.kept_episodes as u64),
            ("mrn.meta_steps", self.mrn.meta_steps),
        ];
        for (name, value) in positive {
            if value == 0 {
                return Err(BaselineError::Invalid(format!("{name} must be positive")));
            }
        }
        if !(self.mrn.outer_weight.is_finite() && self.mrn.outer_weight >= 0.0) {
            return Err(BaselineError::Invalid(format!(
                "mrn.outer_weight = {}: must be a finite number ≥ 0",
                self.mrn.outer_weight
            )));
        }
        if self.method == Method::Surf {
            self.surf.validate(self.segment)?;
        }
        self.teacher.validate()?;
        self.sac
            .validate()
            .map_err(|e| BaselineError::Invalid(e.within("sac").to_string()))
    }

    /// Steps per stored segment.
    fn stored_segment(&self) -> usize {
        match self.method {
            Method::Surf => self.segment + 2 * self.surf.window,
            _ => self.segment,
        }
    }

    /// Steps before the window of the judged segment inside a stored one.
    fn window(&self) -> usize {
        match self.method {
            Method::Surf => self.surf.window,
            _ => 0,
        }
    }
}

/// A training episode kept for queries: features `[T, obs + act]`, task rewards and PDP
/// distances per step.
#[derive(Debug, Clone, PartialEq)]
struct Episode {
    features: Vec<f32>,
    rewards: Vec<f64>,
    pdp_error: Vec<f64>,
}

/// Where a run is, between episodes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunProgress {
    /// Environment steps taken.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Queries asked (the budget's count).
    pub queries: u64,
    /// Queries labelled.
    pub labelled: u64,
    /// Feedback rounds held.
    pub rounds: u64,
    /// Steps since the last feedback round.
    pub since_feedback: u64,
    /// Bi-level updates done (MRN).
    pub meta_updates: u64,
}

/// One training episode as the summary records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    /// Episode index.
    pub episode: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Queries asked so far.
    pub queries: u64,
    /// Task return.
    pub true_return: f64,
    /// Return less the PDP distances (what the user-biased teacher judges).
    pub user_return: f64,
    /// Mean squared PDP distance from the user's target per step.
    pub pdp_error: f64,
    /// Steps.
    pub length: usize,
}

/// Seconds spent per part of the work (not deterministic; not in the summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TimeSplit {
    /// Environment steps and acting.
    pub acting: f64,
    /// SAC updates (state-entropy rewards excluded).
    pub sac_updates: f64,
    /// The k-NN state-entropy rewards.
    pub knn_entropy: f64,
    /// Query selection, labelling and reward learning.
    pub reward_learning: f64,
    /// Relabelling the replay buffer.
    pub relabelling: f64,
    /// MRN's bi-level updates.
    pub meta_updates: f64,
}

/// A PbRL run: the agent, the learned reward, the teacher, and what they have seen.
#[derive(Debug)]
pub struct Pbrl {
    config: PbrlConfig,
    sac: Sac,
    reward: RewardModel,
    teacher: Teacher,
    entropy: StateEntropy,
    rng: ChaCha8Rng,
    obs_dim: usize,
    act_dim: usize,
    episodes: VecDeque<Episode>,
    recent_returns: VecDeque<f64>,
    longest_episode: usize,
    progress: RunProgress,
    log: Vec<EpisodeLog>,
    time: TimeSplit,
}

/// Relabelling and the reward model take this many transitions at a time.
const CHUNK: usize = 1024;
/// Judged returns averaged for the teacher's thresholds (B-Pref's `deque(maxlen=10)`).
const RECENT: usize = 10;

fn controller(e: ControllerError) -> BaselineError {
    BaselineError::Numerical(format!("agent: {e}"))
}

impl Pbrl {
    /// A fresh run for an environment of these widths.
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for bad settings.
    pub fn new(config: PbrlConfig, obs_dim: usize, act_dim: usize) -> Result<Self, BaselineError> {
        config.validate()?;
        let seed = config.seed;
        let sac = Sac::new(
            obs_dim,
            act_dim,
            SacConfig {
                seed,
                ..config.sac.clone()
            },
        )
        .map_err(|e| BaselineError::Invalid(e.to_string()))?;
        Self::with_agent(config, sac)
    }

    /// A run that starts from a trained agent (the DMC baselines' unbiased-teacher policy); its
    /// replay buffer and optimisers come along.
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for bad settings.
    pub fn with_agent(config: PbrlConfig, sac: Sac) -> Result<Self, BaselineError> {
        config.validate()?;
        let (obs_dim, act_dim) = sac.dims();
        let seed = config.seed;
        Ok(Self {
            reward: RewardModel::new(obs_dim + act_dim, config.reward, seed.wrapping_add(1))?,
            teacher: Teacher::new(config.teacher, seed.wrapping_add(2))?,
            entropy: StateEntropy::new(config.knn_k),
            rng: ChaCha8Rng::seed_from_u64(seed.wrapping_add(3)),
            obs_dim,
            act_dim,
            episodes: VecDeque::new(),
            recent_returns: VecDeque::new(),
            longest_episode: 0,
            progress: RunProgress::default(),
            log: Vec::new(),
            time: TimeSplit::default(),
            sac,
            config,
        })
    }

    /// The settings.
    pub fn config(&self) -> &PbrlConfig {
        &self.config
    }

    /// The agent.
    pub fn agent(&mut self) -> &mut Sac {
        &mut self.sac
    }

    /// The learned reward.
    pub fn reward_model(&self) -> &RewardModel {
        &self.reward
    }

    /// Where the run is.
    pub fn progress(&self) -> RunProgress {
        self.progress
    }

    /// Every training episode so far.
    pub fn log(&self) -> &[EpisodeLog] {
        &self.log
    }

    /// Where the time went.
    pub fn time_split(&self) -> TimeSplit {
        self.time
    }

    /// Trains whole episodes until at least `total_steps` environment steps have been taken,
    /// calling `on_episode` after each.
    ///
    /// # Errors
    /// An environment whose widths differ from the agent's; whatever the environment, the
    /// agent, the reward model or `on_episode` reports.
    pub fn train(
        &mut self,
        env: &mut dyn PreferenceEnv,
        total_steps: u64,
        on_episode: &mut dyn FnMut(&EpisodeLog, &Self) -> Result<(), BaselineError>,
    ) -> Result<(), BaselineError> {
        if env.observation_dim() != self.obs_dim || env.action_dim() != self.act_dim {
            return Err(BaselineError::Invalid(format!(
                "the environment has {} observations and {} actions, the agent {} and {}",
                env.observation_dim(),
                env.action_dim(),
                self.obs_dim,
                self.act_dim
            )));
        }
        while self.progress.env_steps < total_steps {
            self.episode(env)?;
            let last = self
                .log
                .last()
                .cloned()
                .ok_or_else(|| BaselineError::Numerical("no episode recorded".into()))?;
            on_episode(&last, self)?;
        }
        Ok(())
    }

    fn episode(&mut self, env: &mut dyn PreferenceEnv) -> Result<(), BaselineError> {
        let start = Instant::now();
        let mut obs = env
            .reset(self.config.seed.wrapping_add(self.progress.episodes))
            .map_err(controller)?;
        self.time.acting += start.elapsed().as_secs_f64();
        let mut episode = Episode {
            features: Vec::new(),
            rewards: Vec::new(),
            pdp_error: Vec::new(),
        };
        loop {
            self.learn_before_step()?;
            let start = Instant::now();
            let action = if self.progress.env_steps < self.config.seed_steps {
                self.sac.random_action()
            } else {
                self.sac.act(&obs, false).map_err(controller)?
            };
            let step = env.step(&action).map_err(controller)?;
            let error = env.pdp_error();
            if !error.is_finite() || error < 0.0 {
                return Err(BaselineError::Invalid(format!(
                    "the environment reported the PDP distance {error}"
                )));
            }
            let features: Vec<f32> = obs.iter().chain(&action).map(|&v| v as f32).collect();
            let stored = if self.config.method == Method::Sac {
                step.reward
            } else {
                f64::from(self.reward.reward(&features)?[0])
            };
            self.sac
                .observe(&obs, &action, stored, &step.observation, step.terminal);
            episode.features.extend(features);
            episode.rewards.push(step.reward);
            episode.pdp_error.push(error);
            self.progress.env_steps += 1;
            self.progress.since_feedback += 1;
            obs = step.observation;
            self.time.acting += start.elapsed().as_secs_f64();
            if step.terminal || step.truncated {
                break;
            }
        }
        self.finish_episode(episode)
    }

    fn finish_episode(&mut self, episode: Episode) -> Result<(), BaselineError> {
        let length = episode.rewards.len();
        let true_return: f64 = episode.rewards.iter().sum();
        let total_error: f64 = episode.pdp_error.iter().sum();
        let judged = Segment::new(episode.rewards.clone(), episode.pdp_error.clone())?;
        self.recent_returns
            .push_back(self.teacher.segment_return(&judged));
        if self.recent_returns.len() > RECENT {
            self.recent_returns.pop_front();
        }
        self.longest_episode = self.longest_episode.max(length);
        self.episodes.push_back(episode);
        if self.episodes.len() > self.config.kept_episodes {
            self.episodes.pop_front();
        }
        self.log.push(EpisodeLog {
            episode: self.progress.episodes,
            env_steps: self.progress.env_steps,
            queries: self.progress.queries,
            true_return,
            user_return: true_return - total_error,
            pdp_error: total_error / length.max(1) as f64,
            length,
        });
        self.progress.episodes += 1;
        Ok(())
    }

    /// What B-Pref's loop does before each environment step.
    fn learn_before_step(&mut self) -> Result<(), BaselineError> {
        let t = self.progress.env_steps;
        let c = &self.config;
        if c.method == Method::Sac {
            if t >= c.seed_steps {
                self.sac_update()?;
            }
            return Ok(());
        }
        let feedback_start = c.seed_steps + c.unsup_steps;
        let (seed_steps, interact, budget) = (c.seed_steps, c.interact, c.feedback_budget);
        let meta_step = c.method == Method::Mrn && t.is_multiple_of(c.mrn.meta_steps);
        if t == feedback_start {
            self.feedback_round(true)?;
            self.relabel()?;
            self.sac.reset_critic().map_err(controller)?;
            for _ in 0..self.config.reset_updates {
                self.sac_update()?;
            }
        } else if t > feedback_start {
            if self.progress.queries < budget && self.progress.since_feedback >= interact {
                self.feedback_round(false)?;
                self.relabel()?;
            }
            // MRN's budget test comes after this step's feedback round (`train_MRN.py`).
            let meta = meta_step && self.progress.queries < budget && self.reward.labelled() > 0;
            if meta {
                self.meta_update()?;
                self.relabel()?;
            } else {
                self.sac_update()?;
            }
        } else if t > seed_steps && self.config.unsupervised {
            self.entropy_update()?;
        }
        Ok(())
    }

    fn ready(&self) -> bool {
        self.sac.buffer_len() >= self.sac.config().batch_size
    }

    fn sac_update(&mut self) -> Result<(), BaselineError> {
        if !self.ready() {
            return Ok(());
        }
        let start = Instant::now();
        self.sac.update().map_err(controller)?;
        self.time.sac_updates += start.elapsed().as_secs_f64();
        Ok(())
    }

    fn entropy_update(&mut self) -> Result<(), BaselineError> {
        if !self.ready() {
            return Ok(());
        }
        let start = Instant::now();
        let mut batch = self.sac.sample_batch().map_err(controller)?;
        let replay = self.sac.replay();
        let points = &replay.obs[..replay.len * self.obs_dim];
        batch.reward = self.entropy.reward(&batch.obs, points, self.obs_dim)?;
        let knn = start.elapsed().as_secs_f64();
        self.time.knn_entropy += knn;
        self.sac.update_on(&batch).map_err(controller)?;
        self.time.sac_updates += start.elapsed().as_secs_f64() - knn;
        Ok(())
    }

    fn relabel(&mut self) -> Result<(), BaselineError> {
        let start = Instant::now();
        let reward = &self.reward;
        let (o, a) = (self.obs_dim, self.act_dim);
        self.sac
            .relabel(CHUNK, &mut |obs, act, rows| {
                reward
                    .reward(&features(obs, act, o, a, rows))
                    .map_err(|e| ControllerError::Config(format!("reward model: {e}")))
            })
            .map_err(controller)?;
        self.time.relabelling += start.elapsed().as_secs_f64();
        Ok(())
    }

    /// A random stored segment: features and the teacher's view of its judged window.
    fn sample_segment(&mut self, eligible: &[usize]) -> Result<(Vec<f32>, Segment), BaselineError> {
        let stored = self.config.stored_segment();
        let window = self.config.window();
        let h = self.config.segment;
        let d = self.obs_dim + self.act_dim;
        let e = &self.episodes[eligible[self.rng.random_range(0..eligible.len())]];
        let start = self.rng.random_range(0..=e.rewards.len() - stored);
        let features = e.features[start * d..(start + stored) * d].to_vec();
        let judged = start + window..start + window + h;
        let segment = Segment::new(
            e.rewards[judged.clone()].to_vec(),
            e.pdp_error[judged].to_vec(),
        )?;
        Ok((features, segment))
    }

    fn feedback_round(&mut self, first: bool) -> Result<(), BaselineError> {
        let start = Instant::now();
        let result = self.feedback_round_inner(first);
        self.progress.since_feedback = 0;
        self.time.reward_learning += start.elapsed().as_secs_f64();
        result
    }

    fn feedback_round_inner(&mut self, first: bool) -> Result<(), BaselineError> {
        let stored = self.config.stored_segment();
        let eligible: Vec<usize> = (0..self.episodes.len())
            .filter(|&k| self.episodes[k].rewards.len() >= stored)
            .collect();
        if eligible.is_empty() {
            // No episode is long enough to cut a segment from: nothing to ask yet.
            return Ok(());
        }
        let mean_return =
            self.recent_returns.iter().sum::<f64>() / self.recent_returns.len().max(1) as f64;
        self.teacher
            .set_margin(mean_return, self.config.segment, self.longest_episode)?;
        let left = self
            .config
            .feedback_budget
            .saturating_sub(self.progress.queries);
        let count = (self.config.per_round as u64).min(left) as usize;
        let selection = if first {
            Selection::Uniform
        } else {
            self.config.selection
        };
        let candidates = if selection == Selection::Uniform {
            count
        } else {
            count * self.config.large_batch
        };
        let mut pairs = Vec::with_capacity(candidates);
        for _ in 0..candidates {
            let a = self.sample_segment(&eligible)?;
            let b = self.sample_segment(&eligible)?;
            pairs.push((a, b));
        }
        let picked = if selection == Selection::Uniform {
            (0..count).collect()
        } else {
            let features: Vec<(Vec<f32>, Vec<f32>)> = pairs
                .iter()
                .map(|((a, _), (b, _))| (a.clone(), b.clone()))
                .collect();
            self.reward.select(selection, &features, count)?
        };
        let queries: Vec<(Segment, Segment)> = picked
            .iter()
            .map(|&k| (pairs[k].0.1.clone(), pairs[k].1.1.clone()))
            .collect();
        let round = self.teacher.label(&queries)?;
        let labelled: Vec<(Vec<f32>, Vec<f32>, crate::Label)> = round
            .labels
            .iter()
            .map(|&(q, label)| {
                let k = picked[q];
                (pairs[k].0.0.clone(), pairs[k].1.0.clone(), label)
            })
            .collect();
        self.reward.add(&labelled)?;
        self.progress.queries += round.asked as u64;
        self.progress.labelled += labelled.len() as u64;
        self.progress.rounds += 1;
        if self.config.method == Method::Surf {
            let mut unlabelled = Vec::new();
            for _ in 0..count * self.config.surf.inv_label_ratio {
                let (a, _) = self.sample_segment(&eligible)?;
                let (b, _) = self.sample_segment(&eligible)?;
                unlabelled.push((a, b));
            }
            self.reward.add_unlabelled(&unlabelled)?;
        }
        if self.reward.labelled() > 0 {
            match self.config.method {
                Method::Surf => {
                    self.reward
                        .semi_train(&self.config.surf, self.config.segment)?;
                }
                Method::Pebble | Method::Mrn | Method::Sac => {
                    self.reward.learn()?;
                }
            }
        }
        Ok(())
    }

    /// MRN's bi-level update in place of one SAC update.
    fn meta_update(&mut self) -> Result<(), BaselineError> {
        if !self.ready() {
            return Ok(());
        }
        let start = Instant::now();
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut batch = self.sac.sample_batch().map_err(controller)?;
        let rows = batch.rows;
        let features = features(&batch.obs, &batch.act, o, a, rows);
        let r = self.reward.reward(&features)?;
        let value = self.sac.soft_value(&batch.next_obs).map_err(controller)?;
        let gamma = self.sac.config().gamma as f32;
        let y: Vec<f32> = (0..rows)
            .map(|i| r[i] + gamma * batch.not_terminal[i] * value[i])
            .collect();
        let x = self
            .sac
            .critic_input(&batch.obs, &batch.act, rows)
            .map_err(controller)?;
        let latest = self.reward.latest_pairs(self.config.per_round);
        let mut outer_obs = Vec::with_capacity(2 * latest.len() * o);
        let mut outer_act = Vec::with_capacity(2 * latest.len() * a);
        let mut targets = Vec::with_capacity(2 * latest.len());
        for (first, second, target) in &latest {
            for segment in [first, second] {
                outer_obs.extend_from_slice(&segment[..o]);
                outer_act.extend_from_slice(&segment[o..o + a]);
            }
            targets.extend_from_slice(target);
        }
        let outer = self
            .sac
            .critic_input(&outer_obs, &outer_act, 2 * latest.len())
            .map_err(controller)?;
        let targets = Tensor::from_vec(targets, (latest.len(), 2), &Device::Cpu)?;
        let gradient = mrn::outer_gradient(
            self.sac.critics(),
            &x,
            &y,
            self.sac.critic_learning_rate(),
            &outer,
            &targets,
            self.config.mrn.outer_weight,
        )?;
        self.reward.meta_step(&features, &gradient.coefficients)?;
        batch.reward = self.reward.reward(&features)?;
        self.sac.update_on(&batch).map_err(controller)?;
        self.progress.meta_updates += 1;
        self.time.meta_updates += start.elapsed().as_secs_f64();
        Ok(())
    }

    /// Mean task return of `episodes` episodes with the policy's mean action, from
    /// `env.reset(seed + k)`.
    ///
    /// # Errors
    /// Whatever the environment or the agent reports.
    pub fn evaluate(
        &mut self,
        env: &mut dyn PreferenceEnv,
        episodes: u64,
        seed: u64,
    ) -> Result<Evaluation, BaselineError> {
        evaluate(&mut self.sac, env, episodes, seed)
    }
}

/// A run's scalars, for a checkpoint (`pbrl.json`; tensors in `pbrl.safetensors`, the agent in
/// `agent/`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct PbrlState {
    config: PbrlConfig,
    obs_dim: usize,
    act_dim: usize,
    progress: RunProgress,
    recent_returns: VecDeque<f64>,
    longest_episode: usize,
    log: Vec<EpisodeLog>,
    entropy: StateEntropy,
    teacher: crate::teacher::TeacherState,
    rng: RngState,
    reward: crate::reward::RewardState,
    episodes: usize,
    time: TimeSplit,
}

impl Pbrl {
    /// Saves everything needed to resume into `dir` (`agent/`, `pbrl.json`,
    /// `pbrl.safetensors`); call it between episodes (from `on_episode`).
    ///
    /// # Errors
    /// [`BaselineError::Io`] naming the file; tensor failures.
    pub fn save(&self, dir: &Path) -> Result<(), BaselineError> {
        std::fs::create_dir_all(dir).map_err(|e| checkpoint::io(dir, &e))?;
        self.sac
            .save(&dir.join("agent"), serde_json::Value::Null)
            .map_err(controller)?;
        let (reward, mut tensors) = self.reward.state()?;
        let device = Device::Cpu;
        for (k, e) in self.episodes.iter().enumerate() {
            let t = e.rewards.len();
            let d = self.obs_dim + self.act_dim;
            tensors.push((
                format!("episodes.{k}.features"),
                Tensor::from_slice(&e.features, (t, d), &device)?,
            ));
            tensors.push((
                format!("episodes.{k}.rewards"),
                Tensor::from_slice(&e.rewards, t, &device)?,
            ));
            tensors.push((
                format!("episodes.{k}.pdp_error"),
                Tensor::from_slice(&e.pdp_error, t, &device)?,
            ));
        }
        let tensors: HashMap<String, Tensor> = tensors.into_iter().collect();
        candle_core::safetensors::save(&tensors, dir.join("pbrl.safetensors"))?;
        let state = PbrlState {
            config: self.config.clone(),
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            progress: self.progress,
            recent_returns: self.recent_returns.clone(),
            longest_episode: self.longest_episode,
            log: self.log.clone(),
            entropy: self.entropy.clone(),
            teacher: self.teacher.state(),
            rng: RngState::of(&self.rng),
            reward,
            episodes: self.episodes.len(),
            time: self.time,
        };
        checkpoint::write_json(&dir.join("pbrl.json"), &state)
    }

    /// Loads a run saved by [`Self::save`].
    ///
    /// # Errors
    /// [`BaselineError::Io`] for missing files; [`BaselineError::Invalid`] for malformed ones,
    /// naming the file and the field.
    pub fn load(dir: &Path) -> Result<Self, BaselineError> {
        let json = dir.join("pbrl.json");
        let state: PbrlState = checkpoint::read_json(&json)?;
        let bad =
            |problem: String| BaselineError::Invalid(format!("{}: {problem}", json.display()));
        state.config.validate().map_err(|e| bad(e.to_string()))?;
        let (sac, _) = Sac::load(&dir.join("agent")).map_err(controller)?;
        if sac.dims() != (state.obs_dim, state.act_dim) {
            return Err(bad(format!(
                "obs_dim = {} and act_dim = {}, but the agent has {:?}",
                state.obs_dim,
                state.act_dim,
                sac.dims()
            )));
        }
        let p = &state.progress;
        if p.queries > state.config.feedback_budget || p.labelled > p.queries {
            return Err(bad(format!(
                "progress: {} queries asked and {} labelled do not fit a budget of {}",
                p.queries, p.labelled, state.config.feedback_budget
            )));
        }
        if state.episodes > state.config.kept_episodes
            || state.recent_returns.len() > RECENT
            || state.log.len() as u64 != state.progress.episodes
        {
            return Err(bad(format!(
                "{} kept episodes (at most {}), {} recent returns (at most {RECENT}) and {} logged \
                 of {} episodes do not fit",
                state.episodes,
                state.config.kept_episodes,
                state.recent_returns.len(),
                state.log.len(),
                state.progress.episodes
            )));
        }
        let path = dir.join("pbrl.safetensors");
        let tensors = candle_core::safetensors::load(&path, &Device::Cpu)?;
        let in_file = |e: BaselineError| BaselineError::Invalid(format!("{}: {e}", path.display()));
        let reward = RewardModel::from_state(state.reward, &tensors).map_err(in_file)?;
        let d = state.obs_dim + state.act_dim;
        let mut episodes = VecDeque::with_capacity(state.episodes);
        for k in 0..state.episodes {
            let get = |name: String| {
                tensors.get(&name).cloned().ok_or_else(|| {
                    BaselineError::Invalid(format!("{}: lacks {name}", path.display()))
                })
            };
            let features = get(format!("episodes.{k}.features"))?;
            let rewards = get(format!("episodes.{k}.rewards"))?.to_vec1::<f64>()?;
            let pdp_error = get(format!("episodes.{k}.pdp_error"))?.to_vec1::<f64>()?;
            if features.dims() != [rewards.len(), d] || pdp_error.len() != rewards.len() {
                return Err(in_file(BaselineError::Invalid(format!(
                    "episode {k}: features {:?}, {} rewards and {} PDP distances do not fit \
                     {d} features a step",
                    features.dims(),
                    rewards.len(),
                    pdp_error.len()
                ))));
            }
            let episode = Episode {
                features: features.flatten_all()?.to_vec1::<f32>()?,
                rewards,
                pdp_error,
            };
            Segment::new(episode.rewards.clone(), episode.pdp_error.clone())
                .map_err(|e| in_file(BaselineError::Invalid(format!("episode {k}: {e}"))))?;
            episodes.push_back(episode);
        }
        Ok(Self {
            sac,
            reward,
            teacher: Teacher::from_state(state.teacher).map_err(|e| bad(e.to_string()))?,
            entropy: state.entropy,
            rng: state.rng.restore().map_err(|e| bad(e.to_string()))?,
            obs_dim: state.obs_dim,
            act_dim: state.act_dim,
            episodes,
            recent_returns: state.recent_returns,
            longest_episode: state.longest_episode,
            progress: state.progress,
            log: state.log,
            time: state.time,
            config: state.config,
        })
    }
}

/// The reward model's input rows `[obs, act]` of `rows` observations (`o` wide) and actions
/// (`a` wide).
fn features(obs: &[f32], act: &[f32], o: usize, a: usize, rows: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows * (o + a));
    for i in 0..rows {
        out.extend_from_slice(&obs[i * o..(i + 1) * o]);
        out.extend_from_slice(&act[i * a..(i + 1) * a]);
    }
    out
}

/// Mean returns of deterministic episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Mean task return.
    pub true_return: f64,
    /// Mean return less the PDP distances.
    pub user_return: f64,
    /// Mean squared PDP distance per step.
    pub pdp_error: f64,
}

/// Mean returns of `episodes` episodes of `agent`'s mean action, from `env.reset(seed + k)`.
///
/// # Errors
/// Whatever the environment or the agent reports.
pub fn evaluate(
    agent: &mut Sac,
    env: &mut dyn PreferenceEnv,
    episodes: u64,
    seed: u64,
) -> Result<Evaluation, BaselineError> {
    let (mut true_return, mut error, mut steps) = (0.0, 0.0, 0usize);
    for k in 0..episodes {
        let mut obs = env.reset(seed.wrapping_add(k)).map_err(controller)?;
        loop {
            let action = agent.act(&obs, true).map_err(controller)?;
            let step = env.step(&action).map_err(controller)?;
            true_return += step.reward;
            error += env.pdp_error();
            steps += 1;
            obs = step.observation;
            if step.terminal || step.truncated {
                break;
            }
        }
    }
    let n = episodes.max(1) as f64;
    Ok(Evaluation {
        true_return: true_return / n,
        user_return: (true_return - error) / n,
        pdp_error: error / steps.max(1) as f64,
    })
}
