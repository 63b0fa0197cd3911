//! Temporary evaluation harness over seeds.
#![allow(clippy::unwrap_used, missing_docs)]
use auc_learner::baseline::IndependentGps;
use auc_learner::synthetic::{Synthetic, space};
use auc_learner::{Gplvm, GplvmConfig};
fn env(name: &str, default: f64) -> f64 { std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default) }
fn main() {
    let n = env("N", 40.0) as usize;
    let seeds = env("SEEDS", 6.0) as u64;
    let cfg = GplvmConfig {
        linear_mean: env("LIN", 1.0) > 0.5, learning_rate: env("LR", 0.05), latent_white_noise: env("WN", 1e-4),
        initial_iterations: env("IT", 1500.0) as usize, noise: env("NOISE", 0.01), latent_samples: env("J", 1.0) as usize,
        inducing: env("M", 32.0) as usize, signal_variance: env("SV", 1.0), ..GplvmConfig::default() };
    let (mut a, mut b) = (0.0, 0.0);
    for seed in 0..seeds {
        let data = Synthetic::generate(seed, n);
        let times: Vec<f64> = data.samples.iter().map(|s| s.t).collect();
        let mut m = Gplvm::new(&space(), &data.samples, GplvmConfig { seed, ..cfg.clone() }).unwrap();
        m.fit(cfg.initial_iterations).unwrap();
        let ours = data.hidden_rmse(&m.predict(&times).unwrap().mean);
        let base = if env("BASE", 1.0) > 0.5 { data.hidden_rmse(&IndependentGps::fit(&space(), &data.samples, 300).unwrap().predict(&times).unwrap().mean) } else { 0.0 };
        a += ours; b += base;
        eprint!("{ours:.3}/{base:.3} ");
    }
    eprintln!("\nMEAN ours {:.4} independent {:.4}", a / seeds as f64, b / seeds as f64);
}
