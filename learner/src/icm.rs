//! The multitask GP the GPLVM is measured against, and starts from: the intrinsic
//! coregionalisation model (ICM, Bonilla et al. 2008; GPyTorch's Hadamard multitask GP).
//!
//! `cov(f_i(t), f_j(t')) = B_ij k_SE(t, t'; ℓ)`, `B = W Wᵀ + diag(κ)` with `W` of rank `R`;
//! each PDP's targets have their own Gaussian noise. Equivalently `f_i(t) = Σ_r W_ir u_r(t) +
//! √κ_i v_i(t)` with `u_r`, `v_i` independent unit GPs on time: `R` shared latent functions
//! mixed linearly, plus a part of each PDP of its own. Exact inference on the observed entries
//! only (an unobserved entry is not in the covariance at all); `ℓ`, `W`, `κ` and the noises are
//! fitted by maximising the log marginal likelihood with Adam. Units: standardised targets
//! ([`crate::data::Standardizer`]), times scaled by the episode duration.

use candle_core::{DType, Device, Tensor, Var};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::data::{Dataset, PrincipalComponents, Standardizer};
use crate::feedback::Sample;
use crate::ops::{cholesky, solve_lower, solve_lower_transposed};
use crate::space::PdpSpace;
use crate::svgp::rbf;
use crate::{LearnerError, Prediction};
use auc_numerics::{Adam, AdamConfig};

/// Settings of the ICM fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IcmConfig {
    /// Rank `R` of `W`.
    pub rank: usize,
    /// Adam steps on the negative log marginal likelihood.
    pub iterations: usize,
    /// Adam's step size.
    pub learning_rate: f64,
    /// Initial time lengthscale, as a fraction of the episode.
    pub time_lengthscale: f64,
    /// Initial noise variance (standardised units).
    pub noise: f64,
    /// Initial `κ` (standardised units).
    pub kappa: f64,
    /// Added to the covariance's diagonal.
    pub jitter: f64,
    /// Whether `κ` is fitted (else held at `kappa`: the shared functions then carry what the
    /// PDPs have in common and more).
    pub learn_kappa: bool,
    /// Whether each PDP's targets have their own noise variance (else one for all, as
    /// GPyTorch's `GaussianLikelihood` in `scripts/bench_gplvm.py`).
    pub noise_per_pdp: bool,
    /// Variance of a zero-mean Gaussian prior on each entry of `W` (standardised units), fitted
    /// as a MAP estimate; 0: none (maximum marginal likelihood, GPyTorch's).
    pub mixing_prior_variance: f64,
}

impl Default for IcmConfig {
    fn default() -> Self {
        // GPyTorch's recipe in `scripts/bench_gplvm.py`: rank 2, 300 Adam steps at 0.05.
        Self {
            rank: 2,
            iterations: 300,
            learning_rate: 0.05,
            time_lengthscale: 0.1,
            noise: 0.01,
            kappa: 0.1,
            jitter: 1e-6,
            learn_kappa: true,
            mixing_prior_variance: 0.0,
            noise_per_pdp: true,
        }
    }
}

/// The fitted hyperparameters, in standardised units and scaled time.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IcmParams {
    /// Time lengthscale (fraction of the episode).
    pub time_lengthscale: f64,
    /// `W`, row-major `D × R`.
    pub w: Vec<f64>,
    /// `κ` `[D]`.
    pub kappa: Vec<f64>,
    /// Noise variances `[D]`.
    pub noise: Vec<f64>,
}

/// A fitted ICM.
#[derive(Debug)]
pub struct Icm {
    standardizer: Standardizer,
    duration: f64,
    dims: usize,
    rank: usize,
    /// Scaled times and PDPs of the observed entries.
    times: Vec<f64>,
    tasks: Vec<usize>,
    params: IcmParams,
    /// Factor of the observed entries' covariance, with noise.
    l: DMatrix<f64>,
    /// `K⁻¹ y`.
    alpha: DMatrix<f64>,
    log_marginal_likelihood: f64,
}

/// The observed entries of `data`, sample by sample and PDP by PDP: their times, PDPs and
/// standardised targets.
fn observed_entries(data: &Dataset) -> (Vec<f64>, Vec<usize>, Vec<f64>) {
    let dims = data.dims;
    let (mut times, mut tasks, mut y) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..data.len() {
        for d in 0..dims {
            if data.mask[i * dims + d] > 0.0 {
                times.push(data.times[i]);
                tasks.push(d);
                y.push(data.y[i * dims + d]);
            }
        }
    }
    (times, tasks, y)
}

impl IcmParams {
    /// The hyperparameters the fitted variables `[log ℓ, W, log κ, log σ²]` hold, the noise
    /// given for each of `dims` PDPs.
    fn of([log_ls, w, log_kappa, log_noise]: [&Var; 4], dims: usize) -> candle_core::Result<Self> {
        let detach = |v: &Var| v.as_tensor().detach();
        Ok(Self {
            time_lengthscale: detach(log_ls).exp()?.to_vec1::<f64>()?[0],
            w: detach(w).flatten_all()?.to_vec1()?,
            kappa: detach(log_kappa).exp()?.to_vec1()?,
            noise: detach(log_noise)
                .exp()?
                .broadcast_as(dims)?
                .contiguous()?
                .to_vec1()?,
        })
    }
}

impl Icm {
    /// Fits the model to `samples` (exact marginal likelihood, observed entries only).
    ///
    /// # Errors
    /// [`LearnerError::Model`] for no samples or a rank of 0; numerical failures.
    pub fn fit(
        space: &PdpSpace,
        samples: &[Sample],
        config: &IcmConfig,
    ) -> Result<Self, LearnerError> {
        space.validate()?;
        if samples.is_empty() {
            return Err(LearnerError::Model(
                "at least one feedback sample is needed".into(),
            ));
        }
        for s in samples {
            s.validate(space)?;
        }
        let standardizer = Standardizer::fit(samples, space);
        let data = Dataset::new(samples, &standardizer, space.episode_duration);
        Self::fit_data(&data, standardizer, space.episode_duration, config)
    }

    /// Fits the model to data already standardised by `standardizer` (times scaled by
    /// `duration`).
    ///
    /// # Errors
    /// [`LearnerError::Model`] for no data or a rank of 0; numerical failures.
    pub fn fit_data(
        data: &Dataset,
        standardizer: Standardizer,
        duration: f64,
        config: &IcmConfig,
    ) -> Result<Self, LearnerError> {
        if config.rank == 0 {
            return Err(LearnerError::Model(
                "the ICM's rank must be at least 1".into(),
            ));
        }
        let dims = data.dims;
        let rank = config.rank;
        let (times, tasks, y) = observed_entries(data);
        let n = y.len();
        if n == 0 {
            return Err(LearnerError::Model(
                "the ICM needs at least one observed target".into(),
            ));
        }
        let device = Device::Cpu;
        let t = Tensor::from_vec(times.clone(), (n, 1), &device)?;
        let y_t = Tensor::from_vec(y.clone(), (n, 1), &device)?;
        // One-hot selection `S` `[n, D]`: `S B Sᵀ` are the entries' coregionalisations.
        let mut one_hot = vec![0.0; n * dims];
        for (k, &d) in tasks.iter().enumerate() {
            one_hot[k * dims + d] = 1.0;
        }
        let s = Tensor::from_vec(one_hot, (n, dims), &device)?;
        let eye = Tensor::eye(n, DType::F64, &device)?;
        let eye_d = Tensor::eye(dims, DType::F64, &device)?;

        let log_ls = Var::from_tensor(&Tensor::new(&[config.time_lengthscale.ln()], &device)?)?;
        let w = Var::from_tensor(&Tensor::from_vec(
            initial_mixing(data, rank, config.kappa),
            (dims, rank),
            &device,
        )?)?;
        let log_kappa = Var::from_tensor(&Tensor::full(config.kappa.ln(), dims, &device)?)?;
        let noises = if config.noise_per_pdp { dims } else { 1 };
        let log_noise = Var::from_tensor(&Tensor::full(config.noise.ln(), noises, &device)?)?;
        let mut adam = Adam::<f64>::new(
            &[&log_ls, &w, &log_kappa, &log_noise],
            AdamConfig {
                learning_rate: config.learning_rate,
                ..AdamConfig::default()
            },
        );
        let zero = Tensor::zeros(1, DType::F64, &device)?;
        let negative_lml = |log_ls: &Tensor,
                            w: &Tensor,
                            log_kappa: &Tensor,
                            log_noise: &Tensor|
         -> candle_core::Result<(Tensor, Tensor)> {
            let b = (w.matmul(&w.t()?)? + eye_d.broadcast_mul(&log_kappa.exp()?.unsqueeze(0)?)?)?;
            let coregional = s.matmul(&b)?.matmul(&s.t()?)?;
            let k_t = rbf(&t, &t, log_ls, &zero)?;
            let noise = s.matmul(&log_noise.exp()?.broadcast_as(dims)?.unsqueeze(1)?)?;
            let k = ((coregional * k_t)?
                + eye.broadcast_mul(&(noise + config.jitter)?.broadcast_as((n, n))?)?)?;
            let l = cholesky(&k)?;
            let white = solve_lower(&l, &y_t)?;
            let log_det = (&l * &eye)?.sum(1)?.log()?.sum_all()?;
            let loss = ((white.sqr()?.sum_all()? * 0.5)? + log_det)?
                .affine(1.0, 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln())?;
            Ok((loss, l))
        };
        for _ in 0..config.iterations {
            let (loss, _) = negative_lml(
                log_ls.as_tensor(),
                w.as_tensor(),
                log_kappa.as_tensor(),
                log_noise.as_tensor(),
            )?;
            let loss = if config.mixing_prior_variance > 0.0 {
                (loss + (w.as_tensor().sqr()?.sum_all()? * (0.5 / config.mixing_prior_variance))?)?
            } else {
                loss
            };
            let mut grads = (loss / n as f64)?.backward()?;
            if !config.learn_kappa {
                grads.remove(log_kappa.as_tensor());
            }
            adam.step(&grads)?;
        }
        let detach = |v: &Var| v.as_tensor().detach();
        let (loss, l) = negative_lml(
            &detach(&log_ls),
            &detach(&w),
            &detach(&log_kappa),
            &detach(&log_noise),
        )?;
        let alpha = solve_lower_transposed(&l, &solve_lower(&l, &y_t)?)?;
        let to_matrix = |x: &Tensor| -> Result<DMatrix<f64>, LearnerError> {
            let (r, c) = x.dims2()?;
            Ok(DMatrix::from_row_slice(
                r,
                c,
                &x.flatten_all()?.to_vec1::<f64>()?,
            ))
        };
        let params = IcmParams::of([&log_ls, &w, &log_kappa, &log_noise], dims)?;
        Ok(Self {
            standardizer,
            duration,
            dims,
            rank,
            times,
            tasks,
            params,
            l: to_matrix(&l)?,
            alpha: to_matrix(&alpha)?,
            log_marginal_likelihood: -loss.to_scalar::<f64>()?,
        })
    }

    /// The fitted hyperparameters.
    pub fn params(&self) -> &IcmParams {
        &self.params
    }

    /// The standardisation the model was fitted in.
    pub fn standardizer(&self) -> &Standardizer {
        &self.standardizer
    }

    /// The log marginal likelihood at the fitted hyperparameters (standardised units).
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.log_marginal_likelihood
    }

    fn b(&self, i: usize, j: usize) -> f64 {
        let r = self.rank;
        let w = &self.params.w;
        let shared: f64 = (0..r).map(|k| w[i * r + k] * w[j * r + k]).sum();
        shared + if i == j { self.params.kappa[i] } else { 0.0 }
    }

    fn k_time(&self, a: f64, b: f64) -> f64 {
        let ls = self.params.time_lengthscale;
        (-0.5 * ((a - b) / ls).powi(2)).exp()
    }

    /// Mean and variance of every PDP at each time (s), in PDP units (the variance is the
    /// latent function's, without the targets' noise).
    ///
    /// # Errors
    /// [`LearnerError::Model`] for a time that is not finite.
    pub fn predict(&self, times: &[f64]) -> Result<Prediction, LearnerError> {
        if let Some(t) = times.iter().find(|t| !t.is_finite()) {
            return Err(LearnerError::Model(format!(
                "prediction time {t} is not finite"
            )));
        }
        let n = self.times.len();
        let mut mean = Vec::with_capacity(times.len());
        let mut var = Vec::with_capacity(times.len());
        for &time in times {
            let tau = time / self.duration;
            let mut row_mean = Vec::with_capacity(self.dims);
            let mut row_var = Vec::with_capacity(self.dims);
            for d in 0..self.dims {
                let k_star = DMatrix::from_fn(n, 1, |k, _| {
                    self.b(d, self.tasks[k]) * self.k_time(tau, self.times[k])
                });
                let m = k_star.dot(&self.alpha);
                let v = self
                    .l
                    .solve_lower_triangular(&k_star)
                    .map_or(0.0, |w| w.norm_squared());
                let scale = self.standardizer.scale[d];
                row_mean.push(self.standardizer.inverse(d, m));
                row_var.push((self.b(d, d) - v).max(0.0) * scale * scale);
            }
            mean.push(row_mean);
            var.push(row_var);
        }
        Ok(Prediction { mean, var })
    }

    /// Posterior means of the `R` shared latent functions `u_r` at scaled times (row-major
    /// `[T, R]`).
    pub fn latent_means(&self, scaled_times: &[f64]) -> Vec<f64> {
        let columns: Vec<Vec<f64>> = (0..self.rank)
            .map(|r| self.posterior_mean(IcmPart::Shared(r), scaled_times))
            .collect();
        interleave(&columns, scaled_times.len())
    }

    /// Posterior means of the private parts `v_d` at scaled times (row-major `[T, D]`).
    pub fn private_means(&self, scaled_times: &[f64]) -> Vec<f64> {
        let columns: Vec<Vec<f64>> = (0..self.dims)
            .map(|d| self.posterior_mean(IcmPart::Private(d), scaled_times))
            .collect();
        interleave(&columns, scaled_times.len())
    }

    /// Posterior variances of the shared latent functions at scaled times (row-major `[T, R]`).
    pub fn latent_variances(&self, scaled_times: &[f64]) -> Vec<f64> {
        let columns: Vec<Vec<f64>> = (0..self.rank)
            .map(|r| {
                scaled_times
                    .iter()
                    .map(|&t| self.posterior_covariance(IcmPart::Shared(r), &[t])[(0, 0)].max(0.0))
                    .collect()
            })
            .collect();
        interleave(&columns, scaled_times.len())
    }

    /// The weights `c_k` of each observed entry in a latent function `g = Σ c_k`-weighted
    /// combination: `cov(g(τ), y_k) = c_k k(τ, τ_k)`. For the shared function `u_r` they are
    /// `W_{d_k r}`; for PDP `d`'s private part `v_d`, `√κ_d [d_k = d]`.
    pub fn weights(&self, part: IcmPart) -> Vec<f64> {
        self.tasks
            .iter()
            .map(|&d| match part {
                IcmPart::Shared(r) => self.params.w[d * self.rank + r],
                IcmPart::Private(p) if p == d => self.params.kappa[d].sqrt(),
                IcmPart::Private(_) => 0.0,
            })
            .collect()
    }

    /// Posterior mean of a unit latent function at scaled times: `Σ_k c_k k(τ, τ_k) α_k`.
    pub fn posterior_mean(&self, part: IcmPart, scaled_times: &[f64]) -> Vec<f64> {
        let c = self.weights(part);
        scaled_times
            .iter()
            .map(|&tau| {
                (0..self.times.len())
                    .map(|k| c[k] * self.k_time(tau, self.times[k]) * self.alpha[(k, 0)])
                    .sum()
            })
            .collect()
    }

    /// Posterior covariance of a unit latent function at scaled times `z`:
    /// `k(z, z') − c(z)ᵀ K⁻¹ c(z')` with `c(z)[k] = c_k k(z, τ_k)`.
    pub fn posterior_covariance(&self, part: IcmPart, z: &[f64]) -> DMatrix<f64> {
        let weights = self.weights(part);
        let n = self.times.len();
        let c = DMatrix::from_fn(n, z.len(), |k, j| {
            weights[k] * self.k_time(z[j], self.times[k])
        });
        let w = self
            .l
            .solve_lower_triangular(&c)
            .unwrap_or_else(|| DMatrix::zeros(n, z.len()));
        let prior = DMatrix::from_fn(z.len(), z.len(), |a, b| self.k_time(z[a], z[b]));
        prior - w.transpose() * w
    }
}

/// Columns `[K][T]` as a row-major `[T, K]` matrix.
fn interleave(columns: &[Vec<f64>], rows: usize) -> Vec<f64> {
    (0..rows)
        .flat_map(|i| columns.iter().map(move |c| c[i]))
        .collect()
}

/// One of the ICM's unit latent functions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IcmPart {
    /// The shared function `u_r`.
    Shared(usize),
    /// PDP `d`'s private part `v_d`.
    Private(usize),
}

/// `W`'s starting point: the leading `R` eigenvectors of the targets' correlation (missing
/// targets interpolated in time), scaled so that `W Wᵀ + κ I` has about unit diagonal.
fn initial_mixing(data: &Dataset, rank: usize, kappa: f64) -> Vec<f64> {
    let dims = data.dims;
    let PrincipalComponents { eigen, order, .. } = data.principal_components();
    let mut w = vec![0.0; dims * rank];
    for (k, &component) in order.iter().take(rank).enumerate() {
        let scale = eigen.eigenvalues[component].max(1e-3).sqrt();
        for d in 0..dims {
            w[d * rank + k] = eigen.eigenvectors[(d, component)] * scale;
        }
    }
    // A rank above the PDPs' count: the extra columns start small and unequal.
    for k in dims.min(rank)..rank {
        for d in 0..dims {
            w[d * rank + k] = 0.1 * kappa.sqrt() * ((d + k) as f64).cos();
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{DURATION, Synthetic, space, truth};

    #[test]
    fn a_pdp_never_named_is_read_off_the_ones_named_through_the_coregionalisation() {
        // PDP 1 is PDP 0 scaled; PDP 1 observed only in the first half.
        let samples: Vec<Sample> = (0..30)
            .map(|i| {
                let t = DURATION * i as f64 / 30.0;
                let p = truth(t);
                let mut targets = std::collections::BTreeMap::new();
                targets.insert(0, p[0]);
                if t < DURATION / 2.0 {
                    targets.insert(1, 2.0 * p[0]);
                }
                Sample::new(t, targets)
            })
            .collect();
        let space = PdpSpace::unbounded(2, DURATION);
        let icm = Icm::fit(&space, &samples, &IcmConfig::default()).unwrap();
        let late: Vec<f64> = (0..10)
            .map(|i| DURATION * (0.6 + 0.03 * i as f64))
            .collect();
        let prediction = icm.predict(&late).unwrap();
        for (t, row) in late.iter().zip(&prediction.mean) {
            let want = 2.0 * truth(*t)[0];
            assert!(
                (row[1] - want).abs() < 0.15,
                "t = {t}: {} vs {want}",
                row[1]
            );
        }
    }

    #[test]
    fn its_trajectory_beats_independent_gps_on_sparse_synthetic_feedback() {
        let data = Synthetic::generate(11, 40);
        let grid: Vec<f64> = (0..=120).map(|i| DURATION * i as f64 / 120.0).collect();
        let icm = Icm::fit(&space(), &data.samples, &IcmConfig::default()).unwrap();
        let independent =
            crate::independent::IndependentGps::fit(&space(), &data.samples, 300).unwrap();
        let ours = Synthetic::trajectory_rmse(&grid, &icm.predict(&grid).unwrap().mean);
        let theirs = Synthetic::trajectory_rmse(&grid, &independent.predict(&grid).unwrap().mean);
        assert!(ours < theirs, "ICM {ours} vs independent {theirs}");
    }
}
