//! The agent: construction, acting, and one gradient update.

use candle_core::{Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use super::buffer::{ReplayBuffer, RunningNorm};
use auc_ipc::SettingError;
use auc_numerics::AdamConfig;

use super::nets::{Adam, Mlp};
use super::{GIB, LOG_STD_MAX, LOG_STD_MIN, MAX_REPLAY_BYTES, Sac, SacConfig};
use crate::ControllerError;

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

impl Sac {
    /// A fresh agent.
    ///
    /// # Errors
    /// [`ControllerError::Setting`] for zero widths, settings out of range or a replay buffer
    /// past its memory bound.
    pub fn new(obs_dim: usize, act_dim: usize, config: SacConfig) -> Result<Self, ControllerError> {
        if obs_dim == 0 || act_dim == 0 {
            let (key, value) = if obs_dim == 0 {
                ("observation_dim", obs_dim)
            } else {
                ("action_dim", act_dim)
            };
            return Err(SettingError::new(key, value, "must be positive").into());
        }
        config.validate().map_err(|e| e.within("sac"))?;
        let transition = 2 * obs_dim + act_dim + 2;
        let replay_bytes = (config.buffer_capacity as f64) * (transition as f64) * 4.0;
        if replay_bytes > MAX_REPLAY_BYTES {
            return Err(SettingError::new(
                "sac.buffer_capacity",
                config.buffer_capacity,
                format!(
                    "{} transitions of {transition} numbers need {:.1} GiB; the replay buffer may \
                     take at most {:.0} GiB",
                    config.buffer_capacity,
                    replay_bytes / GIB,
                    MAX_REPLAY_BYTES / GIB
                ),
            )
            .into());
        }
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let actor = Mlp::new(
            &layer_sizes(obs_dim, &config.hidden, 2 * act_dim),
            &mut rng,
            &device,
        )?;
        let Critics {
            q1,
            q2,
            q1_target,
            q2_target,
            critic_opt,
        } = Critics::new(obs_dim + act_dim, &config, &mut rng, &device)?;
        let log_alpha =
            Var::from_tensor(&Tensor::new(&[config.initial_alpha.ln() as f32], &device)?)?;
        let lr = config.learning_rate;
        let actor_opt = Adam::new(&actor.vars(), AdamConfig::with_learning_rate(lr));
        let alpha_opt = Adam::new(
            &[&log_alpha],
            AdamConfig::with_learning_rate(config.temperature_learning_rate()),
        );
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

    /// Steps the temperature at `rate` from now on (`None`: the networks' step size); its Adam
    /// moments are kept.
    ///
    /// # Errors
    /// [`ControllerError::Setting`] for a rate that is not positive and finite.
    pub fn set_alpha_learning_rate(&mut self, rate: Option<f64>) -> Result<(), ControllerError> {
        let config = SacConfig {
            alpha_learning_rate: rate,
            ..self.config.clone()
        };
        config.validate().map_err(|e| e.within("sac"))?;
        self.alpha_opt
            .set_learning_rate(config.temperature_learning_rate());
        self.config = config;
        Ok(())
    }

    /// Gradient updates done.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Transitions in the replay buffer.
    pub fn buffer_len(&self) -> usize {
        self.buffer.len
    }

    /// Makes the actor's mean action 0 for every observation (its output layer's mean columns,
    /// weights and bias, set to zero; the spread's untouched): an agent whose deterministic
    /// behaviour is the action `0` before it learns anything — for a baseline whose action `0`
    /// is the defaults, the behaviour AUC starts from.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn centre_actor(&mut self) -> Result<(), ControllerError> {
        let Some(last) = self.actor.vars().last().copied() else {
            return Ok(());
        };
        let w = last.as_tensor();
        let (rows, cols) = w.dims2()?;
        let mut values = w.flatten_all()?.to_vec1::<f32>()?;
        for row in values.chunks_mut(cols) {
            for v in &mut row[..self.act_dim.min(cols)] {
                *v = 0.0;
            }
        }
        last.set(&Tensor::from_vec(values, (rows, cols), w.device())?)?;
        Ok(())
    }

    /// Empties the replay buffer (its capacity kept): an agent to hand on without the
    /// transitions — and rewards — of the run that trained it (a baseline's initial policy).
    pub fn forget_replay(&mut self) {
        self.buffer.len = 0;
        self.buffer.pos = 0;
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

    pub(super) fn normalized(&self, raw: &[f32], rows: usize) -> Result<Tensor, ControllerError> {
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
    pub(super) fn sample(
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

    pub(super) fn critic(
        q: &Mlp,
        obs: &Tensor,
        act: &Tensor,
        detached: bool,
    ) -> candle_core::Result<Tensor> {
        let x = Tensor::cat(&[obs, act], 1)?;
        if detached {
            q.forward_detached(&x)
        } else {
            q.forward(&x)
        }
    }

    /// Draws a minibatch of `batch_size` transitions (uniformly, with replacement) from the
    /// replay buffer.
    ///
    /// # Errors
    /// [`ControllerError::TooFewTransitions`] while the buffer holds less than a batch.
    pub fn sample_batch(&mut self) -> Result<Batch, ControllerError> {
        let b = self.config.batch_size;
        if self.buffer.len < b {
            return Err(ControllerError::TooFewTransitions {
                have: self.buffer.len,
                need: b,
            });
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut batch = Batch {
            rows: b,
            obs: Vec::with_capacity(b * o),
            act: Vec::with_capacity(b * a),
            reward: Vec::with_capacity(b),
            next_obs: Vec::with_capacity(b * o),
            not_terminal: Vec::with_capacity(b),
        };
        for _ in 0..b {
            let i = self.rng.random_range(0..self.buffer.len);
            batch
                .obs
                .extend_from_slice(&self.buffer.obs[i * o..(i + 1) * o]);
            batch
                .next_obs
                .extend_from_slice(&self.buffer.next_obs[i * o..(i + 1) * o]);
            batch
                .act
                .extend_from_slice(&self.buffer.act[i * a..(i + 1) * a]);
            batch.reward.push(self.buffer.reward[i]);
            batch.not_terminal.push(1.0 - self.buffer.terminal[i]);
        }
        Ok(batch)
    }

    /// One gradient step of the critics, the actor and the temperature on a minibatch drawn
    /// from the replay buffer.
    ///
    /// # Errors
    /// [`ControllerError::TooFewTransitions`] while the buffer holds less than a batch; tensor
    /// failures.
    pub fn update(&mut self) -> Result<UpdateStats, ControllerError> {
        let batch = self.sample_batch()?;
        self.update_on(&batch)
    }

    /// One gradient step of the critics, the actor and the temperature on `batch`, with the
    /// rewards it carries (a caller may have replaced the stored ones, as PEBBLE's state-entropy
    /// pre-training does).
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for a batch of the wrong widths; tensor failures.
    pub fn update_on(&mut self, batch: &Batch) -> Result<UpdateStats, ControllerError> {
        let (o, a, b) = (self.obs_dim, self.act_dim, batch.rows);
        batch.check(o, a)?;
        let obs = self.normalized(&batch.obs, b)?;
        let next = self.normalized(&batch.next_obs, b)?;
        let act = Tensor::from_slice(&batch.act, (b, a), &self.device)?;
        let reward = Tensor::from_slice(&batch.reward, (b, 1), &self.device)?;
        let not_terminal = Tensor::from_slice(&batch.not_terminal, (b, 1), &self.device)?;
        let alpha = self.log_alpha.as_tensor().detach().exp()?;

        // Critics: y = r + γ (1 − terminal) (min Q'(s', a') − α log π(a'|s')).
        let soft = self.soft_value_of(&next, &alpha)?;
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

impl Sac {
    /// The widths the agent was built for: (observation, action).
    pub fn dims(&self) -> (usize, usize) {
        (self.obs_dim, self.act_dim)
    }
}

/// Widths of a network: `input`, the hidden layers, `output`.
fn layer_sizes(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    let mut sizes = vec![input];
    sizes.extend(hidden);
    sizes.push(output);
    sizes
}

/// Twin critics on `input` features, their targets (copies of them) and the critics' Adam,
/// drawn in that order from `rng` (as a fresh agent and PEBBLE's critic reset both draw them).
struct Critics {
    q1: Mlp,
    q2: Mlp,
    q1_target: Mlp,
    q2_target: Mlp,
    critic_opt: Adam,
}

impl Critics {
    fn new(
        input: usize,
        config: &SacConfig,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Self, ControllerError> {
        let sizes = layer_sizes(input, &config.hidden, 1);
        let q1 = Mlp::new(&sizes, rng, device)?;
        let q2 = Mlp::new(&sizes, rng, device)?;
        let q1_target = Mlp::new(&sizes, rng, device)?;
        let q2_target = Mlp::new(&sizes, rng, device)?;
        q1_target.copy_from(&q1)?;
        q2_target.copy_from(&q2)?;
        let vars: Vec<&Var> = q1.vars().into_iter().chain(q2.vars()).collect();
        let critic_opt = Adam::new(&vars, AdamConfig::with_learning_rate(config.learning_rate));
        Ok(Self {
            q1,
            q2,
            q1_target,
            q2_target,
            critic_opt,
        })
    }
}

/// What [`Sac::relabel`] calls: rewards for `(observations, actions, rows)`.
pub type Relabel<'a> = dyn FnMut(&[f32], &[f32], usize) -> Result<Vec<f32>, ControllerError> + 'a;

/// A minibatch of transitions, observations as stored (not normalised), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Transitions.
    pub rows: usize,
    /// Observations, `[rows, obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions, `[rows, act_dim]`.
    pub act: Vec<f32>,
    /// Rewards, `[rows]`.
    pub reward: Vec<f32>,
    /// Next observations, `[rows, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// 0 where the transition ended in a terminal state, else 1.
    pub not_terminal: Vec<f32>,
}

impl Batch {
    fn check(&self, obs_dim: usize, act_dim: usize) -> Result<(), ControllerError> {
        let n = self.rows;
        let sizes = [
            ("obs", self.obs.len(), n * obs_dim),
            ("act", self.act.len(), n * act_dim),
            ("reward", self.reward.len(), n),
            ("next_obs", self.next_obs.len(), n * obs_dim),
            ("not_terminal", self.not_terminal.len(), n),
        ];
        for (name, got, expected) in sizes {
            if got != expected {
                return Err(ControllerError::Shape(format!(
                    "batch.{name} has {got} entries, expected {expected} for {n} rows"
                )));
            }
        }
        if n == 0 {
            return Err(ControllerError::Shape("an empty batch".into()));
        }
        Ok(())
    }
}

impl Sac {
    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// Replaces every stored reward by `reward(obs, act, rows)` (PEBBLE's relabelling after a
    /// reward update), `chunk` transitions at a time, oldest slot first.
    ///
    /// # Errors
    /// [`ControllerError::Shape`] when `reward` returns the wrong count or a non-finite value
    /// (the buffer keeps its rewards then); whatever `reward` reports.
    pub fn relabel(
        &mut self,
        chunk: usize,
        reward: &mut Relabel<'_>,
    ) -> Result<(), ControllerError> {
        let (o, a, n) = (self.obs_dim, self.act_dim, self.buffer.len);
        let chunk = chunk.max(1);
        let mut fresh = Vec::with_capacity(n);
        for start in (0..n).step_by(chunk) {
            let rows = chunk.min(n - start);
            let r = reward(
                &self.buffer.obs[start * o..(start + rows) * o],
                &self.buffer.act[start * a..(start + rows) * a],
                rows,
            )?;
            if r.len() != rows {
                return Err(ControllerError::Shape(format!(
                    "relabelling returned {} rewards for {rows} transitions",
                    r.len()
                )));
            }
            if let Some(k) = r.iter().position(|v| !v.is_finite()) {
                return Err(ControllerError::Shape(format!(
                    "relabelling gave transition {} the reward {}",
                    start + k,
                    r[k]
                )));
            }
            fresh.extend(r);
        }
        self.buffer.reward[..n].copy_from_slice(&fresh);
        Ok(())
    }

    /// New critics, targets and critic optimiser (PEBBLE's `reset_critic` after pre-training);
    /// the actor, the temperature, the buffer and the normaliser are kept.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn reset_critic(&mut self) -> Result<(), ControllerError> {
        let critics = Critics::new(
            self.obs_dim + self.act_dim,
            &self.config,
            &mut self.rng,
            &self.device,
        )?;
        self.q1 = critics.q1;
        self.q2 = critics.q2;
        self.q1_target = critics.q1_target;
        self.q2_target = critics.q2_target;
        self.critic_opt = critics.critic_opt;
        Ok(())
    }

    /// The twin critics (not the targets).
    pub fn critics(&self) -> [&Mlp; 2] {
        [&self.q1, &self.q2]
    }

    /// The critics' input for raw observations and actions: `[normalised obs, act]`, `[rows,
    /// obs_dim + act_dim]`.
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for slices of the wrong lengths.
    pub fn critic_input(
        &self,
        obs: &[f32],
        act: &[f32],
        rows: usize,
    ) -> Result<Tensor, ControllerError> {
        if obs.len() != rows * self.obs_dim || act.len() != rows * self.act_dim {
            return Err(ControllerError::Shape(format!(
                "{} observation and {} action entries are not {rows} rows of {} and {}",
                obs.len(),
                act.len(),
                self.obs_dim,
                self.act_dim
            )));
        }
        let obs = self.normalized(obs, rows)?;
        let act = Tensor::from_slice(act, (rows, self.act_dim), &self.device)?;
        Ok(Tensor::cat(&[&obs, &act], 1)?)
    }

    /// The soft value of each raw next observation under the target critics,
    /// `min Q'(s', a') − α log π(a'|s')` with `a'` drawn from the policy (no gradients).
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for a slice that is not rows of observations.
    pub fn soft_value(&mut self, next_obs: &[f32]) -> Result<Vec<f32>, ControllerError> {
        if next_obs.is_empty() || !next_obs.len().is_multiple_of(self.obs_dim) {
            return Err(ControllerError::Shape(format!(
                "{} entries are not rows of {} observations",
                next_obs.len(),
                self.obs_dim
            )));
        }
        let rows = next_obs.len() / self.obs_dim;
        let next = self.normalized(next_obs, rows)?;
        let alpha = self.log_alpha.as_tensor().detach().exp()?;
        let soft = self.soft_value_of(&next, &alpha)?;
        Ok(soft.flatten_all()?.to_vec1::<f32>()?)
    }

    /// `min Q'(s', a') − α log π(a'|s')` of normalised next observations (`[rows, 1]`, no
    /// gradients), `a'` drawn from the policy.
    fn soft_value_of(&mut self, next: &Tensor, alpha: &Tensor) -> Result<Tensor, ControllerError> {
        let (next_action, next_log_prob) = self.sample(next, true)?;
        let q_next = Self::critic(&self.q1_target, next, &next_action, true)?
            .minimum(&Self::critic(&self.q2_target, next, &next_action, true)?)?;
        Ok((q_next - next_log_prob.broadcast_mul(alpha)?)?)
    }

    /// The critics' step size.
    pub fn critic_learning_rate(&self) -> f64 {
        self.critic_opt.learning_rate()
    }
}
