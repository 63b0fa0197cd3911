//! Building a model on its first samples and initialising it.

use candle_core::{DType, Device, Tensor, Var};
use nalgebra::{DMatrix, SymmetricEigen};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::{Gplvm, GplvmConfig, factor_time_prior, model_error};
use crate::LearnerError;
use crate::adam::{Adam, AdamConfig};
use crate::data::{Dataset, Standardizer};
use crate::feedback::Sample;
use crate::space::PdpSpace;
use crate::svgp::Svgp;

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
        let data = Dataset::superseding(
            samples,
            &standardizer,
            (space.episode_duration, config.supersede_window),
        );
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
