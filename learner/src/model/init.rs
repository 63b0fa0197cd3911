//! Building a model on its first samples and initialising it.

use candle_core::{DType, Device, Tensor, Var};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::{
    Gplvm, GplvmConfig, Initialisation, PrivatePart, factor_time_prior, model_error,
    unit_time_gp_vars,
};
use crate::LearnerError;
use crate::data::{Dataset, PrincipalComponents, Standardizer};
use crate::feedback::Sample;
use crate::icm::{Icm, IcmConfig, IcmPart};
use crate::space::PdpSpace;
use crate::svgp::Svgp;
use auc_numerics::{Adam, AdamConfig};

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
        let (standardizer, data) = prepare(space, samples, &config)?;
        let dims = space.dims();
        let q = config.latent_dims;
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let start = Start::of(&data, &standardizer, space, &config)?;
        let layer = if config.latent_inducing > 0 {
            Some(latent_layer(
                start.icm.as_ref(),
                &data,
                &start.x0,
                start.time_lengthscale,
                &config,
                &device,
            )?)
        } else {
            None
        };
        let private = if config.private_inducing > 0 {
            Some(private_part(
                start.icm.as_ref(),
                dims,
                start.time_lengthscale,
                &config,
                &device,
            )?)
        } else {
            None
        };
        let offset = start.private_offset(private.is_some(), &data, dims);
        let z0 = spread_points(&start.x0, data.len(), q, config.inducing, &mut rng);
        let mut svgp = shared_gp(&data, &start, (&z0, &offset), &config, &device)?;

        let n = data.len();
        let times = Tensor::from_vec(data.times.clone(), n, &device)?;
        let prior = factor_time_prior(&times, start.time_lengthscale.ln(), &config, &device)?;
        let v = Var::from_tensor(&prior.l_inv.matmul(&Tensor::from_vec(
            start.x0.clone(),
            (n, q),
            &device,
        )?)?)?;
        let log_s = Var::from_tensor(&Tensor::from_vec(start.log_s(&data, q), (n, q), &device)?)?;
        let log_time_lengthscale =
            Var::from_tensor(&Tensor::new(&[start.time_lengthscale.ln()], &device)?)?;
        let log_noise = start.log_noise(&config, dims);
        if config.linear_mean && config.linear_prior_variance > 0.0 {
            let noises: Vec<f64> = log_noise.iter().map(|v| v.exp()).collect();
            let log_diag = linear_posterior_log_diag(
                &data,
                &start.x0,
                q,
                &noises,
                config.linear_prior_variance,
            );
            svgp = svgp.with_linear_posterior(
                &Tensor::from_vec(log_diag, (dims, q), &device)?,
                config.linear_prior_variance,
            )?;
        }
        let log_noise = Var::from_tensor(&Tensor::from_vec(log_noise, dims, &device)?)?;

        let mut vars: Vec<&Var> = vec![&v, &log_s, &log_time_lengthscale, &log_noise];
        vars.extend(
            svgp.vars()
                .into_iter()
                .filter(|v| !(config.signal_per_pdp && std::ptr::eq(*v, &svgp.log_variance))),
        );
        if let Some(p) = &private {
            vars.extend(p.vars());
        }
        if let Some(layer) = &layer {
            vars.extend(unit_time_gp_vars(layer));
        }
        let adam = Adam::new(
            &vars,
            AdamConfig {
                learning_rate: config.learning_rate,
                ..AdamConfig::default()
            },
        );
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
            private,
            layer,
            log_noise,
            adam,
            rng,
            prior: Some(prior),
            iterations: 0,
            safety: None,
            device,
        })
    }
}

/// Checks the space, the samples and the settings, and standardises the samples into the
/// model's dataset.
fn prepare(
    space: &PdpSpace,
    samples: &[Sample],
    config: &GplvmConfig,
) -> Result<(Standardizer, Dataset), LearnerError> {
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
    let standardizer = Standardizer::fit(samples, space);
    let data = Dataset::superseding(
        samples,
        &standardizer,
        (space.episode_duration, config.supersede_window),
    );
    Ok((standardizer, data))
}

/// Where a fit starts: the latent means, the time lengthscale and the linear mean's weights —
/// from PCA, or from an ICM fitted first (which then seeds the private parts and the noise too).
struct Start {
    icm: Option<Icm>,
    /// Latent means, row-major `N × Q`.
    x0: Vec<f64>,
    time_lengthscale: f64,
    /// The linear mean's weights `Q × D` from ICM's mixing matrix.
    mixing: Option<Vec<f64>>,
}

impl Start {
    fn of(
        data: &Dataset,
        standardizer: &Standardizer,
        space: &PdpSpace,
        config: &GplvmConfig,
    ) -> Result<Self, LearnerError> {
        let (dims, q) = (space.dims(), config.latent_dims);
        let icm = match config.initialisation {
            Initialisation::Pca => None,
            Initialisation::Icm => Some(Icm::fit_data(
                data,
                standardizer.clone(),
                space.episode_duration,
                &IcmConfig {
                    rank: q,
                    ..IcmConfig::default()
                },
            )?),
        };
        Ok(match icm {
            None => Self {
                icm: None,
                x0: pca_latents(data, q),
                time_lengthscale: config.time_lengthscale,
                mixing: None,
            },
            Some(icm) => {
                let w = &icm.params().w;
                // `W` is `D × Q`; the linear mean's weights are `Q × D`.
                let mixing: Vec<f64> = (0..q)
                    .flat_map(|k| (0..dims).map(move |d| w[d * q + k]))
                    .collect();
                Self {
                    x0: icm.latent_means(&data.times),
                    time_lengthscale: icm.params().time_lengthscale,
                    mixing: Some(mixing),
                    icm: Some(icm),
                }
            }
        })
    }

    /// The latents' starting log variances: ICM's posterior variances, or 0.05.
    fn log_s(&self, data: &Dataset, q: usize) -> Vec<f64> {
        match &self.icm {
            Some(icm) => icm
                .latent_variances(&data.times)
                .iter()
                .map(|v| v.max(1e-4).ln())
                .collect(),
            None => vec![0.05f64.ln(); data.len() * q],
        }
    }

    /// The starting log noise variance per PDP: ICM's, or the configured one.
    fn log_noise(&self, config: &GplvmConfig, dims: usize) -> Vec<f64> {
        match &self.icm {
            Some(icm) => icm
                .params()
                .noise
                .iter()
                .map(|v| v.max(1e-4).ln())
                .collect(),
            None => vec![config.noise.ln(); dims],
        }
    }

    /// What the private parts already explain at the sample times (standardised units): ICM's
    /// private means where the model has private parts and started from ICM, else nothing.
    fn private_offset(&self, private: bool, data: &Dataset, dims: usize) -> Vec<f64> {
        match (private, &self.icm) {
            (true, Some(icm)) => {
                let v = icm.private_means(&data.times);
                (0..data.len() * dims)
                    .map(|k| icm.params().kappa[k % dims].sqrt() * v[k])
                    .collect()
            }
            _ => vec![0.0; data.len() * dims],
        }
    }
}

/// The shared GP from the latents to the PDPs: inducing points `z0`, inducing means by a ridge
/// fit to the observed targets less `offset`, and the per-PDP scales, lengthscales and linear
/// mean the settings ask for.
fn shared_gp(
    data: &Dataset,
    start: &Start,
    (z0, offset): (&[f64], &[f64]),
    config: &GplvmConfig,
    device: &Device,
) -> Result<Svgp, LearnerError> {
    let (q, m, dims) = (config.latent_dims, config.inducing, data.dims);
    let log_ls = Tensor::full(config.latent_lengthscale.ln(), q, device)?;
    let z = Tensor::from_vec(z0.to_vec(), (m, q), device)?;
    let linear = if config.linear_mean {
        start
            .mixing
            .clone()
            .unwrap_or_else(|| ridge_linear_mean(data, &start.x0, q))
    } else {
        vec![0.0; q * dims]
    };
    let q_mu = ridge_inducing_means(
        data,
        (&start.x0, z0),
        &linear,
        offset,
        q,
        (config.noise, config.jitter, config.latent_lengthscale),
    )?;
    let q_mu = Tensor::from_vec(q_mu, (dims, m), device)?;
    let log_diag = Tensor::full(0.5 * 0.1f64.ln(), (dims, m), device)?;
    let mut svgp = Svgp::new(
        z,
        q_mu,
        log_diag,
        log_ls,
        config.signal_variance.ln(),
        config.jitter,
    )?;
    if config.signal_per_pdp {
        // The shared variance stays 1 (it is not trained then): each PDP's scale is its own.
        svgp = svgp.with_output_scales(&Tensor::full(config.signal_variance, dims, device)?)?;
        svgp.log_variance = Var::from_tensor(&Tensor::zeros(1, DType::F64, device)?)?;
    }
    if config.lengthscale_per_pdp {
        svgp = svgp.with_lengthscale_per_output(Some(config.lengthscale_spread))?;
    }
    if config.linear_mean {
        svgp = svgp.with_linear_mean(Tensor::from_vec(linear, (q, dims), device)?)?;
    }
    Ok(svgp)
}

/// Latent means from PCA of the (interpolated) standardised targets, each column scaled to
/// unit variance. Row-major `N × Q`.
fn pca_latents(data: &Dataset, q: usize) -> Vec<f64> {
    let n = data.len();
    let PrincipalComponents {
        centred,
        eigen,
        order,
    } = data.principal_components();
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

/// Log standard deviations `[D, Q]` of the Bayesian linear regression of each PDP's observed
/// targets on the initial latent means (prior `N(0, α I)`, the given noise variances): the
/// diagonal of `(XᵀX / σ_d² + I / α)⁻¹`, square-rooted.
fn linear_posterior_log_diag(
    data: &Dataset,
    x0: &[f64],
    q: usize,
    noises: &[f64],
    prior_variance: f64,
) -> Vec<f64> {
    let (n, dims) = (data.len(), data.dims);
    let mut out = Vec::with_capacity(dims * q);
    for (d, noise) in noises.iter().enumerate().take(dims) {
        let rows: Vec<usize> = (0..n).filter(|&i| data.mask[i * dims + d] > 0.0).collect();
        let x = DMatrix::from_fn(rows.len(), q, |r, c| x0[rows[r] * q + c]);
        let precision = x.transpose() * &x / *noise + DMatrix::identity(q, q) / prior_variance;
        let covariance = precision
            .try_inverse()
            .unwrap_or_else(|| DMatrix::identity(q, q) * prior_variance);
        out.extend((0..q).map(|k| 0.5 * covariance[(k, k)].max(1e-12).ln()));
    }
    out
}

/// Whitened inducing means fitted by ridge regression of the observed targets (less the linear
/// mean and what the private parts explain) on the initial latent means: `m_d = (A W_d Aᵀ + η I)⁻¹ A W_d r_d`,
/// `A = Lz⁻¹ K(Z, X0)`. Row-major `D × M`.
fn ridge_inducing_means(
    data: &Dataset,
    (x0, z0): (&[f64], &[f64]),
    linear: &[f64],
    offset: &[f64],
    q: usize,
    (noise, jitter, lengthscale): (f64, f64, f64),
) -> Result<Vec<f64>, LearnerError> {
    let (n, dims) = (data.len(), data.dims);
    let m = z0.len() / q;
    let k = |a: &[f64], b: &[f64]| {
        let squared: f64 = a.iter().zip(b).map(|(u, v)| (u - v).powi(2)).sum();
        (-0.5 * squared / (lengthscale * lengthscale)).exp()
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
            data.y[r * dims + d] - linear_part - offset[r * dims + d]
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

/// `m` inducing times spread evenly over the episode.
fn inducing_times(m: usize) -> Vec<f64> {
    (0..m)
        .map(|i| i as f64 / m.saturating_sub(1).max(1) as f64)
        .collect()
}

/// A unit GP on time (whitened, signal variance 1) whose outputs start at the given means at
/// the inducing times `z` and, where given, the given covariance there (else 0.1 I).
fn unit_time_gp(
    z: &[f64],
    time_lengthscale: f64,
    jitter: f64,
    outputs: &[(Vec<f64>, Option<DMatrix<f64>>)],
    device: &Device,
) -> Result<Svgp, LearnerError> {
    let m = z.len();
    let p = outputs.len();
    let kzz = DMatrix::from_fn(m, m, |r, c| {
        (-0.5 * ((z[r] - z[c]) / time_lengthscale).powi(2)).exp()
            + if r == c { jitter } else { 0.0 }
    });
    let lz = nalgebra::Cholesky::new(kzz)
        .ok_or_else(|| model_error("inducing covariance over time is not positive definite"))?;
    let mut q_mu = Vec::with_capacity(p * m);
    let mut raw = vec![0.0; p * m * m];
    let mut log_diag = vec![0.5 * 0.1f64.ln(); p * m];
    for (d, (means, covariance)) in outputs.iter().enumerate() {
        let h = DMatrix::from_column_slice(m, 1, means);
        let whitened = lz
            .l()
            .solve_lower_triangular(&h)
            .ok_or_else(|| model_error("singular inducing factor over time"))?;
        q_mu.extend(whitened.iter().copied());
        // The square root of the whitened covariance `Lz⁻¹ Σ Lz⁻ᵀ`.
        let whitened = covariance.as_ref().and_then(|sigma| {
            let left = lz.l().solve_lower_triangular(sigma)?;
            let s = lz.l().solve_lower_triangular(&left.transpose())?;
            Some((&s + s.transpose()) * 0.5 + DMatrix::identity(m, m) * 1e-6)
        });
        if let Some(chol) = whitened.and_then(nalgebra::Cholesky::new) {
            let l = chol.l();
            for r in 0..m {
                log_diag[d * m + r] = l[(r, r)].max(1e-6).ln();
                for c in 0..r {
                    raw[d * m * m + r * m + c] = l[(r, c)];
                }
            }
        }
    }
    let mut svgp = Svgp::new(
        Tensor::from_vec(z.to_vec(), (m, 1), device)?,
        Tensor::from_vec(q_mu, (p, m), device)?,
        Tensor::from_vec(log_diag, (p, m), device)?,
        Tensor::new(&[time_lengthscale.ln()], device)?,
        0.0,
        jitter,
    )?;
    svgp.q_sqrt_raw = Var::from_tensor(&Tensor::from_vec(raw, (p, m, m), device)?)?;
    Ok(svgp)
}

/// The private GPs on time: from a fitted ICM its `κ`, lengthscale and the posteriors of its
/// private parts, otherwise `private_variance`, the time lengthscale and zero means.
fn private_part(
    icm: Option<&Icm>,
    dims: usize,
    time_lengthscale: f64,
    config: &GplvmConfig,
    device: &Device,
) -> Result<PrivatePart, LearnerError> {
    let z = inducing_times(config.private_inducing);
    let outputs: Vec<(Vec<f64>, Option<DMatrix<f64>>)> = (0..dims)
        .map(|d| match icm {
            Some(icm) => (
                icm.posterior_mean(IcmPart::Private(d), &z),
                Some(icm.posterior_covariance(IcmPart::Private(d), &z)),
            ),
            None => (vec![0.0; z.len()], None),
        })
        .collect();
    let kappa = match icm {
        Some(icm) => icm.params().kappa.clone(),
        None => vec![config.private_variance; dims],
    };
    let log_kappa: Vec<f64> = kappa.iter().map(|k| k.max(1e-6).ln()).collect();
    Ok(PrivatePart {
        svgp: unit_time_gp(&z, time_lengthscale, config.jitter, &outputs, device)?,
        log_kappa: Var::from_tensor(&Tensor::from_vec(log_kappa, dims, device)?)?,
    })
}

/// The latent layer: from a fitted ICM the posteriors of its shared functions, otherwise the
/// initial latent means `x0` interpolated in time (GP regression, noise 0.01).
fn latent_layer(
    icm: Option<&Icm>,
    data: &Dataset,
    x0: &[f64],
    time_lengthscale: f64,
    config: &GplvmConfig,
    device: &Device,
) -> Result<Svgp, LearnerError> {
    let q = config.latent_dims;
    let z = inducing_times(config.latent_inducing);
    let outputs: Vec<(Vec<f64>, Option<DMatrix<f64>>)> = match icm {
        Some(icm) => (0..q)
            .map(|r| {
                (
                    icm.posterior_mean(IcmPart::Shared(r), &z),
                    Some(icm.posterior_covariance(IcmPart::Shared(r), &z)),
                )
            })
            .collect(),
        None => {
            let n = data.len();
            let k = |a: f64, b: f64| (-0.5 * ((a - b) / time_lengthscale).powi(2)).exp();
            let ktt = DMatrix::from_fn(n, n, |r, c| {
                k(data.times[r], data.times[c]) + if r == c { 0.01 } else { 0.0 }
            });
            let kzt = DMatrix::from_fn(z.len(), n, |r, c| k(z[r], data.times[c]));
            let chol = nalgebra::Cholesky::new(ktt)
                .ok_or_else(|| model_error("time covariance is not positive definite"))?;
            (0..q)
                .map(|r| {
                    let x = DMatrix::from_fn(n, 1, |i, _| x0[i * q + r]);
                    let at_z = &kzt * chol.solve(&x);
                    (at_z.iter().copied().collect(), None)
                })
                .collect()
        }
    };
    unit_time_gp(&z, time_lengthscale, config.jitter, &outputs, device)
}
