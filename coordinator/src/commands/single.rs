//! `auc single`: the method end to end in one process. The pipeline's own nodes — simulator,
//! controller, learner, a simulated user — and the coordinator's episode driver, over
//! iceoryx2's in-process service, stepped in turn (deterministic: the same seed and
//! configuration give the same `results.json`, byte for byte).

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use auc_ipc::link::{Link, local};
use auc_ipc::node::{PipelineNode, run_round_robin};
use auc_ipc::ports::Refused;
use auc_sim::Domain;

use crate::cli::RunArgs;
use crate::config::AucConfig;
use crate::pipeline::{self, Setup};

/// Checks the run's arguments and creates its directory (the one given, or the first free
/// `runs/<domain>-seed<S>-<k>`), which it returns.
///
/// # Errors
/// An unknown domain, no episodes, or an existing run directory.
pub fn prepare(args: &RunArgs, seed: u64) -> anyhow::Result<PathBuf> {
    let domain: Domain = args.domain.parse()?;
    anyhow::ensure!(args.episodes >= 1, "--episodes must be at least 1");
    let dir = match &args.out {
        Some(dir) if dir.exists() => bail!(
            "{} exists: give a new run directory (a run never overwrites another)",
            dir.display()
        ),
        Some(dir) => dir.clone(),
        None => (0u32..)
            .map(|k| PathBuf::from(format!("runs/{domain}-seed{seed}-{k}")))
            .find(|d| !d.exists())
            .unwrap_or_else(|| PathBuf::from("runs/run")),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

/// Prints the run's summary (each episode's line was printed as it finished).
///
/// # Errors
/// A failed write.
pub fn report(
    results: &pipeline::RunResults,
    dir: &Path,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    writeln!(
        out,
        "feedback {} over {} episodes; PDP error {:.4} → {:.4}",
        results.feedback_total,
        results.episodes.len(),
        results.episodes.first().map_or(f64::NAN, |e| e.pdp_error),
        results.final_pdp_error
    )?;
    writeln!(out, "results in {}", dir.join("results.json").display())?;
    Ok(())
}

/// Runs `auc single`.
///
/// # Errors
/// As [`prepare`], or a node's failure.
pub fn run(config: &AucConfig, args: &RunArgs, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let seed = args.seed.unwrap_or(config.seed);
    let dir = prepare(args, seed)?;
    let setup = Setup::new(config, &args.domain, seed, &args.policies)?;
    let link = Link::<local::Service>::join(&format!("single-{}", std::process::id()), "single")?;
    let mut sim = pipeline::sim_node(config, &setup, &link)?.with_pace(args.pace())?;
    let mut user = match args.simulated_user() {
        true => Some(pipeline::user_node(&setup, &link)?),
        false => None,
    };
    let mut controller = pipeline::controller_node(config, &setup, &link)?;
    let mut driver = pipeline::driver(&setup, args.episodes, Vec::new(), &link, Some(&mut *out))?
        .awaiting_references(args.simulated_user());
    // The learner publishes its first reference as it starts: every subscriber is in place by
    // then.
    let mut learner =
        pipeline::learner_node(config, &setup, (&dir, args.interactive(), false), &link)?;
    let mut nodes: Vec<&mut dyn PipelineNode> =
        vec![&mut driver, &mut sim, &mut controller, &mut learner];
    if let Some(user) = &mut user {
        nodes.push(user);
    }
    run_round_robin(&mut nodes)?;
    let refused = Refused::of(&nodes);
    drop(nodes);
    let (results, reference) = driver.finish(learner.tally(), &refused)?;
    driver.write_report(&dir, &results)?;
    drop(driver);
    pipeline::write_run(config, &dir, &results, &reference)?;
    report(&results, &dir, out)
}
