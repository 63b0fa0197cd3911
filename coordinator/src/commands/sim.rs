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
    let (_, env) = super::make_env(config, domain)?;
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
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{} is not the expected JSON (NaN and Infinity are not JSON numbers)",
            path.display()
        )
    })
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
    let (domain, mut env) = super::make_env(config, domain)?;
    let state: StateFile = read_json(state)?;
    let actions: Vec<Vec<f64>> = read_json(actions)?;
    if actions.is_empty() {
        bail!("the actions file has no rows");
    }
    let replay = auc_sim::replay::replay(env.as_mut(), &state.integration_state, &actions)
        .with_context(|| format!("replaying {domain}"))?;
    serde_json::to_writer(&mut *out, &replay)?;
    writeln!(out)?;
    Ok(())
}
