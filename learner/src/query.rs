//! Where a user's feedback would help most: the times of largest predictive variance.

use crate::{Gplvm, LearnerError};

/// Picks up to `count` times from `grid` (s), greedily by predictive variance summed over the
/// PDPs (each in its standardised units, so PDPs of different scales weigh alike), skipping
/// times closer than `min_spacing` (s) to one already picked. Returned in the order picked.
///
/// # Errors
/// Whatever prediction reports.
pub fn select_queries(
    model: &Gplvm,
    grid: &[f64],
    count: usize,
    min_spacing: f64,
) -> Result<Vec<f64>, LearnerError> {
    let prediction = model.predict(grid)?;
    let scale = &model.standardizer().scale;
    let mut score: Vec<(f64, f64)> = grid
        .iter()
        .zip(&prediction.var)
        .map(|(&t, var)| {
            (
                t,
                var.iter().zip(scale).map(|(v, s)| v / (s * s)).sum::<f64>(),
            )
        })
        .collect();
    score.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.total_cmp(&b.0)));
    let mut picked: Vec<f64> = Vec::with_capacity(count);
    for (t, _) in score {
        if picked.len() == count {
            break;
        }
        if picked.iter().all(|p| (p - t).abs() >= min_spacing) {
            picked.push(t);
        }
    }
    Ok(picked)
}
