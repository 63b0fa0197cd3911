//! Query selection (B-Pref's `feed_type` 0–2): which of the candidate pairs the teacher is
//! asked about — random ones, or those the ensemble's members disagree on most.

use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use super::RewardModel;
use crate::BaselineError;

/// How queries are picked from the candidates (B-Pref's `feed_type` 0–2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Selection {
    /// Random pairs.
    Uniform,
    /// The pairs whose preference probability the members disagree on most (its standard
    /// deviation over members).
    Disagreement,
    /// The pairs with the largest mean entropy of the preference over members.
    Entropy,
}

impl RewardModel {
    /// Each member's `P(first ≻ second)` for each candidate pair (segments as `[H, d]`).
    ///
    /// # Errors
    /// [`BaselineError::Mismatch`] or [`BaselineError::NotFinite`] for malformed segments.
    pub fn preference_probabilities(
        &self,
        pairs: &[(Vec<f32>, Vec<f32>)],
    ) -> Result<Vec<Vec<f64>>, BaselineError> {
        let mut out = vec![Vec::with_capacity(pairs.len()); self.members.len()];
        for (k, (a, b)) in pairs.iter().enumerate() {
            if a.len() != b.len() {
                return Err(BaselineError::mismatch(
                    format!("candidate pair {k}: the second segment's features"),
                    a.len(),
                    b.len(),
                ));
            }
            let ra = self.member_rewards(a)?;
            let rb = self.member_rewards(b)?;
            for (m, (ra, rb)) in ra.iter().zip(&rb).enumerate() {
                let sa: f64 = ra.iter().map(|&v| f64::from(v)).sum();
                let sb: f64 = rb.iter().map(|&v| f64::from(v)).sum();
                out[m].push(1.0 / (1.0 + (sb - sa).exp()));
            }
        }
        Ok(out)
    }

    /// Picks `count` of the candidate pairs by `selection` (indices, best first for the
    /// informed schemes).
    ///
    /// # Errors
    /// [`BaselineError::Mismatch`] or [`BaselineError::NotFinite`] for malformed segments.
    pub fn select(
        &mut self,
        selection: Selection,
        candidates: &[(Vec<f32>, Vec<f32>)],
        count: usize,
    ) -> Result<Vec<usize>, BaselineError> {
        let count = count.min(candidates.len());
        let mut order: Vec<usize> = (0..candidates.len()).collect();
        let score: Vec<f64> = match selection {
            Selection::Uniform => {
                order.shuffle(&mut self.rng);
                order.truncate(count);
                return Ok(order);
            }
            Selection::Disagreement => {
                let p = self.preference_probabilities(candidates)?;
                (0..candidates.len())
                    .map(|k| {
                        let values: Vec<f64> = p.iter().map(|m| m[k]).collect();
                        let mean = values.iter().sum::<f64>() / values.len() as f64;
                        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>()
                            / values.len() as f64)
                            .sqrt()
                    })
                    .collect()
            }
            Selection::Entropy => {
                let p = self.preference_probabilities(candidates)?;
                (0..candidates.len())
                    .map(|k| {
                        p.iter()
                            .map(|m| {
                                let (a, b) =
                                    (m[k].clamp(1e-12, 1.0), (1.0 - m[k]).clamp(1e-12, 1.0));
                                (a * a.ln() + b * b.ln()).abs()
                            })
                            .sum::<f64>()
                            / p.len() as f64
                    })
                    .collect()
            }
        };
        order.sort_by(|&a, &b| score[b].total_cmp(&score[a]).then(a.cmp(&b)));
        order.truncate(count);
        Ok(order)
    }
}
