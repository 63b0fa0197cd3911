//! The benchmark harnesses: the learner on synthetic partial feedback beside a multitask GP and
//! independent GPs (`auc bench learner`), and the agent's update rate (`auc bench sac`). The
//! simulator's is `auc_sim::bench`.

use std::path::Path;

use anyhow::Context as _;
use auc_controller::sac::SacConfig;
use auc_learner::GplvmConfig;

/// One method's figures at one `N`, means over the seeds.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct MethodFigures {
    /// The method, as the table names it.
    pub method: String,
    /// RMSE of the predicted trajectory on the grid, every PDP, per seed.
    pub trajectory_rmse: Vec<f64>,
    /// RMSE of the hidden entries at the sample times, per seed.
    pub hidden_rmse: Vec<f64>,
    /// Per PDP, the fraction of the grid where the truth lies in the 95 % band, mean over seeds.
    pub trajectory_coverage: [f64; 4],
    /// The fraction of hidden entries whose truth lies in the 95 % band, mean over seeds.
    pub hidden_coverage: f64,
    /// Wall time of the fit (ms), mean over seeds.
    pub fit_ms: f64,
}

impl MethodFigures {
    fn mean(values: &[f64]) -> f64 {
        values.iter().sum::<f64>() / values.len().max(1) as f64
    }

    /// Mean trajectory RMSE over the seeds.
    pub fn mean_trajectory_rmse(&self) -> f64 {
        Self::mean(&self.trajectory_rmse)
    }

    /// Mean hidden RMSE over the seeds.
    pub fn mean_hidden_rmse(&self) -> f64 {
        Self::mean(&self.hidden_rmse)
    }
}

/// What `auc bench learner` measured at one `N`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LearnerRow {
    /// The synthetic task.
    pub generator: auc_learner::synthetic::Generator,
    /// Feedback samples `N`.
    pub samples: usize,
    /// The seeds of the data and the fits.
    pub seeds: Vec<u64>,
    /// The GPLVM as configured, the same with `signal_per_pdp` flipped, the GPLVM started from
    /// ICM, our ICM (a noise per PDP, and one for all as GPyTorch's), independent GPs.
    pub methods: Vec<MethodFigures>,
    /// Wall time of one SVI iteration of each GPLVM (ms; its kept starts side by side), mean
    /// over a new item's warm-start iterations, median of five items, first seed.
    pub ms_per_iteration: [f64; GPLVMS],
    /// Starts each GPLVM kept for its prediction (within `ensemble_within` nats of the best
    /// ELBO), mean over seeds.
    pub members: [f64; GPLVMS],
    /// Wall time from a new feedback item to the updated reference — the prediction at the
    /// learner node's [`auc_learner::node::KNOTS`] knots, what the node sends (ms), median of
    /// five items, first seed, each GPLVM.
    pub update_ms: [f64; GPLVMS],
    /// The same to the first reference the learner node sends in interactive mode (the first
    /// [`auc_learner::node::INTERACTIVE_PART`] iterations of the update; the rest follow).
    pub first_ms: [f64; GPLVMS],
    /// Wall time of the updated model's prediction on the 601-point grid (ms), median of the
    /// five items: what a plot of the whole trajectory costs on top of the update.
    pub grid_prediction_ms: [f64; GPLVMS],
    /// The GPLVM as configured, from a first item to its first reference (ms; first seed): its
    /// full fit, and the interim model an interactive learner answers with while that fit runs
    /// ([`auc_learner::INTERIM_ITERATIONS`] iterations of one start).
    pub first_item_ms: [f64; 2],
}

/// What `auc bench learner` measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LearnerBench {
    /// SVI iterations of each GPLVM fit.
    pub iterations: usize,
    /// Warm-start iterations per new item.
    pub update_iterations: usize,
    /// Minibatch size, latent samples, inducing points, latent and PDP dimensions.
    pub sizes: [usize; 5],
    /// The GPLVM's settings, with `signal_per_pdp` flipped, and those of the one started from
    /// ICM.
    pub configs: [auc_learner::GplvmConfig; GPLVMS],
    /// One row per `N`.
    pub rows: Vec<LearnerRow>,
}

/// GPLVM rows, first in each table, one per configuration: as configured, with
/// `signal_per_pdp` flipped, started from ICM.
const GPLVMS: usize = 3;

/// The row of our ICM (rank 2, a noise per PDP), the reference of every ratio; the ICM with one
/// noise and the independent GPs follow it.
const ICM_ROW: usize = GPLVMS;

/// The second GPLVM row's name: the default with its signal variance setting flipped (indexed
/// by the default's `signal_per_pdp`).
const GPLVM_FLIPPED: [&str; 2] = ["GPLVM, signal per PDP", "GPLVM, one signal variance"];

/// The time within which a new feedback item should show in the prediction (ms).
pub const UPDATE_TARGET_MS: f64 = 250.0;

/// Runs `auc bench learner`: for each of `generators` and each `N`, over its count of `seeds`
/// (one count: every size's)
/// from `first_seed`, the GPLVM as configured, the same with `signal_per_pdp` flipped, the GPLVM
/// started from ICM, our ICM and independent GPs on the same synthetic feedback, with their
/// errors, coverage, fit times and the seeds on which each GPLVM beats ICM; for the first seed,
/// the time per SVI iteration and from a new item to the updated prediction.
///
/// # Errors
/// A failed fit or an unwritable output folder.
pub fn learner(
    config: &GplvmConfig,
    sizes: &[usize],
    (iterations, seeds, first_seed): (usize, &[u64], u64),
    generators: &[auc_learner::synthetic::Generator],
    dir: Option<&Path>,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    anyhow::ensure!(!generators.is_empty(), "--generators: none given");
    anyhow::ensure!(
        !sizes.is_empty() && sizes.iter().all(|&n| n >= 10),
        "--samples must list sizes of at least 10"
    );
    anyhow::ensure!(
        seeds.len() == 1 || seeds.len() == sizes.len(),
        "--seeds must give one count, or one per size of --samples ({} given for {} sizes)",
        seeds.len(),
        sizes.len()
    );
    anyhow::ensure!(seeds.iter().all(|&s| s >= 1), "--seeds must be at least 1");
    anyhow::ensure!(iterations >= 1, "--iterations must be at least 1");
    let space = auc_learner::synthetic::space();
    // Synthetic samples are independent observations, not one user's successive words: none
    // supersedes another.
    let base = GplvmConfig {
        supersede_window: 0.0,
        initial_iterations: iterations,
        ..config.clone()
    };
    let configs = [
        base.clone(),
        GplvmConfig {
            signal_per_pdp: !base.signal_per_pdp,
            ..base.clone()
        },
        base.icm_started(),
    ];
    if let Some(dir) = dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    writeln!(
        out,
        "Synthetic partial feedback (learner/src/synthetic.rs; errors in units of each PDP's scale), seeds from {first_seed}; GPLVMs fit {iterations} SVI iterations",
    )?;
    let mut rows = Vec::new();
    for (generator, (index, &n)) in generators
        .iter()
        .flat_map(|&g| sizes.iter().enumerate().map(move |size| (g, size)))
    {
        let seeds = if seeds.len() == 1 {
            seeds[0]
        } else {
            seeds[index]
        };
        let names = [
            "GPLVM",
            GPLVM_FLIPPED[usize::from(base.signal_per_pdp)],
            "GPLVM started from ICM",
            "ICM (rank 2)",
            "ICM, one noise",
            "independent GPs",
        ];
        let mut methods: Vec<MethodFigures> = names
            .iter()
            .map(|m| MethodFigures {
                method: (*m).to_owned(),
                ..MethodFigures::default()
            })
            .collect();
        let mut timing = GplvmTiming::default();
        let share = 1.0 / seeds as f64;
        for seed in first_seed..first_seed + seeds {
            let first = seed == first_seed;
            bench_seed(
                (generator, seed, n, share, first),
                &configs,
                &mut methods,
                &mut timing,
                dir,
            )?;
        }
        let row = LearnerRow {
            generator,
            samples: n,
            seeds: (first_seed..first_seed + seeds).collect(),
            methods,
            ms_per_iteration: timing.ms_per_iteration,
            update_ms: timing.update_ms,
            first_ms: timing.first_ms,
            grid_prediction_ms: timing.grid_prediction_ms,
            first_item_ms: timing.first_item_ms,
            members: timing.members,
        };
        write_learner_row(&row, out)?;
        rows.push(row);
    }
    writeln!(
        out,
        "coverage: the fraction of the ground truth inside the 95 % band (trajectory: every PDP on \
         the 601-point grid; hidden: the entries users did not name); new item: {} warm-start \
         iterations and the prediction at the reference's {} knots, median of five items (target \
         {UPDATE_TARGET_MS:.0} ms); interactive first reference: the first {} of them, the rest run \
         before the next item; the 601-point grid: its prediction alone",
        base.update_iterations,
        auc_learner::node::KNOTS,
        auc_learner::node::INTERACTIVE_PART
    )?;
    if let Some(dir) = dir {
        let result = LearnerBench {
            iterations,
            update_iterations: base.update_iterations,
            sizes: [
                base.batch_size,
                base.latent_samples,
                base.inducing,
                base.latent_dims,
                space.dims(),
            ],
            configs,
            rows,
        };
        std::fs::write(
            dir.join("results.json"),
            serde_json::to_string_pretty(&result)?,
        )
        .context("writing results.json")?;
    }
    Ok(())
}

/// Per GPLVM (as configured, flipped, started from ICM): starts kept, mean over seeds; and, on
/// the first seed, the time per SVI iteration and from a new item to the prediction (ms).
#[derive(Debug, Default)]
struct GplvmTiming {
    members: [f64; GPLVMS],
    ms_per_iteration: [f64; GPLVMS],
    update_ms: [f64; GPLVMS],
    first_ms: [f64; GPLVMS],
    grid_prediction_ms: [f64; GPLVMS],
    first_item_ms: [f64; 2],
}

/// One seed of one `N`: every method fitted to the same synthetic feedback, its figures
/// recorded (each weighted `share`, one over the seeds), the data written to `dir` where given;
/// the GPLVMs' new-item times on the `first` seed.
fn bench_seed(
    (generator, seed, n, share, first): (auc_learner::synthetic::Generator, u64, usize, f64, bool),
    configs: &[GplvmConfig; GPLVMS],
    methods: &mut [MethodFigures],
    timing: &mut GplvmTiming,
    dir: Option<&Path>,
) -> anyhow::Result<()> {
    use auc_learner::icm::{Icm, IcmConfig};
    use auc_learner::independent::IndependentGps;
    use auc_learner::synthetic::{DURATION, Generator};
    use auc_learner::{Ensemble, Prediction};
    use std::time::Instant;

    let space = generator.space();
    let grid = auc_learner::synthetic::grid();
    let data = generator.generate(seed, n);
    let times: Vec<f64> = data.samples.iter().map(|s| s.t).collect();
    let record =
        |figures: &mut MethodFigures, at_samples: &Prediction, on_grid: &Prediction, ms: f64| {
            figures
                .trajectory_rmse
                .push(generator.trajectory_rmse(&grid, &on_grid.mean));
            figures.hidden_rmse.push(data.hidden_rmse(&at_samples.mean));
            for (c, v) in figures
                .trajectory_coverage
                .iter_mut()
                .zip(generator.trajectory_coverage(&grid, on_grid))
            {
                *c += share * v;
            }
            figures.hidden_coverage += share * data.hidden_coverage(at_samples);
            figures.fit_ms += share * ms;
        };
    for (k, settings) in configs.iter().enumerate() {
        let settings = GplvmConfig {
            seed,
            ..settings.clone()
        };
        let started = Instant::now();
        let model = Ensemble::fit_new(&space, &data.samples, &settings, None)?;
        let ms = started.elapsed().as_secs_f64() * 1e3;
        record(
            &mut methods[k],
            &model.predict(&times)?,
            &model.predict(&grid)?,
            ms,
        );
        timing.members[k] += share * model.members().len() as f64;
        if first {
            (
                timing.update_ms[k],
                timing.first_ms[k],
                timing.ms_per_iteration[k],
                timing.grid_prediction_ms[k],
            ) = new_item_ms(&space, &data.samples, &model)?;
            if k == 0 {
                timing.first_item_ms = first_item_ms(&space, &data.samples[..1], &settings)?;
            }
        }
    }
    let started = Instant::now();
    let icm = Icm::fit(&space, &data.samples, &IcmConfig::default())?;
    let ms = started.elapsed().as_secs_f64() * 1e3;
    record(
        &mut methods[ICM_ROW],
        &icm.predict(&times)?,
        &icm.predict(&grid)?,
        ms,
    );
    // GPyTorch's model in `scripts/bench_gplvm.py`: one noise variance for every PDP.
    let started = Instant::now();
    let icm = Icm::fit(
        &space,
        &data.samples,
        &IcmConfig {
            noise_per_pdp: false,
            ..IcmConfig::default()
        },
    )?;
    let ms = started.elapsed().as_secs_f64() * 1e3;
    record(
        &mut methods[ICM_ROW + 1],
        &icm.predict(&times)?,
        &icm.predict(&grid)?,
        ms,
    );
    let started = Instant::now();
    let independent = IndependentGps::fit(&space, &data.samples, 300)?;
    let ms = started.elapsed().as_secs_f64() * 1e3;
    record(
        &mut methods[ICM_ROW + 2],
        &independent.predict(&times)?,
        &independent.predict(&grid)?,
        ms,
    );
    if let Some(dir) = dir {
        let truth_samples: Vec<[f64; 4]> = times.iter().map(|&t| generator.truth(t)).collect();
        let truth_grid: Vec<[f64; 4]> = grid.iter().map(|&t| generator.truth(t)).collect();
        let payload = serde_json::json!({
            "generator": generator,
            "scale": generator.scale(),
            "samples_count": n,
            "seed": seed,
            "duration": DURATION,
            "samples": data.samples,
            "hidden": data.hidden,
            "truth_samples": truth_samples,
            "grid": grid,
            "truth_grid": truth_grid,
        });
        // The smooth task's files keep their names (`scripts/bench_gplvm.py` reads them).
        let path = match generator {
            Generator::Smooth => dir.join(format!("data-{n}-{seed}.json")),
            other => dir.join(format!("data-{}-{n}-{seed}.json", other.name())),
        };
        std::fs::write(&path, payload.to_string())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The knot times of the reference a learner node sends, over the synthetic task's episode.
fn reference_knots() -> Vec<f64> {
    auc_learner::node::knot_times(auc_learner::synthetic::DURATION, auc_learner::node::KNOTS)
}

/// The median time over five new items, from taking one in (after `samples`, the models'
/// parameters as fitted) to the updated reference (the prediction at its knots, ms), the same
/// to the interactive mode's first reference (its first
/// [`auc_learner::node::INTERACTIVE_PART`] iterations), the median wall time per warm-start
/// SVI iteration (ms), and the median of the updated model's prediction on the 601-point grid
/// (ms).
fn new_item_ms(
    space: &auc_learner::PdpSpace,
    samples: &[auc_learner::Sample],
    fitted: &auc_learner::Ensemble,
) -> anyhow::Result<(f64, f64, f64, f64)> {
    use auc_learner::synthetic::{DURATION, truth};
    use std::time::Instant;
    let grid = auc_learner::synthetic::grid();
    let knots = reference_knots();
    let iterations = fitted.best().config().update_iterations;
    let first = auc_learner::node::INTERACTIVE_PART.min(iterations);
    let copy = || -> anyhow::Result<auc_learner::Ensemble> {
        let mut members = Vec::new();
        for member in fitted.members() {
            let mut model = auc_learner::Gplvm::new(space, samples, member.config().clone())?;
            model.set_params(&member.params()?)?;
            members.push(model);
        }
        Ok(auc_learner::Ensemble::from_members(members)?)
    };
    let (mut latencies, mut firsts, mut per_iteration, mut on_grid) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for k in 0..5 {
        let t = DURATION * (k as f64 + 0.5) / 5.0;
        let item = auc_learner::Sample::new(t, [(1, truth(t)[1])].into_iter().collect());
        let mut model = copy()?;
        let started = Instant::now();
        model.add_samples(std::slice::from_ref(&item))?;
        let added = Instant::now();
        model.fit(iterations)?;
        let trained = Instant::now();
        let _ = model.predict(&knots)?;
        latencies.push(started.elapsed().as_secs_f64() * 1e3);
        per_iteration.push((trained - added).as_secs_f64() * 1e3 / iterations.max(1) as f64);
        let predicting = Instant::now();
        let _ = model.predict(&grid)?;
        on_grid.push(predicting.elapsed().as_secs_f64() * 1e3);
        let mut model = copy()?;
        let started = Instant::now();
        model.add_samples(&[item])?;
        model.fit_part(iterations, 0..first)?;
        let _ = model.predict(&knots)?;
        firsts.push(started.elapsed().as_secs_f64() * 1e3);
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Ok((
        median(latencies),
        median(firsts),
        median(per_iteration),
        median(on_grid),
    ))
}

/// From a first item to the reference (the prediction at its knots, ms): the full fit of
/// `config`, and the interactive learner's interim model (one start,
/// [`auc_learner::INTERIM_ITERATIONS`] iterations).
fn first_item_ms(
    space: &auc_learner::PdpSpace,
    first: &[auc_learner::Sample],
    config: &GplvmConfig,
) -> anyhow::Result<[f64; 2]> {
    let knots = reference_knots();
    let interim = config.interim();
    let mut out = [0.0; 2];
    for (ms, config) in out.iter_mut().zip([config, &interim]) {
        let started = std::time::Instant::now();
        let model = auc_learner::Ensemble::fit_new(space, first, config, None)?;
        let _ = model.predict(&knots)?;
        *ms = started.elapsed().as_secs_f64() * 1e3;
    }
    Ok(out)
}

/// Prints one `N`'s table.
fn write_learner_row(row: &LearnerRow, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let icm = row.methods[ICM_ROW].mean_trajectory_rmse();
    let icm_hidden = row.methods[ICM_ROW].mean_hidden_rmse();
    writeln!(
        out,
        "\n{} task, N = {}, seeds {}–{} | trajectory RMSE (× ICM) | hidden RMSE (× ICM) | coverage: trajectory (PDP 0–3) | hidden | fit ms",
        row.generator.name(),
        row.samples,
        row.seeds[0],
        row.seeds[row.seeds.len() - 1]
    )?;
    for m in &row.methods {
        let coverage = m.trajectory_coverage;
        writeln!(
            out,
            "  {:24} {:.4} ({:.3}) | {:.4} ({:.3}) | {:.3} ({:.2} {:.2} {:.2} {:.2}) | {:.3} | {:.0}",
            m.method,
            m.mean_trajectory_rmse(),
            m.mean_trajectory_rmse() / icm,
            m.mean_hidden_rmse(),
            m.mean_hidden_rmse() / icm_hidden,
            coverage.iter().sum::<f64>() / 4.0,
            coverage[0],
            coverage[1],
            coverage[2],
            coverage[3],
            m.hidden_coverage,
            m.fit_ms
        )?;
    }
    for (k, m) in row.methods.iter().take(GPLVMS).enumerate() {
        let name = &m.method;
        let wins = m
            .trajectory_rmse
            .iter()
            .zip(&row.methods[ICM_ROW].trajectory_rmse)
            .filter(|(a, b)| a < b)
            .count();
        writeln!(
            out,
            "  {name}: below ICM's trajectory RMSE on {wins} of {} seeds, {:.2} starts kept, {:.3} ms per SVI iteration, new item -> reference {:.1} ms ({:.2} × the target), interactive first reference {:.1} ms ({:.2} ×), the 601-point grid {:.1} ms",
            row.seeds.len(),
            row.members[k],
            row.ms_per_iteration[k],
            row.update_ms[k],
            row.update_ms[k] / UPDATE_TARGET_MS,
            row.first_ms[k],
            row.first_ms[k] / UPDATE_TARGET_MS,
            row.grid_prediction_ms[k]
        )?;
    }
    let [full, interim] = row.first_item_ms;
    writeln!(
        out,
        "  a first item: the full fit {full:.0} ms; the interactive learner's interim answer {interim:.1} ms ({:.2} × the target)",
        interim / UPDATE_TARGET_MS
    )?;
    Ok(())
}

/// `auc bench sac`: the agent's update rate on random transitions of `obs` observations and
/// `act` actions, over `updates` updates after 20 of warm-up.
///
/// # Errors
/// A failed update.
pub fn sac(
    config: &SacConfig,
    (obs, act): (usize, usize),
    updates: usize,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    use auc_controller::sac::Sac;
    use std::time::Instant;

    let settings = SacConfig {
        buffer_capacity: 20_000,
        learning_starts: 0,
        ..config.clone()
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
