//! `auc run`: the pipeline as processes — the simulator, the controller, the learner and a
//! simulated user each in a child process (`auc sim run`, `auc controller`, `auc learner`,
//! `auc user`, so `ps` shows which is which), over iceoryx2 shared memory, and the
//! coordinator's episode driver in this one. Each node sleeps in a WaitSet while it waits. The
//! coordinator starts the first episode once every node has greeted it, watches the children
//! (one that dies ends the run with an error naming it), and removes the run's leftovers in
//! /dev/shm at the end.

use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use auc_ipc::link::{
    Cleanup, HELLO, Link, Outbox, REFERENCE, REQUEST, SIM_STATE, TALLY, Wakeup, ipc,
    remove_dead_nodes, remove_unused_run_leftovers,
};
use auc_ipc::message::{Hello, Role};
use auc_ipc::node::{PipelineNode, run_process};
use auc_ipc::ports::{RefusalFile, Refused, read_count};

use crate::cli::{NodeArgs, RunArgs};
use crate::config::AucConfig;
use crate::pipeline::{self, RUN_ID, Setup};

/// How often a sleeping node looks again whatever woke it (late joiners, failed peers).
const TICK: Duration = Duration::from_millis(100);
/// How long the children may take to exit once the run has stopped: long, since the learner
/// ends the fit it is in before it looks for the stop (a busy machine may slow one down a
/// lot), and a run's outcome must not depend on the machine's load.
const EXIT_PATIENCE: Duration = Duration::from_secs(300);
/// How long they may take once the run is interrupted.
const INTERRUPT_PATIENCE: Duration = Duration::from_millis(1500);

/// Which node a child process runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeRole {
    /// `auc sim run`.
    Sim,
    /// `auc controller`.
    Controller,
    /// `auc learner`.
    Learner,
    /// `auc user`.
    User,
}

impl NodeRole {
    fn name(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Controller => "controller",
            Self::Learner => "learner",
            Self::User => "user",
        }
    }

    fn role(self) -> Role {
        match self {
            Self::Sim => Role::Simulator,
            Self::Controller => Role::Controller,
            Self::Learner => Role::Learner,
            Self::User => Role::Client,
        }
    }

    fn args(self) -> &'static [&'static str] {
        match self {
            Self::Sim => &["sim", "run"],
            Self::Controller => &["controller"],
            Self::Learner => &["learner"],
            Self::User => &["user"],
        }
    }

    const ALL: [Self; 4] = [Self::Sim, Self::Controller, Self::Learner, Self::User];

    /// The nodes of a run with or without the simulated user.
    fn of(args: &RunArgs) -> Vec<Self> {
        Self::ALL
            .into_iter()
            .filter(|r| *r != Self::User || args.simulated_user())
            .collect()
    }
}

/// The file a node other than the learner keeps its refusal count in (its restarts count on).
fn refusals_file(dir: &Path, role: NodeRole) -> PathBuf {
    dir.join("nodes").join(format!("{}.refused", role.name()))
}

/// Runs `node`, greeted as `role`, until the run stops, its refusals counted in its file.
fn run_counting<N: PipelineNode>(
    node: &mut N,
    role: NodeRole,
    (wakeups, hello, out): (&[Wakeup<ipc::Service>], &Outbox<ipc::Service, Hello>, &Path),
) -> anyhow::Result<()> {
    let mut counting = RefusalFile::new(node, refusals_file(out, role))?;
    hello.send(Hello::new(role.role(), RUN_ID))?;
    run_process(&mut counting, wakeups, TICK)?;
    counting.write()?;
    Ok(())
}

/// Runs one node until the run stops.
///
/// # Errors
/// A node that cannot be built, or its failure.
pub fn node(config: &AucConfig, role: NodeRole, args: &NodeArgs) -> anyhow::Result<()> {
    let setup = Setup::new(config, &args.domain, args.seed, &args.policies)?;
    let link = Link::<ipc::Service>::join(&args.run, role.name())?;
    let hello = link.outbox(&HELLO)?;
    let nodes = args.out.join("nodes");
    match role {
        NodeRole::Sim => {
            let mut node = pipeline::sim_node(config, &setup, &link)?
                .with_pace(args.pace)?
                .with_journal(&pipeline::sim_journal(&args.out))?;
            let wakeups = node.take_wakeups();
            run_counting(&mut node, role, (&wakeups, &hello, &args.out))
        }
        NodeRole::Controller => {
            let mut node = pipeline::controller_node(config, &setup, &link)?
                .with_journal(&nodes.join("controller.journal"))?;
            let wakeups = node.take_wakeups();
            run_counting(&mut node, role, (&wakeups, &hello, &args.out))
        }
        NodeRole::Learner => {
            // Its tally is in its state file, written as it goes.
            let mut node =
                pipeline::learner_node(config, &setup, (&args.out, args.interactive, true), &link)?;
            let wakeups = node.take_wakeups();
            hello.send(Hello::new(role.role(), RUN_ID))?;
            run_process(&mut node, &wakeups, TICK)?;
            Ok(())
        }
        NodeRole::User => {
            let mut node = pipeline::user_node(&setup, &link)?.with_journal(
                &nodes.join("user.journal"),
                &nodes.join("controller.journal"),
            )?;
            let wakeups = node.take_wakeups();
            run_counting(&mut node, role, (&wakeups, &hello, &args.out))
        }
    }
}

/// How many times a run restarts its learner or simulator before a death ends the run.
const RESTARTS: usize = 3;

/// How the children are started: the same command line for a restart.
#[derive(Debug, Clone)]
struct Recipe {
    exe: PathBuf,
    config: PathBuf,
    run: String,
    domain: String,
    seed: u64,
    policies: PathBuf,
    dir: PathBuf,
    interactive: bool,
    pace: Option<f64>,
}

impl Recipe {
    fn start(&self, role: NodeRole) -> anyhow::Result<Child> {
        let pace = match (role, self.pace) {
            (NodeRole::Sim, Some(p)) => vec!["--pace".to_string(), p.to_string()],
            _ => Vec::new(),
        };
        std::process::Command::new(&self.exe)
            .arg("--config")
            .arg(&self.config)
            .args(role.args())
            .args([
                "--run",
                &self.run,
                "--domain",
                &self.domain,
                "--seed",
                &self.seed.to_string(),
            ])
            .arg("--policies")
            .arg(&self.policies)
            .arg("--out")
            .arg(&self.dir)
            .args(self.interactive.then_some("--interactive"))
            .args(&pace)
            .stdin(Stdio::null())
            .spawn()
            .with_context(|| format!("starting the {} process", role.name()))
    }
}

/// The children and what became of them.
struct Children {
    children: Vec<(NodeRole, Child)>,
    recipe: Recipe,
    restarts: Vec<NodeRole>,
}

impl Children {
    fn spawn(
        config: &Path,
        (run, args): (&str, &RunArgs),
        seed: u64,
        dir: &Path,
    ) -> anyhow::Result<Self> {
        let exe = std::env::current_exe().context("finding the auc executable")?;
        let mut started = Self {
            children: Vec::new(),
            recipe: Recipe {
                exe,
                config: config.to_path_buf(),
                run: run.into(),
                domain: args.domain.clone(),
                seed,
                policies: args.policies.clone(),
                dir: dir.to_path_buf(),
                interactive: args.interactive(),
                pace: args.pace(),
            },
            restarts: Vec::new(),
        };
        for role in NodeRole::of(args) {
            match started.recipe.start(role) {
                Ok(child) => started.children.push((role, child)),
                Err(e) => {
                    started.kill();
                    return Err(e);
                }
            }
        }
        Ok(started)
    }

    /// Restarts a node that died of a signal (not one that was interrupted
    /// or exited with an error it reported): its stale iceoryx2 resources are removed and it is
    /// started again with the same command line, at most [`RESTARTS`] times in a run. Returns
    /// what it did, for the log.
    fn restart_dead(&mut self) -> anyhow::Result<Option<String>> {
        let Some(i) = self.children.iter_mut().position(|(role, child)| {
            matches!(
                role,
                NodeRole::Learner | NodeRole::Sim | NodeRole::Controller | NodeRole::User
            ) && matches!(child.try_wait(), Ok(Some(status)) if status.code().is_none())
        }) else {
            return Ok(None);
        };
        let role = self.children[i].0;
        let status = self.children[i].1.try_wait()?;
        if self.restarts.len() >= RESTARTS {
            return Ok(None);
        }
        let (_, unremoved) = remove_dead_nodes::<ipc::Service>(&self.recipe.run)?;
        let child = self.recipe.start(role)?;
        self.children[i].1 = child;
        self.restarts.push(role);
        // A node that died while it was being made cannot be cleaned; it holds no port, and the
        // new one starts beside it.
        let left = match unremoved.as_slice() {
            [] => String::new(),
            reasons => format!(
                "; the resources of {} dead node(s) could not be removed ({})",
                reasons.len(),
                reasons.join(", ")
            ),
        };
        Ok(Some(format!(
            "the {} process died ({}); restarted it ({} of {RESTARTS} restarts){left}",
            role.name(),
            status.map_or("?".into(), |s| s.to_string()),
            self.restarts.len()
        )))
    }

    /// The first child that has exited with a failure, by name and status, and whether it was
    /// interrupted.
    fn failed(&mut self) -> Option<(String, bool)> {
        self.children
            .iter_mut()
            .find_map(|(role, child)| match child.try_wait() {
                Ok(Some(status)) if status.code() == Some(130) => {
                    Some((format!("the {} process's signal", role.name()), true))
                }
                Ok(Some(status)) if !status.success() => Some((
                    format!("the {} process failed ({status})", role.name()),
                    false,
                )),
                _ => None,
            })
    }

    /// Waits for every child to exit; after `patience` the rest are killed.
    fn wait(&mut self, patience: Duration) -> anyhow::Result<()> {
        let deadline = Instant::now() + patience;
        for (role, child) in &mut self.children {
            loop {
                match child.try_wait()? {
                    Some(status) if status.success() => break,
                    Some(status) => anyhow::bail!("the {} process failed ({status})", role.name()),
                    None if Instant::now() < deadline => {
                        std::thread::sleep(Duration::from_millis(20))
                    }
                    None => {
                        let _ = child.kill();
                        let _ = child.wait();
                        anyhow::bail!("the {} process did not stop; killed", role.name());
                    }
                }
            }
        }
        Ok(())
    }

    fn kill(&mut self) {
        for (_, child) in &mut self.children {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Runs `auc run`.
///
/// # Errors
/// As `auc single`'s preparation, a child that cannot start or fails, or a node's failure.
pub fn run(config: &AucConfig, args: &RunArgs, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let seed = args.seed.unwrap_or(config.seed);
    let dir = super::single::prepare(args, seed)?;
    let setup = Setup::new(config, &args.domain, seed, &args.policies)?;
    // The children read the run's configuration from its directory.
    let config_file = dir.join("config.toml");
    std::fs::write(&config_file, config.to_toml()?).context("writing config.toml")?;
    let run = format!("run-{}", std::process::id());
    writeln!(
        out,
        "run {run}: {}, {} episodes, seed {seed}",
        setup.domain, args.episodes
    )?;
    let registered = crate::registry::register(&crate::registry::RunEntry {
        run: run.clone(),
        pid: std::process::id(),
        domain: setup.domain.name().into(),
        run_domain: setup.domain(),
        dir: std::fs::canonicalize(&dir).unwrap_or_else(|_| dir.clone()),
        seed,
        episodes: args.episodes,
    })?;
    let outcome = {
        let link = Link::<ipc::Service>::join(&run, "coordinator")?;
        let awaiting = NodeRole::of(args).iter().map(|r| r.role()).collect();
        let mut driver = pipeline::driver(&setup, args.episodes, awaiting, &link, Some(&mut *out))?
            .awaiting_references(args.simulated_user());
        let wakeups = vec![
            link.wakeup(&HELLO)?,
            link.wakeup(&SIM_STATE)?,
            link.wakeup(&TALLY)?,
            link.wakeup(&REFERENCE)?,
            link.wakeup(&REQUEST)?,
        ];
        let children = Arc::new(Mutex::new(Children::spawn(
            &config_file,
            (&run, args),
            seed,
            &dir,
        )?));
        // A watcher reports a child that fails to the driver, which wakes on its tick.
        let failure = driver.failure();
        let watching = Arc::new(std::sync::atomic::AtomicBool::new(true));
        let watcher = {
            let (children, watching) = (children.clone(), watching.clone());
            std::thread::spawn(move || {
                while watching.load(std::sync::atomic::Ordering::Relaxed) {
                    let restarted = children.lock().ok().map(|mut c| c.restart_dead());
                    match restarted {
                        Some(Ok(Some(line))) => eprintln!("auc: {line}"),
                        Some(Err(e)) => {
                            if let Ok(mut f) = failure.lock() {
                                *f = Some((format!("restarting a node: {e:#}"), false));
                            }
                            return;
                        }
                        _ => {}
                    }
                    let failed = children.lock().ok().and_then(|mut c| c.failed());
                    if let Some(message) = failed {
                        if let Ok(mut f) = failure.lock() {
                            *f = Some(message);
                        }
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
            })
        };
        let driven = run_process(&mut driver, &wakeups, TICK);
        watching.store(false, std::sync::atomic::Ordering::Relaxed);
        let _ = watcher.join();
        let mut children = children
            .lock()
            .map_err(|_| anyhow::anyhow!("the process watcher panicked"))?;
        match driven {
            Ok(()) => children
                .wait(EXIT_PATIENCE)
                .and_then(|()| finish(&driver, &dir)),
            // Ctrl-C or SIGTERM: the nodes are told to stop, and whatever has not stopped in a
            // moment is killed; the feedback log keeps every item taken in.
            Err(e) if e.interrupted => {
                let _ = driver.stop();
                let _ = children.wait(INTERRUPT_PATIENCE);
                children.kill();
                Err(anyhow::Error::new(e).context(format!(
                    "the run stopped early; {} holds its feedback log",
                    dir.display()
                )))
            }
            Err(e) => {
                children.kill();
                Err(e.into())
            }
        }
        // The driver's ports and the link go here, before the leftovers are removed.
    };
    drop(registered);
    // A node that died and was not restarted (the last of too many deaths, or one killed
    // while the run ended) left its resources: every node of the run is dead by now.
    if let Ok((_, unremoved)) = remove_dead_nodes::<ipc::Service>(&run)
        && !unremoved.is_empty()
    {
        eprintln!(
            "auc: the resources of {} dead node(s) of run {run} could not be removed ({})",
            unremoved.len(),
            unremoved.join(", ")
        );
    }
    // SAFETY: every child has exited, this process's nodes of the run are dropped, and the run
    // has left the registry (no client joins it any more).
    let cleaned = unsafe { remove_unused_run_leftovers::<ipc::Service>(&run) };
    if let Ok(Cleanup::InUse(n)) = cleaned {
        eprintln!(
            "auc: {n} client node(s) still attached to run {run}; the last to leave removes its \
             shared memory"
        );
    }
    let (results, reference) = outcome?;
    cleaned?;
    pipeline::write_run(config, &dir, &results, &reference)?;
    super::single::report(&results, &dir, out)
}

/// The run's results from the driver, the learner's tally and the refusal counts the other
/// nodes wrote as they ended.
fn finish(
    driver: &pipeline::EpisodeDriver<'_, ipc::Service>,
    dir: &Path,
) -> anyhow::Result<(pipeline::RunResults, serde_json::Value)> {
    let mut nodes = Refused::default();
    for role in [NodeRole::Sim, NodeRole::Controller, NodeRole::User] {
        let file = refusals_file(dir, role);
        // Each node writes its file as it starts: only a run without a simulated user has none.
        let count = read_count(&file).with_context(|| format!("reading {}", file.display()))?;
        match count {
            Some(count) => nodes.add(role.name(), count),
            None if role == NodeRole::User => {}
            None => bail!(
                "reading {}: the {} node left no count",
                file.display(),
                role.name()
            ),
        }
    }
    let state = auc_learner::node::read_state(&pipeline::learner_state_file(dir))
        .map_err(|e| anyhow::anyhow!("the learner's tally: {e}"))?;
    let _ = std::fs::remove_dir_all(dir.join("nodes"));
    let (results, reference) = driver.finish(&state.tally, &nodes)?;
    driver.write_report(dir, &results)?;
    Ok((results, reference))
}
