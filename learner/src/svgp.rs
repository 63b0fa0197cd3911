//! The sparse GP from latent space to the PDPs: `P` outputs sharing one ARD squared-exponential
//! kernel, `M` inducing points `Z`, and whitened inducing variables `q(u_p) = N(m_p, S_p)`
//! with `S_p = L_p L_pᵀ` (Hensman et al. 2013/2015).
//!
//! With `Lz = chol(Kzz)` and `A = Lz⁻¹ Kzx`, the marginals of `q(f_p(x))` are
//! `mean = Aᵀ m_p` and `var = k(x, x) − ‖A‖² + ‖L_pᵀ A‖²` (column norms), and
//! `KL(q(u) ‖ p(u)) = ½ Σ_p [tr S_p + m_pᵀ m_p − M − log |S_p|]` since `p(v) = N(0, I)`.
//! An optional linear mean function `m_p(x) = xᵀ w_p` is added to the GP (the GP then models
//! the residual): it carries the linear part of how PDPs follow the latent, which a few
//! feedback samples already determine.

use candle_core::{D, DType, Tensor, Var};

use crate::ops::{cholesky, solve_lower};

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

/// [`rbf`] of inputs already divided by the lengthscales, with the variance given.
fn rbf_scaled(a: &Tensor, b: &Tensor, variance: &Tensor) -> candle_core::Result<Tensor> {
    let diff = a.unsqueeze(1)?.broadcast_sub(&b.unsqueeze(0)?)?;
    let squared = diff.sqr()?.sum(D::Minus1)?;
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
    /// Log ARD lengthscales `[Q]`.
    pub log_lengthscales: Var,
    /// Log signal variance `[1]`.
    pub log_variance: Var,
    /// Weights `[Q, P]` of a linear mean function `m_p(x) = xᵀ w_p`, if there is one.
    pub linear_mean: Option<Var>,
    /// Log variances `[P]` scaling each output's GP part (its mean by the square root), if
    /// each output has its own: a PDP the latent explains linearly needs none of it.
    pub log_output_scales: Option<Var>,
    /// Added to `Kzz`'s diagonal.
    pub jitter: f64,
    constants: Constants,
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
    /// `chol(Kzz + jitter I)`.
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
            log_output_scales: None,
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
        let inverse_lengthscales = self.log_lengthscales.neg()?.exp()?;
        let variance = self.log_variance.exp()?;
        let z_scaled = self.z.broadcast_mul(&inverse_lengthscales)?;
        let kzz = (rbf_scaled(&z_scaled, &z_scaled, &variance)? + &c.jitter_eye)?;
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
        let kzx = rbf_scaled(
            &f.z_scaled,
            &x.broadcast_mul(&f.inverse_lengthscales)?,
            &f.variance,
        )?;
        let a = solve_lower(&f.lz, &kzx)?;
        let mut mean = self.q_mu.matmul(&a)?;
        if let Some(scales) = &self.log_output_scales {
            mean = mean.broadcast_mul(&(scales.as_tensor() * 0.5)?.exp()?.unsqueeze(1)?)?;
        }
        if let Some(w) = &self.linear_mean {
            mean = (mean + w.t()?.matmul(&x.t()?)?)?;
        }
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
        let var = match &self.log_output_scales {
            Some(scales) => var.broadcast_mul(&scales.exp()?.unsqueeze(1)?)?,
            None => var,
        };
        Ok(Marginals { mean, var })
    }

    /// `KL(q(u) ‖ p(u))`, summed over outputs.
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
        ((trace + mahalanobis)? - log_det)?.affine(0.5, -0.5 * (p * m) as f64)
    }
}
