//! `auc single`: the method end to end in one process. The pipeline's own nodes — simulator,
//! controller, learner, a simulated user — and the coordinator's episode driver, over
//! iceoryx2's in-process service, stepped in turn (deterministic: the same seed and
//! configuration give the same `results.json`, byte for byte).

use std::path::Path;

use anyhow::{Context as _, bail};
use auc_controller::node::{ControllerNode, ReferenceFollower, Segmenting};
use auc_ipc::link::{CONTROL, FEEDBACK, Inbox, Link, Outbox, REFERENCE, SIM_STATE, Service, local};
use auc_ipc::message::{Control, ControlKind, Feedback, Reference, SimState};
use auc_ipc::node::{NodeError, PipelineNode, Progress, run_round_robin};
use auc_learner::node::LearnerNode;
use auc_learner::{GplvmConfig, Learner};
use auc_sim::Domain;
use auc_sim::node::SimNode;
use auc_users::node::{UserNode, Watches};
use auc_users::{PartialTeacher, TargetTrajectory, TeacherConfig, Wish};
use serde::Serialize;

use crate::cli::RunArgs;
use crate::config::AucConfig;

/// The run's id on the wire.
const RUN_ID: u64 = 1;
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
    /// Feedback messages the user sent during it.
    pub feedback: u64,
    /// RMS gap between the PDPs the user judged and its target over the episode, each PDP in
    /// units of its range.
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
    /// Feedback messages over the run.
    pub feedback_total: u64,
    /// The last episode's PDP error.
    pub final_pdp_error: f64,
    /// Messages the nodes refused (simulator, controller, learner, user).
    pub refused: [u64; 4],
}

/// The coordinator's part of the run: starts each episode once the reference fitted to the
/// last one is in, accumulates the figures, stops the run after the last episode.
struct EpisodeDriver<S: Service> {
    control: Outbox<S, Control>,
    states: Inbox<S, SimState>,
    feedback: Inbox<S, Feedback>,
    references: Inbox<S, Reference>,
    user: TargetTrajectory,
    watches: Watches,
    episodes: u32,
    seed: u64,
    sequence: u64,
    started: bool,
    pending: Option<u32>,
    latest: Option<Reference>,
    flown_with: u64,
    /// `(time, judged PDPs)` of the episode under way.
    trace: Vec<(f64, Vec<f64>)>,
    current: Option<EpisodeResult>,
    results: Vec<EpisodeResult>,
    progress: Vec<String>,
}

impl<S: Service> EpisodeDriver<S> {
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
        self.trace.clear();
        self.send(ControlKind::Start, episode)
    }

    fn watch(&mut self, s: &SimState) {
        let Some(current) = &mut self.current else {
            return;
        };
        if s.episode != current.episode {
            return;
        }
        let judged = match self.watches {
            Watches::Applied => s.applied_pdps(),
            Watches::Measured => s.measured_pdps(),
        };
        self.trace.push((s.time, judged.to_vec()));
        if s.step > 0 {
            current.steps = s.step;
            current.episode_return += s.reward;
            current.collisions += u64::from(s.collisions);
            current.min_agent_clearance = current.min_agent_clearance.min(s.min_agent_distance);
            current.min_obstacle_clearance =
                current.min_obstacle_clearance.min(s.min_obstacle_distance);
        }
        if s.done == 1 {
            let times: Vec<f64> = self.trace.iter().map(|(t, _)| *t).collect();
            let rows: Vec<Vec<f64>> = self.trace.iter().map(|(_, p)| p.clone()).collect();
            current.pdp_error = self.user.error(&times, &rows);
            self.pending = Some(s.episode + 1);
        }
    }
}

impl<S: Service> PipelineNode for EpisodeDriver<S> {
    fn name(&self) -> &str {
        "coordinator"
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let fail = |e| NodeError::new("coordinator", e);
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
        while let Some(f) = self.feedback.receive().map_err(fail)? {
            worked = true;
            if let Some(current) = &mut self.current
                && !f.is_end_of_episode()
                && f.episode == current.episode
            {
                current.feedback += 1;
            }
        }
        while let Some(s) = self.states.receive().map_err(fail)? {
            worked = true;
            self.watch(&s);
        }
        let latest = self.latest.map_or(0, |r| r.version);
        if let Some(next) = self.pending
            && latest > u64::from(next)
        {
            self.pending = None;
            worked = true;
            if let Some(done) = self.current.take() {
                self.progress.push(format!(
                    "episode {}: {} steps, {} feedback, PDP error {:.4}, return {:.3}",
                    done.episode, done.steps, done.feedback, done.pdp_error, done.episode_return
                ));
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

/// Runs `auc single`.
///
/// # Errors
/// A domain the pipeline does not serve yet, an existing run directory, or a node's failure.
pub fn run(config: &AucConfig, args: &RunArgs, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let domain: Domain = args.domain.parse()?;
    if domain != Domain::DroneSwarm {
        bail!(
            "the pipeline runs the drone swarm so far; {domain} needs the behaviour-policy \
             controller node, which is not built yet"
        );
    }
    anyhow::ensure!(args.episodes >= 1, "--episodes must be at least 1");
    if args.out.exists() {
        bail!(
            "{} exists: give a new run directory (a run never overwrites another)",
            args.out.display()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let seed = args.seed.unwrap_or(config.seed);
    let results = single::<local::Service>(config, seed, args.episodes, &args.out, out)?;
    write_run(config, &args.out, &results)?;
    writeln!(
        out,
        "feedback {} over {} episodes; PDP error {:.4} → {:.4}",
        results.feedback_total,
        results.episodes.len(),
        results.episodes.first().map_or(f64::NAN, |e| e.pdp_error),
        results.final_pdp_error
    )?;
    writeln!(
        out,
        "results in {}",
        args.out.join("results.json").display()
    )?;
    Ok(())
}

fn write_run(config: &AucConfig, dir: &Path, results: &RunResults) -> anyhow::Result<()> {
    let write = |name: &str, text: String| {
        std::fs::write(dir.join(name), text).with_context(|| format!("writing {name}"))
    };
    write("config.toml", config.to_toml()?)?;
    write(
        "results.json",
        serde_json::to_string_pretty(results)? + "\n",
    )?;
    Ok(())
}

/// Builds the nodes for the drone swarm over `S` and runs them in turn.
fn single<S: Service>(
    config: &AucConfig,
    seed: u64,
    episodes: u32,
    dir: &Path,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<RunResults> {
    let (_, env) = super::make_env(config, "drone-swarm")?;
    let spec = env.spec().clone();
    let duration = spec.episode_steps as f64 * spec.control_timestep;
    let link = Link::<S>::join(&format!("single-{}", std::process::id()), "single")?;
    let mut sim = SimNode::<S>::new(env, RUN_ID, &link)?;

    let target =
        TargetTrajectory::generate(seed, &spec.pdps, &Wish::drone_swarm(&spec.pdps), duration)?;
    let teacher =
        PartialTeacher::new(target.clone(), TeacherConfig::default(), seed ^ 0x7eac_4e55)?;
    let users_domain = auc_users::node::Domain {
        specs: spec.pdps.clone(),
        observation_dim: spec.observation_dim,
        action_dim: spec.action_dim,
        duration,
    };
    let mut user = UserNode::<S>::new(
        teacher,
        Watches::Applied,
        (RUN_ID, USER_SOURCE),
        users_domain,
        &link,
    )?;

    let controller_domain = auc_controller::node::Domain {
        specs: spec.pdps.clone(),
        observation_dim: spec.observation_dim,
        action_dim: spec.action_dim,
        duration,
    };
    let mut controller = ControllerNode::<S>::new(
        Box::new(ReferenceFollower::new(spec.pdps.clone())),
        RUN_ID,
        controller_domain,
        Segmenting {
            min_duration: 1.0,
            tolerance: 0.05,
        },
        &link,
    )?;

    let mut driver = EpisodeDriver {
        control: link.outbox(&CONTROL)?,
        states: link.inbox(&SIM_STATE)?,
        feedback: link.inbox(&FEEDBACK)?,
        references: link.inbox(&REFERENCE)?,
        user: target,
        watches: Watches::Applied,
        episodes,
        seed,
        sequence: 0,
        started: false,
        pending: None,
        latest: None,
        flown_with: 0,
        trace: Vec::new(),
        current: None,
        results: Vec::new(),
        progress: Vec::new(),
    };
    // The learner publishes its first reference as it starts: every subscriber is in place
    // by then.
    let learner_config = GplvmConfig {
        latent_dims: super::learn::latent_dims(&config.learner, spec.pdps.len()),
        seed,
        ..config.learner.clone()
    };
    let space = super::learn::pdp_space(&spec);
    let learner = Learner::open(&dir.join("feedback.jsonl"), space, learner_config)?;
    let learner_domain = auc_learner::node::Domain {
        specs: spec.pdps.clone(),
        observation_dim: spec.observation_dim,
        action_dim: spec.action_dim,
        duration,
    };
    let mut learner =
        LearnerNode::<S>::new(learner, RUN_ID, learner_domain, (KNOTS, false), &link)?;

    run_round_robin(&mut [
        &mut driver,
        &mut sim,
        &mut controller,
        &mut learner,
        &mut user,
    ])?;
    for line in &driver.progress {
        writeln!(out, "{line}")?;
    }
    let reference = driver
        .latest
        .ok_or_else(|| anyhow::anyhow!("no reference was published"))?;
    let times = reference.times().to_vec();
    let knots: Vec<(Vec<f64>, Vec<f64>)> = (0..reference.knot_len as usize)
        .map(|k| {
            let (m, v) = reference.knot(k);
            (m.to_vec(), v.to_vec())
        })
        .collect();
    let final_reference = serde_json::json!({
        "version": reference.version,
        "times": times,
        "mean": knots.iter().map(|k| k.0.clone()).collect::<Vec<_>>(),
        "var": knots.iter().map(|k| k.1.clone()).collect::<Vec<_>>(),
    });
    std::fs::write(
        dir.join("reference.json"),
        serde_json::to_string_pretty(&final_reference)? + "\n",
    )
    .context("writing reference.json")?;
    let feedback_total = driver.results.iter().map(|e| e.feedback).sum();
    let final_pdp_error = driver.results.last().map_or(f64::NAN, |e| e.pdp_error);
    let sim_refusals = sim.refusals();
    let learner_counts = learner.counts();
    Ok(RunResults {
        domain: "drone-swarm".into(),
        seed,
        episodes: driver.results,
        feedback_total,
        final_pdp_error,
        refused: [
            sim_refusals.control + sim_refusals.command + sim_refusals.out_of_step,
            controller.refused(),
            learner_counts.refused_feedback + learner_counts.refused_states,
            user.refused(),
        ],
    })
}
