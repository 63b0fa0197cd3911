//! A run's report: `results.json`'s figures and `report.md` with one plot per PDP of the last
//! episode ([`crate::plot`]).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context as _;
use auc_ipc::message::Reference;
use auc_users::TargetTrajectory;
use serde::Serialize;

use crate::episode::{EpisodeResult, Shown};

/// `results.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunResults {
    /// The domain.
    pub domain: String,
    /// The run seed.
    pub seed: u64,
    /// Per episode.
    pub episodes: Vec<EpisodeResult>,
    /// Feedback items the learner took in over the run.
    pub feedback_total: u64,
    /// Of those, per source.
    pub feedback_by_source: BTreeMap<u64, u64>,
    /// The last episode's PDP error.
    pub final_pdp_error: f64,
    /// Messages refused, by reason and by node.
    pub refused: Refusals,
}

/// What a run's nodes refused: the learner's feedback by reason (its tally), the other
/// messages by the node that refused them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Refusals {
    /// Feedback that failed a message check.
    pub malformed: u64,
    /// Feedback that passed the checks but could not be used.
    pub unusable: u64,
    /// Feedback over the rate limit.
    pub rate_limited: u64,
    /// Simulator states the learner refused.
    pub learner_states: u64,
    /// Messages the simulator refused (controls, commands, commands out of step).
    pub simulator: u64,
    /// Messages the controller refused.
    pub controller: u64,
    /// Messages the simulated user refused.
    pub user: u64,
    /// Clients' requests the coordinator refused.
    pub requests: u64,
}

/// Writes `report.md` into `dir`: the episodes' table and, for each PDP, a plot of the last
/// episode (`pdp-<i>.svg`, where `last` holds the reference it flew with and what its states
/// showed): the user's target, the reference (mean ± 2σ), the applied and the measured PDP.
///
/// # Errors
/// A file that cannot be written.
pub fn write_report(
    dir: &Path,
    results: &RunResults,
    user: &TargetTrajectory,
    last: Option<(&Reference, &[Shown])>,
) -> anyhow::Result<()> {
    let mut md = format!(
        "# AUC run: {}, seed {}\n\n{} episodes, {} feedback messages; PDP error against the \
         user's target (RMS, in units of each PDP's range) {:.4} in the first episode, {:.4} \
         in the last.\n\n",
        results.domain,
        results.seed,
        results.episodes.len(),
        results.feedback_total,
        results.episodes.first().map_or(f64::NAN, |e| e.pdp_error),
        results.final_pdp_error,
    );
    md.push_str(
        "| episode | reference | feedback | PDP error | return | steps | collisions | \
         closest drone–drone (m) | closest drone–obstacle (m) |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for e in &results.episodes {
        md.push_str(&format!(
            "| {} | v{} | {} | {:.4} | {:.3} | {} | {} | {:.3} | {:.3} |\n",
            e.episode,
            e.reference_version,
            e.feedback,
            e.pdp_error,
            e.episode_return,
            e.steps,
            e.collisions,
            e.min_agent_clearance,
            e.min_obstacle_clearance
        ));
    }
    let r = &results.refused;
    md.push_str(&format!(
        "\nFeedback refused: {} malformed, {} unusable, {} over the rate limit. Other \
         messages refused: {} states by the learner, {} by the simulator, {} by the \
         controller, {} by the user, {} client requests.\n",
        r.malformed,
        r.unusable,
        r.rate_limited,
        r.learner_states,
        r.simulator,
        r.controller,
        r.user,
        r.requests
    ));
    if let Some((reference, shown)) = last {
        md.push_str("\n## The last episode, PDP by PDP\n\n");
        for (i, spec) in user.specs().iter().enumerate() {
            let name = format!("pdp-{i}.svg");
            let svg = crate::plot::pdp_plot(spec, i, user, reference, shown)?;
            std::fs::write(dir.join(&name), svg).with_context(|| format!("writing {name}"))?;
            md.push_str(&format!("![{}]({name})\n\n", spec.name));
        }
        md.push_str(
            "Black: the user's target. Blue: the reference the episode flew with, mean and \
             ± 2σ. Orange: the applied PDP. Grey: the measured PDP.\n",
        );
    }
    std::fs::write(dir.join("report.md"), md).context("writing report.md")
}
