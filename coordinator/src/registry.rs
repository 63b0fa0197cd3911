//! The running pipelines: `auc run` writes one small file per run into a folder only this user
//! can read (`$AUC_RUNS_DIR`, else `$XDG_RUNTIME_DIR/auc-runs`, else `/tmp/auc-runs-<user>`),
//! removed when the run ends; `auc runs` lists the runs whose coordinator is alive, and a client
//! finds a run's domain and directory there.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

/// One running pipeline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunEntry {
    /// The run id (its iceoryx2 prefix): what `auc client --run` takes.
    pub run: String,
    /// The coordinator's process id.
    pub pid: u32,
    /// The domain.
    pub domain: String,
    /// What the run's nodes know of its domain — its PDPs, widths and episode length — so that
    /// a client checks its messages without building the domain.
    pub run_domain: auc_ipc::message::RunDomain,
    /// The run directory.
    pub dir: PathBuf,
    /// The run seed.
    pub seed: u64,
    /// Episodes asked for.
    pub episodes: u32,
}

/// The registry's folder (created owner-only).
///
/// # Errors
/// A folder that cannot be made.
pub fn folder() -> anyhow::Result<PathBuf> {
    let dir = if let Some(dir) = std::env::var_os("AUC_RUNS_DIR") {
        PathBuf::from(dir)
    } else if let Some(runtime) = std::env::var_os("XDG_RUNTIME_DIR") {
        PathBuf::from(runtime).join("auc-runs")
    } else {
        let user = std::env::var("USER").unwrap_or_else(|_| "user".into());
        std::env::temp_dir().join(format!("auc-runs-{user}"))
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700))
        .with_context(|| format!("restricting {}", dir.display()))?;
    Ok(dir)
}

fn alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// A run's entry, removed when dropped.
#[derive(Debug)]
pub struct Registered {
    path: PathBuf,
}

impl Drop for Registered {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Writes `entry` (atomically: a temporary file renamed into place).
///
/// # Errors
/// A file that cannot be written.
pub fn register(entry: &RunEntry) -> anyhow::Result<Registered> {
    let dir = folder()?;
    let path = dir.join(format!("{}.json", entry.run));
    let tmp = dir.join(format!(".{}.json.tmp", entry.run));
    std::fs::write(&tmp, serde_json::to_string(entry)?)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
    Ok(Registered { path })
}

/// The runs whose coordinator is alive, by run id; the files of dead ones are removed.
///
/// # Errors
/// A folder that cannot be read.
pub fn list() -> anyhow::Result<Vec<RunEntry>> {
    let dir = folder()?;
    let mut out = Vec::new();
    for file in std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = file?.path();
        if path.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let entry = std::fs::read_to_string(&path)
            .ok()
            .and_then(|text| serde_json::from_str::<RunEntry>(&text).ok());
        match entry {
            Some(e) if alive(e.pid) => out.push(e),
            // A coordinator killed before it could remove its file, or a file not ours.
            _ => {
                let _ = std::fs::remove_file(&path);
            }
        }
    }
    out.sort_by(|a, b| a.run.cmp(&b.run));
    Ok(out)
}

/// The running pipeline `run`.
///
/// # Errors
/// No such run (the message lists the running ones).
pub fn find(run: &str) -> anyhow::Result<RunEntry> {
    let runs = list()?;
    if let Some(entry) = runs.iter().find(|e| e.run == run) {
        return Ok(entry.clone());
    }
    let running: Vec<&str> = runs.iter().map(|e| e.run.as_str()).collect();
    anyhow::bail!(
        "no running pipeline {run} (running: {})",
        if running.is_empty() {
            "none".to_string()
        } else {
            running.join(", ")
        }
    )
}

/// `auc runs`: one line per running pipeline, the run id first.
///
/// # Errors
/// A folder that cannot be read, or a failed write.
pub fn print(out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    for e in list()? {
        writeln!(
            out,
            "{}  {}  seed {}  {} episodes  pid {}  {}",
            e.run,
            e.domain,
            e.seed,
            e.episodes,
            e.pid,
            e.dir.display()
        )?;
    }
    Ok(())
}
