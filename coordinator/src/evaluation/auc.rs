//! AUC's cells (Table 5.1's, and Table 5.2's ablation): the pipeline's own nodes in one process (`auc single`'s code path: simulator,
//! controller, learner, the seeded simulated user, the episode driver), the user judging every
//! episode it flies. Each episode is an evaluation: its PDP error against the feedback samples
//! the learner had taken in before it. The run stops at the first episode that completes three
//! within the tolerance, once it has used its feedback budget, or after its episodes — or, asked
//! to fly on once reached (`auc eval stays-down`), that many episodes after the third.

use std::path::Path;

use anyhow::Context as _;
use auc_eval::EpisodeResult;
use auc_eval::protocol::{CONSECUTIVE, Evaluation, reached_at};
use auc_ipc::link::{Link, local};
use auc_ipc::node::{PipelineNode, run_round_robin};
use auc_ipc::ports::Refused;
use auc_sim::Domain;

use super::budget::Budgets;
use crate::config::AucConfig;
use crate::pipeline::{self, Setup};

/// What a finished AUC run used and reached.
#[derive(Debug, Clone, PartialEq)]
pub struct AucRun {
    /// Every episode's evaluation: the samples taken in before it, its error.
    pub curve: Vec<Evaluation>,
    /// Episodes flown.
    pub episodes: u32,
    /// Control steps over the run.
    pub steps: u64,
    /// Colliding pair-steps over the run (the swarm).
    pub collisions: u64,
    /// Behind the shield ([`pipeline::shield_on`]): the control steps it acted on over the run,
    /// as flown in this process (a cell resumed from its checkpoint counts from there); `None`
    /// without one.
    pub shielded_steps: Option<u64>,
    /// The last reference the learner published, beside the user's target at its knots.
    pub prediction: Prediction,
}

/// The learner's last predicted trajectory and the user's target, at the reference's knots (the
/// Fig. 5.2 view).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Prediction {
    /// Knot times (s).
    pub times: Vec<f64>,
    /// The predicted mean, a row per knot.
    pub mean: Vec<Vec<f64>>,
    /// Its variance.
    pub var: Vec<Vec<f64>>,
    /// The user's target.
    pub target: Vec<Vec<f64>>,
}

/// The evaluations of `episodes`: each one's error against the feedback of those before it.
pub fn curve(episodes: &[EpisodeResult]) -> Vec<Evaluation> {
    let mut used = 0;
    episodes
        .iter()
        .map(|e| {
            let point = Evaluation {
                feedback: used,
                error: e.pdp_error,
            };
            used += e.feedback;
            point
        })
        .collect()
}

/// Runs user `user`'s AUC run on `domain` against tolerance `tolerance`, its learner's log in
/// `work` (emptied first: a run cut off starts again). With `segments` (Table 5.2's ablation)
/// the user judges, after the first episode, random segments of that first one — the
/// baselines' segment length: 10 PDP steps on the swarm, 50 control steps on a DMC task —
/// and the learner takes its directions relative to that initial behaviour. With `after` > 0
/// the run flies `after` more episodes once reached (beyond its episode budget and its
/// feedback budget, where it reached the target within them): where its error goes then.
///
/// # Errors
/// A node that cannot be made or fails.
pub fn run(
    config: &AucConfig,
    (domain, user, segments): (Domain, u64, bool),
    (tolerance, after): (f64, usize),
    budgets: &Budgets,
    (work, policies): (&Path, &Path),
    progress: &mut dyn FnMut(&[EpisodeResult]),
) -> anyhow::Result<AucRun> {
    if work.exists() {
        std::fs::remove_dir_all(work).with_context(|| format!("emptying {}", work.display()))?;
    }
    std::fs::create_dir_all(work).with_context(|| format!("creating {}", work.display()))?;
    let setup = Setup::of(config, domain, user, policies)?;
    let name = format!("eval-auc-{}-{user}", std::process::id());
    let link = Link::<local::Service>::join(&name, "eval")?;
    let mut sim = pipeline::sim_node(config, &setup, &link)?;
    let mut user_node = pipeline::user_node(&setup, &link)?;
    if segments {
        let steps = match domain.is_swarm() {
            true => 10 * config.safety.action_repeat.max(1),
            false => 50,
        };
        let length = steps as f64 * setup.spec.control_timestep;
        user_node =
            user_node.judging_segments_of_the_first((length, setup.settle), user ^ 0x5e9_3e47);
    }
    let mut controller = pipeline::controller_node(config, &setup, &link)?;
    let feedback_budget = budgets.auc_feedback;
    let episodes = budgets.auc_episodes.saturating_add(after as u32);
    // Once reached, the run stops at the third evaluation within the tolerance plus `after`.
    let mut driver =
        pipeline::driver(&setup, episodes, Vec::new(), &link, None)?.until(|episodes| {
            progress(episodes);
            let curve = curve(episodes);
            match reached_at(&curve, tolerance) {
                Some(start) => curve.len() >= start + CONSECUTIVE + after,
                None => episodes.iter().map(|e| e.feedback).sum::<u64>() >= feedback_budget,
            }
        });
    let mut learner = pipeline::learner_node(config, &setup, (work, false, false), &link)?;
    if segments {
        learner = learner.judging_the_first_reference();
    }
    let mut nodes: Vec<&mut dyn PipelineNode> = vec![
        &mut driver,
        &mut sim,
        &mut controller,
        &mut learner,
        &mut user_node,
    ];
    run_round_robin(&mut nodes)?;
    let refused = Refused::of(&nodes);
    drop(nodes);
    let shielded_steps = pipeline::shield_on(config, &setup).then(|| controller.shielded_steps());
    let (results, reference) = driver.finish(learner.tally(), &refused)?;
    let column = |key: &str| -> anyhow::Result<Vec<Vec<f64>>> {
        Ok(serde_json::from_value(reference[key].clone())?)
    };
    let times: Vec<f64> = serde_json::from_value(reference["times"].clone())?;
    let prediction = Prediction {
        target: times.iter().map(|&t| setup.target.at(t)).collect(),
        mean: column("mean")?,
        var: column("var")?,
        times,
    };
    Ok(AucRun {
        prediction,
        curve: curve(&results.episodes),
        episodes: results.episodes.len() as u32,
        steps: results.episodes.iter().map(|e| u64::from(e.steps)).sum(),
        collisions: results.episodes.iter().map(|e| e.collisions).sum(),
        shielded_steps,
    })
}
