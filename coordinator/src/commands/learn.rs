//! `auc learn`: fit the GPLVM to a feedback file, print the predicted trajectory.

use anyhow::{Context as _, bail};
use auc_learner::{Ensemble, GplvmConfig, PdpSpace};

use crate::cli::LearnArgs;
use crate::config::AucConfig;

pub use crate::pipeline::{latent_dims, pdp_space};

/// Runs `auc learn`.
///
/// # Errors
/// Bad files (naming the line and field), an unknown domain, or a failed fit.
pub fn run(
    config: &AucConfig,
    args: &LearnArgs,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let times: Vec<f64> = super::sim::read_json(&args.times)?;
    let space = match (&args.domain, args.dims) {
        (Some(domain), None) => {
            let (_, env) = crate::pipeline::make_env(config, domain)?;
            pdp_space(env.spec())
        }
        (None, Some(0)) => bail!("--dims must be at least 1"),
        (None, Some(dims)) => {
            // Without a domain the episode is whatever the data and the query span.
            let text = std::fs::read_to_string(&args.feedback)
                .with_context(|| format!("reading {}", args.feedback.display()))?;
            let mut latest = times.iter().copied().fold(0.0f64, f64::max);
            for line in text.lines().filter(|l| !l.trim().is_empty()) {
                if let Some(t) = serde_json::from_str::<serde_json::Value>(line)
                    .ok()
                    .and_then(|v| v["t"].as_f64())
                {
                    latest = latest.max(t);
                }
            }
            PdpSpace::unbounded(dims, if latest > 0.0 { latest } else { 1.0 })
        }
        _ => bail!("give exactly one of --domain and --dims"),
    };
    let samples = auc_learner::feedback::read_samples(&args.feedback, &space)?;
    if samples.is_empty() {
        bail!("{} holds no feedback", args.feedback.display());
    }
    let learner = GplvmConfig {
        latent_dims: latent_dims(&config.learner, space.dims()),
        seed: args.seed.unwrap_or(config.learner.seed),
        ..config.learner.clone()
    };
    let model = Ensemble::fit_new(&space, &samples, &learner, None).context("fitting the model")?;
    let prediction = model.predict(&times)?;
    serde_json::to_writer(&mut *out, &prediction)?;
    writeln!(out)?;
    Ok(())
}
