//! A trained actor on its own: what a deployed controller needs to act. A few hundred
//! kilobytes (`policy.safetensors` + `policy.json`), against tens of megabytes for a training
//! checkpoint with its critics, optimiser moments and replay buffer.

use std::path::Path;

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use super::buffer::RunningNorm;
use super::nets::Mlp;
use super::{Sac, create_dir, read_json, write_json};
use crate::ControllerError;

/// The actor's deterministic policy, `tanh(μ(normalise(obs)))`.
#[derive(Debug)]
pub struct Policy {
    actor: Mlp,
    norm: Option<RunningNorm>,
    obs_dim: usize,
    act_dim: usize,
}

#[derive(Serialize, Deserialize)]
struct PolicyFile {
    obs_dim: usize,
    act_dim: usize,
    /// `None` when the agent trained without observation normalisation.
    norm: Option<RunningNorm>,
    extra: serde_json::Value,
}

const TENSORS: &str = "policy.safetensors";
const STATE: &str = "policy.json";

impl Policy {
    /// Whether `dir` holds an exported policy.
    pub fn exists(dir: &Path) -> bool {
        dir.join(STATE).is_file() && dir.join(TENSORS).is_file()
    }

    /// `(observation, action)` widths.
    pub fn dims(&self) -> (usize, usize) {
        (self.obs_dim, self.act_dim)
    }

    /// The action in `[-1, 1]` for one observation.
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for an observation of the wrong width,
    /// [`ControllerError::NotFinite`] for one with non-finite entries.
    pub fn act(&self, obs: &[f64]) -> Result<Vec<f64>, ControllerError> {
        if obs.len() != self.obs_dim {
            return Err(ControllerError::Shape(format!(
                "observation has {} entries, expected {}",
                obs.len(),
                self.obs_dim
            )));
        }
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(ControllerError::NotFinite {
                what: "observation",
                index: i,
                value: obs[i],
            });
        }
        let raw: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        let input = match &self.norm {
            Some(norm) => {
                let mut out = Vec::with_capacity(raw.len());
                norm.normalize_into(&raw, &mut out);
                out
            }
            None => raw,
        };
        let x = Tensor::from_vec(input, (1, self.obs_dim), &Device::Cpu)?;
        let action = self
            .actor
            .forward_detached(&x)?
            .narrow(1, 0, self.act_dim)?
            .tanh()?;
        Ok(action
            .flatten_all()?
            .to_vec1::<f32>()?
            .into_iter()
            .map(f64::from)
            .collect())
    }

    /// Writes the policy into `dir` with `extra` (what the caller wants kept beside it).
    ///
    /// # Errors
    /// [`ControllerError::Io`] and tensor failures.
    pub fn save(&self, dir: &Path, extra: serde_json::Value) -> Result<(), ControllerError> {
        create_dir(dir)?;
        let tensors: std::collections::HashMap<String, Tensor> =
            self.actor.named("actor").into_iter().collect();
        candle_core::safetensors::save(&tensors, dir.join(TENSORS))?;
        let file = PolicyFile {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            norm: self.norm.clone(),
            extra,
        };
        write_json(&dir.join(STATE), &file)
    }

    /// Loads a policy written by [`Self::save`], with its `extra`.
    ///
    /// # Errors
    /// [`ControllerError::Io`] for missing files, [`ControllerError::BadFile`] for a malformed
    /// file or an actor whose widths do not match it.
    pub fn load(dir: &Path) -> Result<(Self, serde_json::Value), ControllerError> {
        let path = dir.join(STATE);
        let file: PolicyFile = read_json(&path)?;
        let bad = |problem: String| ControllerError::BadFile {
            path: path.clone(),
            problem,
        };
        if file.obs_dim == 0 || file.act_dim == 0 {
            return Err(bad(format!(
                "obs_dim = {} and act_dim = {} must both be positive",
                file.obs_dim, file.act_dim
            )));
        }
        if let Some(norm) = &file.norm {
            norm.check(file.obs_dim).map_err(bad)?;
        }
        let tensors = candle_core::safetensors::load(dir.join(TENSORS), &Device::Cpu)?;
        let actor = Mlp::from_named("actor", &tensors)?;
        if actor.widths() != (file.obs_dim, 2 * file.act_dim) {
            return Err(bad(format!(
                "the actor maps {:?} in {TENSORS}, the policy file says ({}, 2 × {})",
                actor.widths(),
                file.obs_dim,
                file.act_dim
            )));
        }
        Ok((
            Self {
                actor,
                norm: file.norm,
                obs_dim: file.obs_dim,
                act_dim: file.act_dim,
            },
            file.extra,
        ))
    }
}

impl Sac {
    /// The agent's current deterministic policy, detached from training.
    ///
    /// # Errors
    /// Tensor failures.
    pub fn policy(&self) -> Result<Policy, ControllerError> {
        let tensors: std::collections::HashMap<String, Tensor> =
            self.actor.named("actor").into_iter().collect();
        Ok(Policy {
            actor: Mlp::from_named("actor", &tensors)?,
            norm: self
                .config
                .normalize_observations
                .then(|| self.norm.clone()),
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
        })
    }
}
