//! Recovering the PDPs a user left out, on synthetic feedback from a known correlated ground
//! truth: the GPLVM against independent per-PDP GP regression on time, on the same data.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use auc_learner::baseline::IndependentGps;
use auc_learner::{Gplvm, GplvmConfig, PdpSpace, Sample};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

const DURATION: f64 = 60.0;

/// Two smooth latent processes mixed nonlinearly into four PDPs.
fn truth(t: f64) -> [f64; 4] {
    let tau = t / DURATION;
    let h1 = (2.0 * std::f64::consts::PI * 2.0 * tau).sin();
    let h2 = (2.0 * std::f64::consts::PI * 1.3 * tau + 0.5).cos();
    [
        h1 + 0.3 * h2,
        (1.5 * h2).tanh(),
        h1 * h2 + 0.5 * h1,
        0.8 * h1 - 0.6 * h2 * h2,
    ]
}

/// How often the user names each PDP: some often, one rarely.
const NAMED: [f64; 4] = [0.8, 0.6, 0.4, 0.2];

struct Feedback {
    samples: Vec<Sample>,
    hidden: Vec<(usize, usize)>,
}

fn feedback(seed: u64, n: usize) -> Feedback {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut samples = Vec::new();
    let mut hidden = Vec::new();
    for i in 0..n {
        let t = rng.random_range(0.0..DURATION);
        let p = truth(t);
        let mut targets = BTreeMap::new();
        for d in 0..4 {
            if rng.random::<f64>() < NAMED[d] {
                let noise: f64 = rng.sample(StandardNormal);
                targets.insert(d, p[d] + 0.02 * noise);
            }
        }
        if targets.is_empty() {
            targets.insert(0, p[0]);
        }
        for d in 0..4 {
            if !targets.contains_key(&d) {
                hidden.push((i, d));
            }
        }
        samples.push(Sample { t, targets });
    }
    Feedback { samples, hidden }
}

fn hidden_rmse(feedback: &Feedback, mean: &[Vec<f64>]) -> f64 {
    let se: f64 = feedback
        .hidden
        .iter()
        .map(|&(i, d)| (mean[i][d] - truth(feedback.samples[i].t)[d]).powi(2))
        .sum();
    (se / feedback.hidden.len() as f64).sqrt()
}

#[test]
fn the_gplvm_recovers_hidden_pdps_clearly_better_than_independent_gps_on_time() {
    let space = PdpSpace::unbounded(4, DURATION);
    let mut ours = Vec::new();
    let mut theirs = Vec::new();
    for seed in 0..3 {
        let data = feedback(seed, 40);
        let times: Vec<f64> = data.samples.iter().map(|s| s.t).collect();
        let mut sut = Gplvm::new(
            &space,
            &data.samples,
            GplvmConfig {
                seed,
                ..GplvmConfig::default()
            },
        )
        .unwrap();
        sut.fit(sut.config().initial_iterations).unwrap();
        let prediction = sut.predict(&times).unwrap();
        let baseline = IndependentGps::fit(&space, &data.samples, 300).unwrap();
        let reference = baseline.predict(&times).unwrap();
        ours.push(hidden_rmse(&data, &prediction.mean));
        theirs.push(hidden_rmse(&data, &reference.mean));
        eprintln!(
            "seed {seed}: GPLVM {:.4}  independent GPs {:.4}  (ℓ_t = {:.2} s)",
            ours[seed as usize],
            theirs[seed as usize],
            sut.time_lengthscale().unwrap()
        );
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&ours) < 0.75 * mean(&theirs),
        "GPLVM {ours:?} vs independent GPs {theirs:?}"
    );
}
