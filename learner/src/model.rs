//! The Bayesian GPLVM of thesis §3.2–3.4 with a Gaussian-process prior over time on its latent
//! points, trained by doubly-stochastic variational inference (Algorithm 1).
//!
//! ## The model
//! * **Latent points.** Each feedback sample `n` has a latent point `x_n ∈ R^Q` with a Gaussian
//!   variational posterior `q(x_n) = N(μ_n, diag s_n)` (the local variational parameters).
//! * **Tied to time.** The prior over latent points is a GP over the sample times, independently
//!   per latent dimension: `p(x_{:,q}) = N(0, K_t)`, `K_t = k_SE(t, t'; ℓ_t) + σ_w² I`. This is the
//!   prior of variational GP dynamical systems (Damianou, Titsias & Lawrence 2011); we keep the
//!   thesis's free per-sample posteriors rather than VGPDS's reparameterisation, so that each
//!   sample's latent point is informed by exactly the PDPs it observed and the KL term is the
//!   thesis's `KL(q(X) ‖ p(X))`. At a time without feedback the latent point is the GP
//!   conditional `q(x*) = ∫ p(x* | X) q(X) dX`, a Gaussian with mean `k*ᵀ K_t⁻¹ μ` and variance
//!   `k** − k*ᵀ K_t⁻¹ k* + k*ᵀ K_t⁻¹ diag(s) K_t⁻¹ k*` — so predictions exist at every time, are
//!   smooth where feedback is dense, and widen where it is sparse. We chose this over a first
//!   GP layer `t → x` because it keeps the evidence of each sample on its own latent point, which
//!   is what lets a PDP a user left out be read off the ones they named at the same moment.
//! * **Latent → PDPs.** One GP per PDP, sharing an ARD squared-exponential kernel, sparse with
//!   `M` inducing points and whitened inducing variables ([`crate::svgp`]).
//! * **Likelihood.** Gaussian, with a learned noise per PDP (users are not equally consistent
//!   about every PDP).
//!
//! ## The objective (eq. 3.18 with §5.1's terms)
//! `ELBO = (N/B)(1/J) Σ_{n∈batch} Σ_j Σ_{i observed in n} E_q[log N(y_ni; f_i(x_n^(j)), η_i)]
//!        − KL(q(U) ‖ p(U)) − KL(q(X) ‖ p(X)) − λ Σ g(p, p_safe)`,
//! with `x_n^(j) = μ_n + √s_n ⊙ ε^(j)` (reparameterised), the expectation over `f` in closed form,
//! and the sum running only over the PDPs each sample observed (missing targets are stored as 0
//! with mask 0, so nothing unobserved enters the arithmetic). `KL(q(X) ‖ p(X))` needs `K_t⁻¹`: its
//! factor is recomputed inside the graph (so `ℓ_t` is learned) every `prior_refresh` iterations
//! and held fixed in between. Adam updates every parameter.
//!
//! Units: targets are standardised per PDP ([`crate::data::Standardizer`]), times scaled to
//! `[0, 1]` by the episode duration.

use auc_ipc::{SettingError, setting};
use candle_core::{D, DType, Device, Tensor, Var};
use nalgebra::{DMatrix, SymmetricEigen};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::LearnerError;
use crate::adam::{Adam, AdamConfig};
use crate::data::{Dataset, Standardizer};
use crate::feedback::Sample;
use crate::ops::{cholesky, solve_lower, solve_lower_transposed};
use crate::quadrature::gauss_hermite_product;
use crate::space::PdpSpace;
use crate::svgp::{Svgp, rbf};

/// Settings of the model and its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GplvmConfig {
    /// Latent dimensions `Q` (fewer than the PDPs, or 1 for a single PDP).
    pub latent_dims: usize,
    /// Inducing points `M`.
    pub inducing: usize,
    /// Minibatch size `B` of feedback samples per iteration.
    pub batch_size: usize,
    /// Reparameterised samples `J` of `q(X)` per iteration.
    pub latent_samples: usize,
    /// Adam's step size.
    pub learning_rate: f64,
    /// Iterations of the first fit.
    pub initial_iterations: usize,
    /// Iterations after each new feedback item (warm start).
    pub update_iterations: usize,
    /// `K_t`'s factor is recomputed (and `ℓ_t` learned) every this many iterations.
    pub prior_refresh: usize,
    /// Initial time lengthscale `ℓ_t`, as a fraction of the episode.
    pub time_lengthscale: f64,
    /// Variance `σ_w²` of the white part of the time prior.
    pub latent_white_noise: f64,
    /// Initial likelihood noise variance (standardised units).
    pub noise: f64,
    /// Jitter on kernel diagonals.
    pub jitter: f64,
    /// Gauss–Hermite points per latent dimension for predictions.
    pub quadrature_points: usize,
    /// Each fit's step size decays geometrically from `learning_rate` to this fraction of it.
    pub final_learning_rate_fraction: f64,
    /// Whether the GPs from latent space to the PDPs have a linear mean function.
    pub linear_mean: bool,
    /// Initial signal variance of the latent → PDP kernel (standardised units).
    pub signal_variance: f64,
    /// Seed of every random draw (minibatches, ε, initial inducing points).
    pub seed: u64,
}

impl Default for GplvmConfig {
    fn default() -> Self {
        Self {
            latent_dims: 2,
            inducing: 32,
            batch_size: 100,
            latent_samples: 1,
            learning_rate: 0.05,
            initial_iterations: 1500,
            update_iterations: 100,
            prior_refresh: 100,
            time_lengthscale: 0.1,
            latent_white_noise: 1e-4,
            noise: 0.01,
            jitter: 1e-6,
            quadrature_points: 5,
            final_learning_rate_fraction: 0.1,
            linear_mean: false,
            signal_variance: 1.0,
            seed: 0,
        }
    }
}

impl GplvmConfig {
    /// Checks every setting (keys relative to the `[learner]` section).
    ///
    /// # Errors
    /// The first setting that cannot be used.
    pub fn validate(&self) -> Result<(), SettingError> {
        for (key, value) in [
            ("latent_dims", self.latent_dims),
            ("inducing", self.inducing),
            ("batch_size", self.batch_size),
            ("latent_samples", self.latent_samples),
            ("initial_iterations", self.initial_iterations),
            ("prior_refresh", self.prior_refresh),
            ("quadrature_points", self.quadrature_points),
        ] {
            setting::at_least(key, value, 1)?;
        }
        for (key, value) in [
            ("learning_rate", self.learning_rate),
            ("time_lengthscale", self.time_lengthscale),
            ("latent_white_noise", self.latent_white_noise),
            ("noise", self.noise),
            ("jitter", self.jitter),
            ("signal_variance", self.signal_variance),
        ] {
            setting::positive(key, value)?;
        }
        setting::fraction(
            "final_learning_rate_fraction",
            self.final_learning_rate_fraction,
        )?;
        Ok(())
    }
}

/// The safety term of thesis §5.1: `λ Σ_g Σ_i max(ε, |p_i(t_g) − p_safe,i(t_g)|)`, with `p` the
/// model's mean PDP trajectory at the anchor times and `p_safe` given there by a safety model.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyTerm {
    /// Weight `λ`.
    pub lambda: f64,
    /// Threshold `ε` (PDP units): deviations up to it cost the same.
    pub epsilon: f64,
    /// Anchor times (s) and the safe PDP vector at each (`None` where the safety model has no
    /// opinion).
    pub anchors: Vec<(f64, Vec<Option<f64>>)>,
}

/// The ELBO and its parts, for one minibatch and one draw of `ε`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElboTerms {
    /// Scaled expected log-likelihood of the observed entries.
    pub expected_log_likelihood: f64,
    /// `KL(q(U) ‖ p(U))`.
    pub kl_inducing: f64,
    /// `KL(q(X) ‖ p(X))`.
    pub kl_latent: f64,
    /// The safety term (0 without one).
    pub safety: f64,
    /// The total.
    pub elbo: f64,
}

/// Predicted PDP trajectories, in PDP units.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prediction {
    /// `[T][D]` means.
    pub mean: Vec<Vec<f64>>,
    /// `[T][D]` variances of the latent functions (the trajectory's uncertainty; the learned
    /// noise of the users' targets is not added).
    pub var: Vec<Vec<f64>>,
}

/// Every trainable parameter, in the model's (standardised, scaled-time) units; row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GplvmParams {
    /// Latent means `[N, Q]`.
    pub mu: Vec<f64>,
    /// Log latent variances `[N, Q]`.
    pub log_s: Vec<f64>,
    /// Log time lengthscale (fraction of the episode).
    pub log_time_lengthscale: f64,
    /// Inducing points `[M, Q]`.
    pub z: Vec<f64>,
    /// Whitened inducing means `[D, M]`.
    pub q_mu: Vec<f64>,
    /// Strict lower triangles of the whitened square roots `[D, M, M]` (upper part ignored).
    pub q_sqrt_raw: Vec<f64>,
    /// Logs of their diagonals `[D, M]`.
    pub q_sqrt_log_diag: Vec<f64>,
    /// Log ARD lengthscales `[Q]`.
    pub log_lengthscales: Vec<f64>,
    /// Log signal variance.
    pub log_variance: f64,
    /// Log likelihood noise variances `[D]`.
    pub log_noise: Vec<f64>,
    /// Linear-mean weights `[Q, D]` (empty without a linear mean).
    pub linear_mean: Vec<f64>,
}

/// The fixed factor of `K_t` between refreshes.
#[derive(Debug)]
struct PriorFactor {
    l: Tensor,
    l_inv: Tensor,
    diag_inverse: Tensor,
    log_det: f64,
}

/// The trained model.
#[derive(Debug)]
pub struct Gplvm {
    config: GplvmConfig,
    space: PdpSpace,
    standardizer: Standardizer,
    data: Dataset,
    times: Tensor,
    /// Whitened latent means `v`: `μ = L_t v` with `L_t` the cached factor of `K_t`.
    v: Var,
    log_s: Var,
    log_time_lengthscale: Var,
    svgp: Svgp,
    log_noise: Var,
    adam: Adam,
    rng: ChaCha8Rng,
    prior: Option<PriorFactor>,
    iterations: usize,
    safety: Option<SafetyTerm>,
    device: Device,
}

fn model_error(message: impl Into<String>) -> LearnerError {
    LearnerError::Model(message.into())
}

impl Gplvm {
    /// Builds and initialises the model on `samples` (not yet trained: see [`Self::fit`]).
    ///
    /// Initialisation: latent means from PCA of the targets (missing ones interpolated in time),
    /// inducing points spread over them, inducing means by a ridge fit to the observed targets.
    ///
    /// # Errors
    /// [`LearnerError::Model`] for no samples or impossible settings, [`LearnerError::Space`] for
    /// an invalid space, [`LearnerError::Feedback`] for a sample outside the space.
    pub fn new(
        space: &PdpSpace,
        samples: &[Sample],
        config: GplvmConfig,
    ) -> Result<Self, LearnerError> {
        space.validate()?;
        let dims = space.dims();
        let q = config.latent_dims;
        if samples.is_empty() {
            return Err(model_error("at least one feedback sample is needed"));
        }
        if q == 0 || (q >= dims && !(q == 1 && dims == 1)) {
            return Err(model_error(format!(
                "latent_dims must be in [1, {}] for {dims} PDPs, got {q}",
                dims.saturating_sub(1).max(1)
            )));
        }
        config
            .validate()
            .map_err(|e| model_error(e.within("learner").to_string()))?;
        for s in samples {
            s.validate(space)?;
        }
        let device = Device::Cpu;
        let standardizer = Standardizer::fit(samples, space);
        let data = Dataset::new(samples, &standardizer, space.episode_duration);
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);

        let x0 = pca_latents(&data, q);
        let m = config.inducing;
        let z0 = spread_points(&x0, data.len(), q, m, &mut rng);
        let log_ls = Tensor::zeros(q, DType::F64, &device)?;
        let z = Tensor::from_vec(z0.clone(), (m, q), &device)?;
        let linear = if config.linear_mean {
            ridge_linear_mean(&data, &x0, q)
        } else {
            vec![0.0; q * dims]
        };
        let q_mu = ridge_inducing_means(&data, &x0, &z0, &linear, q, config.noise, config.jitter)?;
        let q_mu = Tensor::from_vec(q_mu, (dims, m), &device)?;
        let log_diag = Tensor::full(0.5 * 0.1f64.ln(), (dims, m), &device)?;
        let mut svgp = Svgp::new(
            z,
            q_mu,
            log_diag,
            log_ls,
            config.signal_variance.ln(),
            config.jitter,
        )?;
        if config.linear_mean {
            svgp = svgp.with_linear_mean(Tensor::from_vec(linear, (q, dims), &device)?)?;
        }

        let n = data.len();
        let times = Tensor::from_vec(data.times.clone(), n, &device)?;
        let prior = factor_time_prior(&times, config.time_lengthscale.ln(), &config, &device)?;
        let v = Var::from_tensor(
            &prior
                .l_inv
                .matmul(&Tensor::from_vec(x0, (n, q), &device)?)?,
        )?;
        let log_s = Var::from_tensor(&Tensor::full(0.05f64.ln(), (n, q), &device)?)?;
        let log_time_lengthscale =
            Var::from_tensor(&Tensor::new(&[config.time_lengthscale.ln()], &device)?)?;
        let log_noise = Var::from_tensor(&Tensor::full(config.noise.ln(), dims, &device)?)?;

        let mut vars: Vec<&Var> = vec![&v, &log_s, &log_time_lengthscale, &log_noise];
        vars.extend(svgp.vars());
        let adam = Adam::new(
            &vars,
            AdamConfig {
                learning_rate: config.learning_rate,
                ..AdamConfig::default()
            },
        )?;
        Ok(Self {
            config,
            space: space.clone(),
            standardizer,
            data,
            times,
            v,
            log_s,
            log_time_lengthscale,
            svgp,
            log_noise,
            adam,
            rng,
            prior: Some(prior),
            iterations: 0,
            safety: None,
            device,
        })
    }

    /// The settings.
    pub fn config(&self) -> &GplvmConfig {
        &self.config
    }

    /// The PDP space.
    pub fn space(&self) -> &PdpSpace {
        &self.space
    }

    /// The standardisation in use.
    pub fn standardizer(&self) -> &Standardizer {
        &self.standardizer
    }

    /// Number of feedback samples.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the model has no samples (never: it is built from at least one).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Training iterations done so far.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// A copy of every trainable parameter.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn params(&self) -> Result<GplvmParams, LearnerError> {
        let flat =
            |v: &Var| -> candle_core::Result<Vec<f64>> { v.as_tensor().flatten_all()?.to_vec1() };
        Ok(GplvmParams {
            mu: self.latent_means()?.flatten_all()?.to_vec1()?,
            log_s: flat(&self.log_s)?,
            log_time_lengthscale: flat(&self.log_time_lengthscale)?[0],
            z: flat(&self.svgp.z)?,
            q_mu: flat(&self.svgp.q_mu)?,
            q_sqrt_raw: flat(&self.svgp.q_sqrt_raw)?,
            q_sqrt_log_diag: flat(&self.svgp.q_sqrt_log_diag)?,
            log_lengthscales: flat(&self.svgp.log_lengthscales)?,
            log_variance: flat(&self.svgp.log_variance)?[0],
            log_noise: flat(&self.log_noise)?,
            linear_mean: match &self.svgp.linear_mean {
                Some(w) => flat(w)?,
                None => Vec::new(),
            },
        })
    }

    /// Overwrites every trainable parameter (sizes must match the model's).
    ///
    /// # Errors
    /// [`LearnerError::Model`] naming a parameter of the wrong size or with a non-finite value.
    pub fn set_params(&mut self, params: &GplvmParams) -> Result<(), LearnerError> {
        fn put(var: &Var, name: &str, values: &[f64]) -> Result<(), LearnerError> {
            if values.len() != var.elem_count() {
                return Err(model_error(format!(
                    "{name} has {} values, expected {}",
                    values.len(),
                    var.elem_count()
                )));
            }
            if values.iter().any(|v| !v.is_finite()) {
                return Err(model_error(format!("{name} holds a non-finite value")));
            }
            var.set(&Tensor::from_vec(
                values.to_vec(),
                var.shape(),
                var.device(),
            )?)?;
            Ok(())
        }
        let (n, q) = (self.len(), self.config.latent_dims);
        if params.mu.len() != n * q || params.mu.iter().any(|v| !v.is_finite()) {
            return Err(model_error(format!("mu needs {} finite values", n * q)));
        }
        put(&self.log_s, "log_s", &params.log_s)?;
        put(
            &self.log_time_lengthscale,
            "log_time_lengthscale",
            &[params.log_time_lengthscale],
        )?;
        put(&self.svgp.z, "z", &params.z)?;
        put(&self.svgp.q_mu, "q_mu", &params.q_mu)?;
        put(&self.svgp.q_sqrt_raw, "q_sqrt_raw", &params.q_sqrt_raw)?;
        put(
            &self.svgp.q_sqrt_log_diag,
            "q_sqrt_log_diag",
            &params.q_sqrt_log_diag,
        )?;
        put(
            &self.svgp.log_lengthscales,
            "log_lengthscales",
            &params.log_lengthscales,
        )?;
        put(
            &self.svgp.log_variance,
            "log_variance",
            &[params.log_variance],
        )?;
        put(&self.log_noise, "log_noise", &params.log_noise)?;
        self.refresh_prior()?;
        let mu = Tensor::from_vec(params.mu.clone(), (n, q), &self.device)?;
        self.v.set(&self.prior_factor()?.l_inv.matmul(&mu)?)?;
        if let Some(w) = &self.svgp.linear_mean {
            put(w, "linear_mean", &params.linear_mean)?;
        } else if !params.linear_mean.is_empty() {
            return Err(model_error(
                "linear_mean given, but the model has no linear mean",
            ));
        }
        Ok(())
    }

    /// The standardised data the model is trained on.
    pub fn data(&self) -> &Dataset {
        &self.data
    }

    /// Sets (or clears) the safety term.
    ///
    /// # Errors
    /// [`LearnerError::Model`] for an anchor outside the episode or of the wrong width, or a
    /// negative weight or threshold.
    pub fn set_safety(&mut self, safety: Option<SafetyTerm>) -> Result<(), LearnerError> {
        if let Some(s) = &safety {
            if !(s.lambda >= 0.0
                && s.epsilon >= 0.0
                && s.lambda.is_finite()
                && s.epsilon.is_finite())
            {
                return Err(model_error(
                    "safety lambda and epsilon must be finite and non-negative",
                ));
            }
            for (t, safe) in &s.anchors {
                if !(t.is_finite() && *t >= 0.0 && *t <= self.space.episode_duration) {
                    return Err(model_error(format!(
                        "safety anchor t = {t} is outside the episode"
                    )));
                }
                if safe.len() != self.space.dims() || safe.iter().flatten().any(|v| !v.is_finite())
                {
                    return Err(model_error(format!(
                        "safety anchor at t = {t} needs {} finite (or absent) values",
                        self.space.dims()
                    )));
                }
            }
        }
        self.safety = safety;
        Ok(())
    }

    /// Adds samples (a warm start: every parameter keeps its value; the new latent points start
    /// at the current model's latent prediction for their times).
    ///
    /// # Errors
    /// [`LearnerError::Feedback`] for a sample outside the space (nothing is added then).
    pub fn add_samples(&mut self, samples: &[Sample]) -> Result<(), LearnerError> {
        for s in samples {
            s.validate(&self.space)?;
        }
        if samples.is_empty() {
            return Ok(());
        }
        let new_times: Vec<f64> = samples
            .iter()
            .map(|s| s.t / self.space.episode_duration)
            .collect();
        let (mean, var) = self.latent_posterior(&new_times)?;
        let q = self.config.latent_dims;
        let k = samples.len();
        let mean = Tensor::from_vec(mean, (k, q), &self.device)?;
        let log_var: Vec<f64> = var.iter().map(|v| v.max(1e-3).ln()).collect();
        let log_var = Tensor::from_vec(log_var, (k, q), &self.device)?;
        let mu = Tensor::cat(&[&self.latent_means()?.detach(), &mean], 0)?;
        let log_s = Var::from_tensor(&Tensor::cat(&[self.log_s.as_tensor(), &log_var], 0)?)?;
        self.data
            .extend(samples, &self.standardizer, self.space.episode_duration);
        self.times = Tensor::from_vec(self.data.times.clone(), self.data.len(), &self.device)?;
        self.refresh_prior()?;
        let v = Var::from_tensor(&self.prior_factor()?.l_inv.matmul(&mu)?)?;
        self.adam.grow(&self.v, &v)?;
        self.adam.grow(&self.log_s, &log_s)?;
        self.v = v;
        self.log_s = log_s;
        Ok(())
    }

    /// Runs `iterations` of doubly-stochastic VI with Adam, the step size decaying geometrically
    /// from `learning_rate` to `final_learning_rate_fraction` of it over the call.
    ///
    /// # Errors
    /// [`LearnerError::Numerical`] if a factorisation fails.
    pub fn fit(&mut self, iterations: usize) -> Result<(), LearnerError> {
        let top = self.config.learning_rate;
        let decay = self.config.final_learning_rate_fraction.clamp(1e-6, 1.0);
        for k in 0..iterations {
            let progress = k as f64 / iterations.saturating_sub(1).max(1) as f64;
            self.adam.set_learning_rate(top * decay.powf(progress));
            let refresh = self.iterations.is_multiple_of(self.config.prior_refresh);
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

    fn draw_batch(&mut self) -> Vec<usize> {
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

    fn draw_eps(&mut self, batch: usize) -> Vec<f64> {
        (0..self.config.latent_samples * batch * self.config.latent_dims)
            .map(|_| self.rng.sample(StandardNormal))
            .collect()
    }

    /// `K_t` of the sample times, with white noise, for a given log lengthscale tensor.
    fn time_covariance(&self, log_lengthscale: &Tensor) -> candle_core::Result<Tensor> {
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
    fn refresh_prior(&mut self) -> Result<(), LearnerError> {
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

    fn prior_factor(&self) -> Result<&PriorFactor, LearnerError> {
        self.prior
            .as_ref()
            .ok_or_else(|| model_error("the time prior has not been factored"))
    }

    /// The latent means `μ = L_t v` `[N, Q]` (in the graph).
    fn latent_means(&self) -> Result<Tensor, LearnerError> {
        Ok(self.prior_factor()?.l.matmul(self.v.as_tensor())?)
    }

    /// `∂ KL(q(X) ‖ p(X)) / ∂ log ℓ_t`, from the cached factor: with `E = ∂K_t/∂ log ℓ_t`
    /// (`k_SE ⊙ d²/ℓ²`), `α = K_t⁻¹ μ` and `σ_n = Σ_q s_nq`, it is
    /// `½ Σ_ij [Q K_t⁻¹ − K_t⁻¹ diag(σ) K_t⁻¹ − α αᵀ]_ij E_ij`.
    fn time_lengthscale_gradient(&self) -> Result<f64, LearnerError> {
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
    fn kl_latent(&self, refresh: bool) -> Result<(Tensor, Tensor), LearnerError> {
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

    fn elbo_graph(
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
        let mu_b = self
            .prior_factor()?
            .l
            .index_select(&index, 0)?
            .matmul(self.v.as_tensor())?;
        let sd_b = (self.log_s.index_select(&index, 0)? * 0.5)?.exp()?;
        let eps = Tensor::from_vec(eps.to_vec(), (j * b, q), &self.device)?;
        let x = if j == 1 {
            (mu_b + sd_b.mul(&eps)?)?
        } else {
            mu_b.repeat((j, 1))?.add(&sd_b.repeat((j, 1))?.mul(&eps)?)?
        };
        let factors = self.svgp.factors()?;
        let f = self.svgp.marginals_with(&factors, &x)?;
        // Targets and mask of the batch, `[D, J·B]`, gathered on the host. Unobserved targets
        // are selected away here, before any arithmetic: whatever the data holds in those slots
        // (NaN included) cannot reach the ELBO or its gradient.
        let mut y_host = Vec::with_capacity(dims * j * b);
        let mut mask_host = Vec::with_capacity(dims * j * b);
        for d in 0..dims {
            for _ in 0..j {
                for &i in batch {
                    let observed = self.data.mask[i * dims + d] > 0.0;
                    y_host.push(if observed {
                        self.data.y[i * dims + d]
                    } else {
                        0.0
                    });
                    mask_host.push(if observed { 1.0 } else { 0.0 });
                }
            }
        }
        let y_b = Tensor::from_vec(y_host, (dims, j * b), &self.device)?;
        let mask_b = Tensor::from_vec(mask_host, (dims, j * b), &self.device)?;
        let noise = self.log_noise.exp()?.unsqueeze(1)?;
        let squared = ((y_b - &f.mean)?.sqr()? + &f.var)?;
        let log_lik = (squared.broadcast_div(&noise)? * -0.5)?
            .broadcast_sub(&(self.log_noise.unsqueeze(1)? * 0.5)?)?
            .affine(1.0, -0.5 * (2.0 * std::f64::consts::PI).ln())?;
        let log_lik = ((log_lik * mask_b)?.sum_all()? * (n as f64 / b as f64 / j as f64))?;
        let kl_u = self.svgp.kl_with(&factors)?;
        let (kl_x, l_time) = self.kl_latent(refresh)?;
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

    fn safety_penalty(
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
        // K_t⁻¹ μ = L_t⁻ᵀ v.
        let alpha = solve_lower_transposed(l_time, self.v.as_tensor())?;
        let x_anchor = k_star.matmul(&alpha)?;
        let f = self.svgp.marginals_with(factors, &x_anchor)?;
        let target = Tensor::from_vec(target, (dims, g), &self.device)?;
        let mask = Tensor::from_vec(mask, (dims, g), &self.device)?;
        let epsilon = Tensor::from_vec(epsilon, (dims, 1), &self.device)?;
        let deviation = (f.mean - target)?.abs()?.broadcast_maximum(&epsilon)?;
        Ok(((deviation * mask)?.sum_all()? * term.lambda)?)
    }

    /// The latent posterior at scaled times: means and variances, row-major `[T, Q]`.
    fn latent_posterior(&self, times: &[f64]) -> Result<(Vec<f64>, Vec<f64>), LearnerError> {
        let n = self.len();
        let t = times.len();
        let log_ls = self.log_time_lengthscale.as_tensor().detach();
        // `L_t⁻¹`: the cached one is current (ℓ_t only moves in refresh steps, after each of
        // which the cache is rebuilt); otherwise factor now.
        let l_inv = self.prior_factor()?.l_inv.clone();
        let t_star = Tensor::from_vec(times.to_vec(), (t, 1), &self.device)?;
        let k_star = rbf(
            &t_star,
            &self.times.reshape((n, 1))?,
            &log_ls,
            &Tensor::zeros(1, DType::F64, &self.device)?,
        )?;
        // B = L⁻¹ k*ᵀ, C = K⁻¹ k*ᵀ = L⁻ᵀ B.
        let b = l_inv.matmul(&k_star.t()?)?;
        let c = l_inv.t()?.matmul(&b)?;
        let mean = b.t()?.matmul(&self.v.as_tensor().detach())?;
        let s = self.log_s.as_tensor().detach().exp()?;
        let spread = c.sqr()?.t()?.matmul(&s)?;
        let var = spread.broadcast_add(&b.sqr()?.sum(0)?.neg()?.affine(1.0, 1.0)?.unsqueeze(1)?)?;
        let var = var.maximum(1e-10)?;
        Ok((
            mean.flatten_all()?.to_vec1()?,
            var.flatten_all()?.to_vec1()?,
        ))
    }

    /// Mean and variance of every PDP at each time (s), in PDP units.
    ///
    /// The latent point at each time is the GP conditional; the PDPs' moments under it are
    /// computed by Gauss–Hermite quadrature.
    ///
    /// # Errors
    /// [`LearnerError::Model`] for a time that is not finite; numerical failures.
    pub fn predict(&self, times: &[f64]) -> Result<Prediction, LearnerError> {
        if let Some(t) = times.iter().find(|t| !t.is_finite()) {
            return Err(model_error(format!("prediction time {t} is not finite")));
        }
        let scaled: Vec<f64> = times
            .iter()
            .map(|t| t / self.space.episode_duration)
            .collect();
        let (mean_x, var_x) = self.latent_posterior(&scaled)?;
        let q = self.config.latent_dims;
        let dims = self.space.dims();
        let (nodes, weights) = gauss_hermite_product(self.config.quadrature_points, q);
        let g = weights.len();
        let factors = self.svgp.factors()?.detach();
        let mut prediction = Prediction {
            mean: Vec::with_capacity(times.len()),
            var: Vec::with_capacity(times.len()),
        };
        let chunk = (4096 / g).max(1);
        for start in (0..times.len()).step_by(chunk) {
            let end = (start + chunk).min(times.len());
            let mut points = Vec::with_capacity((end - start) * g * q);
            for i in start..end {
                for k in 0..g {
                    for d in 0..q {
                        let sd = var_x[i * q + d].sqrt();
                        points.push(mean_x[i * q + d] + sd * nodes[k * q + d]);
                    }
                }
            }
            let x = Tensor::from_vec(points, ((end - start) * g, q), &self.device)?;
            let f = self.svgp.marginals_with(&factors, &x)?;
            let mean: Vec<f64> = f.mean.detach().flatten_all()?.to_vec1()?;
            let var: Vec<f64> = f.var.detach().flatten_all()?.to_vec1()?;
            let width = (end - start) * g;
            for i in 0..end - start {
                let mut row_mean = Vec::with_capacity(dims);
                let mut row_var = Vec::with_capacity(dims);
                for d in 0..dims {
                    let (mut m1, mut m2, mut v) = (0.0, 0.0, 0.0);
                    let at = d * width + i * g;
                    for ((w, m), v2) in weights.iter().zip(&mean[at..at + g]).zip(&var[at..at + g])
                    {
                        m1 += w * m;
                        m2 += w * m * m;
                        v += w * v2.max(0.0);
                    }
                    let total = (v + (m2 - m1 * m1).max(0.0)) * self.standardizer.scale[d].powi(2);
                    row_mean.push(self.standardizer.inverse(d, m1));
                    row_var.push(total);
                }
                prediction.mean.push(row_mean);
                prediction.var.push(row_var);
            }
        }
        Ok(prediction)
    }

    /// The learned likelihood noise variances, in PDP units squared.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn noise_variances(&self) -> Result<Vec<f64>, LearnerError> {
        let v: Vec<f64> = self.log_noise.exp()?.to_vec1()?;
        Ok(v.iter()
            .zip(&self.standardizer.scale)
            .map(|(v, s)| v * s * s)
            .collect())
    }

    /// The learned time lengthscale, in seconds.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn time_lengthscale(&self) -> Result<f64, LearnerError> {
        Ok(self.log_time_lengthscale.exp()?.to_vec1::<f64>()?[0] * self.space.episode_duration)
    }
}

/// The cached factorisation of `K_t = k_SE(t, t'; ℓ_t) + (σ_w² + jitter) I` (no gradients).
fn factor_time_prior(
    times: &Tensor,
    log_lengthscale: f64,
    config: &GplvmConfig,
    device: &Device,
) -> Result<PriorFactor, LearnerError> {
    let n = times.dim(0)?;
    let t = times.reshape((n, 1))?;
    let k = rbf(
        &t,
        &t,
        &Tensor::new(&[log_lengthscale], device)?,
        &Tensor::zeros(1, DType::F64, device)?,
    )?;
    let k =
        (k + (Tensor::eye(n, DType::F64, device)? * (config.latent_white_noise + config.jitter))?)?;
    let l = cholesky(&k)?;
    let l_inv = solve_lower(&l, &Tensor::eye(n, DType::F64, device)?)?;
    let diag_inverse = l_inv.sqr()?.sum(0)?;
    let log_det = 2.0 * diagonal(&l)?.log()?.sum_all()?.to_scalar::<f64>()?;
    Ok(PriorFactor {
        l,
        l_inv,
        diag_inverse,
        log_det,
    })
}

/// The diagonal of the last two dims of a square tensor.
fn diagonal(l: &Tensor) -> candle_core::Result<Tensor> {
    let n = l.dim(D::Minus1)?;
    l.broadcast_mul(&Tensor::eye(n, DType::F64, l.device())?)?
        .sum(D::Minus1)
}

/// Latent means from PCA of the (interpolated) standardised targets, each column scaled to
/// unit variance. Row-major `N × Q`.
fn pca_latents(data: &Dataset, q: usize) -> Vec<f64> {
    let (n, dims) = (data.len(), data.dims);
    let filled = data.interpolated();
    let y = DMatrix::from_row_slice(n, dims, &filled);
    let mean = y.row_mean();
    let centred = DMatrix::from_fn(n, dims, |r, c| y[(r, c)] - mean[c]);
    let cov = centred.transpose() * &centred / (n.max(2) - 1) as f64;
    let eigen = SymmetricEigen::new(cov);
    let mut order: Vec<usize> = (0..dims).collect();
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let mut out = vec![0.0; n * q];
    for (k, &component) in order.iter().take(q).enumerate() {
        let v = eigen.eigenvectors.column(component);
        let scores: Vec<f64> = (0..n).map(|r| centred.row(r).dot(&v.transpose())).collect();
        let sd = (scores.iter().map(|s| s * s).sum::<f64>() / n.max(1) as f64).sqrt();
        for r in 0..n {
            out[r * q + k] = if sd > 1e-9 { scores[r] / sd } else { 0.0 };
        }
    }
    // Fewer components than Q (a PDP never observed): fill with a deterministic spread in time.
    for k in order.len().min(q)..q {
        for r in 0..n {
            out[r * q + k] = 2.0 * data.times[r] - 1.0;
        }
    }
    out
}

/// `m` inducing points spread over the latent means: farthest-point sampling, topped up with
/// jittered copies when there are fewer samples than points.
fn spread_points(x: &[f64], n: usize, q: usize, m: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let point = |i: usize| &x[i * q..(i + 1) * q];
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(u, v)| (u - v).powi(2)).sum::<f64>();
    let mut chosen: Vec<usize> = vec![0];
    let mut nearest: Vec<f64> = (0..n).map(|i| dist(point(i), point(0))).collect();
    while chosen.len() < m.min(n) {
        let (next, _) =
            nearest.iter().enumerate().fold(
                (0, -1.0),
                |best, (i, &d)| if d > best.1 { (i, d) } else { best },
            );
        chosen.push(next);
        for (i, d) in nearest.iter_mut().enumerate() {
            *d = d.min(dist(point(i), point(next)));
        }
    }
    let mut out: Vec<f64> = chosen.iter().flat_map(|&i| point(i).to_vec()).collect();
    while out.len() < m * q {
        let base = chosen[(out.len() / q) % chosen.len()];
        for v in point(base) {
            let jitter: f64 = rng.sample(StandardNormal);
            out.push(v + 0.3 * jitter);
        }
    }
    out
}

/// Linear-mean weights fitted by ridge regression of each PDP's observed targets on the initial
/// latent means. Row-major `Q × D`.
fn ridge_linear_mean(data: &Dataset, x0: &[f64], q: usize) -> Vec<f64> {
    let (n, dims) = (data.len(), data.dims);
    let mut w = vec![0.0; q * dims];
    for d in 0..dims {
        let rows: Vec<usize> = (0..n).filter(|&i| data.mask[i * dims + d] > 0.0).collect();
        let x = DMatrix::from_fn(rows.len(), q, |r, c| x0[rows[r] * q + c]);
        let y = DMatrix::from_fn(rows.len(), 1, |r, _| data.y[rows[r] * dims + d]);
        let lhs = x.transpose() * &x + DMatrix::identity(q, q);
        if let Some(chol) = lhs.cholesky() {
            let solution = chol.solve(&(x.transpose() * y));
            for k in 0..q {
                w[k * dims + d] = solution[(k, 0)];
            }
        }
    }
    w
}

/// Whitened inducing means fitted by ridge regression of the observed targets (less the linear
/// mean) on the initial latent means: `m_d = (A W_d Aᵀ + η I)⁻¹ A W_d r_d`,
/// `A = Lz⁻¹ K(Z, X0)`. Row-major `D × M`.
fn ridge_inducing_means(
    data: &Dataset,
    x0: &[f64],
    z0: &[f64],
    linear: &[f64],
    q: usize,
    noise: f64,
    jitter: f64,
) -> Result<Vec<f64>, LearnerError> {
    let (n, dims) = (data.len(), data.dims);
    let m = z0.len() / q;
    let k = |a: &[f64], b: &[f64]| {
        (-0.5 * a.iter().zip(b).map(|(u, v)| (u - v).powi(2)).sum::<f64>()).exp()
    };
    let kzz = DMatrix::from_fn(m, m, |r, c| {
        k(&z0[r * q..(r + 1) * q], &z0[c * q..(c + 1) * q]) + if r == c { jitter } else { 0.0 }
    });
    let kzx = DMatrix::from_fn(m, n, |r, c| {
        k(&z0[r * q..(r + 1) * q], &x0[c * q..(c + 1) * q])
    });
    let lz = nalgebra::Cholesky::new(kzz)
        .ok_or_else(|| model_error("initial inducing covariance is not positive definite"))?;
    let a = lz
        .l()
        .solve_lower_triangular(&kzx)
        .ok_or_else(|| model_error("singular inducing factor"))?;
    let mut out = Vec::with_capacity(dims * m);
    for d in 0..dims {
        let w = DMatrix::from_fn(n, 1, |r, _| data.mask[r * dims + d]);
        let aw = DMatrix::from_fn(m, n, |r, c| a[(r, c)] * w[(c, 0)]);
        let yd = DMatrix::from_fn(n, 1, |r, _| {
            let linear_part: f64 = (0..q).map(|k| x0[r * q + k] * linear[k * dims + d]).sum();
            data.y[r * dims + d] - linear_part
        });
        let lhs = &aw * a.transpose() + DMatrix::identity(m, m) * noise;
        let rhs = &aw * yd;
        let solution = lhs
            .cholesky()
            .ok_or_else(|| model_error("ridge system is not positive definite"))?
            .solve(&rhs);
        out.extend(solution.iter().copied());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn samples() -> Vec<Sample> {
        (0..6)
            .map(|i| {
                let t = i as f64;
                let mut targets = BTreeMap::new();
                targets.insert(0, (t * 0.7).sin());
                if i % 2 == 0 {
                    targets.insert(1, (t * 0.7).cos());
                }
                if i % 3 == 0 {
                    targets.insert(2, t * 0.1);
                }
                Sample { t, targets }
            })
            .collect()
    }

    #[test]
    fn the_closed_form_time_lengthscale_gradient_matches_finite_differences() {
        let space = PdpSpace::unbounded(3, 10.0);
        let mut sut = Gplvm::new(&space, &samples(), GplvmConfig::default()).unwrap();
        sut.fit(30).unwrap();
        let batch: Vec<usize> = (0..sut.len()).collect();
        let eps = vec![0.0; batch.len() * 2];
        let kl_at = |sut: &mut Gplvm, log_ls: f64| {
            let mut p = sut.params().unwrap();
            p.log_time_lengthscale = log_ls;
            sut.set_params(&p).unwrap();
            sut.elbo_terms(&batch, &eps).unwrap().kl_latent
        };
        let at = sut.params().unwrap().log_time_lengthscale;
        let h = 1e-5;
        let numeric = (kl_at(&mut sut, at + h) - kl_at(&mut sut, at - h)) / (2.0 * h);
        kl_at(&mut sut, at);
        sut.refresh_prior().unwrap();
        let analytic = sut.time_lengthscale_gradient().unwrap();
        assert!(
            (numeric - analytic).abs() < 1e-5 * (1.0 + numeric.abs()),
            "{numeric} vs {analytic}"
        );
    }

    #[test]
    fn values_in_unobserved_slots_change_nothing_not_even_nan() {
        let space = PdpSpace::unbounded(3, 10.0);
        let mut sut = Gplvm::new(&space, &samples(), GplvmConfig::default()).unwrap();
        let batch: Vec<usize> = (0..sut.len()).collect();
        let eps: Vec<f64> = (0..batch.len() * 2)
            .map(|i| (i as f64 * 0.9).sin())
            .collect();
        let clean = sut.elbo_terms(&batch, &eps).unwrap();
        for poison in [f64::NAN, 1e300, -7.0] {
            let y: Vec<f64> = sut
                .data
                .y
                .iter()
                .zip(&sut.data.mask)
                .map(|(&y, &m)| if m > 0.0 { y } else { poison })
                .collect();
            sut.data.y = y;
            let poisoned = sut.elbo_terms(&batch, &eps).unwrap();
            assert_eq!(
                poisoned.elbo.to_bits(),
                clean.elbo.to_bits(),
                "poison {poison}"
            );
            let batch_elbo = sut.elbo_graph(&batch, &eps, true).unwrap().0;
            let grads = batch_elbo.backward().unwrap();
            let g = grads
                .get(sut.v.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f64>()
                .unwrap();
            assert!(
                g.iter().all(|v| v.is_finite()),
                "poison {poison} reached the gradient"
            );
        }
    }
}
