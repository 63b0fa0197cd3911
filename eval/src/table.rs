//! A table of the evaluation (Table 5.1 or 5.2) as files: its JSON (every figure, nothing that
//! depends on the wall clock), its Markdown beside the thesis's figures, its CSV.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::protocol::Cell;

/// One table, as `table-5-<n>.json` holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableFile {
    /// `"5.1"` or `"5.2"`.
    pub table: String,
    /// What the table shows, its protocol and where it differs from the thesis's.
    pub caption: String,
    /// The budget's name.
    pub budget: String,
    /// The first candidate user's seed.
    pub seed: u64,
    /// The rows, in order.
    pub methods: Vec<String>,
    /// The columns, in order.
    pub domains: Vec<String>,
    /// `τ_d` per domain.
    pub tolerance: BTreeMap<String, f64>,
    /// `floor_d` per domain.
    pub floor: BTreeMap<String, f64>,
    /// The biased teacher's `w_d` per domain (where a baseline ran).
    pub weight: BTreeMap<String, f64>,
    /// The users per domain.
    pub users: BTreeMap<String, Vec<u64>>,
    /// Candidate users replaced per domain (already within the tolerance).
    pub replaced: BTreeMap<String, usize>,
    /// `cells[method][domain]`.
    pub cells: BTreeMap<String, BTreeMap<String, Cell>>,
}

/// The thesis's figures: `[method][domain]`.
pub type Thesis = BTreeMap<&'static str, BTreeMap<&'static str, f64>>;

impl TableFile {
    /// The Markdown: the caption, then one row per method, each cell ours and the thesis's,
    /// then the tolerances, floors and weights.
    pub fn markdown(&self, thesis: &Thesis) -> String {
        let mut out = format!("# Table {}\n\n{}\n\n", self.table, self.caption);
        out += "| method |";
        for d in &self.domains {
            out += &format!(" {d} | thesis |");
        }
        out += "\n|---|";
        out += &"---|---|".repeat(self.domains.len());
        out += "\n";
        for m in &self.methods {
            out += &format!("| {m} |");
            for d in &self.domains {
                let ours = self
                    .cells
                    .get(m)
                    .and_then(|c| c.get(d))
                    .map_or_else(|| "–".to_string(), Cell::shown);
                let theirs = thesis
                    .get(m.as_str())
                    .and_then(|c| c.get(d.as_str()))
                    .map_or_else(|| "–".to_string(), |v| format!("{v}"));
                out += &format!(" {ours} | {theirs} |");
            }
            out += "\n";
        }
        out +=
            "\n| domain | floor | tolerance τ | biased teacher's weight w | users | replaced |\n";
        out += "|---|---|---|---|---|---|\n";
        for d in &self.domains {
            let num = |m: &BTreeMap<String, f64>| {
                m.get(d).map_or_else(|| "–".into(), |v| format!("{v:.4}"))
            };
            let users = self.users.get(d).map_or_else(String::new, |u| {
                u.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
            });
            out += &format!(
                "| {d} | {} | {} | {} | {users} | {} |\n",
                num(&self.floor),
                num(&self.tolerance),
                num(&self.weight),
                self.replaced.get(d).copied().unwrap_or(0)
            );
        }
        out
    }

    /// The CSV: `method,domain,mean,over_budget,users,shown,thesis`.
    pub fn csv(&self, thesis: &Thesis) -> String {
        let mut out = String::from("method,domain,mean,over_budget,users,shown,thesis\n");
        for m in &self.methods {
            for d in &self.domains {
                let Some(cell) = self.cells.get(m).and_then(|c| c.get(d)) else {
                    continue;
                };
                let theirs = thesis
                    .get(m.as_str())
                    .and_then(|c| c.get(d.as_str()))
                    .map_or_else(String::new, |v| format!("{v}"));
                out += &format!(
                    "{m},{d},{},{},{},{},{theirs}\n",
                    cell.mean.map_or_else(String::new, |v| format!("{v}")),
                    cell.over_budget,
                    cell.per_user.len(),
                    cell.shown()
                );
            }
        }
        out
    }
}

/// The mean error over users against feedback: on the union of the users' evaluation points,
/// each user's error the one of its latest evaluation at or before that feedback (a user not yet
/// evaluated there counts from its first); `(feedback, mean, min, max)`.
pub fn mean_curve(cell: &Cell) -> Vec<(f64, f64, f64, f64)> {
    let mut xs: Vec<u64> = cell
        .per_user
        .iter()
        .flat_map(|u| u.curve.iter().map(|c| c.0))
        .collect();
    xs.sort_unstable();
    xs.dedup();
    xs.iter()
        .filter_map(|&x| {
            let errors: Vec<f64> = cell
                .per_user
                .iter()
                .filter_map(|u| {
                    u.curve
                        .iter()
                        .rev()
                        .find(|c| c.0 <= x)
                        .or(u.curve.first())
                        .map(|c| c.1)
                })
                .collect();
            (!errors.is_empty()).then(|| {
                let mean = errors.iter().sum::<f64>() / errors.len() as f64;
                let min = errors.iter().copied().fold(f64::INFINITY, f64::min);
                let max = errors.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                (x as f64, mean, min, max)
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Evaluation, UserRun};

    fn run(user: u64, curve: &[(u64, f64)]) -> UserRun {
        let curve: Vec<Evaluation> = curve
            .iter()
            .map(|&(feedback, error)| Evaluation { feedback, error })
            .collect();
        UserRun::of(user, &curve, 0.05)
    }

    #[test]
    fn the_mean_curve_holds_each_users_latest_error_at_every_point_of_any_of_them() {
        let cell = Cell::of(vec![
            run(1, &[(0, 0.10), (10, 0.04), (20, 0.03), (30, 0.02)]),
            run(2, &[(0, 0.20), (15, 0.10)]),
        ]);
        let curve = mean_curve(&cell);
        let xs: Vec<f64> = curve.iter().map(|c| c.0).collect();
        assert_eq!(xs, vec![0.0, 10.0, 15.0, 20.0, 30.0]);
        // At 10: user 1 at 0.04, user 2 still at its first 0.20.
        let at10 = curve[1];
        assert!(
            (at10.1 - 0.12).abs() < 1e-12 && at10.2 == 0.04 && at10.3 == 0.20,
            "{at10:?}"
        );
        // At 30: 0.02 and user 2's last, 0.10.
        let last = curve[4];
        assert!((last.1 - 0.06).abs() < 1e-12, "{last:?}");
    }

    #[test]
    fn the_markdown_and_csv_show_ours_beside_the_thesis_with_over_budget_and_pending_users() {
        let reached = Cell::of(vec![run(1, &[(0, 0.1), (5, 0.04), (9, 0.03), (12, 0.02)])]);
        let over = Cell::of(vec![run(1, &[(0, 0.1), (20, 0.09)])]).pending(2);
        let file = TableFile {
            table: "5.1".into(),
            caption: "A caption.".into(),
            budget: "quick".into(),
            seed: 0,
            methods: vec!["AUC".into(), "PEBBLE".into()],
            domains: vec!["drone-swarm".into()],
            tolerance: [("drone-swarm".to_string(), 0.05)].into(),
            floor: [("drone-swarm".to_string(), 0.02)].into(),
            weight: BTreeMap::new(),
            users: [("drone-swarm".to_string(), vec![1, 2, 3])].into(),
            replaced: [("drone-swarm".to_string(), 1)].into(),
            cells: [
                (
                    "AUC".to_string(),
                    [("drone-swarm".to_string(), reached)].into(),
                ),
                (
                    "PEBBLE".to_string(),
                    [("drone-swarm".to_string(), over)].into(),
                ),
            ]
            .into(),
        };
        let thesis: Thesis = [("AUC", [("drone-swarm", 180.9)].into())].into();
        let md = file.markdown(&thesis);
        assert!(md.contains("| AUC | 5.0 | 180.9 |"), "{md}");
        assert!(md.contains("| PEBBLE | > 20 [1 of 3 users] | – |"), "{md}");
        assert!(
            md.contains("| drone-swarm | 0.0200 | 0.0500 | – | 1, 2, 3 | 1 |"),
            "{md}"
        );
        let csv = file.csv(&thesis);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3, "{csv}");
        assert_eq!(lines[1], "AUC,drone-swarm,5,0,1,5.0,180.9");
        assert!(lines[2].starts_with("PEBBLE,drone-swarm,,1,1,"), "{csv}");
    }
}
