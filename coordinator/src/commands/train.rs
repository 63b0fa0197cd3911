//! `auc train` and `auc policy eval`: PDP-conditioned behaviour policies for the DeepMind
//! Control tasks, the safety model for the drone swarm.

use std::io::IsTerminal as _;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context as _, bail};
use auc_controller::behaviour::{CommandProfile, PdpConditioned, VelocityPlant as _};
use auc_controller::sac::{ControlEnv, EpisodeReport, Sac, TrainerState, mean, train};
use auc_dm_assets::Layout;
use auc_sim::dmc::DmcEnv;
use auc_sim::swarm::SwarmEnv;
use auc_sim::{Domain, Env as _};

use crate::config::AucConfig;
use auc_controller::safety::SafetyModel;
use auc_domains::Physics;
use auc_eval::plants::{DmcPlant, SafetyEnv};
use auc_eval::swarm::{SafetyComparison, SwarmEpisode};

use crate::policies::RunState;
pub use crate::policies::load_policy;

/// The training task of a domain: a PDP-conditioned behaviour task for the DeepMind Control
/// tasks, the safety model for the drone swarm.
fn task(config: &AucConfig, domain: Domain) -> anyhow::Result<Box<dyn ControlEnv>> {
    Ok(match (domain.physics(), domain.commands()) {
        (Physics::Dmc(_), Some(commands)) => {
            let env = DmcEnv::new(domain, &Layout::from_env())
                .with_context(|| format!("building {domain}"))?;
            let duration = env_duration(&env);
            Box::new(PdpConditioned::new(DmcPlant(env), commands, duration))
        }
        (Physics::Dmc(_), None) => bail!("{domain} has no commands for a behaviour policy"),
        (Physics::Swarm, _) => {
            let env = SwarmEnv::new(config.swarm.clone()).context("building the drone swarm")?;
            Box::new(SafetyEnv {
                env,
                task: config.safety,
            })
        }
    })
}

fn env_duration(env: &DmcEnv) -> f64 {
    env.spec().duration()
}

/// Runs `auc train`: trains (or resumes, when `out` holds a checkpoint of the same domain) until
/// `steps` environment steps, checkpointing into `out` every `checkpoint_every` episodes and at
/// the end.
///
/// # Errors
/// An unknown domain, a checkpoint of another domain, or a failure while training.
pub fn run(
    config: &AucConfig,
    domain: &str,
    steps: u64,
    out: &Path,
    checkpoint_every: u64,
    log: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let domain: Domain = domain.parse()?;
    let mut task = task(config, domain)?;
    let (obs, act) = (task.observation_dim(), task.action_dim());
    let (mut agent, mut state) = if out.join("agent.json").is_file() {
        let (agent, extra) =
            Sac::load(out).with_context(|| format!("resuming from {}", out.display()))?;
        let run: RunState = serde_json::from_value(extra).context("the checkpoint's run state")?;
        if run.domain != domain.name() {
            bail!(
                "{} holds a {} checkpoint, not {}",
                out.display(),
                run.domain,
                domain.name()
            );
        }
        writeln!(
            log,
            "resuming {} at step {} (episode {})",
            run.domain, run.trainer.env_steps, run.trainer.episodes
        )?;
        (agent, run.trainer)
    } else {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        std::fs::write(out.join("config.toml"), config.to_toml()?)
            .context("writing the configuration")?;
        (
            Sac::new(obs, act, config.sac.clone())?,
            TrainerState::default(),
        )
    };
    if agent.dims() != (obs, act) {
        bail!(
            "the checkpoint's network sizes {:?} do not fit {} ({obs}, {act})",
            agent.dims(),
            domain
        );
    }
    let started = Instant::now();
    let first_step = state.env_steps;
    let tty = std::io::stderr().is_terminal();
    let name = domain.name().to_string();
    let mut errors: Vec<f64> = Vec::new();
    let mut on_episode = |report: &EpisodeReport,
                          agent: &Sac,
                          state: &TrainerState|
     -> Result<(), auc_controller::ControllerError> {
        let tracking = report.summary;
        errors.extend(tracking);
        let rate =
            (state.env_steps - first_step) as f64 / started.elapsed().as_secs_f64().max(1e-9);
        let tracking = tracking.map_or(String::new(), |e| format!("  tracking error {e:.3} m/s"));
        let line = format!(
            "step {}/{steps}  {rate:.0} steps/s  episode {}  return {:.1}{tracking}",
            state.env_steps, report.episode, report.episode_return
        );
        if tty {
            eprint!("\r{line}   ")
        } else {
            eprintln!("{line}")
        }
        if state.episodes.is_multiple_of(checkpoint_every.max(1)) || state.env_steps >= steps {
            let run = RunState {
                domain: name.clone(),
                trainer: *state,
            };
            let run = serde_json::to_value(run).map_err(auc_controller::ControllerError::Json)?;
            agent.save(out, run.clone())?;
            agent.policy()?.save(out, run)?;
        }
        Ok(())
    };
    train(
        &mut agent,
        task.as_mut(),
        &mut state,
        steps,
        &mut on_episode,
    )?;
    if tty {
        eprintln!();
    }
    let last: Vec<f64> = errors.iter().rev().take(10).copied().collect();
    writeln!(
        log,
        "trained {} to step {} ({} episodes); checkpoint in {}",
        domain,
        state.env_steps,
        state.episodes,
        out.display()
    )?;
    if !last.is_empty() {
        writeln!(
            log,
            "mean tracking error over the last {} episodes: {:.3} m/s",
            last.len(),
            mean(&last)
        )?;
    }
    Ok(())
}

/// Runs `auc policy export`: the checkpoint's policy, with its run state and configuration, on
/// its own in `out`.
///
/// # Errors
/// A folder without a checkpoint, or a failure writing `out`.
pub fn export(checkpoint: &Path, out: &Path, log: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let (agent, extra) =
        Sac::load(checkpoint).with_context(|| format!("loading {}", checkpoint.display()))?;
    agent.policy()?.save(out, extra.clone())?;
    // The configuration the policy was trained with (the swarm's layout, the safety task).
    let config = checkpoint.join("config.toml");
    if config.is_file() {
        std::fs::copy(&config, out.join("config.toml"))
            .with_context(|| format!("copying {}", config.display()))?;
    }
    let at = match serde_json::from_value::<RunState>(extra) {
        Ok(run) => format!(
            "the {} policy at step {}",
            run.domain, run.trainer.env_steps
        ),
        Err(_) => "the policy".into(),
    };
    writeln!(log, "exported {at} to {}", out.display())?;
    Ok(())
}

/// What `auc policy eval` is asked.
#[derive(Debug, Clone, Copy)]
pub struct EvalArgs<'a> {
    /// The domain the checkpoint was trained on.
    pub domain: &'a str,
    /// The checkpoint or exported policy folder.
    pub checkpoint: &'a Path,
    /// The command profile (DeepMind Control domains).
    pub profile: Option<&'a Path>,
    /// Episodes to fly (the drone swarm).
    pub episodes: u64,
    /// Where to write the figures as JSON, if anywhere.
    pub json: Option<&'a Path>,
    /// Print per-episode rows too.
    pub verbose: bool,
}

/// Runs `auc policy eval`. A DeepMind Control domain: one episode with the checkpoint's
/// deterministic policy following the command profile (`[[t, command], ...]`), printing the
/// mean absolute velocity-tracking error beside standing still's. The drone swarm: `episodes`
/// episodes flown by the safety model and the same episodes on the default PDPs, with the swarm
/// the checkpoint was trained on (its `config.toml`). A short table goes to `out`; every figure
/// goes to `args.json` as JSON where asked.
///
/// # Errors
/// An unknown domain, a missing or bad profile file, a checkpoint of another domain, or a JSON
/// file that cannot be written.
pub fn eval(
    config: &AucConfig,
    args: &EvalArgs<'_>,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let domain: Domain = args.domain.parse()?;
    let result = match domain.physics() {
        Physics::Dmc(_) => {
            let dmc = domain;
            let Some(profile) = args.profile else {
                bail!("policy eval of {dmc} needs --command-profile FILE");
            };
            let result = eval_behaviour(dmc, args.checkpoint, profile)?;
            let figure = |key: &str| result[key].as_f64().unwrap_or(f64::NAN);
            writeln!(
                out,
                "{dmc}: one {}-step episode following {}",
                result["steps"],
                profile.display()
            )?;
            for (label, key) in [
                ("mean |tracking error|", "mean_abs_tracking_error"),
                ("standing still's error", "standing_still_error"),
                ("mean command", "mean_command"),
                ("mean speed", "mean_speed"),
            ] {
                writeln!(out, "  {label:<24} {:>8.3} m/s", figure(key))?;
            }
            result
        }
        Physics::Swarm => {
            let (result, comparison) = eval_safety(config, args.checkpoint, args.episodes)?;
            write_safety_table(&result, &comparison, args.verbose, out)?;
            result
        }
    };
    if let Some(path) = args.json {
        std::fs::write(path, serde_json::to_string_pretty(&result)?)
            .with_context(|| format!("writing {}", path.display()))?;
        writeln!(out, "figures written to {}", path.display())?;
    }
    Ok(())
}

fn eval_behaviour(
    dmc: Domain,
    checkpoint: &Path,
    profile: &Path,
) -> anyhow::Result<serde_json::Value> {
    let path = profile;
    let profile: CommandProfile = super::sim::read_json(path)?;
    profile
        .validate()
        .with_context(|| format!("command profile {}", path.display()))?;
    let policy = load_policy(checkpoint, dmc)?;
    let commands = dmc
        .commands()
        .with_context(|| format!("{dmc} has no commands for a behaviour policy"))?;
    let env = DmcEnv::new(dmc, &Layout::from_env())?;
    let duration = env_duration(&env);
    let mut task = PdpConditioned::new(DmcPlant(env), commands, duration).with_profile(profile);
    if policy.dims() != (task.observation_dim(), task.action_dim()) {
        bail!("the checkpoint was not trained on {dmc}");
    }
    let mut obs = task.reset(0)?;
    let (mut commands, mut speeds) = (Vec::new(), Vec::new());
    loop {
        let action = policy.act(&obs)?;
        commands.push(task.command());
        let step = task.step(&action)?;
        speeds.push(task.plant.forward_speed());
        obs = step.observation;
        if step.truncated || step.terminal {
            break;
        }
    }
    // Standing still scores the mean |command|: the reference a tracking error is read against.
    let standing: Vec<f64> = commands.iter().map(|c| c.abs()).collect();
    Ok(serde_json::json!({
        "domain": dmc.name(),
        "steps": task.errors.len(),
        "mean_abs_tracking_error": mean(&task.errors),
        "standing_still_error": mean(&standing),
        "mean_command": mean(&commands),
        "mean_speed": mean(&speeds),
    }))
}

/// The swarm's per-episode figures: JSON key, the table's label, how to read an episode.
type SafetyFigure = (&'static str, &'static str, fn(&SwarmEpisode) -> f64);

const SAFETY_FIGURES: [SafetyFigure; 6] = [
    ("collisions", "colliding pair-steps", |e| {
        f64::from(e.collisions)
    }),
    ("unsafe_steps", "steps under a minimum clearance", |e| {
        f64::from(e.unsafe_steps)
    }),
    (
        "min_agent_clearance",
        "closest drone–drone clearance (m)",
        |e| e.min_agent_clearance,
    ),
    (
        "min_obstacle_clearance",
        "closest drone–obstacle clearance (m)",
        |e| e.min_obstacle_clearance,
    ),
    ("final_goal_distance", "final mean goal distance (m)", |e| {
        e.final_goal_distance
    }),
    ("safety_return", "return under the safety reward", |e| {
        e.safety_return
    }),
];

fn write_safety_table(
    result: &serde_json::Value,
    comparison: &SafetyComparison,
    verbose: bool,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let episodes = comparison.seeds.len();
    writeln!(
        out,
        "drone-swarm: {episodes} episodes (seeds 0 to {}), mean per episode",
        episodes.saturating_sub(1)
    )?;
    writeln!(
        out,
        "  {:<38} {:>12} {:>12}",
        "", "safety model", "default PDPs"
    )?;
    for (key, label, _) in SAFETY_FIGURES {
        let of = |who: &str| result[who][key].as_f64().unwrap_or(f64::NAN);
        writeln!(
            out,
            "  {label:<38} {:>12.3} {:>12.3}",
            of("safety_model"),
            of("default_pdps")
        )?;
    }
    if !verbose {
        return Ok(());
    }
    for (who, list) in [
        ("safety model", &comparison.safety_model),
        ("default PDPs", &comparison.default_pdps),
    ] {
        writeln!(out, "{who}, per episode:")?;
        write!(out, "  {:>4}", "seed")?;
        for (key, ..) in SAFETY_FIGURES {
            write!(out, " {key:>22}")?;
        }
        writeln!(out)?;
        for (seed, episode) in comparison.seeds.iter().zip(list) {
            write!(out, "  {seed:>4}")?;
            for (_, _, read) in SAFETY_FIGURES {
                write!(out, " {:>22.3}", read(episode))?;
            }
            writeln!(out)?;
        }
    }
    Ok(())
}

fn eval_safety(
    config: &AucConfig,
    checkpoint: &Path,
    episodes: u64,
) -> anyhow::Result<(serde_json::Value, SafetyComparison)> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let trained = checkpoint.join("config.toml");
    let config = if trained.is_file() {
        AucConfig::load(Some(&trained))?
    } else {
        config.clone()
    };
    let mut task = SafetyEnv {
        env: SwarmEnv::new(config.swarm.clone()).context("building the drone swarm")?,
        task: config.safety,
    };
    let model = SafetyModel::new(
        load_policy(checkpoint, Domain::DRONE_SWARM)?,
        &config.swarm.layout,
    )?;
    let comparison = auc_eval::swarm::compare(&mut task, &model, episodes)?;
    let summary = |episodes: &[SwarmEpisode]| {
        let mut figures = serde_json::Map::new();
        for (key, _, read) in SAFETY_FIGURES {
            figures.insert(
                key.into(),
                mean(&episodes.iter().map(read).collect::<Vec<_>>()).into(),
            );
        }
        serde_json::Value::Object(figures)
    };
    let result = serde_json::json!({
        "domain": "drone-swarm",
        "episodes": episodes,
        "safety_model": summary(&comparison.safety_model),
        "default_pdps": summary(&comparison.default_pdps),
        "per_episode": comparison,
    });
    Ok((result, comparison))
}
