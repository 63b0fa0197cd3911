//! The objective (the ELBO with its safety term) and its training by doubly-stochastic VI.

use candle_core::{DType, Tensor};
use rand::Rng;
use rand_distr::StandardNormal;

use super::{ElboTerms, Gplvm, PriorFactor, SafetyTerm, diagonal, factor_time_prior, model_error};
use crate::LearnerError;
use crate::ops::{cholesky, solve_lower, solve_lower_transposed};
use crate::svgp::rbf;

impl Gplvm {
    /// Runs `iterations` of doubly-stochastic VI with Adam, the step size decaying geometrically
    /// from `learning_rate` to `final_learning_rate_fraction` of it over the call.
    ///
    /// # Errors
    /// [`LearnerError::Numerical`] if a factorisation fails.
    pub fn fit(&mut self, iterations: usize) -> Result<(), LearnerError> {
        self.fit_part(iterations, 0..iterations)
    }

    /// Iterations `part` of a [`Self::fit`] of `iterations` (the step size where that fit has
    /// it): a fit run in consecutive parts is the same, to the bit, as the fit in one call.
    ///
    /// # Errors
    /// As [`Self::fit`].
    pub fn fit_part(
        &mut self,
        iterations: usize,
        part: std::ops::Range<usize>,
    ) -> Result<(), LearnerError> {
        let top = self.config.learning_rate;
        let decay = self.config.final_learning_rate_fraction.clamp(1e-6, 1.0);
        for k in part.start..part.end.min(iterations) {
            let progress = k as f64 / iterations.saturating_sub(1).max(1) as f64;
            self.adam.set_learning_rate(top * decay.powf(progress));
            // With a latent layer the per-sample prior is not in the objective.
            let refresh =
                self.layer.is_none() && self.iterations.is_multiple_of(self.config.prior_refresh);
            let batch = self.draw_batch();
            let eps = self.draw_eps(batch.len());
            let (elbo, _) = self.elbo_graph(&batch, &eps, false)?;
            let observed = self.data.observed().max(1) as f64;
            let loss = (elbo.neg()? / observed)?;
            let grads = loss.backward()?;
            // ℓ_t's gradient, in closed form at this iteration's parameters: only the KL term
            // depends on it (the safety term's dependence through the anchors is not followed).
            let time_gradient = if refresh {
                Some(self.time_lengthscale_gradient()? / observed)
            } else {
                None
            };
            self.adam.step(&grads)?;
            if let Some(g) = time_gradient {
                // A new ℓ_t changes the factor; the latent means stay where they are.
                let mu = self.latent_means()?.detach();
                self.adam.step_one(&self.log_time_lengthscale, &[g])?;
                self.refresh_prior()?;
                self.v.set(&self.prior_factor()?.l_inv.matmul(&mu)?)?;
            }
            self.iterations += 1;
        }
        Ok(())
    }

    /// The ELBO and its parts for the given minibatch (sample indices) and standard-normal draws
    /// `eps` (`J · B · Q` values, sample-major within each draw), without training.
    ///
    /// # Errors
    /// [`LearnerError::Model`] for bad indices or draws; numerical failures.
    pub fn elbo_terms(&mut self, batch: &[usize], eps: &[f64]) -> Result<ElboTerms, LearnerError> {
        if batch.is_empty() || batch.iter().any(|&i| i >= self.len()) {
            return Err(model_error(
                "batch indices must be non-empty and refer to samples",
            ));
        }
        if eps.len() != self.config.latent_samples * batch.len() * self.config.latent_dims {
            return Err(model_error("eps must hold J · B · Q draws"));
        }
        let (_, terms) = self.elbo_graph(batch, eps, true)?;
        Ok(terms)
    }

    pub(super) fn draw_batch(&mut self) -> Vec<usize> {
        let n = self.len();
        let b = self.config.batch_size.min(n);
        if b == n {
            return (0..n).collect();
        }
        // A partial Fisher–Yates shuffle: B distinct samples.
        let mut pool: Vec<usize> = (0..n).collect();
        for i in 0..b {
            let j = self.rng.random_range(i..n);
            pool.swap(i, j);
        }
        pool.truncate(b);
        pool
    }

    pub(super) fn draw_eps(&mut self, batch: usize) -> Vec<f64> {
        (0..self.config.latent_samples * batch * self.config.latent_dims)
            .map(|_| self.rng.sample(StandardNormal))
            .collect()
    }

    /// `K_t` of the sample times, with white noise, for a given log lengthscale tensor.
    pub(super) fn time_covariance(&self, log_lengthscale: &Tensor) -> candle_core::Result<Tensor> {
        let n = self.len();
        let t = self.times.reshape((n, 1))?;
        let k = rbf(
            &t,
            &t,
            log_lengthscale,
            &Tensor::zeros(1, DType::F64, &self.device)?,
        )?;
        k + (Tensor::eye(n, DType::F64, &self.device)?
            * (self.config.latent_white_noise + self.config.jitter))?
    }

    /// Factors `K_t` for the current `ℓ_t` and sample times (the latent means are not moved:
    /// callers that change `ℓ_t` or the samples re-whiten them).
    pub(super) fn refresh_prior(&mut self) -> Result<(), LearnerError> {
        let log_ls = self
            .log_time_lengthscale
            .as_tensor()
            .detach()
            .to_vec1::<f64>()?[0];
        self.prior = Some(factor_time_prior(
            &self.times,
            log_ls,
            &self.config,
            &self.device,
        )?);
        Ok(())
    }

    pub(super) fn prior_factor(&self) -> Result<&PriorFactor, LearnerError> {
        self.prior
            .as_ref()
            .ok_or_else(|| model_error("the time prior has not been factored"))
    }

    /// The latent means `μ = L_t v` `[N, Q]` (in the graph).
    pub(super) fn latent_means(&self) -> Result<Tensor, LearnerError> {
        Ok(self.prior_factor()?.l.matmul(self.v.as_tensor())?)
    }

    /// `∂ KL(q(X) ‖ p(X)) / ∂ log ℓ_t`, from the cached factor: with `E = ∂K_t/∂ log ℓ_t`
    /// (`k_SE ⊙ d²/ℓ²`), `α = K_t⁻¹ μ` and `σ_n = Σ_q s_nq`, it is
    /// `½ Σ_ij [Q K_t⁻¹ − K_t⁻¹ diag(σ) K_t⁻¹ − α αᵀ]_ij E_ij`.
    pub(super) fn time_lengthscale_gradient(&self) -> Result<f64, LearnerError> {
        let prior = self.prior_factor()?;
        let n = self.len();
        let q = self.config.latent_dims as f64;
        let k_inv = prior.l_inv.t()?.matmul(&prior.l_inv)?;
        let mu = self.latent_means()?.detach();
        let s = self.log_s.as_tensor().detach().exp()?;
        let alpha = k_inv.matmul(&mu)?;
        let scaled = k_inv.broadcast_mul(&s.sum(1)?.sqrt()?.unsqueeze(0)?)?;
        let g = (((k_inv * q)? - scaled.matmul(&scaled.t()?)?)? - alpha.matmul(&alpha.t()?)?)?;
        let inverse_lengthscale = self
            .log_time_lengthscale
            .as_tensor()
            .detach()
            .neg()?
            .exp()?;
        let tau = self
            .times
            .broadcast_mul(&inverse_lengthscale)?
            .reshape((n, 1))?;
        let d2 = tau.broadcast_sub(&tau.t()?)?.sqr()?;
        let e = ((&d2 * -0.5)?.exp()? * d2)?;
        Ok(0.5 * (g * e)?.sum_all()?.to_scalar::<f64>()?)
    }

    /// `KL(q(X) ‖ p(X))` with `K_t` factored in the graph (`refresh`) or the fixed factor.
    pub(super) fn kl_latent(&self, refresh: bool) -> Result<(Tensor, Tensor), LearnerError> {
        let n = self.len();
        let q = self.config.latent_dims;
        let s = self.log_s.exp()?;
        let prior = self.prior_factor()?;
        let (l, whitened, diag_inverse, log_det) = if refresh {
            // `K_t` factored in the graph, at the latent means of the cached factor.
            let l = cholesky(&self.time_covariance(self.log_time_lengthscale.as_tensor())?)?;
            let l_inv = solve_lower(&l, &Tensor::eye(n, DType::F64, &self.device)?)?;
            let diag_inverse = l_inv.sqr()?.sum(0)?;
            let log_det = (diagonal(&l)?.log()?.sum_all()? * 2.0)?.reshape(1)?;
            let whitened = solve_lower(&l, &self.latent_means()?)?;
            (l, whitened, diag_inverse, log_det)
        } else {
            // Between refreshes `K_t` is a constant and `L_t⁻¹ μ` is `v` itself.
            (
                prior.l.clone(),
                self.v.as_tensor().clone(),
                prior.diag_inverse.clone(),
                Tensor::new(&[prior.log_det], &self.device)?,
            )
        };
        let mahalanobis = whitened.sqr()?.sum_all()?;
        let trace = s.broadcast_mul(&diag_inverse.unsqueeze(1)?)?.sum_all()?;
        let log_s_sum = self.log_s.sum_all()?;
        let kl = (((trace + mahalanobis)? + (log_det.sum_all()? * q as f64)?)? - log_s_sum)?
            .affine(0.5, -0.5 * (n * q) as f64)?;
        Ok((kl, l))
    }

    /// The answer likelihood's width `σ_d` on PDP `d`, standardised.
    fn answer_width(&self, answers: &crate::AnswerLikelihood, d: usize) -> f64 {
        answers.scale * self.space.axes[d].step / self.standardizer.scale[d]
    }

    /// `Σ E_q(f)[log(ε + (1 − 2ε) Φ(s (f − a) / σ_d))]` over the entries with a direction
    /// `s = ±1` (0 elsewhere) about the applied value `a`, by Gauss–Hermite over each entry's
    /// `q(f) = N(mean, var)`; `σ_d` is the likelihood's scale in the PDP's steps, standardised.
    fn answer_log_likelihood(
        &self,
        answers: &crate::AnswerLikelihood,
        f: &crate::svgp::Marginals,
        direction: &Tensor,
        about: &Tensor,
    ) -> Result<Tensor, LearnerError> {
        const NODES: usize = 12;
        let dims = self.space.dims();
        let inverse_scale: Vec<f64> = (0..dims)
            .map(|d| 1.0 / self.answer_width(answers, d))
            .collect();
        let inverse_scale = Tensor::from_vec(inverse_scale, (dims, 1), &self.device)?;
        let sd = f.var.maximum(1e-12)?.sqrt()?;
        let (nodes, weights) = crate::quadrature::gauss_hermite(NODES);
        let eps = answers.mistake;
        let mut total = Tensor::zeros(f.mean.shape(), DType::F64, &self.device)?;
        for (&z, &w) in nodes.iter().zip(&weights) {
            let at = (&f.mean + (&sd * z)?)?;
            let signed = ((at - about)? * direction)?.broadcast_mul(&inverse_scale)?;
            let phi = ((signed * std::f64::consts::FRAC_1_SQRT_2)?.erf()? + 1.0)? * 0.5;
            let p = phi?.affine(1.0 - 2.0 * eps, eps)?.maximum(1e-300)?;
            total = (total + (p.log()? * w)?)?;
        }
        // Entries without a direction (0) are masked out.
        Ok((total * direction.sqr()?)?.sum_all()?)
    }

    pub(super) fn elbo_graph(
        &self,
        batch: &[usize],
        eps: &[f64],
        refresh: bool,
    ) -> Result<(Tensor, ElboTerms), LearnerError> {
        let q = self.config.latent_dims;
        let j = self.config.latent_samples;
        let b = batch.len();
        let n = self.len();
        let dims = self.space.dims();
        let index = Tensor::from_vec(
            batch.iter().map(|&i| i as u32).collect::<Vec<_>>(),
            b,
            &self.device,
        )?;
        let (mu_b, sd_b) = match &self.layer {
            Some(layer) => {
                let t_b: Vec<f64> = batch.iter().map(|&i| self.data.times[i]).collect();
                let marginals = layer.marginals(&Tensor::from_vec(t_b, (b, 1), &self.device)?)?;
                (
                    marginals.mean.t()?.contiguous()?,
                    marginals.var.t()?.maximum(1e-12)?.sqrt()?.contiguous()?,
                )
            }
            None => (
                self.prior_factor()?
                    .l
                    .index_select(&index, 0)?
                    .matmul(self.v.as_tensor())?,
                (self.log_s.index_select(&index, 0)? * 0.5)?.exp()?,
            ),
        };
        let eps = Tensor::from_vec(eps.to_vec(), (j * b, q), &self.device)?;
        let x = if j == 1 {
            (mu_b + sd_b.mul(&eps)?)?
        } else {
            mu_b.repeat((j, 1))?.add(&sd_b.repeat((j, 1))?.mul(&eps)?)?
        };
        let factors = self.svgp.factors()?;
        let mut f = self.svgp.marginals_with(&factors, &x)?;
        let kl_private = match &self.private {
            Some(private) => {
                let t_b: Vec<f64> = (0..j)
                    .flat_map(|_| batch.iter().map(|&i| self.data.times[i]))
                    .collect();
                let t_b = Tensor::from_vec(t_b, (j * b, 1), &self.device)?;
                let (mean, var, private_factors) = private.marginals(&t_b)?;
                f.mean = (f.mean + mean)?;
                f.var = (f.var + var)?;
                private.svgp.kl_with(&private_factors)?
            }
            None => Tensor::zeros((), DType::F64, &self.device)?,
        };
        // Targets and mask of the batch, `[D, J·B]`, gathered on the host. Unobserved targets
        // are selected away here, before any arithmetic: whatever the data holds in those slots
        // (NaN included) cannot reach the ELBO or its gradient.
        // With the answer likelihood, a direction's entry leaves the Gaussian part for its own.
        let answers = self.config.answer_likelihood.as_ref();
        let mut y_host = Vec::with_capacity(dims * j * b);
        let mut mask_host = Vec::with_capacity(dims * j * b);
        let mut direction_host = Vec::with_capacity(dims * j * b);
        let mut about_host = Vec::with_capacity(dims * j * b);
        let mut keep_host = Vec::with_capacity(dims * j * b);
        // Gaussian entries that are answers' pseudo-targets, with the fixed noise.
        let fixed = self.config.answer_noise_fixed;
        let mut answer_host = Vec::with_capacity(dims * j * b);
        for d in 0..dims {
            for _ in 0..j {
                for &i in batch {
                    let k = i * dims + d;
                    let observed = self.data.mask[k] > 0.0;
                    let direction = if observed && answers.is_some() {
                        self.data.direction[k]
                    } else {
                        0.0
                    };
                    let keep = observed && answers.is_some() && self.data.keep[k] > 0.0;
                    let gaussian = observed && direction == 0.0 && !keep;
                    y_host.push(if gaussian || keep {
                        self.data.y[k]
                    } else {
                        0.0
                    });
                    let answer =
                        fixed && (self.data.direction[k] != 0.0 || self.data.keep[k] > 0.0);
                    mask_host.push(if gaussian && !answer { 1.0 } else { 0.0 });
                    answer_host.push(if gaussian && answer { 1.0 } else { 0.0 });
                    keep_host.push(if keep { 1.0 } else { 0.0 });
                    direction_host.push(direction);
                    about_host.push(if direction == 0.0 {
                        0.0
                    } else {
                        self.data.about[k]
                    });
                }
            }
        }
        let y_b = Tensor::from_vec(y_host, (dims, j * b), &self.device)?;
        let mask_b = Tensor::from_vec(mask_host, (dims, j * b), &self.device)?;
        let squared = ((&y_b - &f.mean)?.sqr()? + &f.var)?;
        let log_lik = gaussian_log_density(&squared, &self.log_noise.unsqueeze(1)?)?;
        let log_lik = (log_lik * mask_b)?.sum_all()?;
        let fixed_variance = || {
            Ok(Tensor::full(
                self.config.noise.ln(),
                (dims, 1),
                &self.device,
            )?)
        };
        let log_lik = match masked_log_density(&squared, fixed_variance, answer_host)? {
            Some(answered) => (log_lik + answered)?,
            None => log_lik,
        };
        let log_lik = match answers {
            Some(answers) => {
                let mut log_lik = log_lik;
                // A "keep" says the target is near the value applied: a Gaussian of the
                // likelihood's width, not of the noise learned from given values (which a run
                // of keeps at one value would shrink to nothing).
                let log_variance = || {
                    let widths: Vec<f64> = (0..dims)
                        .map(|d| 2.0 * self.answer_width(answers, d).ln())
                        .collect();
                    Ok(Tensor::from_vec(widths, (dims, 1), &self.device)?)
                };
                if let Some(kept) = masked_log_density(&squared, log_variance, keep_host)? {
                    log_lik = (log_lik + kept)?;
                }
                if direction_host.iter().any(|&d| d != 0.0) {
                    let direction = Tensor::from_vec(direction_host, (dims, j * b), &self.device)?;
                    let about = Tensor::from_vec(about_host, (dims, j * b), &self.device)?;
                    log_lik =
                        (log_lik + self.answer_log_likelihood(answers, &f, &direction, &about)?)?;
                }
                log_lik
            }
            None => log_lik,
        };
        let log_lik = (log_lik * (n as f64 / b as f64 / j as f64))?;
        let kl_u = (self.svgp.kl_with(&factors)? + kl_private)?;
        let (kl_x, l_time) = match &self.layer {
            Some(layer) => (layer.kl()?, self.prior_factor()?.l.clone()),
            None => self.kl_latent(refresh)?,
        };
        let safety = match &self.safety {
            Some(term) if !term.anchors.is_empty() => {
                self.safety_penalty(term, &l_time, &factors, dims, refresh)?
            }
            _ => Tensor::zeros((), DType::F64, &self.device)?,
        };
        let elbo = (((&log_lik - &kl_u)? - &kl_x)? - &safety)?;
        let scalar = |t: &Tensor| t.to_scalar::<f64>();
        let terms = ElboTerms {
            expected_log_likelihood: scalar(&log_lik)?,
            kl_inducing: scalar(&kl_u)?,
            kl_latent: scalar(&kl_x)?,
            safety: scalar(&safety)?,
            elbo: scalar(&elbo)?,
        };
        Ok((elbo, terms))
    }

    pub(super) fn safety_penalty(
        &self,
        term: &SafetyTerm,
        l_time: &Tensor,
        factors: &crate::svgp::Factors,
        dims: usize,
        refresh: bool,
    ) -> Result<Tensor, LearnerError> {
        let g = term.anchors.len();
        let anchor_times: Vec<f64> = term
            .anchors
            .iter()
            .map(|(t, _)| t / self.space.episode_duration)
            .collect();
        let mut target = Vec::with_capacity(g * dims);
        let mut mask = Vec::with_capacity(g * dims);
        let mut epsilon = Vec::with_capacity(dims);
        for d in 0..dims {
            epsilon.push(term.epsilon / self.standardizer.scale[d]);
        }
        for d in 0..dims {
            for (_, safe) in &term.anchors {
                match safe[d] {
                    Some(v) => {
                        target.push(self.standardizer.forward(d, v));
                        mask.push(1.0);
                    }
                    None => {
                        target.push(0.0);
                        mask.push(0.0);
                    }
                }
            }
        }
        let n = self.len();
        let t_anchor = Tensor::from_vec(anchor_times, (g, 1), &self.device)?;
        // ℓ_t is learned only in refresh iterations, as in the KL term.
        let log_ls = if refresh {
            self.log_time_lengthscale.as_tensor().clone()
        } else {
            self.log_time_lengthscale.as_tensor().detach()
        };
        let k_star = rbf(
            &t_anchor,
            &self.times.reshape((n, 1))?,
            &log_ls,
            &Tensor::zeros(1, DType::F64, &self.device)?,
        )?;
        let x_anchor = match &self.layer {
            Some(layer) => layer.marginals(&t_anchor)?.mean.t()?.contiguous()?,
            None => {
                // K_t⁻¹ μ = L_t⁻ᵀ v.
                let alpha = solve_lower_transposed(l_time, self.v.as_tensor())?;
                k_star.matmul(&alpha)?
            }
        };
        let mut f = self.svgp.marginals_with(factors, &x_anchor)?;
        if let Some(private) = &self.private {
            let (mean, _, _) = private.marginals(&t_anchor)?;
            f.mean = (f.mean + mean)?;
        }
        let target = Tensor::from_vec(target, (dims, g), &self.device)?;
        let mask = Tensor::from_vec(mask, (dims, g), &self.device)?;
        let epsilon = Tensor::from_vec(epsilon, (dims, 1), &self.device)?;
        let deviation = (f.mean - target)?.abs()?.broadcast_maximum(&epsilon)?;
        Ok(((deviation * mask)?.sum_all()? * term.lambda)?)
    }
}

/// [`gaussian_log_density`] under the log variances `log_variance()` (made only where needed)
/// summed over the entries where `mask` (row-major, `squared`'s shape) is 1; `None` where it is
/// 0 everywhere.
fn masked_log_density(
    squared: &Tensor,
    log_variance: impl FnOnce() -> Result<Tensor, LearnerError>,
    mask: Vec<f64>,
) -> Result<Option<Tensor>, LearnerError> {
    if !mask.iter().any(|&m| m > 0.0) {
        return Ok(None);
    }
    let mask = Tensor::from_vec(mask, squared.shape(), squared.device())?;
    Ok(Some(
        (gaussian_log_density(squared, &log_variance()?)? * mask)?.sum_all()?,
    ))
}

/// `log N(y; f, σ²)` in expectation over `f`, per entry, from `squared` = `E[(y − f)²]` `[D, ·]`
/// and the log variances `[D, 1]`.
fn gaussian_log_density(squared: &Tensor, log_variance: &Tensor) -> Result<Tensor, LearnerError> {
    Ok((squared.broadcast_div(&log_variance.exp()?)? * -0.5)?
        .broadcast_sub(&(log_variance * 0.5)?)?
        .affine(1.0, -0.5 * (2.0 * std::f64::consts::PI).ln())?)
}
