//! The sparse GP from latent space to the PDPs: `P` outputs sharing one ARD squared-exponential
//! kernel (or each with its own lengthscales), `M` inducing points `Z`, and whitened inducing
//! variables `q(u_p) = N(m_p, S_p)` with `S_p = L_p L_pᵀ` (Hensman et al. 2013/2015).
//!
//! With `Lz = chol(Kzz)` and `A = Lz⁻¹ Kzx`, the marginals of `q(f_p(x))` are
//! `mean = Aᵀ m_p` and `var = k(x, x) − ‖A‖² + ‖L_pᵀ A‖²` (column norms), and
//! `KL(q(u) ‖ p(u)) = ½ Σ_p [tr S_p + m_pᵀ m_p − M − log |S_p|]` since `p(v) = N(0, I)`.
//! An optional linear mean function `m_p(x) = xᵀ w_p` is added to the GP (the GP then models
//! the residual): it carries the linear part of how PDPs follow the latent, which a few
//! feedback samples already determine.

use candle_core::{D, DType, Tensor, Var};

use crate::ops::{cholesky, solve_lower, squared_distances};

/// `σ² exp(−½ Σ_q (a_q − b_q)² / ℓ_q²)` between the rows of `a` (`[Na, Q]`) and `b` (`[Nb, Q]`).
///
/// # Errors
/// On shape mismatch.
pub fn rbf(
    a: &Tensor,
    b: &Tensor,
    log_lengthscales: &Tensor,
    log_variance: &Tensor,
) -> candle_core::Result<Tensor> {
    let inverse = log_lengthscales.neg()?.exp()?;
    rbf_scaled(
        &a.broadcast_mul(&inverse)?,
        &b.broadcast_mul(&inverse)?,
        &log_variance.exp()?,
    )
}

/// [`rbf`] of inputs already divided by the lengthscales, with the variance given; batched over
/// leading dims (`[…, Na, Q]` and `[…, Nb, Q]` give `[…, Na, Nb]`).
fn rbf_scaled(a: &Tensor, b: &Tensor, variance: &Tensor) -> candle_core::Result<Tensor> {
    let rank = a.rank();
    let squared = if rank > 2 {
        // A kernel per output: one op instead of `[P, M, N, Q]` differences.
        squared_distances(a, b)?
    } else {
        let diff = a
            .unsqueeze(rank - 1)?
            .broadcast_sub(&b.unsqueeze(rank - 2)?)?;
        diff.sqr()?.sum(D::Minus1)?
    };
    (squared * -0.5)?.exp()?.broadcast_mul(variance)
}

/// The sparse variational GP layer.
#[derive(Debug)]
pub struct Svgp {
    /// Inducing inputs `[M, Q]`.
    pub z: Var,
    /// Whitened means `[P, M]`.
    pub q_mu: Var,
    /// Strict lower triangles of the whitened square roots `[P, M, M]`.
    pub q_sqrt_raw: Var,
    /// Logs of their diagonals `[P, M]`.
    pub q_sqrt_log_diag: Var,
    /// Log ARD lengthscales: `[Q]` shared by every output, or `[P, Q]`, a kernel per output
    /// (then `Kzz` and its factor are `[P, M, M]`).
    pub log_lengthscales: Var,
    /// Log signal variance `[1]`.
    pub log_variance: Var,
    /// Weights `[Q, P]` of a linear mean function `m_p(x) = xᵀ w_p`, if there is one.
    pub linear_mean: Option<Var>,
    /// A Gaussian posterior over the linear mean's weights, if they are not point estimates:
    /// `q(w_p) = N(w_p, L_p L_pᵀ)` with the prior `N(0, α I)` — the linear kernel
    /// `α xᵀx'` in weight space. Holds the strict lower triangles `[P, Q, Q]` and log diagonals
    /// `[P, Q]` of `L_p`, and `α`.
    pub linear_posterior: Option<LinearPosterior>,
    /// Log variances `[P]` scaling each output's GP part (its mean by the square root), if
    /// each output has its own: a PDP the latent explains linearly needs none of it.
    pub log_output_scales: Option<Var>,
    /// With a kernel per output, the standard deviation of a normal prior on each output's log
    /// lengthscales around their mean over the outputs (none: no prior).
    pub lengthscale_spread: Option<f64>,
    /// Added to `Kzz`'s diagonal.
    pub jitter: f64,
    constants: Constants,
}

/// The square roots of `q(w_p)`'s covariances and the weights' prior variance.
#[derive(Debug)]
pub struct LinearPosterior {
    /// Strict lower triangles `[P, Q, Q]` (upper parts ignored).
    pub raw: Var,
    /// Log diagonals `[P, Q]`.
    pub log_diag: Var,
    /// Prior variance `α` of each weight.
    pub prior_variance: f64,
    strict_lower: Tensor,
    eye: Tensor,
}

impl LinearPosterior {
    /// `L_p` `[P, Q, Q]`.
    fn factors(&self) -> candle_core::Result<Tensor> {
        let diag = self
            .log_diag
            .exp()?
            .unsqueeze(D::Minus1)?
            .broadcast_mul(&self.eye)?;
        self.raw.broadcast_mul(&self.strict_lower)? + diag
    }
}

/// Constant matrices, built once.
#[derive(Debug)]
struct Constants {
    eye: Tensor,
    strict_lower: Tensor,
    jitter_eye: Tensor,
    ones_row: Tensor,
}

/// What one evaluation of the layer shares between the marginals and the KL term: computed
/// once per ELBO.
#[derive(Debug)]
pub struct Factors {
    /// `chol(Kzz + jitter I)` (`[M, M]`, or `[P, M, M]` with a kernel per output).
    pub lz: Tensor,
    /// The whitened square roots `L_p` `[P, M, M]`.
    pub l: Tensor,
    z_scaled: Tensor,
    inverse_lengthscales: Tensor,
    variance: Tensor,
}

impl Factors {
    /// The same factors with every tensor cut from the graph (for predictions).
    pub fn detach(&self) -> Self {
        Self {
            lz: self.lz.detach(),
            l: self.l.detach(),
            z_scaled: self.z_scaled.detach(),
            inverse_lengthscales: self.inverse_lengthscales.detach(),
            variance: self.variance.detach(),
        }
    }
}

/// Marginals of `q(f)` at a set of inputs.
#[derive(Debug)]
pub struct Marginals {
    /// `[P, N]`.
    pub mean: Tensor,
    /// `[P, N]`.
    pub var: Tensor,
}

impl Svgp {
    /// Builds the layer from initial values.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn new(
        z: Tensor,
        q_mu: Tensor,
        q_sqrt_log_diag: Tensor,
        log_lengthscales: Tensor,
        log_variance: f64,
        jitter: f64,
    ) -> candle_core::Result<Self> {
        let (p, m) = q_mu.dims2()?;
        let device = z.device().clone();
        let eye = Tensor::eye(m, DType::F64, &device)?;
        let constants = Constants {
            strict_lower: (Tensor::tril2(m, DType::F64, &device)? - &eye)?,
            jitter_eye: (&eye * jitter)?,
            ones_row: Tensor::ones((1, m), DType::F64, &device)?,
            eye,
        };
        Ok(Self {
            z: Var::from_tensor(&z)?,
            q_mu: Var::from_tensor(&q_mu)?,
            q_sqrt_raw: Var::from_tensor(&Tensor::zeros((p, m, m), DType::F64, &device)?)?,
            q_sqrt_log_diag: Var::from_tensor(&q_sqrt_log_diag)?,
            log_lengthscales: Var::from_tensor(&log_lengthscales)?,
            log_variance: Var::from_tensor(&Tensor::new(&[log_variance], &device)?)?,
            linear_mean: None,
            linear_posterior: None,
            log_output_scales: None,
            lengthscale_spread: None,
            jitter,
            constants,
        })
    }

    /// Adds a linear mean function with initial weights `w` (`[Q, P]`).
    ///
    /// # Errors
    /// On tensor failures.
    pub fn with_linear_mean(mut self, w: Tensor) -> candle_core::Result<Self> {
        self.linear_mean = Some(Var::from_tensor(&w)?);
        Ok(self)
    }

    /// Makes the linear mean's weights Bayesian: prior `N(0, prior_variance I)`, posterior
    /// square roots starting at `log_diag` (`[P, Q]`, zero off the diagonal).
    ///
    /// # Errors
    /// Without a linear mean; on tensor failures.
    pub fn with_linear_posterior(
        mut self,
        log_diag: &Tensor,
        prior_variance: f64,
    ) -> candle_core::Result<Self> {
        let Some(w) = &self.linear_mean else {
            candle_core::bail!("a posterior over the linear weights needs a linear mean");
        };
        let (q, p) = w.dims2()?;
        let device = w.device().clone();
        let eye = Tensor::eye(q, DType::F64, &device)?;
        self.linear_posterior = Some(LinearPosterior {
            raw: Var::from_tensor(&Tensor::zeros((p, q, q), DType::F64, &device)?)?,
            log_diag: Var::from_tensor(log_diag)?,
            prior_variance,
            strict_lower: (Tensor::tril2(q, DType::F64, &device)? - &eye)?,
            eye,
        });
        Ok(self)
    }

    /// The trainable variables.
    pub fn vars(&self) -> Vec<&Var> {
        let mut vars = vec![
            &self.z,
            &self.q_mu,
            &self.q_sqrt_raw,
            &self.q_sqrt_log_diag,
            &self.log_lengthscales,
            &self.log_variance,
        ];
        vars.extend(self.linear_mean.as_ref());
        if let Some(posterior) = &self.linear_posterior {
            vars.extend([&posterior.raw, &posterior.log_diag]);
        }
        vars.extend(self.log_output_scales.as_ref());
        vars
    }

    /// Gives each output its own variance scale, starting at `scales`.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn with_output_scales(mut self, scales: &Tensor) -> candle_core::Result<Self> {
        self.log_output_scales = Some(Var::from_tensor(&scales.log()?)?);
        Ok(self)
    }

    /// Whether each output has its own lengthscales.
    pub fn per_output_kernel(&self) -> bool {
        self.log_lengthscales.rank() == 2
    }

    /// Gives each output its own ARD lengthscales, all starting at the shared ones, with a
    /// normal prior of standard deviation `spread` on their logs around the mean over the
    /// outputs (none or 0: no prior), counted in [`Self::kl_with`].
    ///
    /// # Errors
    /// On tensor failures.
    pub fn with_lengthscale_per_output(mut self, spread: Option<f64>) -> candle_core::Result<Self> {
        let shared = self.log_lengthscales.as_tensor().unsqueeze(0)?;
        let per_output = shared.broadcast_as((self.outputs(), shared.dim(1)?))?;
        self.log_lengthscales = Var::from_tensor(&per_output.contiguous()?)?;
        self.lengthscale_spread = spread.filter(|s| *s > 0.0);
        Ok(self)
    }

    /// Number of inducing points.
    pub fn inducing(&self) -> usize {
        self.q_mu.dims()[1]
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.q_mu.dims()[0]
    }

    /// The factors of the current parameters.
    ///
    /// # Errors
    /// When `Kzz` is not positive definite.
    pub fn factors(&self) -> candle_core::Result<Factors> {
        let c = &self.constants;
        let mut inverse_lengthscales = self.log_lengthscales.neg()?.exp()?;
        if self.per_output_kernel() {
            inverse_lengthscales = inverse_lengthscales.unsqueeze(1)?; // [P, 1, Q]
        }
        let variance = self.log_variance.exp()?;
        let z_scaled = self.z.broadcast_mul(&inverse_lengthscales)?;
        let kzz = rbf_scaled(&z_scaled, &z_scaled, &variance)?.broadcast_add(&c.jitter_eye)?;
        let lz = cholesky(&kzz)?;
        let diag = self
            .q_sqrt_log_diag
            .exp()?
            .unsqueeze(D::Minus1)?
            .broadcast_mul(&c.eye)?;
        let l = (self.q_sqrt_raw.broadcast_mul(&c.strict_lower)? + diag)?;
        Ok(Factors {
            lz,
            l,
            z_scaled,
            inverse_lengthscales,
            variance,
        })
    }

    /// Marginals of `q(f_p(x))` at the rows of `x` (`[N, Q]`).
    ///
    /// # Errors
    /// On tensor failures.
    pub fn marginals(&self, x: &Tensor) -> candle_core::Result<Marginals> {
        self.marginals_with(&self.factors()?, x)
    }

    /// [`Self::marginals`] with precomputed [`Factors`].
    ///
    /// # Errors
    /// On tensor failures.
    pub fn marginals_with(&self, f: &Factors, x: &Tensor) -> candle_core::Result<Marginals> {
        let (p, m) = (self.outputs(), self.inducing());
        let n = x.dim(0)?;
        if self.per_output_kernel() {
            let kzx = rbf_scaled(
                &f.z_scaled,
                &x.unsqueeze(0)?.broadcast_mul(&f.inverse_lengthscales)?,
                &f.variance,
            )?; // [P, M, N]
            let a = solve_lower(&f.lz, &kzx)?;
            let ones = self.constants.ones_row.unsqueeze(0)?; // [1, 1, M]
            let mean = self.q_mu.unsqueeze(1)?.matmul(&a)?.squeeze(1)?;
            let explained = ones
                .broadcast_matmul(&f.l.transpose(1, 2)?.matmul(&a)?.sqr()?)?
                .squeeze(1)?;
            let reduction = ones.broadcast_matmul(&a.sqr()?)?.squeeze(1)?;
            let var = explained.broadcast_add(&f.variance.broadcast_sub(&reduction)?)?;
            return self.finish_marginals(mean, var, x);
        }
        let kzx = rbf_scaled(
            &f.z_scaled,
            &x.broadcast_mul(&f.inverse_lengthscales)?,
            &f.variance,
        )?;
        let a = solve_lower(&f.lz, &kzx)?;
        let mean = self.q_mu.matmul(&a)?;
        // ‖L_pᵀ a_n‖² for every p and n at once: Aᵀ [L_1 … L_P] is [N, P·M]; its squares summed
        // over each block of M columns (a contiguous reduction) are the explained variances.
        let blocks = f.l.permute((1, 0, 2))?.reshape((m, p * m))?;
        let explained = a
            .t()?
            .matmul(&blocks)?
            .sqr()?
            .reshape((n, p, m))?
            .sum(2)?
            .t()?;
        // Column sums as a product: a strided reduction is slow in candle.
        let reduction = self.constants.ones_row.matmul(&a.sqr()?)?;
        let var = explained.broadcast_add(&f.variance.unsqueeze(0)?.broadcast_sub(&reduction)?)?;
        self.finish_marginals(mean, var, x)
    }

    /// Adds the output scales, the linear mean and its weights' spread to the GP's marginals
    /// (`[P, N]` each) at `x` (`[N, Q]`).
    fn finish_marginals(
        &self,
        mut mean: Tensor,
        var: Tensor,
        x: &Tensor,
    ) -> candle_core::Result<Marginals> {
        let (p, n) = (self.outputs(), x.dim(0)?);
        if let Some(scales) = &self.log_output_scales {
            mean = mean.broadcast_mul(&(scales.as_tensor() * 0.5)?.exp()?.unsqueeze(1)?)?;
        }
        if let Some(w) = &self.linear_mean {
            mean = (mean + w.t()?.matmul(&x.t()?)?)?;
        }
        let var = match &self.log_output_scales {
            Some(scales) => var.broadcast_mul(&scales.exp()?.unsqueeze(1)?)?,
            None => var,
        };
        let var = match &self.linear_posterior {
            // ‖L_pᵀ x_n‖² for every p and n: x [N, Q] times each L_p.
            Some(posterior) => {
                let l = posterior.factors()?;
                let q = l.dim(1)?;
                let blocks = l.permute((1, 0, 2))?.reshape((q, p * q))?;
                let spread = x.matmul(&blocks)?.sqr()?.reshape((n, p, q))?.sum(2)?.t()?;
                (var + spread)?
            }
            None => var,
        };
        Ok(Marginals { mean, var })
    }

    /// `KL(q(u) ‖ p(u))`, summed over outputs (plus the KL of the linear weights and the
    /// lengthscales' negative log prior, without its constant, where the layer has them).
    ///
    /// # Errors
    /// On tensor failures.
    pub fn kl(&self) -> candle_core::Result<Tensor> {
        self.kl_with(&self.factors()?)
    }

    /// [`Self::kl`] with precomputed [`Factors`].
    ///
    /// # Errors
    /// On tensor failures.
    pub fn kl_with(&self, f: &Factors) -> candle_core::Result<Tensor> {
        let (p, m) = (self.outputs(), self.inducing());
        let trace = f.l.sqr()?.sum_all()?;
        let mahalanobis = self.q_mu.sqr()?.sum_all()?;
        let log_det = (self.q_sqrt_log_diag.sum_all()? * 2.0)?;
        let mut kl = ((trace + mahalanobis)? - log_det)?.affine(0.5, -0.5 * (p * m) as f64)?;
        if let Some(spread) = self.lengthscale_spread {
            // −log N(log ℓ_pq; mean_p log ℓ_pq, s²) up to its constant.
            let log_ls = self.log_lengthscales.as_tensor();
            let deviation = log_ls.broadcast_sub(&log_ls.mean_keepdim(0)?)?;
            kl = (kl + (deviation.sqr()?.sum_all()? / (2.0 * spread * spread))?)?;
        }
        match (&self.linear_posterior, &self.linear_mean) {
            (Some(posterior), Some(w)) => {
                // KL(N(w_p, L_p L_pᵀ) ‖ N(0, α I)), summed over p.
                let alpha = posterior.prior_variance;
                let count = w.elem_count() as f64;
                let trace = posterior.factors()?.sqr()?.sum_all()?;
                let mahalanobis = w.as_tensor().sqr()?.sum_all()?;
                let log_det = (posterior.log_diag.sum_all()? * 2.0)?;
                let linear = (((trace + mahalanobis)? / alpha)? - log_det)?
                    .affine(0.5, 0.5 * count * (alpha.ln() - 1.0))?;
                kl + linear
            }
            _ => Ok(kl),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use candle_core::Device;

    fn layer() -> Svgp {
        let device = Device::Cpu;
        let z = Tensor::from_vec(vec![-1.0, 0.5, 0.0, 0.0, 1.0, -0.5], (3, 2), &device).unwrap();
        let q_mu = Tensor::from_vec(vec![0.1, -0.2, 0.3, 0.0, 0.4, -0.1], (2, 3), &device).unwrap();
        let log_diag = Tensor::full(-1.0, (2, 3), &device).unwrap();
        let log_ls = Tensor::zeros(2, DType::F64, &device).unwrap();
        let w = Tensor::from_vec(vec![0.7, -0.3, 0.2, 1.1], (2, 2), &device).unwrap();
        Svgp::new(z, q_mu, log_diag, log_ls, 0.5f64.ln(), 1e-6)
            .unwrap()
            .with_linear_mean(w)
            .unwrap()
    }

    #[test]
    fn a_kernel_per_output_matches_the_shared_one_until_its_lengthscales_part() {
        let device = Device::Cpu;
        let x = Tensor::from_vec(vec![0.3, -1.2, 2.0, 0.5, -0.7, 0.1], (3, 2), &device).unwrap();
        let shared = layer();
        shared
            .q_sqrt_raw
            .set(&Tensor::full(0.2, (2, 3, 3), &device).unwrap())
            .unwrap();
        let per_output = layer().with_lengthscale_per_output(None).unwrap();
        per_output
            .q_sqrt_raw
            .set(shared.q_sqrt_raw.as_tensor())
            .unwrap();
        let values = |m: &Marginals| {
            [&m.mean, &m.var].map(|t| t.flatten_all().unwrap().to_vec1::<f64>().unwrap())
        };
        let (a, b) = (
            values(&shared.marginals(&x).unwrap()),
            values(&per_output.marginals(&x).unwrap()),
        );
        for (a, b) in a.iter().flatten().zip(b.iter().flatten()) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        // Output 1's lengthscales changed: output 0 stays as it was, output 1 moves, and it is
        // what a shared kernel with those lengthscales gives for that output.
        let log_ls = vec![0.0, 0.0, 0.4, -0.3];
        per_output
            .log_lengthscales
            .set(&Tensor::from_vec(log_ls, (2, 2), &device).unwrap())
            .unwrap();
        let moved = values(&per_output.marginals(&x).unwrap());
        shared
            .log_lengthscales
            .set(&Tensor::from_vec(vec![0.4, -0.3], 2, &device).unwrap())
            .unwrap();
        let other = values(&shared.marginals(&x).unwrap());
        for k in 0..2 {
            for n in 0..3 {
                assert!((moved[k][n] - a[k][n]).abs() < 1e-12);
                assert!((moved[k][3 + n] - other[k][3 + n]).abs() < 1e-12);
                assert!((moved[k][3 + n] - a[k][3 + n]).abs() > 1e-6);
            }
        }
    }

    #[test]
    fn bayesian_linear_weights_add_their_variance_and_their_kl_in_closed_form() {
        let device = Device::Cpu;
        let x = Tensor::from_vec(vec![0.3, -1.2, 2.0, 0.5], (2, 2), &device).unwrap();
        let point = layer();
        let log_diag = [0.1f64, -0.4, -0.2, 0.3];
        let raw = [0.0, 0.0, 0.6, 0.0, 0.0, 0.0, -0.5, 0.0]; // L_p[1][0] = 0.6, −0.5
        let alpha = 0.8;
        let bayes = layer()
            .with_linear_posterior(
                &Tensor::from_vec(log_diag.to_vec(), (2, 2), &device).unwrap(),
                alpha,
            )
            .unwrap();
        let posterior = bayes.linear_posterior.as_ref().unwrap();
        posterior
            .raw
            .set(&Tensor::from_vec(raw.to_vec(), (2, 2, 2), &device).unwrap())
            .unwrap();
        let l = |p: usize| {
            nalgebra::Matrix2::new(
                log_diag[2 * p].exp(),
                0.0,
                raw[4 * p + 2],
                log_diag[2 * p + 1].exp(),
            )
        };
        let xs = [
            nalgebra::Vector2::new(0.3, -1.2),
            nalgebra::Vector2::new(2.0, 0.5),
        ];
        let var_point = point.marginals(&x).unwrap().var.to_vec2::<f64>().unwrap();
        let marginals = bayes.marginals(&x).unwrap();
        let var_bayes = marginals.var.to_vec2::<f64>().unwrap();
        assert_eq!(
            point.marginals(&x).unwrap().mean.to_vec2::<f64>().unwrap(),
            marginals.mean.to_vec2::<f64>().unwrap()
        );
        for p in 0..2 {
            for (n, x) in xs.iter().enumerate() {
                let want = (l(p).transpose() * x).norm_squared();
                let got = var_bayes[p][n] - var_point[p][n];
                assert!((got - want).abs() < 1e-12, "p {p}, n {n}: {got} vs {want}");
            }
        }
        let w = [
            nalgebra::Vector2::new(0.7, 0.2),
            nalgebra::Vector2::new(-0.3, 1.1),
        ];
        let want: f64 = (0..2)
            .map(|p| {
                let s = l(p) * l(p).transpose();
                0.5 * (s.trace() / alpha + w[p].norm_squared() / alpha - 2.0 + 2.0 * alpha.ln()
                    - s.determinant().ln())
            })
            .sum();
        let got = bayes.kl().unwrap().to_scalar::<f64>().unwrap()
            - point.kl().unwrap().to_scalar::<f64>().unwrap();
        assert!((got - want).abs() < 1e-12, "KL {got} vs {want}");
    }
}
