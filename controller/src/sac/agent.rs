//! The agent: construction, acting, and one gradient update.

use candle_core::{Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use super::buffer::{ReplayBuffer, RunningNorm};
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
