//! Recovering the PDPs a user left out, on synthetic feedback from a known correlated ground
//! truth (two smooth latent processes mixed nonlinearly into four PDPs, each named with its own
//! probability, one rarely; 40 samples): the GPLVM against independent per-PDP GP regression on
//! time, on the same data.

#![allow(clippy::unwrap_used)]

use auc_learner::independent::IndependentGps;
use auc_learner::synthetic::{Synthetic, space};
use auc_learner::{Gplvm, GplvmConfig};

#[test]
fn the_gplvm_recovers_hidden_pdps_clearly_better_than_independent_gps_on_time() {
    let space = space();
    let mut ours = Vec::new();
    let mut theirs = Vec::new();
    for seed in 0..3 {
        let data = Synthetic::generate(seed, 40);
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
        ours.push(data.hidden_rmse(&sut.predict(&times).unwrap().mean));
        let baseline = IndependentGps::fit(&space, &data.samples, 300).unwrap();
        theirs.push(data.hidden_rmse(&baseline.predict(&times).unwrap().mean));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&ours) < 0.75 * mean(&theirs),
        "hidden-PDP RMSE: GPLVM {ours:?} vs independent GPs {theirs:?}"
    );
}
