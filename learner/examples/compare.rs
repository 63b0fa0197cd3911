//! Per seed and per PDP, how GPLVM settings compare with our ICM on the synthetic task — the
//! detail behind `auc bench learner`'s means, for trying out settings:
//!
//! ```sh
//! echo '{"initialisation": "icm", "linear_mean": true}' > a.json
//! cargo run --release -p auc-learner --example compare -- 40 10 100 a.json [b.json ...]
//! ```
//!
//! Arguments: samples `N`, seeds, first seed, then one JSON file of `[learner]` settings per
//! variant (keys as in `auc config`; unnamed ones keep their defaults; `supersede_window` is
//! always 0, as in the bench), or `icm:FILE` for a multitask GP with `IcmConfig` settings
//! (`{"rank": 3}`). For each seed it prints how often each PDP was named, then for ICM (rank 2,
//! the bench's) and each variant the trajectory RMSE (and its ratio to ICM's), the hidden RMSE,
//! the RMSE per PDP, the mean error per PDP (a constant offset), the 95 % band's coverage per
//! PDP; for the GPLVM (fitted as an [`Ensemble`] of its starts) the best start's full-batch ELBO
//! averaged over 16 draws of `ε` and, when it keeps several, each kept start's figures; for an
//! ICM how much of each ground-truth latent process an affine map of its latent functions
//! explains (R²); at the end the means over the seeds. `{"restarts": []}` is one start.

use std::error::Error;

use auc_learner::icm::{Icm, IcmConfig};
use auc_learner::synthetic::{DURATION, Synthetic, latents, space, truth};
use auc_learner::{Ensemble, GplvmConfig, Prediction};

/// One model to compare with ICM.
enum Variant {
    /// The GPLVM with these settings.
    Gplvm(Box<GplvmConfig>),
    /// A multitask GP with these settings.
    Icm(IcmConfig),
}

/// RMSE and mean error of each PDP on the grid.
fn per_pdp(grid: &[f64], prediction: &Prediction) -> ([f64; 4], [f64; 4]) {
    let (mut squared, mut offset) = ([0.0; 4], [0.0; 4]);
    for (row, &t) in prediction.mean.iter().zip(grid) {
        for (d, truth) in truth(t).iter().enumerate() {
            squared[d] += (row[d] - truth).powi(2);
            offset[d] += row[d] - truth;
        }
    }
    let n = grid.len() as f64;
    (squared.map(|s| (s / n).sqrt()), offset.map(|o| o / n))
}

/// One line of figures for a fitted model.
fn line(name: &str, grid: &[f64], prediction: &Prediction, icm: f64, hidden: f64) -> (f64, String) {
    let rmse = Synthetic::trajectory_rmse(grid, &prediction.mean);
    let (per, offset) = per_pdp(grid, prediction);
    let coverage = Synthetic::trajectory_coverage(grid, prediction);
    let text = format!(
        "  {name:24} {rmse:.4} ({:.3}) hidden {hidden:.4} per PDP {per:.3?} offset {offset:.3?} coverage {coverage:.2?}",
        rmse / icm
    );
    (rmse, text)
}

/// How much of each ground-truth latent process ([`latents`]) an affine map of the latent
/// means `x` (row-major `[T, q]` at `times`, s) explains: R² of the least-squares fit.
fn affine_fit(x: &[f64], q: usize, times: &[f64]) -> [f64; 2] {
    let design = nalgebra::DMatrix::from_fn(times.len(), q + 1, |r, c| {
        if c == 0 { 1.0 } else { x[r * q + c - 1] }
    });
    let Some(normal) = (design.transpose() * &design).cholesky() else {
        return [0.0; 2];
    };
    [0, 1].map(|k| {
        let y = nalgebra::DVector::from_iterator(times.len(), times.iter().map(|&t| latents(t)[k]));
        let residual = &y - &design * normal.solve(&(design.transpose() * &y));
        let mean = y.mean();
        let total: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
        1.0 - residual.norm_squared() / total
    })
}

/// Fits an ICM and prints its line with its latents' R² and log marginal likelihood; its
/// trajectory and hidden RMSE.
fn icm_line(
    name: &str,
    settings: &IcmConfig,
    data: &Synthetic,
    grid: &[f64],
    reference: Option<f64>,
) -> Result<(f64, f64), Box<dyn Error>> {
    let fitted = Icm::fit(&space(), &data.samples, settings)?;
    let prediction = fitted.predict(grid)?;
    let reference = reference.unwrap_or_else(|| Synthetic::trajectory_rmse(grid, &prediction.mean));
    let times: Vec<f64> = data.samples.iter().map(|s| s.t).collect();
    let hidden = data.hidden_rmse(&fitted.predict(&times)?.mean);
    let (rmse, text) = line(name, grid, &prediction, reference, hidden);
    let scaled: Vec<f64> = grid.iter().map(|t| t / DURATION).collect();
    let r2 = affine_fit(&fitted.latent_means(&scaled), settings.rank, grid);
    println!(
        "{text} latents → (h1, h2) R² {r2:.3?} log ML {:.1}",
        fitted.log_marginal_likelihood()
    );
    Ok((rmse, hidden))
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        return Err("usage: compare N SEEDS FIRST_SEED SETTINGS.json [SETTINGS.json ...]".into());
    }
    let n: usize = args[0].parse()?;
    let seeds: u64 = args[1].parse()?;
    let first: u64 = args[2].parse()?;
    let mut variants = Vec::new();
    for arg in &args[3..] {
        let (path, icm) = match arg.strip_prefix("icm:") {
            Some(path) => (path, true),
            None => (arg.as_str(), false),
        };
        let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
        let variant = if icm {
            Variant::Icm(serde_json::from_str(&text).map_err(|e| format!("{path}: {e}"))?)
        } else {
            Variant::Gplvm(Box::new(
                serde_json::from_str(&text).map_err(|e| format!("{path}: {e}"))?,
            ))
        };
        variants.push((arg.clone(), variant));
    }
    let grid = auc_learner::synthetic::grid();
    let space = space();
    let mut sums = vec![0.0; variants.len() + 1];
    let mut hidden_sums = vec![0.0; variants.len() + 1];
    for seed in first..first + seeds {
        let data = Synthetic::generate(seed, n);
        let named: Vec<usize> = (0..4)
            .map(|d| {
                data.samples
                    .iter()
                    .filter(|s| s.targets.contains_key(&d))
                    .count()
            })
            .collect();
        println!("seed {seed}: each PDP named {named:?} times");
        let times: Vec<f64> = data.samples.iter().map(|s| s.t).collect();
        let (icm_rmse, icm_hidden) = icm_line("ICM", &IcmConfig::default(), &data, &grid, None)?;
        sums[0] += icm_rmse;
        hidden_sums[0] += icm_hidden;
        for (k, (name, variant)) in variants.iter().enumerate() {
            let settings = match variant {
                Variant::Icm(settings) => {
                    let (rmse, hidden) = icm_line(name, settings, &data, &grid, Some(icm_rmse))?;
                    sums[k + 1] += rmse;
                    hidden_sums[k + 1] += hidden;
                    continue;
                }
                Variant::Gplvm(settings) => settings,
            };
            let settings = GplvmConfig {
                seed,
                supersede_window: 0.0,
                ..settings.as_ref().clone()
            };
            let model = Ensemble::fit_new(&space, &data.samples, &settings, None)?;
            let hidden = data.hidden_rmse(&model.predict(&times)?.mean);
            let (rmse, text) = line(name, &grid, &model.predict(&grid)?, icm_rmse, hidden);
            sums[k + 1] += rmse;
            hidden_sums[k + 1] += hidden;
            println!("{text} ELBO {:.1}", model.scores()[0]);
            if model.members().len() > 1 {
                for (member, score) in model.members().iter().zip(model.scores()) {
                    let p = member.predict(&grid)?;
                    let rmse = Synthetic::trajectory_rmse(&grid, &p.mean);
                    println!(
                        "    kept start ℓ_t {}: {rmse:.4} ({:.3}) ELBO {score:.1}",
                        member.config().time_lengthscale,
                        rmse / icm_rmse
                    );
                }
            }
        }
    }
    println!(
        "means over seeds {first}–{}: ICM {:.4}, hidden {:.4}",
        first + seeds - 1,
        sums[0] / seeds as f64,
        hidden_sums[0] / seeds as f64
    );
    for (k, (name, _)) in variants.iter().enumerate() {
        println!(
            "  {name}: {:.4} ({:.3} × ICM), hidden {:.4} ({:.3} × ICM)",
            sums[k + 1] / seeds as f64,
            sums[k + 1] / sums[0],
            hidden_sums[k + 1] / seeds as f64,
            hidden_sums[k + 1] / hidden_sums[0]
        );
    }
    Ok(())
}
