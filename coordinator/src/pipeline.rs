//! The pipeline of one run: its nodes built from the configuration and the run seed, the same
//! for `auc single` (every node in one thread) and `auc run` (a process per node), and the
//! coordinator's episode driver.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use auc_controller::node::{ControllerNode, Segmenting};
use auc_controller::safety::SafetyModel;
use auc_controller::swarm_model::FieldSlopes;
use auc_controller::tracking::{
    ReferenceFollower, SwarmMrac, SwarmMracSettings, Tracking, TrackingConfig, TrackingKind,
    VelocityMrac, VelocitySettings,
};
use auc_domains::Physics;
use auc_ipc::link::{
    CONTROL, HELLO, Inbox, Link, Outbox, REFERENCE, REQUEST, SIM_STATE, Service, TALLY,
};
use auc_ipc::message::{
    Control, ControlKind, Hello, Reference, Request, RequestKind, Role, RunDomain, SimState, Tally,
};
use auc_ipc::node::{NodeError, PipelineNode, Progress};
use auc_learner::node::LearnerNode;
use auc_learner::tally::FeedbackTally;
use auc_learner::{GplvmConfig, Learner, PdpSpace};
use auc_sim::node::SimNode;
use auc_sim::swarm::FieldGains;
use auc_sim::{Domain, EnvSpec};
use auc_users::node::{Perception, UserNode, Watches};
use auc_users::{PartialTeacher, PartialTeacherConfig, TargetTrajectory};
use serde::Serialize;

use crate::config::AucConfig;

/// The run's id on the wire.
pub const RUN_ID: u64 = 1;
/// The simulated user's source id.
const USER_SOURCE: u64 = 1;
/// Knots of a reference.
const KNOTS: usize = 61;

/// What one episode gave, every figure fixed by the seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// Episode index.
    pub episode: u32,
    /// The reference version it was flown with.
    pub reference_version: u64,
    /// Feedback items the learner took in about it (its tally).
    pub feedback: u64,
    /// RMS gap between the PDPs the user judged (the swarm's as applied, a DMC task's velocity
    /// as the user perceives it: measured, averaged over half a second) and its target, over
    /// the episode from its settling time on, each PDP in units of its range.
    pub pdp_error: f64,
    /// Return under the domain's reward.
    pub episode_return: f64,
    /// Control steps.
    pub steps: u32,
    /// Colliding pair-steps.
    pub collisions: u64,
    /// Closest drone–drone clearance (m).
    pub min_agent_clearance: f64,
    /// Closest drone–obstacle clearance (m).
    pub min_obstacle_clearance: f64,
}

/// `results.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunResults {
    /// The domain.
    pub domain: String,
    /// The run seed.
    pub seed: u64,
    /// Per episode.
    pub episodes: Vec<EpisodeResult>,
    /// Feedback items the learner took in over the run.
    pub feedback_total: u64,
    /// Of those, per source.
    pub feedback_by_source: std::collections::BTreeMap<u64, u64>,
    /// The last episode's PDP error.
    pub final_pdp_error: f64,
    /// Messages refused, by reason and by node.
    pub refused: Refusals,
}

/// What a run's nodes refused: the learner's feedback by reason (its tally), the other
/// messages by the node that refused them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Refusals {
    /// Feedback that failed a message check.
    pub malformed: u64,
    /// Feedback that passed the checks but could not be used.
    pub unusable: u64,
    /// Feedback over the rate limit.
    pub rate_limited: u64,
    /// Simulator states the learner refused.
    pub learner_states: u64,
    /// Messages the simulator refused (controls, commands, commands out of step).
    pub simulator: u64,
    /// Messages the controller refused.
    pub controller: u64,
    /// Messages the simulated user refused.
    pub user: u64,
    /// Clients' requests the coordinator refused.
    pub requests: u64,
}

/// What the nodes other than the learner refused (simulator, controller, user).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeRefusals {
    /// The simulator's.
    pub simulator: u64,
    /// The controller's.
    pub controller: u64,
    /// The simulated user's.
    pub user: u64,
}

/// Where whoever watches the node processes reports one that ended: what happened, and whether
/// it was interrupted (a signal) rather than failed.
pub type Failure = std::sync::Arc<std::sync::Mutex<Option<(String, bool)>>>;

/// The coordinator's part of the run: waits for every node's greeting (between processes),
/// starts each episode once the reference fitted to the last one is in, accumulates the
/// figures, stops the run after the last episode.
pub struct EpisodeDriver<'a, S: Service> {
    /// Where each finished episode's line is written as it finishes.
    live: Option<&'a mut dyn std::io::Write>,
    hellos: Inbox<S, Hello>,
    /// Roles still to greet before the first episode.
    awaiting: Vec<Role>,
    /// Set by whoever watches the node processes: a message when one of them failed.
    failure: Failure,
    control: Outbox<S, Control>,
    states: Inbox<S, SimState>,
    tallies: Inbox<S, Tally>,
    /// Per episode, the items the learner's latest tally of it says it took in.
    tallied: std::collections::BTreeMap<u32, u64>,
    references: Inbox<S, Reference>,
    user: TargetTrajectory,
    domain: &'static str,
    watches: Watches,
    settle: f64,
    episodes: u32,
    seed: u64,
    sequence: u64,
    started: bool,
    pending: Option<u32>,
    latest: Option<Reference>,
    flown_with: u64,
    await_references: bool,
    requests: Inbox<S, Request>,
    refused_requests: u64,
    /// The reference the episode under way is flown with.
    flying: Option<Reference>,
    /// The last finished episode: the reference it flew with and, per state, time, applied
    /// and measured PDPs.
    last_episode: Option<(Reference, Vec<crate::report::Shown>)>,
    /// What the episode under way showed, state by state.
    shown: Vec<crate::report::Shown>,
    /// The last state taken in: episode and step.
    seen: Option<(u32, u32)>,
    /// The measured PDPs as the user perceives them, state by state.
    perceived: Vec<Vec<f64>>,
    perception: Perception,
    current: Option<EpisodeResult>,
    results: Vec<EpisodeResult>,
}

impl<'a, S: Service> EpisodeDriver<'a, S> {
    /// Whether each episode waits for the reference fitted to the last (a simulated user's
    /// end-of-episode word makes the learner publish it); without a simulated user the next
    /// episode starts at once with the latest reference.
    pub fn awaiting_references(mut self, wait: bool) -> Self {
        self.await_references = wait;
        self
    }

    /// Tells every node to stop (the run is being ended early).
    ///
    /// # Errors
    /// A failed send.
    pub fn stop(&mut self) -> Result<(), NodeError> {
        let episode = self.episode_now();
        self.send(ControlKind::Stop, episode)
    }

    fn episode_now(&self) -> u32 {
        self.current.as_ref().map_or(0, |c| c.episode)
    }

    fn send(&mut self, kind: ControlKind, episode: u32) -> Result<(), NodeError> {
        let seed = self
            .seed
            .wrapping_mul(1000)
            .wrapping_add(u64::from(episode))
            % (1 << 32);
        let control = Control::new(RUN_ID, self.sequence, kind, episode, seed);
        self.sequence += 1;
        self.control
            .send(control)
            .map(|_| ())
            .map_err(|e| NodeError::new("coordinator", e))
    }

    fn start(&mut self, episode: u32) -> Result<(), NodeError> {
        self.flown_with = self.latest.map_or(0, |r| r.version);
        self.flying = self.latest;
        self.shown.clear();
        self.perceived.clear();
        self.current = Some(EpisodeResult {
            episode,
            reference_version: self.flown_with,
            feedback: 0,
            pdp_error: 0.0,
            episode_return: 0.0,
            steps: 0,
            collisions: 0,
            min_agent_clearance: f64::INFINITY,
            min_obstacle_clearance: f64::INFINITY,
        });
        self.send(ControlKind::Start, episode)
    }

    fn watch(&mut self, s: &SimState) {
        let Some(current) = &mut self.current else {
            return;
        };
        if s.episode != current.episode {
            return;
        }
        // A state seen already (a restarted simulator publishes its episode again).
        if self
            .seen
            .is_some_and(|(e, step)| e == s.episode && s.step <= step)
        {
            return;
        }
        self.seen = Some((s.episode, s.step));
        if s.step == 0 {
            self.perception = Perception::default();
        }
        self.shown.push((
            s.time,
            s.applied_pdps().to_vec(),
            s.measured_pdps().to_vec(),
        ));
        self.perceived
            .push(self.perception.see(s.time, s.measured_pdps()));
        if s.step > 0 {
            current.steps = s.step;
            current.episode_return += s.reward;
            current.collisions += u64::from(s.collisions);
            current.min_agent_clearance = current.min_agent_clearance.min(s.min_agent_distance);
            current.min_obstacle_clearance =
                current.min_obstacle_clearance.min(s.min_obstacle_distance);
        }
        if s.done == 1 {
            // The error is over what the user judges: the applied or the measured PDPs.
            let judged = self
                .shown
                .iter()
                .zip(&self.perceived)
                .filter(|((t, ..), _)| *t >= self.settle);
            let times: Vec<f64> = judged.clone().map(|((t, ..), _)| *t).collect();
            let judged: Vec<Vec<f64>> = judged
                .map(|((_, applied, _), perceived)| match self.watches {
                    Watches::Applied => applied.clone(),
                    Watches::Measured => perceived.clone(),
                })
                .collect();
            current.pdp_error = self.user.error(&times, &judged);
            if let Some(reference) = self.flying {
                self.last_episode = Some((reference, std::mem::take(&mut self.shown)));
            }
            self.pending = Some(s.episode + 1);
        }
    }
}

impl<S: Service> PipelineNode for EpisodeDriver<'_, S> {
    fn name(&self) -> &str {
        "coordinator"
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let fail = |e| NodeError::new("coordinator", e);
        if let Some((message, interrupted)) = self.failure.lock().ok().and_then(|f| f.clone()) {
            return Err(if interrupted {
                NodeError::interrupted("coordinator", &message)
            } else {
                NodeError::new("coordinator", message)
            });
        }
        while let Some(hello) = self.hellos.receive().map_err(fail)? {
            match hello.validate(RUN_ID) {
                Ok(role) => self.awaiting.retain(|r| *r != role),
                Err(e) => {
                    return Err(NodeError::new(
                        "coordinator",
                        format!("a node's greeting: {e}"),
                    ));
                }
            }
        }
        if !self.awaiting.is_empty() {
            return Ok(Progress::Waiting);
        }
        if !self.started {
            self.started = true;
            // The learner's first reference (before any feedback) flies episode 0.
            self.pending = Some(0);
        }
        let mut worked = false;
        while let Some(r) = self.references.receive().map_err(fail)? {
            worked = true;
            self.latest = Some(r);
        }
        // The feedback an episode counts is what the learner took in about it: its tally, sent
        // once it has seen the episode's last state and every message that arrived before.
        while let Some(t) = self.tallies.receive().map_err(fail)? {
            worked = true;
            match t.validate(RUN_ID) {
                Ok(()) => {
                    self.tallied.insert(t.episode, t.accepted);
                }
                Err(e) => {
                    return Err(NodeError::new(
                        "coordinator",
                        format!("the learner's tally: {e}"),
                    ));
                }
            }
        }
        while let Some(s) = self.states.receive().map_err(fail)? {
            worked = true;
            self.watch(&s);
        }
        while let Some(r) = self.requests.receive().map_err(fail)? {
            worked = true;
            match r.validate(RUN_ID) {
                Ok(RequestKind::Pause) => self.send(ControlKind::Pause, self.episode_now())?,
                Ok(RequestKind::Resume) => self.send(ControlKind::Resume, self.episode_now())?,
                Err(_) => self.refused_requests += 1,
            }
        }
        let latest = self.latest.map_or(0, |r| r.version);
        // The episode under way closes once the learner has tallied it.
        let tallied = self
            .current
            .as_ref()
            .is_none_or(|c| self.tallied.contains_key(&c.episode));
        if let Some(next) = self.pending
            && (latest > u64::from(next) || !self.await_references)
            && tallied
        {
            self.pending = None;
            worked = true;
            if let Some(mut done) = self.current.take() {
                done.feedback = self.tallied[&done.episode];
                let line = format!(
                    "episode {}: {} steps, {} feedback, PDP error {:.4}, return {:.3}",
                    done.episode, done.steps, done.feedback, done.pdp_error, done.episode_return
                );
                if let Some(w) = &mut self.live {
                    writeln!(w, "{line}")
                        .and_then(|()| w.flush())
                        .map_err(|e| NodeError::new("coordinator", e))?;
                }
                self.results.push(done);
            }
            if next < self.episodes {
                self.start(next)?;
            } else {
                self.send(ControlKind::Stop, next)?;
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

/// What every node of a run derives from the configuration and the seed.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The domain.
    pub domain: Domain,
    /// The domain's spec.
    pub spec: EnvSpec,
    /// The episode's length (s).
    pub duration: f64,
    /// The run seed.
    pub seed: u64,
    /// The simulated user.
    pub target: TargetTrajectory,
    /// What the user judges: the swarm's PDPs as applied, the DMC tasks' velocity as measured.
    pub watches: Watches,
    /// Where the DMC tasks' behaviour policies are (`<dir>/<domain>`).
    pub policies: PathBuf,
    /// The controller's settings.
    pub controller: TrackingConfig,
    /// The swarm's field gains (its MRAC's reference models).
    pub gains: FieldGains,
    /// Episode time before which the user does not judge, and the PDP error is not taken (s):
    /// a DMC task starts from rest, and its first seconds say nothing about the velocity
    /// asked.
    pub settle: f64,
}

impl Setup {
    /// The run of `seed` on `domain`, the DMC tasks' behaviour policies under `policies`.
    ///
    /// # Errors
    /// An unknown domain, an environment that cannot be built, or a user that cannot be drawn.
    pub fn new(
        config: &AucConfig,
        domain: &str,
        seed: u64,
        policies: &Path,
    ) -> anyhow::Result<Self> {
        Self::of(config, domain.parse()?, seed, policies)
    }

    /// The run of `seed` on `domain` (one of the registry's, or any other definition).
    ///
    /// # Errors
    /// An environment that cannot be built, or a user that cannot be drawn.
    pub fn of(
        config: &AucConfig,
        domain: Domain,
        seed: u64,
        policies: &Path,
    ) -> anyhow::Result<Self> {
        let env = auc_sim::make_env(domain, &auc_dm_assets::Layout::from_env(), &config.swarm)
            .with_context(|| format!("building the {domain} environment"))?;
        let spec = env.spec().clone();
        let duration = spec.duration();
        let wish = domain.wish(&spec.pdps);
        let target = TargetTrajectory::generate(seed, &spec.pdps, &wish, duration)?;
        Ok(Self {
            domain,
            spec,
            duration,
            seed,
            target,
            watches: domain.watches(),
            policies: policies.to_path_buf(),
            controller: config.controller,
            gains: config.swarm.gains.clone(),
            settle: domain.settle(),
        })
    }

    /// What every node knows of the domain.
    pub fn domain(&self) -> RunDomain {
        RunDomain {
            specs: self.spec.pdps.clone(),
            observation_dim: self.spec.observation_dim,
            action_dim: self.spec.action_dim,
            duration: self.duration,
        }
    }
}

/// The simulator node.
///
/// # Errors
/// An environment or a topic that cannot be made.
pub fn sim_node<S: Service>(
    config: &AucConfig,
    setup: &Setup,
    link: &Link<S>,
) -> anyhow::Result<SimNode<S>> {
    let env = auc_sim::make_env(
        setup.domain,
        &auc_dm_assets::Layout::from_env(),
        &config.swarm,
    )
    .with_context(|| format!("building the {} environment", setup.domain))?;
    Ok(SimNode::new(env, RUN_ID, link)?)
}

/// The simulated user's node.
///
/// # Errors
/// A teacher or a topic that cannot be made.
pub fn user_node<S: Service>(setup: &Setup, link: &Link<S>) -> anyhow::Result<UserNode<S>> {
    let config = PartialTeacherConfig {
        // A DMC task starts from rest: its first seconds say nothing about the velocity asked.
        settle: setup.settle,
        ..PartialTeacherConfig::default()
    };
    let teacher = PartialTeacher::new(setup.target.clone(), config, setup.seed ^ 0x7eac_4e55)?;
    Ok(UserNode::new(
        teacher,
        setup.watches,
        (RUN_ID, USER_SOURCE),
        setup.domain(),
        link,
    )?)
}

/// What turns the reference into commands on the run's domain.
///
/// # Errors
/// A behaviour policy that cannot be loaded or does not fit the task.
pub fn tracking(setup: &Setup) -> anyhow::Result<Box<dyn Tracking>> {
    let c = &setup.controller;
    let dt = setup.spec.control_timestep;
    let adapt = c.tracking == TrackingKind::Mrac;
    Ok(match setup.domain.physics() {
        Physics::Swarm if !adapt => Box::new(ReferenceFollower::new(setup.spec.pdps.clone())),
        Physics::Swarm => {
            let g = &setup.gains;
            let slopes = FieldSlopes {
                centroid_attraction: g.centroid_attraction,
                centroid_repulsion: g.centroid_repulsion,
                centroid_length: g.centroid_length,
                obstacle: g.obstacle,
                obstacle_length: g.obstacle_length,
            };
            Box::new(SwarmMrac::new(
                setup.spec.pdps.clone(),
                SwarmMracSettings {
                    slopes,
                    gamma: c.swarm_gamma,
                    engage_margin: c.engage_margin,
                    dt,
                    adapted: [
                        c.adapt_attractive_centroid,
                        c.adapt_repulsive_centroid,
                        c.adapt_repulsive_obstacle,
                    ],
                },
            )?)
        }
        Physics::Dmc(_) => {
            let domain = setup.domain;
            let dir = setup.policies.join(domain.name());
            let policy = crate::policies::load_policy(&dir, domain)?;
            anyhow::ensure!(
                policy.dims() == (setup.spec.observation_dim + 1, setup.spec.action_dim),
                "{} was not trained on {domain}",
                dir.display()
            );
            let range = domain
                .commands()
                .with_context(|| format!("{domain} has no commands for a behaviour policy"))?;
            Box::new(VelocityMrac::new(
                policy,
                setup.spec.action_bounds.clone(),
                VelocitySettings {
                    rate: c.velocity_rate,
                    gamma: c.velocity_gamma,
                    command_range: (range.low, range.high),
                    dt,
                    adapt,
                    authority: c.velocity_authority,
                    filter: c.velocity_filter,
                    settle: setup.settle,
                },
            )?)
        }
    })
}

/// The controller node.
///
/// # Errors
/// A tracking or a topic that cannot be made.
pub fn controller_node<S: Service>(
    setup: &Setup,
    link: &Link<S>,
) -> anyhow::Result<ControllerNode<S>> {
    Ok(ControllerNode::new(
        tracking(setup)?,
        RUN_ID,
        setup.domain(),
        Segmenting {
            min_duration: setup.controller.min_segment,
            tolerance: setup.controller.segment_tolerance,
        },
        link,
    )?)
}

/// The learner's view of a domain: its PDPs and the episode's duration.
pub fn pdp_space(spec: &EnvSpec) -> PdpSpace {
    PdpSpace {
        axes: spec.pdps.clone(),
        episode_duration: spec.duration(),
    }
}

/// The latent dimensions used for `dims` PDPs: the configured number, at most `dims − 1` (and
/// 1 for a single PDP).
pub fn latent_dims(config: &GplvmConfig, dims: usize) -> usize {
    config.latent_dims.min(dims.saturating_sub(1)).max(1)
}

/// The learner node, its log `feedback.jsonl` in `dir` (read back if it exists), publishing a
/// reference after every item when `interactive`; it publishes its first reference as it
/// starts — or, when `resumable` and `dir/nodes/learner.state.json` exists (its process is a
/// restart), takes up where the node that died left off.
///
/// # Errors
/// A log that cannot be read, or a topic that cannot be opened.
pub fn learner_node<S: Service>(
    config: &AucConfig,
    setup: &Setup,
    (dir, interactive, resumable): (&Path, bool, bool),
    link: &Link<S>,
) -> anyhow::Result<LearnerNode<S>> {
    let learner_config = GplvmConfig {
        latent_dims: latent_dims(&config.learner, setup.spec.pdps.len()),
        seed: setup.seed,
        ..config.learner.clone()
    };
    let space = pdp_space(&setup.spec);
    let learner = Learner::open(&dir.join("feedback.jsonl"), space, learner_config)?;
    let node = LearnerNode::resumable(
        learner,
        RUN_ID,
        setup.domain(),
        (KNOTS, interactive),
        resumable.then(|| dir.join("nodes").join("learner.state.json")),
        link,
    )?;
    let safety = &config.safety;
    if !safety.enabled {
        return Ok(node);
    }
    anyhow::ensure!(
        setup.domain.is_swarm(),
        "[safety] enabled: the safety model is the drone swarm's, not {}'s",
        setup.domain
    );
    let dir = setup.policies.join(Domain::DRONE_SWARM.name());
    let policy = crate::policies::load_policy(&dir, Domain::DRONE_SWARM)?;
    let model = SafetyModel::new(policy, &config.swarm.layout)
        .with_context(|| format!("the safety model in {}", dir.display()))?;
    let (lambda, epsilon) = (safety.lambda, safety.epsilon);
    let hook = Box::new(move |states: &[(f64, Vec<f64>)]| {
        crate::safety::safety_term(&model, states, lambda, epsilon).map_err(|e| format!("{e:#}"))
    });
    Ok(node.with_safety(hook, safety.anchor_every))
}

/// The coordinator's driver for `episodes` episodes, first waiting for the greetings of
/// `awaiting` (none in one process), writing each finished episode's line to `live`.
///
/// # Errors
/// A topic that cannot be opened.
pub fn driver<'a, S: Service>(
    setup: &Setup,
    episodes: u32,
    awaiting: Vec<Role>,
    link: &Link<S>,
    live: Option<&'a mut dyn std::io::Write>,
) -> anyhow::Result<EpisodeDriver<'a, S>> {
    Ok(EpisodeDriver {
        live,
        hellos: link.inbox(&HELLO)?,
        awaiting,
        failure: std::sync::Arc::default(),
        control: link.outbox(&CONTROL)?,
        states: link.inbox(&SIM_STATE)?,
        tallies: link.inbox(&TALLY)?,
        tallied: std::collections::BTreeMap::new(),
        references: link.inbox(&REFERENCE)?,
        user: setup.target.clone(),
        domain: setup.domain.name(),
        watches: setup.watches,
        settle: setup.settle,
        episodes,
        seed: setup.seed,
        sequence: 0,
        started: false,
        pending: None,
        latest: None,
        flown_with: 0,
        await_references: true,
        requests: link.inbox(&REQUEST)?,
        refused_requests: 0,
        flying: None,
        last_episode: None,
        shown: Vec::new(),
        seen: None,
        perceived: Vec::new(),
        perception: Perception::default(),
        current: None,
        results: Vec::new(),
    })
}

impl<S: Service> EpisodeDriver<'_, S> {
    /// Where the process watcher reports a failed node.
    pub fn failure(&self) -> Failure {
        self.failure.clone()
    }

    /// The results of the finished run, and its last reference: the feedback counts are the
    /// learner's final `tally`, the other refusals the nodes' own.
    ///
    /// # Errors
    /// A run that published no reference.
    pub fn finish(
        &self,
        tally: &FeedbackTally,
        nodes: NodeRefusals,
    ) -> anyhow::Result<(RunResults, serde_json::Value)> {
        let reference = self
            .latest
            .ok_or_else(|| anyhow::anyhow!("no reference was published"))?;
        let knots: Vec<(Vec<f64>, Vec<f64>)> = (0..reference.knot_len as usize)
            .map(|k| {
                let (m, v) = reference.knot(k);
                (m.to_vec(), v.to_vec())
            })
            .collect();
        let final_reference = serde_json::json!({
            "version": reference.version,
            "times": reference.times(),
            "mean": knots.iter().map(|k| k.0.clone()).collect::<Vec<_>>(),
            "var": knots.iter().map(|k| k.1.clone()).collect::<Vec<_>>(),
        });
        let mut episodes = self.results.clone();
        for e in &mut episodes {
            e.feedback = tally.accepted_in(e.episode);
        }
        let results = RunResults {
            domain: self.domain.into(),
            seed: self.seed,
            episodes,
            feedback_total: tally.accepted_total(),
            feedback_by_source: tally.accepted_by_source(),
            final_pdp_error: self.results.last().map_or(f64::NAN, |e| e.pdp_error),
            refused: Refusals {
                malformed: tally.refused.malformed,
                unusable: tally.refused.unusable,
                rate_limited: tally.refused.rate_limited,
                learner_states: tally.refused_states,
                simulator: nodes.simulator,
                controller: nodes.controller,
                user: nodes.user,
                requests: self.refused_requests,
            },
        };
        Ok((results, final_reference))
    }
}

impl<S: Service> EpisodeDriver<'_, S> {
    /// Writes `report.md` into `dir`: the episodes' table and, for each PDP, a plot of the last
    /// episode (`pdp-<i>.svg`): the user's target, the reference flown with (mean ± 2σ), the
    /// applied and the measured PDP.
    ///
    /// # Errors
    /// A file that cannot be written.
    pub fn write_report(&self, dir: &Path, results: &RunResults) -> anyhow::Result<()> {
        let mut md = format!(
            "# AUC run: {}, seed {}\n\n{} episodes, {} feedback messages; PDP error against the \
             user's target (RMS, in units of each PDP's range) {:.4} in the first episode, {:.4} \
             in the last.\n\n",
            results.domain,
            results.seed,
            results.episodes.len(),
            results.feedback_total,
            results.episodes.first().map_or(f64::NAN, |e| e.pdp_error),
            results.final_pdp_error,
        );
        md.push_str(
            "| episode | reference | feedback | PDP error | return | steps | collisions | \
             closest drone–drone (m) | closest drone–obstacle (m) |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        for e in &results.episodes {
            md.push_str(&format!(
                "| {} | v{} | {} | {:.4} | {:.3} | {} | {} | {:.3} | {:.3} |\n",
                e.episode,
                e.reference_version,
                e.feedback,
                e.pdp_error,
                e.episode_return,
                e.steps,
                e.collisions,
                e.min_agent_clearance,
                e.min_obstacle_clearance
            ));
        }
        let r = &results.refused;
        md.push_str(&format!(
            "\nFeedback refused: {} malformed, {} unusable, {} over the rate limit. Other \
             messages refused: {} states by the learner, {} by the simulator, {} by the \
             controller, {} by the user, {} client requests.\n",
            r.malformed,
            r.unusable,
            r.rate_limited,
            r.learner_states,
            r.simulator,
            r.controller,
            r.user,
            r.requests
        ));
        if let Some((reference, shown)) = &self.last_episode {
            md.push_str("\n## The last episode, PDP by PDP\n\n");
            for (i, spec) in self.user.specs().iter().enumerate() {
                let name = format!("pdp-{i}.svg");
                let svg = crate::report::pdp_plot(spec, i, &self.user, reference, shown);
                std::fs::write(dir.join(&name), svg).with_context(|| format!("writing {name}"))?;
                md.push_str(&format!("![{}]({name})\n\n", spec.name));
            }
            md.push_str(
                "Black: the user's target. Blue: the reference the episode flew with, mean and \
                 ± 2σ. Orange: the applied PDP. Grey: the measured PDP.\n",
            );
        }
        std::fs::write(dir.join("report.md"), md).context("writing report.md")
    }
}

/// Writes the run directory's files: the configuration, `results.json`, `reference.json`.
///
/// # Errors
/// A file that cannot be written.
pub fn write_run(
    config: &AucConfig,
    dir: &Path,
    results: &RunResults,
    reference: &serde_json::Value,
) -> anyhow::Result<()> {
    let write = |name: &str, text: String| {
        std::fs::write(dir.join(name), text).with_context(|| format!("writing {name}"))
    };
    write("config.toml", config.to_toml()?)?;
    write(
        "results.json",
        serde_json::to_string_pretty(results)? + "\n",
    )?;
    write(
        "reference.json",
        serde_json::to_string_pretty(reference)? + "\n",
    )?;
    Ok(())
}
