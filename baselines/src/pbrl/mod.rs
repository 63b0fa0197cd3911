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
//! What differs between the methods is in [`methods`], one [`PbrlMethod`] each; the settings
//! are in [`config`], the checkpoint in [`state`].
//!
//! Episodes start from `env.reset(seed + k)`; every random draw comes from generators seeded
//! by `seed`, so a run is reproducible for a seed.

use std::collections::VecDeque;
use std::time::Instant;

use auc_controller::ControllerError;
use auc_controller::sac::{ControlEnv, Sac, SacConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::BaselineError;
use crate::entropy::StateEntropy;
use crate::reward::{RewardModel, Selection};
use crate::teacher::{Segment, Teacher};

mod config;
mod evaluate;
mod methods;
mod state;

pub use config::{Method, MrnConfig, PbrlConfig};
pub use evaluate::{Evaluation, evaluate};
pub use methods::{Mrn, PbrlMethod, Pebble, Surf, TaskReward};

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

/// The agent's error as the run's: a setting stays a setting.
fn controller(e: ControllerError) -> BaselineError {
    match e {
        ControllerError::Setting(s) => BaselineError::Setting(s),
        e => BaselineError::Numerical(format!("agent: {e}")),
    }
}

impl Pbrl {
    /// A fresh run for an environment of these widths.
    ///
    /// # Errors
    /// [`BaselineError::Setting`] for bad settings.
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
        .map_err(controller)?;
        Self::with_agent(config, sac)
    }

    /// A run that starts from a trained agent (the DMC baselines' unbiased-teacher policy); its
    /// replay buffer and optimisers come along, its temperature stepped at the run's
    /// `sac.alpha_learning_rate` from now on.
    ///
    /// # Errors
    /// [`BaselineError::Setting`] for bad settings.
    pub fn with_agent(config: PbrlConfig, mut sac: Sac) -> Result<Self, BaselineError> {
        config.validate()?;
        sac.set_alpha_learning_rate(config.sac.alpha_learning_rate)
            .map_err(controller)?;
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
        for (what, agent, given) in [
            (
                "the environment's observations",
                self.obs_dim,
                env.observation_dim(),
            ),
            ("the environment's actions", self.act_dim, env.action_dim()),
        ] {
            if given != agent {
                return Err(BaselineError::mismatch(what, agent, given));
            }
        }
        while self.progress.env_steps < total_steps {
            self.episode(env)?;
            let last = self
                .log
                .last()
                .cloned()
                .ok_or(BaselineError::Rule("an episode is recorded as it ends"))?;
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
        let method = self.config.method.implementation();
        let mut episode = Episode {
            features: Vec::new(),
            rewards: Vec::new(),
            pdp_error: Vec::new(),
        };
        loop {
            method.before_step(self)?;
            let start = Instant::now();
            let action = if self.progress.env_steps < self.config.seed_steps {
                self.sac.random_action()
            } else {
                self.sac.act(&obs, false).map_err(controller)?
            };
            let step = env.step(&action).map_err(controller)?;
            let error = env.pdp_error();
            if !error.is_finite() || error < 0.0 {
                return Err(BaselineError::not_finite(
                    "the PDP distance the environment reported (finite, ≥ 0)",
                    error,
                ));
            }
            let features: Vec<f32> = obs.iter().chain(&action).map(|&v| v as f32).collect();
            let stored = method.stored_reward(self, step.reward, &features)?;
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

    /// B-Pref's schedule before each environment step ([`PbrlMethod::before_step`]'s default).
    fn preference_schedule(&mut self) -> Result<(), BaselineError> {
        let t = self.progress.env_steps;
        let c = &self.config;
        let feedback_start = c.seed_steps + c.unsup_steps;
        let (seed_steps, interact, budget) = (c.seed_steps, c.interact, c.feedback_budget);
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
            self.config.method.implementation().update(self)?;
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
                    .map_err(|e| ControllerError::external("reward model", e))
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
        let method = self.config.method.implementation();
        method.after_labels(self, &eligible, count)?;
        if self.reward.labelled() > 0 {
            method.learn_reward(self)?;
        }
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
