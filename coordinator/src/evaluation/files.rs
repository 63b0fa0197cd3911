//! The evaluation's files: its tables from the finished cells, the merge of its slices, and
//! its provenance.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use auc_baselines::checkpoint::{read_json, write_json};
use auc_eval::protocol::{Cell, UserRun};
use auc_eval::table::TableFile;
use auc_sim::Domain;

use super::calibrate::Calibration;
use super::{CellRecord, Identity, MethodId, TableId, lock, plan, table_5_1, table_5_2};

/// This run's entry in `provenance.json`: the command, the commit of the working tree it ran in
/// (with `-dirty` when it had changes; none outside a git checkout), the machine, the cells it
/// planned and has run, in how long, and whether it finished. Written when the run starts and
/// again after every cell, so a run that is stopped leaves what it did. (Wall-clock figures
/// stay out of the tables.)
pub(super) struct Provenance {
    file: PathBuf,
    index: usize,
    entry: serde_json::Value,
    started: std::time::Instant,
}

/// The instruction set `gemm` runs its kernels in here (it chooses at run time; the workspace
/// builds its AVX-512 ones): `x86-v4` (AVX-512), `x86-v3` (AVX2 and FMA) or `other`. The DMC
/// tasks' AUC runs differ between the first two (last bits of some products, which the closed
/// loop amplifies; the oracle floors, flown without the learner, agree): a cell reproduces on a
/// machine of its level (`docs/notes/evaluation.md`).
fn gemm_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512dq")
            && std::arch::is_x86_feature_detected!("avx512vl")
        {
            return "x86-v4";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "x86-v3";
        }
    }
    "other"
}

impl Provenance {
    /// Appends this run's entry, `planned` cells to run.
    ///
    /// # Errors
    /// An unreadable `provenance.json`; a failed write.
    pub(super) fn start(out: &Path, planned: usize) -> anyhow::Result<Self> {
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
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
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
                "gemm": gemm_level(),
            },
            "cells_planned": planned,
            "cells_run": 0,
            "wall_s": 0.0,
            "finished": false,
        });
        let file = out.join("provenance.json");
        let all: Vec<serde_json::Value> = match file.exists() {
            true => read_json(&file)?,
            false => Vec::new(),
        };
        let mut me = Self {
            file,
            index: all.len(),
            entry,
            started: std::time::Instant::now(),
        };
        me.write(all)?;
        Ok(me)
    }

    /// One more cell run.
    ///
    /// # Errors
    /// A failed write.
    pub(super) fn cell_done(&mut self) -> anyhow::Result<()> {
        let done = self.entry["cells_run"].as_u64().unwrap_or(0) + 1;
        self.entry["cells_run"] = done.into();
        self.rewrite()
    }

    /// The run ended: every planned cell run.
    ///
    /// # Errors
    /// A failed write.
    pub(super) fn finish(mut self) -> anyhow::Result<()> {
        self.entry["finished"] = true.into();
        self.rewrite()
    }

    fn rewrite(&mut self) -> anyhow::Result<()> {
        let all: Vec<serde_json::Value> = read_json(&self.file)?;
        self.write(all)
    }

    fn write(&mut self, mut all: Vec<serde_json::Value>) -> anyhow::Result<()> {
        self.entry["wall_s"] = self.started.elapsed().as_secs_f64().into();
        all.truncate(self.index);
        all.push(self.entry.clone());
        write_json(&self.file, &all)?;
        Ok(())
    }
}

/// A cell's users' runs, and how many are still to run.
type Runs = (Vec<UserRun>, usize);

/// What an evaluation's folder holds finished: per row and column its runs, the cells' wall
/// times, each AUC row's first user's last prediction per domain, and every AUC user's band
/// coverage ([`coverage_of`]).
struct Finished {
    runs: BTreeMap<String, BTreeMap<String, Runs>>,
    timing: BTreeMap<String, serde_json::Value>,
    predictions: BTreeMap<(MethodId, &'static str), (u64, super::auc::Prediction)>,
    coverage: BTreeMap<(MethodId, &'static str), Vec<f64>>,
}

/// The share of the user's target inside the last reference's 95 % band over the judged part
/// (from the domain's settle on), the target held `δ` later on a domain whose answers are
/// learned `δ` before they were given (the reference then leads the target by `δ`).
fn coverage_of(domain: Domain, p: &super::auc::Prediction) -> Option<f64> {
    auc_eval::protocol::band_coverage(
        &p.times,
        (&p.mean, &p.var),
        &p.target,
        (domain.settle(), domain.answer_delay()),
    )
}

/// The calibrations in `out`, by domain.
fn calibrations(out: &Path) -> anyhow::Result<BTreeMap<String, Calibration>> {
    let mut calibrations = BTreeMap::new();
    for domain in Domain::ALL {
        let file = super::calibration_file(out, domain);
        if file.exists() {
            let c: Calibration = read_json(&file)?;
            calibrations.insert(domain.name().to_string(), c);
        }
    }
    Ok(calibrations)
}

/// The finished cells of the table in `out`.
fn finished(
    out: &Path,
    identity: &Identity,
    calibrations: &BTreeMap<String, Calibration>,
) -> anyhow::Result<Finished> {
    let mut done = Finished {
        runs: BTreeMap::new(),
        timing: BTreeMap::new(),
        predictions: BTreeMap::new(),
        coverage: BTreeMap::new(),
    };
    for cell in plan(
        identity,
        (identity.table.methods(), &Domain::ALL),
        calibrations,
    ) {
        let entry = done
            .runs
            .entry(cell.method.name().to_string())
            .or_default()
            .entry(cell.domain.name().to_string())
            .or_default();
        let file = cell.file(out);
        if !file.exists() {
            entry.1 += 1;
            continue;
        }
        let record: CellRecord = read_json(&file)?;
        if let Some(p) = record.prediction {
            if let Some(c) = coverage_of(cell.domain, &p) {
                done.coverage
                    .entry((cell.method, cell.domain.name()))
                    .or_default()
                    .push(c);
            }
            done.predictions
                .entry((cell.method, cell.domain.name()))
                .or_insert((cell.user, p));
        }
        entry.0.push(record.run);
        let t = out.join("timing").join(cell.path()).with_extension("json");
        if let Ok(v) = read_json::<serde_json::Value>(&t) {
            done.timing
                .insert(cell.path().display().to_string(), v["wall_s"].clone());
        }
    }
    // The rows and columns with a finished run.
    done.runs.retain(|_, domains| {
        domains.retain(|_, (runs, _)| !runs.is_empty());
        !domains.is_empty()
    });
    anyhow::ensure!(
        !done.runs.is_empty(),
        "{} holds no finished cell yet: run the evaluation (or merge its slices) first",
        out.display()
    );
    Ok(done)
}

/// The table over the finished `runs`.
fn table_file(
    identity: &Identity,
    mut calibrations: BTreeMap<String, Calibration>,
    runs: BTreeMap<String, BTreeMap<String, Runs>>,
) -> TableFile {
    let table = identity.table;
    let methods: Vec<String> = table
        .methods()
        .iter()
        .map(|m| m.name().to_string())
        .filter(|m| runs.contains_key(m))
        .collect();
    let domains: Vec<String> = Domain::ALL
        .iter()
        .map(|d| d.name().to_string())
        .filter(|d| runs.values().any(|c| c.contains_key(d)))
        .collect();
    calibrations.retain(|d, _| domains.contains(d));
    let of = |f: &dyn Fn(&Calibration) -> f64| -> BTreeMap<String, f64> {
        calibrations
            .iter()
            .map(|(d, c)| (d.clone(), f(c)))
            .collect()
    };
    TableFile {
        table: table.number().into(),
        caption: match table {
            TableId::T51 => table_5_1::caption(identity.budget),
            TableId::T52 => table_5_2::caption(identity.budget.name()),
        },
        budget: identity.budget.name().into(),
        seed: identity.seed,
        methods,
        domains,
        tolerance: of(&|c| c.tolerance),
        floor: of(&|c| c.floor),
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
        cells: runs
            .into_iter()
            .map(|(m, domains)| {
                let cells = domains
                    .into_iter()
                    .map(|(d, (runs, pending))| (d, Cell::of(runs).pending(pending)))
                    .collect();
                (m, cells)
            })
            .collect(),
    }
}

/// Writes the plots into `out/plots` — per domain the error against feedback, and the Fig. 5.2
/// view of each of `predictions` — and returns the report's lines embedding them.
fn plots(
    out: &Path,
    (stem, file): (&str, &TableFile),
    predictions: &BTreeMap<(MethodId, &'static str), (u64, super::auc::Prediction)>,
) -> anyhow::Result<String> {
    std::fs::create_dir_all(out.join("plots"))?;
    let write = |name: &str, text: String| {
        std::fs::write(out.join(name), text).with_context(|| format!("writing {name}"))
    };
    let mut report = String::new();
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
    for ((method, domain), (user, p)) in predictions {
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
    Ok(report)
}

/// The report's table of the AUC rows' band coverage per domain: the mean over the users, the
/// range, the count; empty without an AUC run.
fn coverage_table(coverage: &BTreeMap<(MethodId, &'static str), Vec<f64>>) -> String {
    if coverage.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\nThe last reference's 95 % band (mean ± 1.96 σ) against the user's target over the \
         judged part, the target taken the domain's answer delay later (0.75 s on the DMC \
         tasks: a reference learned from delayed answers leads the target by it): the share of \
         the target inside it, mean over the users (range; users). A calibrated band covers \
         about 95 %.\n\n| method | domain | coverage |\n|---|---|---|\n",
    );
    for ((method, domain), values) in coverage {
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let (lo, hi) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        md += &format!(
            "| {} | {domain} | {:.0} % ({:.0}–{:.0} %; {}) |\n",
            method.name(),
            100.0 * mean,
            100.0 * lo,
            100.0 * hi,
            values.len()
        );
    }
    md
}

/// Writes the table's files in `out` from its calibrations and finished cells: the JSON,
/// Markdown, CSV, `timing.json`, the plots and `report.md`.
///
/// # Errors
/// No finished cell, a damaged cell file, a file that cannot be written.
pub fn write_tables(out: &Path, log: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let identity: Identity = read_json(&out.join("eval.json"))?;
    let calibrations = calibrations(out)?;
    let done = finished(out, &identity, &calibrations)?;
    let file = table_file(&identity, calibrations, done.runs);
    let thesis = match identity.table {
        TableId::T51 => table_5_1::thesis(),
        TableId::T52 => table_5_2::thesis(),
    };
    let stem = identity.table.stem();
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
    write(
        "timing.json",
        serde_json::to_string_pretty(&done.timing)? + "\n",
    )?;
    let report =
        markdown + &coverage_table(&done.coverage) + &plots(out, (stem, &file), &done.predictions)?;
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
    let config = merged_config(dirs)?;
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

/// The configuration of slices to be merged: theirs, where they agree; where they differ
/// only in what AUC's rows alone read ([`super::AUC_ONLY`]), that of the slices holding AUC's
/// cells (they must agree), the other slices' cells not reading it.
pub(crate) fn merged_config(dirs: &[PathBuf]) -> anyhow::Result<String> {
    let mut texts = Vec::new();
    for dir in dirs {
        let file = dir.join("config.toml");
        let text = std::fs::read_to_string(&file)
            .with_context(|| format!("reading {}", file.display()))?;
        texts.push((dir, text, super::auc_cells(dir) > 0));
    }
    let (first, config, _) = &texts[0];
    for (dir, text, _) in &texts[1..] {
        let changed = super::config_differences(config, text)?;
        anyhow::ensure!(
            super::only_auc_reads(&changed),
            "{} was made with another configuration than {} ([{}] differ)",
            dir.display(),
            first.display(),
            changed.join("], [")
        );
    }
    let mut with_auc = texts.iter().filter(|(_, _, auc)| *auc);
    let Some((auc_dir, auc_config, _)) = with_auc.next() else {
        return Ok(config.clone());
    };
    if let Some((dir, _, _)) = with_auc.find(|(_, text, _)| text != auc_config) {
        bail!(
            "{} and {} hold cells of AUC's rows made with different [{}]",
            auc_dir.display(),
            dir.display(),
            super::AUC_ONLY.join("], [")
        );
    }
    Ok(auc_config.clone())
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
