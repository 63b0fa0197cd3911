//! A run's checkpoint between episodes: the agent in `agent/`, the scalars in `pbrl.json`, the
//! reward model and the kept episodes in `pbrl.safetensors`.

use std::collections::{HashMap, VecDeque};
use std::path::Path;

use auc_controller::sac::Sac;
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use super::{Episode, EpisodeLog, Pbrl, PbrlConfig, RECENT, RunProgress, TimeSplit, controller};
use crate::BaselineError;
use crate::checkpoint::{self, RngState};
use crate::entropy::StateEntropy;
use crate::reward::RewardModel;
use crate::teacher::{Segment, Teacher};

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
    /// [`BaselineError::Io`] for missing files; [`BaselineError::BadFile`] for malformed ones,
    /// naming the file and the field.
    pub fn load(dir: &Path) -> Result<Self, BaselineError> {
        let json = dir.join("pbrl.json");
        let state: PbrlState = checkpoint::read_json(&json)?;
        let bad = |problem: String| BaselineError::bad_file(&json, problem);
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
        let in_file = |e: BaselineError| BaselineError::bad_file(&path, e);
        let reward = RewardModel::from_state(state.reward, &tensors).map_err(in_file)?;
        let d = state.obs_dim + state.act_dim;
        let mut episodes = VecDeque::with_capacity(state.episodes);
        for k in 0..state.episodes {
            let get = |name: String| {
                tensors
                    .get(&name)
                    .cloned()
                    .ok_or_else(|| BaselineError::bad_file(&path, format!("lacks {name}")))
            };
            let features = get(format!("episodes.{k}.features"))?;
            let rewards = get(format!("episodes.{k}.rewards"))?.to_vec1::<f64>()?;
            let pdp_error = get(format!("episodes.{k}.pdp_error"))?.to_vec1::<f64>()?;
            if features.dims() != [rewards.len(), d] || pdp_error.len() != rewards.len() {
                return Err(BaselineError::bad_file(
                    &path,
                    format!(
                        "episode {k}: features {:?}, {} rewards and {} PDP distances do not fit \
                         {d} features a step",
                        features.dims(),
                        rewards.len(),
                        pdp_error.len()
                    ),
                ));
            }
            let episode = Episode {
                features: features.flatten_all()?.to_vec1::<f32>()?,
                rewards,
                pdp_error,
            };
            Segment::new(episode.rewards.clone(), episode.pdp_error.clone())
                .map_err(|e| in_file(e.within(format!("episode {k}"))))?;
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
