//! Meta-Reward-Net's outer gradient (`../shared/PBRL.md` §5, after `MRN train_MRN.py:185-291`).
//!
//! The inner level is one plain SGD step of each critic head on the learned reward,
//! `θ' = θ − η ∇θ MSE(Q(x; θ), y)` with `y_i = r̂(x_i) + γ (1 − done_i) V(s'_i)`; the outer loss is
//! the preference cross-entropy of the looked-ahead critics on the latest labelled pairs,
//! `w · Σ_heads CE([Q'(s⁰₁, a⁰₁), Q'(s⁰₂, a⁰₂)], label)`, the Q-value of each segment's first
//! step. MRN differentiates it by the reward's parameters through `θ'` with PyTorch's
//! `create_graph`. Here the same gradient is analytic: `y` enters the inner gradient linearly,
//! `∂θ'/∂y_i = (2η/B) ∇θ Q(x_i; θ)`, so
//!
//! `∂L_out/∂y_i = (2η/B) Σ_heads ⟨∇θ' L_out, ∇θ Q(x_i; θ)⟩`,
//!
//! a Jacobian-vector product of the critic at `θ` in the direction of the outer gradient at
//! `θ'` (forward mode through the MLP: exact, no second-order graph). The reward's gradient is
//! then `Σ_i (∂L_out/∂y_i) ∇r̂(x_i)` ([`crate::RewardModel::meta_step`]). The unit test checks
//! `∂L_out/∂y` against finite differences.

use auc_controller::sac::nets::Mlp;
use candle_core::{Tensor, Var};

use crate::BaselineError;

/// The outer loss and its derivative by each inner target `y_i`.
#[derive(Debug, Clone, PartialEq)]
pub struct OuterGradient {
    /// `∂L_out/∂y_i`, one per inner row.
    pub coefficients: Vec<f32>,
    /// `L_out` at the looked-ahead critics.
    pub loss: f64,
}

/// The looked-ahead critics' outer loss and `∂L_out/∂y` (see the module's text).
///
/// `x`: the critics' inputs of the inner batch `[B, in]`; `y`: the inner targets `[B]`;
/// `learning_rate`: η; `outer`: the critics' inputs of each outer pair's two first steps
/// `[2P, in]` (first segment, second segment, pair by pair); `targets`: `[P, 2]`; `weight`: w.
///
/// # Errors
/// [`BaselineError::Mismatch`] or [`BaselineError::Rule`] for shapes that do not fit;
/// numerical failures.
pub fn outer_gradient(
    critics: [&Mlp; 2],
    x: &Tensor,
    y: &[f32],
    learning_rate: f64,
    outer: &Tensor,
    targets: &Tensor,
    weight: f64,
) -> Result<OuterGradient, BaselineError> {
    let rows = check(x, y, outer, targets)?;
    let y = Tensor::from_slice(y, (rows, 1), x.device())?;
    let mut coefficients = Tensor::zeros(rows, x.dtype(), x.device())?;
    let mut loss = 0.0;
    for critic in critics {
        let theta = weights(critic)?;
        let ahead = look_ahead(&theta, x, &y, learning_rate)?;
        let vars = ahead
            .iter()
            .map(Var::from_tensor)
            .collect::<candle_core::Result<Vec<_>>>()?;
        let outer_loss = preference_loss(&tensors(&vars), outer, targets, weight)?;
        loss += f64::from(outer_loss.to_scalar::<f32>()?);
        let grads = outer_loss.backward()?;
        let direction = vars
            .iter()
            .map(|v| match grads.get(v.as_tensor()) {
                Some(g) => Ok(g.clone()),
                None => v.as_tensor().zeros_like(),
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        let jvp = directional(&theta, &direction, x)?.squeeze(1)?;
        coefficients = (coefficients + (jvp * (2.0 * learning_rate / rows as f64))?)?;
    }
    Ok(OuterGradient {
        coefficients: coefficients.to_vec1()?,
        loss,
    })
}

/// The outer loss alone, for the given inner targets (what [`outer_gradient`] differentiates;
/// the finite-difference test calls it).
///
/// # Errors
/// As [`outer_gradient`].
pub fn outer_loss(
    critics: [&Mlp; 2],
    x: &Tensor,
    y: &[f32],
    learning_rate: f64,
    outer: &Tensor,
    targets: &Tensor,
    weight: f64,
) -> Result<f64, BaselineError> {
    outer_gradient(critics, x, y, learning_rate, outer, targets, weight).map(|g| g.loss)
}

fn check(x: &Tensor, y: &[f32], outer: &Tensor, targets: &Tensor) -> Result<usize, BaselineError> {
    let (rows, width) = x.dims2()?;
    if rows == 0 {
        return Err(BaselineError::Rule("the inner batch has no rows"));
    }
    if y.len() != rows {
        return Err(BaselineError::mismatch(
            "inner targets, one per inner row",
            rows,
            y.len(),
        ));
    }
    let (outer_rows, outer_width) = outer.dims2()?;
    let (pairs, two) = targets.dims2()?;
    if pairs == 0 {
        return Err(BaselineError::Rule("the outer batch has no pairs"));
    }
    for (what, expected, got) in [
        (
            "outer input features, as the inner rows'",
            width,
            outer_width,
        ),
        ("targets per outer pair", 2, two),
        (
            "outer input rows, two per target pair",
            2 * pairs,
            outer_rows,
        ),
    ] {
        if got != expected {
            return Err(BaselineError::mismatch(what, expected, got));
        }
    }
    Ok(rows)
}

/// A critic's layers, `[in + 1, out]` each (bias as the last row), detached copies.
fn weights(critic: &Mlp) -> candle_core::Result<Vec<Tensor>> {
    critic
        .vars()
        .into_iter()
        .map(|v| v.as_tensor().detach().copy())
        .collect()
}

/// The variables' tensors (still tracked: gradients reach the variables).
fn tensors(vars: &[Var]) -> Vec<Tensor> {
    vars.iter().map(|v| v.as_tensor().clone()).collect()
}

/// One layer's pre-activation `x W[..in] + W[in]`.
fn affine(x: &Tensor, w: &Tensor) -> candle_core::Result<Tensor> {
    let inputs = w.dim(0)? - 1;
    x.matmul(&w.narrow(0, 0, inputs)?)?
        .broadcast_add(&w.narrow(0, inputs, 1)?)
}

/// The critic as a function of its layers (ReLU between, linear output), in plain candle ops
/// so gradients reach the layers given as variables.
fn forward(layers: &[Tensor], x: &Tensor) -> candle_core::Result<Tensor> {
    let mut h = x.clone();
    for (i, w) in layers.iter().enumerate() {
        h = affine(&h, w)?;
        if i + 1 < layers.len() {
            h = h.relu()?;
        }
    }
    Ok(h)
}

/// `θ − η ∇θ MSE(Q(x; θ), y)`.
fn look_ahead(
    theta: &[Tensor],
    x: &Tensor,
    y: &Tensor,
    learning_rate: f64,
) -> candle_core::Result<Vec<Tensor>> {
    let vars = theta
        .iter()
        .map(Var::from_tensor)
        .collect::<candle_core::Result<Vec<_>>>()?;
    let q = forward(&tensors(&vars), x)?;
    let inner = (q - y)?.sqr()?.mean_all()?;
    let grads = inner.backward()?;
    vars.iter()
        .map(|v| match grads.get(v.as_tensor()) {
            Some(g) => v.as_tensor().detach() - (g * learning_rate)?,
            None => Ok(v.as_tensor().detach()),
        })
        .collect()
}

/// `w · CE([Q(first), Q(second)], target)`, mean over the pairs.
fn preference_loss(
    layers: &[Tensor],
    outer: &Tensor,
    targets: &Tensor,
    weight: f64,
) -> candle_core::Result<Tensor> {
    let pairs = targets.dim(0)?;
    let logits = forward(layers, outer)?.reshape((pairs, 2))?;
    crate::reward::cross_entropy(&logits, targets)? * weight
}

/// `d/dε Q(x; θ + ε v)` at 0 for each row of `x` (forward mode through the MLP).
fn directional(theta: &[Tensor], v: &[Tensor], x: &Tensor) -> candle_core::Result<Tensor> {
    let mut h = x.clone();
    let mut dh: Option<Tensor> = None;
    let last = theta.len() - 1;
    for (i, (w, dw)) in theta.iter().zip(v).enumerate() {
        let z = affine(&h, w)?;
        let mut dz = affine(&h, dw)?;
        if let Some(dh) = &dh {
            let inputs = w.dim(0)? - 1;
            dz = (dz + dh.matmul(&w.narrow(0, 0, inputs)?)?)?;
        }
        if i == last {
            return Ok(dz);
        }
        let active = z.gt(0.0)?.to_dtype(z.dtype())?;
        h = z.relu()?;
        dh = Some((dz * active)?);
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use candle_core::Device;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn tensor(rng: &mut ChaCha8Rng, shape: (usize, usize)) -> Tensor {
        let values: Vec<f32> = (0..shape.0 * shape.1)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        Tensor::from_vec(values, shape, &Device::Cpu).unwrap()
    }

    #[test]
    fn the_outer_gradient_matches_finite_differences_on_a_tiny_critic() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let device = Device::Cpu;
        let q1 = Mlp::new(&[3, 5, 4, 1], &mut rng, &device).unwrap();
        let q2 = Mlp::new(&[3, 5, 4, 1], &mut rng, &device).unwrap();
        let rows = 6;
        let x = tensor(&mut rng, (rows, 3));
        let y: Vec<f32> = (0..rows).map(|_| rng.random_range(-2.0..2.0)).collect();
        let outer = tensor(&mut rng, (8, 3));
        let targets = Tensor::new(
            &[[1.0f32, 0.0], [0.0, 1.0], [0.5, 0.5], [0.0, 1.0]],
            &device,
        )
        .unwrap();
        let (lr, weight) = (0.3, 0.1);
        let g = outer_gradient([&q1, &q2], &x, &y, lr, &outer, &targets, weight).unwrap();
        let eps = 1e-2f32;
        let mut largest = 0.0f32;
        for i in 0..rows {
            let mut up = y.clone();
            up[i] += eps;
            let mut down = y.clone();
            down[i] -= eps;
            let numeric = (outer_loss([&q1, &q2], &x, &up, lr, &outer, &targets, weight).unwrap()
                - outer_loss([&q1, &q2], &x, &down, lr, &outer, &targets, weight).unwrap())
                / (2.0 * f64::from(eps));
            let analytic = f64::from(g.coefficients[i]);
            largest = largest.max(analytic.abs() as f32);
            assert!(
                (numeric - analytic).abs() < 2e-3 * analytic.abs().max(1e-3) + 2e-5,
                "row {i}: finite differences {numeric}, analytic {analytic}"
            );
        }
        // The check is not vacuous: the targets move the outer loss.
        assert!(largest > 1e-3, "{:?}", g.coefficients);
    }

    #[test]
    fn shapes_that_do_not_fit_are_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let device = Device::Cpu;
        let q = Mlp::new(&[3, 4, 1], &mut rng, &device).unwrap();
        let x = tensor(&mut rng, (4, 3));
        let outer = tensor(&mut rng, (3, 3));
        let targets = Tensor::new(&[[1.0f32, 0.0]], &device).unwrap();
        let e = outer_gradient([&q, &q], &x, &[0.0; 4], 0.1, &outer, &targets, 0.1).unwrap_err();
        assert!(
            e.to_string()
                .contains("outer input rows, two per target pair: 2 expected, 3 given"),
            "{e}"
        );
        let e = outer_gradient([&q, &q], &x, &[0.0; 3], 0.1, &outer, &targets, 0.1).unwrap_err();
        assert!(
            e.to_string()
                .contains("inner targets, one per inner row: 4 expected, 3 given"),
            "{e}"
        );
    }
}
