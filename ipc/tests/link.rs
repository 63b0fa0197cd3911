//! The transport over real shared memory: a message crosses between nodes bit for bit and wakes
//! the receiver, in both iceoryx2 service kinds; a late joiner gets the history once the
//! publisher updates its connections; runs do not see each other; the files a run creates are
//! owner-only and gone when its nodes are.

#![allow(clippy::unwrap_used)]

use std::time::Duration;

use auc_ipc::link::{Link, REFERENCE, SIM_STATE, remove_run_leftovers};
use auc_ipc::message::{MAX_KNOTS, MAX_OBSERVATION, MAX_PDPS, Reference, SimState};
use iceoryx2::prelude::{ipc, local};
use iceoryx2::service::Service;

/// A run name of its own for each test (tests run in parallel, and so may other test runs).
fn run(name: &str) -> String {
    format!("test-{name}-{}", std::process::id())
}

/// Removes a run's leftovers when dropped: declare it before the run's links, so it drops after
/// them.
struct Leftovers<S: Service>(String, std::marker::PhantomData<S>);

impl<S: Service> Leftovers<S> {
    fn of(run: &str) -> Self {
        Self(run.into(), std::marker::PhantomData)
    }
}

impl<S: Service> Drop for Leftovers<S> {
    fn drop(&mut self) {
        // SAFETY: declared before the run's links, so they are gone when this runs.
        let _ = unsafe { remove_run_leftovers::<S>(&self.0) };
    }
}

fn state(step: u32) -> SimState {
    let mut observation = [0.0; MAX_OBSERVATION];
    for (i, o) in observation.iter_mut().take(48).enumerate() {
        *o = (i as f64).sin() * 1e-3 + f64::EPSILON;
    }
    SimState {
        run_id: 7,
        episode: 1,
        step,
        time: 0.05 * f64::from(step),
        observation_len: 48,
        pdp_len: 4,
        observation,
        measured_pdps: [1.2, 0.7, 1.0, 4.0, 0.0, 0.0, 0.0, 0.0],
        applied_pdps: [1.25, 0.7, 1.0, 4.0, 0.0, 0.0, 0.0, 0.0],
        reward: -0.125,
        min_agent_distance: 0.31,
        min_obstacle_distance: 1.5,
        collisions: 0,
        done: 0,
    }
}

fn a_state_crosses_bit_for_bit_and_wakes_the_receiver<S: Service>(run: &str) {
    let _leftovers = Leftovers::<S>::of(run);
    let simulator = Link::<S>::join(run, "sim").unwrap();
    let controller = Link::<S>::join(run, "controller").unwrap();
    let sut = simulator.outbox(&SIM_STATE).unwrap();
    let inbox = controller.inbox(&SIM_STATE).unwrap();
    let wakeup = controller.wakeup(&SIM_STATE).unwrap();
    assert!(inbox.receive().unwrap().is_none());
    for step in 0..3 {
        assert_eq!(sut.send(state(step)).unwrap(), 1, "one subscriber reached");
    }
    assert!(wakeup.wait(Duration::from_secs(10)).unwrap() >= 1, "woken");
    for step in 0..3 {
        let got = inbox.receive().unwrap().unwrap();
        assert_eq!(got, state(step));
        assert_eq!(got.observation().len(), 48);
    }
    assert!(inbox.receive().unwrap().is_none());
}

#[test]
fn between_processes_a_state_crosses_bit_for_bit_and_wakes_the_receiver() {
    a_state_crosses_bit_for_bit_and_wakes_the_receiver::<ipc::Service>(&run("ipc"));
}

#[test]
fn inside_one_process_a_state_crosses_bit_for_bit_and_wakes_the_receiver() {
    a_state_crosses_bit_for_bit_and_wakes_the_receiver::<local::Service>(&run("local"));
}

fn reference(version: u64) -> Reference {
    let mut times = [0.0; MAX_KNOTS];
    let mut mean = [[0.0; MAX_PDPS]; MAX_KNOTS];
    for k in 0..10 {
        times[k] = k as f64;
        mean[k][0] = 1.0 + 0.1 * k as f64;
    }
    Reference {
        run_id: 7,
        version,
        knot_len: 10,
        pdp_len: 1,
        times,
        mean,
        var: [[0.01; MAX_PDPS]; MAX_KNOTS],
    }
}

#[test]
fn a_late_joiner_gets_the_latest_reference_once_the_publisher_updates_its_connections() {
    let run = run("late");
    let _leftovers = Leftovers::<ipc::Service>::of(&run);
    let learner = Link::<ipc::Service>::join(&run, "learner").unwrap();
    let sut = learner.outbox(&REFERENCE).unwrap();
    sut.send(reference(1)).unwrap();
    sut.send(reference(2)).unwrap();
    let client = Link::<ipc::Service>::join(&run, "client").unwrap();
    let inbox = client.inbox(&REFERENCE).unwrap();
    let wakeup = client.wakeup(&REFERENCE).unwrap();
    sut.update_connections().unwrap();
    wakeup.wait(Duration::from_secs(10)).unwrap();
    let got = inbox.receive().unwrap().unwrap();
    assert_eq!(got.version, 2, "the history holds the latest only");
    assert_eq!(got, reference(2));
    assert!(inbox.receive().unwrap().is_none());
}

#[test]
fn two_runs_do_not_see_each_others_messages() {
    let (a, b) = (run("iso-a"), run("iso-b"));
    let _leftovers = (
        Leftovers::<ipc::Service>::of(&a),
        Leftovers::<ipc::Service>::of(&b),
    );
    let sender = Link::<ipc::Service>::join(&a, "sim").unwrap();
    let other = Link::<ipc::Service>::join(&b, "controller").unwrap();
    let outbox = sender.outbox(&SIM_STATE).unwrap();
    let inbox = other.inbox(&SIM_STATE).unwrap();
    assert_eq!(outbox.send(state(0)).unwrap(), 0, "no subscriber in run a");
    assert!(inbox.receive().unwrap().is_none());
}

/// The shared-memory files of run `run` under /dev/shm: (name, mode).
fn shm_files(run: &str) -> Vec<(String, u32)> {
    use std::os::unix::fs::PermissionsExt as _;
    let prefix = format!("auc_{run}_");
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| {
            let mode = e.metadata().unwrap().permissions().mode() & 0o777;
            (e.file_name().to_string_lossy().into_owned(), mode)
        })
        .collect()
}

#[test]
fn a_runs_shared_memory_is_owner_only_and_gone_with_its_nodes() {
    let run = run("shm");
    {
        let learner = Link::<ipc::Service>::join(&run, "learner").unwrap();
        let controller = Link::<ipc::Service>::join(&run, "controller").unwrap();
        let outbox = learner.outbox(&REFERENCE).unwrap();
        let inbox = controller.inbox(&REFERENCE).unwrap();
        let wakeup = controller.wakeup(&REFERENCE).unwrap();
        outbox.send(reference(1)).unwrap();
        wakeup.wait(Duration::from_secs(10)).unwrap();
        assert!(inbox.receive().unwrap().is_some());
        let files = shm_files(&run);
        assert!(!files.is_empty(), "the run's segments live in /dev/shm");
        for (name, mode) in &files {
            assert_eq!(mode & 0o077, 0, "{name} has mode {mode:o}");
        }
    }
    // iceoryx2 keeps the prefix's node-management segment for the next node; the run's end
    // removes it.
    // SAFETY: every node of this test's run is gone.
    assert!(unsafe { remove_run_leftovers::<ipc::Service>(&run) }.unwrap());
    assert_eq!(shm_files(&run), Vec::<(String, u32)>::new());
    let root: Vec<String> = ["/tmp/iceoryx2/nodes", "/tmp/iceoryx2/services"]
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flatten()
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&format!("auc_{run}_")))
        .collect();
    assert_eq!(
        root,
        Vec::<String>::new(),
        "nothing of the run in iceoryx2's folders"
    );
}

#[test]
fn a_run_name_that_cannot_be_part_of_a_file_name_is_refused() {
    let error = Link::<ipc::Service>::join("a/b", "sim").unwrap_err();
    assert!(error.to_string().contains("letters, digits"), "{error}");
}

/// Everything `inbox` holds now, once `wakeup` has said something came (or `expected` is 0).
fn drain<T: std::fmt::Debug + Copy + iceoryx2::prelude::ZeroCopySend + 'static>(
    inbox: &auc_ipc::link::Inbox<ipc::Service, T>,
    wakeup: &auc_ipc::link::Wakeup<ipc::Service>,
    expected: usize,
) -> Vec<T> {
    let mut got = Vec::new();
    while got.len() < expected {
        wakeup.wait(Duration::from_secs(10)).unwrap();
        while let Some(m) = inbox.receive().unwrap() {
            got.push(m);
        }
    }
    while let Some(m) = inbox.receive().unwrap() {
        got.push(m);
    }
    got
}

#[test]
fn a_feedback_sender_sends_again_what_is_unanswered_when_a_learner_greets_the_run() {
    use auc_ipc::link::{ACK, FEEDBACK, HELLO};
    use auc_ipc::message::{Ack, AckStatus, Direction, Feedback, Hello, Preference, Role};
    use auc_ipc::sender::FeedbackSender;
    let run = run("sender");
    let _leftovers = Leftovers::<ipc::Service>::of(&run);
    let (run_id, source) = (7, 42);
    let learner = Link::<ipc::Service>::join(&run, "learner").unwrap();
    let inbox = learner.inbox(&FEEDBACK).unwrap();
    let woken = learner.wakeup(&FEEDBACK).unwrap();
    let acks = learner.outbox(&ACK).unwrap();
    let hellos = learner.outbox(&HELLO).unwrap();
    let client = Link::<ipc::Service>::join(&run, "client").unwrap();
    let mut sut = FeedbackSender::new(&client, run_id, source).unwrap();
    let said = |s: &FeedbackSender<ipc::Service>, t: f64| {
        Feedback::new(
            run_id,
            s.next(),
            (0, t),
            &[(0, Preference::Direction(Direction::Increase))],
        )
        .unwrap()
    };
    // A message numbered out of turn is refused, and nothing is sent.
    let wrong = Feedback::new(
        run_id,
        (source, 5),
        (0, 0.1),
        &[(0, Preference::Direction(Direction::Keep))],
    )
    .unwrap();
    assert!(sut.send(wrong).is_err());
    assert_eq!(sut.next(), (source, 0));
    for t in [0.5, 1.0, 1.5] {
        let f = said(&sut, t);
        sut.send(f).unwrap();
    }
    let first = drain(&inbox, &woken, 3);
    assert_eq!(
        first.iter().map(|f| f.sequence).collect::<Vec<_>>(),
        [0, 1, 2]
    );
    // The learner answers the first and another source's message; the client hears both.
    let answer = |source, sequence| Ack {
        run_id,
        source,
        sequence,
        status: AckStatus::Accepted as u32,
        episode: 0,
        items: 1,
        reference_version: 1,
        serial: 1,
    };
    acks.send(answer(source, 0)).unwrap();
    acks.send(answer(source + 1, 1)).unwrap();
    let mut heard = Vec::new();
    while heard.len() < 2 {
        sut.follow(|a| heard.push((a.source, a.sequence))).unwrap();
    }
    assert_eq!(heard, [(source, 0), (source + 1, 1)]);
    assert_eq!(
        sut.unanswered()
            .iter()
            .map(|f| f.sequence)
            .collect::<Vec<_>>(),
        [1, 2],
        "another source's answer answers nothing of this one's"
    );
    // Another role's greeting sends nothing again; a learner's (of this run) sends what is
    // unanswered, in order.
    hellos.send(Hello::new(Role::Simulator, run_id)).unwrap();
    hellos.send(Hello::new(Role::Learner, run_id + 1)).unwrap();
    while !sut.follow(|_| {}).unwrap() {}
    assert!(drain(&inbox, &woken, 0).is_empty());
    hellos.send(Hello::new(Role::Learner, run_id)).unwrap();
    while !sut.follow(|_| {}).unwrap() {}
    let again = drain(&inbox, &woken, 2);
    assert_eq!(again, first[1..]);
    // A sender that speaks for a second source (a browser of the web client) numbers its
    // messages apart; a source it does not speak for is refused; an answer to the second
    // source answers that one's message only.
    let other = source + 100;
    assert_eq!(sut.next_of(other), None);
    let stranger = Feedback::new(
        run_id,
        (other, 0),
        (0, 2.0),
        &[(0, Preference::Direction(Direction::Keep))],
    )
    .unwrap();
    assert!(sut.send(stranger).is_err());
    assert_eq!(sut.add_source(other), (other, 0));
    sut.send(stranger).unwrap();
    assert_eq!(sut.next_of(other), Some((other, 1)));
    assert_eq!(
        sut.next(),
        (source, 3),
        "the first source's numbers are its own"
    );
    assert_eq!(drain(&inbox, &woken, 1), [stranger]);
    acks.send(answer(other, 0)).unwrap();
    while !sut.follow(|_| {}).unwrap() {}
    assert_eq!(
        sut.unanswered()
            .iter()
            .map(|f| (f.source, f.sequence))
            .collect::<Vec<_>>(),
        [(source, 1), (source, 2)]
    );
}

#[test]
fn a_torn_segment_left_by_a_killed_process_is_removed_before_a_node_cleans_up_after_it() {
    // A process killed between making a segment and sizing it leaves an empty file, which
    // iceoryx2's cleanup of dead nodes waits on without end (seen: a coordinator stuck in its
    // node's drop after a learner was killed mid-connection). Joining the run removes it; a
    // sized file, a young empty one and another run's are left alone.
    let run = run("torn");
    let other = format!("{run}-other");
    let _leftovers = Leftovers::<ipc::Service>::of(&run);
    let shm =
        |run: &str, name: &str| std::path::PathBuf::from(format!("/dev/shm/auc_{run}_{name}"));
    let make = |path: &std::path::Path, bytes: &[u8], age: Duration| {
        std::fs::write(path, bytes).unwrap();
        let file = std::fs::File::options().write(true).open(path).unwrap();
        file.set_modified(std::time::SystemTime::now() - age)
            .unwrap();
    };
    let old = Duration::from_secs(30);
    let torn = shm(&run, "torn.connection");
    let sized = shm(&run, "sized.connection");
    let others = shm(&other, "torn.connection");
    make(&torn, b"", old);
    make(&sized, b"12345678", old);
    make(&others, b"", old);
    let link = Link::<ipc::Service>::join(&run, "client").unwrap();
    assert!(!torn.exists(), "the torn file was left");
    assert!(sized.exists() && others.exists());
    // An empty file made while the node lives is waited on, then taken as torn when it stays
    // empty: the node's drop removes it.
    let young = shm(&run, "young.connection");
    make(&young, b"", Duration::ZERO);
    drop(link);
    assert!(!young.exists(), "the young file that stayed empty was left");
    assert!(sized.exists());
    for path in [sized, others] {
        std::fs::remove_file(path).unwrap();
    }
}
