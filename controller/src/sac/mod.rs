//! Soft actor-critic (Haarnoja et al. 2018, with the automatic temperature of the 2019 version):
//! a tanh-squashed Gaussian actor, twin Q critics with Polyak-averaged targets, a learned
//! temperature, a replay buffer and running observation normalisation.
//!
//! Everything random comes from one seeded ChaCha generator (network initialisation, action
//! noise, minibatches), so a run is reproducible for a seed; a checkpoint holds the networks,
//! the optimisers' moments, the replay buffer, the normaliser and the generator's position, so
//! training resumed from it continues exactly as the uninterrupted run would.

pub mod buffer;
pub mod nets;
pub mod policy;

use std::collections::HashMap;
use std::path::Path;

use auc_ipc::SettingError;
use auc_ipc::setting;
use candle_core::{Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::ControllerError;
use buffer::{ReplayBuffer, RunningNorm};
use nets::{Adam, Mlp};

/// An environment SAC can train on: actions are in `[-1, 1]` per entry (the environment maps
/// them to its own ranges).
pub trait ControlEnv {
    /// Observation width.
    fn observation_dim(&self) -> usize;
    /// Action width.
    fn action_dim(&self) -> usize;
    /// Starts an episode.
    ///
    /// # Errors
    /// Whatever the environment reports.
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError>;
    /// Applies an action.
    ///
    /// # Errors
    /// Whatever the environment reports.
    fn step(&mut self, action: &[f64]) -> Result<EnvStep, ControllerError>;
    /// A task-specific figure of the episode just finished, for reports (the behaviour tasks:
    /// the mean absolute velocity-tracking error).
    fn episode_summary(&self) -> Option<f64> {
        None
    }
}

/// One environment step.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvStep {
    /// The next observation.
    pub observation: Vec<f64>,
    /// The reward.
    pub reward: f64,
    /// The episode reached a terminal state (no bootstrapping from it).
    pub terminal: bool,
    /// The episode was cut by a time limit (bootstrapping continues).
    pub truncated: bool,
}

/// SAC's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Hidden layer widths of every network.
    pub hidden: Vec<usize>,
    /// Minibatch size.
    pub batch_size: usize,
    /// Replay capacity (transitions).
    pub buffer_capacity: usize,
    /// Discount.
    pub gamma: f64,
    /// Polyak coefficient of the target critics.
    pub tau: f64,
    /// Step size of the actor, critics and temperature.
    pub learning_rate: f64,
    /// Initial temperature α.
    pub initial_alpha: f64,
    /// Target entropy (default `−action_dim`).
    pub target_entropy: Option<f64>,
    /// Environment steps with uniform random actions before learning starts.
    pub learning_starts: usize,
    /// Normalise observations with running statistics.
    pub normalize_observations: bool,
    /// Clip of normalised observations.
    pub observation_clip: f64,
    /// Seed of every random draw.
    pub seed: u64,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            batch_size: 256,
            buffer_capacity: 1_000_000,
            gamma: 0.99,
            tau: 0.005,
            learning_rate: 3e-4,
            initial_alpha: 1.0,
            target_entropy: None,
            learning_starts: 1000,
            normalize_observations: true,
            observation_clip: 10.0,
            seed: 0,
        }
    }
}

impl SacConfig {
    /// Checks every setting (keys relative to the `[sac]` section).
    ///
    /// # Errors
    /// The first setting that cannot be used.
    pub fn validate(&self) -> Result<(), SettingError> {
        for (i, &width) in self.hidden.iter().enumerate() {
            let key = format!("hidden[{i}]");
            setting::at_least(&key, width, 1)?;
            if width > MAX_HIDDEN_WIDTH {
                return Err(SettingError::new(
                    key,
                    width,
                    format!("must be at most {MAX_HIDDEN_WIDTH}"),
                ));
            }
        }
        setting::at_least("batch_size", self.batch_size, 1)?;
        setting::at_least("buffer_capacity", self.buffer_capacity, self.batch_size)?;
        setting::within("gamma", self.gamma, 0.0, 1.0)?;
        setting::fraction("tau", self.tau)?;
        setting::positive("learning_rate", self.learning_rate)?;
        setting::positive("initial_alpha", self.initial_alpha)?;
        if let Some(entropy) = self.target_entropy {
            setting::finite("target_entropy", entropy)?;
        }
        setting::positive("observation_clip", self.observation_clip)?;
        Ok(())
    }
}

/// Losses and temperature of one update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UpdateStats {
    /// Critic loss.
    pub critic_loss: f64,
    /// Actor loss.
    pub actor_loss: f64,
    /// Temperature after the update.
    pub alpha: f64,
}

/// The agent.
#[derive(Debug)]
pub struct Sac {
    config: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    actor: Mlp,
    q1: Mlp,
    q2: Mlp,
    q1_target: Mlp,
    q2_target: Mlp,
    log_alpha: Var,
    actor_opt: Adam,
    critic_opt: Adam,
    alpha_opt: Adam,
    buffer: ReplayBuffer,
    norm: RunningNorm,
    rng: ChaCha8Rng,
    updates: u64,
    device: Device,
}

const GIB: f64 = (1u64 << 30) as f64;
/// The most memory a replay buffer may take (`buffer_capacity` × the transition's size).
pub const MAX_REPLAY_BYTES: f64 = 16.0 * GIB;
/// The widest hidden layer the settings accept.
pub const MAX_HIDDEN_WIDTH: usize = 16_384;

const LOG_STD_MIN: f64 = -20.0;
const LOG_STD_MAX: f64 = 2.0;

#[derive(Serialize, Deserialize)]
struct State {
    config: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    updates: u64,
    norm: RunningNorm,
    rng_seed: [u8; 32],
    rng_word_pos: String,
    buffer_len: usize,
    buffer_pos: usize,
    extra: serde_json::Value,
}

impl State {
    /// Checks the sizes and counts of a state read from `agent.json` against each other.
    fn check(&self) -> Result<(), String> {
        self.config
            .validate()
            .map_err(|e| e.within("config").to_string())?;
        if self.obs_dim == 0 || self.act_dim == 0 {
            return Err(format!(
                "obs_dim = {} and act_dim = {} must both be positive",
                self.obs_dim, self.act_dim
            ));
        }
        self.norm.check(self.obs_dim)?;
        let capacity = self.config.buffer_capacity;
        if self.buffer_len > capacity {
            return Err(format!(
                "buffer_len = {} exceeds config.buffer_capacity = {capacity}",
                self.buffer_len
            ));
        }
        // The ring fills from 0 and wraps only once full.
        let pos_fits = if self.buffer_len < capacity {
            self.buffer_pos == self.buffer_len
        } else {
            self.buffer_pos < capacity
        };
        if !pos_fits {
            return Err(format!(
                "buffer_pos = {} does not fit buffer_len = {} in a buffer of {capacity}",
                self.buffer_pos, self.buffer_len
            ));
        }
        Ok(())
    }
}

impl Sac {
    /// A fresh agent.
    ///
    /// # Errors
    /// [`ControllerError::Config`] for zero sizes or a batch larger than the buffer.
    pub fn new(obs_dim: usize, act_dim: usize, config: SacConfig) -> Result<Self, ControllerError> {
        if obs_dim == 0 || act_dim == 0 {
            return Err(ControllerError::Config(format!(
                "observation ({obs_dim}) and action ({act_dim}) widths must be positive"
            )));
        }
        config
            .validate()
            .map_err(|e| ControllerError::Config(e.within("sac").to_string()))?;
        let transition = 2 * obs_dim + act_dim + 2;
        let replay_bytes = (config.buffer_capacity as f64) * (transition as f64) * 4.0;
        if replay_bytes > MAX_REPLAY_BYTES {
            return Err(ControllerError::Config(format!(
                "sac.buffer_capacity = {}: {} transitions of {transition} numbers need {:.1} GiB; \
                 the replay buffer may take at most {:.0} GiB",
                config.buffer_capacity,
                config.buffer_capacity,
                replay_bytes / GIB,
                MAX_REPLAY_BYTES / GIB
            )));
        }
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let sizes = |input: usize, output: usize| {
            let mut s = vec![input];
            s.extend(&config.hidden);
            s.push(output);
            s
        };
        let actor = Mlp::new(&sizes(obs_dim, 2 * act_dim), &mut rng, &device)?;
        let q1 = Mlp::new(&sizes(obs_dim + act_dim, 1), &mut rng, &device)?;
        let q2 = Mlp::new(&sizes(obs_dim + act_dim, 1), &mut rng, &device)?;
        let q1_target = Mlp::new(&sizes(obs_dim + act_dim, 1), &mut rng, &device)?;
        let q2_target = Mlp::new(&sizes(obs_dim + act_dim, 1), &mut rng, &device)?;
        q1_target.copy_from(&q1)?;
        q2_target.copy_from(&q2)?;
        let log_alpha =
            Var::from_tensor(&Tensor::new(&[config.initial_alpha.ln() as f32], &device)?)?;
        let lr = config.learning_rate;
        let actor_opt = Adam::new(actor.vars(), lr);
        let critic_opt = Adam::new(q1.vars().into_iter().chain(q2.vars()).collect(), lr);
        let alpha_opt = Adam::new(vec![&log_alpha], lr);
        Ok(Self {
            buffer: ReplayBuffer::new(config.buffer_capacity, obs_dim, act_dim),
            norm: RunningNorm::new(obs_dim, config.observation_clip),
            config,
            obs_dim,
            act_dim,
            actor,
            q1,
            q2,
            q1_target,
            q2_target,
            log_alpha,
            actor_opt,
            critic_opt,
            alpha_opt,
            rng,
            updates: 0,
            device,
        })
    }

    /// The settings.
    pub fn config(&self) -> &SacConfig {
        &self.config
    }

    /// Gradient updates done.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Transitions in the replay buffer.
    pub fn buffer_len(&self) -> usize {
        self.buffer.len
    }

    /// The temperature α.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn alpha(&self) -> Result<f64, ControllerError> {
        Ok(f64::from(
            self.log_alpha.as_tensor().exp()?.to_vec1::<f32>()?[0],
        ))
    }

    fn normalized(&self, raw: &[f32], rows: usize) -> Result<Tensor, ControllerError> {
        let mut out = Vec::with_capacity(raw.len());
        if self.config.normalize_observations {
            self.norm.normalize_into(raw, &mut out);
        } else {
            out.extend_from_slice(raw);
        }
        Ok(Tensor::from_vec(out, (rows, self.obs_dim), &self.device)?)
    }

    /// Samples `tanh(μ + σ ε)` and its log-probability for each row of `obs` (normalised); with
    /// `detached` the actor's parameters are cut from the graph.
    fn sample(
        &mut self,
        obs: &Tensor,
        detached: bool,
    ) -> Result<(Tensor, Tensor), ControllerError> {
        let rows = obs.dim(0)?;
        let out = if detached {
            self.actor.forward_detached(obs)?
        } else {
            self.actor.forward(obs)?
        };
        let mean = out.narrow(1, 0, self.act_dim)?;
        let log_std = out
            .narrow(1, self.act_dim, self.act_dim)?
            .clamp(LOG_STD_MIN as f32, LOG_STD_MAX as f32)?;
        let eps: Vec<f32> = (0..rows * self.act_dim)
            .map(|_| self.rng.sample::<f32, _>(StandardNormal))
            .collect();
        let eps = Tensor::from_vec(eps, (rows, self.act_dim), &self.device)?;
        let pre = (&mean + log_std.exp()?.mul(&eps)?)?;
        let action = pre.tanh()?;
        let gaussian = ((eps.sqr()? * -0.5)? - &log_std)?
            .affine(1.0, -0.5 * (2.0 * std::f64::consts::PI).ln())?;
        let squash = (action.sqr()?.affine(-1.0, 1.0 + 1e-6)?).log()?;
        let log_prob = (gaussian - squash)?.sum_keepdim(1)?;
        Ok((action, log_prob))
    }

    /// An action in `[-1, 1]` for one observation: sampled, or the mean's `tanh` when
    /// `deterministic`.
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for an observation of the wrong width.
    pub fn act(&mut self, obs: &[f64], deterministic: bool) -> Result<Vec<f64>, ControllerError> {
        if obs.len() != self.obs_dim {
            return Err(ControllerError::Shape(format!(
                "observation has {} entries, expected {}",
                obs.len(),
                self.obs_dim
            )));
        }
        let raw: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        let x = self.normalized(&raw, 1)?;
        let action = if deterministic {
            self.actor
                .forward_detached(&x)?
                .narrow(1, 0, self.act_dim)?
                .tanh()?
        } else {
            self.sample(&x, true)?.0
        };
        Ok(action
            .flatten_all()?
            .to_vec1::<f32>()?
            .into_iter()
            .map(f64::from)
            .collect())
    }

    /// A uniform random action (for the steps before learning starts).
    pub fn random_action(&mut self) -> Vec<f64> {
        (0..self.act_dim)
            .map(|_| self.rng.random_range(-1.0..1.0))
            .collect()
    }

    /// Stores a transition and updates the observation statistics.
    pub fn observe(
        &mut self,
        obs: &[f64],
        act: &[f64],
        reward: f64,
        next_obs: &[f64],
        terminal: bool,
    ) {
        self.norm.update(obs);
        self.buffer.push(obs, act, reward, next_obs, terminal);
    }

    fn critic(q: &Mlp, obs: &Tensor, act: &Tensor, detached: bool) -> candle_core::Result<Tensor> {
        let x = Tensor::cat(&[obs, act], 1)?;
        if detached {
            q.forward_detached(&x)
        } else {
            q.forward(&x)
        }
    }

    /// One gradient step of the critics, the actor and the temperature on a minibatch.
    ///
    /// # Errors
    /// [`ControllerError::Config`] while the buffer holds less than a batch; tensor failures.
    pub fn update(&mut self) -> Result<UpdateStats, ControllerError> {
        let b = self.config.batch_size;
        if self.buffer.len < b {
            return Err(ControllerError::Config(format!(
                "the buffer holds {} transitions, a batch needs {b}",
                self.buffer.len
            )));
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut obs = Vec::with_capacity(b * o);
        let mut next = Vec::with_capacity(b * o);
        let mut act = Vec::with_capacity(b * a);
        let mut reward = Vec::with_capacity(b);
        let mut not_terminal = Vec::with_capacity(b);
        for _ in 0..b {
            let i = self.rng.random_range(0..self.buffer.len);
            obs.extend_from_slice(&self.buffer.obs[i * o..(i + 1) * o]);
            next.extend_from_slice(&self.buffer.next_obs[i * o..(i + 1) * o]);
            act.extend_from_slice(&self.buffer.act[i * a..(i + 1) * a]);
            reward.push(self.buffer.reward[i]);
            not_terminal.push(1.0 - self.buffer.terminal[i]);
        }
        let obs = self.normalized(&obs, b)?;
        let next = self.normalized(&next, b)?;
        let act = Tensor::from_vec(act, (b, a), &self.device)?;
        let reward = Tensor::from_vec(reward, (b, 1), &self.device)?;
        let not_terminal = Tensor::from_vec(not_terminal, (b, 1), &self.device)?;
        let alpha = self.log_alpha.as_tensor().detach().exp()?;

        // Critics: y = r + γ (1 − terminal) (min Q'(s', a') − α log π(a'|s')).
        let (next_action, next_log_prob) = self.sample(&next, true)?;
        let q_next = Self::critic(&self.q1_target, &next, &next_action, true)?
            .minimum(&Self::critic(&self.q2_target, &next, &next_action, true)?)?;
        let soft = (q_next - next_log_prob.broadcast_mul(&alpha)?)?;
        let target = (reward + (not_terminal * soft)? * self.config.gamma)?.detach();
        let q1 = Self::critic(&self.q1, &obs, &act, false)?;
        let q2 = Self::critic(&self.q2, &obs, &act, false)?;
        let critic_loss =
            (((q1 - &target)?.sqr()?.mean_all()? + (q2 - &target)?.sqr()?.mean_all()?)? * 0.5)?;
        self.critic_opt.step(&critic_loss.backward()?)?;

        // Actor: minimise α log π(a|s) − min Q(s, a) over fresh actions, critics held fixed.
        let (new_action, log_prob) = self.sample(&obs, false)?;
        let q_new = Self::critic(&self.q1, &obs, &new_action, true)?.minimum(&Self::critic(
            &self.q2,
            &obs,
            &new_action,
            true,
        )?)?;
        let actor_loss = (log_prob.broadcast_mul(&alpha)? - q_new)?.mean_all()?;
        self.actor_opt.step(&actor_loss.backward()?)?;

        // Temperature: minimise −log α (log π + target entropy).
        let target_entropy = self.config.target_entropy.unwrap_or(-(a as f64));
        let gap = log_prob.detach().affine(1.0, target_entropy)?;
        let alpha_loss = gap
            .broadcast_mul(self.log_alpha.as_tensor())?
            .mean_all()?
            .neg()?;
        self.alpha_opt.step(&alpha_loss.backward()?)?;

        self.q1_target.soft_update_from(&self.q1, self.config.tau)?;
        self.q2_target.soft_update_from(&self.q2, self.config.tau)?;
        self.updates += 1;
        Ok(UpdateStats {
            critic_loss: f64::from(critic_loss.to_scalar::<f32>()?),
            actor_loss: f64::from(actor_loss.to_scalar::<f32>()?),
            alpha: self.alpha()?,
        })
    }

    fn tensors(&self) -> Result<HashMap<String, Tensor>, ControllerError> {
        let mut t: HashMap<String, Tensor> = HashMap::new();
        for (name, net) in [
            ("actor", &self.actor),
            ("q1", &self.q1),
            ("q2", &self.q2),
            ("q1_target", &self.q1_target),
            ("q2_target", &self.q2_target),
        ] {
            t.extend(net.named(name));
        }
        t.insert("log_alpha".into(), self.log_alpha.as_tensor().clone());
        t.extend(self.actor_opt.named("adam.actor")?);
        t.extend(self.critic_opt.named("adam.critic")?);
        t.extend(self.alpha_opt.named("adam.alpha")?);
        let (n, o, a) = (self.buffer.len, self.obs_dim, self.act_dim);
        if n > 0 {
            let d = &self.device;
            t.insert(
                "replay.obs".into(),
                Tensor::from_slice(&self.buffer.obs[..n * o], (n, o), d)?,
            );
            t.insert(
                "replay.act".into(),
                Tensor::from_slice(&self.buffer.act[..n * a], (n, a), d)?,
            );
            t.insert(
                "replay.reward".into(),
                Tensor::from_slice(&self.buffer.reward[..n], n, d)?,
            );
            t.insert(
                "replay.next_obs".into(),
                Tensor::from_slice(&self.buffer.next_obs[..n * o], (n, o), d)?,
            );
            t.insert(
                "replay.terminal".into(),
                Tensor::from_slice(&self.buffer.terminal[..n], n, d)?,
            );
        }
        Ok(t)
    }

    /// Saves everything needed to resume into `dir` (`agent.safetensors`, `agent.json`),
    /// with `extra` (the trainer's own state) kept beside it.
    ///
    /// # Errors
    /// [`ControllerError::Io`] and tensor failures.
    pub fn save(&self, dir: &Path, extra: serde_json::Value) -> Result<(), ControllerError> {
        create_dir(dir)?;
        candle_core::safetensors::save(&self.tensors()?, dir.join("agent.safetensors"))?;
        let state = State {
            config: self.config.clone(),
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            updates: self.updates,
            norm: self.norm.clone(),
            rng_seed: self.rng.get_seed(),
            rng_word_pos: self.rng.get_word_pos().to_string(),
            buffer_len: self.buffer.len,
            buffer_pos: self.buffer.pos,
            extra,
        };
        write_json(&dir.join("agent.json"), &state)
    }

    /// Loads an agent saved by [`Self::save`], with the trainer's `extra` state.
    ///
    /// # Errors
    /// [`ControllerError::Io`] for missing files, [`ControllerError::Config`] for a malformed
    /// state, tensor failures for missing or mis-shaped tensors.
    pub fn load(dir: &Path) -> Result<(Self, serde_json::Value), ControllerError> {
        let path = dir.join("agent.json");
        let state: State = read_json(&path)?;
        let bad = |problem: String| ControllerError::BadFile {
            path: path.clone(),
            problem,
        };
        state.check().map_err(bad)?;
        let word_pos: u128 = state
            .rng_word_pos
            .parse()
            .map_err(|e| bad(format!("rng_word_pos = {:?}: {e}", state.rng_word_pos)))?;
        // The actor's shapes must be the ones agent.json describes before anything of that
        // size is allocated.
        let tensors = candle_core::safetensors::load(dir.join("agent.safetensors"), &Device::Cpu)?;
        let stored = Mlp::from_named("actor", &tensors)?.layer_widths();
        let mut described = vec![state.obs_dim];
        described.extend(&state.config.hidden);
        described.push(2 * state.act_dim);
        if stored != described {
            return Err(bad(format!(
                "obs_dim = {}, config.hidden = {:?} and act_dim = {} describe an actor of widths \
                 {described:?}; agent.safetensors holds one of {stored:?}",
                state.obs_dim, state.config.hidden, state.act_dim
            )));
        }
        let mut agent = Self::new(state.obs_dim, state.act_dim, state.config)?;
        for (name, net) in [
            ("actor", &agent.actor),
            ("q1", &agent.q1),
            ("q2", &agent.q2),
            ("q1_target", &agent.q1_target),
            ("q2_target", &agent.q2_target),
        ] {
            net.load(name, &tensors)?;
        }
        let log_alpha = tensors
            .get("log_alpha")
            .ok_or_else(|| ControllerError::Config("checkpoint lacks log_alpha".into()))?;
        agent.log_alpha.set(log_alpha)?;
        agent.actor_opt.load("adam.actor", &tensors)?;
        agent.critic_opt.load("adam.critic", &tensors)?;
        agent.alpha_opt.load("adam.alpha", &tensors)?;
        let (n, o, a) = (state.buffer_len, agent.obs_dim, agent.act_dim);
        if n > 0 {
            let tensor_file = dir.join("agent.safetensors");
            let fill = |name: &str, dst: &mut [f32]| -> Result<(), ControllerError> {
                let values = tensors
                    .get(name)
                    .ok_or_else(|| ControllerError::BadFile {
                        path: tensor_file.clone(),
                        problem: format!("lacks {name}, which buffer_len = {n} needs"),
                    })?
                    .flatten_all()?
                    .to_vec1::<f32>()?;
                if values.len() != dst.len() {
                    return Err(ControllerError::BadFile {
                        path: tensor_file.clone(),
                        problem: format!(
                            "{name} has {} values, buffer_len = {n} needs {}",
                            values.len(),
                            dst.len()
                        ),
                    });
                }
                dst.copy_from_slice(&values);
                Ok(())
            };
            fill("replay.obs", &mut agent.buffer.obs[..n * o])?;
            fill("replay.act", &mut agent.buffer.act[..n * a])?;
            fill("replay.reward", &mut agent.buffer.reward[..n])?;
            fill("replay.next_obs", &mut agent.buffer.next_obs[..n * o])?;
            fill("replay.terminal", &mut agent.buffer.terminal[..n])?;
        }
        agent.buffer.len = n;
        agent.buffer.pos = state.buffer_pos;
        agent.norm = state.norm;
        agent.updates = state.updates;
        agent.rng = ChaCha8Rng::from_seed(state.rng_seed);
        agent.rng.set_word_pos(word_pos);
        Ok((agent, state.extra))
    }

    /// Every parameter, flattened, for comparisons.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn parameters(&self) -> Result<Vec<f32>, ControllerError> {
        let mut out = Vec::new();
        for net in [
            &self.actor,
            &self.q1,
            &self.q2,
            &self.q1_target,
            &self.q2_target,
        ] {
            for v in net.vars() {
                out.extend(v.as_tensor().flatten_all()?.to_vec1::<f32>()?);
            }
        }
        out.extend(self.log_alpha.as_tensor().to_vec1::<f32>()?);
        Ok(out)
    }
}

/// Where a training run is, between episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TrainerState {
    /// Environment steps taken.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
}

/// What an episode of training produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeReport {
    /// Episode index.
    pub episode: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Undiscounted return.
    pub episode_return: f64,
    /// Steps in the episode.
    pub length: usize,
    /// The environment's [`ControlEnv::episode_summary`].
    pub summary: Option<f64>,
}

/// Trains whole episodes until at least `total_steps` environment steps have been taken (one
/// gradient step per environment step once learning has started), calling `on_episode` after
/// each. Episode `k` starts from `env.reset(seed + k)`.
///
/// # Errors
/// Whatever the environment or an update reports.
pub fn train(
    agent: &mut Sac,
    env: &mut dyn ControlEnv,
    state: &mut TrainerState,
    total_steps: u64,
    on_episode: &mut dyn FnMut(&EpisodeReport, &Sac, &TrainerState) -> Result<(), ControllerError>,
) -> Result<(), ControllerError> {
    if env.observation_dim() != agent.obs_dim || env.action_dim() != agent.act_dim {
        return Err(ControllerError::Shape(
            "the environment's sizes differ from the agent's".into(),
        ));
    }
    while state.env_steps < total_steps {
        let mut obs = env.reset(agent.config.seed.wrapping_add(state.episodes))?;
        let (mut episode_return, mut length) = (0.0, 0usize);
        loop {
            let action = if (state.env_steps as usize) < agent.config.learning_starts {
                agent.random_action()
            } else {
                agent.act(&obs, false)?
            };
            let step = env.step(&action)?;
            agent.observe(&obs, &action, step.reward, &step.observation, step.terminal);
            state.env_steps += 1;
            episode_return += step.reward;
            length += 1;
            if state.env_steps as usize >= agent.config.learning_starts
                && agent.buffer.len >= agent.config.batch_size
            {
                agent.update()?;
            }
            obs = step.observation;
            if step.terminal || step.truncated {
                break;
            }
        }
        state.episodes += 1;
        let report = EpisodeReport {
            episode: state.episodes - 1,
            env_steps: state.env_steps,
            episode_return,
            length,
            summary: env.episode_summary(),
        };
        on_episode(&report, agent, state)?;
    }
    Ok(())
}

/// The mean of a value over a slice, for reports.
pub fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        0.0
    } else {
        values.iter().sum::<f64>() / values.len() as f64
    }
}

impl Sac {
    /// The widths the agent was built for: (observation, action).
    pub fn dims(&self) -> (usize, usize) {
        (self.obs_dim, self.act_dim)
    }
}

/// Creates `dir` and its parents.
pub(crate) fn create_dir(dir: &Path) -> Result<(), ControllerError> {
    std::fs::create_dir_all(dir).map_err(|source| ControllerError::Io {
        action: "creating",
        path: dir.into(),
        source,
    })
}

/// Writes `value` to `path` as pretty-printed JSON.
pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ControllerError> {
    let text =
        serde_json::to_string_pretty(value).map_err(|e| ControllerError::Config(e.to_string()))?;
    std::fs::write(path, text).map_err(|source| ControllerError::Io {
        action: "writing",
        path: path.into(),
        source,
    })
}

/// Reads the JSON file at `path`; a malformed one is a [`ControllerError::Config`] naming it.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ControllerError> {
    let text = std::fs::read_to_string(path).map_err(|source| ControllerError::Io {
        action: "reading",
        path: path.into(),
        source,
    })?;
    auc_ipc::json::from_str(&text).map_err(|e| ControllerError::BadFile {
        path: path.into(),
        problem: e.to_string(),
    })
}
