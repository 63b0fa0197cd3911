//! The policies a run flies: a DMC task's behaviour policy and the swarm's safety model, as
//! `auc train` leaves them, refused when another domain's run wrote them.

use std::path::Path;

use anyhow::{Context as _, bail};
use auc_controller::sac::policy::Policy;
use auc_controller::sac::{Sac, TrainerState};
use auc_sim::Domain;
use serde::{Deserialize, Serialize};

/// What a training run keeps beside the agent.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct RunState {
    /// The domain it trained on.
    pub(crate) domain: String,
    /// Where the trainer stood.
    pub(crate) trainer: TrainerState,
}

/// The deterministic policy in `dir`: the exported `policy.*` files `auc train` writes beside
/// each checkpoint (or, for a checkpoint without them, the full agent's), refusing one that a
/// run of another domain wrote.
///
/// # Errors
/// Nothing loadable in `dir`, or a policy of another domain.
pub fn load_policy(dir: &Path, domain: Domain) -> anyhow::Result<Policy> {
    let (policy, extra) = if Policy::exists(dir) {
        Policy::load(dir).with_context(|| format!("loading the policy in {}", dir.display()))?
    } else {
        let (agent, extra) =
            Sac::load(dir).with_context(|| format!("loading {}", dir.display()))?;
        (agent.policy()?, extra)
    };
    if let Ok(run) = serde_json::from_value::<RunState>(extra)
        && run.domain != domain.name()
    {
        bail!(
            "{} holds a {} policy, not {}",
            dir.display(),
            run.domain,
            domain.name()
        );
    }
    Ok(policy)
}
