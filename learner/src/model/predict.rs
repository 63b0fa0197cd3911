//! The latent posterior at any time and the predicted PDP trajectory.

use candle_core::{DType, Tensor};

use super::{Gplvm, Prediction, model_error};
use crate::LearnerError;
use crate::quadrature::gauss_hermite_product;
use crate::svgp::rbf;

impl Gplvm {
    /// The latent posterior at scaled times: means and variances, row-major `[T, Q]`.
    pub(super) fn latent_posterior(
        &self,
        times: &[f64],
    ) -> Result<(Vec<f64>, Vec<f64>), LearnerError> {
        let n = self.len();
        let t = times.len();
        if let Some(layer) = &self.layer {
            let marginals =
                layer.marginals(&Tensor::from_vec(times.to_vec(), (t, 1), &self.device)?)?;
            return Ok((
                marginals.mean.detach().t()?.flatten_all()?.to_vec1()?,
                marginals
                    .var
                    .detach()
                    .t()?
                    .maximum(1e-10)?
                    .flatten_all()?
                    .to_vec1()?,
            ));
        }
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
        let private = match &self.private {
            Some(private) => {
                let t = Tensor::from_vec(scaled.clone(), (scaled.len(), 1), &self.device)?;
                let (mean, var, _) = private.marginals(&t)?;
                Some((
                    mean.detach().flatten_all()?.to_vec1::<f64>()?,
                    var.detach().flatten_all()?.to_vec1::<f64>()?,
                ))
            }
            None => None,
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
                    let mut total = v + (m2 - m1 * m1).max(0.0);
                    if let Some((mean, var)) = &private {
                        let at = d * times.len() + start + i;
                        m1 += mean[at];
                        total += var[at].max(0.0);
                    }
                    let total = total * self.standardizer.scale[d].powi(2);
                    row_mean.push(self.standardizer.inverse(d, m1));
                    row_var.push(total);
                }
                prediction.mean.push(row_mean);
                prediction.var.push(row_var);
            }
        }
        Ok(prediction)
    }
}
