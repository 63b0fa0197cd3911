//! A person's client on a running pipeline (`auc client`, `auc runs`), and a run that ends
//! cleanly on Ctrl-C and keeps its pace under a flood of feedback. Every `auc` runs under the
//! watchdog; nothing asserts wall-clock time, and no outcome waits on a sleep: each test waits
//! for the event it is about (a registration, a pause taking hold, an episode ending), each
//! wait under its own deadline. Tests that need the learner to answer quickly say so with
//! [`quick_learner`] instead of depending on the default's speed.

#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{Scratch, finish, finish_ok, patience, quick_learner, results, stderr, wait_until};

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
    let scratch = Scratch::new("send").with_config(&quick_learner());
    let (run, dir) = scratch.start(&["--user", "none", "--episodes", "1", "--pace", "2"]);
    let id = scratch.run_id(&dir);
    // Held while the bad words are tried, so the run is still there to refuse them.
    let paused = scratch.auc(&["client", "--run", &id, "--pause"]);
    assert!(paused.status.success(), "{}", stderr(&paused));
    // Bad words are refused here, naming the problem, and nothing is sent.
    let bad = scratch.auc(&["client", "--run", &id, "--send", "T_XX=+"]);
    assert!(!bad.status.success());
    assert!(
        stderr(&bad).contains("\"T_XX\" is not a PDP of this run (its PDPs: T_CA, T_CR, T_OR, N)"),
        "{}",
        stderr(&bad)
    );
    let bad = scratch.auc(&["client", "--run", &id, "--send", "T_CA=2+"]);
    assert!(
        !bad.status.success() && stderr(&bad).contains("say +, - or ="),
        "{}",
        stderr(&bad)
    );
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
    assert!(
        text.lines()
            .any(|l| l.starts_with("reference v") && l.ends_with("ms after the feedback was sent")),
        "{text}"
    );
    let resumed = scratch.auc(&["client", "--run", &id, "--resume"]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    finish_ok(run);
    // The run counted the one item it took in, and nothing it refused; it is in the log; the
    // run is listed no more.
    let r = results(&dir);
    assert_eq!(r["feedback_total"], 1, "{r}");
    assert_eq!(r["episodes"][0]["feedback"], 1, "{r}");
    assert_eq!(r["refused"]["malformed"], 0, "{r}");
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
    let scratch = Scratch::new("pause").with_config(&quick_learner());
    let (run, dir) = scratch.start(&["--user", "none", "--episodes", "1", "--pace", "1"]);
    let id = scratch.run_id(&dir);
    // Under way first, so that a held step means the pause, not a run yet to start.
    let first = step_now(&scratch, &id);
    wait_until("the run got going", || step_now(&scratch, &id) > first);
    // `--pause` returns once the coordinator has passed the pause on; the simulator takes it
    // when it next looks at its controls: the step stops moving.
    let paused = scratch.auc(&["client", "--run", &id, "--pause"]);
    assert!(paused.status.success(), "{}", stderr(&paused));
    let mut held = step_now(&scratch, &id);
    wait_until("the pause took hold", || {
        let now = step_now(&scratch, &id);
        std::mem::replace(&mut held, now) == now
    });
    // Held: however long it is looked at (a paced simulator steps every 20-50 ms).
    for _ in 0..10 {
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(
            step_now(&scratch, &id),
            held,
            "the simulator stepped while paused"
        );
    }
    let resumed = scratch.auc(&["client", "--run", &id, "--resume"]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    wait_until("the run resumed", || step_now(&scratch, &id) > held);
    assert!(finish(run).status.success());
}

#[test]
fn sigint_ends_the_run_and_leaves_nothing_in_shared_memory_and_other_signals_do_not() {
    let scratch = Scratch::new("sigint").with_config(&quick_learner());
    let (run, dir) = scratch.start(&["--episodes", "3", "--pace", "4"]);
    let id = scratch.run_id(&dir);
    // Once the first episode's feedback is in (the second episode has begun), Ctrl-C the
    // coordinator.
    wait_until("the second episode under way", || {
        let (episode, step) = where_now(&scratch, &id);
        episode >= 1 && step >= 10
    });
    // Signals other than SIGINT and SIGTERM cut a WaitSet's wait short too (iceoryx2 catches
    // a dozen): the run goes on through them.
    let pid = run.id().to_string();
    signal("-CONT", &pid);
    signal("-USR1", &pid);
    let (episode, step) = where_now(&scratch, &id);
    wait_until("the run going on after SIGCONT and SIGUSR1", || {
        where_now(&scratch, &id) >= (episode, step + 5)
    });
    signal("-INT", &pid);
    let ended = finish(run);
    assert_eq!(
        ended.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&ended.stderr)
    );
    let err = String::from_utf8_lossy(&ended.stderr).into_owned();
    assert!(err.contains("stopped by SIGINT"), "{err}");
    assert_eq!(shm_files(&id), Vec::<String>::new());
    assert!(scratch.auc(&["runs"]).stdout.is_empty());
    // What was taken in before the interruption is in the log: the first episode's items.
    let log = std::fs::read_to_string(dir.join("feedback.jsonl")).unwrap();
    assert!(
        log.lines().any(|l| l.contains("\"from\":[1,")),
        "no item of the first episode in the log: {log}"
    );
}

#[test]
fn a_client_still_attached_when_the_run_ends_keeps_its_shared_memory_and_removes_it_as_it_leaves() {
    let scratch = Scratch::new("attached").with_config(&quick_learner());
    let (run, dir) = scratch.start(&["--episodes", "1", "--user", "none"]);
    let id = scratch.run_id(&dir);
    let client = auc_coordinator::commands::client::attach(&id).unwrap();
    let states = client.inbox(&auc_ipc::link::SIM_STATE).unwrap();
    let ended = finish(run);
    let err = String::from_utf8_lossy(&ended.stderr).into_owned();
    assert!(ended.status.success(), "{err}");
    assert!(
        err.contains("1 client node(s) still attached"),
        "the coordinator did not leave the memory to the client: {err}"
    );
    assert!(dir.join("results.json").exists());
    // The client can still read what the run published; the run's node bookkeeping is there.
    assert!(states.receive().is_ok());
    assert!(!shm_files(&id).is_empty());
    drop(states);
    drop(client);
    assert_eq!(shm_files(&id), Vec::<String>::new());
}

#[test]
fn sigterm_ends_the_run_as_sigint_does_and_says_which_signal_it_was() {
    let scratch = Scratch::new("sigterm").with_config(&quick_learner());
    let (run, dir) = scratch.start(&["--episodes", "2", "--pace", "4"]);
    let id = scratch.run_id(&dir);
    wait_until("the first episode under way", || {
        where_now(&scratch, &id) >= (0, 10)
    });
    signal("-TERM", &run.id().to_string());
    let ended = finish(run);
    let err = String::from_utf8_lossy(&ended.stderr).into_owned();
    assert_eq!(ended.status.code(), Some(130), "{err}");
    assert!(err.contains("stopped by SIGTERM"), "{err}");
    assert_eq!(shm_files(&id), Vec::<String>::new());
}

/// A sender straight onto a run's feedback topic, kept until the run has ended: a sample lives
/// in its publisher's memory, and a publisher dropped too soon takes with it what the learner
/// has not yet read.
struct Flooder {
    outbox: auc_ipc::link::Outbox<auc_ipc::link::ipc::Service, auc_ipc::message::Feedback>,
    _link: auc_ipc::link::Link<auc_ipc::link::ipc::Service>,
}

impl Flooder {
    fn new(id: &str) -> Self {
        use auc_ipc::link::{FEEDBACK, Link, ipc};
        let link = Link::<ipc::Service>::join(id, "flood").unwrap();
        Self {
            outbox: link.outbox(&FEEDBACK).unwrap(),
            _link: link,
        }
    }

    /// Sends messages of source `source` with `sequences`, message `k` about moment `at(k)`
    /// of episode 0.
    fn send(&self, source: u64, sequences: std::ops::Range<u64>, at: impl Fn(u64) -> f64) {
        use auc_ipc::message::{Direction, Feedback, Preference};
        for k in sequences {
            let f = Feedback::new(
                1,
                (source, k),
                (0, at(k)),
                &[(0, Preference::Direction(Direction::Increase))],
            )
            .unwrap();
            self.outbox.send(f).unwrap();
        }
    }
}

/// Runs a one-episode pipeline with no simulated user under `config`, floods it through
/// `send`, and returns its results once it has ended.
fn flooded(
    name: &str,
    config: &str,
    send: impl FnOnce(&Scratch, &str, &Flooder),
) -> serde_json::Value {
    let scratch = Scratch::new(name).with_config(config);
    let (run, dir) = scratch.start(&["--user", "none", "--episodes", "1", "--pace", "4"]);
    let id = scratch.run_id(&dir);
    let _ = step_now(&scratch, &id);
    let flooder = Flooder::new(&id);
    send(&scratch, &id, &flooder);
    let ended = finish(run);
    drop(flooder);
    assert!(
        ended.status.success(),
        "{}",
        String::from_utf8_lossy(&ended.stderr)
    );
    let r = results(&dir);
    // The episode ran to its end.
    assert!(r["episodes"][0]["steps"].as_u64().unwrap() > 300, "{r}");
    r
}

#[test]
fn a_flood_of_feedback_is_rate_limited_and_counted_and_the_run_goes_on() {
    let r = flooded("flood", &quick_learner(), |_, _, flooder| {
        flooder.send(77, 0..10_000, |_| 5.0);
    });
    // One item of the flood is taken in (a source's burst is one); of the rest, all that
    // reached the learner (its queue holds 1024: at least that many do) are refused as over
    // the rate limit, and counted as such — a check each, not a fit.
    assert_eq!(r["feedback_total"], 1, "{r}");
    assert_eq!(
        r["feedback_by_source"],
        serde_json::json!({ "77": 1 }),
        "{r}"
    );
    let limited = r["refused"]["rate_limited"].as_u64().unwrap();
    assert!((1023..10_000).contains(&limited), "{r}");
    assert_eq!(r["refused"]["malformed"], 0, "{r}");
}

#[test]
fn a_learner_killed_while_a_flood_is_queued_counts_what_it_took_as_an_undisturbed_one() {
    // The learner is killed once the flood's one item is in the log (while it fits it, the
    // rest queued): the restarted learner counts the item from the log, and the run's counts
    // of what was taken in are the undisturbed run's. (Messages queued for the dead process
    // are gone with it: the flood's sender does not send again, so fewer are refused.)
    let r = flooded("flood-kill", &quick_learner(), |scratch, id, flooder| {
        flooder.send(77, 0..10_000, |_| 5.0);
        let dir = scratch.0.join("run");
        wait_until("the flood's item in the log", || {
            !log_lines(&dir).is_empty()
        });
        kill9(&child_pid(id, "learner"));
    });
    assert_eq!(r["feedback_total"], 1, "{r}");
    assert_eq!(
        r["feedback_by_source"],
        serde_json::json!({ "77": 1 }),
        "{r}"
    );
    assert_eq!(r["episodes"][0]["feedback"], 1, "{r}");
    assert!(
        r["refused"]["rate_limited"].as_u64().unwrap() < 10_000,
        "{r}"
    );
}

#[test]
fn a_flood_alternating_between_two_moments_is_held_to_the_rate() {
    // A burst of 2 per source at 1 item per s. The first item, about 3 s, is taken in
    // before the flood (which of a flood's messages reach the learner depends on when its
    // queue overflows: had the first it saw been about 4 s, the clock would never have been
    // at 3 s to refill from); then, whichever reach it, one more of the burst and the one
    // the move to 4 s refills are taken, and nothing else: the clock does not go back.
    let config = format!("{}feedback_burst = 2\nfeedback_rate = 1\n", quick_learner());
    let r = flooded("alternating", &config, |scratch, _, flooder| {
        flooder.send(78, 0..1, |_| 3.0);
        let dir = scratch.0.join("run");
        wait_until("the first item in the log", || !log_lines(&dir).is_empty());
        flooder.send(78, 1..4000, |k| if k % 2 == 0 { 3.0 } else { 4.0 });
    });
    assert_eq!(r["feedback_total"], 3, "{r}");
    let limited = r["refused"]["rate_limited"].as_u64().unwrap();
    assert!((1021..4000).contains(&limited), "{r}");
}

#[test]
fn fifty_clients_are_held_to_the_rate_over_every_source() {
    // Each `auc client --send` is a source of its own, with a full bucket: the common bucket
    // (3 items at once) is what holds them.
    let config = format!(
        "{}feedback_burst_all = 3\nfeedback_rate_all = 1\n",
        quick_learner()
    );
    let r = flooded("fifty", &config, |scratch, id, _| {
        // Held, so all fifty speak about one moment of a run that is still there.
        let paused = scratch.auc(&["client", "--run", id, "--pause"]);
        assert!(paused.status.success(), "{}", stderr(&paused));
        // Six at a time: a run's topics take so many clients at once (a subscriber's queue
        // is reserved per subscriber).
        let mut outputs: Vec<Output> = Vec::new();
        for wave in (0..50).collect::<Vec<_>>().chunks(6) {
            let clients: Vec<_> = wave
                .iter()
                .map(|_| {
                    scratch
                        .command(&["client", "--run", id, "--send", "t=6 T_CA=+"])
                        .stdin(Stdio::null())
                        .stdout(Stdio::piped())
                        .stderr(Stdio::piped())
                        .spawn()
                        .unwrap()
                })
                .collect();
            outputs.extend(clients.into_iter().map(finish));
        }
        let accepted = outputs.iter().filter(|o| o.status.success()).count();
        let limited = outputs
            .iter()
            .filter(|o| stderr(o).contains("over its rate limit"))
            .count();
        assert_eq!((accepted, limited), (3, 47));
        let resumed = scratch.auc(&["client", "--run", id, "--resume"]);
        assert!(resumed.status.success(), "{}", stderr(&resumed));
    });
    assert_eq!(r["feedback_total"], 3, "{r}");
    assert_eq!(r["refused"]["rate_limited"], 47, "{r}");
}

/// The pid of run `id`'s `role` process (`sim run`, `learner`, …).
fn child_pid(id: &str, role: &str) -> String {
    let deadline = Instant::now() + patience();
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

/// Sends process `pid` signal `signal` (`-9`, `-INT`).
fn signal(signal: &str, pid: &str) {
    assert!(
        Command::new("kill")
            .args([signal, pid])
            .status()
            .unwrap()
            .success(),
        "kill {signal} {pid}"
    );
}

/// Kills process `pid` with SIGKILL.
fn kill9(pid: &str) {
    signal("-9", pid);
}

/// The run directory files that must be the undisturbed run's, byte for byte.
const SAME_FILES: [&str; 4] = [
    "results.json",
    "feedback.jsonl",
    "reference.json",
    "report.md",
];

/// Checks that run directory `dir` holds `calm`'s files, byte for byte.
fn assert_same_run(calm: &Path, dir: &Path, what: &str) {
    for file in SAME_FILES {
        let (a, b) = (
            std::fs::read(calm.join(file)).unwrap(),
            std::fs::read(dir.join(file)).unwrap(),
        );
        assert!(a == b, "{what}: {file} differs from the undisturbed run's");
    }
}

/// Kills `role` of a 3-episode run of seed 4 in its second episode and checks that the run
/// ends as an undisturbed `auc single` of the same seed, byte for byte.
fn killed_mid_run_ends_as_undisturbed(role: &str, (domain, episodes): (&str, &str)) {
    let scratch =
        Scratch::new(&format!("kill-{}", role.replace(' ', "-"))).with_config(&quick_learner());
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
    wait_until("the second episode", || where_now(&scratch, &id).0 >= 1);
    kill9(&child_pid(&id, role));
    let ended = finish(run);
    let err = String::from_utf8_lossy(&ended.stderr).into_owned();
    assert!(ended.status.success(), "{err}");
    let name = role.split_whitespace().next().unwrap();
    assert!(err.contains(&format!("the {name} process died")), "{err}");
    // Nothing acknowledged is lost, nothing is taken twice: the same log, the same figures.
    assert_same_run(&calm, &dir, role);
    assert_eq!(shm_files(&id), Vec::<String>::new());
}

#[test]
fn a_learner_killed_mid_run_is_restarted_and_the_run_ends_as_an_undisturbed_one() {
    // On the swarm: behind its shield the learner takes a direction relative to the PDPs the
    // plant applied, and the states sent while no learner ran are read back from the
    // simulator's journal.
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
    // Episodes enough that the run cannot end before the fourth death.
    let scratch = Scratch::new("keeps-dying").with_config(&quick_learner());
    let (run, dir) = scratch.start(&["--episodes", "20", "--pace", "2"]);
    let id = scratch.run_id(&dir);
    // Four deaths: three restarts, then the run gives up.
    // Four deaths: three restarts, then the run gives up. A run that ends sooner says why in
    // its messages, checked below.
    let listed = || !scratch.auc(&["runs"]).stdout.is_empty();
    for _ in 0..4 {
        let mut pid = None;
        wait_until("a learner process, or the run's end", || {
            let found = Command::new("pgrep")
                .args(["-f", &format!("auc.* learner --run {id} ")])
                .output()
                .unwrap();
            pid = String::from_utf8_lossy(&found.stdout)
                .split_whitespace()
                .next()
                .map(str::to_string);
            pid.is_some() || !listed()
        });
        let Some(pid) = pid else { break };
        let _ = Command::new("kill").args(["-9", &pid]).status();
        // The next learner is a new process (the old one gone, reaped by the coordinator).
        wait_until("the killed learner was reaped", || {
            !Command::new("kill")
                .args(["-0", &pid])
                .stderr(Stdio::null())
                .status()
                .unwrap()
                .success()
        });
        if !listed() {
            break;
        }
    }
    let ended = finish(run);
    let err = String::from_utf8_lossy(&ended.stderr).into_owned();
    assert!(!ended.status.success(), "{err}");
    assert!(err.contains("restarted it (3 of 3 restarts)"), "{err}");
    assert!(err.contains("the learner process failed"), "{err}");
    assert_eq!(shm_files(&id), Vec::<String>::new());
}

#[test]
fn runs_at_once_keep_to_themselves_and_one_interrupted_leaves_the_others_be() {
    let scratch = Scratch::new("at-once").with_config(&quick_learner());
    let seeds = ["5", "6"];
    for seed in seeds {
        let calm = scratch.0.join(format!("calm-{seed}"));
        let single = scratch.auc(&[
            "single",
            "--episodes",
            "2",
            "--seed",
            seed,
            "--out",
            calm.to_str().unwrap(),
        ]);
        assert!(single.status.success(), "{}", stderr(&single));
    }
    let runs: Vec<(Child, PathBuf, String)> = seeds
        .iter()
        .map(|seed| {
            let (child, dir) = scratch.start_in(
                &format!("run-{seed}"),
                &["--episodes", "2", "--seed", seed, "--pace", "4"],
            );
            let id = scratch.run_id(&dir);
            (child, dir, id)
        })
        .collect();
    // Held, so that neither can end while the third comes and goes.
    for (_, _, id) in &runs {
        let paused = scratch.auc(&["client", "--run", id, "--pause"]);
        assert!(paused.status.success(), "{}", stderr(&paused));
    }
    let (third, third_dir) =
        scratch.start_in("run-7", &["--episodes", "3", "--seed", "7", "--pace", "1"]);
    let third_id = scratch.run_id(&third_dir);
    let _ = step_now(&scratch, &third_id);
    signal("-INT", &third.id().to_string());
    assert_eq!(finish(third).status.code(), Some(130));
    assert_eq!(shm_files(&third_id), Vec::<String>::new());
    // The other two are still there, listed, answering, their shared memory in place.
    let listed = String::from_utf8_lossy(&scratch.auc(&["runs"]).stdout).into_owned();
    for (_, _, id) in &runs {
        assert!(listed.contains(id.as_str()), "{listed}");
        assert!(!shm_files(id).is_empty());
        let resumed = scratch.auc(&["client", "--run", id, "--resume"]);
        assert!(resumed.status.success(), "{}", stderr(&resumed));
    }
    // Each ends as its own undisturbed single-process run.
    for ((child, dir, id), seed) in runs.into_iter().zip(seeds) {
        finish_ok(child);
        assert_same_run(
            &scratch.0.join(format!("calm-{seed}")),
            &dir,
            &format!("seed {seed}"),
        );
        assert_eq!(shm_files(&id), Vec::<String>::new());
    }
}

/// The feedback log's lines in `dir` (none before it exists).
fn log_lines(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("feedback.jsonl"))
        .map(|t| t.lines().map(str::to_string).collect())
        .unwrap_or_default()
}

/// Kill -9 at many moments of a run: the learner just after its k-th item reached the log
/// (while it fits the item, before its answer goes out), for 20 values of k spread over the
/// run, then the simulator as soon as the learner is back. Each run ends as the undisturbed
/// one, byte for byte, and its log never holds a message twice.
#[test]
#[ignore = "a soak of 20 runs, several minutes: cargo xtask test --test client -- --ignored kills_at"]
fn kills_at_twenty_moments_leave_every_run_as_the_undisturbed_one() {
    let scratch = Scratch::new("soak");
    let calm = scratch.0.join("calm");
    let policies = concat!(env!("CARGO_MANIFEST_DIR"), "/../policies");
    let common = ["--episodes", "3", "--seed", "4", "--policies", policies];
    let mut single = vec!["single"];
    single.extend_from_slice(&common);
    single.extend_from_slice(&["--out", calm.to_str().unwrap()]);
    let undisturbed = scratch.auc(&single);
    assert!(undisturbed.status.success(), "{}", stderr(&undisturbed));
    let items = log_lines(&calm).len();
    assert!(
        items >= 20,
        "the undisturbed run took {items} items: too few moments"
    );
    let mut run_args = common.to_vec();
    run_args.extend_from_slice(&["--pace", "8"]);
    for k in 0..20 {
        let moment = 1 + k * (items - 1) / 19;
        let (run, dir) = scratch.start_in(&format!("run-{k}"), &run_args);
        let id = scratch.run_id(&dir);
        wait_until("the moment's item", || log_lines(&dir).len() >= moment);
        let learner = child_pid(&id, "learner");
        kill9(&learner);
        wait_until("a new learner", || child_pid(&id, "learner") != learner);
        kill9(&child_pid(&id, "sim run"));
        let ended = finish(run);
        let err = String::from_utf8_lossy(&ended.stderr).into_owned();
        assert!(ended.status.success(), "moment {moment}: {err}");
        assert_same_run(&calm, &dir, &format!("killed after item {moment}"));
        let froms: Vec<String> = log_lines(&dir)
            .iter()
            .map(|l| l.split("\"from\":").nth(1).unwrap_or_default().to_string())
            .collect();
        let unique: std::collections::BTreeSet<&String> = froms.iter().collect();
        assert_eq!(unique.len(), froms.len(), "a message logged twice");
        assert_eq!(shm_files(&id), Vec::<String>::new());
    }
}
