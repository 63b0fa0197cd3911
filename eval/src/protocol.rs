//! The evaluation protocol of Tables 5.1 and 5.2 (the evaluation issue), applied to every method
//! alike: the tolerance a domain's runs must reach, the rule by which a run has reached it, the
//! weight of the biased teacher's PDP term, and a cell's figures over its users.
//!
//! * **Tolerance**: `τ_d = max(0.05, 1.5 × floor_d)`, `floor_d` the median over the users of the
//!   error tracking alone reaches (the controller handed the user's target as its reference).
//! * **Reached**: at the first of three consecutive evaluations within `τ_d` (error ≤ `τ_d`);
//!   the count is the feedback used up to that first one. A single dip does not count. A run
//!   that never does reports its best error and where it got it, never a number of feedback.
//! * **Weight**: `w_d = max(|r̄_task|, r̄_task − r̄_target) / (D · τ_d²)`, so that an RMS PDP
//!   error of `τ_d` costs as much per step as the initial behaviour's task reward, or as much as
//!   following the user's target costs in task reward where that is more: the biased return is
//!   then best near the user's target, not where the task reward alone is.

use serde::{Deserialize, Serialize};

/// The smallest tolerance, whatever tracking alone reaches.
pub const MIN_TOLERANCE: f64 = 0.05;
/// The tolerance over tracking's floor.
pub const FLOOR_FACTOR: f64 = 1.5;
/// Consecutive evaluations within the tolerance that make a run's target reached.
pub const CONSECUTIVE: usize = 3;

/// `τ_d` for the floor `floor` (the median of [`median`] over the users).
pub fn tolerance(floor: f64) -> f64 {
    MIN_TOLERANCE.max(FLOOR_FACTOR * floor)
}

/// The median of `values` (the mean of the middle two for an even count); `None` for none or a
/// value that is not a number.
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    Some(if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    })
}

/// The biased teacher's weight `w_d = max(|r̄_task|, r̄_task − r̄_target) / (D · τ_d²)` for the
/// mean per-step task reward `initial` of the initial behaviour and `target` of the users'
/// targets followed (their median), `pdps` PDPs and the tolerance `tolerance`.
///
/// The mean alone is not enough where the task reward's spread over behaviours dwarfs it:
/// on the swarm the defaults earn −0.10 a step and the users' targets followed −0.4 to −2.1
/// (closer flying, clearance shortfalls), so a weight from the mean made the defaults' error
/// cheaper than following the target, and SAC on `r_user` moved away from it.
pub fn bias_weight(initial: f64, target: f64, pdps: usize, tolerance: f64) -> f64 {
    initial.abs().max(initial - target) / (pdps.max(1) as f64 * tolerance * tolerance)
}

/// One evaluation of a run: the feedback used so far (AUC's samples, a baseline's queries) and
/// the PDP error of the evaluation episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Feedback used before this evaluation.
    pub feedback: u64,
    /// The PDP error (RMS, in units of each PDP's range).
    pub error: f64,
}

/// What a run's evaluations say about its target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Reached with this much feedback (at the first of [`CONSECUTIVE`] evaluations within the
    /// tolerance).
    Reached {
        /// Feedback used up to the first of them.
        feedback: u64,
    },
    /// Not reached within the run's budgets: its best error and the feedback it had used then.
    OverBudget {
        /// The lowest error of any evaluation.
        best_error: f64,
        /// The feedback used at the first evaluation with that error.
        at_feedback: u64,
    },
}

/// The outcome of a run whose evaluations, in order, are `curve`, against tolerance `tolerance`.
/// An empty curve, or one whose errors are all NaN, is over budget with a NaN best error.
pub fn outcome(curve: &[Evaluation], tolerance: f64) -> Outcome {
    if let Some(start) = reached_at(curve, tolerance) {
        return Outcome::Reached {
            feedback: curve[start].feedback,
        };
    }
    let best =
        curve
            .iter()
            .filter(|e| !e.error.is_nan())
            .fold(None, |best: Option<&Evaluation>, e| match best {
                Some(b) if b.error <= e.error => Some(b),
                _ => Some(e),
            });
    match best {
        Some(b) => Outcome::OverBudget {
            best_error: b.error,
            at_feedback: b.feedback,
        },
        None => Outcome::OverBudget {
            best_error: f64::NAN,
            at_feedback: 0,
        },
    }
}

/// Where a run whose evaluations are `curve` reached its target: the index of the first of
/// [`CONSECUTIVE`] evaluations running within `tolerance`; `None` where it did not.
pub fn reached_at(curve: &[Evaluation], tolerance: f64) -> Option<usize> {
    let within = |e: &Evaluation| e.error <= tolerance;
    curve
        .windows(CONSECUTIVE)
        .position(|w| w.iter().all(within))
}

/// How far a run's error climbed back once it had reached the target: the largest error of any
/// evaluation after the reached one (the first of [`CONSECUTIVE`] within `tolerance`) less the
/// error at the reached one, 0 where none lies above it; `None` where the run did not reach the
/// target or has no evaluation after the reached one. "Stays down" is a climb within the
/// user's "keep" band.
pub fn climb_after_reached(curve: &[Evaluation], tolerance: f64) -> Option<f64> {
    let start = reached_at(curve, tolerance)?;
    let errors: Vec<f64> = curve.iter().map(|e| e.error).collect();
    climb_from(&errors, start)
}

/// The climb of `errors` after index `start` ([`climb_after_reached`]'s rule from a reached
/// point found elsewhere, e.g. another series flown over the same episodes): the largest later
/// error less the error at `start`, 0 where none lies above it; `None` where `start` is past
/// the end or nothing follows it.
pub fn climb_from(errors: &[f64], start: usize) -> Option<f64> {
    let (&at, later) = errors.get(start..)?.split_first()?;
    later
        .iter()
        .copied()
        .reduce(f64::max)
        .map(|top| (top - at).max(0.0))
}

/// One user's run in a table cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UserRun {
    /// The simulated user's seed.
    pub user: u64,
    /// The feedback that reached the target; `None` over budget.
    pub feedback: Option<u64>,
    /// The error of the initial behaviour.
    pub initial_error: f64,
    /// The lowest error of any evaluation.
    pub best_error: f64,
    /// Every evaluation: `[feedback, error]`.
    pub curve: Vec<(u64, f64)>,
}

impl UserRun {
    /// User `user`'s run from its evaluations `curve` (the first: the initial behaviour's).
    pub fn of(user: u64, curve: &[Evaluation], tolerance: f64) -> Self {
        let (feedback, best_error) = match outcome(curve, tolerance) {
            Outcome::Reached { feedback } => (
                Some(feedback),
                curve.iter().map(|e| e.error).fold(f64::INFINITY, f64::min),
            ),
            Outcome::OverBudget { best_error, .. } => (None, best_error),
        };
        Self {
            user,
            feedback,
            initial_error: curve.first().map_or(f64::NAN, |e| e.error),
            best_error,
            curve: curve.iter().map(|e| (e.feedback, e.error)).collect(),
        }
    }

    /// Its evaluations, as [`UserRun::of`] was given them.
    pub fn evaluations(&self) -> Vec<Evaluation> {
        self.curve
            .iter()
            .map(|&(feedback, error)| Evaluation { feedback, error })
            .collect()
    }
}

/// A cell of a table: one method on one domain, over its users.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// The mean feedback over the users that reached the target; `None` where none did.
    pub mean: Option<f64>,
    /// Users that did not reach it within the budgets.
    pub over_budget: usize,
    /// Each user's run.
    pub per_user: Vec<UserRun>,
    /// Users whose run has not finished yet (an evaluation under way); absent when none.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub pending: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Cell {
    /// The cell of these users' runs.
    pub fn of(per_user: Vec<UserRun>) -> Self {
        let reached: Vec<f64> = per_user
            .iter()
            .filter_map(|u| u.feedback.map(|f| f as f64))
            .collect();
        Self {
            mean: (!reached.is_empty()).then(|| reached.iter().sum::<f64>() / reached.len() as f64),
            over_budget: per_user.len() - reached.len(),
            per_user,
            pending: 0,
        }
    }

    /// The cell with `pending` users still to run.
    pub fn pending(self, pending: usize) -> Self {
        Self { pending, ..self }
    }

    /// The cell as a table shows it: the mean, `"> F"` (the largest feedback any run used) when
    /// no user reached the target, with `(n over)` where only some did.
    pub fn shown(&self) -> String {
        let used = self
            .per_user
            .iter()
            .filter_map(|u| u.curve.last().map(|c| c.0))
            .max()
            .unwrap_or(0);
        let shown = match (self.mean, self.over_budget) {
            (Some(mean), 0) => format!("{mean:.1}"),
            (Some(mean), n) => format!("{mean:.1} ({n} over)"),
            (None, _) => format!("> {used}"),
        };
        match self.pending {
            0 => shown,
            n => format!(
                "{shown} [{} of {} users]",
                self.per_user.len(),
                self.per_user.len() + n
            ),
        }
    }
}

/// The share of the user's target inside a prediction's 95 % band (mean ± 1.96 σ), over every
/// PDP at the knots `times` from `judged_from` on: the target `lead` seconds later (linearly
/// between its knots; knots whose later moment is past the last are left out), as a reference
/// learned from answers given `lead` after what they judge leads the target by that much.
/// `None` where no knot is judged, or the rows do not match.
pub fn band_coverage(
    times: &[f64],
    (mean, var): (&[Vec<f64>], &[Vec<f64>]),
    target: &[Vec<f64>],
    (judged_from, lead): (f64, f64),
) -> Option<f64> {
    let n = times.len();
    if mean.len() != n || var.len() != n || target.len() != n || n == 0 {
        return None;
    }
    let last = times[n - 1];
    let target_at = |t: f64| -> Vec<f64> {
        let b = times.partition_point(|&x| x < t).clamp(1, n - 1);
        let a = b - 1;
        let span = times[b] - times[a];
        let w = if span > 0.0 {
            ((t - times[a]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        target[a]
            .iter()
            .zip(&target[b])
            .map(|(x, y)| x + w * (y - x))
            .collect()
    };
    let (mut inside, mut total) = (0usize, 0usize);
    for (k, &t) in times.iter().enumerate() {
        if t < judged_from || t + lead > last + 1e-9 {
            continue;
        }
        let wanted = if n == 1 {
            target[0].clone()
        } else {
            target_at(t + lead)
        };
        for ((m, v), g) in mean[k].iter().zip(&var[k]).zip(&wanted) {
            total += 1;
            inside += usize::from((m - g).abs() <= 1.96 * v.max(0.0).sqrt());
        }
    }
    (total > 0).then(|| inside as f64 / total as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(points: &[(u64, f64)]) -> Vec<Evaluation> {
        points
            .iter()
            .map(|&(feedback, error)| Evaluation { feedback, error })
            .collect()
    }

    #[test]
    fn the_tolerance_is_one_and_a_half_floors_and_never_under_five_hundredths() {
        assert_eq!(tolerance(0.01), 0.05);
        assert!((tolerance(0.1) - 0.15).abs() < 1e-12);
        assert_eq!(median(&[0.3, 0.1, 0.2]), Some(0.2));
        assert_eq!(median(&[0.4, 0.1, 0.2, 0.3]), Some(0.25));
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[0.1, f64::NAN]), None);
    }

    #[test]
    fn the_climb_after_reaching_is_measured_from_the_reached_evaluation() {
        let tau = 0.1;
        // Reached at the second evaluation (0.08); later errors peak at 0.13: a climb of 0.05,
        // though the run went back under the tolerance after it.
        let c = curve(&[
            (0, 0.3),
            (10, 0.08),
            (20, 0.09),
            (30, 0.07),
            (40, 0.13),
            (50, 0.06),
        ]);
        assert_eq!(reached_at(&c, tau), Some(1));
        let climb = climb_after_reached(&c, tau).unwrap();
        assert!((climb - 0.05).abs() < 1e-12, "{climb}");
        // Only lower errors after it: no climb.
        let c = curve(&[(0, 0.3), (10, 0.09), (20, 0.08), (30, 0.07)]);
        assert_eq!(climb_after_reached(&c, tau), Some(0.0));
        // Not reached (a pair within, then out; a single evaluation): none.
        let c = curve(&[(0, 0.3), (10, 0.09), (20, 0.08), (30, 0.2)]);
        assert_eq!(reached_at(&c, tau), None);
        assert_eq!(climb_after_reached(&c, tau), None);
        assert_eq!(climb_after_reached(&curve(&[(0, 0.01)]), tau), None);
        // From a reached point found elsewhere: the same rule, nothing after it or past the end
        // none.
        assert!((climb_from(&[0.3, 0.08, 0.09, 0.13], 1).unwrap() - 0.05).abs() < 1e-12);
        assert_eq!(climb_from(&[0.3, 0.08], 1), None);
        assert_eq!(climb_from(&[0.3], 4), None);
    }

    #[test]
    fn a_target_is_reached_at_the_first_of_three_evaluations_within_the_tolerance() {
        let tau = 0.1;
        // Just inside three times in a row, from the second evaluation on: reached there.
        let c = curve(&[(0, 0.3), (10, 0.1), (20, 0.099), (30, 0.1), (40, 0.2)]);
        assert_eq!(outcome(&c, tau), Outcome::Reached { feedback: 10 });
        // A single dip (and a pair) does not count.
        let c = curve(&[
            (0, 0.3),
            (10, 0.05),
            (20, 0.2),
            (30, 0.09),
            (40, 0.08),
            (50, 0.3),
        ]);
        assert_eq!(
            outcome(&c, tau),
            Outcome::OverBudget {
                best_error: 0.05,
                at_feedback: 10
            }
        );
        // Just outside every time: over budget, the best error where first seen.
        let c = curve(&[(0, 0.3), (10, 0.1001), (20, 0.1001), (30, 0.1001)]);
        assert_eq!(
            outcome(&c, tau),
            Outcome::OverBudget {
                best_error: 0.1001,
                at_feedback: 10
            }
        );
        // Within from the start (the initial behaviour is, then, no test of the method).
        let c = curve(&[(0, 0.01), (5, 0.01), (9, 0.01)]);
        assert_eq!(outcome(&c, tau), Outcome::Reached { feedback: 0 });
        assert!(matches!(
            outcome(&[], tau),
            Outcome::OverBudget { at_feedback: 0, best_error } if best_error.is_nan()
        ));
    }

    #[test]
    fn a_cell_averages_the_users_that_reached_and_counts_the_others() {
        let tau = 0.1;
        let reached = UserRun::of(
            1,
            &curve(&[(0, 0.4), (8, 0.05), (9, 0.05), (12, 0.06)]),
            tau,
        );
        assert_eq!((reached.feedback, reached.initial_error), (Some(8), 0.4));
        assert_eq!(reached.best_error, 0.05);
        let other = UserRun::of(
            2,
            &curve(&[(0, 0.4), (20, 0.05), (30, 0.05), (40, 0.05)]),
            tau,
        );
        let missed = UserRun::of(3, &curve(&[(0, 0.4), (50, 0.2), (90, 0.3)]), tau);
        assert_eq!((missed.feedback, missed.best_error), (None, 0.2));
        let cell = Cell::of(vec![reached.clone(), other, missed.clone()]);
        assert_eq!((cell.mean, cell.over_budget), (Some(14.0), 1));
        assert_eq!(cell.shown(), "14.0 (1 over)");
        let none = Cell::of(vec![missed]);
        assert_eq!((none.mean, none.over_budget), (None, 1));
        assert_eq!(none.shown(), "> 90");
        assert_eq!(Cell::of(vec![reached]).shown(), "8.0");
    }

    #[test]
    fn the_bias_weight_makes_an_error_of_the_tolerance_cost_the_task_reward() {
        let (reward, pdps, tau) = (-0.8, 4, 0.1);
        // The target followed earns as much or more: the task reward's size sets the weight.
        let w = bias_weight(reward, reward, pdps, tau);
        // D PDPs each off by τ (in range units): w Σ (τ)² = |r̄|.
        let cost = w * (pdps as f64) * tau * tau;
        assert!((cost - 0.8).abs() < 1e-12);
        assert_eq!(
            bias_weight(0.8, 0.8, pdps, tau),
            w,
            "the sign of the task reward does not matter"
        );
        assert_eq!(bias_weight(reward, 3.0, pdps, tau), w);
    }

    #[test]
    fn where_following_the_target_costs_more_than_the_task_reward_that_cost_sets_the_weight() {
        // The swarm's figures: −0.10 a step at the defaults, −1.3 following the target.
        let (pdps, tau) = (4, 0.05);
        let w = bias_weight(-0.1, -1.3, pdps, tau);
        let cost = w * (pdps as f64) * tau * tau;
        assert!((cost - 1.2).abs() < 1e-12, "{cost}");
        // The defaults' error (0.087 RMS) then costs more than following the target does.
        let defaults = w * (pdps as f64) * 0.087 * 0.087;
        assert!(-0.1 - defaults < -1.3, "{defaults}");
    }

    #[test]
    fn the_band_covers_the_target_where_it_lies_within_1_96_sigma_of_the_mean_from_the_judged_part_on()
     {
        let times = [0.0, 1.0, 2.0, 3.0];
        let mean = vec![vec![0.0]; 4];
        let var = vec![vec![1.0]; 4];
        // Inside at 1 and 2 (|1.9| ≤ 1.96), outside at 3; 0 is before the judged part.
        let target = vec![vec![9.0], vec![1.9], vec![-1.9], vec![2.0]];
        let c = band_coverage(&times, (&mean, &var), &target, (0.5, 0.0)).unwrap();
        assert!((c - 2.0 / 3.0).abs() < 1e-12, "{c}");
        // With a lead of 1 s the band at 1 and 2 is held against the target at 2 and 3; the
        // knot at 3 has no later target and is left out.
        let c = band_coverage(&times, (&mean, &var), &target, (0.5, 1.0)).unwrap();
        assert!((c - 0.5).abs() < 1e-12, "{c}");
        // Halfway between knots the target is interpolated: 0.5 s after 1.0 lies at 0.0.
        let c = band_coverage(&times, (&mean, &var), &target, (0.5, 0.5)).unwrap();
        assert!((c - 1.0).abs() < 1e-12, "{c}");
        assert_eq!(
            band_coverage(&times, (&mean, &var), &target[..3], (0.0, 0.0)),
            None
        );
        assert_eq!(
            band_coverage(&times, (&mean, &var), &target, (9.0, 0.0)),
            None
        );
    }
}
