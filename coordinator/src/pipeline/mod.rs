//! The pipeline of one run: its nodes built from the configuration and the run seed, the same
//! for `auc single` (every node in one thread) and `auc run` (a process per node), and the
//! coordinator's episode driver.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use auc_controller::node::{AnchorRule, ControllerNode, Segmenting};
use auc_controller::safety::SafetyModel;
use auc_controller::swarm_model::FieldSlopes;
use auc_controller::tracking::{
    ReferenceFollower, SwarmMrac, SwarmMracSettings, Tracking, TrackingConfig, TrackingKind,
    VelocityMrac, VelocitySettings,
};
use auc_domains::Physics;
use auc_eval::{EpisodeRecord, Judge, Shown};
use auc_ipc::link::{
    CONTROL, HELLO, Inbox, Link, Outbox, REFERENCE, REQUEST, SIM_STATE, Service, TALLY,
};
use auc_ipc::message::{
    Control, ControlKind, Hello, Reference, Request, RequestKind, Role, RunDomain, SimState, Tally,
};
use auc_ipc::node::{NodeError, PipelineNode, Progress};
use auc_ipc::ports::Refused;
use auc_learner::node::LearnerNode;
use auc_learner::tally::FeedbackTally;
use auc_learner::{GplvmConfig, Learner, PdpSpace};
use auc_sim::node::SimNode;
use auc_sim::swarm::FieldGains;
use auc_sim::{Domain, EnvSpec};
use auc_users::node::{UserNode, Watches};
use auc_users::{PartialTeacher, PartialTeacherConfig, TargetTrajectory};

use crate::config::AucConfig;

/// The run's id on the wire.
pub const RUN_ID: u64 = 1;
/// The simulated user's source id.
const USER_SOURCE: u64 = 1;
pub use auc_learner::node::KNOTS;

pub use auc_eval::{EpisodeResult, Refusals, RunResults};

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
    /// How the simulated user answers (the configuration's `[user]`).
    pub user: PartialTeacherConfig,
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
            user: config.user.clone(),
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
        settle: setup.user.settle.max(setup.settle),
        ..setup.user.clone()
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
    config: &AucConfig,
    setup: &Setup,
    link: &Link<S>,
) -> anyhow::Result<ControllerNode<S>> {
    let node = ControllerNode::new(
        shielded(config, setup, tracking(setup)?)?,
        RUN_ID,
        setup.domain(),
        Segmenting {
            min_duration: setup.controller.min_segment,
            tolerance: setup.controller.segment_tolerance,
        },
        link,
    )?;
    Ok(match safety_model(config, setup)? {
        Some(model) => {
            let rule = AnchorRule {
                below: config.safety.anchor_below.map(|[a, o]| (a, o)),
            };
            node.with_safety((model, config.safety.anchor_every, rule), link)?
        }
        None => node,
    })
}

/// Whether `setup`'s run flies behind the shield: `[safety.shield] enabled` (the default) on the
/// swarm — the other domains have no clearances for it to keep.
pub fn shield_on(config: &AucConfig, setup: &Setup) -> bool {
    config.safety.shield.enabled && setup.domain.is_swarm()
}

/// `tracking` behind the shield where [`shield_on`]: near a collision, every applied PDP at
/// least its default.
fn shielded(
    config: &AucConfig,
    setup: &Setup,
    tracking: Box<dyn Tracking>,
) -> anyhow::Result<Box<dyn Tracking>> {
    if !shield_on(config, setup) {
        return Ok(tracking);
    }
    let settings = config.safety.shield;
    let floor = setup.spec.pdps.iter().map(|p| p.default).collect();
    Ok(Box::new(auc_controller::shield::Shielded::new(
        tracking, floor, settings,
    )?))
}

/// With `[safety] enabled`, the swarm's safety model (the controller sends its `p_safe` to the
/// learner); an error for another domain.
fn safety_model(config: &AucConfig, setup: &Setup) -> anyhow::Result<Option<SafetyModel>> {
    if !config.safety.enabled {
        return Ok(None);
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
    Ok(Some(model))
}

/// Parses a domain name and builds its environment.
///
/// # Errors
/// An unknown domain (listing the known ones), or an environment that cannot be built.
pub fn make_env(config: &AucConfig, name: &str) -> anyhow::Result<(Domain, Box<dyn auc_sim::Env>)> {
    let domain: Domain = name.parse()?;
    let env = auc_sim::make_env(domain, &auc_dm_assets::Layout::from_env(), &config.swarm)
        .with_context(|| format!("building the {domain} environment"))?;
    Ok((domain, env))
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

/// The learner's state file in run directory `dir` (its tally with it).
pub fn learner_state_file(dir: &Path) -> PathBuf {
    dir.join("nodes").join("learner.state.json")
}

/// The simulator's journal in run directory `dir` (every start and applied command, written
/// before the state it leads to is published).
pub fn sim_journal(dir: &Path) -> PathBuf {
    dir.join("nodes").join("sim.journal")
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
        answer_delay: config
            .learner
            .answer_delay
            .or(Some(setup.domain.answer_delay())),
        ..config.learner.clone()
    };
    let space = pdp_space(&setup.spec);
    let learner = Learner::open(&dir.join("feedback.jsonl"), space, learner_config)?;
    let node = LearnerNode::resumable(
        learner,
        RUN_ID,
        setup.domain(),
        (KNOTS, interactive),
        resumable.then(|| learner_state_file(dir)),
        link,
    )?;
    let safety = &config.safety;
    // Behind the shield, what was applied is what the user judged.
    // A restarted learner reads the episode's applied PDPs back from the simulator's journal.
    let sim_journal = sim_journal(dir);
    let node = match shield_on(config, setup) {
        true => node.relative_to_applied(
            resumable.then_some((sim_journal.as_path(), setup.spec.control_timestep)),
        )?,
        false => node,
    };
    if !safety.enabled {
        return Ok(node);
    }
    anyhow::ensure!(
        setup.domain.is_swarm(),
        "[safety] enabled: the safety model is the drone swarm's, not {}'s",
        setup.domain
    );
    // The anchors come from the controller, which owns the model.
    Ok(node.with_safety((safety.lambda, safety.epsilon), link)?)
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

mod driver;
mod oracle;

pub use driver::{EpisodeDriver, Failure, driver};
pub use oracle::OracleNode;
