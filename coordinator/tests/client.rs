//! A person's client on a running pipeline (`auc client`, `auc runs`), and a run that ends
//! cleanly on Ctrl-C and keeps its pace under a flood of feedback. Every `auc` runs under the
//! watchdog; nothing asserts wall-clock time.

#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{output_within, stderr, watchdog_limit};

/// A scratch folder with its own registry of running pipelines.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("auc-client-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("runs")).unwrap();
        Self(dir)
    }

    fn command(&self, args: &[&str]) -> Command {
        let mut command = Command::new(env!("CARGO_BIN_EXE_auc"));
        command.args(args).env("AUC_RUNS_DIR", self.0.join("runs"));
        command
    }

    fn auc(&self, args: &[&str]) -> Output {
        output_within(self.command(args), watchdog_limit())
    }

    /// Starts `auc run ARGS --out <scratch>/run` in the background.
    fn start(&self, args: &[&str]) -> (Child, PathBuf) {
        let out = self.0.join("run");
        let mut all = vec!["run"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--out", out.to_str().unwrap()]);
        let child = self
            .command(&all)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        (child, out)
    }

    /// The id of the running pipeline writing to `dir`, once `auc runs` lists it.
    fn run_id(&self, dir: &Path) -> String {
        let dir = std::fs::canonicalize(dir.parent().unwrap())
            .unwrap()
            .join(dir.file_name().unwrap());
        let deadline = Instant::now() + watchdog_limit();
        loop {
            let runs = self.auc(&["runs"]);
            let text = String::from_utf8_lossy(&runs.stdout).into_owned();
            if let Some(line) = text.lines().find(|l| l.ends_with(dir.to_str().unwrap())) {
                return line.split_whitespace().next().unwrap().to_string();
            }
            assert!(
                Instant::now() < deadline,
                "watchdog: the run never registered"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Waits for `child` to end under the watchdog.
fn finish(mut child: Child) -> Output {
    let deadline = Instant::now() + watchdog_limit();
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("watchdog: the run did not end");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn results(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap()
}

fn shm_files(run: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&format!("auc_{run}_")))
                .collect()
        })
        .unwrap_or_default()
}

/// `X at t = 4.00 s: 1.2000 → 1.5800 (reference v2)` → (1.2, 1.58).
fn moved(text: &str, name: &str) -> (f64, f64) {
    let line = text
        .lines()
        .find(|l| l.starts_with(&format!("{name} at t")))
        .unwrap_or_else(|| panic!("no line on {name}: {text}"));
    let values = line.split(": ").nth(1).unwrap();
    let mut numbers = values.split(" → ");
    let before: f64 = numbers.next().unwrap().parse().unwrap();
    let after: f64 = numbers
        .next()
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    (before, after)
}

#[test]
fn a_client_attached_mid_run_moves_the_next_reference_the_way_it_said() {
    let scratch = Scratch::new("send");
    let (run, dir) = scratch.start(&["--user", "none", "--episodes", "1", "--pace", "2"]);
    let id = scratch.run_id(&dir);
    let sent = scratch.auc(&[
        "client",
        "--run",
        &id,
        "--send",
        "t=6 T_CA=+ T_OR=-",
        "--follow",
    ]);
    assert!(sent.status.success(), "{}", stderr(&sent));
    let text = String::from_utf8_lossy(&sent.stdout).into_owned();
    assert!(
        text.starts_with("accepted: feedback on T_CA, T_OR at t = 6.00 s"),
        "{text}"
    );
    let (before, after) = moved(&text, "T_CA");
    assert!(after > before, "T_CA=+ moved it {before} → {after}");
    let (before, after) = moved(&text, "T_OR");
    assert!(after < before, "T_OR=- moved it {before} → {after}");
    // Bad words are refused here, naming the problem, and nothing is sent.
    let bad = scratch.auc(&["client", "--run", &id, "--send", "T_XX=+"]);
    assert!(!bad.status.success());
    assert!(
        stderr(&bad).contains("\"T_XX\" is not a PDP of this run (its PDPs: T_CA, T_CR, T_OR, N)"),
        "{}",
        stderr(&bad)
    );
    let bad = scratch.auc(&["client", "--run", &id, "--send", "T_CA=2+"]);
    assert!(!bad.status.success() && stderr(&bad).contains("say +, - or ="));
    let ended = finish(run);
    assert!(
        ended.status.success(),
        "{}",
        String::from_utf8_lossy(&ended.stderr)
    );
    // The run counted the one item it took in; it is in the log; the run is listed no more.
    assert_eq!(results(&dir)["feedback_total"], 1);
    let log = std::fs::read_to_string(dir.join("feedback.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 1, "{log}");
    let runs = scratch.auc(&["runs"]);
    assert!(
        runs.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&runs.stdout)
    );
    let gone = scratch.auc(&["client", "--run", &id, "--status"]);
    assert!(!gone.status.success() && stderr(&gone).contains("no running pipeline"));
}

/// `(episode, step)` of run `id` now, from `auc client --status`.
fn where_now(scratch: &Scratch, id: &str) -> (u64, u64) {
    let status = scratch.auc(&["client", "--run", id, "--status"]);
    assert!(status.status.success(), "{}", stderr(&status));
    let text = String::from_utf8_lossy(&status.stdout).into_owned();
    let after = |key: &str| -> u64 {
        text.split(key)
            .nth(1)
            .and_then(|t| t.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no {key:?} in {text}"))
    };
    (after("episode "), after("step "))
}

fn step_now(scratch: &Scratch, id: &str) -> u64 {
    where_now(scratch, id).1
}

#[test]
fn pausing_from_a_client_holds_the_simulator_and_resuming_lets_it_go_on() {
    let scratch = Scratch::new("pause");
    let (run, dir) = scratch.start(&["--user", "none", "--episodes", "1", "--pace", "1"]);
    let id = scratch.run_id(&dir);
    let paused = scratch.auc(&["client", "--run", &id, "--pause"]);
    assert!(paused.status.success(), "{}", stderr(&paused));
    std::thread::sleep(Duration::from_millis(500));
    let held = step_now(&scratch, &id);
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(
        step_now(&scratch, &id),
        held,
        "the simulator stepped while paused"
    );
    let resumed = scratch.auc(&["client", "--run", &id, "--resume"]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    let deadline = Instant::now() + watchdog_limit();
    while step_now(&scratch, &id) == held {
        assert!(Instant::now() < deadline, "watchdog: the run never resumed");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(finish(run).status.success());
}

#[test]
fn sigint_ends_the_run_and_leaves_nothing_in_shared_memory() {
    let scratch = Scratch::new("sigint");
    let (run, dir) = scratch.start(&["--episodes", "3", "--pace", "1"]);
    let id = scratch.run_id(&dir);
    // Let the episode get going, then Ctrl-C the coordinator.
    let _ = step_now(&scratch, &id);
    let pid = run.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .unwrap()
            .success()
    );
    let ended = finish(run);
    assert_eq!(
        ended.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&ended.stderr)
    );
    assert!(String::from_utf8_lossy(&ended.stderr).contains("stopped by SIGINT"));
    assert_eq!(shm_files(&id), Vec::<String>::new());
    assert!(scratch.auc(&["runs"]).stdout.is_empty());
    // What was taken in before the interruption is in the log.
    assert!(dir.join("feedback.jsonl").exists());
}

#[test]
fn a_flood_of_feedback_is_rate_limited_and_counted_and_the_run_goes_on() {
    use auc_ipc::link::{FEEDBACK, Link, ipc};
    use auc_ipc::message::{Feedback, Said};
    let scratch = Scratch::new("flood");
    let (run, dir) = scratch.start(&["--user", "none", "--episodes", "1", "--pace", "4"]);
    let id = scratch.run_id(&dir);
    let _ = step_now(&scratch, &id);
    let link = Link::<ipc::Service>::join(&id, "flood").unwrap();
    let outbox = link.outbox(&FEEDBACK).unwrap();
    let began = Instant::now();
    for k in 0..10_000u64 {
        let f = Feedback::new(1, (77, k), (0, 5.0), &[(0, Said::Increase)]).unwrap();
        outbox.send(f).unwrap();
    }
    drop(outbox);
    drop(link);
    let flooded = Instant::now();
    let ended = finish(run);
    // A figure for the README, not a check: the paced episode's remaining wall time.
    eprintln!(
        "flood: sent in {:?}; the run ended {:?} after it",
        flooded - began,
        flooded.elapsed()
    );
    assert!(
        ended.status.success(),
        "{}",
        String::from_utf8_lossy(&ended.stderr)
    );
    let r = results(&dir);
    // One item of the flood is taken in; of the rest, all that reached the learner (its queue
    // holds 1024) are refused as too soon after it, and counted.
    assert_eq!(r["feedback_total"], 1, "{r}");
    let refused = r["refused"][2].as_u64().unwrap();
    assert!(refused >= 1000, "{r}");
    // The episode ran to its end.
    assert!(r["episodes"][0]["steps"].as_u64().unwrap() > 300, "{r}");
}

/// The pid of run `id`'s `role` process (`sim run`, `learner`, …).
fn child_pid(id: &str, role: &str) -> String {
    let deadline = Instant::now() + watchdog_limit();
    loop {
        let found = Command::new("pgrep")
            .args(["-f", &format!("auc.* {role} --run {id} ")])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&found.stdout).into_owned();
        if let Some(pid) = text.split_whitespace().next() {
            return pid.to_string();
        }
        assert!(
            Instant::now() < deadline,
            "watchdog: no {role} process of {id}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Kills `role` of a 3-episode run of seed 4 in its second episode and checks that the run
/// ends as an undisturbed `auc single` of the same seed, byte for byte.
fn killed_mid_run_ends_as_undisturbed(role: &str, (domain, episodes): (&str, &str)) {
    let scratch = Scratch::new(&format!("kill-{}", role.replace(' ', "-")));
    let calm = scratch.0.join("calm");
    let policies = concat!(env!("CARGO_MANIFEST_DIR"), "/../policies");
    let common = [
        "--domain",
        domain,
        "--episodes",
        episodes,
        "--seed",
        "4",
        "--policies",
        policies,
    ];
    let mut single = vec!["single"];
    single.extend_from_slice(&common);
    single.extend_from_slice(&["--out", calm.to_str().unwrap()]);
    let undisturbed = scratch.auc(&single);
    assert!(undisturbed.status.success(), "{}", stderr(&undisturbed));
    let mut run_args = common.to_vec();
    run_args.extend_from_slice(&["--pace", "8"]);
    let (run, dir) = scratch.start(&run_args);
    let id = scratch.run_id(&dir);
    while where_now(&scratch, &id).0 < 1 {
        std::thread::sleep(Duration::from_millis(100));
    }
    let pid = child_pid(&id, role);
    assert!(
        Command::new("kill")
            .args(["-9", &pid])
            .status()
            .unwrap()
            .success()
    );
    let ended = finish(run);
    let err = String::from_utf8_lossy(&ended.stderr).into_owned();
    assert!(ended.status.success(), "{err}");
    let name = role.split_whitespace().next().unwrap();
    assert!(err.contains(&format!("the {name} process died")), "{err}");
    // Nothing acknowledged is lost, nothing is taken twice: the same log, the same figures.
    for file in [
        "results.json",
        "feedback.jsonl",
        "reference.json",
        "report.md",
    ] {
        let (a, b) = (
            std::fs::read(calm.join(file)).unwrap(),
            std::fs::read(dir.join(file)).unwrap(),
        );
        assert!(a == b, "{role}: {file} differs from the undisturbed run's");
    }
    assert_eq!(shm_files(&id), Vec::<String>::new());
}

#[test]
fn a_learner_killed_mid_run_is_restarted_and_the_run_ends_as_an_undisturbed_one() {
    killed_mid_run_ends_as_undisturbed("learner", ("drone-swarm", "3"));
}

#[test]
fn a_simulator_killed_mid_run_is_restarted_from_its_journal_and_the_run_ends_as_an_undisturbed_one()
{
    killed_mid_run_ends_as_undisturbed("sim run", ("drone-swarm", "3"));
}

#[test]
fn a_controller_killed_mid_run_is_restarted_from_its_journal_with_the_same_gains() {
    // The walker's velocity loop adapts: a controller restarted without its journal would
    // command differently from then on.
    killed_mid_run_ends_as_undisturbed("controller", ("walker-walk", "2"));
}

#[test]
fn a_user_killed_mid_run_is_restarted_from_the_journals_and_says_the_same() {
    // The walker's user perceives over half a second and asks at drawn times: a restarted
    // user that had not watched every state again would say other things.
    killed_mid_run_ends_as_undisturbed("user", ("walker-walk", "2"));
}

#[test]
fn a_node_that_keeps_dying_ends_the_run_with_an_error_naming_it() {
    let scratch = Scratch::new("keeps-dying");
    let (run, dir) = scratch.start(&["--episodes", "3", "--pace", "2"]);
    let id = scratch.run_id(&dir);
    // Four deaths: three restarts, then the run gives up.
    for _ in 0..4 {
        let _ = step_now(&scratch, &id);
        let pid = child_pid(&id, "learner");
        let _ = Command::new("kill").args(["-9", &pid]).status();
        // The next learner is a new process.
        let deadline = Instant::now() + watchdog_limit();
        while Command::new("kill")
            .args(["-0", &pid])
            .status()
            .unwrap()
            .success()
        {
            assert!(Instant::now() < deadline, "watchdog");
            std::thread::sleep(Duration::from_millis(20));
        }
        if scratch.auc(&["runs"]).stdout.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    let ended = finish(run);
    let err = String::from_utf8_lossy(&ended.stderr).into_owned();
    assert!(!ended.status.success(), "{err}");
    assert!(err.contains("restarted it (3 of 3 restarts)"), "{err}");
    assert!(err.contains("the learner process failed"), "{err}");
    assert_eq!(shm_files(&id), Vec::<String>::new());
}
