//! The cells' side of `auc eval`: running them as child processes with their progress bars,
//! and one cell in its child (`auc eval cell`).

use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use auc_baselines::checkpoint::{read_json, write_json};
use auc_eval::protocol::UserRun;
use auc_sim::Domain;

use super::calibrate::Calibration;
use super::{CellId, CellRecord, Identity, Inputs, MethodId, auc, baseline};
use crate::config::AucConfig;

/// Runs `cells` as child processes, `jobs` at a time, with a progress bar each and one overall
/// on a terminal (a line per finished cell otherwise); `done` after each that succeeds.
pub(super) fn run_cells(
    cells: &[CellId],
    jobs: usize,
    (out, inputs): (&Path, &Inputs),
    log: &mut dyn std::io::Write,
    done: &mut dyn FnMut() -> anyhow::Result<()>,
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
            let child = spawn(&exe, cell, (out, inputs))?;
            let bar = bars.add(ProgressBar::new_spinner());
            bar.set_prefix(cell.label());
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
                        true => {
                            done()?;
                            format!(
                                "{} {} user {}: done in {:.0} s",
                                cell.method.name(),
                                cell.domain,
                                cell.user,
                                started.elapsed().as_secs_f64()
                            )
                        }
                        false => {
                            let work = out.join("work").join(cell.path());
                            let text = std::fs::read_to_string(work.with_extension("log"))
                                .unwrap_or_default();
                            let last = text
                                .lines()
                                .rev()
                                .find(|l| !l.trim().is_empty())
                                .unwrap_or("");
                            failed.push(format!("{}: {last}", cell.label()));
                            format!("{}: failed ({status}): {last}", cell.label())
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

/// Starts `auc eval cell` for `cell` of the evaluation in `out`, its standard error into the
/// cell's log under `work/`.
fn spawn(
    exe: &Path,
    cell: &CellId,
    (out, inputs): (&Path, &Inputs),
) -> anyhow::Result<std::process::Child> {
    let work = out.join("work").join(cell.path());
    std::fs::create_dir_all(&work)?;
    let stderr = std::fs::File::create(work.with_extension("log"))?;
    std::process::Command::new(exe)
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
        .with_context(|| format!("starting {}", exe.display()))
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
    let calibration: Calibration = read_json(&super::calibration_file(out, domain))?;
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
            let config = &cell.method.auc_config(config);
            let run = auc::run(
                config,
                (domain, cell.user, cell.method == MethodId::AucSegments),
                (tolerance, 0),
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
    let file = cell.file(out);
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
