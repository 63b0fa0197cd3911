//! The simulator and simulated-user nodes on the pipeline, driven in one thread: the simulator
//! steps only when the command for the state it published arrives (lockstep), episodes start
//! and the run stops on control messages, the user's feedback is valid and fixed by the seed —
//! and the run is the same over iceoryx2's in-process service and over its inter-process one.

#![allow(clippy::unwrap_used)]

use auc_ipc::link::{
    COMMAND, CONTROL, FEEDBACK, Inbox, Link, Outbox, SIM_STATE, Service, ipc, local,
    remove_run_leftovers,
};
use auc_ipc::message::{
    Command, Control, ControlKind, Expect, Feedback, MAX_ACTION, MAX_PDPS, SimState, fill,
};
use auc_ipc::node::{NodeError, PipelineNode, Progress, run_round_robin};
use auc_sim::Env as _;
use auc_sim::node::SimNode;
use auc_sim::swarm::{SwarmConfig, SwarmEnv};
use auc_users::node::{Domain, UserNode, Watches};
use auc_users::{PartialTeacher, TargetTrajectory, TeacherConfig, Wish};

/// Starts episodes, records what the simulator publishes and what the user says, and stops the
/// run after `episodes`.
struct Driver<S: Service> {
    control: Outbox<S, Control>,
    states: Inbox<S, SimState>,
    feedback: Inbox<S, Feedback>,
    episodes: u32,
    started: Option<u32>,
    sequence: u64,
    seen: Vec<SimState>,
    heard: Vec<Feedback>,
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
        while let Some(s) = self.states.receive().unwrap() {
            worked = true;
            self.seen.push(s);
            if s.done == 1 {
                let next = s.episode + 1;
                if next < self.episodes {
                    self.started = Some(next);
                    self.send(ControlKind::Start, next);
                } else {
                    self.send(ControlKind::Stop, 0);
                    return Ok(Progress::Finished);
                }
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

/// Two episodes of the 4-drone swarm: what the driver saw and heard.
fn run<S: Service>(run: &str) -> (Vec<SimState>, Vec<Feedback>) {
    let (states, feedback, refusals) = run_with::<S>(run, None);
    assert_eq!(refusals, auc_sim::node::Refusals::default());
    (states, feedback)
}

fn run_with<S: Service>(
    run: &str,
    poison: Option<u32>,
) -> (Vec<SimState>, Vec<Feedback>, auc_sim::node::Refusals) {
    let env = SwarmEnv::new(swarm()).unwrap();
    let spec = env.spec().clone();
    let duration = spec.episode_steps as f64 * spec.control_timestep;
    let link = Link::<S>::join(run, "single").unwrap();
    let mut sim = SimNode::<S>::new(Box::new(env), 1, &link).unwrap();
    let user = TargetTrajectory::generate(5, &spec.pdps, &Wish::drone_swarm(&spec.pdps), duration)
        .unwrap();
    let teacher = TeacherConfig {
        interval: 0.5,
        ..TeacherConfig::default()
    };
    let domain = Domain {
        specs: spec.pdps.clone(),
        observation_dim: spec.observation_dim,
        action_dim: spec.action_dim,
        duration,
    };
    let mut user = UserNode::<S>::new(
        PartialTeacher::new(user, teacher, 77).unwrap(),
        Watches::Applied,
        (1, 42),
        domain,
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
    let mut driver = Driver {
        control: link.outbox(&CONTROL).unwrap(),
        states: link.inbox(&SIM_STATE).unwrap(),
        feedback: link.inbox(&FEEDBACK).unwrap(),
        episodes: 2,
        started: None,
        sequence: 0,
        seen: Vec::new(),
        heard: Vec::new(),
    };
    run_round_robin(&mut [&mut driver, &mut sim, &mut controller, &mut user]).unwrap();
    // The user may still have feedback on its way when the driver stops: take it too.
    while let Some(f) = driver.feedback.receive().unwrap() {
        driver.heard.push(f);
    }
    assert_eq!(user.sent() as usize, driver.heard.len());
    assert_eq!(user.counts().answered, user.sent());
    (driver.seen, driver.heard, sim.refusals())
}

fn check(states: &[SimState], feedback: &[Feedback]) {
    let env = SwarmEnv::new(swarm()).unwrap();
    let spec = env.spec();
    let duration = spec.episode_steps as f64 * spec.control_timestep;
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
    assert!(feedback.len() >= 10, "{} feedback messages", feedback.len());
    for (k, f) in feedback.iter().enumerate() {
        f.validate(&expect).unwrap();
        assert_eq!((f.source, f.sequence), (42, k as u64));
        assert!(!f.said().unwrap().is_empty());
    }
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
    let (states, _, refusals) = run_with::<local::Service>(&name, Some(3));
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
