//! Synthetic partial feedback from a known correlated ground truth, for tests and benchmarks:
//! two smooth latent processes mixed nonlinearly into four PDPs, each PDP named by the user
//! with its own probability.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use crate::feedback::Sample;
use crate::model::Prediction;
use crate::space::PdpSpace;

/// Episode length of the synthetic task (s).
pub const DURATION: f64 = 60.0;

/// The times a synthetic model is scored at: 601 points over the episode, 0.1 s apart.
pub fn grid() -> Vec<f64> {
    (0..=600).map(|i| DURATION * i as f64 / 600.0).collect()
}

/// How often the user names each PDP: some often, one rarely.
pub const NAMED: [f64; 4] = [0.8, 0.6, 0.4, 0.2];

/// Standard deviation of the noise on the targets users give.
pub const TARGET_NOISE: f64 = 0.02;

/// The two ground-truth latent processes `(h1, h2)` at time `t` (s).
pub fn latents(t: f64) -> [f64; 2] {
    let tau = t / DURATION;
    [
        (2.0 * std::f64::consts::PI * 2.0 * tau).sin(),
        (2.0 * std::f64::consts::PI * 1.3 * tau + 0.5).cos(),
    ]
}

/// The ground-truth PDPs at time `t` (s): the latent processes mixed nonlinearly.
pub fn truth(t: f64) -> [f64; 4] {
    let [h1, h2] = latents(t);
    [
        h1 + 0.3 * h2,
        (1.5 * h2).tanh(),
        h1 * h2 + 0.5 * h1,
        0.8 * h1 - 0.6 * h2 * h2,
    ]
}

/// The synthetic task's PDP space (unbounded, four PDPs).
pub fn space() -> PdpSpace {
    PdpSpace::unbounded(4, DURATION)
}

/// A set of synthetic feedback and what it left out.
#[derive(Debug, Clone, Serialize)]
pub struct Synthetic {
    /// The samples (random times, named PDPs with noisy targets).
    pub samples: Vec<Sample>,
    /// The (sample, PDP) pairs the user did not name.
    pub hidden: Vec<(usize, usize)>,
}

impl Synthetic {
    /// `n` samples at uniformly random times; every sample names at least one PDP.
    pub fn generate(seed: u64, n: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut samples = Vec::with_capacity(n);
        let mut hidden = Vec::new();
        for i in 0..n {
            let t = rng.random_range(0.0..DURATION);
            let p = truth(t);
            let mut targets = BTreeMap::new();
            for (d, probability) in NAMED.iter().enumerate() {
                if rng.random::<f64>() < *probability {
                    let noise: f64 = rng.sample(StandardNormal);
                    targets.insert(d, p[d] + TARGET_NOISE * noise);
                }
            }
            if targets.is_empty() {
                targets.insert(0, p[0]);
            }
            hidden.extend((0..4).filter(|d| !targets.contains_key(d)).map(|d| (i, d)));
            samples.push(Sample::new(t, targets));
        }
        Self { samples, hidden }
    }

    /// Root-mean-square error of predicted means (`[sample][PDP]`) on the hidden entries.
    pub fn hidden_rmse(&self, mean: &[Vec<f64>]) -> f64 {
        let se: f64 = self
            .hidden
            .iter()
            .map(|&(i, d)| (mean[i][d] - truth(self.samples[i].t)[d]).powi(2))
            .sum();
        (se / self.hidden.len().max(1) as f64).sqrt()
    }

    /// Root-mean-square error of a predicted trajectory (`[time][PDP]` at `times`) against the
    /// ground truth, over every PDP.
    pub fn trajectory_rmse(times: &[f64], mean: &[Vec<f64>]) -> f64 {
        let se: f64 = times
            .iter()
            .zip(mean)
            .map(|(&t, m)| {
                truth(t)
                    .iter()
                    .zip(m)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
            })
            .sum();
        (se / (4 * times.len()).max(1) as f64).sqrt()
    }

    /// The fraction of hidden entries whose ground truth lies inside the prediction's 95 % band
    /// (mean ± 1.96 σ; `prediction` at the sample times).
    pub fn hidden_coverage(&self, prediction: &Prediction) -> f64 {
        let inside = self
            .hidden
            .iter()
            .filter(|&&(i, d)| {
                inside_band(
                    prediction.mean[i][d],
                    prediction.var[i][d],
                    truth(self.samples[i].t)[d],
                )
            })
            .count();
        inside as f64 / self.hidden.len().max(1) as f64
    }

    /// Per PDP, the fraction of `times` at which the ground truth lies inside the prediction's
    /// 95 % band (mean ± 1.96 σ; `prediction` at `times`).
    pub fn trajectory_coverage(times: &[f64], prediction: &Prediction) -> [f64; 4] {
        let mut inside = [0usize; 4];
        for (i, &t) in times.iter().enumerate() {
            for (d, truth) in truth(t).into_iter().enumerate() {
                if inside_band(prediction.mean[i][d], prediction.var[i][d], truth) {
                    inside[d] += 1;
                }
            }
        }
        inside.map(|k| k as f64 / times.len().max(1) as f64)
    }
}

/// Whether `truth` lies within 1.96 standard deviations of `mean`.
fn inside_band(mean: f64, var: f64, truth: f64) -> bool {
    (mean - truth).abs() <= 1.96 * var.max(0.0).sqrt()
}
