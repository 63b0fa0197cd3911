//! `auc eval while-learning`: is AUC as safe while it learns as the default PDPs? (issue 26:
//! "colliding pair-steps over a run no more than the default PDPs' over the same episodes, on
//! every user".) For each of a finished evaluation's swarm runs of a row, the default PDPs are
//! flown over the same episodes (the run's seeds, as many episodes as it flew) and their
//! colliding pair-steps set beside the run's.
//!
//! Writes `while-learning.json` and `while-learning.md` in `--out`.

use anyhow::{Context as _, bail};
use auc_baselines::checkpoint::{read_json, write_json};
use auc_sim::Domain;
use serde::{Deserialize, Serialize};

use super::calibrate::{Fixed, fly_fixed_episodes};
use super::{CellId, CellRecord, Identity, MethodId};
use crate::config::AucConfig;
use crate::pipeline::Setup;

/// One user's run beside the default PDPs over the same episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UserCollisions {
    /// The simulated user's seed.
    pub user: u64,
    /// Episodes the run flew.
    pub episodes: u64,
    /// Its colliding pair-steps.
    pub run: u64,
    /// The default PDPs' over the same episodes.
    pub defaults: u64,
}

/// `while-learning.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The evaluation.
    pub from: String,
    /// The row.
    pub method: String,
    /// Users whose run collided no more than the defaults.
    pub as_safe: usize,
    /// Each user's.
    pub per_user: Vec<UserCollisions>,
}

/// Flies the defaults beside each of `method`'s swarm runs in `from`; writes the summary in
/// `out`.
///
/// # Errors
/// A folder that is not an evaluation, a row that is not AUC's, a run that fails.
pub fn run(
    (from, out): (&std::path::Path, &std::path::Path),
    method: MethodId,
    policies: &std::path::Path,
    log: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    if method.baseline().is_some() {
        bail!(
            "while-learning compares AUC's swarm runs (auc, auc-safety, auc-segments), not {}",
            method.slug()
        );
    }
    let identity: Identity = read_json(&from.join("eval.json"))
        .with_context(|| format!("{} is not an evaluation's folder", from.display()))?;
    let config = AucConfig::load(Some(&from.join("config.toml")))?;
    let domain = Domain::DRONE_SWARM;
    let calibration = super::read_calibration(from, domain, policies, None)?;
    let mut per_user = Vec::new();
    for &user in calibration
        .users
        .iter()
        .take(identity.users_of(method, domain))
    {
        let cell = CellId {
            method,
            domain,
            user,
        };
        let Ok(record) = read_json::<CellRecord>(&cell.file(from)) else {
            continue;
        };
        let setup = Setup::of(&config, domain, user, policies)?;
        let episodes = u32::try_from(record.episodes_or_labelled)?;
        let defaults: u64 = fly_fixed_episodes(&config, &setup, Fixed::Defaults, episodes)?
            .iter()
            .map(|e| e.collisions)
            .sum();
        let mine = UserCollisions {
            user,
            episodes: record.episodes_or_labelled,
            run: record.collisions.unwrap_or(0),
            defaults,
        };
        writeln!(
            log,
            "{} user {user}: {} colliding pair-steps over {episodes} episodes, the defaults {defaults}",
            method.name(),
            mine.run
        )?;
        per_user.push(mine);
    }
    let summary = Summary {
        from: from.display().to_string(),
        method: method.name().into(),
        as_safe: per_user.iter().filter(|u| u.run <= u.defaults).count(),
        per_user,
    };
    std::fs::create_dir_all(out)?;
    write_json(&out.join("while-learning.json"), &summary)?;
    let text = markdown(&summary);
    std::fs::write(out.join("while-learning.md"), &text)?;
    write!(log, "{text}")?;
    Ok(())
}

/// `while-learning.md`.
pub fn markdown(summary: &Summary) -> String {
    let row = |f: &dyn Fn(&UserCollisions) -> String| -> String {
        summary
            .per_user
            .iter()
            .map(f)
            .collect::<Vec<_>>()
            .join(" | ")
    };
    let mut text = format!(
        "{} on the drone swarm (from `{}`): colliding pair-steps over each run, and the default \
         PDPs' over the same episodes; as safe as the defaults on {} of {} users.\n\n| user | {} |\n|---|{}\n",
        summary.method,
        summary.from,
        summary.as_safe,
        summary.per_user.len(),
        row(&|u| u.user.to_string()),
        "---|".repeat(summary.per_user.len()),
    );
    for (key, cells) in [
        ("episodes", row(&|u| u.episodes.to_string())),
        ("run", row(&|u| u.run.to_string())),
        ("defaults", row(&|u| u.defaults.to_string())),
    ] {
        text.push_str(&format!("| {key} | {cells} |\n"));
    }
    text
}
