//! `auc eval`: the thesis's Tables 5.1 and 5.2 from one deterministic command each — the
//! protocol's maths in [`auc_eval::protocol`], the orchestration here, a module per table
//! ([`table_5_1`], [`table_5_2`]).
//!
//! **A run** of `auc eval table-5-1 --out DIR` writes, in `DIR`:
//! * `eval.json` — what the evaluation is (table, budget, seed, users); an evaluation started
//!   again on the same folder must be the same one, and resumes; which methods and domains a
//!   run works on is not part of it (a folder fills up over several runs);
//! * `calibration/<domain>.json` — the domain's floor, tolerance, users and weight
//!   ([`calibrate`]);
//! * `cells/<method>/<domain>/user-<seed>.json` — each finished (method, domain, user) run,
//!   written as it finishes; a cell whose file exists is not run again;
//! * `work/…` — a running cell's checkpoint (the baselines') and logs; `timing/…` — wall times;
//!   `provenance.json` — every run on the folder: command, commit, machine, cells and time;
//! * at the end, `table-5-1.json`, `.md`, `.csv`, `timing.json`, `report.md` and
//!   `plots/table-5-1-<domain>.svg`, over every cell finished so far (a cell whose users are not
//!   all done says how many are).
//!
//! Cells run in child processes (`auc eval cell`), `--jobs` at a time; each is deterministic on
//! its own, so the files are the same for any number of jobs, and a slice of the cells
//! (`--shard I/N`: every N-th from the I-th) joins the others' with `auc eval merge` into the
//! same files.

pub mod auc;
pub mod baseline;
pub mod budget;
pub mod calibrate;
pub mod table_5_1;
pub mod table_5_2;

use std::collections::BTreeMap;
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use auc_baselines::Method;
use auc_baselines::checkpoint::{read_json, write_json};
use auc_eval::protocol::{Cell, UserRun};
use auc_eval::table::TableFile;
use auc_sim::Domain;
use serde::{Deserialize, Serialize};

pub use budget::{Budget, Budgets};
pub use calibrate::Calibration;

use crate::config::AucConfig;

/// A row of a table.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum MethodId {
    /// AUC through the pipeline's nodes.
    Auc,
    /// Table 5.2's ablation: AUC whose user is shown random segments of the initial behaviour
    /// instead of each episode flown.
    AucSegments,
    /// AUC with the safety term on (thesis §5.1; the swarm only): what it costs in samples,
    /// and the Fig. 5.2 view with it beside the one without.
    AucSafety,
    /// Meta-Reward-Net.
    Mrn,
    /// SURF.
    Surf,
    /// PEBBLE.
    Pebble,
    /// The reference: SAC on the biased return itself (no teacher).
    SacUser,
}

impl MethodId {
    /// The row's name in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auc => "AUC",
            Self::AucSegments => "AUC, segments of the initial behaviour",
            Self::AucSafety => "AUC, safety term on",
            Self::Mrn => "MRN",
            Self::Surf => "SURF",
            Self::Pebble => "PEBBLE",
            Self::SacUser => "SAC on r_user",
        }
    }

    /// Its folder name.
    pub fn slug(self) -> &'static str {
        match self {
            Self::Auc => "auc",
            Self::AucSegments => "auc-segments",
            Self::AucSafety => "auc-safety",
            Self::Mrn => "mrn",
            Self::Surf => "surf",
            Self::Pebble => "pebble",
            Self::SacUser => "sac-user",
        }
    }

    /// Whether it has a cell on `domain` (the safety term is the swarm's).
    pub fn runs_on(self, domain: Domain) -> bool {
        self != Self::AucSafety || domain.is_swarm()
    }

    /// The PbRL method it runs, if it is a baseline.
    pub fn baseline(self) -> Option<Method> {
        match self {
            Self::Auc | Self::AucSegments | Self::AucSafety => None,
            Self::Mrn => Some(Method::Mrn),
            Self::Surf => Some(Method::Surf),
            Self::Pebble => Some(Method::Pebble),
            Self::SacUser => Some(Method::Sac),
        }
    }
}

/// A table of the evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TableId {
    /// Table 5.1.
    #[serde(rename = "table-5-1")]
    T51,
    /// Table 5.2.
    #[serde(rename = "table-5-2")]
    T52,
}

impl TableId {
    /// Its file stem.
    pub fn stem(self) -> &'static str {
        match self {
            Self::T51 => "table-5-1",
            Self::T52 => "table-5-2",
        }
    }

    /// Its number in the thesis.
    pub fn number(self) -> &'static str {
        match self {
            Self::T51 => "5.1",
            Self::T52 => "5.2",
        }
    }

    /// Its rows, in order.
    pub fn methods(self) -> &'static [MethodId] {
        match self {
            Self::T51 => &table_5_1::METHODS,
            Self::T52 => &table_5_2::METHODS,
        }
    }
}

/// What an evaluation is (`eval.json`): resuming checks it is the same. Which of its cells a
/// run works on (`--methods`, `--domains`, `--shard`) is not part of it: an evaluation's folder
/// fills up over several runs, and its tables show the cells finished so far.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Identity {
    /// The table.
    pub table: TableId,
    /// The budget.
    pub budget: Budget,
    /// The first candidate user's seed.
    pub seed: u64,
    /// Users per method and domain, where `--users` set them (else the budget's).
    pub users: Option<usize>,
}

impl Identity {
    /// Users of `method` on `domain`.
    pub fn users_of(&self, method: MethodId, domain: Domain) -> usize {
        let b = self.budget.on(domain);
        self.users.unwrap_or(match method {
            MethodId::Auc | MethodId::AucSegments | MethodId::AucSafety => b.auc_users,
            _ => b.baseline_users,
        })
    }

    /// Users calibrated on `domain`: the most any of the table's methods uses there.
    pub fn calibrated_users(&self, domain: Domain) -> usize {
        self.table
            .methods()
            .iter()
            .map(|m| self.users_of(*m, domain))
            .max()
            .unwrap_or(1)
    }
}

/// Where the evaluation's inputs are.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// The DMC tasks' behaviour policies (`<dir>/<domain>`).
    pub policies: PathBuf,
    /// The DMC baselines' initial policies (`<dir>/<domain>/agent`).
    pub initial: PathBuf,
}

/// One (method, domain, user) run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CellId {
    /// The row.
    pub method: MethodId,
    /// The column.
    pub domain: Domain,
    /// The user's seed.
    pub user: u64,
}

impl CellId {
    /// Its path under `cells/`, `work/`, `timing/`.
    pub fn path(&self) -> PathBuf {
        PathBuf::from(self.method.slug())
            .join(self.domain.name())
            .join(format!("user-{}", self.user))
    }
}

/// A finished cell's file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellRecord {
    /// The row's name.
    pub method: String,
    /// The domain.
    pub domain: String,
    /// The user's run: its curve, its count or over budget.
    pub run: UserRun,
    /// Environment (AUC: control) steps used.
    pub steps: u64,
    /// AUC: episodes flown; a baseline: queries labelled.
    pub episodes_or_labelled: u64,
    /// Colliding pair-steps over an AUC run (the swarm); `None` for a baseline.
    pub collisions: Option<u64>,
    /// An AUC run's last predicted trajectory beside the user's target (the Fig. 5.2 view).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prediction: Option<auc::Prediction>,
}

/// The cells of `methods` on the calibrated domains of `domains` under `identity`, in the order
/// every slice is cut from.
fn plan(
    identity: &Identity,
    (methods, domains): (&[MethodId], &[Domain]),
    calibrations: &BTreeMap<String, Calibration>,
) -> Vec<CellId> {
    let mut cells = Vec::new();
    for &domain in domains {
        let Some(calibration) = calibrations.get(domain.name()) else {
            continue;
        };
        for &method in methods {
            if !method.runs_on(domain) {
                continue;
            }
            for &user in calibration
                .users
                .iter()
                .take(identity.users_of(method, domain))
            {
                cells.push(CellId {
                    method,
                    domain,
                    user,
                });
            }
        }
    }
    cells
}

/// `--shard I/N`.
///
/// # Errors
/// Not two numbers with `I < N`.
pub fn parse_shard(text: &str) -> anyhow::Result<(usize, usize)> {
    let (i, n) = text
        .split_once('/')
        .with_context(|| format!("--shard {text:?}: expected I/N, e.g. 0/4"))?;
    let (i, n): (usize, usize) = (
        i.trim()
            .parse()
            .with_context(|| format!("--shard {text:?}: I"))?,
        n.trim()
            .parse()
            .with_context(|| format!("--shard {text:?}: N"))?,
    );
    anyhow::ensure!(
        n >= 1 && i < n,
        "--shard {text:?}: I must be below N, N at least 1"
    );
    Ok((i, n))
}

/// What `auc eval table-…` was asked.
#[derive(Debug, Clone)]
pub struct Request {
    /// The evaluation.
    pub identity: Identity,
    /// The rows to run now.
    pub methods: Vec<MethodId>,
    /// The columns to run now.
    pub domains: Vec<Domain>,
    /// The output folder.
    pub out: PathBuf,
    /// Cells run at once.
    pub jobs: usize,
    /// The slice, if any.
    pub shard: Option<(usize, usize)>,
    /// The inputs.
    pub inputs: Inputs,
}

/// Opens (or checks) the evaluation in `out`: its `eval.json` and `config.toml`.
fn open(config: &AucConfig, identity: &Identity, out: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let file = out.join("eval.json");
    if file.exists() {
        let theirs: Identity = read_json(&file)?;
        if theirs != *identity {
            bail!(
                "{} holds another evaluation ({}); give another --out or the same arguments",
                out.display(),
                serde_json::to_string(&theirs)?
            );
        }
    } else {
        write_json(&file, identity)?;
    }
    let toml = config.to_toml()?;
    let config_file = out.join("config.toml");
    match std::fs::read_to_string(&config_file) {
        Ok(theirs) if theirs != toml => bail!(
            "{} was made with another configuration ({}); give another --out",
            out.display(),
            config_file.display()
        ),
        Ok(_) => {}
        Err(_) => std::fs::write(&config_file, toml)
            .with_context(|| format!("writing {}", config_file.display()))?,
    }
    Ok(())
}

/// Holds `out/lock` for the run: one evaluation at a time works on a folder (two would run the
/// same cell in the same work folder). The lock goes with the process, however it ends.
fn lock(out: &Path) -> anyhow::Result<std::fs::File> {
    let path = out.join("lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => bail!(
            "another auc eval is working on {} (it holds {}); wait for it or give another --out",
            out.display(),
            path.display()
        ),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("locking {}", path.display()))
        }
    }
}

/// The calibration of `domain` in `out` (computed and written first if it is not there).
fn calibration(
    config: &AucConfig,
    identity: &Identity,
    domain: Domain,
    (out, inputs): (&Path, &Inputs),
) -> anyhow::Result<Calibration> {
    let file = out
        .join("calibration")
        .join(format!("{}.json", domain.name()));
    if file.exists() {
        return Ok(read_json(&file)?);
    }
    let baselines = identity
        .table
        .methods()
        .iter()
        .any(|m| m.baseline().is_some());
    let c = calibrate::calibrate(
        config,
        domain,
        (identity.seed, identity.calibrated_users(domain)),
        (&inputs.policies, &inputs.initial),
        baselines,
    )?;
    std::fs::create_dir_all(file.parent().unwrap_or(out))?;
    write_json(&file, &c)?;
    Ok(c)
}

/// Runs `auc eval table-…`.
///
/// # Errors
/// Bad arguments, another evaluation in `--out`, a cell that fails.
pub fn run(
    config: &AucConfig,
    request: &Request,
    log: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let Request {
        identity,
        methods,
        domains,
        out,
        jobs,
        shard,
        inputs,
    } = request;
    anyhow::ensure!(!methods.is_empty(), "--methods: none given");
    anyhow::ensure!(!domains.is_empty(), "--domains: none given");
    if let Some(m) = methods
        .iter()
        .find(|m| !identity.table.methods().contains(m))
    {
        bail!(
            "--methods: {} is not a row of Table {}",
            m.name(),
            identity.table.number()
        );
    }
    open(config, identity, out)?;
    let _lock = lock(out)?;
    let mut calibrations = BTreeMap::new();
    for &domain in domains {
        let c = calibration(config, identity, domain, (out, inputs))?;
        writeln!(
            log,
            "{domain}: floor {:.4}, tolerance {:.4}, users {:?} ({} replaced)",
            c.floor, c.tolerance, c.users, c.replaced
        )?;
        calibrations.insert(domain.name().to_string(), c);
    }
    let all = plan(identity, (methods, domains), &calibrations);
    let mine: Vec<CellId> = all
        .iter()
        .enumerate()
        .filter(|(k, _)| shard.is_none_or(|(i, n)| k % n == i))
        .map(|(_, c)| c.clone())
        .collect();
    let todo: Vec<CellId> = mine
        .iter()
        .filter(|c| {
            !out.join("cells")
                .join(c.path())
                .with_extension("json")
                .exists()
        })
        .cloned()
        .collect();
    writeln!(
        log,
        "{} cells, {} in this slice, {} to run, {} at a time",
        all.len(),
        mine.len(),
        todo.len(),
        jobs
    )?;
    let started = Instant::now();
    run_cells(&todo, (*jobs).max(1), (out, inputs), log)?;
    record_provenance(out, (todo.len(), started.elapsed().as_secs_f64()))?;
    if shard.is_none() {
        write_tables(out, log)?;
    }
    Ok(())
}

/// Appends this run of the evaluation to `provenance.json`: the command, the commit of the
/// working tree it ran in (with `-dirty` when it had changes; none outside a git checkout), the
/// machine, and how many cells it ran in how long. (Wall-clock figures stay out of the tables.)
fn record_provenance(out: &Path, (cells, wall_s): (usize, f64)) -> anyhow::Result<()> {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .stderr(std::process::Stdio::null())
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let commit = git(&["rev-parse", "HEAD"]).map(|c| {
        let dirty =
            git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
        if dirty { format!("{c}-dirty") } else { c }
    });
    let cpu = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|t| {
        t.lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    });
    let entry = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "commit": commit,
        "machine": {
            "cpu": cpu,
            "cores": std::thread::available_parallelism().map_or(1, usize::from),
        },
        "cells_run": cells,
        "wall_s": wall_s,
    });
    let file = out.join("provenance.json");
    let mut all: Vec<serde_json::Value> = match file.exists() {
        true => read_json(&file)?,
        false => Vec::new(),
    };
    all.push(entry);
    write_json(&file, &all)?;
    Ok(())
}

/// Runs `cells` as child processes, `jobs` at a time, with a progress bar each and one overall
/// on a terminal (a line per finished cell otherwise).
fn run_cells(
    cells: &[CellId],
    jobs: usize,
    (out, inputs): (&Path, &Inputs),
    log: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
    let exe = std::env::current_exe().context("finding the auc executable")?;
    let tty = std::io::stderr().is_terminal();
    let bars = MultiProgress::with_draw_target(if tty {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let overall = bars.add(ProgressBar::new(cells.len() as u64));
    overall.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} cells  {elapsed} (ETA {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut queue = cells.iter();
    let mut running: Vec<(CellId, std::process::Child, ProgressBar, Instant)> = Vec::new();
    let mut failed = Vec::new();
    loop {
        while running.len() < jobs {
            let Some(cell) = queue.next() else { break };
            let work = out.join("work").join(cell.path());
            std::fs::create_dir_all(&work)?;
            let stderr = std::fs::File::create(work.with_extension("log"))?;
            let child = std::process::Command::new(&exe)
                .args(["eval", "cell", "--out"])
                .arg(out)
                .args([
                    "--method",
                    cell.method.slug(),
                    "--domain",
                    cell.domain.name(),
                ])
                .args(["--user", &cell.user.to_string()])
                .arg("--policies")
                .arg(&inputs.policies)
                .arg("--initial")
                .arg(&inputs.initial)
                .arg("--config")
                .arg(out.join("config.toml"))
                .stdin(std::process::Stdio::null())
                .stdout(std::process::Stdio::null())
                .stderr(stderr)
                .spawn()
                .with_context(|| format!("starting {}", exe.display()))?;
            let bar = bars.add(ProgressBar::new_spinner());
            bar.set_prefix(format!(
                "{} {} user {}",
                cell.method.name(),
                cell.domain,
                cell.user
            ));
            bar.set_style(
                ProgressStyle::with_template("  {prefix}: {msg} ({elapsed})")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            running.push((cell.clone(), child, bar, Instant::now()));
        }
        if running.is_empty() {
            break;
        }
        let mut k = 0;
        while k < running.len() {
            let (cell, child, bar, _) = &mut running[k];
            let progress = out.join("work").join(cell.path()).join("progress.txt");
            if let Ok(text) = std::fs::read_to_string(&progress) {
                bar.set_message(text);
            }
            match child.try_wait()? {
                None => k += 1,
                Some(status) => {
                    let (cell, _, bar, started) = running.remove(k);
                    bar.finish_and_clear();
                    overall.inc(1);
                    let line = match status.success() {
                        true => format!(
                            "{} {} user {}: done in {:.0} s",
                            cell.method.name(),
                            cell.domain,
                            cell.user,
                            started.elapsed().as_secs_f64()
                        ),
                        false => {
                            let work = out.join("work").join(cell.path());
                            let text = std::fs::read_to_string(work.with_extension("log"))
                                .unwrap_or_default();
                            let last = text
                                .lines()
                                .rev()
                                .find(|l| !l.trim().is_empty())
                                .unwrap_or("");
                            failed.push(format!(
                                "{} {} user {}: {last}",
                                cell.method.name(),
                                cell.domain,
                                cell.user
                            ));
                            format!(
                                "{} {} user {}: failed ({status}): {last}",
                                cell.method.name(),
                                cell.domain,
                                cell.user
                            )
                        }
                    };
                    if tty {
                        bars.println(&line)?;
                    } else {
                        writeln!(log, "{line}")?;
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    overall.finish_and_clear();
    if !failed.is_empty() {
        bail!("{} cells failed: {}", failed.len(), failed.join("; "));
    }
    Ok(())
}

/// What `auc eval cell` was asked: one cell of the evaluation in `out`.
#[derive(Debug, Clone)]
pub struct CellRequest {
    /// The evaluation's folder.
    pub out: PathBuf,
    /// The row.
    pub method: MethodId,
    /// The column.
    pub domain: String,
    /// The user's seed.
    pub user: u64,
    /// The inputs.
    pub inputs: Inputs,
}

/// Runs one cell (`auc eval cell`, a child of `auc eval table-…`), writing its file.
///
/// # Errors
/// A missing calibration, a failure in the run.
pub fn run_cell(config: &AucConfig, request: &CellRequest) -> anyhow::Result<()> {
    let out = &request.out;
    let identity: Identity = read_json(&out.join("eval.json"))?;
    let domain: Domain = request.domain.parse()?;
    let calibration: Calibration = read_json(
        &out.join("calibration")
            .join(format!("{}.json", domain.name())),
    )?;
    anyhow::ensure!(
        calibration.users.contains(&request.user),
        "user {} is not one of {domain}'s ({:?})",
        request.user,
        calibration.users
    );
    let cell = CellId {
        method: request.method,
        domain,
        user: request.user,
    };
    let budgets = identity.budget.on(domain);
    let work = out.join("work").join(cell.path());
    std::fs::create_dir_all(&work)?;
    let progress_file = work.join("progress.txt");
    let note = |text: String| {
        let _ = std::fs::write(&progress_file, text);
    };
    let started = Instant::now();
    let tolerance = calibration.tolerance;
    // The cell's record of a run whose evaluations are `curve`; the rest is filled in below.
    let record = |curve: &[auc_eval::protocol::Evaluation]| CellRecord {
        method: cell.method.name().into(),
        domain: domain.name().into(),
        run: UserRun::of(cell.user, curve, tolerance),
        steps: 0,
        episodes_or_labelled: 0,
        collisions: None,
        prediction: None,
    };
    let record = match cell.method.baseline() {
        None => {
            let mut progress = |episodes: &[auc_eval::EpisodeResult]| {
                if episodes.is_empty() {
                    return note("first episode".into());
                }
                let used: u64 = episodes.iter().map(|e| e.feedback).sum();
                let error = episodes.last().map_or(f64::NAN, |e| e.pdp_error);
                note(format!(
                    "episode {}, {used}/{} samples, error {error:.4} (τ {tolerance:.4})",
                    episodes.len(),
                    budgets.auc_feedback
                ));
            };
            let safe;
            let config = match cell.method {
                MethodId::AucSafety => {
                    let mut with = config.clone();
                    with.safety.enabled = true;
                    safe = with;
                    &safe
                }
                _ => config,
            };
            let run = auc::run(
                config,
                (domain, cell.user, cell.method == MethodId::AucSegments),
                tolerance,
                &budgets,
                (&work.join("learner"), &request.inputs.policies),
                &mut progress,
            )?;
            CellRecord {
                steps: run.steps,
                episodes_or_labelled: u64::from(run.episodes),
                collisions: domain.is_swarm().then_some(run.collisions),
                prediction: Some(run.prediction),
                ..record(&run.curve)
            }
        }
        Some(method) => {
            let mut last_error = f64::NAN;
            let mut progress = |run: &auc_baselines::Pbrl, error: Option<f64>| {
                if let Some(e) = error {
                    last_error = e;
                }
                let p = run.progress();
                note(format!(
                    "step {}/{}, {} queries, error {last_error:.4} (τ {tolerance:.4})",
                    p.env_steps, budgets.steps, p.queries
                ));
            };
            let run = baseline::run(
                config,
                (method, domain, cell.user),
                &calibration,
                &budgets,
                (&work, &request.inputs.initial),
                &mut progress,
            )?;
            CellRecord {
                steps: run.env_steps,
                episodes_or_labelled: run.labelled,
                ..record(&run.curve)
            }
        }
    };
    let file = out.join("cells").join(cell.path()).with_extension("json");
    std::fs::create_dir_all(file.parent().unwrap_or(out))?;
    let timing = out.join("timing").join(cell.path()).with_extension("json");
    std::fs::create_dir_all(timing.parent().unwrap_or(out))?;
    write_json(
        &timing,
        &serde_json::json!({ "wall_s": started.elapsed().as_secs_f64() }),
    )?;
    // Written last, whole (write_json renames a temporary file into place): a cell with a
    // file is done.
    write_json(&file, &record)?;
    std::fs::remove_dir_all(&work).with_context(|| format!("removing {}", work.display()))?;
    Ok(())
}

/// Writes the table's files in `out` from its calibrations and cells: the JSON, Markdown, CSV,
/// `timing.json`, the plots and `report.md`.
///
/// # Errors
/// A missing calibration, a damaged cell file, a file that cannot be written.
pub fn write_tables(out: &Path, log: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let identity: Identity = read_json(&out.join("eval.json"))?;
    let table = identity.table;
    let mut calibrations = BTreeMap::new();
    for domain in Domain::ALL {
        let file = out
            .join("calibration")
            .join(format!("{}.json", domain.name()));
        if file.exists() {
            let c: Calibration = read_json(&file)?;
            calibrations.insert(domain.name().to_string(), c);
        }
    }
    let cells = plan(&identity, (table.methods(), &Domain::ALL), &calibrations);
    let mut by_cell: BTreeMap<String, BTreeMap<String, (Vec<UserRun>, usize)>> = BTreeMap::new();
    let mut timing = BTreeMap::new();
    let mut predictions = BTreeMap::new();
    for cell in &cells {
        let entry = by_cell
            .entry(cell.method.name().to_string())
            .or_default()
            .entry(cell.domain.name().to_string())
            .or_default();
        let file = out.join("cells").join(cell.path()).with_extension("json");
        if !file.exists() {
            entry.1 += 1;
            continue;
        }
        let record: CellRecord = read_json(&file)?;
        if let Some(p) = &record.prediction
            && !predictions.contains_key(&(cell.method, cell.domain.name()))
        {
            predictions.insert((cell.method, cell.domain.name()), (cell.user, p.clone()));
        }
        entry.0.push(record.run);
        let t = out.join("timing").join(cell.path()).with_extension("json");
        if let Ok(v) = read_json::<serde_json::Value>(&t) {
            timing.insert(cell.path().display().to_string(), v["wall_s"].clone());
        }
    }
    // The rows and columns with a finished run.
    by_cell.retain(|_, domains| {
        domains.retain(|_, (runs, _)| !runs.is_empty());
        !domains.is_empty()
    });
    anyhow::ensure!(
        !by_cell.is_empty(),
        "{} holds no finished cell yet: run the evaluation (or merge its slices) first",
        out.display()
    );
    let methods: Vec<String> = table
        .methods()
        .iter()
        .map(|m| m.name().to_string())
        .filter(|m| by_cell.contains_key(m))
        .collect();
    let domains: Vec<String> = Domain::ALL
        .iter()
        .map(|d| d.name().to_string())
        .filter(|d| by_cell.values().any(|c| c.contains_key(d)))
        .collect();
    calibrations.retain(|d, _| domains.contains(d));
    let file = TableFile {
        table: table.number().into(),
        caption: match table {
            TableId::T51 => table_5_1::caption(identity.budget.name()),
            TableId::T52 => table_5_2::caption(identity.budget.name()),
        },
        budget: identity.budget.name().into(),
        seed: identity.seed,
        methods,
        domains,
        tolerance: calibrations
            .iter()
            .map(|(d, c)| (d.clone(), c.tolerance))
            .collect(),
        floor: calibrations
            .iter()
            .map(|(d, c)| (d.clone(), c.floor))
            .collect(),
        weight: calibrations
            .iter()
            .filter_map(|(d, c)| c.weight.map(|w| (d.clone(), w.weight)))
            .collect(),
        users: calibrations
            .iter()
            .map(|(d, c)| (d.clone(), c.users.clone()))
            .collect(),
        replaced: calibrations
            .iter()
            .map(|(d, c)| (d.clone(), c.replaced))
            .collect(),
        cells: by_cell
            .into_iter()
            .map(|(m, domains)| {
                let cells = domains
                    .into_iter()
                    .map(|(d, (runs, pending))| (d, Cell::of(runs).pending(pending)))
                    .collect();
                (m, cells)
            })
            .collect(),
    };
    let thesis = match table {
        TableId::T51 => table_5_1::thesis(),
        TableId::T52 => table_5_2::thesis(),
    };
    let stem = table.stem();
    let write = |name: &str, text: String| {
        std::fs::write(out.join(name), text).with_context(|| format!("writing {name}"))
    };
    write(
        &format!("{stem}.json"),
        serde_json::to_string_pretty(&file)? + "\n",
    )?;
    let markdown = file.markdown(&thesis);
    write(&format!("{stem}.md"), markdown.clone())?;
    write(&format!("{stem}.csv"), file.csv(&thesis))?;
    write("timing.json", serde_json::to_string_pretty(&timing)? + "\n")?;
    std::fs::create_dir_all(out.join("plots"))?;
    let mut report = markdown;
    for domain in &file.domains {
        let lines: Vec<auc_eval::plot::MethodCurve> = file
            .methods
            .iter()
            .filter(|m| m.as_str() != MethodId::SacUser.name())
            .filter_map(|m| {
                let cell = file.cells.get(m)?.get(domain)?;
                Some((m.clone(), auc_eval::table::mean_curve(cell)))
            })
            .collect();
        let svg = auc_eval::plot::feedback_plot(
            domain,
            &lines,
            file.tolerance[domain],
            "feedback (AUC: samples; PbRL: queries)",
        )?;
        let name = format!("plots/{stem}-{domain}.svg");
        write(&name, svg)?;
        report += &format!("\n![{domain}]({name})\n");
    }
    // The Fig. 5.2 view: each AUC row's first finished user per domain.
    for ((method, domain), (user, p)) in &predictions {
        let Ok(parsed) = domain.parse::<Domain>() else {
            continue;
        };
        let names: Vec<String> = parsed
            .pdps(p.mean.first().map_or(0, Vec::len))
            .iter()
            .map(|s| format!("{} ({})", s.name, s.unit))
            .collect();
        let knots: Vec<_> = p
            .times
            .iter()
            .zip(&p.mean)
            .zip(&p.var)
            .zip(&p.target)
            .map(|(((t, m), v), g)| (*t, m.clone(), v.clone(), g.clone()))
            .collect();
        let title = format!(
            "{}, {domain}, user {user}: target (black), last prediction ± 2σ (blue)",
            method.name()
        );
        let name = format!("plots/{stem}-{}-{domain}-prediction.svg", method.slug());
        write(
            &name,
            auc_eval::plot::prediction_plot(&title, &names, &knots)?,
        )?;
        report += &format!("\n![{title}]({name})\n");
    }
    write("report.md", report)?;
    writeln!(
        log,
        "tables in {}",
        out.join(format!("{stem}.md")).display()
    )?;
    Ok(())
}

/// Runs `auc eval merge`: the slices in `dirs` (each `--shard I/N` of the same evaluation)
/// joined into `out`, then the tables written there.
///
/// # Errors
/// Slices of different evaluations, or calibrations that differ, a file that cannot be copied.
pub fn merge(dirs: &[PathBuf], out: &Path, log: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let Some(first) = dirs.first() else {
        bail!("auc eval merge: no folders given");
    };
    let identity: Identity = read_json(&first.join("eval.json"))?;
    let config = std::fs::read_to_string(first.join("config.toml"))
        .with_context(|| format!("reading {}", first.join("config.toml").display()))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let _lock = lock(out)?;
    for dir in dirs {
        let theirs: Identity = read_json(&dir.join("eval.json"))?;
        anyhow::ensure!(
            theirs == identity,
            "{} holds another evaluation than {}",
            dir.display(),
            first.display()
        );
        let c = std::fs::read_to_string(dir.join("config.toml"))?;
        anyhow::ensure!(
            c == config,
            "{} was made with another configuration",
            dir.display()
        );
        for sub in ["calibration", "cells", "timing"] {
            copy_tree(&dir.join(sub), &out.join(sub))?;
        }
    }
    // Every slice's runs, in the order of the folders given.
    let mut provenance: Vec<serde_json::Value> = Vec::new();
    for dir in dirs {
        let file = dir.join("provenance.json");
        if file.exists() {
            provenance.extend(read_json::<Vec<serde_json::Value>>(&file)?);
        }
    }
    write_json(&out.join("provenance.json"), &provenance)?;
    write_json(&out.join("eval.json"), &identity)?;
    std::fs::write(out.join("config.toml"), config)?;
    write_tables(out, log)
}

/// Copies every file under `from` to the same place under `to`; a file already there must be
/// the same.
fn copy_tree(from: &Path, to: &Path) -> anyhow::Result<()> {
    let Ok(entries) = std::fs::read_dir(from) else {
        return Ok(());
    };
    std::fs::create_dir_all(to)?;
    for entry in entries {
        let entry = entry?;
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        if entry.file_type()?.is_dir() {
            copy_tree(&src, &dst)?;
        } else {
            let bytes = std::fs::read(&src)?;
            if let Ok(existing) = std::fs::read(&dst) {
                // Timings differ between slices that both ran a cell; results may not.
                anyhow::ensure!(
                    existing == bytes || src.components().any(|c| c.as_os_str() == "timing"),
                    "{} differs from {} already merged",
                    src.display(),
                    dst.display()
                );
            }
            std::fs::write(&dst, bytes)?;
        }
    }
    Ok(())
}
