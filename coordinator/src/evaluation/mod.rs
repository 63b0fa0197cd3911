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
pub mod stays_down;
pub mod table_5_1;
pub mod table_5_2;
pub mod while_learning;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use auc_baselines::Method;
use auc_baselines::checkpoint::{read_json, write_json};
use auc_eval::protocol::UserRun;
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
    /// AUC with the thesis's safety term (§5.1; the swarm only) in the shield's place — the shield
    /// off, the term on: the two ways to be safe while learning side by side, and the Fig. 5.2
    /// view with the term beside the one without.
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

    /// The configuration its AUC runs fly: `config`, for the safety term's row with the term on
    /// and the shield off.
    pub fn auc_config(self, config: &AucConfig) -> AucConfig {
        let mut with = config.clone();
        if self == Self::AucSafety {
            with.safety.enabled = true;
            with.safety.shield.enabled = false;
        }
        with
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

    /// Its file in evaluation folder `out` (written once it has finished).
    pub fn file(&self, out: &Path) -> PathBuf {
        out.join("cells").join(self.path()).with_extension("json")
    }

    /// How the progress lines name it: row, column, user.
    pub fn label(&self) -> String {
        format!("{} {} user {}", self.method.name(), self.domain, self.user)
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

/// Opens (or checks) the evaluation in `out`: its `eval.json` and `config.toml`. A
/// configuration that differs only where AUC's rows alone read it ([`AUC_ONLY`]) replaces the
/// folder's when the folder holds no cell of those rows: the other rows' cells and the
/// calibrations stand.
fn open(
    config: &AucConfig,
    identity: &Identity,
    out: &Path,
    log: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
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
    let Ok(theirs) = std::fs::read_to_string(&config_file) else {
        return std::fs::write(&config_file, toml)
            .with_context(|| format!("writing {}", config_file.display()));
    };
    if theirs == toml {
        return Ok(());
    }
    let changed = config_differences(&theirs, &toml)
        .with_context(|| format!("reading {}", config_file.display()))?;
    let sections = changed.iter().map(|s| format!("[{s}]")).collect::<Vec<_>>();
    if !only_auc_reads(&changed) {
        bail!(
            "{} was made with another configuration ({}: {} differ); give another --out",
            out.display(),
            config_file.display(),
            sections.join(", ")
        );
    }
    let held = auc_cells(out);
    if held > 0 {
        bail!(
            "{} holds {held} cells of AUC's rows made with another {} ({}); remove {} (and its \
             timing/auc*) to run them with this one, or give another --out",
            out.display(),
            sections.join(", "),
            config_file.display(),
            out.join("cells").join("auc*").display()
        );
    }
    std::fs::write(&config_file, toml)
        .with_context(|| format!("writing {}", config_file.display()))?;
    writeln!(
        log,
        "{}: {} changed; only AUC's rows read it and the folder holds none of their cells, so \
         its other cells and calibrations stand under this configuration",
        config_file.display(),
        sections.join(", ")
    )?;
    Ok(())
}

/// The sections (or a section's tables, as `section.table`) of the configuration that only AUC's
/// rows read — the learner's settings and the shield: a change there leaves the baselines' cells
/// and the calibrations (which fly fixed references, unshielded) as they are.
pub const AUC_ONLY: &[&str] = &["learner", "safety.shield"];

/// Domain `domain`'s calibration in evaluation folder `out`.
pub fn calibration_file(out: &Path, domain: Domain) -> PathBuf {
    out.join("calibration")
        .join(format!("{}.json", domain.name()))
}

/// Whether every section in `changed` is one only AUC's rows read.
pub fn only_auc_reads(changed: &[String]) -> bool {
    changed.iter().all(|s| AUC_ONLY.contains(&s.as_str()))
}

/// The top-level sections (and keys) in which two configurations' TOML texts differ — within a
/// section that holds a table of [`AUC_ONLY`], its keys and tables (`safety.shield`).
///
/// # Errors
/// A text that is not TOML.
pub fn config_differences(ours: &str, theirs: &str) -> anyhow::Result<Vec<String>> {
    Ok(differences(&ours.parse()?, &theirs.parse()?, ""))
}

/// The keys of two tables that differ, named `prefix` + key.
fn differences(ours: &toml::Table, theirs: &toml::Table, prefix: &str) -> Vec<String> {
    let keys: std::collections::BTreeSet<&String> = ours.keys().chain(theirs.keys()).collect();
    let mut changed = Vec::new();
    for key in keys.into_iter().filter(|k| ours.get(*k) != theirs.get(*k)) {
        let path = format!("{prefix}{key}");
        let within = format!("{path}.");
        match (ours.get(key), theirs.get(key)) {
            (Some(toml::Value::Table(a)), Some(toml::Value::Table(b)))
                if AUC_ONLY.iter().any(|s| s.starts_with(&within)) =>
            {
                changed.extend(differences(a, b, &within));
            }
            _ => changed.push(path),
        }
    }
    changed
}

/// How many finished cells of the rows that read [`AUC_ONLY`] `out` holds.
pub fn auc_cells(out: &Path) -> usize {
    <MethodId as clap::ValueEnum>::value_variants()
        .iter()
        .filter(|m| m.baseline().is_none())
        .filter_map(|m| json_files(&out.join("cells").join(m.slug())).ok())
        .sum()
}

/// The `.json` files under `dir`, counted.
fn json_files(dir: &Path) -> std::io::Result<usize> {
    let mut n = 0;
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            n += json_files(&path)?;
        } else if path.extension().is_some_and(|e| e == "json") {
            n += 1;
        }
    }
    Ok(n)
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

/// The calibration of `domain` stored in `dir`, refused where it was made with another
/// behaviour policy than the one in `policies` now, or (given `initial`, for runs that train
/// baselines) other baselines' initial agent; a file written before digests were recorded
/// passes unchecked.
///
/// # Errors
/// The file cannot be read, or a policy it was made with differs from the one there now.
pub fn read_calibration(
    dir: &Path,
    domain: Domain,
    policies: &Path,
    initial: Option<&Path>,
) -> anyhow::Result<Calibration> {
    let file = calibration_file(dir, domain);
    let stored: Calibration = read_json(&file)?;
    if let Some(recorded) = &stored.inputs {
        let initial = initial.filter(|_| recorded.keys().any(|k| k.starts_with("initial/")));
        let now = calibrate::input_digests(domain, policies, initial)?;
        let recorded: BTreeMap<String, String> = recorded
            .iter()
            .filter(|(k, _)| initial.is_some() || !k.starts_with("initial/"))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        if let Some((name, was, is)) = calibrate::changed_input(&recorded, &now) {
            bail!(
                "{}: calibrated with another {name} of {domain} (sha256 {was}; the one there \
                 now: {is}): its runs would mix the two — give another --out, or remove \
                 {domain}'s calibration and cells to run them again",
                file.display()
            );
        }
    }
    Ok(stored)
}

/// The calibration of `domain` in `out` (computed and written first if it is not there).
fn calibration(
    config: &AucConfig,
    identity: &Identity,
    domain: Domain,
    (out, inputs): (&Path, &Inputs),
) -> anyhow::Result<Calibration> {
    let file = calibration_file(out, domain);
    if file.exists() {
        return read_calibration(out, domain, &inputs.policies, Some(&inputs.initial));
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
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let _lock = lock(out)?;
    open(config, identity, out, log)?;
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
    let mut provenance = files::Provenance::start(out, todo.len())?;
    cells::run_cells(&todo, (*jobs).max(1), (out, inputs), log, &mut || {
        provenance.cell_done()
    })?;
    provenance.finish()?;
    if shard.is_none() {
        write_tables(out, log)?;
    }
    Ok(())
}

mod cells;
mod files;

pub use cells::{CellRequest, run_cell};
pub use files::{merge, write_tables};

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("auc-eval-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn auc_flies_behind_the_shield_and_the_safety_row_the_term_in_its_place_on_the_swarm_only() {
        let plain = AucConfig::default();
        assert!(plain.safety.shield.enabled && !plain.safety.enabled);
        assert_eq!(MethodId::Auc.auc_config(&plain), plain);
        let term = MethodId::AucSafety.auc_config(&plain);
        assert!(term.safety.enabled && !term.safety.shield.enabled);
        assert!(MethodId::AucSafety.runs_on(Domain::DRONE_SWARM));
        assert!(!MethodId::AucSafety.runs_on(Domain::WALKER_WALK));
        assert!(MethodId::Auc.runs_on(Domain::WALKER_WALK));
    }

    #[test]
    fn a_shield_change_is_named_as_its_table_and_counts_as_one_only_auc_reads() {
        let old = AucConfig::default();
        let mut off = old.clone();
        off.safety.shield.enabled = false;
        let changed = config_differences(&old.to_toml().unwrap(), &off.to_toml().unwrap()).unwrap();
        assert_eq!(changed, ["safety.shield"]);
        assert!(only_auc_reads(&changed));
        // A configuration written before the shield's table existed: the same, named.
        let text = old.to_toml().unwrap();
        let start = text.find("[safety.shield]").unwrap();
        let end = text[start + 1..]
            .find("\n[")
            .map_or(text.len(), |i| start + 2 + i);
        let without = format!("{}{}", &text[..start], &text[end..]);
        let changed = config_differences(&without, &text).unwrap();
        assert_eq!(changed, ["safety.shield"]);
        // The rest of [safety] is every row's.
        let mut term = old.clone();
        term.safety.lambda *= 2.0;
        let changed = config_differences(&text, &term.to_toml().unwrap()).unwrap();
        assert_eq!(changed, ["safety.lambda"]);
        assert!(!only_auc_reads(&changed));
    }

    fn identity() -> Identity {
        Identity {
            table: TableId::T51,
            budget: Budget::Quick,
            seed: 1000,
            users: None,
        }
    }

    fn with_learner_iterations(n: usize) -> AucConfig {
        let mut config = AucConfig::default();
        config.learner.update_iterations = n;
        config
    }

    fn cell(out: &Path, method: &str) {
        let dir = out.join("cells").join(method).join("drone-swarm");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("user-1000.json"), "{}").unwrap();
    }

    #[test]
    fn a_learner_change_replaces_the_configuration_only_where_no_auc_cell_was_made_with_the_old_one()
     {
        let out = scratch("open");
        let old = AucConfig::default();
        open(&old, &identity(), &out, &mut Vec::new()).unwrap();
        cell(&out, "mrn");
        // Only the learner differs and no AUC cell is held: the new one is taken, and said.
        let new = with_learner_iterations(old.learner.update_iterations + 1);
        let mut log = Vec::new();
        open(&new, &identity(), &out, &mut log).unwrap();
        let written = std::fs::read_to_string(out.join("config.toml")).unwrap();
        assert_eq!(written, new.to_toml().unwrap());
        assert!(
            String::from_utf8(log)
                .unwrap()
                .contains("[learner] changed")
        );
        // An AUC cell made with it: another learner is refused, the file left as it was.
        cell(&out, "auc-safety");
        let newer = with_learner_iterations(old.learner.update_iterations + 2);
        let e = open(&newer, &identity(), &out, &mut Vec::new()).unwrap_err();
        assert!(e.to_string().contains("1 cells of AUC's rows"), "{e}");
        assert_eq!(
            std::fs::read_to_string(out.join("config.toml")).unwrap(),
            written
        );
        // Any other section is refused whatever the folder holds, and named.
        let mut other = new.clone();
        other.seed += 1;
        let e = open(&other, &identity(), &out, &mut Vec::new()).unwrap_err();
        assert!(e.to_string().contains("[seed] differ"), "{e}");
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn slices_differing_in_the_learner_merge_under_the_one_their_auc_cells_were_made_with() {
        let (a, b, c) = (scratch("merge-a"), scratch("merge-b"), scratch("merge-c"));
        let write = |dir: &Path, config: &AucConfig| {
            std::fs::write(dir.join("config.toml"), config.to_toml().unwrap()).unwrap();
        };
        let base = AucConfig::default().learner.update_iterations;
        write(&a, &with_learner_iterations(base));
        cell(&a, "pebble");
        write(&b, &with_learner_iterations(base + 1));
        cell(&b, "auc");
        let merged = files::merged_config(&[a.clone(), b.clone()]).unwrap();
        assert_eq!(merged, with_learner_iterations(base + 1).to_toml().unwrap());
        // Two slices whose AUC cells saw different learners do not merge.
        write(&c, &with_learner_iterations(base + 2));
        cell(&c, "auc");
        let e = files::merged_config(&[a.clone(), b.clone(), c.clone()]).unwrap_err();
        assert!(e.to_string().contains("different [learner]"), "{e}");
        // Nor do slices differing anywhere else.
        let mut seed = with_learner_iterations(base);
        seed.seed += 1;
        write(&c, &seed);
        let e = files::merged_config(&[a.clone(), c.clone()]).unwrap_err();
        assert!(e.to_string().contains("[seed] differ"), "{e}");
        for dir in [a, b, c] {
            std::fs::remove_dir_all(dir).unwrap();
        }
    }
}
