//! The learned reward (`../shared/PBRL.md` §2, after `BPref reward_model.py`): an ensemble of
//! MLPs on (observation, action), trained on the teacher's labels by the Bradley–Terry
//! cross-entropy over summed segment rewards, and the query selection schemes.
//!
//! Per member: `Linear(d, 256) → LeakyReLU → Linear(256, 256) → LeakyReLU → Linear(256, 256) →
//! LeakyReLU → Linear(256, 1) → tanh` (LeakyReLU slope 0.01, PyTorch's default `nn.Linear`
//! initialisation). One Adam over every member's parameters (`lr = 3e-4`); each member draws
//! its own permutation of the labelled pairs, minibatches of 128, the members' losses summed,
//! one step per minibatch; an epoch is one pass; learning stops early once the mean training
//! accuracy exceeds 97 %. The agent's reward is the members' mean.

use auc_numerics::dense::{Activation, dense};
use auc_numerics::{Adam, AdamConfig};
use candle_core::{D, Device, Tensor, Var};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use auc_ipc::setting;

use crate::BaselineError;
use crate::teacher::Label;

mod selection;
mod state;
mod surf;

pub use selection::Selection;
pub use state::RewardState;
pub use surf::SurfConfig;

/// Sizes and training settings of the reward model (B-Pref's defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// Members of the ensemble.
    pub ensemble: usize,
    /// Width of each hidden layer.
    pub hidden: usize,
    /// Hidden layers.
    pub layers: usize,
    /// Adam's step size.
    pub learning_rate: f64,
    /// Labelled pairs per minibatch.
    pub batch_size: usize,
    /// At most this many epochs per feedback round (B-Pref's `reward_update`).
    pub max_epochs: usize,
    /// Stop once the mean training accuracy exceeds this.
    pub stop_accuracy: f64,
    /// Labelled pairs kept (a ring buffer).
    pub capacity: usize,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            ensemble: 3,
            hidden: 256,
            layers: 3,
            learning_rate: 3e-4,
            batch_size: 128,
            max_epochs: 50,
            stop_accuracy: 0.97,
            capacity: 500_000,
        }
    }
}

/// One member: per layer the weights `[in + 1, out]`, the bias their last row, each layer one
/// [`dense`] op (LeakyReLU between layers, tanh on the output).
#[derive(Debug)]
struct Member {
    layers: Vec<Var>,
}

/// PyTorch's `LeakyReLU` slope.
const LEAKY_SLOPE: f32 = 0.01;

impl Member {
    fn new(sizes: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> candle_core::Result<Self> {
        let layers = auc_numerics::dense::layers(sizes, rng, device)?;
        Ok(Self { layers })
    }

    /// `x` `[N, d]` → rewards `[N]` in (−1, 1), with gradients to the weights unless
    /// `detached`.
    fn forward(&self, x: &Tensor, detached: bool) -> candle_core::Result<Tensor> {
        let mut h = x.contiguous()?;
        let last = self.layers.len() - 1;
        for (i, w) in self.layers.iter().enumerate() {
            let activation = if i < last {
                Activation::LeakyRelu(LEAKY_SLOPE)
            } else {
                Activation::Tanh
            };
            let w = if detached {
                w.as_tensor().detach()
            } else {
                w.as_tensor().clone()
            };
            // The first layer's input is data: no gradient for it.
            h = dense(&h, &w, activation, !detached, i > 0)?;
        }
        h.squeeze(1)
    }

    fn vars(&self) -> Vec<&Var> {
        self.layers.iter().collect()
    }
}

/// A labelled pair: both segments' features `[H, d]` row-major and the target over
/// (first, second).
#[derive(Debug, Clone, PartialEq)]
struct LabelledPair {
    first: Vec<f32>,
    second: Vec<f32>,
    target: [f32; 2],
}

/// What one round of reward learning did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LearnReport {
    /// Epochs run.
    pub epochs: usize,
    /// Mean training accuracy over the members at the last epoch (hard labels only).
    pub accuracy: f64,
}

/// The reward ensemble and its labelled pairs.
#[derive(Debug)]
pub struct RewardModel {
    config: RewardConfig,
    dim: usize,
    members: Vec<Member>,
    adam: Adam<f32>,
    rng: ChaCha8Rng,
    pairs: Vec<LabelledPair>,
    next: usize,
    unlabelled: Vec<(Vec<f32>, Vec<f32>)>,
    next_unlabelled: usize,
    device: Device,
}

impl RewardModel {
    /// A fresh ensemble on inputs of `dim` features (observation and action concatenated).
    ///
    /// # Errors
    /// [`BaselineError::Rule`] for no input feature, [`BaselineError::Setting`] for an empty
    /// ensemble, a zero width, batch or capacity, or a step size or accuracy out of range.
    pub fn new(dim: usize, config: RewardConfig, seed: u64) -> Result<Self, BaselineError> {
        if dim == 0 {
            return Err(BaselineError::Rule(
                "the reward model needs at least one input feature",
            ));
        }
        for (key, value) in [
            ("reward.ensemble", config.ensemble),
            ("reward.hidden", config.hidden),
            ("reward.layers", config.layers),
            ("reward.batch_size", config.batch_size),
            ("reward.capacity", config.capacity),
        ] {
            setting::at_least(key, value, 1)?;
        }
        setting::positive("reward.learning_rate", config.learning_rate)?;
        setting::within("reward.stop_accuracy", config.stop_accuracy, 0.0, 1.0)?;
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sizes = vec![dim];
        sizes.extend(std::iter::repeat_n(config.hidden, config.layers));
        sizes.push(1);
        let members = (0..config.ensemble)
            .map(|_| Member::new(&sizes, &mut rng, &device))
            .collect::<candle_core::Result<Vec<_>>>()
            .map_err(tensor_error)?;
        let vars: Vec<&Var> = members.iter().flat_map(Member::vars).collect();
        let adam = Adam::new(&vars, AdamConfig::with_learning_rate(config.learning_rate));
        Ok(Self {
            config,
            dim,
            members,
            adam,
            rng,
            pairs: Vec::new(),
            next: 0,
            unlabelled: Vec::new(),
            next_unlabelled: 0,
            device,
        })
    }

    /// Input features per step.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Labelled pairs held.
    pub fn labelled(&self) -> usize {
        self.pairs.len()
    }

    /// The reward of each row of `x` (`[N, d]` row-major), the members' mean.
    ///
    /// # Errors
    /// [`BaselineError::Mismatch`] for a length that is not a multiple of `d`,
    /// [`BaselineError::NotFinite`] for a non-finite feature.
    pub fn reward(&self, x: &[f32]) -> Result<Vec<f32>, BaselineError> {
        let per_member = self.member_rewards(x)?;
        let n = per_member[0].len();
        Ok((0..n)
            .map(|i| per_member.iter().map(|r| r[i]).sum::<f32>() / per_member.len() as f32)
            .collect())
    }

    /// Each member's reward of each row of `x`.
    fn member_rewards(&self, x: &[f32]) -> Result<Vec<Vec<f32>>, BaselineError> {
        self.check_features(x)?;
        let n = x.len() / self.dim;
        let x = Tensor::from_slice(x, (n, self.dim), &self.device).map_err(tensor_error)?;
        self.members
            .iter()
            .map(|m| {
                m.forward(&x, true)
                    .and_then(|r| r.to_vec1::<f32>())
                    .map_err(tensor_error)
            })
            .collect()
    }

    fn check_features(&self, x: &[f32]) -> Result<(), BaselineError> {
        if x.is_empty() || !x.len().is_multiple_of(self.dim) {
            return Err(BaselineError::mismatch(
                format!("features in whole rows of {}", self.dim),
                x.len().next_multiple_of(self.dim).max(self.dim),
                x.len(),
            ));
        }
        if let Some(k) = x.iter().position(|v| !v.is_finite()) {
            return Err(BaselineError::not_finite(format!("feature {k}"), x[k]));
        }
        Ok(())
    }

    /// Adds labelled pairs (segments as `[H, d]` features); the oldest go once the buffer is
    /// full.
    ///
    /// # Errors
    /// [`BaselineError::Mismatch`] or [`BaselineError::NotFinite`] for segments of different or
    /// malformed shapes; nothing is
    /// added then.
    pub fn add(&mut self, pairs: &[(Vec<f32>, Vec<f32>, Label)]) -> Result<(), BaselineError> {
        for (k, (a, b, _)) in pairs.iter().enumerate() {
            self.check_features(a)
                .and_then(|()| self.check_features(b))
                .map_err(|e| e.within(format!("labelled pair {k}")))?;
            if a.len() != b.len() {
                return Err(BaselineError::mismatch(
                    format!("labelled pair {k}: the second segment's steps"),
                    a.len() / self.dim,
                    b.len() / self.dim,
                ));
            }
        }
        for (a, b, label) in pairs {
            let t = label.target();
            let pair = LabelledPair {
                first: a.clone(),
                second: b.clone(),
                target: [t[0] as f32, t[1] as f32],
            };
            if self.pairs.len() < self.config.capacity {
                self.pairs.push(pair);
            } else {
                self.pairs[self.next] = pair;
            }
            self.next = (self.next + 1) % self.config.capacity;
        }
        Ok(())
    }

    /// Learns until the mean training accuracy exceeds the stop accuracy, at most
    /// `max_epochs` epochs.
    ///
    /// # Errors
    /// Numerical failures; no labelled pairs.
    pub fn learn(&mut self) -> Result<LearnReport, BaselineError> {
        let mut report = LearnReport {
            epochs: 0,
            accuracy: 0.0,
        };
        for _ in 0..self.config.max_epochs {
            report.accuracy = self.train_epoch()?;
            report.epochs += 1;
            if report.accuracy > self.config.stop_accuracy {
                break;
            }
        }
        Ok(report)
    }

    /// One epoch over every labelled pair; returns the mean training accuracy over members.
    ///
    /// # Errors
    /// Numerical failures; no labelled pairs.
    pub fn train_epoch(&mut self) -> Result<f64, BaselineError> {
        let n = self.pairs.len();
        if n == 0 {
            return Err(BaselineError::Rule("no labelled pairs to learn from"));
        }
        let orders: Vec<Vec<usize>> = (0..self.members.len())
            .map(|_| {
                let mut order: Vec<usize> = (0..n).collect();
                order.shuffle(&mut self.rng);
                order
            })
            .collect();
        let mut correct = 0usize;
        let mut hard = 0usize;
        let batch = self.config.batch_size;
        for start in (0..n).step_by(batch) {
            let end = (start + batch).min(n);
            let mut losses = Vec::with_capacity(self.members.len());
            for (member, order) in self.members.iter().zip(&orders) {
                let (logits, target) = self
                    .pair_logits(member, &order[start..end])
                    .map_err(tensor_error)?;
                losses.push(cross_entropy(&logits, &target).map_err(tensor_error)?);
                let (right, judged) = self.agreement(&logits, &order[start..end])?;
                correct += right;
                hard += judged;
            }
            self.descend(losses)?;
        }
        Ok(if hard == 0 {
            1.0
        } else {
            correct as f64 / hard as f64
        })
    }

    /// One Adam step on the members' losses summed in member order (the ensemble learns as
    /// one network); nothing without losses.
    fn descend(&mut self, losses: Vec<Tensor>) -> Result<(), BaselineError> {
        let mut losses = losses.into_iter();
        let Some(mut total) = losses.next() else {
            return Ok(());
        };
        for loss in losses {
            total = (total + loss).map_err(tensor_error)?;
        }
        let grads = total.backward().map_err(tensor_error)?;
        self.adam.step(&grads).map_err(tensor_error)
    }

    /// Of the labelled pairs `indices` with a hard label, how many the logits `[B, 2]` (one row
    /// per index) prefer as the label does, and how many there are: (agreeing, hard).
    fn agreement(
        &self,
        logits: &Tensor,
        indices: &[usize],
    ) -> Result<(usize, usize), BaselineError> {
        let predicted: Vec<f32> = logits
            .detach()
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .map_err(tensor_error)?;
        let (mut correct, mut hard) = (0, 0);
        for (k, &i) in indices.iter().enumerate() {
            let t = self.pairs[i].target;
            if t[0] != t[1] {
                hard += 1;
                if (predicted[2 * k + 1] > predicted[2 * k]) == (t[1] > t[0]) {
                    correct += 1;
                }
            }
        }
        Ok((correct, hard))
    }

    /// Logits `[B, 2]` (summed rewards of each segment) and targets `[B, 2]` of the given
    /// labelled pairs under one member.
    fn pair_logits(
        &self,
        member: &Member,
        indices: &[usize],
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let b = indices.len();
        let h = self.pairs[indices[0]].first.len() / self.dim;
        let mut x = Vec::with_capacity(2 * b * h * self.dim);
        let mut target = Vec::with_capacity(2 * b);
        for &i in indices {
            let pair = &self.pairs[i];
            if pair.first.len() != h * self.dim {
                candle_core::bail!("labelled segments of different lengths in one batch");
            }
            x.extend_from_slice(&pair.first);
            x.extend_from_slice(&pair.second);
            target.extend_from_slice(&pair.target);
        }
        let x = Tensor::from_vec(x, (2 * b * h, self.dim), &self.device)?;
        let logits = member
            .forward(&x, false)?
            .reshape((b, 2, h))?
            .sum(D::Minus1)?;
        Ok((logits, Tensor::from_vec(target, (b, 2), &self.device)?))
    }
}

impl RewardModel {
    /// The members' mean reward of each row of `x` (`[N, d]`), with gradients to the members'
    /// parameters (MRN's outer level).
    ///
    /// # Errors
    /// [`BaselineError::Mismatch`] or [`BaselineError::NotFinite`] for malformed features.
    pub fn reward_tensor(&self, x: &[f32]) -> Result<Tensor, BaselineError> {
        self.check_features(x)?;
        let n = x.len() / self.dim;
        let x = Tensor::from_slice(x, (n, self.dim), &self.device).map_err(tensor_error)?;
        let mut sum: Option<Tensor> = None;
        for member in &self.members {
            let r = member.forward(&x, false).map_err(tensor_error)?;
            sum = Some(match sum {
                None => r,
                Some(s) => (s + r).map_err(tensor_error)?,
            });
        }
        let sum = sum.ok_or(BaselineError::Rule("an ensemble has at least one member"))?;
        (sum / self.members.len() as f64).map_err(tensor_error)
    }

    /// One step of the reward's Adam on the gradient of `Σ_i c_i · r̂(x_i)` (MRN: `c_i` is the
    /// outer loss's derivative by the critic target `y_i`, which depends on the reward only
    /// through `r̂(x_i)`).
    ///
    /// # Errors
    /// [`BaselineError::Mismatch`] or [`BaselineError::NotFinite`] for malformed features, a
    /// coefficient count that differs from
    /// the rows, or a non-finite coefficient; numerical failures.
    pub fn meta_step(&mut self, x: &[f32], coefficients: &[f32]) -> Result<(), BaselineError> {
        let r = self.reward_tensor(x)?;
        if coefficients.len() != r.elem_count() {
            return Err(BaselineError::mismatch(
                "coefficients, one per row",
                r.elem_count(),
                coefficients.len(),
            ));
        }
        if let Some(k) = coefficients.iter().position(|c| !c.is_finite()) {
            return Err(BaselineError::not_finite(
                format!("coefficient {k}"),
                coefficients[k],
            ));
        }
        let c =
            Tensor::from_slice(coefficients, r.elem_count(), &self.device).map_err(tensor_error)?;
        let loss = (r * c).and_then(|t| t.sum_all()).map_err(tensor_error)?;
        let grads = loss.backward().map_err(tensor_error)?;
        self.adam.step(&grads).map_err(tensor_error)
    }

    /// The most recent `count` labelled pairs (oldest first): features and targets (MRN's outer
    /// batch).
    pub fn latest_pairs(&self, count: usize) -> Vec<(&[f32], &[f32], [f32; 2])> {
        let n = self.pairs.len();
        let count = count.min(n);
        (0..count)
            .map(|k| {
                let i = (self.next + n - count + k) % n;
                let p = &self.pairs[i];
                (&p.first[..], &p.second[..], p.target)
            })
            .collect()
    }
}

/// Mean soft-target cross-entropy of logits `[B, 2]` (the reward members' and MRN's outer
/// loss), shifted by each row's largest logit.
pub(crate) fn cross_entropy(logits: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    let max = logits.max_keepdim(D::Minus1)?;
    let shifted = logits.broadcast_sub(&max)?;
    let log_sum = shifted.exp()?.sum_keepdim(D::Minus1)?.log()?;
    let log_softmax = shifted.broadcast_sub(&log_sum)?;
    (target * log_softmax)?.sum(D::Minus1)?.mean_all()?.neg()
}

fn tensor_error(error: candle_core::Error) -> BaselineError {
    BaselineError::Numerical(error.to_string())
}
