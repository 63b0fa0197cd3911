//! The one configuration file.

use std::path::Path;

use anyhow::Context as _;
use auc_controller::sac::SacConfig;
use auc_ipc::SettingError;
use auc_learner::GplvmConfig;
use auc_sim::swarm::SwarmConfig;
use serde::{Deserialize, Serialize};

use auc_controller::safety::SafetyTask;
use auc_controller::tracking::TrackingConfig;
use auc_users::PartialTeacherConfig;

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
    /// The controller node: how it tracks the reference.
    pub controller: TrackingConfig,
    /// The simulated user's answers (its query interval, naming probabilities, "keep" band,
    /// mistakes and skips; a DMC task's settling time is added to its `settle`).
    pub user: PartialTeacherConfig,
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
        Self::parse(&text).with_context(|| format!("configuration {}", path.display()))
    }

    /// Parses and checks a configuration's TOML text.
    ///
    /// # Errors
    /// Malformed TOML or an unknown key (with its line and column), or a setting that cannot
    /// be used (with its full key).
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let config: Self =
            toml::from_str(text).map_err(|e| anyhow::anyhow!(one_line_toml_error(text, &e)))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every section once, each error naming the setting's full key
    /// (`learner.learning_rate = NaN: must be a positive finite number`).
    ///
    /// # Errors
    /// The first setting that cannot be used.
    pub fn validate(&self) -> Result<(), SettingError> {
        self.swarm.validate().map_err(|e| e.within("swarm"))?;
        self.learner.validate().map_err(|e| e.within("learner"))?;
        self.sac.validate().map_err(|e| e.within("sac"))?;
        self.safety.validate().map_err(|e| e.within("safety"))?;
        self.controller
            .validate()
            .map_err(|e| e.within("controller"))?;
        self.user.validate().map_err(|e| {
            // The teacher's messages read `key = value: rule`.
            let message = match e {
                auc_users::UserError::Invalid(m) => m,
                other => other.to_string(),
            };
            match message
                .split_once(": ")
                .and_then(|(kv, rule)| Some((kv.split_once(" = ")?, rule)))
            {
                Some(((key, value), rule)) => SettingError::new(format!("user.{key}"), value, rule),
                None => SettingError::new("user", "", message),
            }
        })
    }

    /// The configuration as TOML.
    ///
    /// # Errors
    /// Never in practice (every field is representable).
    pub fn to_toml(&self) -> anyhow::Result<String> {
        Ok(toml::to_string_pretty(self)?)
    }
}

/// toml's message on one line, with the line and column where the problem starts (its own
/// Display draws the offending line over several).
fn one_line_toml_error(text: &str, error: &toml::de::Error) -> String {
    let message = error.message().trim().replace('\n', "; ");
    match error.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("line {line} column {column}: {message}")
        }
        None => message,
    }
}
