//! A domain's calibration, before any cell runs: tracking's floor and the tolerance from it, the
//! users (a candidate whose initial behaviour is already within the tolerance is replaced by the
//! next seed), and the biased teacher's weight.
//!
//! * `floor_d`: the median over the first K candidate users (seeds `S, S+1, ..`) of the PDP error
//!   of one episode flown with the user's target itself as the reference (the oracle learner,
//!   [`crate::pipeline::OracleNode`]) — the median over candidates, not over the users kept, so
//!   that the tolerance does not depend on the users it selects.
//! * `τ_d = max(0.05, 1.5 × floor_d)` ([`auc_eval::protocol::tolerance`]).
//! * The users: candidates from seed `S` upward whose initial behaviour — one episode with every
//!   PDP at its default, what AUC flies before any feedback and the swarm's baselines start
//!   from — has an error above `τ_d`, the first K of them.
//! * `w_d = max(|r̄_task|, r̄_task − r̄_target) / (D τ_d²)` ([`auc_eval::protocol::bias_weight`]),
//!   `r̄_task` the mean per-step task reward of one deterministic episode of the baselines'
//!   initial behaviour, `r̄_target` the median over the floor's candidates of that of their
//!   targets followed: on the swarm the baselines' plant flying the target's PDPs, on a DMC
//!   task the oracle episode of the floor (the behaviour policy tracking the target).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context as _;
use auc_controller::sac::ControlEnv as _;
use auc_eval::EpisodeResult;
use auc_eval::protocol::{bias_weight, median, tolerance};
use auc_ipc::link::{Link, local};
use auc_ipc::node::{PipelineNode, run_round_robin};
use auc_sim::Domain;
use serde::{Deserialize, Serialize};

use super::baseline::{deterministic_episode, initial_action, initial_agent};
use crate::config::AucConfig;
use crate::pipeline::{self, KNOTS, OracleNode, RUN_ID, Setup};

/// The most candidates looked at for K users, per user.
const CANDIDATES_PER_USER: usize = 10;

/// A domain's calibration (`calibration/<domain>.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The domain.
    pub domain: String,
    /// The first candidate user's seed.
    pub first_seed: u64,
    /// Per candidate of the floor: its seed and the oracle's PDP error.
    pub oracle: Vec<(u64, f64)>,
    /// The median of those.
    pub floor: f64,
    /// `max(0.05, 1.5 × floor)`.
    pub tolerance: f64,
    /// Every candidate looked at for the users: its seed and its initial behaviour's error.
    pub initial: Vec<(u64, f64)>,
    /// The users' seeds, in order.
    pub users: Vec<u64>,
    /// Candidates replaced (initial behaviour within the tolerance).
    pub replaced: usize,
    /// The baselines' initial behaviour's mean per-step task reward, and the biased teacher's
    /// weight from it; `None` where no baseline runs on the domain.
    pub weight: Option<Weight>,
    /// The SHA-256 (hex) of each file the domain's cells read beside the configuration
    /// ([`input_digests`]): a calibration is only valid for the policies it was made with.
    /// `None` in a file written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<BTreeMap<String, String>>,
}

/// The biased teacher's weight on a domain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Weight {
    /// The mean per-step task reward of the baselines' initial behaviour.
    pub mean_task_reward: f64,
    /// The median over the floor's candidates of the mean per-step task reward of their targets
    /// followed.
    pub target_task_reward: f64,
    /// `max(|r̄|, r̄ − r̄_target) / (D τ²)`.
    pub weight: f64,
}

/// What a fixed reference flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fixed {
    /// The user's target.
    Target,
    /// Every PDP at its default.
    Defaults,
}

/// One episode of `setup`'s run flown with a fixed reference, in one process (the pipeline's own
/// simulator, controller and driver): its figures.
///
/// # Errors
/// A node that cannot be made or fails.
pub fn fly_fixed(config: &AucConfig, setup: &Setup, fixed: Fixed) -> anyhow::Result<EpisodeResult> {
    fly_fixed_episodes(config, setup, fixed, 1)?
        .into_iter()
        .next()
        .context("the calibration episode did not finish")
}

/// The first `episodes` episodes of `setup`'s run (their seeds, the run's) flown with a fixed
/// reference: each one's figures. Without the shield, whatever `config` says: the floor is what
/// the controller's tracking alone reaches, and the defaults flown are the behaviour every method
/// starts from (and the one a run behind the shield is compared with), as the baselines fly it.
///
/// # Errors
/// A node that cannot be made or fails.
pub fn fly_fixed_episodes(
    config: &AucConfig,
    setup: &Setup,
    fixed: Fixed,
    episodes: u32,
) -> anyhow::Result<Vec<EpisodeResult>> {
    let mut unshielded = config.clone();
    unshielded.safety.shield.enabled = false;
    let config = &unshielded;
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let k = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = format!("eval-{}-{k}", std::process::id());
    let link = Link::<local::Service>::join(&name, "eval")?;
    let mut sim = pipeline::sim_node(config, setup, &link)?;
    let mut controller = pipeline::controller_node(config, setup, &link)?;
    let mut driver = pipeline::driver(setup, episodes, Vec::new(), &link, None)?;
    let domain = setup.domain();
    let defaults = auc_ipc::pdp::defaults(&setup.spec.pdps);
    let target = &setup.target;
    let at = |t: f64| match fixed {
        Fixed::Target => target.at(t),
        Fixed::Defaults => defaults.clone(),
    };
    let mut learner = OracleNode::fixed(&at, (RUN_ID, &domain), KNOTS, &link)?;
    let mut nodes: Vec<&mut dyn PipelineNode> =
        vec![&mut driver, &mut sim, &mut controller, &mut learner];
    run_round_robin(&mut nodes)?;
    drop(nodes);
    let (results, _) = driver.finish(
        &auc_learner::tally::FeedbackTally::default(),
        &auc_ipc::ports::Refused::default(),
    )?;
    Ok(results.episodes)
}

/// Calibrates `domain` for `users` users from seed `first_seed`; with `baselines`, also the
/// biased teacher's weight (the DMC tasks' from the initial policy under `initial`).
///
/// # Errors
/// An episode that fails, too few candidates outside the tolerance, a missing initial policy.
pub fn calibrate(
    config: &AucConfig,
    domain: Domain,
    (first_seed, users): (u64, usize),
    (policies, initial_policies): (&Path, &Path),
    baselines: bool,
) -> anyhow::Result<Calibration> {
    let users = users.max(1);
    let setup = |seed: u64| Setup::of(config, domain, seed, policies);
    let mut oracle = Vec::with_capacity(users);
    let mut followed = Vec::with_capacity(users);
    for seed in (first_seed..).take(users) {
        let user = setup(seed)?;
        let episode = fly_fixed(config, &user, Fixed::Target)?;
        oracle.push((seed, episode.pdp_error));
        if baselines {
            followed.push(target_task_reward(config, (&user, seed), &episode)?);
        }
    }
    let floor = median(&oracle.iter().map(|o| o.1).collect::<Vec<_>>())
        .with_context(|| format!("the oracle's errors on {domain} are not numbers"))?;
    let tol = tolerance(floor);
    let mut initial = Vec::new();
    let mut kept = Vec::new();
    for seed in (first_seed..).take(users * CANDIDATES_PER_USER) {
        if kept.len() == users {
            break;
        }
        let error = fly_fixed(config, &setup(seed)?, Fixed::Defaults)?.pdp_error;
        initial.push((seed, error));
        if error > tol {
            kept.push(seed);
        }
    }
    anyhow::ensure!(
        kept.len() == users,
        "{domain}: only {} of {} candidate users start outside the tolerance {tol:.4}",
        kept.len(),
        initial.len()
    );
    let weight = match baselines {
        true => {
            let mean_task_reward =
                initial_task_reward(config, domain, initial_dir(initial_policies, domain))?;
            let target_task_reward = median(&followed).with_context(|| {
                format!("the task rewards of {domain}'s targets followed are not numbers")
            })?;
            let pdps = setup(first_seed)?.spec.pdps.len();
            Some(Weight {
                mean_task_reward,
                target_task_reward,
                weight: bias_weight(mean_task_reward, target_task_reward, pdps, tol),
            })
        }
        false => None,
    };
    Ok(Calibration {
        domain: domain.name().to_string(),
        first_seed,
        oracle,
        floor,
        tolerance: tol,
        replaced: initial.len() - kept.len(),
        initial,
        users: kept,
        weight,
        inputs: Some(input_digests(
            domain,
            policies,
            (baselines && domain.dmc().is_some()).then_some(initial_policies),
        )?),
    })
}

/// The SHA-256 (hex) of each file the cells of `domain` read beside the configuration, by a
/// name that does not depend on where it lies: the domain's behaviour policy in `policies`
/// (the swarm's: its safety model), `behaviour/policy.json` and `behaviour/policy.safetensors`,
/// and given `initial` (where baselines run on a DMC task) their initial agent,
/// `initial/agent.json` and `initial/agent.safetensors`. A file that is not there is left out.
///
/// # Errors
/// A file that is there but cannot be read.
pub fn input_digests(
    domain: Domain,
    policies: &Path,
    initial: Option<&Path>,
) -> anyhow::Result<BTreeMap<String, String>> {
    use sha2::Digest as _;
    let behaviour = policies.join(domain.name());
    let mut files = vec![
        ("behaviour/policy.json", behaviour.join("policy.json")),
        (
            "behaviour/policy.safetensors",
            behaviour.join("policy.safetensors"),
        ),
    ];
    if let Some(initial) = initial {
        let agent = initial_dir(initial, domain).join("agent");
        files.push(("initial/agent.json", agent.join("agent.json")));
        files.push(("initial/agent.safetensors", agent.join("agent.safetensors")));
    }
    let mut digests = BTreeMap::new();
    for (name, path) in files {
        if !path.exists() {
            continue;
        }
        let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        let hex: String = sha2::Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        digests.insert(name.to_string(), hex);
    }
    Ok(digests)
}

/// The first input whose digest differs between a stored calibration's `recorded` and the
/// files there now (`now`): its name and both digests (`"absent"` where a side has none).
pub fn changed_input(
    recorded: &BTreeMap<String, String>,
    now: &BTreeMap<String, String>,
) -> Option<(String, String, String)> {
    let absent = || "absent".to_string();
    recorded
        .keys()
        .chain(now.keys())
        .find(|k| recorded.get(*k) != now.get(*k))
        .map(|k| {
            (
                k.clone(),
                recorded.get(k).cloned().unwrap_or_else(absent),
                now.get(k).cloned().unwrap_or_else(absent),
            )
        })
}

/// Where a DMC task's initial policy is: `<initial>/<domain>`.
pub fn initial_dir(initial: &Path, domain: Domain) -> std::path::PathBuf {
    initial.join(domain.name())
}

/// The mean per-step task reward of user `seed`'s target (of `user`) followed: on the swarm one
/// deterministic episode of the baselines' plant flying the target's PDPs (from the initial
/// behaviour's episode seed), on a DMC task the oracle's episode `oracle` (the behaviour policy
/// tracking the target; the baselines' plant has no policy that does).
fn target_task_reward(
    config: &AucConfig,
    (user, seed): (&Setup, u64),
    oracle: &EpisodeResult,
) -> anyhow::Result<f64> {
    if !user.domain.is_swarm() {
        return Ok(oracle.episode_return / f64::from(oracle.steps.max(1)));
    }
    let mut env = crate::commands::baseline::user_biased(config, user.domain.name(), seed)?;
    let (target, specs) = (&user.target, &user.spec.pdps);
    let dt = env.time().dt;
    let mut steps = 0_u32;
    let (_, mean) = deterministic_episode(&mut env, &mut |_| {
        // The PDPs held from this step's start are judged against the target there.
        let at = f64::from(steps) * dt;
        steps += 1;
        Ok(auc_ipc::pdp::action_for_pdps_about_defaults(
            &target.at(at),
            specs,
        ))
    })?;
    Ok(mean)
}

/// The mean per-step task reward of one deterministic episode of the baselines' initial
/// behaviour on `domain` (the user does not matter: the task reward does not know them).
fn initial_task_reward(
    config: &AucConfig,
    domain: Domain,
    initial: std::path::PathBuf,
) -> anyhow::Result<f64> {
    let mut env = crate::commands::baseline::user_biased(config, domain.name(), 0)?;
    let mut agent = match domain.is_swarm() {
        true => None,
        false => Some(initial_agent(
            &initial,
            (env.observation_dim(), env.action_dim()),
        )?),
    };
    let act = env.action_dim();
    let (_, mean) = deterministic_episode(&mut env, &mut |obs| {
        initial_action(agent.as_mut(), obs, act)
    })?;
    Ok(mean)
}
