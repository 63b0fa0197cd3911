//! A reward model's checkpoint: its scalars as JSON, its members (`reward.{member}.{layer}`:
//! weights with the bias as last row), optimiser and pairs as named tensors.

use std::collections::HashMap;

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use super::{LabelledPair, RewardConfig, RewardModel};
use crate::BaselineError;
use crate::checkpoint::RngState;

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
    /// [`BaselineError::Rule`] when stored segments differ in length; tensor failures.
    pub fn state(&self) -> Result<(RewardState, Vec<(String, Tensor)>), BaselineError> {
        let mut tensors = Vec::new();
        for (m, member) in self.members.iter().enumerate() {
            for (l, w) in member.layers.iter().enumerate() {
                tensors.push((format!("reward.{m}.{l}"), w.as_tensor().clone()));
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
            return Err(BaselineError::Rule("stored segments are of one length"));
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
                rng: RngState::of(&self.rng),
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
    /// [`BaselineError::Rule`], [`BaselineError::Mismatch`], [`BaselineError::NotFinite`] or
    /// [`BaselineError::Setting`] for a missing or mis-shaped tensor, a non-finite value or
    /// inconsistent counts, naming it.
    pub fn from_state(
        state: RewardState,
        tensors: &HashMap<String, Tensor>,
    ) -> Result<Self, BaselineError> {
        let mut model = Self::new(state.dim, state.config, 0)?;
        let get = |name: &str, shape: &[usize]| -> Result<Vec<f32>, BaselineError> {
            let t = tensors
                .get(name)
                .ok_or(BaselineError::Rule("the checkpoint lacks a reward tensor"))
                .map_err(|e| e.within(name))?;
            if t.dims() != shape {
                return Err(BaselineError::mismatch(
                    format!("{name}: entries of shape {shape:?}, given {:?}", t.dims()),
                    shape.iter().product(),
                    t.elem_count(),
                ));
            }
            let values = t.flatten_all()?.to_vec1::<f32>()?;
            if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                return Err(BaselineError::not_finite(format!("{name}[{k}]"), values[k]));
            }
            Ok(values)
        };
        for (m, member) in model.members.iter().enumerate() {
            for (l, w) in member.layers.iter().enumerate() {
                let wv = get(&format!("reward.{m}.{l}"), w.dims())?;
                w.set(&Tensor::from_vec(wv, w.shape(), &model.device)?)?;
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
            return Err(BaselineError::Setting(auc_ipc::SettingError::new(
                "reward.next, next_unlabelled",
                format!("{}, {}", state.next, state.next_unlabelled),
                format!("must fit {n} labelled and {u} unlabelled pairs"),
            )));
        }
        model.next = state.next;
        model.next_unlabelled = state.next_unlabelled;
        model.rng = state.rng.restore()?;
        Ok(model)
    }
}
