//! The reference the GPLVM must beat: independent exact GP regression on time, one per PDP,
//! each on only the samples that named that PDP, hyperparameters (lengthscale, signal and noise
//! variance) fitted by maximising the log marginal likelihood with Adam.

use candle_core::{DType, Device, Tensor, Var};

use crate::data::Standardizer;
use crate::feedback::Sample;
use crate::ops::{cholesky, solve_lower, solve_lower_transposed};
use crate::space::PdpSpace;
use crate::svgp::rbf;
use crate::{LearnerError, Prediction};
use auc_numerics::{Adam, AdamConfig};

/// One PDP's fitted GP.
#[derive(Debug)]
struct ExactGp {
    times: Tensor,
    log_lengthscale: Tensor,
    log_variance: Tensor,
    l: Tensor,
    alpha: Tensor,
}

/// Independent GPs on time, one per PDP.
#[derive(Debug)]
pub struct IndependentGps {
    standardizer: Standardizer,
    duration: f64,
    gps: Vec<Option<ExactGp>>,
}

impl IndependentGps {
    /// Fits one GP per PDP on the samples that name it (`iterations` Adam steps each).
    ///
    /// # Errors
    /// Numerical failures.
    pub fn fit(
        space: &PdpSpace,
        samples: &[Sample],
        iterations: usize,
    ) -> Result<Self, LearnerError> {
        space.validate()?;
        let standardizer = Standardizer::fit(samples, space);
        let device = Device::Cpu;
        let mut gps = Vec::with_capacity(space.dims());
        for d in 0..space.dims() {
            let points: Vec<(f64, f64)> = samples
                .iter()
                .filter_map(|s| {
                    s.targets
                        .get(&d)
                        .map(|&v| (s.t / space.episode_duration, standardizer.forward(d, v)))
                })
                .collect();
            gps.push(if points.is_empty() {
                None
            } else {
                Some(fit_one(&points, iterations, &device)?)
            });
        }
        Ok(Self {
            standardizer,
            duration: space.episode_duration,
            gps,
        })
    }

    /// Mean and variance of every PDP at each time (s), in PDP units (a PDP never named keeps
    /// its centre, with the prior variance).
    ///
    /// # Errors
    /// Numerical failures.
    pub fn predict(&self, times: &[f64]) -> Result<Prediction, LearnerError> {
        let device = Device::Cpu;
        let t_star = Tensor::from_vec(
            times.iter().map(|t| t / self.duration).collect::<Vec<_>>(),
            (times.len(), 1),
            &device,
        )?;
        let dims = self.gps.len();
        let mut mean = vec![vec![0.0; dims]; times.len()];
        let mut var = vec![vec![0.0; dims]; times.len()];
        for (d, gp) in self.gps.iter().enumerate() {
            let scale = self.standardizer.scale[d];
            let (m, v): (Vec<f64>, Vec<f64>) = match gp {
                None => (vec![0.0; times.len()], vec![1.0; times.len()]),
                Some(gp) => {
                    let k_star = rbf(&t_star, &gp.times, &gp.log_lengthscale, &gp.log_variance)?;
                    let m = k_star.matmul(&gp.alpha)?.flatten_all()?.to_vec1()?;
                    let w = solve_lower(&gp.l, &k_star.t()?)?;
                    let prior = gp.log_variance.exp()?.to_vec1::<f64>()?[0];
                    let v = w
                        .sqr()?
                        .sum(0)?
                        .to_vec1::<f64>()?
                        .iter()
                        .map(|r| (prior - r).max(0.0))
                        .collect();
                    (m, v)
                }
            };
            for i in 0..times.len() {
                mean[i][d] = self.standardizer.inverse(d, m[i]);
                var[i][d] = v[i] * scale * scale;
            }
        }
        Ok(Prediction { mean, var })
    }
}

fn fit_one(
    points: &[(f64, f64)],
    iterations: usize,
    device: &Device,
) -> Result<ExactGp, LearnerError> {
    let n = points.len();
    let times = Tensor::from_vec(
        points.iter().map(|p| p.0).collect::<Vec<_>>(),
        (n, 1),
        device,
    )?;
    let y = Tensor::from_vec(
        points.iter().map(|p| p.1).collect::<Vec<_>>(),
        (n, 1),
        device,
    )?;
    let log_ls = Var::from_tensor(&Tensor::new(&[0.1f64.ln()], device)?)?;
    let log_var = Var::from_tensor(&Tensor::new(&[0.0f64], device)?)?;
    let log_noise = Var::from_tensor(&Tensor::new(&[0.05f64.ln()], device)?)?;
    let mut adam = Adam::<f64>::new(
        &[&log_ls, &log_var, &log_noise],
        AdamConfig {
            learning_rate: 0.05,
            ..AdamConfig::default()
        },
    );
    let factor =
        |log_ls: &Tensor, log_var: &Tensor, log_noise: &Tensor| -> candle_core::Result<Tensor> {
            let k = rbf(&times, &times, log_ls, log_var)?;
            let noise = (log_noise.exp()? + 1e-6)?;
            cholesky(&k.broadcast_add(&Tensor::eye(n, DType::F64, device)?.broadcast_mul(&noise)?)?)
        };
    for _ in 0..iterations {
        let l = factor(
            log_ls.as_tensor(),
            log_var.as_tensor(),
            log_noise.as_tensor(),
        )?;
        let w = solve_lower(&l, &y)?;
        let n = l.dim(0)?;
        let log_det = l
            .broadcast_mul(&Tensor::eye(n, DType::F64, device)?)?
            .sum(1)?
            .log()?
            .sum_all()?;
        let loss = ((w.sqr()?.sum_all()? * 0.5)? + log_det)?;
        adam.step(&loss.backward()?)?;
    }
    let log_ls = log_ls.as_tensor().detach();
    let log_var = log_var.as_tensor().detach();
    let l = factor(&log_ls, &log_var, &log_noise.as_tensor().detach())?;
    let alpha = solve_lower_transposed(&l, &solve_lower(&l, &y)?)?;
    Ok(ExactGp {
        times,
        log_lengthscale: log_ls,
        log_variance: log_var,
        l,
        alpha,
    })
}
