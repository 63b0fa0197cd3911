//! Our multitask GP (ICM) against GPyTorch's on the same synthetic partial feedback.

#![allow(clippy::unwrap_used)]

use auc_learner::icm::{Icm, IcmConfig};
use auc_learner::synthetic::{Synthetic, space};

/// GPyTorch 1.15.2's ICM (`scripts/bench_gplvm.py`: exact GP, RBF on time × rank-2
/// IndexKernel, one Gaussian noise, constant mean, 300 Adam steps at 0.05) on seeds 0–2 at
/// N = 40: trajectory RMSE against the ground truth on the 601-point grid. Recorded from
/// `auc bench learner --samples 40 --seeds 3 --first-seed 0 --out D` and the script on `D`.
const GPYTORCH_TRAJECTORY_RMSE: [f64; 3] = [0.2507, 0.3096, 0.0864];

#[test]
fn icm_with_one_noise_matches_gpytorch_where_both_reach_the_same_optimum() {
    let grid = auc_learner::synthetic::grid();
    let config = IcmConfig {
        noise_per_pdp: false,
        ..IcmConfig::default()
    };
    let ours: Vec<f64> = (0..3)
        .map(|seed| {
            let data = Synthetic::generate(seed, 40);
            let icm = Icm::fit(&space(), &data.samples, &config).unwrap();
            Synthetic::trajectory_rmse(&grid, &icm.predict(&grid).unwrap().mean)
        })
        .collect();
    for seed in [0, 2] {
        let ratio = ours[seed] / GPYTORCH_TRAJECTORY_RMSE[seed];
        assert!(
            (ratio - 1.0).abs() < 0.03,
            "seed {seed}: ours {} vs GPyTorch {}",
            ours[seed],
            GPYTORCH_TRAJECTORY_RMSE[seed]
        );
    }
    // On seed 1 GPyTorch's Adam (from its random IndexKernel start) stops at another optimum,
    // 1.37× our error; ours must not be the worse one.
    assert!(
        ours[1] < GPYTORCH_TRAJECTORY_RMSE[1],
        "seed 1: ours {} vs GPyTorch {}",
        ours[1],
        GPYTORCH_TRAJECTORY_RMSE[1]
    );
}
