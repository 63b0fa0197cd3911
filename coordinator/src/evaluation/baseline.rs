//! A baseline's cell: PEBBLE, SURF or MRN taught by B-Pref's oracle teacher judging the return
//! biased toward the user (weight `w_d`), or the reference row, SAC on that biased return itself
//! (no teacher). Every run starts from the baselines' initial behaviour — the swarm's default
//! PDPs (an agent whose mean action is 0, actions about the defaults), a DMC task's initial
//! policy (`policies/initial/<domain>/agent`) — fine-tuning it as `auc baseline train --init`
//! does (no random actions, no state-entropy pre-training, one episode of its behaviour before
//! the first query). It is evaluated before it starts and after every feedback round (the SAC
//! reference: every `interact` steps) by one deterministic episode, judged as AUC's episodes are
//! ([`auc_eval::Judge::error_of`]). A run stops at the first evaluation that completes three
//! within the tolerance, or at its step budget; it is checkpointed every few episodes in its
//! work folder and resumes from there.

use std::path::Path;

use anyhow::Context as _;
use auc_baselines::checkpoint::{read_json, write_json};
use auc_baselines::pbrl::PreferenceEnv;
use auc_baselines::{BaselineError, Method, Pbrl, PbrlConfig, TeacherConfig};
use auc_controller::ControllerError;
use auc_controller::sac::{ControlEnv, EnvStep, Sac};
use auc_eval::Judge;
use auc_eval::protocol::{Evaluation, Outcome, outcome};
use auc_sim::Domain;
use serde::{Deserialize, Serialize};

use super::budget::Budgets;
use super::calibrate::Calibration;
use crate::commands::baseline::{UserBiasedEnv, checkpoint_in, save, user_biased};
use crate::config::AucConfig;

/// The seed of every evaluation episode (and of the initial behaviour's, for its task reward).
pub const INITIAL_EPISODE_SEED: u64 = 1_000_000;
/// Checkpoint every this many episodes.
const CHECKPOINT_EVERY: u64 = 20;

/// A DMC task's initial policy: the agent in `dir/agent`, without a replay buffer.
///
/// # Errors
/// A missing or damaged agent, or one of other sizes.
pub fn initial_agent(dir: &Path, (obs, act): (usize, usize)) -> anyhow::Result<Sac> {
    let (mut agent, _) = Sac::load(&dir.join("agent")).with_context(|| {
        format!(
            "loading the initial policy in {} (train one with `auc baseline train --unbiased` \
             and `auc baseline export`)",
            dir.display()
        )
    })?;
    anyhow::ensure!(
        agent.dims() == (obs, act),
        "the initial policy in {} has sizes {:?}, the task needs ({obs}, {act})",
        dir.display(),
        agent.dims()
    );
    agent.forget_replay();
    Ok(agent)
}

/// The initial behaviour's action: the initial policy's mean, or (the swarm) `0`, the defaults.
///
/// # Errors
/// The agent's failure.
pub fn initial_action(
    agent: Option<&mut Sac>,
    obs: &[f64],
    act: usize,
) -> Result<Vec<f64>, ControllerError> {
    match agent {
        Some(agent) => agent.act(obs, true),
        None => Ok(vec![0.0; act]),
    }
}

/// The environment of the SAC reference: the task reward less `weight` times the PDP distance,
/// the return the biased teacher judges, as its reward.
struct UserReward<'a> {
    env: &'a mut UserBiasedEnv,
    weight: f64,
}

impl ControlEnv for UserReward<'_> {
    fn observation_dim(&self) -> usize {
        self.env.observation_dim()
    }

    fn action_dim(&self) -> usize {
        self.env.action_dim()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError> {
        self.env.reset(seed)
    }

    fn step(&mut self, action: &[f64]) -> Result<EnvStep, ControllerError> {
        let step = self.env.step(action)?;
        Ok(EnvStep {
            reward: step.reward - self.weight * self.env.pdp_error(),
            ..step
        })
    }
}

impl PreferenceEnv for UserReward<'_> {
    fn pdp_error(&self) -> f64 {
        self.env.pdp_error()
    }
}

/// What a policy does with an observation.
type Act<'a> = dyn FnMut(&[f64]) -> Result<Vec<f64>, ControllerError> + 'a;

/// What the user judged over an episode: per step the time and the PDPs.
pub type Judged = Vec<(f64, Vec<f64>)>;

/// One episode on `env` from the evaluation seed, each action `act(observation)`: what the
/// user judged at each step (time, PDPs) and the mean task reward per step.
///
/// # Errors
/// The environment's or `act`'s failure.
pub fn deterministic_episode(
    env: &mut UserBiasedEnv,
    act: &mut Act<'_>,
) -> Result<(Judged, f64), ControllerError> {
    let mut obs = env.reset(INITIAL_EPISODE_SEED)?;
    let (mut judged, mut reward) = (Vec::new(), 0.0);
    loop {
        let step = env.step(&act(&obs)?)?;
        reward += step.reward;
        if let Some((t, shown)) = env.judged() {
            judged.push((t, shown.to_vec()));
        }
        obs = step.observation;
        if step.terminal || step.truncated {
            break;
        }
    }
    let mean = reward / judged.len().max(1) as f64;
    Ok((judged, mean))
}

/// The PDP error of one deterministic episode of `agent` on `env`, judged by `judge`.
///
/// # Errors
/// The environment's or the agent's failure.
pub fn evaluation_error(
    agent: &mut Sac,
    env: &mut UserBiasedEnv,
    judge: &Judge,
) -> Result<f64, ControllerError> {
    let (judged, _) = deterministic_episode(env, &mut |obs| agent.act(obs, true))?;
    Ok(judge.error_of(&judged))
}

/// One evaluation in the curve, with the steps the run had taken then.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Point {
    evaluation: Evaluation,
    env_steps: u64,
}

/// What a finished baseline run used and reached.
#[derive(Debug, Clone, PartialEq)]
pub struct BaselineRun {
    /// Every evaluation, the first the initial behaviour's: queries asked (the SAC reference:
    /// environment steps) and error.
    pub curve: Vec<Evaluation>,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Queries asked.
    pub queries: u64,
    /// Queries labelled.
    pub labelled: u64,
}

/// The run's settings: PbRL's defaults, the budgets', fine-tuning from the initial behaviour.
fn settings(
    method: Method,
    domain: Domain,
    (seed, weight): (u64, f64),
    budgets: &Budgets,
) -> Result<PbrlConfig, BaselineError> {
    let mut config = PbrlConfig {
        method,
        seed,
        feedback_budget: budgets.queries,
        per_round: budgets.per_round,
        interact: budgets.interact,
        segment: if domain.is_swarm() { 10 } else { 50 },
        seed_steps: 0,
        unsup_steps: budgets.before_first_query,
        unsupervised: false,
        teacher: TeacherConfig {
            bias_weight: weight,
            ..TeacherConfig::oracle()
        },
        ..PbrlConfig::default()
    };
    (config.surf.reward_update, config.surf.inv_label_ratio) = budgets.surf;
    config.sac.buffer_capacity =
        budgets.steps.clamp(config.sac.batch_size as u64, 1_000_000) as usize;
    config.validate()?;
    Ok(config)
}

/// Runs (or resumes, from `work`) user `user`'s run of `method` on `domain`; `sac_reference`
/// makes it the SAC reference (`method` must then be [`Method::Sac`]).
///
/// # Errors
/// A missing initial policy, a damaged checkpoint, a failure in training.
pub fn run(
    config: &AucConfig,
    (method, domain, user): (Method, Domain, u64),
    calibration: &Calibration,
    budgets: &Budgets,
    (work, initial): (&Path, &Path),
    progress: &mut dyn FnMut(&Pbrl, Option<f64>),
) -> anyhow::Result<BaselineRun> {
    let weight = calibration
        .weight
        .with_context(|| format!("{domain}'s calibration has no biased teacher's weight"))?
        .weight;
    let mut env = user_biased(config, domain.name(), user)?;
    let mut eval_env = user_biased(config, domain.name(), user)?;
    let judge = Judge {
        user: env.target().clone(),
        watches: domain.watches(),
        settle: domain.settle(),
    };
    let (obs, act) = (env.observation_dim(), env.action_dim());
    let curve_file = work.join("curve.json");
    let (mut run, mut curve) = match checkpoint_in(work)? {
        Some(dir) => {
            let run =
                Pbrl::load(&dir).with_context(|| format!("resuming from {}", dir.display()))?;
            let steps = run.progress().env_steps;
            let mut curve: Vec<Point> = read_json(&curve_file)?;
            // A curve written just before a checkpoint that did not complete runs ahead of it.
            curve.retain(|p| p.env_steps <= steps);
            (run, curve)
        }
        None => {
            std::fs::create_dir_all(work)
                .with_context(|| format!("creating {}", work.display()))?;
            let settings = settings(method, domain, (user, weight), budgets)?;
            let agent = if domain.is_swarm() {
                let mut agent = Sac::new(
                    obs,
                    act,
                    auc_controller::sac::SacConfig {
                        seed: user,
                        ..settings.sac.clone()
                    },
                )?;
                agent.centre_actor()?;
                agent
            } else {
                initial_agent(&super::calibrate::initial_dir(initial, domain), (obs, act))?
            };
            let mut run = Pbrl::with_agent(settings, agent)?;
            let error = evaluation_error(run.agent(), &mut eval_env, &judge)?;
            let curve = vec![Point {
                evaluation: Evaluation { feedback: 0, error },
                env_steps: 0,
            }];
            write_json(&curve_file, &curve)?;
            save(&run, work)?;
            (run, curve)
        }
    };
    let reference = method == Method::Sac;
    let tolerance = calibration.tolerance;
    let evaluations = |curve: &[Point]| curve.iter().map(|p| p.evaluation).collect::<Vec<_>>();
    let reached = |curve: &[Point]| {
        matches!(
            outcome(&evaluations(curve), tolerance),
            Outcome::Reached { .. }
        )
    };
    let mut last_rounds = run.progress().rounds;
    let mut last_steps = curve.last().map_or(0, |p| p.env_steps);
    while run.progress().env_steps < budgets.steps && !reached(&curve) {
        let next = run.progress().env_steps + 1;
        if reference {
            let mut env = UserReward {
                env: &mut env,
                weight,
            };
            run.train(&mut env, next, &mut |_, _| Ok(()))?;
        } else {
            run.train(&mut env, next, &mut |_, _| Ok(()))?;
        }
        let p = run.progress();
        let due = if reference {
            p.env_steps >= last_steps + budgets.interact
        } else {
            p.rounds > last_rounds
        };
        if due {
            last_rounds = p.rounds;
            last_steps = p.env_steps;
            let error = evaluation_error(run.agent(), &mut eval_env, &judge)?;
            let feedback = if reference { p.env_steps } else { p.queries };
            curve.push(Point {
                evaluation: Evaluation { feedback, error },
                env_steps: p.env_steps,
            });
            progress(&run, Some(error));
        } else {
            progress(&run, None);
        }
        if p.episodes.is_multiple_of(CHECKPOINT_EVERY) {
            write_json(&curve_file, &curve)?;
            save(&run, work)?;
        }
    }
    // The final policy's evaluation, unless the last episode had one.
    if curve
        .last()
        .is_some_and(|c| c.env_steps < run.progress().env_steps)
        && !reached(&curve)
    {
        let p = run.progress();
        let error = evaluation_error(run.agent(), &mut eval_env, &judge)?;
        let feedback = if reference { p.env_steps } else { p.queries };
        curve.push(Point {
            evaluation: Evaluation { feedback, error },
            env_steps: p.env_steps,
        });
    }
    let p = run.progress();
    Ok(BaselineRun {
        curve: evaluations(&curve),
        env_steps: p.env_steps,
        queries: p.queries,
        labelled: p.labelled,
    })
}
