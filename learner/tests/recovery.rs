//! Recovering the PDPs a user left out, on synthetic feedback from a known correlated ground
//! truth (two smooth latent processes mixed nonlinearly into four PDPs, each named with its own
//! probability, one rarely; 40 samples): the GPLVM against independent per-PDP GP regression on
//! time, on the same data.

#![allow(clippy::unwrap_used)]

use auc_learner::independent::IndependentGps;
use auc_learner::synthetic::{Synthetic, space};
use auc_learner::{Ensemble, Gplvm, GplvmConfig};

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

/// The 601-point grid over the episode the trajectory RMSE is taken on.
fn grid() -> Vec<f64> {
    auc_learner::synthetic::grid()
}

/// Our ICM's trajectory RMSE on seeds 0–2 at `N = 40`, fitted once for the tests that compare
/// with it (they run side by side; the second waits for the first's fits).
fn icm() -> &'static [f64] {
    use auc_learner::icm::{Icm, IcmConfig};
    static ICM: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();
    ICM.get_or_init(|| {
        let grid = grid();
        (0..3)
            .map(|seed| {
                let data = Synthetic::generate(seed, 40);
                let icm = Icm::fit(&space(), &data.samples, &IcmConfig::default()).unwrap();
                Synthetic::trajectory_rmse(&grid, &icm.predict(&grid).unwrap().mean)
            })
            .collect()
    })
}

/// Trajectory RMSE on seeds 0–2 at `N = 40`: the GPLVM with `config` (its starts as an
/// [`Ensemble`]), and our ICM.
fn against_icm(config: &GplvmConfig) -> (Vec<f64>, Vec<f64>) {
    let grid = grid();
    let ours = (0..3)
        .map(|seed| {
            let data = Synthetic::generate(seed, 40);
            let config = GplvmConfig {
                seed,
                ..config.clone()
            };
            let sut = Ensemble::fit_new(&space(), &data.samples, &config, None).unwrap();
            Synthetic::trajectory_rmse(&grid, &sut.predict(&grid).unwrap().mean)
        })
        .collect();
    (ours, icm().to_vec())
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Synthetic samples are independent observations: none supersedes another.
fn synthetic_config() -> GplvmConfig {
    GplvmConfig {
        supersede_window: 0.0,
        ..GplvmConfig::default()
    }
}

#[test]
fn the_gplvm_started_from_icm_keeps_what_icm_knows() {
    // Started from the fitted ICM, training must not lose it: without the private parts, or
    // with the default step size, it ends 1.3–2× ICM's error on these seeds. With the default
    // 3000 iterations it ends about 1.06× ICM's (the ELBO's optimum lies a little away from
    // ICM; at 1500 under 1.03×): within a tenth of ICM is what this start promises.
    let (ours, icm) = against_icm(&synthetic_config().icm_started());
    println!("trajectory RMSE: GPLVM started from ICM {ours:?} vs ICM {icm:?}");
    assert!(
        mean(&ours) < 1.1 * mean(&icm),
        "trajectory RMSE: GPLVM started from ICM {ours:?} vs ICM {icm:?}"
    );
}

/// The learner issue's check: on seeds the bench does not use, the default GPLVM (a kernel per
/// PDP, three starts, the mixture of those within 3 nats of the best ELBO) predicts the
/// trajectory better than ICM, by the goal of 0.8× (0.133 against 0.194 mean RMSE on
/// seeds 0–2, 0.68×; with one kernel for all PDPs, the default until 2026-12-18, 0.180: 0.93×).
#[test]
fn the_gplvm_beats_icm_on_sparse_feedback() {
    let (ours, icm) = against_icm(&synthetic_config());
    println!("trajectory RMSE: GPLVM {ours:?} vs ICM {icm:?}");
    assert!(
        mean(&ours) < 0.8 * mean(&icm),
        "trajectory RMSE: GPLVM {ours:?} vs ICM {icm:?}"
    );
}
