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

use auc_controller::sac::nets::Adam;
use candle_core::{D, Device, Tensor, Var};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::BaselineError;
use crate::teacher::Label;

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

/// How queries are picked from the candidates (B-Pref's `feed_type` 0–2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Selection {
    /// Random pairs.
    Uniform,
    /// The pairs whose preference probability the members disagree on most (its standard
    /// deviation over members).
    Disagreement,
    /// The pairs with the largest mean entropy of the preference over members.
    Entropy,
}

/// One member: weights `[in, out]` and biases `[out]` per layer.
#[derive(Debug)]
struct Member {
    layers: Vec<(Var, Var)>,
}

impl Member {
    fn new(sizes: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> candle_core::Result<Self> {
        let mut layers = Vec::new();
        for w in sizes.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let weights: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            let biases: Vec<f32> = (0..fan_out)
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            layers.push((
                Var::from_tensor(&Tensor::from_vec(weights, (fan_in, fan_out), device)?)?,
                Var::from_tensor(&Tensor::from_vec(biases, fan_out, device)?)?,
            ));
        }
        Ok(Self { layers })
    }

    /// `x` `[N, d]` → rewards `[N]` in (−1, 1).
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(w.as_tensor())?.broadcast_add(b.as_tensor())?;
            h = if i < last {
                // LeakyReLU with PyTorch's slope.
                h.maximum(&(&h * 0.01)?)?
            } else {
                h.tanh()?
            };
        }
        h.squeeze(1)
    }

    fn vars(&self) -> Vec<&Var> {
        self.layers.iter().flat_map(|(w, b)| [w, b]).collect()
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
    adam: Adam,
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
    /// [`BaselineError::Invalid`] for an empty input or ensemble, a zero width, batch or
    /// capacity, or a step size or accuracy out of range.
    pub fn new(dim: usize, config: RewardConfig, seed: u64) -> Result<Self, BaselineError> {
        if dim == 0 {
            return Err(invalid("the reward model needs at least one input feature"));
        }
        if config.ensemble == 0
            || config.hidden == 0
            || config.layers == 0
            || config.batch_size == 0
            || config.capacity == 0
        {
            return Err(invalid(
                "reward.ensemble, hidden, layers, batch_size and capacity must be positive",
            ));
        }
        if !(config.learning_rate.is_finite() && config.learning_rate > 0.0) {
            return Err(invalid(
                "reward.learning_rate must be a positive finite number",
            ));
        }
        if !(0.0..=1.0).contains(&config.stop_accuracy) {
            return Err(invalid("reward.stop_accuracy must be in [0, 1]"));
        }
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sizes = vec![dim];
        sizes.extend(std::iter::repeat_n(config.hidden, config.layers));
        sizes.push(1);
        let members = (0..config.ensemble)
            .map(|_| Member::new(&sizes, &mut rng, &device))
            .collect::<candle_core::Result<Vec<_>>>()
            .map_err(tensor_error)?;
        let adam = Adam::new(
            members.iter().flat_map(Member::vars).collect(),
            config.learning_rate,
        );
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
    /// [`BaselineError::Invalid`] for a length that is not a multiple of `d` or a non-finite
    /// feature.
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
                m.forward(&x)
                    .and_then(|r| r.detach().to_vec1::<f32>())
                    .map_err(tensor_error)
            })
            .collect()
    }

    fn check_features(&self, x: &[f32]) -> Result<(), BaselineError> {
        if x.is_empty() || !x.len().is_multiple_of(self.dim) {
            return Err(invalid(format!(
                "{} features are not rows of {}",
                x.len(),
                self.dim
            )));
        }
        if let Some(k) = x.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!("feature {k} is {}", x[k])));
        }
        Ok(())
    }

    /// Adds labelled pairs (segments as `[H, d]` features); the oldest go once the buffer is
    /// full.
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for segments of different or malformed shapes; nothing is
    /// added then.
    pub fn add(&mut self, pairs: &[(Vec<f32>, Vec<f32>, Label)]) -> Result<(), BaselineError> {
        for (k, (a, b, _)) in pairs.iter().enumerate() {
            self.check_features(a)
                .and_then(|()| self.check_features(b))
                .map_err(|e| invalid(format!("labelled pair {k}: {e}")))?;
            if a.len() != b.len() {
                return Err(invalid(format!(
                    "labelled pair {k}: segments of {} and {} steps",
                    a.len() / self.dim,
                    b.len() / self.dim
                )));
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
            return Err(invalid("no labelled pairs to learn from"));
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
            let mut loss: Option<Tensor> = None;
            for (member, order) in self.members.iter().zip(&orders) {
                let (logits, target) = self
                    .pair_logits(member, &order[start..end])
                    .map_err(tensor_error)?;
                let member_loss = cross_entropy(&logits, &target).map_err(tensor_error)?;
                let (right, judged) = self.agreement(&logits, &order[start..end])?;
                correct += right;
                hard += judged;
                loss = Some(match loss {
                    None => member_loss,
                    Some(l) => (l + member_loss).map_err(tensor_error)?,
                });
            }
            let Some(loss) = loss else { continue };
            let grads = loss.backward().map_err(tensor_error)?;
            self.adam.step(&grads).map_err(tensor_error)?;
        }
        Ok(if hard == 0 {
            1.0
        } else {
            correct as f64 / hard as f64
        })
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
        let logits = member.forward(&x)?.reshape((b, 2, h))?.sum(D::Minus1)?;
        Ok((logits, Tensor::from_vec(target, (b, 2), &self.device)?))
    }

    /// Each member's `P(first ≻ second)` for each candidate pair (segments as `[H, d]`).
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for malformed segments.
    pub fn preference_probabilities(
        &self,
        pairs: &[(Vec<f32>, Vec<f32>)],
    ) -> Result<Vec<Vec<f64>>, BaselineError> {
        let mut out = vec![Vec::with_capacity(pairs.len()); self.members.len()];
        for (k, (a, b)) in pairs.iter().enumerate() {
            if a.len() != b.len() {
                return Err(invalid(format!(
                    "candidate pair {k}: segments differ in length"
                )));
            }
            let ra = self.member_rewards(a)?;
            let rb = self.member_rewards(b)?;
            for (m, (ra, rb)) in ra.iter().zip(&rb).enumerate() {
                let sa: f64 = ra.iter().map(|&v| f64::from(v)).sum();
                let sb: f64 = rb.iter().map(|&v| f64::from(v)).sum();
                out[m].push(1.0 / (1.0 + (sb - sa).exp()));
            }
        }
        Ok(out)
    }

    /// Picks `count` of the candidate pairs by `selection` (indices, best first for the
    /// informed schemes).
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for malformed segments.
    pub fn select(
        &mut self,
        selection: Selection,
        candidates: &[(Vec<f32>, Vec<f32>)],
        count: usize,
    ) -> Result<Vec<usize>, BaselineError> {
        let count = count.min(candidates.len());
        let mut order: Vec<usize> = (0..candidates.len()).collect();
        let score: Vec<f64> = match selection {
            Selection::Uniform => {
                order.shuffle(&mut self.rng);
                order.truncate(count);
                return Ok(order);
            }
            Selection::Disagreement => {
                let p = self.preference_probabilities(candidates)?;
                (0..candidates.len())
                    .map(|k| {
                        let values: Vec<f64> = p.iter().map(|m| m[k]).collect();
                        let mean = values.iter().sum::<f64>() / values.len() as f64;
                        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>()
                            / values.len() as f64)
                            .sqrt()
                    })
                    .collect()
            }
            Selection::Entropy => {
                let p = self.preference_probabilities(candidates)?;
                (0..candidates.len())
                    .map(|k| {
                        p.iter()
                            .map(|m| {
                                let (a, b) =
                                    (m[k].clamp(1e-12, 1.0), (1.0 - m[k]).clamp(1e-12, 1.0));
                                (a * a.ln() + b * b.ln()).abs()
                            })
                            .sum::<f64>()
                            / p.len() as f64
                    })
                    .collect()
            }
        };
        order.sort_by(|&a, &b| score[b].total_cmp(&score[a]).then(a.cmp(&b)));
        order.truncate(count);
        Ok(order)
    }
}

/// SURF's settings (`../shared/PBRL.md` §4; the README's walker values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurfConfig {
    /// τ: an unlabelled pair counts once the member's own preference is at least this sure.
    pub threshold: f64,
    /// μ: unlabelled pairs per labelled pair in a minibatch.
    pub mu: usize,
    /// λ: weight of the unlabelled loss.
    pub lambda: f64,
    /// Unlabelled pairs sampled per query asked.
    pub inv_label_ratio: usize,
    /// Steps kept on each side of the labelled segment (stored segments are `H + 2·window`).
    pub window: usize,
    /// Crop lengths are drawn from `H ± crop`.
    pub crop: usize,
    /// "Epochs" per round: `ceil(reward_update · labelled / batch)` iterations.
    pub reward_update: usize,
}

impl Default for SurfConfig {
    fn default() -> Self {
        Self {
            threshold: 0.99,
            mu: 4,
            lambda: 1.0,
            inv_label_ratio: 100,
            window: 5,
            crop: 5,
            reward_update: 1000,
        }
    }
}

impl SurfConfig {
    /// Checks the settings against the labelled segment length `h`.
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] naming the setting.
    pub fn validate(&self, h: usize) -> Result<(), BaselineError> {
        if !(self.threshold > 0.5 && self.threshold <= 1.0) {
            return Err(invalid(format!(
                "surf.threshold = {}: must be in (0.5, 1]",
                self.threshold
            )));
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return Err(invalid(format!(
                "surf.lambda = {}: must be a finite number ≥ 0",
                self.lambda
            )));
        }
        if self.crop >= h {
            return Err(invalid(format!(
                "surf.crop = {}: must be shorter than the segment ({h} steps)",
                self.crop
            )));
        }
        if self.reward_update == 0 {
            return Err(invalid("surf.reward_update must be positive"));
        }
        Ok(())
    }
}

impl RewardModel {
    /// Unlabelled pairs held (SURF).
    pub fn unlabelled(&self) -> usize {
        self.unlabelled.len()
    }

    /// Adds unlabelled pairs (SURF's pool; the same ring-buffer capacity as the labelled one).
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for malformed segments; nothing is added then.
    pub fn add_unlabelled(&mut self, pairs: &[(Vec<f32>, Vec<f32>)]) -> Result<(), BaselineError> {
        for (k, (a, b)) in pairs.iter().enumerate() {
            self.check_features(a)
                .and_then(|()| self.check_features(b))
                .map_err(|e| invalid(format!("unlabelled pair {k}: {e}")))?;
            if a.len() != b.len() {
                return Err(invalid(format!(
                    "unlabelled pair {k}: segments differ in length"
                )));
            }
        }
        for pair in pairs {
            if self.unlabelled.len() < self.config.capacity {
                self.unlabelled.push(pair.clone());
            } else {
                self.unlabelled[self.next_unlabelled] = pair.clone();
            }
            self.next_unlabelled = (self.next_unlabelled + 1) % self.config.capacity;
        }
        Ok(())
    }

    /// SURF's semi-supervised reward learning (`semi_train_reward`): `ceil(reward_update ·
    /// labelled / batch)` iterations; per member and iteration a minibatch of labelled pairs
    /// and `μ` times as many unlabelled ones, both temporally cropped (one length per pair
    /// from `h ± crop`, independent starts), the labelled cross-entropy plus `λ` times the mean
    /// over the unlabelled minibatch of the cross-entropy against the member's own pseudo-label
    /// (the argmax of its preference on the uncropped central `h` steps, recomputed every
    /// iteration) where that preference is at least `τ` sure. Stored segments are `h + 2·window`
    /// steps. Returns the mean labelled accuracy of the last iteration.
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for bad settings, no labelled pairs, or stored segments that
    /// are not `h + 2·window` long; numerical failures.
    pub fn semi_train(
        &mut self,
        surf: &SurfConfig,
        h: usize,
    ) -> Result<LearnReport, BaselineError> {
        surf.validate(h)?;
        let n = self.pairs.len();
        if n == 0 {
            return Err(invalid("no labelled pairs to learn from"));
        }
        let stored = h + 2 * surf.window;
        let wrong = self
            .pairs
            .iter()
            .map(|p| p.first.len())
            .chain(self.unlabelled.iter().map(|p| p.0.len()))
            .find(|&len| len != stored * self.dim);
        if let Some(len) = wrong {
            return Err(invalid(format!(
                "SURF needs stored segments of {stored} steps (h {h} + 2·window {}), one has {}",
                surf.window,
                len / self.dim
            )));
        }
        let batch = self.config.batch_size;
        let unlabelled_batch = batch * surf.mu;
        let iterations = (surf.reward_update * n).div_ceil(batch);
        let members = self.members.len();
        let mut labelled_order: Vec<Vec<usize>> = vec![Vec::new(); members];
        let mut unlabelled_order: Vec<Vec<usize>> = vec![Vec::new(); members];
        let mut report = LearnReport {
            epochs: 0,
            accuracy: 0.0,
        };
        for _ in 0..iterations {
            let mut loss: Option<Tensor> = None;
            let (mut correct, mut hard) = (0usize, 0usize);
            for m in 0..members {
                let labelled = take(&mut labelled_order[m], n, batch, &mut self.rng);
                let mut segments: Vec<(&[f32], &[f32])> = labelled
                    .iter()
                    .map(|&i| (&self.pairs[i].first[..], &self.pairs[i].second[..]))
                    .collect();
                let unlabelled = if self.unlabelled.is_empty() || surf.lambda == 0.0 {
                    Vec::new()
                } else {
                    take(
                        &mut unlabelled_order[m],
                        self.unlabelled.len(),
                        unlabelled_batch,
                        &mut self.rng,
                    )
                };
                segments.extend(
                    unlabelled
                        .iter()
                        .map(|&i| (&self.unlabelled[i].0[..], &self.unlabelled[i].1[..])),
                );
                let masks = crop_masks(segments.len(), h, stored, surf.crop, &mut self.rng);
                let (cropped, central) = self
                    .segment_sums(m, &segments, &masks, surf.window, h)
                    .map_err(tensor_error)?;
                let lb = labelled.len();
                let target: Vec<f32> = labelled
                    .iter()
                    .flat_map(|&i| self.pairs[i].target)
                    .collect();
                let target =
                    Tensor::from_vec(target, (lb, 2), &self.device).map_err(tensor_error)?;
                let labelled_logits = cropped.narrow(0, 0, lb).map_err(tensor_error)?;
                let mut member_loss =
                    cross_entropy(&labelled_logits, &target).map_err(tensor_error)?;
                let (right, judged) = self.agreement(&labelled_logits, &labelled)?;
                correct += right;
                hard += judged;
                let ub = unlabelled.len();
                if ub > 0 {
                    let sums: Vec<f32> = central
                        .narrow(0, lb, ub)
                        .and_then(|t| t.flatten_all())
                        .and_then(|t| t.to_vec1())
                        .map_err(tensor_error)?;
                    let pseudo = pseudo_labels(&sums, surf.threshold);
                    let pseudo =
                        Tensor::from_vec(pseudo, (ub, 2), &self.device).map_err(tensor_error)?;
                    let logits = cropped.narrow(0, lb, ub).map_err(tensor_error)?;
                    // The mask rides in the target: a zero row contributes nothing, and the
                    // mean still counts it (SURF's denominator).
                    let unlabelled_loss = cross_entropy(&logits, &pseudo).map_err(tensor_error)?;
                    member_loss =
                        (member_loss + (unlabelled_loss * surf.lambda)?).map_err(tensor_error)?;
                }
                loss = Some(match loss {
                    None => member_loss,
                    Some(l) => (l + member_loss).map_err(tensor_error)?,
                });
            }
            if let Some(loss) = loss {
                let grads = loss.backward().map_err(tensor_error)?;
                self.adam.step(&grads).map_err(tensor_error)?;
            }
            report.epochs += 1;
            report.accuracy = if hard == 0 {
                1.0
            } else {
                correct as f64 / hard as f64
            };
        }
        Ok(report)
    }

    /// Member `m`'s summed rewards of each pair's segments: over the crop masks (`[P, 2]`, with
    /// gradients) and over the central `h` steps after `window` (`[P, 2]`, detached).
    fn segment_sums(
        &self,
        m: usize,
        pairs: &[(&[f32], &[f32])],
        masks: &[f32],
        window: usize,
        h: usize,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let p = pairs.len();
        let stored = pairs[0].0.len() / self.dim;
        let mut x = Vec::with_capacity(2 * p * stored * self.dim);
        for (a, b) in pairs {
            x.extend_from_slice(a);
            x.extend_from_slice(b);
        }
        let x = Tensor::from_vec(x, (2 * p * stored, self.dim), &self.device)?;
        let r = self.members[m].forward(&x)?.reshape((p, 2, stored))?;
        let mask = Tensor::from_slice(masks, (p, 2, stored), &self.device)?;
        let cropped = (&r * mask)?.sum(D::Minus1)?;
        let central = r.detach().narrow(2, window, h)?.sum(D::Minus1)?;
        Ok((cropped, central))
    }

    /// The members' mean reward of each row of `x` (`[N, d]`), with gradients to the members'
    /// parameters (MRN's outer level).
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for malformed features.
    pub fn reward_tensor(&self, x: &[f32]) -> Result<Tensor, BaselineError> {
        self.check_features(x)?;
        let n = x.len() / self.dim;
        let x = Tensor::from_slice(x, (n, self.dim), &self.device).map_err(tensor_error)?;
        let mut sum: Option<Tensor> = None;
        for member in &self.members {
            let r = member.forward(&x).map_err(tensor_error)?;
            sum = Some(match sum {
                None => r,
                Some(s) => (s + r).map_err(tensor_error)?,
            });
        }
        let sum = sum.ok_or_else(|| invalid("an empty ensemble"))?;
        (sum / self.members.len() as f64).map_err(tensor_error)
    }

    /// One step of the reward's Adam on the gradient of `Σ_i c_i · r̂(x_i)` (MRN: `c_i` is the
    /// outer loss's derivative by the critic target `y_i`, which depends on the reward only
    /// through `r̂(x_i)`).
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for malformed features, a coefficient count that differs from
    /// the rows, or a non-finite coefficient; numerical failures.
    pub fn meta_step(&mut self, x: &[f32], coefficients: &[f32]) -> Result<(), BaselineError> {
        let r = self.reward_tensor(x)?;
        if coefficients.len() != r.elem_count() {
            return Err(invalid(format!(
                "{} coefficients for {} rows",
                coefficients.len(),
                r.elem_count()
            )));
        }
        if let Some(k) = coefficients.iter().position(|c| !c.is_finite()) {
            return Err(invalid(format!("coefficient {k} is {}", coefficients[k])));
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

/// A reward model's scalars, for a checkpoint (its tensors go beside them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardState {
    config: RewardConfig,
    dim: usize,
    rng: crate::checkpoint::RngState,
    next: usize,
    next_unlabelled: usize,
    /// Steps per stored labelled and unlabelled segment (0 when there are none).
    labelled_steps: usize,
    unlabelled_steps: usize,
}

impl RewardModel {
    /// The model's scalars and its tensors by name (`reward.*`): members, optimiser, labelled
    /// and unlabelled pairs.
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] when stored segments differ in length; tensor failures.
    pub fn state(&self) -> Result<(RewardState, Vec<(String, Tensor)>), BaselineError> {
        let mut tensors = Vec::new();
        for (m, member) in self.members.iter().enumerate() {
            for (l, (w, b)) in member.layers.iter().enumerate() {
                tensors.push((format!("reward.{m}.{l}.w"), w.as_tensor().clone()));
                tensors.push((format!("reward.{m}.{l}.b"), b.as_tensor().clone()));
            }
        }
        tensors.extend(self.adam.named("reward.adam")?);
        let steps = |len: usize| len / self.dim;
        let labelled_steps = self.pairs.first().map_or(0, |p| steps(p.first.len()));
        let unlabelled_steps = self.unlabelled.first().map_or(0, |p| steps(p.0.len()));
        let width = |s: usize| s * self.dim;
        if self
            .pairs
            .iter()
            .any(|p| p.first.len() != width(labelled_steps))
            || self
                .unlabelled
                .iter()
                .any(|p| p.0.len() != width(unlabelled_steps))
        {
            return Err(invalid("stored segments differ in length"));
        }
        let d = &self.device;
        if !self.pairs.is_empty() {
            let n = self.pairs.len();
            let flat = |f: &dyn Fn(&LabelledPair) -> &[f32]| -> Vec<f32> {
                self.pairs.iter().flat_map(|p| f(p).to_vec()).collect()
            };
            let w = width(labelled_steps);
            tensors.push((
                "reward.pairs.first".into(),
                Tensor::from_vec(flat(&|p| &p.first), (n, w), d)?,
            ));
            tensors.push((
                "reward.pairs.second".into(),
                Tensor::from_vec(flat(&|p| &p.second), (n, w), d)?,
            ));
            tensors.push((
                "reward.pairs.target".into(),
                Tensor::from_vec(flat(&|p| &p.target), (n, 2), d)?,
            ));
        }
        if !self.unlabelled.is_empty() {
            let n = self.unlabelled.len();
            let w = width(unlabelled_steps);
            let first: Vec<f32> = self.unlabelled.iter().flat_map(|p| p.0.clone()).collect();
            let second: Vec<f32> = self.unlabelled.iter().flat_map(|p| p.1.clone()).collect();
            tensors.push((
                "reward.unlabelled.first".into(),
                Tensor::from_vec(first, (n, w), d)?,
            ));
            tensors.push((
                "reward.unlabelled.second".into(),
                Tensor::from_vec(second, (n, w), d)?,
            ));
        }
        Ok((
            RewardState {
                config: self.config,
                dim: self.dim,
                rng: crate::checkpoint::RngState::of(&self.rng),
                next: self.next,
                next_unlabelled: self.next_unlabelled,
                labelled_steps,
                unlabelled_steps,
            },
            tensors,
        ))
    }

    /// The model a [`Self::state`] describes.
    ///
    /// # Errors
    /// [`BaselineError::Invalid`] for a missing or mis-shaped tensor, a non-finite value or
    /// inconsistent counts, naming it.
    pub fn from_state(
        state: RewardState,
        tensors: &std::collections::HashMap<String, Tensor>,
    ) -> Result<Self, BaselineError> {
        let mut model = Self::new(state.dim, state.config, 0)?;
        let get = |name: &str, shape: &[usize]| -> Result<Vec<f32>, BaselineError> {
            let t = tensors
                .get(name)
                .ok_or_else(|| invalid(format!("the checkpoint lacks {name}")))?;
            if t.dims() != shape {
                return Err(invalid(format!(
                    "{name} has shape {:?}, expected {shape:?}",
                    t.dims()
                )));
            }
            let values = t.flatten_all()?.to_vec1::<f32>()?;
            if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                return Err(invalid(format!(
                    "{name}[{k}] = {} is not finite",
                    values[k]
                )));
            }
            Ok(values)
        };
        for (m, member) in model.members.iter().enumerate() {
            for (l, (w, b)) in member.layers.iter().enumerate() {
                let wv = get(&format!("reward.{m}.{l}.w"), w.dims())?;
                w.set(&Tensor::from_vec(wv, w.shape(), &model.device)?)?;
                let bv = get(&format!("reward.{m}.{l}.b"), b.dims())?;
                b.set(&Tensor::from_vec(bv, b.shape(), &model.device)?)?;
            }
        }
        model.adam.load("reward.adam", tensors)?;
        let rows = |name: &str| {
            tensors
                .get(name)
                .map_or(0, |t| t.dims().first().copied().unwrap_or(0))
        };
        let n = rows("reward.pairs.first");
        let w = state.labelled_steps * state.dim;
        if n > 0 {
            let first = get("reward.pairs.first", &[n, w])?;
            let second = get("reward.pairs.second", &[n, w])?;
            let target = get("reward.pairs.target", &[n, 2])?;
            model.pairs = (0..n)
                .map(|i| LabelledPair {
                    first: first[i * w..(i + 1) * w].to_vec(),
                    second: second[i * w..(i + 1) * w].to_vec(),
                    target: [target[2 * i], target[2 * i + 1]],
                })
                .collect();
        }
        let u = rows("reward.unlabelled.first");
        let uw = state.unlabelled_steps * state.dim;
        if u > 0 {
            let first = get("reward.unlabelled.first", &[u, uw])?;
            let second = get("reward.unlabelled.second", &[u, uw])?;
            model.unlabelled = (0..u)
                .map(|i| {
                    (
                        first[i * uw..(i + 1) * uw].to_vec(),
                        second[i * uw..(i + 1) * uw].to_vec(),
                    )
                })
                .collect();
        }
        let fits = |next: usize, len: usize| {
            if len < state.config.capacity {
                next == len
            } else {
                next < state.config.capacity
            }
        };
        if !fits(state.next, n) || !fits(state.next_unlabelled, u) {
            return Err(invalid(format!(
                "reward.next = {} and next_unlabelled = {} do not fit {n} labelled and {u} \
                 unlabelled pairs",
                state.next, state.next_unlabelled
            )));
        }
        model.next = state.next;
        model.next_unlabelled = state.next_unlabelled;
        model.rng = state.rng.restore()?;
        Ok(model)
    }
}

/// The next `count` indices of a permutation of `0..n`, reshuffled whenever it runs out.
fn take(order: &mut Vec<usize>, n: usize, count: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let count = count.min(n);
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        if order.is_empty() {
            *order = (0..n).collect();
            order.shuffle(rng);
        }
        let k = (count - out.len()).min(order.len());
        out.extend(order.drain(..k));
    }
    out
}

/// SURF's temporal crop (`get_cropping_mask`): per pair a length `L` from `h − crop ..= h +
/// crop` (at most the stored length) and for each segment an independent start in `0 ..=
/// stored − L`; `[P, 2, stored]` masks of ones over the windows.
fn crop_masks(
    pairs: usize,
    h: usize,
    stored: usize,
    crop: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let mut masks = vec![0.0f32; pairs * 2 * stored];
    for p in 0..pairs {
        let length = rng.random_range(h - crop..=(h + crop).min(stored));
        for s in 0..2 {
            let start = rng.random_range(0..=stored - length);
            let row = (2 * p + s) * stored;
            masks[row + start..row + start + length].fill(1.0);
        }
    }
    masks
}

/// SURF's pseudo-labels of unlabelled pairs from a member's summed rewards of each pair's two
/// segments (`[a₀, b₀, a₁, b₁, …]`): one-hot on the segment it prefers, or a zero row (the pair
/// counts for nothing) where its preference `σ(b − a)` is less sure than `threshold`.
fn pseudo_labels(sums: &[f32], threshold: f64) -> Vec<f32> {
    let mut pseudo = Vec::with_capacity(sums.len());
    for pair in sums.chunks_exact(2) {
        let (a, b) = (f64::from(pair[0]), f64::from(pair[1]));
        let p_second = 1.0 / (1.0 + (a - b).exp());
        let confident = p_second.max(1.0 - p_second) >= threshold;
        let w = if confident { 1.0f32 } else { 0.0 };
        if p_second > 0.5 {
            pseudo.extend([0.0, w]);
        } else {
            pseudo.extend([w, 0.0]);
        }
    }
    pseudo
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

fn invalid(message: impl Into<String>) -> BaselineError {
    BaselineError::Invalid(message.into())
}

fn tensor_error(error: candle_core::Error) -> BaselineError {
    BaselineError::Numerical(error.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pseudo_labels_are_the_sure_preference_and_nothing_where_it_is_unsure() {
        // σ(5) ≈ 0.993 ≥ 0.99: sure; σ(1) ≈ 0.73: not.
        let pseudo = pseudo_labels(&[0.0, 5.0, 5.0, 0.0, 0.0, 1.0, 1.0, 0.0], 0.99);
        assert_eq!(pseudo, [0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        // A lower threshold takes the unsure ones too.
        let pseudo = pseudo_labels(&[0.0, 1.0, 1.0, 0.0], 0.7);
        assert_eq!(pseudo, [0.0, 1.0, 1.0, 0.0]);
    }

    #[test]
    fn a_crop_is_one_window_per_segment_of_one_length_per_pair_within_the_bounds() {
        let (h, crop, stored) = (10, 3, 16);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pairs = 400;
        let masks = crop_masks(pairs, h, stored, crop, &mut rng);
        let (mut lengths, mut starts_differ) = (std::collections::BTreeSet::new(), 0);
        for p in 0..pairs {
            let window = |s: usize| {
                let row = &masks[(2 * p + s) * stored..(2 * p + s + 1) * stored];
                let first = row.iter().position(|&m| m == 1.0).unwrap();
                let length = row.iter().filter(|&&m| m == 1.0).count();
                // One run of ones, nothing else.
                assert!(row[first..first + length].iter().all(|&m| m == 1.0));
                assert!(row.iter().all(|&m| m == 0.0 || m == 1.0));
                (first, length)
            };
            let ((a, la), (b, lb)) = (window(0), window(1));
            assert_eq!(la, lb, "one length per pair");
            assert!((h - crop..=h + crop).contains(&la), "{la}");
            lengths.insert(la);
            starts_differ += usize::from(a != b);
        }
        // Every length of h ± crop comes up, and the two segments' starts are drawn apart.
        assert_eq!(lengths.len(), 2 * crop + 1);
        assert!(starts_differ > pairs / 2, "{starts_differ}");
        // Where h + crop passes what is stored, lengths stop at the stored length.
        let masks = crop_masks(200, 14, 16, 4, &mut rng);
        let lengths: std::collections::BTreeSet<usize> = masks
            .chunks(16)
            .map(|row| row.iter().filter(|&&m| m == 1.0).count())
            .collect();
        assert_eq!(lengths, (10..=16).collect());
    }
}
