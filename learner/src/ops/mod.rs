//! The two linear-algebra operations candle lacks, as custom ops: a Cholesky factorisation and a
//! lower-triangular solve, each with its analytic backward pass; and a kernel's squared
//! distances, which candle can build only through a broadcast difference per input dimension.
//!
//! With whitened inducing variables these are the only matrix decompositions the ELBO needs.
//! Forward and backward passes run on contiguous f64 data — in nalgebra for one matrix, as
//! row-major loops for a batch (below) — and the backward passes return plain tensors: first
//! derivatives are all the ELBO needs.
//!
//! * [`cholesky`]: `A = L Lᵀ`. Backward (Murray 2016, "Differentiation of the Cholesky
//!   decomposition", eq. 10): with `Φ(X)` the lower triangle of `X` with its diagonal halved,
//!   `Ā = sym(L⁻ᵀ Φ(Lᵀ L̄) L⁻¹)`, where `L̄` is first restricted to the lower triangle (the
//!   upper triangle of `L` is not a function of `A`) and `sym(X) = (X + Xᵀ)/2` (the forward pass
//!   reads the lower triangle of a matrix that is symmetric by construction).
//! * [`solve_lower`] / [`solve_lower_transposed`]: `X = L⁻¹B` / `X = L⁻ᵀB`. Backward of
//!   `X = L⁻¹B`: `B̄ = L⁻ᵀ X̄`, `L̄ = −tril(B̄ Xᵀ)`; of `X = L⁻ᵀB`: `B̄ = L⁻¹ X̄`,
//!   `L̄ = −tril(X B̄ᵀ)`.
//! * [`squared_distances`]: `D_mn = ‖a_m − b_n‖²`. Backward: `ā_m = 2 Σ_n D̄_mn (a_m − b_n)`,
//!   `b̄_n = 2 Σ_m D̄_mn (b_n − a_m)`.
//!
//! Inputs may carry leading batch dimensions: `[.., n, n]` for `L`/`A`, `[.., n, k]` for `B`.
//! A batch of solves or Cholesky backward passes (a kernel per output) runs row-major
//! substitutions, a row of `B` at a time; one matrix keeps nalgebra's column-at-a-time solve,
//! which the recorded figures of the shared-kernel model were produced with (the two agree to
//! rounding, not bit for bit).

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor};
use nalgebra::DMatrix;

/// Why a factorisation failed, surfaced through candle's error type.
fn op_error(message: String) -> candle_core::Error {
    candle_core::Error::Msg(message)
}

/// The f64 data of a storage as one contiguous slice, with its dims.
fn contiguous_f64<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
    op: &str,
) -> candle_core::Result<(&'a [f64], Vec<usize>)> {
    Ok((
        auc_numerics::op::contiguous(storage, layout, op)?,
        layout.dims().to_vec(),
    ))
}

/// Splits dims into (batch count, rows, columns).
fn batch_dims(dims: &[usize], op: &str) -> candle_core::Result<(usize, usize, usize)> {
    match dims {
        [.., r, c] => Ok((dims[..dims.len() - 2].iter().product(), *r, *c)),
        _ => Err(op_error(format!(
            "{op}: expected a matrix, got shape {dims:?}"
        ))),
    }
}

/// A row-major `rows × cols` slice as an nalgebra (column-major) matrix.
fn matrix(data: &[f64], rows: usize, cols: usize) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, data)
}

fn push_row_major(out: &mut Vec<f64>, m: &DMatrix<f64>) {
    for r in 0..m.nrows() {
        for c in 0..m.ncols() {
            out.push(m[(r, c)]);
        }
    }
}

/// `L = chol(A)` for a symmetric positive-definite `A` (batched over leading dims).
#[derive(Debug, Clone, Copy)]
struct Cholesky;

impl CustomOp1 for Cholesky {
    fn name(&self) -> &'static str {
        "cholesky"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (data, dims) = contiguous_f64(storage, layout, "cholesky")?;
        let (batch, n, m) = batch_dims(&dims, "cholesky")?;
        if n != m {
            return Err(op_error(format!(
                "cholesky: expected a square matrix, got {n}×{m}"
            )));
        }
        let mut out = Vec::with_capacity(data.len());
        for b in 0..batch {
            let a = matrix(&data[b * n * n..(b + 1) * n * n], n, n);
            let chol = nalgebra::Cholesky::new(a).ok_or_else(|| {
                op_error(format!(
                    "cholesky: matrix {b} of {batch} ({n}×{n}) is not positive definite"
                ))
            })?;
            push_row_major(&mut out, &chol.l());
        }
        Ok((CpuStorage::F64(out), Shape::from_dims(&dims)))
    }

    fn bwd(
        &self,
        _arg: &Tensor,
        l: &Tensor,
        grad_l: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let dims = l.dims().to_vec();
        let (batch, n, _) = batch_dims(&dims, "cholesky backward")?;
        let l_data = host(l)?;
        let g_data = host(grad_l)?;
        if batch > 1 {
            let mut out = vec![0.0; l_data.len()];
            for b in 0..batch {
                let range = b * n * n..(b + 1) * n * n;
                cholesky_backward(
                    &l_data[range.clone()],
                    &g_data[range.clone()],
                    &mut out[range],
                    n,
                )?;
            }
            return Ok(Some(Tensor::from_vec(out, dims, l.device())?));
        }
        let mut out = Vec::with_capacity(l_data.len());
        for b in 0..batch {
            let l = matrix(&l_data[b * n * n..(b + 1) * n * n], n, n);
            // The upper triangle of L is not a function of A.
            let g = matrix(&g_data[b * n * n..(b + 1) * n * n], n, n).lower_triangle();
            // Φ(Lᵀ L̄): the lower triangle with its diagonal halved.
            let mut p = (l.transpose() * g).lower_triangle();
            for i in 0..n {
                p[(i, i)] *= 0.5;
            }
            // L⁻ᵀ P L⁻¹ = (L⁻ᵀ (L⁻ᵀ P)ᵀ)ᵀ.
            let left = tr_solve(&l, p)?;
            let grad_a = tr_solve(&l, left.transpose())?.transpose();
            let grad_a = (&grad_a + grad_a.transpose()) * 0.5;
            push_row_major(&mut out, &grad_a);
        }
        Ok(Some(Tensor::from_vec(out, dims, l.device())?))
    }
}

/// `X = L⁻¹ B` (or `L⁻ᵀ B` when `transposed`) for lower-triangular `L`.
#[derive(Debug, Clone, Copy)]
struct SolveLower {
    transposed: bool,
}

impl CustomOp2 for SolveLower {
    fn name(&self) -> &'static str {
        if self.transposed {
            "solve_lower_transposed"
        } else {
            "solve_lower"
        }
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let name = self.name();
        let (l_data, l_dims) = contiguous_f64(s1, l1, name)?;
        let (b_data, b_dims) = contiguous_f64(s2, l2, name)?;
        let (batch, n, n2) = batch_dims(&l_dims, name)?;
        let (batch_b, rows, k) = batch_dims(&b_dims, name)?;
        if n != n2 || rows != n || batch != batch_b {
            return Err(op_error(format!(
                "{name}: shapes {l_dims:?} and {b_dims:?} do not match"
            )));
        }
        if batch > 1 {
            let mut out = b_data.to_vec();
            for b in 0..batch {
                let l = &l_data[b * n * n..(b + 1) * n * n];
                let x = &mut out[b * n * k..(b + 1) * n * k];
                let solved = if self.transposed {
                    substitute_transposed(l, x, n, k)
                } else {
                    substitute(l, x, n, k)
                };
                if !solved {
                    return Err(op_error(format!(
                        "{name}: matrix {b} of {batch} is singular"
                    )));
                }
            }
            return Ok((CpuStorage::F64(out), Shape::from_dims(&b_dims)));
        }
        let mut out = Vec::with_capacity(b_data.len());
        for b in 0..batch {
            let l = matrix(&l_data[b * n * n..(b + 1) * n * n], n, n);
            let mut x = matrix(&b_data[b * n * k..(b + 1) * n * k], n, k);
            let solved = if self.transposed {
                l.tr_solve_lower_triangular_mut(&mut x)
            } else {
                l.solve_lower_triangular_mut(&mut x)
            };
            if !solved {
                return Err(op_error(format!(
                    "{name}: matrix {b} of {batch} is singular"
                )));
            }
            push_row_major(&mut out, &x);
        }
        Ok((CpuStorage::F64(out), Shape::from_dims(&b_dims)))
    }

    fn bwd(
        &self,
        l: &Tensor,
        _b: &Tensor,
        x: &Tensor,
        grad_x: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let l_dims = l.dims().to_vec();
        let x_dims = x.dims().to_vec();
        let (batch, n, _) = batch_dims(&l_dims, "solve backward")?;
        let (_, _, k) = batch_dims(&x_dims, "solve backward")?;
        let (l_data, x_data, g_data) = (host(l)?, host(x)?, host(grad_x)?);
        if batch > 1 {
            let (grad_l, grad_b) = self.batched_bwd(&l_data, &x_data, g_data, (batch, n, k))?;
            return Ok((
                Some(Tensor::from_vec(grad_l, l_dims, l.device())?),
                Some(Tensor::from_vec(grad_b, x_dims, l.device())?),
            ));
        }
        let mut grad_l = Vec::with_capacity(l_data.len());
        let mut grad_b = Vec::with_capacity(x_data.len());
        for b in 0..batch {
            let l = matrix(&l_data[b * n * n..(b + 1) * n * n], n, n);
            let x = matrix(&x_data[b * n * k..(b + 1) * n * k], n, k);
            let g = matrix(&g_data[b * n * k..(b + 1) * n * k], n, k);
            let (gb, outer) = if self.transposed {
                let mut gb = g;
                if !l.solve_lower_triangular_mut(&mut gb) {
                    return Err(op_error("solve backward: singular factor".into()));
                }
                let outer = &x * gb.transpose();
                (gb, outer)
            } else {
                let gb = tr_solve(&l, g)?;
                let outer = &gb * x.transpose();
                (gb, outer)
            };
            push_row_major(&mut grad_l, &(-outer).lower_triangle());
            push_row_major(&mut grad_b, &gb);
        }
        Ok((
            Some(Tensor::from_vec(grad_l, l_dims, l.device())?),
            Some(Tensor::from_vec(grad_b, x_dims, l.device())?),
        ))
    }
}

impl SolveLower {
    /// The backward pass on row-major data for a batch of systems: `(L̄, B̄)`.
    fn batched_bwd(
        &self,
        l_data: &[f64],
        x_data: &[f64],
        mut g_data: Vec<f64>,
        (batch, n, k): (usize, usize, usize),
    ) -> candle_core::Result<(Vec<f64>, Vec<f64>)> {
        let mut grad_l = vec![0.0; l_data.len()];
        for b in 0..batch {
            let l = &l_data[b * n * n..(b + 1) * n * n];
            let x = &x_data[b * n * k..(b + 1) * n * k];
            let gb = &mut g_data[b * n * k..(b + 1) * n * k];
            // X = L⁻¹B: B̄ = L⁻ᵀ X̄, L̄ = −tril(B̄ Xᵀ); X = L⁻ᵀB: B̄ = L⁻¹ X̄, L̄ = −tril(X B̄ᵀ).
            let solved = if self.transposed {
                substitute(l, gb, n, k)
            } else {
                substitute_transposed(l, gb, n, k)
            };
            if !solved {
                return Err(op_error("solve backward: singular factor".into()));
            }
            let (left, right): (&[f64], &[f64]) = if self.transposed { (x, gb) } else { (gb, x) };
            let out = &mut grad_l[b * n * n..(b + 1) * n * n];
            for r in 0..n {
                let row = &left[r * k..(r + 1) * k];
                for c in 0..=r {
                    let other = &right[c * k..(c + 1) * k];
                    out[r * n + c] = -dot(row, other);
                }
            }
        }
        Ok((grad_l, g_data))
    }
}

/// [`Cholesky`]'s backward pass for one row-major `n × n` factor `l` and its gradient `g`,
/// written into `out`: `sym(L⁻ᵀ Φ(Lᵀ tril(L̄)) L⁻¹)`.
fn cholesky_backward(l: &[f64], g: &[f64], out: &mut [f64], n: usize) -> candle_core::Result<()> {
    // P = Lᵀ tril(L̄): row i of P gathers L[k, i] · row k of tril(L̄), k ≥ i.
    let mut p = vec![0.0; n * n];
    for k in 0..n {
        let g_row = &g[k * n..k * n + k + 1];
        for i in 0..=k {
            let factor = l[k * n + i];
            for (y, x) in p[i * n..i * n + k + 1].iter_mut().zip(g_row) {
                *y += factor * x;
            }
        }
    }
    // Φ: the lower triangle with its diagonal halved.
    for i in 0..n {
        p[i * n + i] *= 0.5;
        p[i * n + i + 1..(i + 1) * n].fill(0.0);
    }
    // X = L⁻ᵀ (L⁻ᵀ P)ᵀ is the transpose of L⁻ᵀ P L⁻¹, whose symmetric part is the gradient.
    if !substitute_transposed(l, &mut p, n, n) {
        return Err(op_error("cholesky backward: singular factor".into()));
    }
    let mut x: Vec<f64> = (0..n * n).map(|i| p[(i % n) * n + i / n]).collect();
    if !substitute_transposed(l, &mut x, n, n) {
        return Err(op_error("cholesky backward: singular factor".into()));
    }
    for r in 0..n {
        for c in 0..n {
            out[r * n + c] = 0.5 * (x[r * n + c] + x[c * n + r]);
        }
    }
    Ok(())
}

/// `Σ_t a_t b_t` with four running sums (so it vectorises).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut lanes = [0.0; 4];
    let (a4, b4) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = a4
        .remainder()
        .iter()
        .zip(b4.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in a4.zip(b4) {
        for k in 0..4 {
            lanes[k] += x[k] * y[k];
        }
    }
    (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]) + tail
}

/// `B ← L⁻¹ B` in place for a lower-triangular `L` (`n × n`) and `B` (`n × k`), both
/// row-major: forward substitution one row of `B` at a time (contiguous, so it vectorises,
/// unlike nalgebra's column-at-a-time solve on row-major data converted to column-major).
/// False for a zero on the diagonal.
fn substitute(l: &[f64], b: &mut [f64], n: usize, k: usize) -> bool {
    for i in 0..n {
        let (done, rest) = b.split_at_mut(i * k);
        let row = &mut rest[..k];
        for j in 0..i {
            let factor = l[i * n + j];
            for (y, x) in row.iter_mut().zip(&done[j * k..(j + 1) * k]) {
                *y -= factor * x;
            }
        }
        let diag = l[i * n + i];
        if diag == 0.0 {
            return false;
        }
        row.iter_mut().for_each(|y| *y /= diag);
    }
    true
}

/// `B ← L⁻ᵀ B` in place, as [`substitute`] (back substitution with `Lᵀ`).
fn substitute_transposed(l: &[f64], b: &mut [f64], n: usize, k: usize) -> bool {
    for i in (0..n).rev() {
        let (head, done) = b.split_at_mut((i + 1) * k);
        let row = &mut head[i * k..];
        for j in i + 1..n {
            let factor = l[j * n + i];
            for (y, x) in row.iter_mut().zip(&done[(j - i - 1) * k..(j - i) * k]) {
                *y -= factor * x;
            }
        }
        let diag = l[i * n + i];
        if diag == 0.0 {
            return false;
        }
        row.iter_mut().for_each(|y| *y /= diag);
    }
    true
}

/// `D[b, m, n] = ‖A[b, m] − B[b, n]‖²` for `A` `[.., M, Q]` and `B` `[.., N, Q]` (the same
/// batch dims): a kernel's squared distances without the `[.., M, N, Q]` differences that
/// broadcasting would build (and reduce again in the backward pass).
#[derive(Debug, Clone, Copy)]
struct SquaredDistances;

/// Splits two operands' dims into (batch count, rows of `A`, rows of `B`, columns).
fn distance_dims(
    a: &[usize],
    b: &[usize],
    op: &str,
) -> candle_core::Result<(usize, usize, usize, usize)> {
    let (batch, m, q) = batch_dims(a, op)?;
    let (_, n, q_b) = batch_dims(b, op)?;
    if q != q_b || a[..a.len() - 2] != b[..b.len() - 2] {
        return Err(op_error(format!(
            "{op}: shapes {a:?} and {b:?} do not match"
        )));
    }
    Ok((batch, m, n, q))
}

impl CustomOp2 for SquaredDistances {
    fn name(&self) -> &'static str {
        "squared_distances"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let name = self.name();
        let (a, a_dims) = contiguous_f64(s1, l1, name)?;
        let (b, b_dims) = contiguous_f64(s2, l2, name)?;
        let (batch, m, n, q) = distance_dims(&a_dims, &b_dims, name)?;
        let mut out = Vec::with_capacity(batch * m * n);
        for k in 0..batch {
            let (a, b) = (
                &a[k * m * q..(k + 1) * m * q],
                &b[k * n * q..(k + 1) * n * q],
            );
            for row in a.chunks_exact(q) {
                for other in b.chunks_exact(q) {
                    out.push(
                        row.iter()
                            .zip(other)
                            .fold(0.0, |s, (x, y)| s + (x - y) * (x - y)),
                    );
                }
            }
        }
        let mut dims = a_dims[..a_dims.len() - 1].to_vec();
        dims.push(n);
        Ok((CpuStorage::F64(out), Shape::from_dims(&dims)))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _d: &Tensor,
        grad_d: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        // ∂/∂A[m] = 2 Σ_n G[m, n] (A[m] − B[n]); ∂/∂B[n] = 2 Σ_m G[m, n] (B[n] − A[m]).
        let (batch, m, n, q) = distance_dims(a.dims(), b.dims(), "squared_distances backward")?;
        let (a_data, b_data, g) = (host(a)?, host(b)?, host(grad_d)?);
        let mut grad_a = vec![0.0; a_data.len()];
        let mut grad_b = vec![0.0; b_data.len()];
        for k in 0..batch {
            let a = &a_data[k * m * q..(k + 1) * m * q];
            let b = &b_data[k * n * q..(k + 1) * n * q];
            let g = &g[k * m * n..(k + 1) * m * n];
            let ga = &mut grad_a[k * m * q..(k + 1) * m * q];
            let gb = &mut grad_b[k * n * q..(k + 1) * n * q];
            for i in 0..m {
                for j in 0..n {
                    let w = 2.0 * g[i * n + j];
                    for c in 0..q {
                        let d = w * (a[i * q + c] - b[j * q + c]);
                        ga[i * q + c] += d;
                        gb[j * q + c] -= d;
                    }
                }
            }
        }
        Ok((
            Some(Tensor::from_vec(grad_a, a.shape(), a.device())?),
            Some(Tensor::from_vec(grad_b, b.shape(), b.device())?),
        ))
    }
}

/// A tensor's f64 data, row-major.
fn host(t: &Tensor) -> candle_core::Result<Vec<f64>> {
    t.flatten_all()?.to_vec1::<f64>()
}

/// `L⁻ᵀ B`.
fn tr_solve(l: &DMatrix<f64>, mut b: DMatrix<f64>) -> candle_core::Result<DMatrix<f64>> {
    if l.tr_solve_lower_triangular_mut(&mut b) {
        Ok(b)
    } else {
        Err(op_error("backward: singular factor".into()))
    }
}

/// The lower Cholesky factor of each symmetric positive-definite matrix in `a` (`[.., n, n]`).
///
/// # Errors
/// When a matrix is not positive definite, not square, or not f64.
pub fn cholesky(a: &Tensor) -> candle_core::Result<Tensor> {
    a.contiguous()?.apply_op1(Cholesky)
}

/// `L⁻¹ B` for lower-triangular `L` (`[.., n, n]`) and `B` (`[.., n, k]`).
///
/// # Errors
/// On mismatched shapes or a singular `L`.
pub fn solve_lower(l: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    l.contiguous()?
        .apply_op2(&b.contiguous()?, SolveLower { transposed: false })
}

/// `L⁻ᵀ B` for lower-triangular `L` (`[.., n, n]`) and `B` (`[.., n, k]`).
///
/// # Errors
/// On mismatched shapes or a singular `L`.
pub fn solve_lower_transposed(l: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    l.contiguous()?
        .apply_op2(&b.contiguous()?, SolveLower { transposed: true })
}

/// Squared Euclidean distances `[.., M, N]` between the rows of `a` (`[.., M, Q]`) and `b`
/// (`[.., N, Q]`), with the same batch dims.
///
/// # Errors
/// On mismatched shapes or data that is not f64.
pub fn squared_distances(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    a.contiguous()?
        .apply_op2(&b.contiguous()?, SquaredDistances)
}

#[cfg(test)]
mod tests;
