//! The `auc` binary end to end: replay against dm_control's golden values through JSON files,
//! and the errors bad input gets.

// Helpers here are test code too: a panic is the failure report.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use common::{auc, stderr};
use serde::Deserialize;

#[test]
#[should_panic(expected = "watchdog")]
fn the_watchdog_kills_a_run_that_hangs_and_fails_its_test() {
    let mut sut = Command::new("sleep");
    sut.arg("30");
    common::output_within(sut, Duration::from_millis(300));
}

/// `auc policy eval` of a walker checkpoint on a command profile, the figures also written to
/// `json`.
fn eval_walker(checkpoint: &str, profile: &str, json: &Path) -> Output {
    auc(&[
        "policy",
        "eval",
        "--domain",
        "walker-walk",
        "--checkpoint",
        checkpoint,
        "--command-profile",
        profile,
        "--json",
        json.to_str().unwrap(),
    ])
}

fn read_figures(json: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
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

const NOT_FINITE: &str = "is not a number JSON can hold";

#[test]
fn nan_in_an_actions_file_is_refused_by_place_and_other_bad_json_otherwise() {
    let message = replay_error(
        "walker-walk",
        &walker_state(),
        "[[0,0,0,0,0,0],\n[0,NaN,0,0,0,0]]",
    );
    assert!(
        message.contains("actions.json: line 2 column 4: NaN is not a number JSON can hold"),
        "{message}"
    );
    let message = replay_error(
        "walker-walk",
        &walker_state(),
        "[[0,0,0,0,0,0],\n[0,0,0,0,0,0]",
    );
    assert!(
        message.contains("actions.json")
            && message.contains("EOF")
            && !message.contains(NOT_FINITE),
        "{message}"
    );
}

#[test]
fn a_state_file_with_an_unexpected_key_is_refused() {
    let mut state: serde_json::Value = serde_json::from_str(&walker_state()).unwrap();
    state["extra"] = 1.into();
    let message = replay_error("walker-walk", &state.to_string(), "[[0,0,0,0,0,0]]");
    assert!(
        message.contains("state.json") && message.contains("unknown field `extra`"),
        "{message}"
    );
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

#[test]
fn every_setting_is_checked_once_and_named_by_its_full_key() {
    let scratch = Scratch::new("config-values");
    let cases = [
        (
            "[learner]\nlearning_rate = nan\n",
            "learner.learning_rate = NaN: must be a positive finite number",
        ),
        (
            "[learner]\ninducing = 0\n",
            "learner.inducing = 0: must be at least 1",
        ),
        (
            "[learner]\nfinal_learning_rate_fraction = 2.0\n",
            "learner.final_learning_rate_fraction = 2: must lie in (0, 1]",
        ),
        (
            "[sac]\ngamma = inf\n",
            "sac.gamma = inf: must lie in [0, 1]",
        ),
        (
            "[sac]\nhidden = [64, 0]\n",
            "sac.hidden[1] = 0: must be at least 1",
        ),
        (
            "[sac]\nbatch_size = 512\nbuffer_capacity = 100\n",
            "sac.buffer_capacity = 100: must be at least 512",
        ),
        (
            "[swarm]\nepisode_steps = 0\n",
            "swarm.episode_steps = 0: must be at least 1",
        ),
        (
            "[swarm]\nstart_jitter = -inf\n",
            "swarm.start_jitter = -inf: must be a finite number ≥ 0",
        ),
        (
            "[swarm.gains]\ncentroid_length = 0.0\n",
            "swarm.gains.centroid_length = 0: must be a positive finite number",
        ),
        (
            "[swarm.layout]\nn_drones = 0\n",
            "swarm.layout.n_drones = 0: must be at least 1",
        ),
        (
            "[swarm.layout]\ngoal = [8.0, nan]\n",
            "swarm.layout.goal[1] = NaN: must be a finite number",
        ),
        (
            "[safety]\naction_repeat = 0\n",
            "safety.action_repeat = 0: must be at least 1",
        ),
        (
            "[safety.reward]\nshortfall_weight = nan\n",
            "safety.reward.shortfall_weight = NaN: must be a finite number ≥ 0",
        ),
        (
            "[safety.shield]\nhold = -1.0\n",
            "safety.shield.hold = -1: must be a finite number ≥ 0",
        ),
    ];
    for (i, (text, expected)) in cases.iter().enumerate() {
        let file = scratch.file(&format!("c{i}.toml"), text);
        let output = auc(&["--config", &file, "config"]);
        assert!(!output.status.success(), "case {i} was accepted");
        let message = stderr(&output);
        assert!(
            message.contains(&format!("c{i}.toml")) && message.contains(expected),
            "case {i}: {message}"
        );
    }
}

#[test]
fn mujocos_compiler_warnings_show_only_when_asked_for() {
    // dm_control's cheetah XML sets `settotalmass`, which MuJoCo 3.17's compiler calls
    // deprecated.
    let quiet = auc(&["sim", "info", "--domain", "cheetah-run"]);
    assert!(quiet.status.success());
    assert_eq!(stderr(&quiet), "", "normal output is clean");
    let verbose = auc(&["-v", "sim", "info", "--domain", "cheetah-run"]);
    assert!(verbose.status.success());
    let message = stderr(&verbose);
    assert!(
        message.starts_with("auc: MuJoCo warning: ") && message.contains("settotalmass"),
        "{message}"
    );
    assert_eq!(verbose.stdout, quiet.stdout);
}

#[test]
fn every_error_a_user_can_cause_is_one_line_naming_what_and_why() {
    let scratch = Scratch::new("one-line");
    let unknown_key = scratch.file("unknown.toml", "seed = 1\n[swarm]\nn_sub_step = 3\n");
    let bad_toml = scratch.file("broken.toml", "[swarm\nseed = 1\n");
    let nan_actions = scratch.file("actions.json", "[[0,0,NaN,0,0,0]]");
    let state = scratch.file("state.json", &walker_state());
    let runs: [&[&str]; 5] = [
        &["--config", &unknown_key, "config"],
        &["--config", &bad_toml, "config"],
        &["sim", "info", "--domain", "humanoid-run"],
        &[
            "sim",
            "replay",
            "--domain",
            "walker-walk",
            "--state",
            &state,
            "--actions",
            &nan_actions,
        ],
        &[
            "policy",
            "eval",
            "--domain",
            "walker-walk",
            "--checkpoint",
            "/nonexistent",
            "--command-profile",
            &nan_actions,
        ],
    ];
    for args in runs {
        let output = auc(args);
        assert_eq!(output.status.code(), Some(1), "{args:?}");
        let message = stderr(&output);
        assert!(
            message.starts_with("auc: ") && message.ends_with('\n') && message.lines().count() == 1,
            "{args:?}: {message:?}"
        );
    }
    let message = stderr(&auc(&["--config", &unknown_key, "config"]));
    assert!(
        message.contains("unknown.toml: line 3 column 1: unknown field `n_sub_step`"),
        "{message}"
    );
}

#[test]
fn a_policy_file_whose_sizes_do_not_fit_is_refused_not_a_crash() {
    let scratch = Scratch::new("short-norm");
    let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies/walker-walk");
    for file in ["policy.json", "policy.safetensors", "config.toml"] {
        std::fs::copy(committed.join(file), scratch.0.join(file)).unwrap();
    }
    let json = scratch.0.join("policy.json");
    let mut policy: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    policy["norm"]["m2"].as_array_mut().unwrap().truncate(3);
    std::fs::write(&json, policy.to_string()).unwrap();
    let profile = scratch.file("profile.json", "[[0, 1.0]]");
    let output = eval_walker(
        scratch.0.to_str().unwrap(),
        &profile,
        &scratch.0.join("eval.json"),
    );
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let message = stderr(&output);
    assert!(
        message.contains("policy.json: norm.m2 has 3 entries, expected 25"),
        "{message}"
    );
}

/// The files under /dev/shm whose names start with `prefix`.
fn shm_files_starting(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

#[test]
fn the_learner_benchmark_reports_each_synthetic_task_named_and_refuses_an_unknown_one() {
    let output = auc(&[
        "bench",
        "learner",
        "--samples",
        "10",
        "--seeds",
        "1",
        "--iterations",
        "5",
        "--generators",
        "raw,bunched",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        text.contains("raw task, N = 10") && text.contains("bunched task, N = 10"),
        "{text}"
    );
    assert!(!text.contains("smooth task"), "{text}");
    let bad = auc(&["bench", "learner", "--generators", "smooth,jagged"]);
    assert!(!bad.status.success());
    assert!(stderr(&bad).contains("\"jagged\""), "{}", stderr(&bad));
}

#[test]
fn the_ipc_benchmark_runs_both_transports_between_two_processes_and_cleans_up() {
    let scratch = Scratch::new("bench-ipc");
    let json = scratch.0.join("ipc.json");
    let output = auc(&[
        "bench",
        "ipc",
        "--round-trips",
        "50",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        text.contains("iceoryx2 (shared memory)") && text.contains("Unix stream socket"),
        "{text}"
    );
    let figures: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for r in figures.as_array().unwrap() {
        assert_eq!(r["round_trips"], 50);
        assert!(r["median_us"].as_f64().unwrap() > 0.0);
        assert!(r["p99_us"].as_f64().unwrap() >= r["median_us"].as_f64().unwrap());
    }
    // This benchmark's own files, not those of another one running beside it.
    let run = text
        .split("(run ")
        .nth(1)
        .and_then(|rest| rest.split(')').next())
        .unwrap_or_else(|| panic!("no run name in {text}"));
    assert!(run.starts_with("bench-ipc-"), "{run}");
    let left = shm_files_starting(&format!("auc_{run}_"));
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn single_runs_the_swarm_pipeline_and_the_same_seed_gives_the_same_results_to_the_byte() {
    let scratch = Scratch::new("single");
    let config = scratch.file("quick.toml", &common::quick_learner());
    let run = |name: &str| {
        let dir = scratch.0.join(name);
        let output = auc(&[
            "--config",
            &config,
            "single",
            "--episodes",
            "2",
            "--seed",
            "4",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(output.status.success(), "{}", stderr(&output));
        let text = String::from_utf8_lossy(&output.stdout).into_owned();
        assert!(
            text.contains("episode 1:") && text.contains("results in"),
            "{text}"
        );
        dir
    };
    let (a, b) = (run("a"), run("b"));
    for file in [
        "results.json",
        "reference.json",
        "feedback.jsonl",
        "config.toml",
    ] {
        let (x, y) = (
            std::fs::read(a.join(file)).unwrap(),
            std::fs::read(b.join(file)).unwrap(),
        );
        assert!(x == y, "{file} differs between two runs of one seed");
    }
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("results.json")).unwrap()).unwrap();
    let episodes = results["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 2);
    assert_eq!(episodes[0]["reference_version"], 1);
    assert_eq!(episodes[1]["reference_version"], 2);
    let total: u64 = episodes
        .iter()
        .map(|e| e["feedback"].as_u64().unwrap())
        .sum();
    assert_eq!(results["feedback_total"], total);
    assert!(total > 0);
    assert_eq!(
        results["refused"],
        serde_json::json!({
            "malformed": 0, "unusable": 0, "rate_limited": 0, "learner_states": 0,
            "simulator": 0, "controller": 0, "user": 0, "requests": 0
        })
    );
    assert_eq!(
        results["feedback_by_source"],
        serde_json::json!({ "1": total })
    );
    // The report: the episodes' table and a plot per PDP of the last episode.
    let report = std::fs::read_to_string(a.join("report.md")).unwrap();
    assert!(report.contains("| 1 | v2 |"), "{report}");
    for i in 0..4 {
        let svg = std::fs::read_to_string(a.join(format!("pdp-{i}.svg"))).unwrap();
        // Target (black), reference (blue), applied (orange), measured (grey), one line each.
        assert!(svg.starts_with("<svg"), "pdp {i}");
        for colour in ["#000000", "#3B78C2", "#E08A1E", "#888888"] {
            assert!(
                svg.lines()
                    .any(|l| l.starts_with("<polyline") && l.contains(colour)),
                "pdp {i}: no line in {colour}"
            );
        }
        assert_eq!(
            svg,
            std::fs::read_to_string(b.join(format!("pdp-{i}.svg"))).unwrap(),
            "the same seed draws the same plot"
        );
        assert!(report.contains(&format!("(pdp-{i}.svg)")));
    }
    assert_eq!(
        report,
        std::fs::read_to_string(b.join("report.md")).unwrap()
    );
    // The log holds every feedback item the episodes counted.
    let logged = std::fs::read_to_string(a.join("feedback.jsonl"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(logged as u64, total);
    // A run never overwrites another; an unknown domain is named.
    let again = auc(&["single", "--out", a.to_str().unwrap()]);
    assert!(!again.status.success() && stderr(&again).contains("exists"));
    let unknown = auc(&[
        "single",
        "--domain",
        "walker-run",
        "--out",
        scratch.0.join("w").to_str().unwrap(),
    ]);
    assert!(
        !unknown.status.success() && stderr(&unknown).contains("walker-run"),
        "{}",
        stderr(&unknown)
    );
}

/// The committed behaviour policies, for runs started from this crate's folder.
fn policies() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../policies").to_string()
}

/// Runs `auc run` and `auc single` on the same work and checks that every file of the run
/// directory is the same, and that the processes left nothing in /dev/shm.
fn run_equals_single(domain: &str, episodes: u32, seed: u64) -> PathBuf {
    run_equals_single_with(domain, (episodes, seed), "")
}

/// [`run_equals_single`] with `extra` added to the tests' configuration: the run directory of
/// `auc single`.
fn run_equals_single_with(domain: &str, (episodes, seed): (u32, u64), extra: &str) -> PathBuf {
    let scratch = Scratch::new(&format!("run-{domain}-{}", extra.len()));
    let config = scratch.file("quick.toml", &(common::quick_learner() + extra));
    let go = |command: &str, name: &str| {
        let dir = scratch.0.join(name);
        let output = auc(&[
            "--config",
            &config,
            command,
            "--domain",
            domain,
            "--episodes",
            &episodes.to_string(),
            "--seed",
            &seed.to_string(),
            "--policies",
            &policies(),
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(output.status.success(), "{command}: {}", stderr(&output));
        (dir, String::from_utf8_lossy(&output.stdout).into_owned())
    };
    let (processes, text) = go("run", "processes");
    let (one, _) = go("single", "one");
    assert!(
        text.starts_with("run run-") && text.contains("results in"),
        "{text}"
    );
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["domain"], domain);
    assert_eq!(
        results["episodes"].as_array().unwrap().len(),
        episodes as usize
    );
    for file in [
        "results.json",
        "reference.json",
        "feedback.jsonl",
        "config.toml",
        "report.md",
        "pdp-0.svg",
    ] {
        let (x, y) = (
            std::fs::read(processes.join(file)).unwrap(),
            std::fs::read(one.join(file)).unwrap(),
        );
        assert!(
            x == y,
            "{domain}: {file} differs between auc run and auc single"
        );
    }
    assert!(
        !processes.join("nodes").exists(),
        "the nodes' scratch files are removed"
    );
    let run_id = text
        .split_whitespace()
        .nth(1)
        .unwrap()
        .trim_end_matches(':');
    let left = shm_files_starting(&format!("auc_{run_id}_"));
    assert!(left.is_empty(), "{left:?}");
    let kept = std::env::temp_dir().join(format!(
        "auc-kept-{domain}-{}-{}",
        extra.len(),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&kept);
    std::fs::rename(&one, &kept).unwrap();
    kept
}

#[test]
fn run_as_processes_gives_the_same_results_as_single_to_the_byte_and_leaves_no_shared_memory() {
    let _ = std::fs::remove_dir_all(run_equals_single("drone-swarm", 2, 6));
}

#[test]
fn behind_the_shield_run_equals_single_and_every_answer_is_about_pdps_at_least_their_defaults() {
    // A margin no swarm keeps (1 m drone–drone): the shield acts at every state, so every PDP
    // applied is at least its default, and the learner takes each direction relative to what
    // was applied — between processes as in one.
    let dir = run_equals_single_with(
        "drone-swarm",
        (2, 6),
        "[safety.shield]\nagents = 1.0\nobstacles = 1.0\nhold = 1.0\n",
    );
    let defaults = [1.2, 0.7, 1.0, 4.0];
    let log = std::fs::read_to_string(dir.join("feedback.jsonl")).unwrap();
    let mut directions = 0;
    for line in log.lines() {
        let record: serde_json::Value = serde_json::from_str(line).unwrap();
        let about = record["about"].as_object().cloned().unwrap_or_default();
        for (pdp, value) in about {
            let i: usize = pdp.parse().unwrap();
            let v = value.as_f64().unwrap();
            assert!(
                v >= defaults[i],
                "PDP {i}: a direction about {v} < {}",
                defaults[i]
            );
            directions += 1;
        }
    }
    assert!(directions > 0, "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn walker_walk_run_as_processes_gives_the_same_results_as_single_to_the_byte() {
    let _ = std::fs::remove_dir_all(run_equals_single("walker-walk", 1, 3));
}

#[test]
fn the_pipeline_benchmark_times_both_modes_on_the_same_work() {
    let scratch = Scratch::new("bench-pipeline");
    let config = scratch.file("quick.toml", &common::quick_learner());
    let json = scratch.0.join("pipeline.json");
    let output = auc(&[
        "--config",
        &config,
        "bench",
        "pipeline",
        "--episodes",
        "1",
        "--passes",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let figures: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let modes = figures.as_array().unwrap();
    assert_eq!(modes[0]["mode"], "run");
    assert_eq!(modes[1]["mode"], "single");
    assert_eq!(modes[0]["steps"], modes[1]["steps"], "the same work");
    assert!(
        modes
            .iter()
            .all(|m| m["median_steps_per_s"].as_f64().unwrap() > 0.0)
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
    // The PDPs the feedback named follow it in time (measured here: within 0.007 at every
    // requested time; a model that ignored time would sit near the feedback's mean, 1.35, and
    // be 0.35 off at t = 0).
    for (row, t) in [0.0, 5.5, 11.0, 20.25].iter().enumerate() {
        let a = 1.0 + 0.5 * (t / 10.0f64).sin();
        for (d, truth) in [(0, a), (2, 1.5 - 0.3 * a)] {
            assert!(
                (sut.mean[row][d] - truth).abs() < 0.02,
                "PDP {d} at {t} s: {} against {truth}",
                sut.mean[row][d]
            );
        }
    }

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
        (
            "{\"t\": 1, \"observed\": {\"0\": NaN}}\n",
            "line 1",
            "line 1 column 28: NaN is not a number JSON can hold",
        ),
        (
            "{\"t\": 1, \"observed\": {\"0\": 1.0}\n",
            "line 1",
            "EOF while parsing",
        ),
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
        assert_eq!(
            message.contains(NOT_FINITE),
            text.contains("NaN"),
            "case {i}: only a NaN is called one: {message}"
        );
        assert_eq!(
            message.matches(field).count(),
            1,
            "case {i}: the reason once: {message}"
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

#[test]
fn mrac_refuses_more_steps_than_it_can_hold_instead_of_running_out_of_memory() {
    let output = auc(&[
        "mrac",
        "--plant",
        "1,0.5",
        "--reference-model",
        "2,2",
        "--gamma",
        "1",
        "--input",
        "square:1:20",
        "--dt",
        "1e-3",
        "--t-end",
        "1e9",
    ]);
    assert!(!output.status.success());
    let message = stderr(&output);
    assert!(
        message.contains("is 1e12 steps; auc mrac records at most 1e6"),
        "{message}"
    );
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

    // Retraining from nothing, uninterrupted, writes the same policy to the byte as the run
    // that was stopped and resumed (what the README claims of the committed policies).
    let fresh = scratch.0.join("walker-fresh");
    let retrain = auc(&[
        "--config",
        &config,
        "train",
        "--domain",
        "walker-walk",
        "--steps",
        "1500",
        "--out",
        fresh.to_str().unwrap(),
    ]);
    assert!(retrain.status.success(), "{}", stderr(&retrain));
    for file in ["policy.safetensors", "policy.json"] {
        let a = std::fs::read(Path::new(out).join(file)).unwrap();
        let b = std::fs::read(fresh.join(file)).unwrap();
        assert!(
            a == b,
            "{file} differs between the resumed run and a fresh one"
        );
    }

    let profile = scratch.file("profile.json", "[[0, 0.5], [12.5, 1.5]]");
    let figures = scratch.0.join("eval.json");
    let eval = eval_walker(out, &profile, &figures);
    assert!(eval.status.success(), "{}", stderr(&eval));
    let table = String::from_utf8_lossy(&eval.stdout);
    assert!(
        table.contains("walker-walk: one 1000-step episode following")
            && table.contains("  mean |tracking error|")
            && table.contains("figures written to"),
        "{table}"
    );
    let result = read_figures(&figures);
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
    let again_figures = scratch.0.join("again.json");
    let again = eval_walker(exported.to_str().unwrap(), &profile, &again_figures);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(read_figures(&again_figures), result);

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
    let eval = eval_walker(out, &bad_profile, &figures);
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
    let figures = scratch.0.join("eval.json");
    let eval_swarm = |verbose: bool| {
        let mut args = vec![
            "policy",
            "eval",
            "--domain",
            "drone-swarm",
            "--checkpoint",
            out.to_str().unwrap(),
            "--episodes",
            "2",
            "--json",
            figures.to_str().unwrap(),
        ];
        if verbose {
            args.push("-v");
        }
        let eval = auc(&args);
        assert!(eval.status.success(), "{}", stderr(&eval));
        String::from_utf8(eval.stdout).unwrap()
    };
    // A person reads a short table; per-episode rows only with -v.
    let table = eval_swarm(false);
    assert!(
        table.contains("drone-swarm: 2 episodes (seeds 0 to 1), mean per episode")
            && table.contains("safety model")
            && table.contains("  steps under a minimum clearance")
            && !table.contains("per episode:"),
        "{table}"
    );
    assert!(table.lines().count() <= 10, "{table}");
    let verbose = eval_swarm(true);
    assert!(
        verbose.starts_with(&table[..table.find("figures written").unwrap()])
            && verbose.contains("safety model, per episode:")
            && verbose.contains("default PDPs, per episode:"),
        "{verbose}"
    );
    let result = read_figures(&figures);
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
    let walker = eval_walker(out.to_str().unwrap(), &profile, &figures);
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

#[test]
fn with_safety_enabled_the_safety_models_term_enters_the_learner_on_the_swarm_only_in_both_modes() {
    let scratch = Scratch::new("safety-run");
    let config = scratch.file(
        "safe.toml",
        &format!(
            "{}[safety]\nenabled = true\nlambda = 1.0\n",
            common::quick_learner()
        ),
    );
    let run = |name: &str, extra: &[&str]| {
        let dir = scratch.0.join(name);
        let mut args = vec!["single", "--episodes", "2", "--seed", "2"];
        args.extend_from_slice(extra);
        let policies = policies();
        args.extend_from_slice(&["--policies", &policies, "--out", dir.to_str().unwrap()]);
        let output = auc(&args);
        (output, dir)
    };
    let quick = scratch.file("quick.toml", &common::quick_learner());
    let (plain, a) = run("plain", &["--config", &quick]);
    assert!(plain.status.success(), "{}", stderr(&plain));
    let (safe, b) = run("safe", &["--config", &config]);
    assert!(safe.status.success(), "{}", stderr(&safe));
    // The first episode flies the reference fitted before the term; the second the one after.
    // That the term pulls the trajectory towards the safe values (its direction) is
    // learner/tests/model.rs's `the_safety_term_pulls_the_trajectory_towards_safe_values`;
    // here, that the pipeline hands the safety model's values to the learner at all.
    let reference = |dir: &Path| std::fs::read_to_string(dir.join("reference.json")).unwrap();
    assert_ne!(
        reference(&a),
        reference(&b),
        "the term changed the reference"
    );
    // The controller sends p_safe at its anchor states and the learner waits for nothing it
    // does not hold: as processes, the same run to the byte.
    let processes = scratch.0.join("safe-processes");
    let policies = policies();
    let output = auc(&[
        "--config",
        &config,
        "run",
        "--episodes",
        "2",
        "--seed",
        "2",
        "--policies",
        &policies,
        "--out",
        processes.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    for file in ["results.json", "reference.json", "feedback.jsonl"] {
        assert_eq!(
            std::fs::read(b.join(file)).unwrap(),
            std::fs::read(processes.join(file)).unwrap(),
            "{file}"
        );
    }
    let (walker, _) = run("walker", &["--config", &config, "--domain", "walker-walk"]);
    assert!(!walker.status.success());
    assert!(
        stderr(&walker).contains("the drone swarm's"),
        "{}",
        stderr(&walker)
    );
}
