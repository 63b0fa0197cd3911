//! The one configuration file.

use std::path::Path;

use anyhow::Context as _;
use auc_controller::sac::SacConfig;
use auc_learner::GplvmConfig;
use auc_sim::swarm::SwarmConfig;
use serde::{Deserialize, Serialize};

use crate::plants::SafetyTask;

/// Everything `auc` can be configured with; every field has a default, unknown fields are
/// refused.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AucConfig {
    /// The run seed: every random draw of a run derives from it.
    pub seed: u64,
    /// The drone-swarm domain.
    pub swarm: SwarmConfig,
    /// The GPLVM learner.
    pub learner: GplvmConfig,
    /// SAC, for the behaviour policies and the safety model.
    pub sac: SacConfig,
    /// The drone swarm's safety model task.
    pub safety: SafetyTask,
}

impl AucConfig {
    /// Reads `path`, or the defaults when there is none.
    ///
    /// # Errors
    /// When the file cannot be read or is not a valid configuration (the message names the file
    /// and the offending key).
    pub fn load(path: Option<&Path>) -> anyhow::Result<Self> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading configuration {}", path.display()))?;
        let config: Self =
            toml::from_str(&text).with_context(|| format!("configuration {}", path.display()))?;
        config
            .swarm
            .layout
            .validate()
            .with_context(|| format!("configuration {}", path.display()))?;
        Ok(config)
    }

    /// The configuration as TOML.
    ///
    /// # Errors
    /// Never in practice (every field is representable).
    pub fn to_toml(&self) -> anyhow::Result<String> {
        Ok(toml::to_string_pretty(self)?)
    }
}
