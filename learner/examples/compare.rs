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
//! the bench's) and each variant the trajectory RMSE (and its ratio to ICM's), the RMSE per PDP,
//! the mean error per PDP (a constant offset), the 95 % band's coverage per PDP; for the GPLVM
//! the full-batch ELBO averaged over 16 draws of `ε`, for an ICM how much of each ground-truth
//! latent process an affine map of its latent functions explains (R²); at the end the means
//! over the seeds.

use std::error::Error;

use auc_learner::icm::{Icm, IcmConfig};
use auc_learner::synthetic::{DURATION, Synthetic, space, truth};
use auc_learner::{Gplvm, GplvmConfig, Prediction};
use rand::SeedableRng;
use rand_distr::Distribution;

/// One model to compare with ICM.
enum Variant {
    /// The GPLVM with these settings.
    Gplvm(GplvmConfig),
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
fn line(name: &str, grid: &[f64], prediction: &Prediction, icm: f64) -> (f64, String) {
    let rmse = Synthetic::trajectory_rmse(grid, &prediction.mean);
    let (per, offset) = per_pdp(grid, prediction);
    let coverage = Synthetic::trajectory_coverage(grid, prediction);
    let text = format!(
        "  {name:24} {rmse:.4} ({:.3}) per PDP {per:.3?} offset {offset:.3?} coverage {coverage:.2?}",
        rmse / icm
    );
    (rmse, text)
}

/// How much of each ground-truth latent process (`h1`, `h2` of `learner/src/synthetic.rs`) an
/// affine map of the latent means `x` (row-major `[T, q]` at scaled times `tau`) explains: R²
/// of the least-squares fit.
fn affine_fit(x: &[f64], q: usize, tau: &[f64]) -> [f64; 2] {
    use std::f64::consts::PI;
    let t = tau.len();
    let design =
        nalgebra::DMatrix::from_fn(t, q + 1, |r, c| if c == 0 { 1.0 } else { x[r * q + c - 1] });
    let truth = [
        tau.iter()
            .map(|u| (2.0 * PI * 2.0 * u).sin())
            .collect::<Vec<f64>>(),
        tau.iter()
            .map(|u| (2.0 * PI * 1.3 * u + 0.5).cos())
            .collect(),
    ];
    truth.map(|h| {
        let y = nalgebra::DVector::from_column_slice(&h);
        let normal = design.transpose() * &design;
        let Some(solution) = normal
            .cholesky()
            .map(|c| c.solve(&(design.transpose() * &y)))
        else {
            return 0.0;
        };
        let residual = &y - &design * solution;
        let mean = y.mean();
        let total: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
        1.0 - residual.norm_squared() / total
    })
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
            Variant::Gplvm(serde_json::from_str(&text).map_err(|e| format!("{path}: {e}"))?)
        };
        variants.push((arg.clone(), variant));
    }
    let grid: Vec<f64> = (0..=600).map(|i| DURATION * i as f64 / 600.0).collect();
    let space = space();
    let mut sums = vec![0.0; variants.len() + 1];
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
        let fitted = Icm::fit(&space, &data.samples, &IcmConfig::default())?;
        let icm = fitted.predict(&grid)?;
        let icm_rmse = Synthetic::trajectory_rmse(&grid, &icm.mean);
        let (rmse, text) = line("ICM", &grid, &icm, icm_rmse);
        sums[0] += rmse;
        let scaled: Vec<f64> = grid.iter().map(|t| t / DURATION).collect();
        let r2 = affine_fit(&fitted.latent_means(&scaled), 2, &scaled);
        println!(
            "{text} latents → (h1, h2) R² {r2:.3?} log ML {:.1}",
            fitted.log_marginal_likelihood()
        );
        for (k, (name, variant)) in variants.iter().enumerate() {
            let settings = match variant {
                Variant::Icm(settings) => {
                    let fitted = Icm::fit(&space, &data.samples, settings)?;
                    let (rmse, text) = line(name, &grid, &fitted.predict(&grid)?, icm_rmse);
                    sums[k + 1] += rmse;
                    let r2 = affine_fit(&fitted.latent_means(&scaled), settings.rank, &scaled);
                    println!(
                        "{text} latents → (h1, h2) R² {r2:.3?} log ML {:.1}",
                        fitted.log_marginal_likelihood()
                    );
                    continue;
                }
                Variant::Gplvm(settings) => settings,
            };
            let settings = GplvmConfig {
                seed,
                supersede_window: 0.0,
                ..settings.clone()
            };
            let mut model = Gplvm::new(&space, &data.samples, settings.clone())?;
            model.fit(settings.initial_iterations)?;
            let all: Vec<usize> = (0..model.len()).collect();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
            let mut elbo = 0.0;
            for _ in 0..16 {
                let eps: Vec<f64> = (0..all.len() * settings.latent_dims * settings.latent_samples)
                    .map(|_| rand_distr::StandardNormal.sample(&mut rng))
                    .collect();
                elbo += model.elbo_terms(&all, &eps)?.elbo / 16.0;
            }
            let (rmse, text) = line(name, &grid, &model.predict(&grid)?, icm_rmse);
            sums[k + 1] += rmse;
            println!("{text} ELBO {elbo:.1}");
        }
    }
    println!(
        "means over seeds {first}–{}: ICM {:.4}",
        first + seeds - 1,
        sums[0] / seeds as f64
    );
    for (k, (name, _)) in variants.iter().enumerate() {
        println!(
            "  {name}: {:.4} ({:.3} × ICM)",
            sums[k + 1] / seeds as f64,
            sums[k + 1] / sums[0]
        );
    }
    Ok(())
}
