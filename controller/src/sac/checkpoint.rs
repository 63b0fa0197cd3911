//! Checkpoints: everything needed to resume training, saved at episode boundaries and checked
//! field by field when loaded.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::buffer::RunningNorm;
use super::nets::Mlp;
use super::{Sac, SacConfig};
use crate::ControllerError;

#[derive(Serialize, Deserialize)]
pub(super) struct State {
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
    pub(super) fn check(&self) -> Result<(), String> {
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
    pub(super) fn tensors(&self) -> Result<HashMap<String, Tensor>, ControllerError> {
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
    /// [`ControllerError::Io`] for missing files, [`ControllerError::BadFile`] for a malformed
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
            .ok_or_else(|| ControllerError::BadFile {
                path: dir.join("agent.safetensors"),
                problem: "lacks log_alpha".into(),
            })?;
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
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text).map_err(|source| ControllerError::Io {
        action: "writing",
        path: path.into(),
        source,
    })
}

/// Reads the JSON file at `path`; a malformed one is a [`ControllerError::BadFile`] naming it.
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
