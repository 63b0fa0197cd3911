#![allow(clippy::unwrap_used)]

use auc_ipc::PdpSpec;
use auc_ipc::link::{ACK, FEEDBACK, SIM_STATE, TALLY, local};
use auc_ipc::message::{Direction, Preference};

use super::*;
use crate::{GplvmConfig, PdpSpace};

const RUN: u64 = 1;

fn domain() -> RunDomain {
    RunDomain {
        specs: vec![
            PdpSpec::bounded("a", (0.0, 1.0), 0.5, "m"),
            PdpSpec::bounded("b", (0.0, 2.0), 1.0, "m"),
        ],
        observation_dim: 2,
        action_dim: 2,
        duration: 10.0,
    }
}

/// A learner that fits in moments.
fn learner(log: &std::path::Path) -> Learner {
    let config = GplvmConfig {
        latent_dims: 1,
        initial_iterations: 30,
        update_iterations: 5,
        restarts: Vec::new(),
        ..GplvmConfig::default()
    };
    let space = PdpSpace {
        axes: domain().specs,
        episode_duration: domain().duration,
    };
    Learner::open(log, space, config).unwrap()
}

struct Fixture {
    dir: std::path::PathBuf,
    link: Link<local::Service>,
}

impl Fixture {
    fn new(name: &str) -> Self {
        let dir =
            std::env::temp_dir().join(format!("auc-learner-node-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let link = Link::<local::Service>::join(&format!("node-{name}"), "test").unwrap();
        Self { dir, link }
    }

    fn state(&self) -> std::path::PathBuf {
        self.dir.join("learner.state.json")
    }

    fn node(&self) -> LearnerNode<local::Service> {
        LearnerNode::resumable(
            learner(&self.dir.join("feedback.jsonl")),
            RUN,
            domain(),
            (5, false),
            Some(self.state()),
            &self.link,
        )
        .unwrap()
    }
}

impl Drop for Fixture {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn item(sequence: u64, time: f64) -> Feedback {
    Feedback::new(
        RUN,
        (9, sequence),
        (0, time),
        &[(0, Preference::Direction(Direction::Increase))],
    )
    .unwrap()
}

#[test]
fn a_node_that_died_between_logging_an_item_and_its_state_takes_nothing_twice() {
    let f = Fixture::new("died");
    let feedback = f.link.outbox(&FEEDBACK).unwrap();
    let acks = f.link.inbox(&ACK).unwrap();
    let mut first = f.node();
    // A state file from the start: a process that dies before its first message has one.
    assert!(f.state().exists());
    feedback.send(item(0, 1.0)).unwrap();
    first.step().unwrap();
    let before = std::fs::read(f.state()).unwrap();
    feedback.send(item(1, 2.0)).unwrap();
    first.step().unwrap();
    let tally = first.tally().clone();
    assert_eq!(tally.accepted_in(0), 2);
    // Its process dies after the log append, before the state file is written.
    drop(first);
    std::fs::write(f.state(), before).unwrap();
    let mut restarted = f.node();
    assert_eq!(restarted.tally(), &tally, "counted from the log");
    // The sender repeats what it had no answer to; an item 0.1 s after the logged one is
    // over the rate limit (one per 0.25 s), as it was for the node that died.
    feedback.send(item(1, 2.0)).unwrap();
    feedback.send(item(2, 2.1)).unwrap();
    restarted.step().unwrap();
    let statuses: Vec<_> = std::iter::from_fn(|| acks.receive().unwrap())
        .map(|a| (a.sequence, a.status().unwrap()))
        .collect();
    assert_eq!(
        &statuses[statuses.len() - 2..],
        [(1, AckStatus::Duplicate), (2, AckStatus::RateLimited)]
    );
    assert_eq!(restarted.learner().log().records().len(), 2);
    assert_eq!(restarted.tally().accepted_in(0), 2);
    assert_eq!(restarted.tally().duplicates, 1);
    assert_eq!(restarted.tally().refused.rate_limited, 1);
}

#[test]
fn a_restarted_node_takes_a_sources_messages_in_the_order_they_were_sent() {
    let f = Fixture::new("order");
    let feedback = f.link.outbox(&FEEDBACK).unwrap();
    let acks = f.link.inbox(&ACK).unwrap();
    let mut first = f.node();
    feedback.send(item(0, 1.0)).unwrap();
    first.step().unwrap();
    drop(first);
    // Item 1 was lost with the node that died; the sender's next, item 2, reaches the new
    // node before the sender has heard it greet and sends item 1 again (then 2).
    let mut restarted = f.node();
    feedback.send(item(2, 3.0)).unwrap();
    restarted.step().unwrap();
    assert!(
        std::iter::from_fn(|| acks.receive().unwrap()).all(|a| a.sequence == 0),
        "item 2 is left unanswered"
    );
    feedback.send(item(1, 2.0)).unwrap();
    feedback.send(item(2, 3.0)).unwrap();
    restarted.step().unwrap();
    let logged: Vec<u64> = restarted
        .learner()
        .log()
        .records()
        .iter()
        .map(|r| r.from.unwrap().sequence)
        .collect();
    assert_eq!(logged, [0, 1, 2]);
    assert_eq!(restarted.tally().held_back, 1);
    assert_eq!(restarted.tally().duplicates, 0);
    // In order again, a gap is taken as lost messages are (accepted, counted in sequence).
    feedback.send(item(9, 8.0)).unwrap();
    restarted.step().unwrap();
    assert_eq!(restarted.learner().log().records().len(), 4);
}

#[test]
fn an_episode_is_tallied_once_its_last_state_and_its_feedback_are_in() {
    let f = Fixture::new("tally");
    let feedback = f.link.outbox(&FEEDBACK).unwrap();
    let states = f.link.outbox(&SIM_STATE).unwrap();
    let tallies = f.link.inbox(&TALLY).unwrap();
    let mut node = f.node();
    let state = |step: u32, done: bool| {
        let mut s = SimState::new(
            RUN,
            (0, step, f64::from(step)),
            &[0.0, 0.0],
            (&[0.5, 1.0], &[0.5, 1.0]),
        )
        .unwrap();
        s.done = u32::from(done);
        s
    };
    states.send(state(1, false)).unwrap();
    feedback.send(item(0, 1.0)).unwrap();
    node.step().unwrap();
    assert!(
        tallies.receive().unwrap().is_none(),
        "the episode has not ended"
    );
    // The last state, and an item that arrived with it (a bad one too): one tally, after
    // both.
    states.send(state(2, true)).unwrap();
    feedback.send(item(1, 2.0)).unwrap();
    let mut bad = item(2, 3.0);
    bad.time = f64::NAN;
    feedback.send(bad).unwrap();
    node.step().unwrap();
    let t = tallies.receive().unwrap().unwrap();
    assert_eq!((t.episode, t.accepted, t.items), (0, 2, 2));
    assert!(tallies.receive().unwrap().is_none());
    // A late item about the episode: told again.
    feedback.send(item(3, 5.0)).unwrap();
    node.step().unwrap();
    assert_eq!(tallies.receive().unwrap().unwrap().accepted, 3);
    node.step().unwrap();
    assert!(tallies.receive().unwrap().is_none(), "nothing new to tell");
    assert_eq!(node.tally().refused.malformed, 1);
    // What it says is what its state file says.
    assert_eq!(&read_state(&f.state()).unwrap().tally, node.tally());
}

#[test]
fn relative_to_applied_a_direction_is_about_the_pdps_the_plant_applied_at_its_moment() {
    let f = Fixture::new("applied");
    let feedback = f.link.outbox(&FEEDBACK).unwrap();
    let states = f.link.outbox(&SIM_STATE).unwrap();
    let mut node = f.node().relative_to_applied(None).unwrap();
    let state = |(episode, step): (u32, u32), applied: [f64; 2]| {
        SimState::new(
            RUN,
            (episode, step, f64::from(step)),
            &[0.0, 0.0],
            (&[0.5, 1.0], &applied),
        )
        .unwrap()
    };
    // The plant applied 0.2 from t = 1 and 0.9 from t = 3 (a shield, say), whatever the
    // reference: "increase" at t = 2 is about 0.2, at t = 4 about 0.9.
    states.send(state((0, 1), [0.2, 1.0])).unwrap();
    states.send(state((0, 3), [0.9, 1.0])).unwrap();
    feedback.send(item(0, 2.0)).unwrap();
    feedback.send(item(1, 4.0)).unwrap();
    node.step().unwrap();
    let about = |node: &LearnerNode<local::Service>, seq: usize| {
        node.learner().log().records()[seq].sample.about[&0]
    };
    assert_eq!((about(&node, 0), about(&node, 1)), (0.2, 0.9));
    // An item about an episode whose states it has not seen: the reference, as without it.
    let mut later = item(2, 2.0);
    later.episode = 1;
    feedback.send(later).unwrap();
    node.step().unwrap();
    let reference = node.run_at(2.0).unwrap()[0];
    assert_eq!(about(&node, 2), reference);
    assert!(reference != 0.2 && reference != 0.9, "{reference}");
}

#[test]
fn a_restarted_node_reads_the_episodes_applied_pdps_back_from_the_simulators_journal() {
    use auc_ipc::journal::{Journal, SimEntry};
    let f = Fixture::new("recalled");
    let feedback = f.link.outbox(&FEEDBACK).unwrap();
    let states = f.link.outbox(&SIM_STATE).unwrap();
    let journal = f.dir.join("sim.journal");
    let with_journal = |node: LearnerNode<local::Service>| {
        node.relative_to_applied(Some((journal.as_path(), 1.0)))
            .unwrap()
    };
    // The node that dies: the states it saw go with it.
    let first = with_journal(f.node());
    drop(first);
    // While no learner ran, the simulator went on into episode 1, its shield applying 0.2
    // from t = 1 and 0.9 from t = 3.
    let mut sim = Journal::open(&journal).unwrap();
    let step = |k: u32, a: f64| SimEntry::Step(k, vec![0.0, 0.0], vec![a, 1.0]);
    for entry in [
        SimEntry::Start(0, 3, 0),
        step(0, 0.7),
        SimEntry::Start(1, 4, 1),
        step(0, 0.2),
        step(1, 0.2),
        step(2, 0.9),
    ] {
        sim.append(&entry).unwrap();
    }
    let mut node = with_journal(f.node());
    let state = |step: u32, a: f64| {
        SimState::new(
            RUN,
            (1, step, f64::from(step)),
            &[0.0, 0.0],
            (&[0.5, 1.0], &[a, 1.0]),
        )
        .unwrap()
    };
    // The journal's last state again, live (kept once), then a new one.
    states.send(state(3, 0.9)).unwrap();
    states.send(state(4, 0.3)).unwrap();
    for (sequence, t) in [(0, 0.5), (1, 1.5), (2, 3.5), (3, 4.5)] {
        let mut about = item(sequence, t);
        about.episode = 1;
        feedback.send(about).unwrap();
    }
    node.step().unwrap();
    let about: Vec<f64> = node
        .learner()
        .log()
        .records()
        .iter()
        .map(|r| r.sample.about[&0])
        .collect();
    // The first state's PDPs are the defaults (0.5).
    assert_eq!(about, [0.5, 0.2, 0.9, 0.3]);
}
