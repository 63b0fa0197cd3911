//! `auc baseline train` on the drone swarm with a short budget: one seed gives one
//! `summary.json`, a run stopped and started again on its folder gives the same one as a run
//! that was not, and bad arguments are refused with the problem named.

// Test code: a panic is the failure report.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};

/// Small networks and a short schedule, so a run takes seconds: what these tests check (one
/// seed one run, a resumed run the same, the arguments' effects) does not depend on how well
/// the rewards are learned, so each feedback round trains little.
const SETTINGS: &str = r#"{
    "reward": { "hidden": 32, "layers": 2, "max_epochs": 10 },
    "surf": { "reward_update": 50, "inv_label_ratio": 10 },
    "sac": { "hidden": [32, 32], "batch_size": 32, "buffer_capacity": 5000 }
}"#;

fn folder(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("auc-baseline-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn train(out: &Path, settings: &Path, method: &str, steps: u64) -> String {
    train_with(out, settings, method, steps, &[])
}

fn train_with(out: &Path, settings: &Path, method: &str, steps: u64, extra: &[&str]) -> String {
    train_saying(out, settings, method, steps, extra).0
}

/// [`train_with`], and what the run printed.
fn train_saying(
    out: &Path,
    settings: &Path,
    method: &str,
    steps: u64,
    extra: &[&str],
) -> (String, String) {
    let steps = steps.to_string();
    let mut args = vec![
        "baseline",
        "train",
        "--method",
        method,
        "--domain",
        "drone-swarm",
        "--user",
        "3",
        "--seed",
        "2",
        "--feedback-budget",
        "12",
        "--per-round",
        "4",
        "--interact",
        "60",
        "--seed-steps",
        "60",
        "--unsup-steps",
        "60",
        "--steps",
        &steps,
        "--checkpoint-every",
        "2",
        "--eval-episodes",
        "1",
        "--settings",
        settings.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    let output = common::auc(&args);
    let stderr = common::stderr(&output);
    assert!(output.status.success(), "auc baseline train: {stderr}");
    (
        std::fs::read_to_string(out.join("summary.json")).unwrap(),
        String::from_utf8_lossy(&output.stdout).into_owned(),
    )
}

#[test]
fn one_seed_gives_one_summary_and_a_resumed_run_the_same_one() {
    let settings = folder("settings.json");
    std::fs::write(&settings, SETTINGS).unwrap();
    for method in ["mrn", "surf"] {
        let a = folder(&format!("{method}-a"));
        let b = folder(&format!("{method}-b"));
        let c = folder(&format!("{method}-c"));
        let straight = train(&a, &settings, method, 400);
        assert_eq!(straight, train(&b, &settings, method, 400), "{method}");
        let summary: serde_json::Value = serde_json::from_str(&straight).unwrap();
        assert_eq!(summary["progress"]["queries"], 12, "{summary}");
        assert!(summary["curve"].as_array().unwrap().len() > 5);
        // Stopped after the episode past step 200, started again to 400.
        train(&c, &settings, method, 200);
        let resumed = train(&c, &settings, method, 400);
        assert_eq!(straight, resumed, "{method}: the resumed run differs");
        for dir in [a, b, c] {
            std::fs::remove_dir_all(dir).unwrap();
        }
    }
    std::fs::remove_file(settings).unwrap();
}

#[test]
fn a_run_can_start_from_the_agent_an_unbiased_run_trained() {
    let settings = folder("init-settings.json");
    // The file's teacher holds where no --teacher is given.
    let with_teacher = SETTINGS.replacen('{', r#"{ "teacher": { "eps_mistake": 0.1 },"#, 1);
    std::fs::write(&settings, with_teacher).unwrap();
    let initial = folder("initial");
    let tuned = folder("tuned");
    let first: serde_json::Value = serde_json::from_str(&train_with(
        &initial,
        &settings,
        "pebble",
        300,
        &["--unbiased"],
    ))
    .unwrap();
    let collected = first["progress"]["env_steps"].as_u64().unwrap();
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(initial.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["teacher"]["user_bias"], false, "{run}");
    assert_eq!(run["teacher"]["eps_mistake"], 0.1, "{run}");
    let init = initial.to_str().unwrap();
    let (summary, said) = train_saying(&tuned, &settings, "pebble", 300, &["--init", init]);
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    // The agent came with every transition its run had collected.
    assert!(
        said.contains(&format!("its replay buffer holds {collected} transitions")),
        "{said}"
    );
    assert_eq!(summary["run"]["teacher"]["user_bias"], true, "{summary}");
    assert_eq!(summary["progress"]["queries"], 12, "{summary}");
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tuned.join("config.json")).unwrap()).unwrap();
    // Fine-tuning: no random actions, no state-entropy pre-training.
    assert_eq!(config["seed_steps"], 0, "{config}");
    assert_eq!(config["unsupervised"], false, "{config}");
    let wrong = folder("wrong-init");
    let e = common::auc(&[
        "baseline",
        "train",
        "--method",
        "pebble",
        "--domain",
        "walker-walk",
        "--init",
        init,
        "--out",
        wrong.to_str().unwrap(),
    ]);
    let e = common::stderr(&e);
    assert!(e.contains("drone-swarm run, not walker-walk"), "{e}");
    assert!(!wrong.exists(), "a refused run made {}", wrong.display());
    for dir in [initial, tuned] {
        std::fs::remove_dir_all(dir).unwrap();
    }
    std::fs::remove_file(settings).unwrap();
}

#[test]
fn bad_arguments_are_refused_with_the_problem_named() {
    let out = folder("bad");
    let run = |extra: &[&str]| {
        let mut args = vec!["baseline", "train", "--out", out.to_str().unwrap()];
        args.extend(extra);
        let output = common::auc(&args);
        assert!(!output.status.success(), "{extra:?} was accepted");
        common::stderr(&output)
    };
    let e = run(&["--method", "ppo", "--domain", "drone-swarm"]);
    assert!(e.contains("unknown method \"ppo\""), "{e}");
    let e = run(&["--method", "pebble", "--domain", "hopper-hop"]);
    assert!(e.contains("hopper-hop"), "{e}");
    let e = run(&[
        "--method",
        "pebble",
        "--domain",
        "drone-swarm",
        "--teacher",
        "sloppy",
    ]);
    assert!(e.contains("unknown teacher \"sloppy\""), "{e}");
    let e = run(&[
        "--method",
        "pebble",
        "--domain",
        "drone-swarm",
        "--per-round",
        "0",
    ]);
    assert!(e.contains("per_round"), "{e}");
    let settings = folder("bad-settings.json");
    std::fs::write(&settings, r#"{ "reward": { "hiden": 3 } }"#).unwrap();
    let e = run(&[
        "--method",
        "pebble",
        "--domain",
        "drone-swarm",
        "--settings",
        settings.to_str().unwrap(),
    ]);
    assert!(
        e.contains("bad-settings.json") && e.contains("hiden"),
        "{e}"
    );
    let _ = std::fs::remove_file(settings);
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn every_method_runs_on_a_dmc_domain() {
    // Two walker episodes (1000 steps each: the DMC tasks' length; queries are cut from
    // finished episodes) per method, with a few queries about the measured forward velocity:
    // the joints' actions, the user-biased return and the summary for a DMC plant, end to end.
    let settings = folder("dmc-settings.json");
    std::fs::write(&settings, SETTINGS).unwrap();
    for method in ["pebble", "surf", "mrn", "sac"] {
        let out = folder(&format!("dmc-{method}"));
        let output = common::auc(&[
            "baseline",
            "train",
            "--method",
            method,
            "--domain",
            "walker-walk",
            "--feedback-budget",
            "4",
            "--per-round",
            "2",
            "--interact",
            "200",
            "--seed-steps",
            "100",
            "--unsup-steps",
            "100",
            "--segment",
            "20",
            "--steps",
            "1001",
            "--eval-episodes",
            "1",
            "--settings",
            settings.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            output.status.success(),
            "{method}: {}",
            common::stderr(&output)
        );
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(
            summary["progress"]["env_steps"], 2000,
            "{method}: {summary}"
        );
        let queries = summary["progress"]["queries"].as_u64().unwrap();
        assert_eq!(queries, if method == "sac" { 0 } else { 4 }, "{summary}");
        let evaluation = &summary["evaluation"];
        assert!(
            evaluation["pdp_error"].as_f64().is_some_and(f64::is_finite),
            "{method}: {summary}"
        );
        std::fs::remove_dir_all(out).unwrap();
    }
    std::fs::remove_file(settings).unwrap();
}
