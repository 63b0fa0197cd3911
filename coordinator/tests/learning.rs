//! The method end to end learns: with default settings, on the drone swarm (three episodes,
//! `auc single`'s default) and on walker-walk (ten: a walker episode brings 6–8 answers about
//! its one PDP, and the first few episodes' gains are within the stride-to-stride noise of what
//! the user perceives), the PDP error against the simulated user's target falls from the first
//! episode to the last, averaged over three seeds (one seed's error can rise: a mistaken
//! answer, a stumble). The figures are in the README. The walker's check takes minutes and is
//! not part of the suite CI runs (`--ignored`; the README lists it).

#![allow(clippy::unwrap_used)]

mod common;

use common::{auc, stderr};

/// Each seed's per-episode PDP errors from `auc single --domain DOMAIN` with defaults.
fn errors(domain: &str, episodes: u32, seeds: std::ops::Range<u64>) -> Vec<Vec<f64>> {
    let root = std::env::temp_dir().join(format!("auc-learning-{domain}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let policies = concat!(env!("CARGO_MANIFEST_DIR"), "/../policies");
    let out = seeds
        .map(|seed| {
            let dir = root.join(seed.to_string());
            let output = auc(&[
                "single",
                "--domain",
                domain,
                "--seed",
                &seed.to_string(),
                "--episodes",
                &episodes.to_string(),
                "--policies",
                policies,
                "--out",
                dir.to_str().unwrap(),
            ]);
            assert!(output.status.success(), "{}", stderr(&output));
            let results: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap())
                    .unwrap();
            results["episodes"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e["pdp_error"].as_f64().unwrap())
                .collect()
        })
        .collect();
    let _ = std::fs::remove_dir_all(&root);
    out
}

fn assert_falls(domain: &str, episodes: u32) {
    let runs = errors(domain, episodes, 0..3);
    let mean = |pick: fn(&Vec<f64>) -> f64| runs.iter().map(pick).sum::<f64>() / runs.len() as f64;
    let first = mean(|r| r[0]);
    let last = mean(|r| *r.last().unwrap());
    assert!(
        runs.iter().all(|r| r.len() == episodes as usize),
        "{runs:?}"
    );
    assert!(
        last < 0.95 * first,
        "{domain}: mean PDP error {first:.4} in the first episode, {last:.4} in the last: {runs:?}"
    );
}

#[test]
fn on_the_drone_swarm_the_pdp_error_falls_from_the_first_episode_to_the_last() {
    assert_falls("drone-swarm", 3);
}

#[test]
#[ignore = "3 seeds × 10 walker episodes with full refits, minutes: cargo xtask test --test learning -- --ignored"]
fn on_walker_walk_the_pdp_error_falls_from_the_first_episode_to_the_last() {
    assert_falls("walker-walk", 10);
}
