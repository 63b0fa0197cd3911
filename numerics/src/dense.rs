//! One dense layer as a single candle op: `y = act(x W[..in] + W[in])`, the bias being the last
//! row of `W` (`[in + 1, out]`). Forward and backward are direct calls of the `gemm` kernels:
//! composed from candle's ops, a layer is five or more graph nodes whose backward passes (a
//! strided reduction for the bias, comparisons and casts for the activation, zero-filled
//! accumulators for each) cost as much as the products themselves. SAC's networks (ReLU) and the
//! PbRL reward ensembles (LeakyReLU, tanh on the output) are built of it.

use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};

/// What follows a layer's affine map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Activation {
    /// Nothing (an output layer).
    Identity,
    /// `max(0, h)`.
    Relu,
    /// `h` where positive, `slope · h` elsewhere (PyTorch's `LeakyReLU`, slope 0.01 there).
    LeakyRelu(f32),
    /// `tanh(h)`.
    Tanh,
}

impl Activation {
    fn apply(self, y: &mut [f32]) {
        match self {
            Self::Identity => {}
            Self::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
            // `max(h, slope·h)`, as `h.maximum(h * slope)` computes it (slope in (0, 1)).
            Self::LeakyRelu(slope) => y.iter_mut().for_each(|v| *v = v.max(*v * slope)),
            Self::Tanh => y.iter_mut().for_each(|v| *v = v.tanh()),
        }
    }

    /// `g ← g · act'(h)`, the derivative read from the output `y = act(h)`.
    fn backward(self, g: &mut [f32], y: &[f32]) {
        // Selects, not branches, so the loops vectorise.
        match self {
            Self::Identity => {}
            Self::Relu => {
                for (g, y) in g.iter_mut().zip(y) {
                    *g = if *y > 0.0 { *g } else { 0.0 };
                }
            }
            Self::LeakyRelu(slope) => {
                for (g, y) in g.iter_mut().zip(y) {
                    *g = if *y > 0.0 { *g } else { *g * slope };
                }
            }
            Self::Tanh => {
                for (g, y) in g.iter_mut().zip(y) {
                    *g *= 1.0 - y * y;
                }
            }
        }
    }
}

/// The op: an activation, and which gradients its backward pass computes.
#[derive(Debug, Clone, Copy)]
struct Dense {
    activation: Activation,
    /// Whether the weights need a gradient (not when the network is used detached).
    weight_grad: bool,
    /// Whether the input needs one (not for a network's first layer on data).
    input_grad: bool,
}

/// `y = act(x W[..in] + W[in])` for `x` `[B, in]` and `w` `[in + 1, out]` (the bias its last
/// row): one graph node. Gradients reach `w` unless `weight_grad` is false, and `x` unless
/// `input_grad` is false (a first layer on data: its input gradient would be discarded).
///
/// # Errors
/// Shapes that do not chain, data that is not f32 on the CPU.
pub fn dense(
    x: &Tensor,
    w: &Tensor,
    activation: Activation,
    weight_grad: bool,
    input_grad: bool,
) -> candle_core::Result<Tensor> {
    x.apply_op2(
        w,
        Dense {
            activation,
            weight_grad,
            input_grad,
        },
    )
}

/// The weights of dense layers of the given widths (`sizes[0]` inputs, `sizes[last]` outputs),
/// each `[in + 1, out]` with the bias as its last row, uniform in `±1/√fan_in` as PyTorch's
/// `nn.Linear` initialises them (`crate::init::linear` draws the weights, then the biases).
///
/// # Errors
/// On tensor allocation failure.
pub fn layers(
    sizes: &[usize],
    rng: &mut rand_chacha::ChaCha8Rng,
    device: &candle_core::Device,
) -> candle_core::Result<Vec<candle_core::Var>> {
    sizes
        .windows(2)
        .map(|w| {
            let (fan_in, fan_out) = (w[0], w[1]);
            let values = crate::init::linear(rng, fan_in, fan_out);
            candle_core::Var::from_tensor(&Tensor::from_vec(values, (fan_in + 1, fan_out), device)?)
        })
        .collect()
}

/// `dst[m×n] = lhs[m×k] · rhs[k×n]` (+ `dst` when `accumulate`), every matrix given by its
/// row and column strides.
#[allow(clippy::too_many_arguments)]
fn product(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    (dst_rs, dst_cs): (isize, isize),
    accumulate: bool,
    lhs: &[f32],
    (lhs_rs, lhs_cs): (isize, isize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (isize, isize),
) {
    // SAFETY: every slice is long enough for the shape and strides the callers pass (checked in
    // `Dense::cpu_fwd` and derived from it in `Dense::bwd`); `dst` does not alias the inputs.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            dst_cs,
            dst_rs,
            accumulate,
            lhs.as_ptr(),
            lhs_cs,
            lhs_rs,
            rhs.as_ptr(),
            rhs_cs,
            rhs_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

fn f32_data<'a>(storage: &'a CpuStorage, layout: &Layout) -> candle_core::Result<&'a [f32]> {
    crate::op::contiguous(storage, layout, "dense layer")
}

impl CustomOp2 for Dense {
    fn name(&self) -> &'static str {
        "dense"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (x, w) = (f32_data(s1, l1)?, f32_data(s2, l2)?);
        let (b, inputs) = l1.shape().dims2()?;
        let (rows, out) = l2.shape().dims2()?;
        if rows != inputs + 1 {
            return Err(crate::op::error(
                "dense layer",
                format!("{inputs} inputs but weights of {rows} rows"),
            ));
        }
        let bias = &w[inputs * out..];
        let mut y: Vec<f32> = Vec::with_capacity(b * out);
        for _ in 0..b {
            y.extend_from_slice(bias);
        }
        let stride = |cols: usize| (cols as isize, 1isize);
        product(
            (b, out, inputs),
            &mut y,
            stride(out),
            true,
            x,
            stride(inputs),
            &w[..inputs * out],
            stride(out),
        );
        self.activation.apply(&mut y);
        Ok((CpuStorage::F32(y), Shape::from_dims(&[b, out])))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        y: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (b, inputs) = x.dims2()?;
        let out = w.dim(1)?;
        let grad = grad.contiguous()?;
        let mut g: Vec<f32> = with_f32(&grad, <[f32]>::to_vec)?;
        with_f32(y, |y| self.activation.backward(&mut g, y))?;
        let dx = if self.input_grad {
            // dx = g · W[..in]ᵀ: W read transposed through its strides.
            let mut dx = vec![0.0f32; b * inputs];
            with_f32(w, |w| {
                product(
                    (b, inputs, out),
                    &mut dx,
                    (inputs as isize, 1),
                    false,
                    &g,
                    (out as isize, 1),
                    &w[..inputs * out],
                    (1, out as isize),
                );
            })?;
            Some(Tensor::from_vec(dx, (b, inputs), x.device())?)
        } else {
            None
        };
        let dw = if self.weight_grad {
            let mut dw = vec![0.0f32; (inputs + 1) * out];
            // dW[..in] = xᵀ · g; the bias row is the column sums of g.
            with_f32(x, |x| {
                product(
                    (inputs, out, b),
                    &mut dw[..inputs * out],
                    (out as isize, 1),
                    false,
                    x,
                    (1, inputs as isize),
                    &g,
                    (out as isize, 1),
                );
            })?;
            let bias = &mut dw[inputs * out..];
            for row in g.chunks_exact(out) {
                for (acc, v) in bias.iter_mut().zip(row) {
                    *acc += v;
                }
            }
            Some(Tensor::from_vec(dw, (inputs + 1, out), w.device())?)
        } else {
            None
        };
        Ok((dx, dw))
    }
}

/// Runs `f` on a contiguous f32 tensor's data without copying it.
fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> candle_core::Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let candle_core::Storage::Cpu(cpu) = &*storage else {
        return Err(crate::op::error("dense layer", "expected a CPU tensor"));
    };
    Ok(f(f32_data(cpu, layout)?))
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Var};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn loss(y: &Tensor) -> Tensor {
        let n = y.elem_count();
        let w: Vec<f32> = (0..n).map(|i| ((i as f32) * 0.7).sin()).collect();
        (y * Tensor::from_vec(w, y.shape(), y.device()).unwrap())
            .unwrap()
            .sum_all()
            .unwrap()
    }

    /// The same layer from candle's own ops.
    fn reference(x: &Tensor, w: &Tensor, activation: Activation) -> Tensor {
        let ones = Tensor::ones((x.dim(0).unwrap(), 1), DType::F32, x.device()).unwrap();
        let h = Tensor::cat(&[x, &ones], 1).unwrap().matmul(w).unwrap();
        match activation {
            Activation::Identity => h,
            Activation::Relu => h.relu().unwrap(),
            Activation::LeakyRelu(slope) => h.maximum(&(&h * f64::from(slope)).unwrap()).unwrap(),
            Activation::Tanh => h.tanh().unwrap(),
        }
    }

    fn values(store: &candle_core::backprop::GradStore, var: &Var) -> Vec<f32> {
        store
            .get(var.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap()
    }

    #[test]
    fn the_dense_layer_and_its_gradients_match_candles_own_ops() {
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (b, inputs, out) = (5, 4, 3);
        let x: Vec<f32> = (0..b * inputs)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let w: Vec<f32> = (0..(inputs + 1) * out)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        for activation in [
            Activation::Identity,
            Activation::Relu,
            Activation::LeakyRelu(0.01),
            Activation::Tanh,
        ] {
            let xv = Var::from_tensor(&Tensor::from_vec(x.clone(), (b, inputs), &device).unwrap())
                .unwrap();
            let wv =
                Var::from_tensor(&Tensor::from_vec(w.clone(), (inputs + 1, out), &device).unwrap())
                    .unwrap();
            let y = dense(xv.as_tensor(), wv.as_tensor(), activation, true, true).unwrap();
            let expected = reference(xv.as_tensor(), wv.as_tensor(), activation);
            let diff: f32 = (&y - &expected)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar()
                .unwrap();
            assert!(diff < 1e-5, "{activation:?}: forward differs by {diff}");
            let grads = loss(&y).backward().unwrap();
            let reference_grads = loss(&expected).backward().unwrap();
            for var in [&xv, &wv] {
                let (a, r) = (values(&grads, var), values(&reference_grads, var));
                for (a, r) in a.iter().zip(&r) {
                    assert!(
                        (a - r).abs() < 1e-5,
                        "{activation:?}: gradient {a} vs candle's {r}"
                    );
                }
            }
        }
    }

    #[test]
    fn gradients_that_are_not_asked_for_are_not_made() {
        let device = Device::Cpu;
        let x = Var::from_tensor(&Tensor::ones((2, 3), DType::F32, &device).unwrap()).unwrap();
        let w = Var::from_tensor(&Tensor::ones((4, 2), DType::F32, &device).unwrap()).unwrap();
        for (weight_grad, input_grad) in [(true, false), (false, true)] {
            let y = dense(
                x.as_tensor(),
                w.as_tensor(),
                Activation::Tanh,
                weight_grad,
                input_grad,
            )
            .unwrap();
            let grads = loss(&y).backward().unwrap();
            assert_eq!(grads.get(w.as_tensor()).is_some(), weight_grad);
            assert_eq!(grads.get(x.as_tensor()).is_some(), input_grad);
        }
    }

    #[test]
    fn weights_that_do_not_chain_are_refused_by_name() {
        let device = Device::Cpu;
        let x = Tensor::ones((2, 3), DType::F32, &device).unwrap();
        let w = Tensor::ones((3, 2), DType::F32, &device).unwrap();
        let error = dense(&x, &w, Activation::Relu, true, true).unwrap_err();
        assert!(
            error.to_string().contains("3 inputs but weights of 3 rows"),
            "{error}"
        );
    }
}
