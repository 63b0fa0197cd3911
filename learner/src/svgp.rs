//! The sparse GP from latent space to the PDPs: `P` outputs sharing one ARD squared-exponential
//! kernel, `M` inducing points `Z`, and whitened inducing variables `q(u_p) = N(m_p, S_p)`
//! with `S_p = L_p L_pᵀ` (Hensman et al. 2013/2015).
//!
//! With `Lz = chol(Kzz)` and `A = Lz⁻¹ Kzx`, the marginals of `q(f_p(x))` are
//! `mean = Aᵀ m_p` and `var = k(x, x) − ‖A‖² + ‖L_pᵀ A‖²` (column norms), and
//! `KL(q(u) ‖ p(u)) = ½ Σ_p [tr S_p + m_pᵀ m_p − M − log |S_p|]` since `p(v) = N(0, I)`.

use candle_core::{D, DType, Device, Tensor, Var};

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
    let a = a.broadcast_mul(&inverse)?;
    let b = b.broadcast_mul(&inverse)?;
    let diff = a.unsqueeze(1)?.broadcast_sub(&b.unsqueeze(0)?)?;
    let squared = diff.sqr()?.sum(D::Minus1)?;
    (squared * -0.5)?.exp()?.broadcast_mul(&log_variance.exp()?)
}

/// A batch of lower-triangular factors from unconstrained parameters: the strict lower
/// triangle of `raw` plus `exp(log_diag)` on the diagonal.
///
/// # Errors
/// On shape mismatch.
pub fn lower_factor(raw: &Tensor, log_diag: &Tensor) -> candle_core::Result<Tensor> {
    let m = raw.dim(D::Minus1)?;
    let device = raw.device();
    let strict = (Tensor::tril2(m, DType::F64, device)? - Tensor::eye(m, DType::F64, device)?)?;
    let eye = Tensor::eye(m, DType::F64, device)?;
    let diag = log_diag.exp()?.unsqueeze(D::Minus1)?.broadcast_mul(&eye)?;
    raw.broadcast_mul(&strict)? + diag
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
    /// Added to `Kzz`'s diagonal.
    pub jitter: f64,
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
        Ok(Self {
            z: Var::from_tensor(&z)?,
            q_mu: Var::from_tensor(&q_mu)?,
            q_sqrt_raw: Var::from_tensor(&Tensor::zeros((p, m, m), DType::F64, &device)?)?,
            q_sqrt_log_diag: Var::from_tensor(&q_sqrt_log_diag)?,
            log_lengthscales: Var::from_tensor(&log_lengthscales)?,
            log_variance: Var::from_tensor(&Tensor::new(&[log_variance], &device)?)?,
            jitter,
        })
    }

    /// The trainable variables.
    pub fn vars(&self) -> [&Var; 6] {
        [
            &self.z,
            &self.q_mu,
            &self.q_sqrt_raw,
            &self.q_sqrt_log_diag,
            &self.log_lengthscales,
            &self.log_variance,
        ]
    }

    /// Number of inducing points.
    pub fn inducing(&self) -> usize {
        self.q_mu.dims()[1]
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.q_mu.dims()[0]
    }

    fn device(&self) -> &Device {
        self.z.device()
    }

    /// `chol(Kzz + jitter I)`.
    ///
    /// # Errors
    /// When `Kzz` is not positive definite.
    pub fn kzz_factor(&self) -> candle_core::Result<Tensor> {
        let m = self.inducing();
        let kzz = rbf(&self.z, &self.z, &self.log_lengthscales, &self.log_variance)?;
        let kzz = (kzz + (Tensor::eye(m, DType::F64, self.device())? * self.jitter)?)?;
        cholesky(&kzz)
    }

    /// Marginals of `q(f_p(x))` at the rows of `x` (`[N, Q]`).
    ///
    /// # Errors
    /// On tensor failures.
    pub fn marginals(&self, x: &Tensor) -> candle_core::Result<Marginals> {
        let lz = self.kzz_factor()?;
        self.marginals_with(&lz, x)
    }

    /// [`Self::marginals`] with a precomputed [`Self::kzz_factor`].
    ///
    /// # Errors
    /// On tensor failures.
    pub fn marginals_with(&self, lz: &Tensor, x: &Tensor) -> candle_core::Result<Marginals> {
        let (p, m) = (self.outputs(), self.inducing());
        let n = x.dim(0)?;
        let kzx = rbf(&self.z, x, &self.log_lengthscales, &self.log_variance)?;
        let a = solve_lower(lz, &kzx)?;
        let mean = self.q_mu.matmul(&a)?;
        let l = lower_factor(&self.q_sqrt_raw, &self.q_sqrt_log_diag)?;
        let lt_a = l
            .transpose(1, 2)?
            .matmul(&a.unsqueeze(0)?.broadcast_as((p, m, n))?.contiguous()?)?;
        let explained = lt_a.sqr()?.sum(1)?;
        let prior = self.log_variance.exp()?;
        let reduction = a.sqr()?.sum(0)?;
        let var = explained.broadcast_add(&prior.broadcast_sub(&reduction)?.unsqueeze(0)?)?;
        Ok(Marginals { mean, var })
    }

    /// `KL(q(u) ‖ p(u))`, summed over outputs.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn kl(&self) -> candle_core::Result<Tensor> {
        let (p, m) = (self.outputs(), self.inducing());
        let l = lower_factor(&self.q_sqrt_raw, &self.q_sqrt_log_diag)?;
        let trace = l.sqr()?.sum_all()?;
        let mahalanobis = self.q_mu.sqr()?.sum_all()?;
        let log_det = (self.q_sqrt_log_diag.sum_all()? * 2.0)?;
        ((trace + mahalanobis)? - log_det)?.affine(0.5, -0.5 * (p * m) as f64)
    }
}
