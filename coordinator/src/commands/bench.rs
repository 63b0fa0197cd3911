//! `auc bench sim`.

use std::path::Path;

use anyhow::Context as _;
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
        let (_, mut env) = super::make_env(config, &name)?;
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

/// What `auc bench learner` measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LearnerBench {
    /// Feedback samples `N`.
    pub samples: usize,
    /// SVI iterations of the fit.
    pub iterations: usize,
    /// Minibatch size, latent samples, inducing points, latent and PDP dimensions.
    pub sizes: [usize; 5],
    /// Mean wall time of one SVI iteration (ms).
    pub ms_per_iteration: f64,
    /// RMSE of the hidden entries at the sample times.
    pub hidden_rmse: f64,
    /// RMSE of the predicted trajectory on the grid, every PDP.
    pub trajectory_rmse: f64,
    /// The same two for independent GPs on time.
    pub independent_gps: [f64; 2],
    /// Wall time from a new feedback item to the updated prediction on the grid (ms), median of
    /// five items.
    pub update_ms: f64,
    /// Warm-start iterations per update.
    pub update_iterations: usize,
    /// The same item taken in by refitting from scratch instead (the model built anew with all
    /// `N` samples, the first fit's iterations, the prediction), ms, one run.
    pub cold_refit_ms: f64,
    /// `update_ms / cold_refit_ms`.
    pub warm_to_cold: f64,
    /// `update_ms` over the 250 ms target.
    pub of_target: f64,
}

/// The time within which a new feedback item should show in the prediction (ms).
pub const UPDATE_TARGET_MS: f64 = 250.0;

/// Runs `auc bench learner`.
///
/// # Errors
/// A failed fit or an unwritable output folder.
pub fn learner(
    config: &AucConfig,
    samples: usize,
    iterations: usize,
    seed: u64,
    dir: Option<&Path>,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    use auc_learner::independent::IndependentGps;
    use auc_learner::synthetic::{DURATION, Synthetic, space, truth};
    use auc_learner::{Gplvm, GplvmConfig};
    use std::time::Instant;

    anyhow::ensure!(samples >= 10, "--samples must be at least 10");
    let data = Synthetic::generate(seed, samples);
    let space = space();
    let learner = GplvmConfig {
        seed,
        ..config.learner.clone()
    };
    let grid: Vec<f64> = (0..=600).map(|i| DURATION * i as f64 / 600.0).collect();
    let sample_times: Vec<f64> = data.samples.iter().map(|s| s.t).collect();

    let mut model = Gplvm::new(&space, &data.samples, learner.clone())?;
    let started = Instant::now();
    model.fit(iterations)?;
    let ms_per_iteration = started.elapsed().as_secs_f64() * 1e3 / iterations.max(1) as f64;
    let hidden_rmse = data.hidden_rmse(&model.predict(&sample_times)?.mean);
    let trajectory_rmse = Synthetic::trajectory_rmse(&grid, &model.predict(&grid)?.mean);

    let independent = IndependentGps::fit(&space, &data.samples, 300)?;
    let independent_gps = [
        data.hidden_rmse(&independent.predict(&sample_times)?.mean),
        Synthetic::trajectory_rmse(&grid, &independent.predict(&grid)?.mean),
    ];

    // A new item after N − 1: warm start, then the prediction over the episode.
    let mut base = Gplvm::new(&space, &data.samples[..samples - 1], learner.clone())?;
    base.fit(iterations)?;
    let mut latencies = Vec::new();
    for k in 0..5 {
        let mut model = Gplvm::new(&space, &data.samples[..samples - 1], learner.clone())?;
        model.set_params(&base.params()?)?;
        let item = if k == 0 {
            data.samples[samples - 1].clone()
        } else {
            let t = DURATION * (k as f64 + 0.5) / 5.0;
            auc_learner::Sample {
                t,
                targets: [(1, truth(t)[1])].into_iter().collect(),
            }
        };
        let started = Instant::now();
        model.add_samples(&[item])?;
        model.fit(learner.update_iterations)?;
        let _ = model.predict(&grid)?;
        latencies.push(started.elapsed().as_secs_f64() * 1e3);
    }
    latencies.sort_by(f64::total_cmp);
    let update_ms = latencies[latencies.len() / 2];
    // The peer a warm start competes with: taking the first item in by refitting from scratch.
    let started = Instant::now();
    let mut cold = Gplvm::new(&space, &data.samples, learner.clone())?;
    cold.fit(iterations)?;
    let _ = cold.predict(&grid)?;
    let cold_refit_ms = started.elapsed().as_secs_f64() * 1e3;
    let result = LearnerBench {
        samples,
        iterations,
        sizes: [
            learner.batch_size.min(samples),
            learner.latent_samples,
            learner.inducing,
            learner.latent_dims,
            space.dims(),
        ],
        ms_per_iteration,
        hidden_rmse,
        trajectory_rmse,
        independent_gps,
        update_ms,
        update_iterations: learner.update_iterations,
        cold_refit_ms,
        warm_to_cold: update_ms / cold_refit_ms,
        of_target: update_ms / UPDATE_TARGET_MS,
    };
    writeln!(
        out,
        "GPLVM on synthetic partial feedback: N = {samples}, B = {}, J = {}, M = {}, Q = {}, D = {}",
        result.sizes[0], result.sizes[1], result.sizes[2], result.sizes[3], result.sizes[4]
    )?;
    writeln!(
        out,
        "  SVI iteration:            {:.3} ms (mean of {iterations})",
        result.ms_per_iteration
    )?;
    writeln!(
        out,
        "  hidden-PDP RMSE:          {:.4}   (independent GPs on time: {:.4})",
        hidden_rmse, independent_gps[0]
    )?;
    writeln!(
        out,
        "  trajectory RMSE:          {:.4}   (independent GPs on time: {:.4})",
        trajectory_rmse, independent_gps[1]
    )?;
    writeln!(
        out,
        "  new item -> prediction:   {:.1} ms (median of 5; {} warm-start iterations + {} grid times)",
        result.update_ms,
        result.update_iterations,
        grid.len()
    )?;
    writeln!(
        out,
        "                            {:.2}× a refit from scratch ({:.0} ms, {iterations} iterations); \
         {:.2} of the {UPDATE_TARGET_MS:.0} ms target",
        result.warm_to_cold, result.cold_refit_ms, result.of_target
    )?;
    if let Some(dir) = dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let truth_samples: Vec<[f64; 4]> = sample_times.iter().map(|&t| truth(t)).collect();
        let truth_grid: Vec<[f64; 4]> = grid.iter().map(|&t| truth(t)).collect();
        let payload = serde_json::json!({
            "duration": DURATION,
            "samples": data.samples,
            "hidden": data.hidden,
            "truth_samples": truth_samples,
            "grid": grid,
            "truth_grid": truth_grid,
            "config": learner,
        });
        std::fs::write(dir.join("data.json"), payload.to_string()).context("writing data.json")?;
        std::fs::write(
            dir.join("results.json"),
            serde_json::to_string_pretty(&result)?,
        )
        .context("writing results.json")?;
    }
    Ok(())
}

/// Runs `auc bench sac`.
///
/// # Errors
/// A failed update.
pub fn sac(
    config: &AucConfig,
    obs: usize,
    act: usize,
    updates: usize,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    use auc_controller::sac::{Sac, SacConfig};
    use std::time::Instant;

    let settings = SacConfig {
        buffer_capacity: 20_000,
        learning_starts: 0,
        ..config.sac.clone()
    };
    let mut agent = Sac::new(obs, act, settings)?;
    // Random transitions: the update's cost does not depend on what they hold.
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for _ in 0..10_000 {
        let o: Vec<f64> = (0..obs).map(|_| next()).collect();
        let a: Vec<f64> = (0..act).map(|_| next()).collect();
        let o2: Vec<f64> = (0..obs).map(|_| next()).collect();
        agent.observe(&o, &a, next(), &o2, false);
    }
    for _ in 0..20 {
        agent.update()?;
    }
    let started = Instant::now();
    for _ in 0..updates {
        agent.update()?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let rate = updates as f64 / seconds;
    writeln!(
        out,
        "SAC updates: {rate:.1}/s ({:.2} ms each; networks {:?}, batch {}, obs {obs}, act {act}, {} thread(s))",
        1e3 / rate,
        agent.config().hidden,
        agent.config().batch_size,
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into())
    )?;
    Ok(())
}
