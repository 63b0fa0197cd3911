//! `auc bench sim`, `auc bench learner`, `auc bench sac`: the commands; the harnesses are
//! `auc_sim::bench` and `auc_eval::bench`.

use std::path::Path;

use anyhow::Context as _;
use auc_learner::synthetic::Generator;
use auc_sim::Domain;

use crate::config::AucConfig;

/// Benchmarks one domain or all four and prints a table (and JSON where asked).
///
/// # Errors
/// An unknown domain, an environment that cannot be built, or a failing step.
pub fn sim(
    config: &AucConfig,
    domain: Option<&str>,
    steps: usize,
    passes: usize,
    json: Option<&Path>,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let names: Vec<String> = match domain {
        Some(d) => vec![d.to_string()],
        None => Domain::ALL.iter().map(|d| d.name().to_string()).collect(),
    };
    writeln!(
        out,
        "{:<16} {:>6} {:>16} {:>16} {:>7}",
        "domain", "n_sub", "Env::step /s", "bare mj_step /s", "ratio"
    )?;
    let mut results = Vec::new();
    for name in names {
        let (_, mut env) = crate::pipeline::make_env(config, &name)?;
        let seed = u32::try_from(config.seed % (1 << 32)).unwrap_or(0);
        let r = auc_sim::bench::bench_env(env.as_mut(), steps, passes, seed)
            .with_context(|| format!("benchmarking {name}"))?;
        writeln!(
            out,
            "{:<16} {:>6} {:>16.0} {:>16.0} {:>7.3}",
            r.domain, r.n_sub_steps, r.env_physics_steps_per_s, r.bare_physics_steps_per_s, r.ratio
        )?;
        results.push(r);
    }
    writeln!(
        out,
        "(physics steps per second; best of {passes} passes of {steps} control steps each)"
    )?;
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&results)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Runs `auc bench learner` ([`auc_eval::bench::learner`]) with the configured learner on the
/// synthetic tasks named.
///
/// # Errors
/// As [`auc_eval::bench::learner`].
pub fn learner(
    config: &AucConfig,
    sizes: &[usize],
    (iterations, seeds, first_seed): (usize, &[u64], u64),
    generators: &[String],
    dir: Option<&Path>,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let generators = generators
        .iter()
        .map(|name| Generator::from_name(name).map_err(|e| anyhow::anyhow!("--generators: {e}")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    auc_eval::bench::learner(
        &config.learner,
        sizes,
        (iterations, seeds, first_seed),
        &generators,
        dir,
        out,
    )
}

/// Runs `auc bench sac` ([`auc_eval::bench::sac`]) with the configured agent.
///
/// # Errors
/// As [`auc_eval::bench::sac`].
pub fn sac(
    config: &AucConfig,
    obs: usize,
    act: usize,
    updates: usize,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    auc_eval::bench::sac(&config.sac, (obs, act), updates, out)
}
