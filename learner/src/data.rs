//! Samples as the model sees them: standardised targets with a mask, times scaled to `[0, 1]`.
//!
//! Missing entries are stored as 0 with mask 0 at construction, so whatever a caller had in
//! them — NaN included — never enters the arithmetic.

use nalgebra::{DMatrix, SymmetricEigen};

use crate::feedback::Sample;
use crate::space::PdpSpace;

/// What [`Dataset::principal_components`] gives.
#[derive(Debug, Clone)]
pub struct PrincipalComponents {
    /// The interpolated targets less their column means, `N × D`.
    pub centred: DMatrix<f64>,
    /// The eigen-decomposition of their sample covariance.
    pub eigen: SymmetricEigen<f64, nalgebra::Dyn>,
    /// Component indices by decreasing eigenvalue.
    pub order: Vec<usize>,
}

/// Per-PDP affine map between PDP units and the model's standardised units.
#[derive(Debug, Clone, PartialEq)]
pub struct Standardizer {
    /// Subtracted (PDP units).
    pub center: Vec<f64>,
    /// Divided by (PDP units).
    pub scale: Vec<f64>,
}

impl Standardizer {
    /// Chooses the map from the first samples: the centre is the mean of the targets given for
    /// a PDP (its default where none is), the scale a quarter of its range where the range is
    /// finite, else the targets' standard deviation (1 when there are too few).
    ///
    /// The map is then kept for the model's life, so warm starts see the same units.
    pub fn fit(samples: &[Sample], space: &PdpSpace) -> Self {
        let dims = space.dims();
        let mut center = Vec::with_capacity(dims);
        let mut scale = Vec::with_capacity(dims);
        for (d, axis) in space.axes.iter().enumerate() {
            let values: Vec<f64> = samples
                .iter()
                .filter_map(|s| s.targets.get(&d).copied())
                .collect();
            let n = values.len() as f64;
            let mean = if values.is_empty() {
                axis.default
            } else {
                values.iter().sum::<f64>() / n
            };
            let range = axis.high - axis.low;
            let spread = if range.is_finite() {
                range / 4.0
            } else if values.len() >= 2 {
                let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
                if var.sqrt() > 1e-9 { var.sqrt() } else { 1.0 }
            } else {
                1.0
            };
            center.push(mean);
            scale.push(spread);
        }
        Self { center, scale }
    }

    /// PDP units → standardised units.
    pub fn forward(&self, d: usize, value: f64) -> f64 {
        (value - self.center[d]) / self.scale[d]
    }

    /// Standardised units → PDP units.
    pub fn inverse(&self, d: usize, value: f64) -> f64 {
        value * self.scale[d] + self.center[d]
    }
}

/// The training data: `N` samples of `D` PDPs.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Times scaled by the episode duration, in `[0, 1]`.
    pub times: Vec<f64>,
    /// Standardised targets, row-major `N × D`; 0 where not observed.
    pub y: Vec<f64>,
    /// 1 where observed, 0 elsewhere, row-major `N × D`.
    pub mask: Vec<f64>,
    /// Where an entry is a direction: `+1` ("increase": the target lay above `about`), `−1`
    /// ("decrease"), 0 for a value or a "keep" (and for a direction whose pseudo-target is
    /// clamped onto the value applied at the range's end, which is then a keep), row-major `N × D`.
    pub direction: Vec<f64>,
    /// The standardised value applied that a direction was said about; 0 elsewhere.
    pub about: Vec<f64>,
    /// 1 where an entry is a "keep" said about the value applied (its target is that value), 0
    /// elsewhere, row-major `N × D`.
    pub keep: Vec<f64>,
    /// `D`.
    pub dims: usize,
}

impl Dataset {
    /// Builds the data of `samples` in the units of `standardizer`.
    pub fn new(samples: &[Sample], standardizer: &Standardizer, episode_duration: f64) -> Self {
        Self::superseding(samples, standardizer, (episode_duration, 0.0))
    }

    /// [`Self::new`] with [`Self::extend_superseding`]'s rule.
    pub fn superseding(
        samples: &[Sample],
        standardizer: &Standardizer,
        (episode_duration, window): (f64, f64),
    ) -> Self {
        let dims = standardizer.center.len();
        let mut data = Self {
            times: Vec::with_capacity(samples.len()),
            y: Vec::with_capacity(samples.len() * dims),
            mask: Vec::with_capacity(samples.len() * dims),
            direction: Vec::with_capacity(samples.len() * dims),
            about: Vec::with_capacity(samples.len() * dims),
            keep: Vec::with_capacity(samples.len() * dims),
            dims,
        };
        data.extend_superseding(samples, standardizer, (episode_duration, window));
        data
    }

    /// Appends samples.
    pub fn extend(
        &mut self,
        samples: &[Sample],
        standardizer: &Standardizer,
        episode_duration: f64,
    ) {
        self.extend_superseding(samples, standardizer, (episode_duration, 0.0));
    }

    /// Appends samples, each first masking out the earlier samples' targets on the PDPs it
    /// names within `window` seconds of its time (a user's newer word on a PDP at a moment
    /// supersedes the older; `window` 0 keeps every word).
    pub fn extend_superseding(
        &mut self,
        samples: &[Sample],
        standardizer: &Standardizer,
        (episode_duration, window): (f64, f64),
    ) {
        let reach = window / episode_duration;
        for s in samples {
            let t = s.t / episode_duration;
            if reach > 0.0 {
                for (n, &older) in self.times.iter().enumerate() {
                    if (older - t).abs() < reach {
                        for &d in s.targets.keys().filter(|&&d| d < self.dims) {
                            self.mask[n * self.dims + d] = 0.0;
                            self.y[n * self.dims + d] = 0.0;
                        }
                    }
                }
            }
            self.times.push(t);
            for d in 0..self.dims {
                match s.targets.get(&d) {
                    Some(&v) => {
                        self.y.push(standardizer.forward(d, v));
                        self.mask.push(1.0);
                    }
                    None => {
                        self.y.push(0.0);
                        self.mask.push(0.0);
                    }
                }
                let (direction, about, keep) = match (s.targets.get(&d), s.about.get(&d)) {
                    (Some(&v), Some(&applied)) if v != applied => (
                        if v > applied { 1.0 } else { -1.0 },
                        standardizer.forward(d, applied),
                        0.0,
                    ),
                    (Some(_), Some(_)) => (0.0, 0.0, 1.0),
                    _ => (0.0, 0.0, 0.0),
                };
                self.direction.push(direction);
                self.about.push(about);
                self.keep.push(keep);
            }
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Number of observed entries.
    pub fn observed(&self) -> usize {
        self.mask.iter().filter(|&&m| m > 0.0).count()
    }

    /// The principal components of the interpolated targets ([`Self::interpolated`]): the
    /// centred `N × D` matrix and the eigen-decomposition of its sample covariance, with the
    /// components' indices ordered by decreasing eigenvalue. The PCA start of the GPLVM's
    /// latents and ICM's start of its mixing weights both begin here.
    pub fn principal_components(&self) -> PrincipalComponents {
        let (n, dims) = (self.len(), self.dims);
        let filled = self.interpolated();
        let y = DMatrix::from_row_slice(n, dims, &filled);
        let mean = y.row_mean();
        let centred = DMatrix::from_fn(n, dims, |r, c| y[(r, c)] - mean[c]);
        let cov = centred.transpose() * &centred / (n.max(2) - 1) as f64;
        let eigen = SymmetricEigen::new(cov);
        let mut order: Vec<usize> = (0..dims).collect();
        order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
        PrincipalComponents {
            centred,
            eigen,
            order,
        }
    }

    /// Each PDP's values at every sample time, missing ones linearly interpolated in time
    /// between the samples that observed it (held constant beyond the first and last; 0 for a
    /// PDP never observed). Row-major `N × D`.
    pub fn interpolated(&self) -> Vec<f64> {
        let n = self.len();
        let mut out = self.y.clone();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| self.times[a].total_cmp(&self.times[b]).then(a.cmp(&b)));
        for d in 0..self.dims {
            let known: Vec<(f64, f64)> = order
                .iter()
                .filter(|&&i| self.mask[i * self.dims + d] > 0.0)
                .map(|&i| (self.times[i], self.y[i * self.dims + d]))
                .collect();
            for i in 0..n {
                if self.mask[i * self.dims + d] > 0.0 {
                    continue;
                }
                out[i * self.dims + d] = interpolate(&known, self.times[i]);
            }
        }
        out
    }
}

fn interpolate(known: &[(f64, f64)], t: f64) -> f64 {
    match known {
        [] => 0.0,
        [(_, v)] => *v,
        _ => {
            let after = known.partition_point(|&(tk, _)| tk < t);
            if after == 0 {
                known[0].1
            } else if after == known.len() {
                known[known.len() - 1].1
            } else {
                let (t0, v0) = known[after - 1];
                let (t1, v1) = known[after];
                if t1 - t0 <= 0.0 {
                    v0
                } else {
                    v0 + (v1 - v0) * (t - t0) / (t1 - t0)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn sample(t: f64, pairs: &[(usize, f64)]) -> Sample {
        Sample::new(t, pairs.iter().copied().collect::<BTreeMap<_, _>>())
    }

    #[test]
    fn missing_entries_are_zero_with_a_zero_mask() {
        let space = PdpSpace::unbounded(2, 10.0);
        let samples = [
            sample(1.0, &[(0, 2.0)]),
            sample(5.0, &[(0, 4.0), (1, -1.0)]),
        ];
        let std = Standardizer::fit(&samples, &space);
        let sut = Dataset::new(&samples, &std, 10.0);
        assert_eq!(sut.mask, [1.0, 0.0, 1.0, 1.0]);
        assert_eq!(sut.y[1], 0.0);
        assert_eq!(sut.times, [0.1, 0.5]);
        assert_eq!(sut.observed(), 3);
    }

    #[test]
    fn interpolation_fills_gaps_linearly_in_time() {
        let space = PdpSpace::unbounded(1, 10.0);
        let samples = [
            sample(0.0, &[(0, 0.0)]),
            sample(5.0, &[]),
            sample(10.0, &[(0, 2.0)]),
        ];
        let std = Standardizer {
            center: vec![0.0],
            scale: vec![1.0],
        };
        let _ = space;
        let sut = Dataset::new(&samples, &std, 10.0);
        assert_eq!(sut.interpolated(), [0.0, 1.0, 2.0]);
    }
}
