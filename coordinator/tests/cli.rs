//! The `auc` binary end to end: replay against dm_control's golden values through JSON files,
//! and the errors bad input gets.

// Helpers here are test code too: a panic is the failure report.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde::Deserialize;

fn auc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_auc"))
        .args(args)
        .output()
        .expect("the auc binary runs")
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// `auc policy eval` of a walker checkpoint on a command profile.
fn eval_walker(checkpoint: &str, profile: &str) -> Output {
    auc(&[
        "policy",
        "eval",
        "--domain",
        "walker-walk",
        "--checkpoint",
        checkpoint,
        "--command-profile",
        profile,
    ])
}

fn replay(task: &str, state: &str, actions: &str) -> Output {
    auc(&[
        "sim",
        "replay",
        "--domain",
        task,
        "--state",
        state,
        "--actions",
        actions,
    ])
}

/// A temporary folder of its own for each test (tests run in parallel).
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("auc-cli-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn file(&self, name: &str, contents: &str) -> String {
        let path = self.0.join(name);
        std::fs::write(&path, contents).unwrap();
        path.to_str().unwrap().to_string()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[derive(Deserialize)]
struct GoldenReset {
    integration_state: Vec<f64>,
}

#[derive(Deserialize)]
struct Golden {
    reset: GoldenReset,
    actions: Vec<Vec<f64>>,
    rewards: Vec<f64>,
    final_qpos: Vec<f64>,
    final_qvel: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ReplayOut {
    rewards: Vec<f64>,
    final_qpos: Vec<f64>,
    final_qvel: Vec<f64>,
}

fn golden(task: &str) -> Golden {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../sim/tests/golden/{task}.json"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn replay_through_json_files_reproduces_dm_control_to_the_bit() {
    for task in ["walker-walk", "cheetah-run", "quadruped-walk"] {
        let golden = golden(task);
        let scratch = Scratch::new(task);
        let state = scratch.file(
            "state.json",
            &serde_json::json!({ "integration_state": golden.reset.integration_state }).to_string(),
        );
        let actions = scratch.file(
            "actions.json",
            &serde_json::to_string(&golden.actions).unwrap(),
        );
        let output = replay(task, &state, &actions);
        assert!(output.status.success(), "{task}: {}", stderr(&output));
        let sut: ReplayOut = serde_json::from_slice(&output.stdout).unwrap();
        assert_eq!(bits(&sut.rewards), bits(&golden.rewards), "{task}: rewards");
        assert_eq!(
            bits(&sut.final_qpos),
            bits(&golden.final_qpos),
            "{task}: final qpos"
        );
        assert_eq!(
            bits(&sut.final_qvel),
            bits(&golden.final_qvel),
            "{task}: final qvel"
        );
    }
}

fn replay_error(task: &str, state: &str, actions: &str) -> String {
    let scratch = Scratch::new(task);
    let state = scratch.file("state.json", state);
    let actions = scratch.file("actions.json", actions);
    let output = replay(task, &state, &actions);
    assert!(!output.status.success(), "bad input must fail");
    stderr(&output)
}

fn walker_state() -> String {
    serde_json::json!({ "integration_state": golden("walker-walk").reset.integration_state })
        .to_string()
}

#[test]
fn an_unknown_domain_is_refused_by_name() {
    let output = auc(&["sim", "info", "--domain", "humanoid-run"]);
    assert!(!output.status.success());
    let message = stderr(&output);
    assert!(
        message.contains("unknown domain 'humanoid-run'") && message.contains("walker-walk"),
        "{message}"
    );
}

#[test]
fn an_action_row_of_the_wrong_width_is_refused_by_row() {
    let message = replay_error("walker-walk", &walker_state(), "[[0,0,0,0,0,0],[0,0,0]]");
    assert!(
        message.contains("actions row 1 has 3 entries, expected 6"),
        "{message}"
    );
}

#[test]
fn a_state_of_the_wrong_size_is_refused_with_both_sizes() {
    let message = replay_error(
        "walker-walk",
        r#"{"integration_state": [0.0, 1.0]}"#,
        "[[0,0,0,0,0,0]]",
    );
    assert!(
        message.contains("integration state has 2 entries, expected"),
        "{message}"
    );
}

#[test]
fn nan_in_an_actions_file_is_refused_as_not_json() {
    let message = replay_error("walker-walk", &walker_state(), "[[0,0,NaN,0,0,0]]");
    assert!(
        message.contains("actions.json") && message.contains("NaN"),
        "{message}"
    );
}

#[test]
fn a_state_file_with_an_unexpected_key_is_refused() {
    let message = replay_error("walker-walk", r#"{"state": [0.0]}"#, "[[0,0,0,0,0,0]]");
    assert!(message.contains("state.json"), "{message}");
}

#[test]
fn info_lists_the_swarm_pdps_with_ranges() {
    let output = auc(&["sim", "info", "--domain", "drone-swarm"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let info: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let names: Vec<&str> = info["pdps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "attractive centroid threshold",
            "repulsive centroid threshold",
            "repulsive obstacle threshold",
            "local cluster size"
        ]
    );
    assert_eq!(info["action_dim"], 4);
    assert!(info["pdps"][3]["integer"].as_bool().unwrap());
}

#[test]
fn info_reports_dm_control_timing() {
    let output = auc(&["sim", "info", "--domain", "quadruped-walk"]);
    let info: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(info["n_sub_steps"], 4);
    assert_eq!(info["episode_steps"], 1000);
    assert_eq!(info["observation_dim"], 78);
    assert_eq!(info["pdps"][0]["name"], "forward velocity");
}

#[test]
fn the_demo_flies_the_swarm_to_the_goal() {
    let output = auc(&["demo"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = String::from_utf8(output.stdout).unwrap();
    assert!(text.contains("drones at the goal: 12 of 12"), "{text}");
}

#[test]
fn the_printed_config_reads_back_and_unknown_keys_are_refused() {
    let output = auc(&["config"]);
    assert!(output.status.success());
    let scratch = Scratch::new("config");
    let good = scratch.file("good.toml", &String::from_utf8(output.stdout).unwrap());
    assert!(auc(&["--config", &good, "config"]).status.success());
    let bad = scratch.file("bad.toml", "seed = 1\n[swarm]\nn_sub_step = 3\n");
    let output = auc(&["--config", &bad, "config"]);
    assert!(!output.status.success());
    let message = stderr(&output);
    assert!(
        message.contains("bad.toml") && message.contains("n_sub_step"),
        "{message}"
    );
}

fn learn(args: &[&str]) -> Output {
    let mut all = vec!["learn"];
    all.extend_from_slice(args);
    auc(&all)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LearnOut {
    mean: Vec<Vec<f64>>,
    var: Vec<Vec<f64>>,
}

#[test]
fn learn_predicts_every_pdp_at_every_requested_time() {
    let scratch = Scratch::new("learn");
    let mut lines = String::new();
    for i in 0..12 {
        let t = 2.0 * i as f64;
        let a = 1.0 + 0.5 * (t / 10.0).sin();
        lines.push_str(&format!(
            "{{\"t\": {t}, \"observed\": {{\"0\": {a}, \"2\": {}}}}}\n",
            1.5 - 0.3 * a
        ));
    }
    let feedback = scratch.file("feedback.jsonl", &lines);
    let times = scratch.file("times.json", "[0, 5.5, 11, 20.25]");
    let args = [
        "--domain",
        "drone-swarm",
        "--feedback",
        &feedback,
        "--times",
        &times,
        "--seed",
        "3",
    ];
    let output = learn(&args);
    assert!(output.status.success(), "{}", stderr(&output));
    let sut: LearnOut = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(sut.mean.len(), 4);
    assert!(
        sut.mean
            .iter()
            .chain(&sut.var)
            .all(|row| row.len() == 4 && row.iter().all(|v| v.is_finite()))
    );
    assert!(sut.var.iter().flatten().all(|&v| v >= 0.0));
    // The PDP the feedback named follows it.
    assert!(
        (sut.mean[2][0] - (1.0 + 0.5 * 1.1f64.sin())).abs() < 0.3,
        "{:?}",
        sut.mean[2]
    );

    let again = learn(&args);
    assert_eq!(
        again.stdout, output.stdout,
        "the same seed gives the same bytes"
    );
}

#[test]
fn learn_serves_data_of_no_domain() {
    let scratch = Scratch::new("learn-dims");
    let feedback = scratch.file("f.jsonl", "{\"t\": 0, \"observed\": {\"0\": 1.0}}\n{\"t\": 3, \"observed\": {\"0\": 2.0, \"1\": -1.0}}\n{\"t\": 6, \"observed\": {\"1\": 0.5}}\n");
    let times = scratch.file("t.json", "[0, 3, 6]");
    let output = learn(&["--dims", "2", "--feedback", &feedback, "--times", &times]);
    assert!(output.status.success(), "{}", stderr(&output));
    let sut: LearnOut = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!((sut.mean.len(), sut.mean[0].len()), (3, 2));
}

#[test]
fn bad_feedback_is_refused_by_line_and_field() {
    let scratch = Scratch::new("learn-bad");
    let times = scratch.file("t.json", "[1]");
    let cases = [
        (
            "{\"t\": 1, \"observed\": {\"0\": 1.0}}\n{\"t\": 1, \"observed\": {\"9\": 1.0}}\n",
            "line 2",
            "observed[\"9\"] is not a PDP",
        ),
        (
            "{\"t\": 1, \"observed\": {\"2\": 50.0}}\n",
            "line 1",
            "(repulsive obstacle threshold) = 50 is outside its range",
        ),
        (
            "{\"t\": 1000, \"observed\": {\"0\": 1.0}}\n",
            "line 1",
            "outside the episode [0, 30]",
        ),
        ("{\"t\": 1, \"observed\": {\"0\": NaN}}\n", "line 1", "NaN"),
        (
            "{\"t\": 1, \"observed\": {\"0\": \"increase\"}}\n",
            "line 1",
            "direction",
        ),
    ];
    for (i, (text, line, field)) in cases.iter().enumerate() {
        let feedback = scratch.file(&format!("f{i}.jsonl"), text);
        let output = learn(&[
            "--domain",
            "drone-swarm",
            "--feedback",
            &feedback,
            "--times",
            &times,
        ]);
        assert!(!output.status.success());
        let message = stderr(&output);
        assert!(
            message.contains(line) && message.contains(field),
            "case {i}: {message}"
        );
    }
    let output = learn(&["--feedback", "x", "--times", &times]);
    assert!(
        !output.status.success(),
        "one of --domain and --dims is required"
    );
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MracOut {
    t: Vec<f64>,
    y: Vec<f64>,
    ym: Vec<f64>,
    phi1: Vec<f64>,
    phi2: Vec<f64>,
}

#[test]
fn mrac_simulates_astrom_and_wittenmarks_example_5_7() {
    let output = auc(&[
        "mrac",
        "--plant",
        "1,0.5",
        "--reference-model",
        "2,2",
        "--gamma",
        "25",
        "--input",
        "square:1:20",
        "--dt",
        "0.01",
        "--t-end",
        "200",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let sut: MracOut = serde_json::from_slice(&output.stdout).unwrap();
    let k = sut.t.len() - 1;
    assert_eq!(sut.t.len(), 20_001);
    assert!((sut.t[k] - 200.0).abs() < 1e-9);
    assert!(
        (sut.phi1[k] - 4.0).abs() < 0.05 && (sut.phi2[k] - 2.0).abs() < 0.05,
        "{} {}",
        sut.phi1[k],
        sut.phi2[k]
    );
    assert!((sut.y[k] - sut.ym[k]).abs() < 0.01);
    assert_eq!(sut.ym[0], 0.0);
}

#[test]
fn mrac_refuses_malformed_options_by_name() {
    let run = |plant: &str, model: &str, input: &str| {
        let output = auc(&[
            "mrac",
            "--plant",
            plant,
            "--reference-model",
            model,
            "--gamma",
            "1",
            "--input",
            input,
            "--t-end",
            "1",
        ]);
        assert!(!output.status.success());
        stderr(&output)
    };
    assert!(run("1", "2,2", "square:1:20").contains("--plant takes two numbers"));
    assert!(run("1,x", "2,2", "square:1:20").contains("'x' is not a number"));
    assert!(run("1,0.5", "-2,2", "square:1:20").contains("AM must be positive"));
    assert!(run("1,0.5", "2,2", "triangle:1:20").contains("--input takes square"));
    assert!(run("1,0", "2,2", "square:1:20").contains("uncontrollable"));
}

const TINY_SAC: &str =
    "[sac]\nhidden = [16, 16]\nbatch_size = 16\nbuffer_capacity = 5000\nlearning_starts = 50\n";

#[test]
fn train_checkpoints_resumes_and_the_policy_can_be_evaluated() {
    let scratch = Scratch::new("train");
    let config = scratch.file("tiny.toml", TINY_SAC);
    let out = scratch.0.join("walker");
    let out = out.to_str().unwrap();
    let first = auc(&[
        "--config",
        &config,
        "train",
        "--domain",
        "walker-walk",
        "--steps",
        "900",
        "--out",
        out,
    ]);
    assert!(first.status.success(), "{}", stderr(&first));
    assert!(
        String::from_utf8_lossy(&first.stdout)
            .contains("trained walker-walk to step 1000 (1 episodes)")
    );
    for file in [
        "agent.safetensors",
        "agent.json",
        "config.toml",
        "policy.safetensors",
        "policy.json",
    ] {
        assert!(std::path::Path::new(out).join(file).is_file(), "{file}");
    }
    let second = auc(&[
        "--config",
        &config,
        "train",
        "--domain",
        "walker-walk",
        "--steps",
        "1500",
        "--out",
        out,
    ]);
    let text = String::from_utf8_lossy(&second.stdout);
    assert!(
        text.contains("resuming walker-walk at step 1000 (episode 1)"),
        "{text}"
    );
    assert!(text.contains("to step 2000 (2 episodes)"), "{text}");

    let profile = scratch.file("profile.json", "[[0, 0.5], [12.5, 1.5]]");
    let eval = eval_walker(out, &profile);
    assert!(eval.status.success(), "{}", stderr(&eval));
    let result: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert_eq!(result["steps"], 1000);
    assert!(
        result["mean_abs_tracking_error"]
            .as_f64()
            .unwrap()
            .is_finite()
    );
    // Half the 25 s episode at 0.5 m/s, half at 1.5 m/s: standing still would be 1.0 m/s off.
    let standing = result["standing_still_error"].as_f64().unwrap();
    assert!((standing - 1.0).abs() < 0.005, "{result}");
    assert_eq!(result["standing_still_error"], result["mean_command"]);
    assert!(result["mean_speed"].as_f64().unwrap().is_finite());

    // The exported policy alone evaluates to the same figure.
    let exported = scratch.0.join("walker-policy");
    let export = auc(&[
        "policy",
        "export",
        "--checkpoint",
        out,
        "--out",
        exported.to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&export.stdout)
            .contains("exported the walker-walk policy at step 2000"),
        "{}",
        stderr(&export)
    );
    assert!(!exported.join("agent.safetensors").exists());
    let again = eval_walker(exported.to_str().unwrap(), &profile);
    assert_eq!(again.stdout, eval.stdout, "{}", stderr(&again));

    let wrong = auc(&[
        "--config",
        &config,
        "train",
        "--domain",
        "cheetah-run",
        "--steps",
        "10",
        "--out",
        out,
    ]);
    assert!(!wrong.status.success() && stderr(&wrong).contains("holds a walker-walk checkpoint"));
    let bad_profile = scratch.file("bad.json", "[[0, 0.5], [0, 1.5]]");
    let eval = eval_walker(out, &bad_profile);
    assert!(!eval.status.success() && stderr(&eval).contains("start times must increase"));
}

#[test]
fn the_swarm_safety_model_trains_on_pdp_actions() {
    let scratch = Scratch::new("safety");
    let config = scratch.file("tiny.toml", TINY_SAC);
    let out = scratch.0.join("safety");
    let output = auc(&[
        "--config",
        &config,
        "train",
        "--domain",
        "drone-swarm",
        "--steps",
        "300",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(String::from_utf8_lossy(&output.stdout).contains("trained drone-swarm"));

    // The evaluation flies the model and the default PDPs over the same seeds, on the swarm the
    // checkpoint was trained with.
    let eval = auc(&[
        "policy",
        "eval",
        "--domain",
        "drone-swarm",
        "--checkpoint",
        out.to_str().unwrap(),
        "--episodes",
        "2",
    ]);
    assert!(eval.status.success(), "{}", stderr(&eval));
    let result: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert_eq!(result["per_episode"]["seeds"], serde_json::json!([0, 1]));
    for who in ["safety_model", "default_pdps"] {
        let episodes = result["per_episode"][who].as_array().unwrap();
        assert_eq!(episodes.len(), 2);
        assert!(episodes.iter().all(|e| e["steps"].as_u64().unwrap() > 0));
        let clearance = result[who]["min_obstacle_clearance"].as_f64().unwrap();
        assert!(clearance.is_finite(), "{who}: {clearance}");
    }

    let walker = auc(&[
        "policy",
        "eval",
        "--domain",
        "walker-walk",
        "--checkpoint",
        out.to_str().unwrap(),
    ]);
    assert!(!walker.status.success() && stderr(&walker).contains("needs --command-profile"));
    let profile = scratch.file("profile.json", "[[0, 1.0]]");
    let walker = eval_walker(out.to_str().unwrap(), &profile);
    assert!(
        !walker.status.success() && stderr(&walker).contains("holds a drone-swarm policy"),
        "{}",
        stderr(&walker)
    );
    let none = auc(&[
        "policy",
        "eval",
        "--domain",
        "drone-swarm",
        "--checkpoint",
        scratch.0.join("missing").to_str().unwrap(),
    ]);
    assert!(!none.status.success() && stderr(&none).contains("loading"));
}
