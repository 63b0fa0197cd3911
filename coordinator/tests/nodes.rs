//! The simulator and simulated-user nodes on the pipeline, driven in one thread: the simulator
//! steps only when the command for the state it published arrives (lockstep), episodes start
//! and the run stops on control messages, the user's feedback is valid and fixed by the seed —
//! and the run is the same over iceoryx2's in-process service and over its inter-process one.

#![allow(clippy::unwrap_used)]

use auc_ipc::link::{
    COMMAND, CONTROL, FEEDBACK, Inbox, Link, Outbox, REFERENCE, SIM_STATE, Service, ipc, local,
    remove_run_leftovers,
};
use auc_ipc::message::{
    Command, Control, ControlKind, Direction, Expect, Feedback, MAX_ACTION, MAX_PDPS, Preference,
    Reference, RunDomain, SimState, fill,
};
use auc_ipc::node::{NodeError, PipelineNode, Progress, run_round_robin};
use auc_learner::node::LearnerNode;
use auc_learner::{GplvmConfig, Learner, PdpSpace};
use auc_sim::Env as _;
use auc_sim::node::SimNode;
use auc_sim::swarm::{SwarmConfig, SwarmEnv};
use auc_users::node::{UserNode, Watches};
use auc_users::{PartialTeacher, PartialTeacherConfig, TargetTrajectory};

/// Starts episodes, records what the simulator publishes, what the user says and what the
/// learner predicts, and stops the run after `episodes`. Each episode after the first starts
/// once the reference fitted to the one before has arrived (version `episode + 1`: version 1 is
/// the learner's first, before any feedback).
struct Driver<S: Service> {
    control: Outbox<S, Control>,
    states: Inbox<S, SimState>,
    feedback: Inbox<S, Feedback>,
    references: Inbox<S, Reference>,
    episodes: u32,
    started: Option<u32>,
    pending: Option<u32>,
    sequence: u64,
    seen: Vec<SimState>,
    heard: Vec<Feedback>,
    predicted: Vec<Reference>,
}

impl<S: Service> Driver<S> {
    fn send(&mut self, kind: ControlKind, episode: u32) {
        let c = Control::new(1, self.sequence, kind, episode, 100 + u64::from(episode));
        self.sequence += 1;
        self.control.send(c).unwrap();
    }
}

impl<S: Service> PipelineNode for Driver<S> {
    fn name(&self) -> &str {
        "driver"
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        if self.started.is_none() {
            self.started = Some(0);
            self.send(ControlKind::Start, 0);
            return Ok(Progress::Worked);
        }
        let mut worked = false;
        while let Some(f) = self.feedback.receive().unwrap() {
            self.heard.push(f);
            worked = true;
        }
        while let Some(r) = self.references.receive().unwrap() {
            self.predicted.push(r);
            worked = true;
        }
        while let Some(s) = self.states.receive().unwrap() {
            worked = true;
            self.seen.push(s);
            if s.done == 1 {
                self.pending = Some(s.episode + 1);
            }
        }
        let latest = self.predicted.last().map_or(0, |r| r.version);
        if let Some(next) = self.pending
            && latest > u64::from(next)
        {
            self.pending = None;
            worked = true;
            if next < self.episodes {
                self.started = Some(next);
                self.send(ControlKind::Start, next);
            } else {
                self.send(ControlKind::Stop, 0);
                return Ok(Progress::Finished);
            }
        }
        Ok(if worked {
            Progress::Worked
        } else {
            Progress::Waiting
        })
    }
}

/// Answers every state with the swarm's default PDPs, until the run stops; the first time it
/// sees step `poison`, it answers with a NaN instead.
struct Defaults<S: Service> {
    states: Inbox<S, SimState>,
    control: Inbox<S, Control>,
    commands: Outbox<S, Command>,
    pdps: Vec<f64>,
    poison: Option<u32>,
}

impl<S: Service> PipelineNode for Defaults<S> {
    fn name(&self) -> &str {
        "controller"
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let mut worked = false;
        while let Some(c) = self.control.receive().unwrap() {
            worked = true;
            if c.validate(1) == Ok(ControlKind::Stop) {
                return Ok(Progress::Finished);
            }
        }
        while let Some(s) = self.states.receive().unwrap() {
            worked = true;
            if s.done == 1 {
                continue;
            }
            let mut action = self.pdps.clone();
            if self.poison == Some(s.step) {
                self.poison = None;
                action[0] = f64::NAN;
            }
            self.commands
                .send(Command {
                    run_id: 1,
                    episode: s.episode,
                    step: s.step,
                    action_len: self.pdps.len() as u32,
                    pdp_len: self.pdps.len() as u32,
                    action: fill::<MAX_ACTION>("action", &action).unwrap(),
                    pdps: fill::<MAX_PDPS>("pdps", &self.pdps).unwrap(),
                })
                .unwrap();
        }
        Ok(if worked {
            Progress::Worked
        } else {
            Progress::Waiting
        })
    }
}

fn swarm() -> SwarmConfig {
    let mut config = SwarmConfig::default();
    config.layout.n_drones = 4;
    config.episode_steps = 120;
    config
}

/// What a run gave: the states, the feedback and the references, as the driver saw them.
struct Outcome {
    states: Vec<SimState>,
    feedback: Vec<Feedback>,
    references: Vec<Reference>,
    refusals: auc_sim::node::Refusals,
    log: Vec<auc_learner::LogRecord>,
}

/// Two episodes of the 4-drone swarm: what the driver saw and heard. The controller flies the
/// defaults whatever the references say, so a learner that fits in moments does.
fn run<S: Service>(run: &str) -> (Vec<SimState>, Vec<Feedback>) {
    let outcome = run_with::<S>(run, None, quick_learner());
    assert_eq!(outcome.refusals, auc_sim::node::Refusals::default());
    (outcome.states, outcome.feedback)
}

/// A learner that fits in moments (one start, few iterations): for the tests whose states and
/// feedback do not depend on what it learns.
fn quick_learner() -> GplvmConfig {
    GplvmConfig {
        latent_dims: 2,
        initial_iterations: 100,
        update_iterations: 10,
        restarts: Vec::new(),
        ..GplvmConfig::default()
    }
}

/// The learner the learning test needs.
fn full_learner() -> GplvmConfig {
    GplvmConfig {
        latent_dims: 2,
        initial_iterations: 1500,
        update_iterations: 100,
        ..GplvmConfig::default()
    }
}

fn run_with<S: Service>(run: &str, poison: Option<u32>, learner_config: GplvmConfig) -> Outcome {
    let env = SwarmEnv::new(swarm()).unwrap();
    let spec = env.spec().clone();
    let duration = spec.duration();
    let link = Link::<S>::join(run, "single").unwrap();
    let mut sim = SimNode::<S>::new(Box::new(env), 1, &link).unwrap();
    let user = TargetTrajectory::generate(
        5,
        &spec.pdps,
        &auc_sim::Domain::DRONE_SWARM.wish(&spec.pdps),
        duration,
    )
    .unwrap();
    let teacher = PartialTeacherConfig {
        interval: 0.5,
        ..PartialTeacherConfig::default()
    };
    let domain = RunDomain {
        specs: spec.pdps.clone(),
        observation_dim: spec.observation_dim,
        action_dim: spec.action_dim,
        duration,
    };
    let mut user = UserNode::<S>::new(
        PartialTeacher::new(user, teacher, 77).unwrap(),
        Watches::Applied,
        (1, 42),
        domain.clone(),
        &link,
    )
    .unwrap();
    let mut controller = Defaults {
        states: link.inbox(&SIM_STATE).unwrap(),
        control: link.inbox(&CONTROL).unwrap(),
        commands: link.outbox(&COMMAND).unwrap(),
        pdps: auc_ipc::pdp::defaults(&spec.pdps),
        poison,
    };
    let log = std::env::temp_dir().join(format!("auc-nodes-{run}.jsonl"));
    let _ = std::fs::remove_file(&log);
    let space = PdpSpace {
        axes: spec.pdps.clone(),
        episode_duration: duration,
    };
    let learner_domain = domain.clone();
    let mut learner = LearnerNode::<S>::new(
        Learner::open(&log, space, learner_config).unwrap(),
        1,
        learner_domain,
        (31, false),
        &link,
    )
    .unwrap();
    let mut driver = Driver {
        control: link.outbox(&CONTROL).unwrap(),
        states: link.inbox(&SIM_STATE).unwrap(),
        feedback: link.inbox(&FEEDBACK).unwrap(),
        references: link.inbox(&REFERENCE).unwrap(),
        episodes: 2,
        started: None,
        pending: None,
        sequence: 0,
        seen: Vec::new(),
        heard: Vec::new(),
        predicted: Vec::new(),
    };
    run_round_robin(&mut [
        &mut driver,
        &mut sim,
        &mut controller,
        &mut user,
        &mut learner,
    ])
    .unwrap();
    // The user may still have feedback on its way when the driver stops: take it too.
    while let Some(f) = driver.feedback.receive().unwrap() {
        driver.heard.push(f);
    }
    assert_eq!(user.sent() as usize, driver.heard.len());
    // Every answer, and one end-of-episode word per episode.
    assert_eq!(user.counts().answered + 2, user.sent());
    let tally = learner.tally().clone();
    assert_eq!(tally.accepted_total(), user.counts().answered, "{tally:?}");
    assert_eq!((tally.refused.total(), tally.refused_states), (0, 0));
    assert_eq!(tally.episode_ends, 2);
    let log_records = learner.learner().log().records().to_vec();
    drop(learner);
    let _ = std::fs::remove_file(&log);
    Outcome {
        states: driver.seen,
        feedback: driver.heard,
        references: driver.predicted,
        refusals: sim.refusals(),
        log: log_records,
    }
}

fn check(states: &[SimState], feedback: &[Feedback]) {
    let env = SwarmEnv::new(swarm()).unwrap();
    let spec = env.spec();
    let duration = spec.duration();
    let expect = Expect {
        run_id: 1,
        pdps: &spec.pdps,
        observation_dim: spec.observation_dim,
        action_dim: spec.action_dim,
        episode_duration: duration,
    };
    // Lockstep: each episode's states come once each, step 0, 1, 2, ... up to its end.
    for episode in 0..2u32 {
        let steps: Vec<u32> = states
            .iter()
            .filter(|s| s.episode == episode)
            .map(|s| s.step)
            .collect();
        let n = steps.len() as u32;
        assert_eq!(steps, (0..n).collect::<Vec<_>>(), "episode {episode}");
        assert!(n > 10 && n as usize <= spec.episode_steps + 1);
        let last = states.iter().rfind(|s| s.episode == episode).unwrap();
        assert_eq!(last.done, 1);
    }
    for s in states {
        s.validate(&expect).unwrap();
        assert_eq!(
            s.applied_pdps(),
            auc_ipc::pdp::defaults(&spec.pdps).as_slice()
        );
    }
    // Asked every half second of the two 6 s episodes (24 queries), the user answered most
    // (measured: 16; ε_skip = 0.1 and some draws name no PDP), about some PDPs each time, validly.
    assert!(feedback.len() >= 12, "{} feedback messages", feedback.len());
    for (k, f) in feedback.iter().enumerate() {
        f.validate(&expect).unwrap();
        assert_eq!((f.source, f.sequence), (42, k as u64));
        assert_eq!(f.preferences().unwrap().is_empty(), f.is_end_of_episode());
    }
    // Each episode's feedback ends with the user's end-of-episode word for it.
    let ends: Vec<u32> = feedback
        .iter()
        .filter(|f| f.is_end_of_episode())
        .map(|f| f.episode)
        .collect();
    assert_eq!(ends, [0, 1]);
    assert!(feedback.last().unwrap().is_end_of_episode());
}

#[test]
fn simulator_and_user_run_in_lockstep_in_one_process_and_give_the_same_run_twice() {
    let name = format!("nodes-local-{}", std::process::id());
    let (states, feedback) = run::<local::Service>(&name);
    check(&states, &feedback);
    let (again, heard) = run::<local::Service>(&name);
    assert_eq!(again, states);
    assert_eq!(heard, feedback);
}

#[test]
fn the_same_nodes_over_shared_memory_give_the_same_run_as_in_one_process() {
    let name = format!("nodes-ipc-{}", std::process::id());
    let (states, feedback) = run::<ipc::Service>(&name);
    // SAFETY: the run's nodes are gone.
    unsafe { remove_run_leftovers::<ipc::Service>(&name) }.unwrap();
    check(&states, &feedback);
    let (local_states, local_feedback) =
        run::<local::Service>(&format!("nodes-same-{}", std::process::id()));
    assert_eq!(states, local_states);
    assert_eq!(feedback, local_feedback);
}

#[test]
fn a_command_with_nan_is_refused_counted_and_answered_with_the_same_state_again() {
    let name = format!("nodes-nan-{}", std::process::id());
    let (clean, _) = run::<local::Service>(&format!("nodes-clean-{}", std::process::id()));
    let Outcome {
        states, refusals, ..
    } = run_with::<local::Service>(&name, Some(3), quick_learner());
    assert_eq!(refusals.command, 1, "{refusals:?}");
    // Step 3 was published twice (the refusal's answer); apart from that, the same run.
    let step3 = states
        .iter()
        .filter(|s| s.episode == 0 && s.step == 3)
        .count();
    assert_eq!(step3, 2);
    let mut deduplicated = states.clone();
    deduplicated.dedup();
    assert_eq!(deduplicated, clean);
}

#[test]
fn the_learner_logs_every_item_and_its_next_reference_moves_the_way_the_user_said() {
    let name = format!("nodes-learner-{}", std::process::id());
    let outcome = run_with::<local::Service>(&name, None, full_learner());
    // Version 1 before any feedback, then one per finished episode.
    let versions: Vec<u64> = outcome.references.iter().map(|r| r.version).collect();
    assert_eq!(versions, [1, 2, 3]);
    let answers: Vec<&Feedback> = outcome
        .feedback
        .iter()
        .filter(|f| !f.is_end_of_episode())
        .collect();
    assert_eq!(outcome.log.len(), answers.len(), "every item logged");
    // Where the user said "increase" (or "decrease") about a PDP in episode 0, the reference
    // fitted after it is above (below) the defaults the swarm flew there, on balance (measured:
    // 16 of 19; the teacher says the wrong way round one time in ten).
    let env = SwarmEnv::new(swarm()).unwrap();
    let defaults = auc_ipc::pdp::defaults(&env.spec().pdps);
    let after = &outcome.references[1];
    let (mut agree, mut total) = (0, 0);
    for f in answers.iter().filter(|f| f.episode == 0) {
        let k = after
            .times()
            .iter()
            .position(|&t| t >= f.time)
            .unwrap_or(after.knot_len as usize - 1);
        for (i, said) in f.preferences().unwrap() {
            let moved = after.knot(k).0[i] - defaults[i];
            match said {
                Preference::Direction(Direction::Increase) => {
                    total += 1;
                    agree += i32::from(moved > 0.0);
                }
                Preference::Direction(Direction::Decrease) => {
                    total += 1;
                    agree += i32::from(moved < 0.0);
                }
                _ => {}
            }
        }
    }
    assert!(total >= 5, "{total} directions said");
    assert!(
        f64::from(agree) >= 0.7 * f64::from(total),
        "{agree} of {total} directions followed"
    );
    // And the whole run, learner included, is the same twice.
    let again = run_with::<local::Service>(&name, None, full_learner());
    assert_eq!(again.references, outcome.references);
    assert_eq!(again.log, outcome.log);
}
