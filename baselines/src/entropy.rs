//! PEBBLE's unsupervised pre-training reward (`../shared/PBRL.md` §3, after `BPref
//! agent/sac.py:13-28, 159-203`): the particle estimate of state entropy, the distance of each
//! sampled observation to its k-th nearest neighbour among every observation in the replay
//! buffer (`k + 1`-th smallest distance, the first being the sample itself), divided by a
//! running standard deviation of those distances.
//!
//! **Batched, not quadratic per sample.** B-Pref forms all `B × N` distances with a broadcast.
//! Here the squared distances are `‖a‖² + ‖b‖² − 2 a·b`, one matrix product per chunk of the
//! buffer, and each row keeps its `k + 1` smallest in a small sorted array as the chunks pass:
//! `O(B·N·d)` in one `gemm` per chunk and `O(B·k)` memory beyond the chunk.
//!
//! **The running-std bug, fixed.** B-Pref's `TorchRunningMeanStd` updates the mean as
//! `mean + delta + batch_count / tot_count` (`utils.py:240`; PBRL.md §7.2); the correct update,
//! used here, is `mean + delta · batch_count / tot_count`. The variance update (parallel
//! Welford, the batch's unbiased variance, the initial count `1e-4`) is B-Pref's.

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::BaselineError;

/// Running mean and variance over batches (B-Pref's `TorchRunningMeanStd`, mean update fixed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    /// Running mean.
    pub mean: f64,
    /// Running (population) variance.
    pub var: f64,
    /// Samples seen (starts at `1e-4`).
    pub count: f64,
}

impl Default for RunningMeanStd {
    fn default() -> Self {
        Self {
            mean: 0.0,
            var: 1.0,
            count: 1e-4,
        }
    }
}

impl RunningMeanStd {
    /// Takes in a batch (the batch's variance unbiased, as `torch.var` computes it).
    pub fn update(&mut self, batch: &[f32]) {
        let n = batch.len();
        if n == 0 {
            return;
        }
        let values = batch.iter().map(|&v| f64::from(v));
        let batch_mean = values.clone().sum::<f64>() / n as f64;
        let batch_var = if n > 1 {
            values.map(|v| (v - batch_mean).powi(2)).sum::<f64>() / (n - 1) as f64
        } else {
            0.0
        };
        let batch_count = n as f64;
        let delta = batch_mean - self.mean;
        let total = self.count + batch_count;
        let m2 = self.var * self.count
            + batch_var * batch_count
            + delta * delta * self.count * batch_count / total;
        self.mean += delta * batch_count / total;
        self.var = m2 / total;
        self.count = total;
    }

    /// The running standard deviation.
    pub fn std(&self) -> f64 {
        self.var.sqrt()
    }
}

/// Buffer rows compared per matrix product.
const CHUNK: usize = 4096;

/// For each row of `queries` (`[B, d]`), its distance to the `k`-th nearest other row of
/// `points` (`[N, d]`; the `k + 1`-th smallest distance, the query being one of the points).
/// With fewer than `k + 1` points, the largest distance.
///
/// # Errors
/// [`BaselineError::Mismatch`] for rows of the wrong width, [`BaselineError::Rule`] for no
/// points.
pub fn kth_neighbour_distances(
    queries: &[f32],
    points: &[f32],
    dim: usize,
    k: usize,
) -> Result<Vec<f32>, BaselineError> {
    if dim == 0 {
        return Err(BaselineError::Rule("a state has at least one entry"));
    }
    for (what, len) in [("query", queries.len()), ("point", points.len())] {
        if !len.is_multiple_of(dim) {
            return Err(BaselineError::mismatch(
                format!("{what} entries in whole rows of {dim}"),
                len.next_multiple_of(dim),
                len,
            ));
        }
    }
    if points.is_empty() {
        return Err(BaselineError::Rule("no points to measure distances to"));
    }
    let (b, n) = (queries.len() / dim, points.len() / dim);
    let keep = k + 1;
    let device = Device::Cpu;
    let q = Tensor::from_slice(queries, (b, dim), &device)?;
    let q_norm: Vec<f32> = queries
        .chunks(dim)
        .map(|r| r.iter().map(|v| v * v).sum())
        .collect();
    // Per query, its `keep` smallest squared distances so far, ascending.
    let mut best = vec![f32::INFINITY; b * keep];
    for start in (0..n).step_by(CHUNK) {
        let rows = CHUNK.min(n - start);
        let chunk = &points[start * dim..(start + rows) * dim];
        let p = Tensor::from_slice(chunk, (rows, dim), &device)?;
        let dot: Vec<f32> = q.matmul(&p.t()?)?.flatten_all()?.to_vec1()?;
        let p_norm: Vec<f32> = chunk
            .chunks(dim)
            .map(|r| r.iter().map(|v| v * v).sum())
            .collect();
        for i in 0..b {
            let top = &mut best[i * keep..(i + 1) * keep];
            for (j, &pn) in p_norm.iter().enumerate() {
                let d2 = (q_norm[i] + pn - 2.0 * dot[i * rows + j]).max(0.0);
                if d2 < top[keep - 1] {
                    let mut at = keep - 1;
                    while at > 0 && top[at - 1] > d2 {
                        top[at] = top[at - 1];
                        at -= 1;
                    }
                    top[at] = d2;
                }
            }
        }
    }
    Ok((0..b)
        .map(|i| {
            let top = &best[i * keep..(i + 1) * keep];
            let kth = top.iter().rev().find(|v| v.is_finite()).copied();
            kth.unwrap_or(0.0).sqrt()
        })
        .collect())
}

/// The state-entropy reward with its running normaliser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateEntropy {
    /// Neighbour rank (B-Pref's `topK = 5`).
    pub k: usize,
    /// The normaliser of the distances.
    pub stats: RunningMeanStd,
}

impl StateEntropy {
    /// The estimate with the `k`-th neighbour.
    pub fn new(k: usize) -> Self {
        Self {
            k,
            stats: RunningMeanStd::default(),
        }
    }

    /// The intrinsic reward of each query row: its k-th neighbour distance among `points`
    /// divided by the running standard deviation (updated with this batch first, as B-Pref
    /// does).
    ///
    /// # Errors
    /// As [`kth_neighbour_distances`].
    pub fn reward(
        &mut self,
        queries: &[f32],
        points: &[f32],
        dim: usize,
    ) -> Result<Vec<f32>, BaselineError> {
        let distances = kth_neighbour_distances(queries, points, dim, self.k)?;
        self.stats.update(&distances);
        let std = self.stats.std().max(1e-8);
        Ok(distances
            .iter()
            .map(|&d| (f64::from(d) / std) as f32)
            .collect())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_kth_neighbour_is_the_brute_force_one_across_chunks() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let dim = 3;
        let n = CHUNK + 777;
        let points: Vec<f32> = (0..n * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let picked: Vec<usize> = (0..20).map(|_| rng.random_range(0..n)).collect();
        let queries: Vec<f32> = picked
            .iter()
            .flat_map(|&i| points[i * dim..(i + 1) * dim].to_vec())
            .collect();
        let fast = kth_neighbour_distances(&queries, &points, dim, 5).unwrap();
        for (q, &i) in picked.iter().enumerate() {
            let mut d: Vec<f64> = points
                .chunks(dim)
                .map(|p| {
                    p.iter()
                        .zip(&points[i * dim..(i + 1) * dim])
                        .map(|(a, b)| f64::from(a - b).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .collect();
            d.sort_by(f64::total_cmp);
            assert_eq!(d[0], 0.0);
            assert!(
                (f64::from(fast[q]) - d[5]).abs() < 1e-3,
                "query {q}: {} vs {}",
                fast[q],
                d[5]
            );
        }
    }

    #[test]
    fn the_running_mean_is_the_mean_of_everything_seen() {
        let mut stats = RunningMeanStd::default();
        let all: Vec<f32> = (0..300)
            .map(|i| (i as f32 * 0.37).sin() * 3.0 + 1.0)
            .collect();
        for chunk in all.chunks(64) {
            stats.update(chunk);
        }
        let mean = all.iter().map(|&v| f64::from(v)).sum::<f64>() / all.len() as f64;
        let var = all
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / all.len() as f64;
        // B-Pref's bug adds batch_count / tot_count at every update: about 2 too high here.
        assert!((stats.mean - mean).abs() < 1e-3, "{} vs {mean}", stats.mean);
        // Within the batches' unbiased-variance correction and the initial count.
        assert!(
            (stats.var - var).abs() / var < 0.02,
            "{} vs {var}",
            stats.var
        );
    }

    #[test]
    fn bad_rows_are_refused() {
        assert!(kth_neighbour_distances(&[1.0, 2.0], &[1.0, 2.0, 3.0], 2, 5).is_err());
        assert!(kth_neighbour_distances(&[1.0, 2.0], &[], 2, 5).is_err());
    }
}
