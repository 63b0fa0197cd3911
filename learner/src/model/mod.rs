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
//!
//! The code: `config` (the settings), `init` (building and initialising a model), `elbo` (the
//! objective and its training), `predict` (the latent posterior at any time and the PDP
//! prediction); this file holds the types and what the parts share.

mod config;
mod elbo;
mod init;
mod predict;

pub use config::{AnswerLikelihood, BandCalibration, GplvmConfig, Initialisation};

use candle_core::{D, DType, Device, Tensor, Var};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::LearnerError;
use crate::data::{Dataset, Standardizer};
use crate::feedback::Sample;
use crate::ops::{cholesky, solve_lower};
use crate::space::PdpSpace;
use crate::svgp::{Svgp, rbf};
use auc_numerics::Adam;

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
    pub anchors: Vec<SafetyAnchor>,
}

/// One anchor of the safety term: a time (s) and the safe value of each PDP there (`None` where
/// the safety model has no opinion).
pub type SafetyAnchor = (f64, Vec<Option<f64>>);

/// The ELBO and its parts, for one minibatch and one draw of `ε`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElboTerms {
    /// Scaled expected log-likelihood of the observed entries.
    pub expected_log_likelihood: f64,
    /// `KL(q(U) ‖ p(U))`, with a kernel per PDP plus the negative log hyperprior of its
    /// lengthscales (without its constant).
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
    /// Log ARD lengthscales `[Q]`, or `[D, Q]` with a kernel per PDP.
    pub log_lengthscales: Vec<f64>,
    /// Log signal variance.
    pub log_variance: f64,
    /// Log likelihood noise variances `[D]`.
    pub log_noise: Vec<f64>,
    /// Linear-mean weights `[Q, D]` (empty without a linear mean).
    pub linear_mean: Vec<f64>,
    /// The private GPs on time (empty without them): inducing times `[M_t]`, whitened means
    /// `[D, M_t]`, strict lower triangles `[D, M_t, M_t]` and log diagonals `[D, M_t]` of
    /// their square roots, log lengthscale `[1]`, log `κ` `[D]`.
    #[serde(default)]
    pub private: Vec<Vec<f64>>,
    /// The latent layer (empty without one): inducing times `[M_x]`, whitened means `[Q, M_x]`,
    /// strict lower triangles `[Q, M_x, M_x]`, log diagonals `[Q, M_x]`, log lengthscale `[1]`.
    #[serde(default)]
    pub layer: Vec<Vec<f64>>,
    /// The posterior over the linear mean's weights (empty without one): strict lower triangles
    /// `[D, Q, Q]` and log diagonals `[D, Q]` of its square roots.
    #[serde(default)]
    pub linear_posterior: Vec<Vec<f64>>,
    /// Per-PDP log signal variances `[D]` (empty unless each PDP has its own).
    #[serde(default)]
    pub log_output_scales: Vec<f64>,
}

fn time_gp_params(svgp: &Svgp) -> candle_core::Result<Vec<Vec<f64>>> {
    time_gp_vars(svgp)
        .iter()
        .map(|v| v.as_tensor().flatten_all()?.to_vec1::<f64>())
        .collect()
}

/// A GP on time's trainable parts, in the order [`GplvmParams`] lists them.
fn time_gp_vars(svgp: &Svgp) -> [&Var; 5] {
    [
        &svgp.z,
        &svgp.q_mu,
        &svgp.q_sqrt_raw,
        &svgp.q_sqrt_log_diag,
        &svgp.log_lengthscales,
    ]
}

/// The trainable variables of a GP on time with unit signal variance.
pub(crate) fn unit_time_gp_vars(svgp: &Svgp) -> Vec<&Var> {
    time_gp_vars(svgp).to_vec()
}

/// Puts `values` part by part into `vars` (both empty when the model has no such part).
fn put_parts(
    vars: &[&Var],
    name: &str,
    values: &[Vec<f64>],
    put: fn(&Var, &str, &[f64]) -> Result<(), LearnerError>,
) -> Result<(), LearnerError> {
    if values.len() != vars.len() {
        return Err(model_error(format!(
            "{name} needs {} parts, got {}",
            vars.len(),
            values.len()
        )));
    }
    for (k, (var, part)) in vars.iter().zip(values).enumerate() {
        put(var, &format!("{name} part {k}"), part)?;
    }
    Ok(())
}

/// Each PDP's private GP on time, `√κ_d h_d(t)`.
#[derive(Debug)]
pub(crate) struct PrivatePart {
    /// The unit GPs `h_d` (inputs: scaled time; its signal variance stays 1).
    pub svgp: Svgp,
    /// `log κ` `[D]`.
    pub log_kappa: Var,
}

impl PrivatePart {
    pub(crate) fn vars(&self) -> Vec<&Var> {
        let mut vars = unit_time_gp_vars(&self.svgp);
        vars.push(&self.log_kappa);
        vars
    }

    /// Means and variances `[D, N]` of `√κ_d h_d` at scaled times `t` (`[N, 1]`), and the
    /// factors (for the KL term).
    fn marginals(&self, t: &Tensor) -> candle_core::Result<(Tensor, Tensor, crate::svgp::Factors)> {
        let factors = self.svgp.factors()?;
        let h = self.svgp.marginals_with(&factors, t)?;
        let kappa = self.log_kappa.exp()?.unsqueeze(1)?;
        let mean = h.mean.broadcast_mul(&kappa.sqrt()?)?;
        let var = h.var.broadcast_mul(&kappa)?;
        Ok((mean, var, factors))
    }

    fn params(&self) -> candle_core::Result<Vec<Vec<f64>>> {
        let mut out = time_gp_params(&self.svgp)?;
        out.push(self.log_kappa.as_tensor().flatten_all()?.to_vec1()?);
        Ok(out)
    }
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
    private: Option<PrivatePart>,
    /// The sparse GP layer from time to the latent points, if the model has one.
    layer: Option<Svgp>,
    log_noise: Var,
    adam: Adam<f64>,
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
            private: match &self.private {
                Some(p) => p.params()?,
                None => Vec::new(),
            },
            layer: match &self.layer {
                Some(layer) => time_gp_params(layer)?,
                None => Vec::new(),
            },
            linear_posterior: match &self.svgp.linear_posterior {
                Some(p) => vec![flat(&p.raw)?, flat(&p.log_diag)?],
                None => Vec::new(),
            },
            log_output_scales: match &self.svgp.log_output_scales {
                Some(v) => flat(v)?,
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
        let private: Vec<&Var> = match &self.private {
            Some(p) => p.vars(),
            None => Vec::new(),
        };
        put_parts(&private, "private", &params.private, put)?;
        let layer: Vec<&Var> = match &self.layer {
            Some(layer) => unit_time_gp_vars(layer),
            None => Vec::new(),
        };
        put_parts(&layer, "layer", &params.layer, put)?;
        let linear_posterior: Vec<&Var> = match &self.svgp.linear_posterior {
            Some(p) => vec![&p.raw, &p.log_diag],
            None => Vec::new(),
        };
        put_parts(
            &linear_posterior,
            "linear_posterior",
            &params.linear_posterior,
            put,
        )?;
        match &self.svgp.log_output_scales {
            Some(v) => put(v, "log_output_scales", &params.log_output_scales)?,
            None if !params.log_output_scales.is_empty() => {
                return Err(model_error(
                    "log_output_scales given, but the PDPs share one signal variance",
                ));
            }
            None => {}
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
        self.data.extend_superseding(
            samples,
            &self.standardizer,
            (self.space.episode_duration, self.config.supersede_window),
        );
        self.times = Tensor::from_vec(self.data.times.clone(), self.data.len(), &self.device)?;
        self.refresh_prior()?;
        let v = Var::from_tensor(&self.prior_factor()?.l_inv.matmul(&mu)?)?;
        self.adam.grow(&self.v, &v)?;
        self.adam.grow(&self.log_s, &log_s)?;
        self.v = v;
        self.log_s = log_s;
        Ok(())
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

#[cfg(test)]
mod tests;
