//! Wall time per SVI iteration of a first fit at `N` samples of the synthetic task, for
//! settings side by side: each round fits every variant once, alternating, so that a machine
//! whose speed drifts treats them alike.
//!
//! ```sh
//! echo '{}' > default.json
//! echo '{"lengthscale_per_pdp": false, "signal_per_pdp": false}' > shared.json
//! RAYON_NUM_THREADS=1 cargo run --release -p auc-learner --example timing -- \
//!     200 200 3 default.json shared.json
//! ```
//!
//! Arguments: samples `N`, iterations per fit, rounds, then one JSON file of `[learner]`
//! settings per variant (keys as in `auc config`). One model (one start), seed 100's data.
//! `RAYON_NUM_THREADS=1` as `auc` sets it: otherwise candle asks the machine for its cores on
//! every matrix product.

use std::error::Error;
use std::time::Instant;

use auc_learner::synthetic::{Synthetic, space};
use auc_learner::{Gplvm, GplvmConfig};

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        return Err("usage: timing N ITERATIONS ROUNDS SETTINGS.json [SETTINGS.json ...]".into());
    }
    let n: usize = args[0].parse()?;
    let iterations: usize = args[1].parse()?;
    let rounds: usize = args[2].parse()?;
    if iterations == 0 || rounds == 0 {
        return Err("ITERATIONS and ROUNDS must be at least 1".into());
    }
    let mut variants = Vec::new();
    for path in &args[3..] {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
        let config: GplvmConfig =
            serde_json::from_str(&text).map_err(|e| format!("{path}: {e}"))?;
        variants.push((path.clone(), config));
    }
    let data = Synthetic::generate(100, n);
    let space = space();
    let mut times = vec![Vec::new(); variants.len()];
    for _ in 0..rounds {
        for (k, (_, config)) in variants.iter().enumerate() {
            let config = GplvmConfig {
                seed: 100,
                ..config.clone()
            };
            let mut model = Gplvm::new(&space, &data.samples, config)?;
            let started = Instant::now();
            model.fit(iterations)?;
            times[k].push(started.elapsed().as_secs_f64() * 1e3 / iterations as f64);
        }
    }
    for ((name, _), t) in variants.iter().zip(&times) {
        let mut sorted = t.clone();
        sorted.sort_by(f64::total_cmp);
        println!(
            "{name}: {:.3} ms per iteration (median of {rounds}; each round {t:.3?})",
            sorted[sorted.len() / 2]
        );
    }
    Ok(())
}
