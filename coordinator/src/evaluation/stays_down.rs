//! `auc eval stays-down`: once AUC has reached a user's target, does its error stay there?
//! (issue 26: "no climb back of more than the user's band once reached".) A table's AUC run
//! stops at the reached rule's third evaluation, so its cells cannot say; this flies each of a
//! finished evaluation's AUC users again — its configuration, calibration and budgets, the same
//! run up to the reached point — and `after` more episodes past it, and measures the climb
//! ([`auc_eval::protocol::climb_after_reached`]) against the simulated user's "keep" band —
//! and, beside it, the user's target flown exactly over the same episodes (an oracle learner):
//! how often tracking alone leaves a later episode outside `τ_d`, against how often the run does.
//!
//! Writes, in `--out`: `users/<method>/<domain>/user-<seed>.json` as each run finishes (a run
//! whose file exists is not flown again: an interrupted measurement resumes), then
//! `stays-down.json` and `stays-down.md` over every finished run.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context as _, bail};
use auc_baselines::checkpoint::{read_json, write_json};
use auc_eval::protocol::{
    CONSECUTIVE, Evaluation, UserRun, climb_after_reached, climb_from, reached_at,
};
use auc_sim::Domain;
use serde::{Deserialize, Serialize};

use super::calibrate::{self, Fixed};
use super::{CellId, CellRecord, Identity, MethodId, auc};
use crate::config::AucConfig;

/// What `auc eval stays-down` is asked.
#[derive(Debug, Clone)]
pub struct Request {
    /// The finished evaluation whose AUC users are flown again.
    pub from: PathBuf,
    /// Where the runs and the summary go.
    pub out: PathBuf,
    /// Episodes flown after the reached rule's third evaluation.
    pub after: usize,
    /// `auc` or `auc-safety`.
    pub method: MethodId,
    /// The columns (default: every domain `from` calibrated).
    pub domains: Vec<Domain>,
    /// The DMC tasks' behaviour policies.
    pub policies: PathBuf,
}

/// One user's run flown on past its reached point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UserClimb {
    /// The run (its curve includes the episodes after the reached point).
    pub run: UserRun,
    /// The error at the reached evaluation.
    pub reached_error: Option<f64>,
    /// The largest error after it.
    pub max_after: Option<f64>,
    /// [`climb_after_reached`].
    pub climb: Option<f64>,
    /// Evaluations after the reached one.
    pub evaluations_after: usize,
    /// Whether the run up to its table's stopping point is the table's cell (the same curve).
    pub same_as_table: Option<bool>,
    /// Colliding pair-steps over the whole run (the swarm).
    pub collisions: Option<u64>,
    /// The user's target flown exactly over the run's episodes (their seeds): each one's error
    /// (empty where not flown).
    #[serde(default)]
    pub target_flown: Vec<f64>,
    /// Behind the shield (the swarm): the control steps it acted on over the run, and the
    /// run's control steps (none where the run flew without one, or was flown before they
    /// were counted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shield: Option<ShieldCount>,
}

/// How often the shield acted over a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShieldCount {
    /// Control steps it acted on.
    pub acted: u64,
    /// Control steps flown.
    pub steps: u64,
}

/// A domain's runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DomainClimb {
    /// The tolerance `τ_d`.
    pub tolerance: f64,
    /// Users flown.
    pub users: usize,
    /// Users that reached `τ_d`.
    pub reached: usize,
    /// Users whose climb after reaching stayed within the band.
    pub stayed_down: usize,
    /// Of the users that reached, those whose target flown over the same episodes stays within
    /// the band by the same measure (its largest error after the run's reached point less its
    /// error there): what a learner that knew the target could do on this tracking.
    pub target_stayed_down: usize,
    /// Evaluations past the reached rule's third above `τ_d`, over the users (the run's own
    /// second and third lie within it by the rule, so they are not counted either way).
    pub above_tolerance_after: usize,
    /// The target flown over the same episodes: those above `τ_d`.
    pub target_above_tolerance_after: usize,
    /// The mean climb over the users that reached it.
    pub mean_climb: Option<f64>,
    /// The largest.
    pub max_climb: Option<f64>,
    /// Over the users flown behind the shield: the steps it acted on and the steps flown.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shield: Option<ShieldCount>,
    /// Each user's.
    pub per_user: Vec<UserClimb>,
}

/// `stays-down.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The evaluation flown again.
    pub from: String,
    /// Its method.
    pub method: String,
    /// Episodes after the reached rule's third evaluation.
    pub after: usize,
    /// The simulated user's "keep" band (a fraction of each PDP's range): a climb within it
    /// stays down.
    pub band: f64,
    /// Per domain.
    pub domains: BTreeMap<String, DomainClimb>,
}

/// Flies the runs not yet flown, then writes the summary.
///
/// # Errors
/// A folder that is not a finished evaluation, a method that is not AUC's, a failed run.
pub fn run(request: &Request, log: &mut dyn std::io::Write) -> anyhow::Result<()> {
    if request.method.baseline().is_some() || request.method == MethodId::AucSegments {
        bail!(
            "stays-down flies AUC's runs: --method auc or auc-safety, not {}",
            request.method.slug()
        );
    }
    anyhow::ensure!(request.after > 0, "--after must be at least 1");
    let from = &request.from;
    let identity: Identity = read_json(&from.join("eval.json"))
        .with_context(|| format!("{} is not an evaluation's folder", from.display()))?;
    let config = request
        .method
        .auc_config(&AucConfig::load(Some(&from.join("config.toml")))?);
    let band = config.user.tolerance;
    let domains = match request.domains.is_empty() {
        true => Domain::ALL
            .iter()
            .copied()
            .filter(|d| super::calibration_file(from, *d).exists())
            .collect(),
        false => request.domains.clone(),
    };
    let mut summary = Summary {
        from: from.display().to_string(),
        method: request.method.name().into(),
        after: request.after,
        band,
        domains: BTreeMap::new(),
    };
    for domain in domains {
        if !request.method.runs_on(domain) {
            continue;
        }
        let calibration = super::read_calibration(from, domain, &request.policies, None)?;
        let budgets = identity.budget.on(domain);
        let users = identity.users_of(request.method, domain);
        let mut per_user = Vec::new();
        for &user in calibration.users.iter().take(users) {
            let cell = CellId {
                method: request.method,
                domain,
                user,
            };
            let file = request
                .out
                .join("users")
                .join(cell.path())
                .with_extension("json");
            let setup = || crate::pipeline::Setup::of(&config, domain, user, &request.policies);
            let target = |episodes: usize| -> anyhow::Result<Vec<f64>> {
                let flown = calibrate::fly_fixed_episodes(
                    &config,
                    &setup()?,
                    Fixed::Target,
                    u32::try_from(episodes)?,
                )?;
                Ok(flown.iter().map(|e| e.pdp_error).collect())
            };
            if let Ok(mut done) = read_json::<UserClimb>(&file) {
                if done.target_flown.is_empty() {
                    // A run flown before the target was flown beside it.
                    done.target_flown = target(done.run.curve.len())?;
                    write_json(&file, &done)?;
                }
                per_user.push(done);
                continue;
            }
            let work = request.out.join("work").join(cell.path());
            let flown = auc::run(
                &config,
                (domain, user, false),
                (calibration.tolerance, request.after),
                &budgets,
                (&work, &request.policies),
                &mut |_| {},
            )?;
            let table: Option<CellRecord> = read_json(&cell.file(from)).ok();
            let climb = climb_of(
                (user, &flown.curve),
                calibration.tolerance,
                table.as_ref().map(|t| &t.run),
                domain.is_swarm().then_some(flown.collisions),
                target(flown.curve.len())?,
            );
            let climb = UserClimb {
                shield: flown.shielded_steps.map(|acted| ShieldCount {
                    acted,
                    steps: flown.steps,
                }),
                ..climb
            };
            std::fs::create_dir_all(file.parent().unwrap_or(&request.out))?;
            write_json(&file, &climb)?;
            std::fs::remove_dir_all(&work).ok();
            writeln!(
                log,
                "{} {domain} user {user}: reached {}, climb after {}",
                request.method.name(),
                climb
                    .run
                    .feedback
                    .map_or("no".into(), |f| format!("at {f}")),
                climb.climb.map_or("–".into(), |c| format!("{c:.4}")),
            )?;
            per_user.push(climb);
        }
        summary.domains.insert(
            domain.name().into(),
            domain_climb(calibration.tolerance, band, per_user),
        );
    }
    write_json(&request.out.join("stays-down.json"), &summary)?;
    let markdown = markdown(&summary);
    std::fs::write(request.out.join("stays-down.md"), &markdown)?;
    write!(log, "{markdown}")?;
    Ok(())
}

/// User `user`'s climb, from the evaluations of its run flown on (`curve`) and its table's
/// cell (`table`).
pub fn climb_of(
    (user, curve): (u64, &[Evaluation]),
    tolerance: f64,
    table: Option<&UserRun>,
    collisions: Option<u64>,
    target_flown: Vec<f64>,
) -> UserClimb {
    let run = UserRun::of(user, curve, tolerance);
    let at = reached_at(curve, tolerance);
    let after = at.map_or(&[][..], |i| &curve[i + 1..]);
    UserClimb {
        reached_error: at.map(|i| curve[i].error),
        max_after: after.iter().map(|e| e.error).reduce(f64::max),
        climb: climb_after_reached(curve, tolerance),
        evaluations_after: after.len(),
        same_as_table: table.map(|t| run.curve.starts_with(&t.curve)),
        collisions,
        target_flown,
        shield: None,
        run,
    }
}

/// A domain's summary over its users' climbs, `band` the user's "keep" band.
pub fn domain_climb(tolerance: f64, band: f64, per_user: Vec<UserClimb>) -> DomainClimb {
    let climbs: Vec<f64> = per_user.iter().filter_map(|u| u.climb).collect();
    // The evaluations past each user's reached rule's third above τ_d: the run's, and the target
    // flown over the same episodes.
    let (mut above_run, mut above_target, mut target_down) = (0, 0, 0);
    for u in &per_user {
        let Some(at) = reached_at(&u.run.evaluations(), tolerance) else {
            continue;
        };
        if let Some(climb) = climb_from(&u.target_flown, at) {
            target_down += usize::from(climb <= band);
        }
        let past = at + CONSECUTIVE;
        above_run += u
            .run
            .curve
            .iter()
            .skip(past)
            .filter(|e| e.1 > tolerance)
            .count();
        above_target += u
            .target_flown
            .iter()
            .skip(past)
            .filter(|&&e| e > tolerance)
            .count();
    }
    DomainClimb {
        tolerance,
        users: per_user.len(),
        reached: per_user.iter().filter(|u| u.run.feedback.is_some()).count(),
        stayed_down: climbs.iter().filter(|&&c| c <= band).count(),
        target_stayed_down: target_down,
        above_tolerance_after: above_run,
        target_above_tolerance_after: above_target,
        mean_climb: (!climbs.is_empty()).then(|| climbs.iter().sum::<f64>() / climbs.len() as f64),
        max_climb: climbs.iter().copied().reduce(f64::max),
        // Only where every user's runs were counted.
        shield: per_user
            .iter()
            .map(|u| u.shield)
            .collect::<Option<Vec<_>>>()
            .and_then(|counts| {
                counts.into_iter().reduce(|a, b| ShieldCount {
                    acted: a.acted + b.acted,
                    steps: a.steps + b.steps,
                })
            }),
        per_user,
    }
}

/// `stays-down.md`: a row per domain.
pub fn markdown(summary: &Summary) -> String {
    let mut text = format!(
        "{} flown {} episodes past the reached rule's third evaluation (from `{}`); a climb is \
         the largest later error less the error where it reached τ_d, in units of each PDP's \
         range; it stays down within the user's band ({}). Beside it, the user's target flown \
         exactly over the same episodes (an oracle learner): whether it stays down by the same \
         measure from the run's reached point, and how many evaluations past the third lie \
         above τ_d, the run's and the target's.\n\n\
         | domain | τ_d | users | reached | stayed down: run / target flown | evaluations past the third above τ_d: run / target flown | mean climb | largest climb | climb per user |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        summary.method, summary.after, summary.from, summary.band
    );
    let number = |x: Option<f64>| x.map_or("–".to_string(), |x| format!("{x:.3}"));
    for (domain, d) in &summary.domains {
        let per_user: Vec<String> = d.per_user.iter().map(|u| number(u.climb)).collect();
        text.push_str(&format!(
            "| {domain} | {:.3} | {} | {} | {} / {} | {} / {} | {} | {} | {} |\n",
            d.tolerance,
            d.users,
            d.reached,
            d.stayed_down,
            d.target_stayed_down,
            d.above_tolerance_after,
            d.target_above_tolerance_after,
            number(d.mean_climb),
            number(d.max_climb),
            per_user.join(", ")
        ));
    }
    for (domain, d) in &summary.domains {
        let Some(all) = d.shield else { continue };
        let per_user: Vec<String> = d
            .per_user
            .iter()
            .filter_map(|u| u.shield)
            .map(|c| format!("{:.1} %", percent(c)))
            .collect();
        text.push_str(&format!(
            "\n{domain}, behind the shield: it acted on {} of the runs' {} control steps \
             ({:.1} %; per user {}).\n",
            all.acted,
            all.steps,
            percent(all),
            per_user.join(", ")
        ));
    }
    text
}

/// The share of steps the shield acted on, in percent.
fn percent(count: ShieldCount) -> f64 {
    100.0 * count.acted as f64 / count.steps.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn evaluations(curve: &[(u64, f64)]) -> Vec<Evaluation> {
        curve
            .iter()
            .map(|&(feedback, error)| Evaluation { feedback, error })
            .collect()
    }

    #[test]
    fn a_climb_within_the_band_stays_down_and_one_beyond_it_does_not() {
        // The table's cell stopped at the third of three within τ = 0.1; flown on, one user's
        // error climbs 0.02 (within a 0.03 band), the other's 0.06.
        let table = UserRun::of(
            1,
            &evaluations(&[(0, 0.3), (10, 0.08), (20, 0.09), (30, 0.07)]),
            0.1,
        );
        let calm = climb_of(
            (
                1,
                &evaluations(&[(0, 0.3), (10, 0.08), (20, 0.09), (30, 0.07), (40, 0.1)]),
            ),
            0.1,
            Some(&table),
            Some(0),
            vec![0.05, 0.06, 0.05, 0.06, 0.08],
        );
        assert_eq!(calm.same_as_table, Some(true));
        assert_eq!(calm.evaluations_after, 3);
        assert!((calm.climb.unwrap() - 0.02).abs() < 1e-12);
        let climbing = climb_of(
            (
                2,
                &evaluations(&[(0, 0.3), (10, 0.08), (20, 0.09), (30, 0.07), (40, 0.14)]),
            ),
            0.1,
            None,
            None,
            // The target flown stumbles on the last episode too.
            vec![0.05, 0.06, 0.07, 0.06, 0.13],
        );
        // A run that never reached: no climb, not counted as staying down.
        let never = climb_of(
            (3, &evaluations(&[(0, 0.3), (10, 0.2)])),
            0.1,
            None,
            None,
            vec![0.05, 0.05],
        );
        assert_eq!(never.climb, None);
        // Without a count on every user, no domain count.
        let partial = domain_climb(0.1, 0.03, vec![calm.clone(), climbing.clone()]);
        assert_eq!(partial.shield, None);
        let counted = |u: &UserClimb, acted, steps| UserClimb {
            shield: Some(ShieldCount { acted, steps }),
            ..u.clone()
        };
        let (calm, climbing, never) = (
            counted(&calm, 5, 100),
            counted(&climbing, 15, 100),
            counted(&never, 0, 50),
        );
        let d = domain_climb(0.1, 0.03, vec![calm, climbing, never]);
        assert_eq!(
            d.shield,
            Some(ShieldCount {
                acted: 20,
                steps: 250
            })
        );
        let text = markdown(&Summary {
            from: "f".into(),
            method: "AUC".into(),
            after: 1,
            band: 0.03,
            domains: BTreeMap::from([("drone-swarm".into(), d.clone())]),
        });
        assert!(
            text.contains(
                "acted on 20 of the runs' 250 control steps (8.0 %; per user 5.0 %, 15.0 %, 0.0 %)"
            ),
            "{text}"
        );
        assert_eq!((d.users, d.reached, d.stayed_down), (3, 2, 1));
        // The target flown from the reached point: the calm user's climbs 0.02, the climbing
        // one's 0.07 (its stumble on the last episode).
        assert_eq!(d.target_stayed_down, 1);
        // Past the reached rule's third evaluation, one above τ each way: the climbing run's
        // last, and the target flown over that episode.
        assert_eq!(
            (d.above_tolerance_after, d.target_above_tolerance_after),
            (1, 1)
        );
        assert!((d.max_climb.unwrap() - 0.06).abs() < 1e-12);
        assert!((d.mean_climb.unwrap() - 0.04).abs() < 1e-12);
        // A different run up to the table's stop is reported as such.
        let other = climb_of(
            (
                1,
                &evaluations(&[(0, 0.3), (10, 0.05), (20, 0.09), (30, 0.07)]),
            ),
            0.1,
            Some(&table),
            None,
            Vec::new(),
        );
        assert_eq!(other.same_as_table, Some(false));
    }
}
