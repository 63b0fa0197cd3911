//! The replay buffer and the running observation normaliser.

use serde::{Deserialize, Serialize};

/// A ring buffer of transitions, stored as flat `f32` arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    /// Capacity in transitions.
    pub capacity: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Observations, `[capacity, obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions in `[-1, 1]`, `[capacity, act_dim]`.
    pub act: Vec<f32>,
    /// Rewards.
    pub reward: Vec<f32>,
    /// Next observations.
    pub next_obs: Vec<f32>,
    /// 1 where the transition ended in a terminal state (not a time limit).
    pub terminal: Vec<f32>,
    /// Transitions stored (≤ capacity).
    pub len: usize,
    /// Where the next one goes.
    pub pos: usize,
}

impl ReplayBuffer {
    /// An empty buffer.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            capacity,
            obs_dim,
            act_dim,
            obs: vec![0.0; capacity * obs_dim],
            act: vec![0.0; capacity * act_dim],
            reward: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            terminal: vec![0.0; capacity],
            len: 0,
            pos: 0,
        }
    }

    /// Stores a transition, overwriting the oldest once full.
    pub fn push(
        &mut self,
        obs: &[f64],
        act: &[f64],
        reward: f64,
        next_obs: &[f64],
        terminal: bool,
    ) {
        let (o, a, i) = (self.obs_dim, self.act_dim, self.pos);
        for (dst, src) in self.obs[i * o..(i + 1) * o].iter_mut().zip(obs) {
            *dst = *src as f32;
        }
        for (dst, src) in self.act[i * a..(i + 1) * a].iter_mut().zip(act) {
            *dst = *src as f32;
        }
        for (dst, src) in self.next_obs[i * o..(i + 1) * o].iter_mut().zip(next_obs) {
            *dst = *src as f32;
        }
        self.reward[i] = reward as f32;
        self.terminal[i] = if terminal { 1.0 } else { 0.0 };
        self.pos = (self.pos + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }
}

/// Running mean and variance (Welford), per observation entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningNorm {
    /// Observations seen.
    pub count: f64,
    /// Running mean.
    pub mean: Vec<f64>,
    /// Running sum of squared deviations.
    pub m2: Vec<f64>,
    /// Normalised values are clipped to `±clip`.
    pub clip: f64,
}

impl RunningNorm {
    /// No observations yet.
    pub fn new(dim: usize, clip: f64) -> Self {
        Self {
            count: 0.0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
            clip,
        }
    }

    /// Takes in one observation.
    pub fn update(&mut self, x: &[f64]) {
        self.count += 1.0;
        for ((mean, m2), &v) in self.mean.iter_mut().zip(&mut self.m2).zip(x) {
            let delta = v - *mean;
            *mean += delta / self.count;
            *m2 += delta * (v - *mean);
        }
    }

    /// Checks statistics read from a file against the observation width `dim`: one mean and one
    /// sum of squares per entry, finite, a count and a clip that can be used.
    ///
    /// # Errors
    /// A message naming the field (`norm.m2 has 3 entries, expected 25`).
    pub fn check(&self, dim: usize) -> Result<(), String> {
        for (field, values) in [("mean", &self.mean), ("m2", &self.m2)] {
            if values.len() != dim {
                return Err(format!(
                    "norm.{field} has {} entries, expected {dim}",
                    values.len()
                ));
            }
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(format!("norm.{field}[{i}] = {} is not finite", values[i]));
            }
        }
        if let Some(i) = self.m2.iter().position(|&v| v < 0.0) {
            return Err(format!("norm.m2[{i}] = {} is negative", self.m2[i]));
        }
        if !(self.count.is_finite() && self.count >= 0.0) {
            return Err(format!(
                "norm.count = {} must be a finite number ≥ 0",
                self.count
            ));
        }
        if !(self.clip.is_finite() && self.clip > 0.0) {
            return Err(format!(
                "norm.clip = {} must be a positive finite number",
                self.clip
            ));
        }
        Ok(())
    }

    /// `(x − mean) / std`, clipped; identity-scaled while fewer than two observations are in.
    /// Statistics of no entries (which [`Self::check`] refuses for a positive width) leave
    /// `x` as it is.
    pub fn normalize_into(&self, x: &[f32], out: &mut Vec<f32>) {
        if self.mean.is_empty() || self.m2.len() != self.mean.len() {
            out.extend_from_slice(x);
            return;
        }
        for (i, &v) in x.iter().enumerate() {
            let d = i % self.mean.len();
            let var = if self.count > 1.0 {
                self.m2[d] / (self.count - 1.0)
            } else {
                1.0
            };
            let z = (f64::from(v) - self.mean[d]) / var.sqrt().max(1e-6);
            out.push(z.clamp(-self.clip, self.clip) as f32);
        }
    }
}
