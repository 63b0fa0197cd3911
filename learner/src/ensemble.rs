//! Several starts of the model, fitted side by side; the prediction averages those the ELBO
//! cannot tell apart.
//!
//! With a few dozen samples the ELBO has several optima of similar height — latent spaces that
//! explain the named PDPs equally well and disagree on the PDPs a user seldom names. One fit
//! lands in one of them depending on where it starts (chiefly the time prior's lengthscale).
//! [`Ensemble::fit_new`] fits one start per initial time lengthscale (`time_lengthscale`, then
//! each of `restarts`), each on its own thread, scores each by its full-batch ELBO, and keeps
//! every start within `ensemble_within` nats of the best; [`Ensemble::predict`] is the equally
//! weighted mixture of the kept starts. With more data the optima mostly separate by more than
//! that margin and one start is kept, and an update then costs what one model costs.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::LearnerError;
use crate::feedback::Sample;
use crate::model::{Gplvm, GplvmConfig, GplvmParams, Initialisation, Prediction, SafetyTerm};
use crate::space::PdpSpace;

/// Draws of `ε` averaged into each start's score.
const SCORE_DRAWS: usize = 16;

/// The kept starts of one fit, best first.
#[derive(Debug)]
pub struct Ensemble {
    members: Vec<Gplvm>,
    /// Each member's full-batch ELBO when it was kept (nats).
    scores: Vec<f64>,
}

impl Ensemble {
    /// Builds and fits one start per initial time lengthscale (`config.time_lengthscale`, then
    /// `config.restarts`; a model started from ICM takes ICM's lengthscale and has one start),
    /// in parallel, each with `safety`, for `config.initial_iterations`; keeps those within
    /// `config.ensemble_within` nats of the best full-batch ELBO.
    ///
    /// # Errors
    /// Whatever [`Gplvm::new`] and [`Gplvm::fit`] report for any start.
    pub fn fit_new(
        space: &PdpSpace,
        samples: &[Sample],
        config: &GplvmConfig,
        safety: Option<&SafetyTerm>,
    ) -> Result<Self, LearnerError> {
        let mut starts = Self::unfitted(space, samples, config, safety)?;
        let iterations = config.initial_iterations;
        starts.fit_part(iterations, 0..iterations)?;
        starts.scored(config)
    }

    /// [`Self::fit_new`]'s starts, built (with `safety`) and not yet fitted: fit them with
    /// [`Self::fit_part`] for `config.initial_iterations`, in as many parts as suits, then keep
    /// the best with [`Self::scored`] — the same ensemble, to the bit, as [`Self::fit_new`].
    ///
    /// # Errors
    /// Whatever [`Gplvm::new`] reports for any start.
    pub fn unfitted(
        space: &PdpSpace,
        samples: &[Sample],
        config: &GplvmConfig,
        safety: Option<&SafetyTerm>,
    ) -> Result<Self, LearnerError> {
        let mut starts = vec![config.clone()];
        if config.initialisation == Initialisation::Pca {
            // Each start draws its own minibatches, ε and inducing points too.
            starts.extend(
                (1u64..)
                    .zip(&config.restarts)
                    .map(|(r, &time_lengthscale)| GplvmConfig {
                        time_lengthscale,
                        seed: config.seed.wrapping_add(1000 * r),
                        ..config.clone()
                    }),
            );
        }
        let members = starts
            .into_iter()
            .map(|start| {
                let mut model = Gplvm::new(space, samples, start)?;
                model.set_safety(safety.cloned())?;
                Ok(model)
            })
            .collect::<Result<Vec<_>, LearnerError>>()?;
        let scores = vec![f64::NAN; members.len()];
        Ok(Self { members, scores })
    }

    /// Scores every member by its full-batch ELBO (in parallel; the same draws of `ε` for
    /// each, from `config.seed`) and keeps those within `config.ensemble_within` nats of the
    /// best, best first.
    ///
    /// # Errors
    /// The first member's failure.
    pub fn scored(self, config: &GplvmConfig) -> Result<Self, LearnerError> {
        let score_seed = config.seed ^ 0x5c0e;
        let fitted: Vec<Result<(Gplvm, f64), LearnerError>> = std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .members
                .into_iter()
                .map(|mut model| {
                    scope.spawn(move || {
                        let score = full_batch_elbo(&mut model, score_seed)?;
                        Ok((model, score))
                    })
                })
                .collect();
            handles.into_iter().map(joined).collect()
        });
        let fitted = fitted.into_iter().collect::<Result<Vec<_>, _>>()?;
        let (members, scores) = kept(fitted, config.ensemble_within);
        Ok(Self { members, scores })
    }

    /// An ensemble of already fitted models (best first), e.g. rebuilt from their parameters.
    ///
    /// # Errors
    /// [`LearnerError::Model`] for no models, or models of different spaces.
    pub fn from_members(members: Vec<Gplvm>) -> Result<Self, LearnerError> {
        let Some(first) = members.first() else {
            return Err(LearnerError::Model("an ensemble needs a model".into()));
        };
        if members.iter().any(|m| m.space() != first.space()) {
            return Err(LearnerError::Model(
                "an ensemble's models must share one PDP space".into(),
            ));
        }
        let scores = vec![f64::NAN; members.len()];
        Ok(Self { members, scores })
    }

    /// The kept models, best first.
    pub fn members(&self) -> &[Gplvm] {
        &self.members
    }

    /// The model with the best ELBO.
    pub fn best(&self) -> &Gplvm {
        &self.members[0]
    }

    /// Every member's parameters, best first.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn params(&self) -> Result<Vec<GplvmParams>, LearnerError> {
        self.members.iter().map(Gplvm::params).collect()
    }

    /// Each member's full-batch ELBO when it was kept (NaN for [`Self::from_members`]).
    pub fn scores(&self) -> &[f64] {
        &self.scores
    }

    /// Samples in the models.
    pub fn len(&self) -> usize {
        self.best().len()
    }

    /// Whether the models hold no samples (never, once built).
    pub fn is_empty(&self) -> bool {
        self.best().is_empty()
    }

    /// Adds samples to every member (a warm start).
    ///
    /// # Errors
    /// [`LearnerError::Feedback`] for a sample outside the space (nothing is added then: the
    /// members share the space, and the first refuses the samples before taking any in).
    pub fn add_samples(&mut self, samples: &[Sample]) -> Result<(), LearnerError> {
        for member in &mut self.members {
            member.add_samples(samples)?;
        }
        Ok(())
    }

    /// Runs `iterations` of training on every member, each on its own thread.
    ///
    /// # Errors
    /// The first member's failure.
    pub fn fit(&mut self, iterations: usize) -> Result<(), LearnerError> {
        self.fit_part(iterations, 0..iterations)
    }

    /// Iterations `part` of a [`Self::fit`] of `iterations` on every member
    /// ([`Gplvm::fit_part`]): consecutive parts make the same fit as one call.
    ///
    /// # Errors
    /// The first member's failure.
    pub fn fit_part(
        &mut self,
        iterations: usize,
        part: std::ops::Range<usize>,
    ) -> Result<(), LearnerError> {
        if let [only] = self.members.as_mut_slice() {
            return only.fit_part(iterations, part);
        }
        std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .members
                .iter_mut()
                .map(|member| {
                    let part = part.clone();
                    scope.spawn(move || member.fit_part(iterations, part))
                })
                .collect();
            handles.into_iter().try_for_each(joined)
        })
    }

    /// Sets (or clears) every member's safety term.
    ///
    /// # Errors
    /// An invalid term (no member is changed then: the first refuses it, as would every other).
    pub fn set_safety(&mut self, safety: Option<SafetyTerm>) -> Result<(), LearnerError> {
        for member in &mut self.members {
            member.set_safety(safety.clone())?;
        }
        Ok(())
    }

    /// Mean and variance of every PDP at each time (s), in PDP units: the equally weighted
    /// mixture of the members' predictions (the variance includes their disagreement).
    ///
    /// # Errors
    /// Whatever [`Gplvm::predict`] reports.
    pub fn predict(&self, times: &[f64]) -> Result<Prediction, LearnerError> {
        if let [only] = self.members.as_slice() {
            return only.predict(times);
        }
        let predictions = self
            .members
            .iter()
            .map(|m| m.predict(times))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(mixture(&predictions))
    }
}

/// A thread's result; a panic becomes an error naming it.
fn joined<T>(
    handle: std::thread::ScopedJoinHandle<'_, Result<T, LearnerError>>,
) -> Result<T, LearnerError> {
    handle
        .join()
        .unwrap_or_else(|_| Err(LearnerError::Model("a model's fit panicked".into())))
}

/// The equally weighted mixture of predictions at the same times: the mean of the means; the
/// mean of the variances plus the variance of the means.
pub fn mixture(predictions: &[Prediction]) -> Prediction {
    let k = predictions.len().max(1) as f64;
    let Some(first) = predictions.first() else {
        return Prediction {
            mean: Vec::new(),
            var: Vec::new(),
        };
    };
    let mut mean = first.mean.clone();
    let mut var = first.var.clone();
    for (r, (mean_row, var_row)) in mean.iter_mut().zip(&mut var).enumerate() {
        for (d, (m, v)) in mean_row.iter_mut().zip(var_row.iter_mut()).enumerate() {
            let (mut first, mut second) = (0.0, 0.0);
            for p in predictions {
                let (pm, pv) = (p.mean[r][d], p.var[r][d]);
                first += pm;
                second += pv + pm * pm;
            }
            *m = first / k;
            *v = (second / k - *m * *m).max(0.0);
        }
    }
    Prediction { mean, var }
}

/// The model's ELBO over every sample, averaged over [`SCORE_DRAWS`] draws of `ε` from `seed`
/// (the same for every start of a fit).
fn full_batch_elbo(model: &mut Gplvm, seed: u64) -> Result<f64, LearnerError> {
    let config = model.config();
    let all: Vec<usize> = (0..model.len()).collect();
    let width = all.len() * config.latent_dims * config.latent_samples;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut total = 0.0;
    for _ in 0..SCORE_DRAWS {
        let eps: Vec<f64> = (0..width).map(|_| rng.sample(StandardNormal)).collect();
        total += model.elbo_terms(&all, &eps)?.elbo;
    }
    Ok(total / SCORE_DRAWS as f64)
}

/// The starts kept, best score first (ties in the order of the starts): those within
/// `within` of the best. A start whose score is not a number ranks last, never first.
fn kept<T>(scored: Vec<(T, f64)>, within: f64) -> (Vec<T>, Vec<f64>) {
    let mut scored: Vec<(T, f64)> = scored
        .into_iter()
        .map(|(m, s)| (m, if s.is_nan() { f64::NEG_INFINITY } else { s }))
        .collect();
    scored.sort_by(|a, b| b.1.total_cmp(&a.1));
    let best = scored.first().map_or(f64::NEG_INFINITY, |f| f.1);
    scored
        .into_iter()
        .filter(|(_, score)| *score >= best - within)
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_start_scored_nan_ranks_last_and_the_others_are_kept_by_their_margin() {
        let (kept_starts, scores) = kept(vec![("a", f64::NAN), ("b", -10.0), ("c", -12.0)], 3.0);
        assert_eq!(kept_starts, ["b", "c"]);
        assert_eq!(scores, [-10.0, -12.0]);
        // Ties keep the order of the starts; past the margin a start is dropped.
        let (kept_starts, _) = kept(
            vec![("a", -5.0), ("b", -1.0), ("c", -1.0), ("d", -4.5)],
            3.0,
        );
        assert_eq!(kept_starts, ["b", "c"]);
        // Every start NaN: all kept, none preferred (the first start first).
        let (kept_starts, _) = kept(vec![("a", f64::NAN), ("b", f64::NAN)], 3.0);
        assert_eq!(kept_starts, ["a", "b"]);
    }

    fn prediction(mean: f64, var: f64) -> Prediction {
        Prediction {
            mean: vec![vec![mean, 2.0 * mean]],
            var: vec![vec![var, var]],
        }
    }

    #[test]
    fn a_mixture_averages_the_means_and_adds_the_spread_of_the_means_to_the_variance() {
        let mixed = mixture(&[prediction(1.0, 0.5), prediction(3.0, 1.5)]);
        assert_eq!(mixed.mean, vec![vec![2.0, 4.0]]);
        // Mean variance 1.0, spread of the means 1.0 (first PDP) and 4.0 (second).
        assert_eq!(mixed.var, vec![vec![2.0, 5.0]]);
    }

    #[test]
    fn a_mixture_of_one_is_that_prediction() {
        let one = prediction(0.25, 0.125);
        assert_eq!(mixture(std::slice::from_ref(&one)), one);
    }
}
