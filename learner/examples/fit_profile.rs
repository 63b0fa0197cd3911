//! Temporary profiling harness.
#![allow(clippy::unwrap_used, missing_docs)]
use auc_learner::synthetic::{Synthetic, space};
use auc_learner::{Gplvm, GplvmConfig};
fn main() {
    let data = Synthetic::generate(0, 200);
    let mut m = Gplvm::new(&space(), &data.samples, GplvmConfig { prior_refresh: std::env::var("R").ok().map(|v| v.parse().unwrap()).unwrap_or(100), ..GplvmConfig::default() }).unwrap();
    m.fit(50).unwrap();
    let t = std::time::Instant::now();
    let n: usize = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(2000);
    m.fit(n).unwrap();
    eprintln!("{:.3} ms/iter", t.elapsed().as_secs_f64() * 1e3 / n as f64);
}
