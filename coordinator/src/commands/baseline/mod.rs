//! `auc baseline train`: PEBBLE, SURF or Meta-Reward-Net on a domain, taught by B-Pref's
//! scripted teacher judging the return biased toward a simulated user (thesis §4).
//!
//! **Where they act.** In the drone swarm the baselines' actions are the four PDPs, mapped onto
//! their ranges about their defaults (action 0 is the default PDPs, ±1 each end of the range:
//! `auc_ipc::pdp::action_about_defaults`) and held for the safety task's `action_repeat` steps
//! (the safety model's environment), so what they learn is a PDP trajectory; the task reward is the safety reward.
//! In walker, cheetah and quadruped they act on the joints (`[-1, 1]` mapped onto each
//! actuator's range), the task reward is dm_control's, and the PDP the behaviour shows is the
//! measured forward velocity. Both observations gain the episode's phase `t / duration` (the
//! user's target moves over the episode; without the time a policy could not follow it).
//!
//! **The user's bias** is `auc_baselines::biased` (the distance to the user's target in units of
//! each PDP's range, the phase observation); here, the plants it judges: the swarm's PDPs as
//! applied from a step's start, a DMC task's velocity as measured at its end, not in its first
//! `settle` seconds (it starts from rest), as in the pipeline.
//!
//! **Runs.** `--out` holds `run.json` (what the run is), `config.json` (every setting),
//! `checkpoint/` (replaced whole at each save, every `--checkpoint-every` episodes and at the
//! end; a run started again on the same folder resumes from it), and at the end `summary.json`
//! (deterministic for a seed: the queries used, the curve of PDP error, true and user-biased
//! return against queries, a deterministic evaluation) and `timing.json` (wall time and where it
//! went).

use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, bail};
use auc_baselines::biased::{EpisodeTime, JudgedPlant, Moment, UserBiased};
use auc_baselines::checkpoint::{read_json, write_json};
use auc_baselines::{
    EpisodeLog, Evaluation, Method, Pbrl, PbrlConfig, RunProgress, TeacherConfig, TimeSplit,
};
use auc_controller::ControllerError;
use auc_controller::sac::{ControlEnv, EnvStep, Sac};
use auc_dm_assets::Layout;
use auc_domains::Physics;
use auc_sim::dmc::DmcEnv;
use auc_sim::swarm::SwarmEnv;
use auc_sim::{Domain, Env as _};
use serde::{Deserialize, Serialize};

use crate::cli::BaselineArgs;
use crate::config::AucConfig;
use crate::pipeline::Setup;
use auc_eval::plants::SafetyEnv;

/// What the baselines act on.
#[derive(Debug)]
pub enum Plant {
    /// The swarm's safety task: actions are the four PDPs.
    Swarm(Box<SafetyEnv>),
    /// A DMC task: actions are its actuators' controls.
    Dmc(Box<DmcEnv>),
}

/// A domain as the baselines see it: its plant, judged against the simulated user's target.
pub type UserBiasedEnv = UserBiased<Plant>;

use auc_eval::plants::sim_error;

/// Domain `name` with the simulated user of seed `user`, as the baselines see it.
///
/// # Errors
/// An unknown domain, an environment that cannot be built, a user that cannot be drawn.
pub fn user_biased(config: &AucConfig, name: &str, user: u64) -> anyhow::Result<UserBiasedEnv> {
    let setup = Setup::new(config, name, user, Path::new(""))?;
    let spans = setup.spec.pdps.iter().map(|s| s.high - s.low).collect();
    let (plant, dt) = match setup.domain.physics() {
        Physics::Swarm => {
            let env = SwarmEnv::new(config.swarm.clone()).context("building the drone swarm")?;
            let dt = env.spec().control_timestep * config.safety.action_repeat.max(1) as f64;
            (
                Plant::Swarm(Box::new(SafetyEnv {
                    env,
                    task: config.safety,
                })),
                dt,
            )
        }
        Physics::Dmc(_) => {
            let env = DmcEnv::new(setup.domain, &Layout::from_env())
                .with_context(|| format!("building {}", setup.domain))?;
            let dt = env.spec().control_timestep;
            (Plant::Dmc(Box::new(env)), dt)
        }
    };
    let time = EpisodeTime {
        dt,
        duration: setup.duration,
        settle: setup.settle,
    };
    Ok(UserBiased::new(plant, setup.target, spans, time)?)
}

impl JudgedPlant for Plant {
    fn observation_dim(&self) -> usize {
        match self {
            Self::Swarm(env) => env.observation_dim(),
            Self::Dmc(env) => env.spec().observation_dim,
        }
    }

    fn action_dim(&self) -> usize {
        match self {
            Self::Swarm(env) => env.action_dim(),
            Self::Dmc(env) => env.spec().action_dim,
        }
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError> {
        match self {
            Self::Swarm(env) => env.reset(seed),
            Self::Dmc(env) => env.reset(seed % (1 << 32)).map_err(sim_error),
        }
    }

    fn step(&mut self, action: &[f64]) -> Result<(EnvStep, Vec<f64>, Moment), ControllerError> {
        match self {
            Self::Swarm(env) => {
                // Actions about the defaults: a policy whose mean action is near 0 flies near
                // the PDPs AUC starts from. The PDPs held from this moment: judged against the
                // target of this moment.
                let shown = auc_ipc::pdp::action_about_defaults(action, &env.env.spec().pdps);
                Ok((env.step_pdps(&shown)?, shown, Moment::Start))
            }
            Self::Dmc(env) => {
                let bounds = &env.spec().action_bounds;
                if action.len() != bounds.len() {
                    return Err(ControllerError::Shape(format!(
                        "{} actions for {} actuators",
                        action.len(),
                        bounds.len()
                    )));
                }
                let controls = auc_controller::behaviour::scale_action(action, bounds);
                let step = env.step(&controls).map_err(sim_error)?;
                let step = EnvStep {
                    observation: step.observation,
                    reward: step.reward,
                    terminal: false,
                    truncated: step.done,
                };
                Ok((step, vec![env.forward_speed()], Moment::End))
            }
        }
    }
}

/// What a run is; a folder holds one run, and resuming checks it is the same.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RunId {
    method: Method,
    domain: String,
    user: u64,
    seed: u64,
    feedback_budget: u64,
    teacher: TeacherConfig,
}

/// The deterministic record of a finished run.
#[derive(Debug, Clone, Serialize)]
struct Summary<'a> {
    run: &'a RunId,
    steps: u64,
    progress: RunProgress,
    /// Every training episode: its PDP error and returns against the queries asked so far.
    curve: &'a [EpisodeLog],
    /// Deterministic episodes of the final policy.
    evaluation: Evaluation,
    evaluation_episodes: u64,
}

/// Where a run's wall time went.
#[derive(Debug, Clone, Serialize)]
struct Timing {
    wall_s: f64,
    steps_per_s: f64,
    split_s: TimeSplit,
}

fn teacher(name: &str) -> anyhow::Result<TeacherConfig> {
    Ok(match name {
        "oracle" => TeacherConfig::oracle(),
        "mistake" => TeacherConfig::mistake(),
        "noisy" => TeacherConfig::noisy(),
        "skip" => TeacherConfig::skip(),
        "myopic" => TeacherConfig::myopic(),
        "equal" => TeacherConfig::equal(),
        other => bail!(
            "unknown teacher {other:?}: expected oracle, mistake, noisy, skip, myopic or equal"
        ),
    })
}

/// Written last into a checkpoint folder: the folder is whole.
const COMPLETE: &str = "complete";

fn complete(dir: &Path) -> bool {
    dir.join(COMPLETE).is_file()
}

/// The whole checkpoint in `out`, if any: `checkpoint/`, or — after a save that stopped
/// between its renames — `checkpoint.new/` or `checkpoint.old/`, moved into its place first.
pub(crate) fn checkpoint_in(out: &Path) -> anyhow::Result<Option<PathBuf>> {
    let current = out.join("checkpoint");
    if complete(&current) {
        return Ok(Some(current));
    }
    for other in [out.join("checkpoint.new"), out.join("checkpoint.old")] {
        if complete(&other) {
            if current.exists() {
                std::fs::remove_dir_all(&current)
                    .with_context(|| format!("removing the partial {}", current.display()))?;
            }
            std::fs::rename(&other, &current)
                .with_context(|| format!("moving {} into place", other.display()))?;
            return Ok(Some(current));
        }
    }
    Ok(None)
}

/// Saves `run` into `out/checkpoint`: written whole into `checkpoint.new` (its `complete`
/// marker last), then the old one moved aside, the new one into place, the old one removed —
/// at every moment one whole checkpoint is on disk.
pub(crate) fn save(run: &Pbrl, out: &Path) -> Result<(), auc_baselines::BaselineError> {
    let fresh = out.join("checkpoint.new");
    let current = out.join("checkpoint");
    let old = out.join("checkpoint.old");
    let io = |path: &Path, e: std::io::Error| auc_baselines::checkpoint::io(path, &e);
    for stale in [&fresh, &old] {
        if stale.exists() && complete(&current) {
            std::fs::remove_dir_all(stale).map_err(|e| io(stale, e))?;
        }
    }
    run.save(&fresh)?;
    std::fs::write(fresh.join(COMPLETE), "").map_err(|e| io(&fresh, e))?;
    if current.exists() {
        std::fs::rename(&current, &old).map_err(|e| io(&current, e))?;
    }
    std::fs::rename(&fresh, &current).map_err(|e| io(&current, e))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
    }
    Ok(())
}

/// The run's settings: `--settings` (or the defaults), then the flags that were given on top;
/// where neither sets them, a tenth of the budget per round, the domain's segment length and a
/// replay buffer of the run's steps.
fn settings(args: &BaselineArgs, env: &UserBiasedEnv) -> anyhow::Result<PbrlConfig> {
    let (mut config, file) = match &args.settings {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let config: PbrlConfig = serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", path.display()))?;
            (config, serde_json::from_str(&text)?)
        }
        None => (PbrlConfig::default(), serde_json::Value::Null),
    };
    // What the file sets itself keeps its value; the rest gets the defaults for this run.
    let in_file = |key: &str| !file[key].is_null();
    config.method = args.method;
    config.seed = args.seed;
    config.feedback_budget = args.feedback_budget;
    if let Some(per_round) = args.per_round {
        config.per_round = per_round;
    } else if !in_file("per_round") {
        config.per_round = (args.feedback_budget / 10).max(1) as usize;
    }
    if let Some(interact) = args.interact {
        config.interact = interact;
    }
    if let Some(name) = &args.teacher {
        config.teacher = teacher(name)?;
    }
    if args.unbiased {
        config.teacher = config.teacher.unbiased();
    }
    if file["sac"]["buffer_capacity"].is_null() {
        config.sac.buffer_capacity =
            args.steps.clamp(config.sac.batch_size as u64, 1_000_000) as usize;
    }
    if let Some(segment) = args.segment {
        config.segment = segment;
    } else if !in_file("segment") {
        config.segment = match env.plant() {
            Plant::Swarm(_) => 10,
            Plant::Dmc(_) => 50,
        };
    }
    config.seed_steps = args.seed_steps.unwrap_or(config.seed_steps);
    config.unsup_steps = args.unsup_steps.unwrap_or(config.unsup_steps);
    let episode = (env.time().duration / env.time().dt).round().max(1.0) as u64;
    if args.init.is_some() {
        if config.method == Method::Sac {
            bail!(
                "--method sac learns from the task reward: an agent from --init would bring a \
                 replay buffer of another run's learned rewards"
            );
        }
        // Fine-tuning a trained agent: no random actions, no state-entropy pre-training; one
        // episode of its behaviour before the first query.
        config.seed_steps = 0;
        config.unsup_steps = args.unsup_steps.unwrap_or(episode);
        config.unsupervised = false;
    }
    let stored = config.stored_segment();
    let asks = config.method.implementation().asks_teacher();
    if asks && stored as u64 > episode {
        bail!(
            "segments of {stored} steps do not fit in an episode of {episode} steps: no query \
             could be cut (--segment)"
        );
    }
    if args.steps == 0 {
        bail!("--steps 0: a run of no steps trains nothing; give at least one episode's");
    }
    let first_query = config.seed_steps + config.unsup_steps;
    if asks && args.feedback_budget > 0 && args.steps <= first_query {
        bail!(
            "--steps {}: {:?} asks its first query after {} steps ({} random, {} pre-training: \
             --seed-steps, --unsup-steps), so this run would ask none; give more steps or \
             fewer before the first query",
            args.steps,
            config.method,
            first_query,
            config.seed_steps,
            config.unsup_steps
        );
    }
    config
        .validate()
        .context("the run's settings (flags and --settings)")?;
    Ok(config)
}

/// The run in `args.out`: resumed from its checkpoint (it must be the run `id` names), or a new
/// one with `settings` for an environment of `obs` observations and `act` actions — from the
/// agent in `--init` where given — whose `run.json` and `config.json` are written.
fn open_run(
    args: &BaselineArgs,
    id: &RunId,
    settings: &PbrlConfig,
    (obs, act): (usize, usize),
    log: &mut dyn std::io::Write,
) -> anyhow::Result<Pbrl> {
    let out = &args.out;
    Ok(if let Some(dir) = checkpoint_in(out)? {
        let theirs: RunId = read_json(&out.join("run.json"))?;
        if theirs != *id {
            bail!(
                "{} holds another run ({}); use another --out or the same arguments",
                out.display(),
                serde_json::to_string(&theirs)?
            );
        }
        let run = Pbrl::load(&dir).with_context(|| format!("resuming from {}", dir.display()))?;
        writeln!(
            log,
            "resuming {} at step {} ({} queries asked)",
            out.display(),
            run.progress().env_steps,
            run.progress().queries
        )?;
        run
    } else {
        let run = match &args.init {
            Some(init) => {
                let theirs: RunId = read_json(&init.join("run.json"))?;
                if theirs.domain != id.domain {
                    bail!(
                        "{} holds a {} run, not {}",
                        init.display(),
                        theirs.domain,
                        id.domain
                    );
                }
                // An exported initial policy (`auc baseline export`), or a run's checkpoint.
                let dir = match init.join("agent").join("agent.json").is_file() {
                    true => init.clone(),
                    false => checkpoint_in(init)?
                        .with_context(|| format!("{} holds no checkpoint", init.display()))?,
                };
                let (agent, _) = Sac::load(&dir.join("agent"))
                    .with_context(|| format!("loading the agent in {}", dir.display()))?;
                if agent.dims() != (obs, act) {
                    bail!(
                        "the agent in {} has sizes {:?}, {} needs ({obs}, {act})",
                        dir.display(),
                        agent.dims(),
                        id.domain
                    );
                }
                writeln!(
                    log,
                    "starting from the agent in {}: its replay buffer holds {} transitions",
                    dir.display(),
                    agent.buffer_len()
                )?;
                Pbrl::with_agent(settings.clone(), agent)?
            }
            None => Pbrl::new(settings.clone(), obs, act)?,
        };
        // Only once the arguments hold: a refused --init leaves no folder behind.
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        write_json(&out.join("run.json"), id)?;
        write_json(&out.join("config.json"), &settings)?;
        run
    })
}

/// Runs `auc baseline train`.
///
/// # Errors
/// Bad arguments, a folder holding another run, a damaged checkpoint, a failure in training.
pub fn train(
    config: &AucConfig,
    args: &BaselineArgs,
    log: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let mut env = user_biased(config, &args.domain, args.user)?;
    let domain: Domain = args.domain.parse()?;
    let settings = settings(args, &env)?;
    let id = RunId {
        method: args.method,
        domain: domain.name().to_string(),
        user: args.user,
        seed: args.seed,
        feedback_budget: args.feedback_budget,
        teacher: settings.teacher,
    };
    let out = &args.out;
    let (obs, act) = (env.observation_dim(), env.action_dim());
    let mut run = open_run(args, &id, &settings, (obs, act), log)?;

    let started = Instant::now();
    let first_step = run.progress().env_steps;
    let tty = std::io::stderr().is_terminal();
    let every = args.checkpoint_every.max(1);
    let steps = args.steps;
    let mut on_episode = |episode: &EpisodeLog, run: &Pbrl| {
        let rate = (episode.env_steps - first_step) as f64 / started.elapsed().as_secs_f64();
        let line = format!(
            "step {}/{steps}  {rate:.0} steps/s  queries {}/{}  return {:.1}  user-biased {:.1}  \
             PDP error {:.4}",
            episode.env_steps,
            episode.queries,
            run.config().feedback_budget,
            episode.true_return,
            episode.user_return,
            episode.pdp_error
        );
        if tty {
            eprint!("\r{line}   ");
        } else {
            eprintln!("{line}");
        }
        if (episode.episode + 1).is_multiple_of(every) || episode.env_steps >= steps {
            save(run, out)?;
        }
        Ok(())
    };
    run.train(&mut env, steps, &mut on_episode)?;
    if tty {
        eprintln!();
    }
    save(&run, out)?;
    let evaluation = run.evaluate(&mut env, args.eval_episodes, 1_000_000)?;
    let wall = started.elapsed().as_secs_f64();
    let progress = run.progress();
    write_json(
        &out.join("summary.json"),
        &Summary {
            run: &id,
            steps: progress.env_steps,
            progress,
            curve: run.log(),
            evaluation,
            evaluation_episodes: args.eval_episodes,
        },
    )?;
    write_json(
        &out.join("timing.json"),
        &Timing {
            wall_s: wall,
            steps_per_s: (progress.env_steps - first_step) as f64 / wall.max(1e-9),
            split_s: run.time_split(),
        },
    )?;
    writeln!(
        log,
        "{:?} on {} (user {}, seed {}): {} steps, {} of {} queries asked ({} labelled); \
         evaluation: return {:.1}, user-biased {:.1}, PDP error {:.4}; summary in {}",
        args.method,
        id.domain,
        args.user,
        args.seed,
        progress.env_steps,
        progress.queries,
        args.feedback_budget,
        progress.labelled,
        evaluation.true_return,
        evaluation.user_return,
        evaluation.pdp_error,
        out.join("summary.json").display()
    )?;
    Ok(())
}

/// Runs `auc baseline export`: the agent of the run in `run` (its whole checkpoint), its replay
/// buffer left out, into `out/agent`, with the run's `run.json` and `summary.json` beside it.
///
/// # Errors
/// A folder without a whole checkpoint, a file that cannot be read or written.
pub fn export(run: &Path, out: &Path, log: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let dir =
        checkpoint_in(run)?.with_context(|| format!("{} holds no checkpoint", run.display()))?;
    let (mut agent, extra) = Sac::load(&dir.join("agent"))
        .with_context(|| format!("loading the agent in {}", dir.display()))?;
    agent.forget_replay();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    agent.save(&out.join("agent"), extra)?;
    for name in ["run.json", "summary.json"] {
        let from = run.join(name);
        if from.exists() {
            std::fs::copy(&from, out.join(name))
                .with_context(|| format!("copying {}", from.display()))?;
        }
    }
    writeln!(
        log,
        "the agent of {} (no replay buffer) in {}",
        run.display(),
        out.join("agent").display()
    )?;
    Ok(())
}

mod bench;

pub use bench::{bench, reward as bench_reward};

#[cfg(test)]
mod tests;
