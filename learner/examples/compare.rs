//! Development harness: ICM, the GPLVM and independent GPs on synthetic feedback, by seed.
#![allow(clippy::unwrap_used, missing_docs)]
use auc_learner::icm::{Icm, IcmConfig};
use auc_learner::independent::IndependentGps;
use auc_learner::synthetic::{DURATION, Synthetic, space};
use auc_learner::{Gplvm, GplvmConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(40, |s| s.parse().unwrap());
    let seeds: u64 = args.get(2).map_or(10, |s| s.parse().unwrap());
    let variant = args.get(3).cloned().unwrap_or_default();
    let grid: Vec<f64> = (0..=600).map(|i| DURATION * i as f64 / 600.0).collect();
    let mut sums = [0.0; 6];
    let first: u64 = std::env::var("FIRST").map_or(100, |s| s.parse().unwrap());
    for seed in first..first + seeds {
        let data = Synthetic::generate(seed, n);
        let times: Vec<f64> = data.samples.iter().map(|s| s.t).collect();
        let started = std::time::Instant::now();
        let wp: f64 = variant
            .split(',')
            .find_map(|p| p.strip_prefix("wp="))
            .map_or(0.0, |v| v.parse().unwrap());
        let icm = Icm::fit(
            &space(),
            &data.samples,
            &IcmConfig {
                mixing_prior_variance: wp,
                noise_per_pdp: !variant.contains("sharednoise"),
                ..IcmConfig::default()
            },
        )
        .unwrap();
        let icm_ms = started.elapsed().as_secs_f64() * 1e3;
        let icm_h = data.hidden_rmse(&icm.predict(&times).unwrap().mean);
        let icm_t = Synthetic::trajectory_rmse(&grid, &icm.predict(&grid).unwrap().mean);
        if variant.contains("shared") {
            let scaled: Vec<f64> = grid.iter().map(|t| t / DURATION).collect();
            let u = icm.latent_means(&scaled);
            let p = icm.params();
            let st = icm.standardizer();
            let mean: Vec<Vec<f64>> = (0..grid.len())
                .map(|i| {
                    (0..4)
                        .map(|d| st.inverse(d, (0..2).map(|r| p.w[d * 2 + r] * u[i * 2 + r]).sum()))
                        .collect()
                })
                .collect();
            let v = icm.private_means(&scaled);
            let full: Vec<Vec<f64>> = (0..grid.len())
                .map(|i| {
                    (0..4)
                        .map(|d| {
                            st.inverse(
                                d,
                                (0..2).map(|r| p.w[d * 2 + r] * u[i * 2 + r]).sum::<f64>()
                                    + p.kappa[d].sqrt() * v[i * 4 + d],
                            )
                        })
                        .collect()
                })
                .collect();
            println!(
                "  reconstructed traj {:.4}",
                Synthetic::trajectory_rmse(&grid, &full)
            );
            println!(
                "  shared-only traj {:.4}; kappa {:?} w {:?} noise {:?}",
                Synthetic::trajectory_rmse(&grid, &mean),
                p.kappa,
                p.w,
                p.noise
            );
        }
        if variant.contains("perpdp") {
            let m = icm.predict(&grid).unwrap().mean;
            let per: Vec<String> = (0..4)
                .map(|d| {
                    let se: f64 = grid
                        .iter()
                        .zip(&m)
                        .map(|(&t, r)| (r[d] - auc_learner::synthetic::truth(t)[d]).powi(2))
                        .sum();
                    format!("{:.3}", (se / grid.len() as f64).sqrt())
                })
                .collect();
            println!("  icm per-PDP traj {per:?}");
        }
        let mut config = GplvmConfig {
            seed,
            supersede_window: 0.0,
            ..GplvmConfig::default()
        };
        if variant.contains("icm") {
            config.initialisation = auc_learner::model::Initialisation::Icm;
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("sv=")) {
            config.signal_variance = v.parse().unwrap();
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("it=")) {
            config.initial_iterations = v.parse().unwrap();
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("mt=")) {
            config.private_inducing = v.parse().unwrap();
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("lr=")) {
            config.learning_rate = v.parse().unwrap();
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("j=")) {
            config.latent_samples = v.parse().unwrap();
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("fin=")) {
            config.final_learning_rate_fraction = v.parse().unwrap();
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("mx=")) {
            config.latent_inducing = v.parse().unwrap();
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("q=")) {
            config.latent_dims = v.parse().unwrap();
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("lp=")) {
            config.linear_prior_variance = v.parse().unwrap();
        }
        if let Some(v) = variant.split(',').find_map(|p| p.strip_prefix("ls=")) {
            config.latent_lengthscale = v.parse().unwrap();
        }
        if variant.contains("perpdpsv") {
            config.signal_per_pdp = true;
        }
        if variant.contains("linear") {
            config.linear_mean = true;
        }
        let mut g = Gplvm::new(&space(), &data.samples, config).unwrap();
        let elbo = |g: &mut Gplvm| -> f64 {
            let n = g.len();
            let batch: Vec<usize> = (0..n).collect();
            let mut rng = 12345u64;
            let mut total = 0.0;
            for _ in 0..20 {
                let eps: Vec<f64> = (0..g.config().latent_samples * n * g.config().latent_dims)
                    .map(|_| {
                        // Box–Muller on a xorshift.
                        let mut u = || {
                            rng ^= rng << 13;
                            rng ^= rng >> 7;
                            rng ^= rng << 17;
                            (rng >> 11) as f64 / (1u64 << 53) as f64 + 1e-12
                        };
                        (-2.0 * u().ln()).sqrt() * (2.0 * std::f64::consts::PI * u()).cos()
                    })
                    .collect();
                total += g.elbo_terms(&batch, &eps).unwrap().elbo / 20.0;
            }
            total
        };
        let init_params = g.params().unwrap();
        let elbo0 = if variant.contains("select") {
            elbo(&mut g)
        } else {
            0.0
        };
        let started = std::time::Instant::now();
        if !variant.contains("nofit") {
            g.fit(g.config().initial_iterations).unwrap();
        }
        if let Some(k) = variant.split(',').find_map(|p| p.strip_prefix("restarts=")) {
            let k: u64 = k.parse().unwrap();
            let mut best = elbo(&mut g);
            let mut line = format!(
                "  restart elbos: {best:.2} (traj {:.4})",
                Synthetic::trajectory_rmse(&grid, &g.predict(&grid).unwrap().mean)
            );
            for r in 1..k {
                let mut c = g.config().clone();
                c.seed = seed * 1000 + r;
                let mut h = Gplvm::new(&space(), &data.samples, c).unwrap();
                h.fit(h.config().initial_iterations).unwrap();
                let e = elbo(&mut h);
                line += &format!(
                    ", {e:.2} (traj {:.4})",
                    Synthetic::trajectory_rmse(&grid, &h.predict(&grid).unwrap().mean)
                );
                if e > best {
                    best = e;
                    g = h;
                }
            }
            println!("{line}");
        }
        if variant.contains("select") {
            let elbo1 = elbo(&mut g);
            println!("  elbo init {elbo0:.2} fitted {elbo1:.2}");
            if elbo0 > elbo1 {
                g.set_params(&init_params).unwrap();
            }
        }
        let fit_ms = started.elapsed().as_secs_f64() * 1e3;
        if variant.contains("timing") {
            println!(
                "  icm fit {icm_ms:.0} ms, gplvm fit {fit_ms:.0} ms ({:.3} ms/iteration)",
                fit_ms / g.config().initial_iterations as f64
            );
        }
        let g_h = data.hidden_rmse(&g.predict(&times).unwrap().mean);
        let gp = g.predict(&grid).unwrap();
        let g_t = Synthetic::trajectory_rmse(&grid, &gp.mean);
        let ip = icm.predict(&grid).unwrap();
        let cover = |p: &auc_learner::Prediction| -> f64 {
            let mut inside = 0usize;
            for (i, &t) in grid.iter().enumerate() {
                let tr = auc_learner::synthetic::truth(t);
                for d in 0..4 {
                    if (p.mean[i][d] - tr[d]).abs() <= 1.96 * p.var[i][d].sqrt() {
                        inside += 1;
                    }
                }
            }
            inside as f64 / (4 * grid.len()) as f64
        };
        if variant.contains("perpdp") {
            let per: Vec<String> = (0..4)
                .map(|d| {
                    let se: f64 = grid
                        .iter()
                        .zip(&gp.mean)
                        .map(|(&t, r)| (r[d] - auc_learner::synthetic::truth(t)[d]).powi(2))
                        .sum();
                    format!("{:.3}", (se / grid.len() as f64).sqrt())
                })
                .collect();
            println!("  gplvm per-PDP traj {per:?}");
        }
        println!("  coverage gplvm {:.3} icm {:.3}", cover(&gp), cover(&ip));
        let ind = IndependentGps::fit(&space(), &data.samples, 300).unwrap();
        let i_h = data.hidden_rmse(&ind.predict(&times).unwrap().mean);
        let i_t = Synthetic::trajectory_rmse(&grid, &ind.predict(&grid).unwrap().mean);
        println!(
            "seed {seed}: traj gplvm {g_t:.4} icm {icm_t:.4} ind {i_t:.4} | hidden gplvm {g_h:.4} icm {icm_h:.4} ind {i_h:.4} | icm ls {:.3}",
            icm.params().time_lengthscale
        );
        for (s, v) in sums.iter_mut().zip([g_t, icm_t, i_t, g_h, icm_h, i_h]) {
            *s += v / seeds as f64;
        }
    }
    println!(
        "mean: traj gplvm {:.4} icm {:.4} ind {:.4} | hidden gplvm {:.4} icm {:.4} ind {:.4} | ratio traj {:.3} hidden {:.3}",
        sums[0],
        sums[1],
        sums[2],
        sums[3],
        sums[4],
        sums[5],
        sums[0] / sums[1],
        sums[3] / sums[4]
    );
}

#[allow(dead_code)]
fn time_icm() {}
