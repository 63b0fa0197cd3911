//! The trained policies committed in `policies/`: each behaviour policy tracks its held-out
//! command profiles far better than standing still, and the safety model flies the swarm with
//! fewer unsafe steps than the default PDPs. The README's figures come from the same commands.

// Test code: a panic is the failure report.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `auc ARGS --json FILE` from the repository root: the figures it wrote.
fn auc_json(args: &[&str]) -> serde_json::Value {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let json = std::env::temp_dir().join(format!("auc-policies-{}-{n}.json", std::process::id()));
    let mut all = args.to_vec();
    all.extend(["--json", json.to_str().unwrap()]);
    let out = common::auc_in(Some(&root()), &all);
    assert!(
        out.status.success(),
        "auc {args:?}: {}",
        common::stderr(&out)
    );
    let text = std::fs::read_to_string(&json).unwrap();
    let _ = std::fs::remove_file(&json);
    serde_json::from_str(&text).unwrap()
}

fn check_behaviour(domain: &str, profile_prefix: &str) {
    let checkpoint = format!("policies/{domain}");
    for p in ["a", "b", "c"] {
        let profile = format!("scripts/command_profiles/{profile_prefix}-{p}.json");
        let r = auc_json(&[
            "policy",
            "eval",
            "--domain",
            domain,
            "--checkpoint",
            &checkpoint,
            "--command-profile",
            &profile,
        ]);
        let error = r["mean_abs_tracking_error"].as_f64().unwrap();
        let standing = r["standing_still_error"].as_f64().unwrap();
        // Measured here: at most 0.23 of standing still (walker, profile b).
        assert!(error < 0.3 * standing, "{domain} profile {p}: {r}");
    }
}

#[test]
fn the_walker_policy_tracks_its_held_out_profiles() {
    check_behaviour("walker-walk", "walker");
}

#[test]
fn the_quadruped_policy_tracks_its_held_out_profiles() {
    check_behaviour("quadruped-walk", "quadruped");
}

#[test]
fn the_cheetah_policy_tracks_its_held_out_profiles() {
    check_behaviour("cheetah-run", "cheetah");
}

#[test]
fn the_committed_safety_model_flies_more_safely_than_the_defaults() {
    let r = auc_json(&[
        "policy",
        "eval",
        "--domain",
        "drone-swarm",
        "--checkpoint",
        "policies/drone-swarm",
        "--episodes",
        "3",
    ]);
    let model = &r["safety_model"];
    let default = &r["default_pdps"];
    // Measured here: 3.3 against 84.7 unsafe steps, clearances 0.151/0.307 against 0.066/0.217 m.
    let unsafe_model = model["unsafe_steps"].as_f64().unwrap();
    let unsafe_default = default["unsafe_steps"].as_f64().unwrap();
    assert!(unsafe_model < 0.25 * unsafe_default, "{r}");
    for clearance in ["min_agent_clearance", "min_obstacle_clearance"] {
        assert!(
            model[clearance].as_f64().unwrap() > default[clearance].as_f64().unwrap(),
            "{clearance}: {r}"
        );
    }
}
