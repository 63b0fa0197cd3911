//! `auc sim info` and `auc sim replay`.

use std::path::Path;

use anyhow::{Context as _, bail};
use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::config::AucConfig;

/// Prints the domain's spec as JSON.
///
/// # Errors
/// An unknown domain or an environment that cannot be built.
pub fn info(config: &AucConfig, domain: &str, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let (_, env) = crate::pipeline::make_env(config, domain)?;
    serde_json::to_writer_pretty(&mut *out, env.spec())?;
    writeln!(out)?;
    Ok(())
}

/// The state file: exactly `{"integration_state": [..]}`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StateFile {
    integration_state: Vec<f64>,
}

/// Reads a JSON file into `T`, naming the file in every error.
///
/// # Errors
/// When the file cannot be read or parsed.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    auc_ipc::json::from_str(&text).with_context(|| path.display().to_string())
}

/// Replays the actions in `actions` (JSON, one row per control step) from the state in `state`
/// (JSON `{"integration_state": [..]}`) on `env`; each text comes with the name errors give it.
///
/// # Errors
/// Malformed JSON (a non-finite number named by its place), no action rows, a state of the
/// wrong size, a row of the wrong width, or divergent physics.
pub fn replay_texts(
    env: &mut dyn auc_sim::Env,
    (state_name, state): (&str, &str),
    (actions_name, actions): (&str, &str),
) -> anyhow::Result<auc_sim::replay::Replay> {
    let state: StateFile =
        auc_ipc::json::from_str(state).with_context(|| state_name.to_string())?;
    let actions: Vec<Vec<f64>> =
        auc_ipc::json::from_str(actions).with_context(|| actions_name.to_string())?;
    if actions.is_empty() {
        bail!("the actions file has no rows");
    }
    Ok(auc_sim::replay::replay(
        env,
        &state.integration_state,
        &actions,
    )?)
}

/// Replays `actions` from `state` and prints rewards and the final state as JSON.
///
/// # Errors
/// Bad files, a state of the wrong size, action rows of the wrong width or with non-finite
/// numbers (naming the row), or divergent physics.
pub fn replay(
    config: &AucConfig,
    domain: &str,
    state: &Path,
    actions: &Path,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let (domain, mut env) = crate::pipeline::make_env(config, domain)?;
    let read = |path: &Path| {
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
    };
    let (state_name, actions_name) = (state.display().to_string(), actions.display().to_string());
    let replay = replay_texts(
        env.as_mut(),
        (&state_name, &read(state)?),
        (&actions_name, &read(actions)?),
    )
    .with_context(|| format!("replaying {domain}"))?;
    serde_json::to_writer(&mut *out, &replay)?;
    writeln!(out)?;
    Ok(())
}
