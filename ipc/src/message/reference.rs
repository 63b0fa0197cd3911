//! The learner's reference: a PDP trajectory as knots with a mean and a variance.

use super::*;

/// Where time `t` falls among knot `times` (ascending, at least two): the knots `k − 1` and `k`
/// on either side and the weight `w` of knot `k`, so that a value there is
/// `(1 − w)·v[k − 1] + w·v[k]` — held at the first and last knots beyond them.
pub fn between_knots(times: &[f64], t: f64) -> (usize, usize, f64) {
    let k = times
        .partition_point(|&x| x <= t)
        .clamp(1, times.len().max(2) - 1);
    let (t0, t1) = (times[k - 1], times[k]);
    (k - 1, k, ((t - t0) / (t1 - t0)).clamp(0.0, 1.0))
}

/// The learner's predicted PDP trajectory: knots in time with a mean and a variance per PDP.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Reference")]
pub struct Reference {
    /// The run.
    pub run_id: u64,
    /// Rises by one with every new reference of the run.
    pub version: u64,
    /// Knots in use.
    pub knot_len: u32,
    /// PDPs per knot.
    pub pdp_len: u32,
    /// Knot times (s), increasing.
    pub times: [f64; MAX_KNOTS],
    /// Mean per knot and PDP.
    pub mean: [[f64; MAX_PDPS]; MAX_KNOTS],
    /// Variance per knot and PDP.
    pub var: [[f64; MAX_PDPS]; MAX_KNOTS],
}

impl Reference {
    /// The knot times in use.
    pub fn times(&self) -> &[f64] {
        &self.times[..(self.knot_len as usize).min(MAX_KNOTS)]
    }

    /// The mean of PDP `index` at time `t`, linearly between the knots ([`between_knots`]).
    pub fn mean_at(&self, t: f64, index: usize) -> f64 {
        let (a, b, w) = between_knots(self.times(), t);
        let (ma, mb) = (self.knot(a).0[index], self.knot(b).0[index]);
        ma + w * (mb - ma)
    }

    /// Mean and variance of knot `k`, PDPs in use.
    pub fn knot(&self, k: usize) -> (&[f64], &[f64]) {
        let d = (self.pdp_len as usize).min(MAX_PDPS);
        (&self.mean[k][..d], &self.var[k][..d])
    }

    /// Checks the run, the sizes, increasing times within the episode, finite means inside the
    /// PDPs' ranges and finite variances ≥ 0.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, expect: &Expect<'_>) -> Result<(), MessageError> {
        same_run(self.run_id, expect)?;
        length("pdp_len", self.pdp_len, expect.pdps.len())?;
        if self.knot_len == 0 || self.knot_len as usize > MAX_KNOTS {
            return Err(MessageError::Length {
                field: "knot_len",
                got: u64::from(self.knot_len),
                expected: MAX_KNOTS as u64,
            });
        }
        for (k, &t) in self.times().iter().enumerate() {
            time("times", t, expect)?;
            if k > 0 && t <= self.times[k - 1] {
                return Err(MessageError::OutOfRange {
                    field: format!("times[{k}] (after {})", self.times[k - 1]),
                    value: t,
                    low: self.times[k - 1],
                    high: expect.episode_duration,
                });
            }
            let (mean, var) = self.knot(k);
            finite("mean", mean)?;
            finite("var", var)?;
            for (i, (m, spec)) in mean.iter().zip(expect.pdps).enumerate() {
                if *m < spec.low || *m > spec.high {
                    return Err(MessageError::OutOfRange {
                        field: format!("mean[{k}][{i}] ({})", spec.name),
                        value: *m,
                        low: spec.low,
                        high: spec.high,
                    });
                }
            }
            if let Some(i) = var.iter().position(|v| *v < 0.0) {
                return Err(MessageError::OutOfRange {
                    field: format!("var[{k}][{i}]"),
                    value: var[i],
                    low: 0.0,
                    high: f64::INFINITY,
                });
            }
        }
        Ok(())
    }
}
