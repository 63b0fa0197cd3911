//! Small fully connected networks on candle, initialised from a seeded generator (candle's own
//! initialisers draw from an unseeded one), and Adam over their parameters with host-side state
//! that a checkpoint can hold.

use std::collections::HashMap;

use candle_core::{CpuStorage, CustomOp2, DType, Device, Layout, Shape, Tensor, Var};
use rand_chacha::ChaCha8Rng;

/// One dense layer as a single op: `y = act(x W[..in] + W[in])`, the bias being the last row of
/// `W` (`[in + 1, out]`), `act` ReLU or the identity. Forward and backward are direct calls of
/// the `gemm` kernels: composed from candle's ops, a layer is five graph nodes whose backward
/// passes (a strided reduction for the bias, a comparison and a cast for the ReLU, zero-filled
/// accumulators for each) cost as much as the products themselves.
#[derive(Debug, Clone, Copy)]
struct Dense {
    relu: bool,
    /// Whether the weights need a gradient (not when the network is used detached).
    weight_grad: bool,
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
    auc_numerics::op::contiguous(storage, layout, "dense layer")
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
            return Err(candle_core::Error::Msg(format!(
                "dense layer: {inputs} inputs but weights of {rows} rows"
            )));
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
        if self.relu {
            for v in &mut y {
                *v = v.max(0.0);
            }
        }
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
        if self.relu {
            with_f32(y, |y| {
                // A select, not a branch, so the loop vectorises.
                for (g, y) in g.iter_mut().zip(y) {
                    *g = if *y > 0.0 { *g } else { 0.0 };
                }
            })?;
        }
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
        Ok((Some(Tensor::from_vec(dx, (b, inputs), x.device())?), dw))
    }
}

/// Runs `f` on a contiguous f32 tensor's data without copying it.
fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> candle_core::Result<R> {
    let (storage, layout) = t.storage_and_layout();
    let candle_core::Storage::Cpu(cpu) = &*storage else {
        return Err(candle_core::Error::Msg(
            "dense layer: expected a CPU tensor".into(),
        ));
    };
    Ok(f(f32_data(cpu, layout)?))
}

/// A multilayer perceptron with ReLU between layers and a linear output; each layer is a
/// [`Dense`] op whose weights carry the bias as their last row.
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<Var>,
}

impl Mlp {
    /// Layers of the given widths (`sizes[0]` inputs, `sizes[last]` outputs), weights and biases
    /// uniform in `±1/√fan_in` as PyTorch's `nn.Linear` initialises them.
    ///
    /// # Errors
    /// On tensor allocation failure.
    pub fn new(
        sizes: &[usize],
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> candle_core::Result<Self> {
        let mut layers = Vec::with_capacity(sizes.len().saturating_sub(1));
        for w in sizes.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            let values = auc_numerics::init::linear(rng, fan_in, fan_out);
            layers.push(Var::from_tensor(&Tensor::from_vec(
                values,
                (fan_in + 1, fan_out),
                device,
            )?)?);
        }
        Ok(Self { layers })
    }

    /// `x` (`[B, in]`) through the network.
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.run(x, false)
    }

    /// [`Self::forward`] with the parameters cut from the graph (no gradients reach them).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward_detached(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.run(x, true)
    }

    fn run(&self, x: &Tensor, detached: bool) -> candle_core::Result<Tensor> {
        let mut h = x.contiguous()?;
        for (i, w) in self.layers.iter().enumerate() {
            let op = Dense {
                relu: i + 1 < self.layers.len(),
                weight_grad: !detached,
            };
            let w = if detached {
                w.as_tensor().detach()
            } else {
                w.as_tensor().clone()
            };
            h = h.apply_op2(&w, op)?;
        }
        Ok(h)
    }

    /// The parameters, in order.
    pub fn vars(&self) -> Vec<&Var> {
        self.layers.iter().collect()
    }

    /// Copies another network of the same shape into this one.
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn copy_from(&self, other: &Self) -> candle_core::Result<()> {
        for (mine, theirs) in self.vars().into_iter().zip(other.vars()) {
            mine.set(&theirs.as_tensor().copy()?)?;
        }
        Ok(())
    }

    /// `self ← τ other + (1 − τ) self` (Polyak averaging).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn soft_update_from(&self, other: &Self, tau: f64) -> candle_core::Result<()> {
        for (mine, theirs) in self.vars().into_iter().zip(other.vars()) {
            let mut target: Vec<f32> = mine.as_tensor().flatten_all()?.to_vec1()?;
            let source: Vec<f32> = theirs.as_tensor().flatten_all()?.to_vec1()?;
            let tau = tau as f32;
            for (t, s) in target.iter_mut().zip(&source) {
                *t = tau * s + (1.0 - tau) * *t;
            }
            mine.set(&Tensor::from_vec(target, mine.shape(), mine.device())?)?;
        }
        Ok(())
    }

    /// The parameters by name (`{prefix}.{layer}`: weights with the bias as last row), for a
    /// checkpoint.
    pub fn named(&self, prefix: &str) -> Vec<(String, Tensor)> {
        self.layers
            .iter()
            .enumerate()
            .map(|(i, w)| (format!("{prefix}.{i}"), w.as_tensor().clone()))
            .collect()
    }

    /// The network saved by [`Self::named`] under `prefix`, its widths read from the tensors
    /// (`{prefix}.0`, `{prefix}.1`, ... until one is missing).
    ///
    /// # Errors
    /// No layer under `prefix`, or layers whose widths do not chain.
    pub fn from_named(
        prefix: &str,
        tensors: &HashMap<String, Tensor>,
    ) -> candle_core::Result<Self> {
        let mut layers: Vec<Var> = Vec::new();
        while let Some(t) = tensors.get(&format!("{prefix}.{}", layers.len())) {
            let (rows, cols) = t.dims2()?;
            if rows < 2 || cols == 0 {
                return Err(candle_core::Error::Msg(format!(
                    "{prefix}.{} has shape [{rows}, {cols}]: a layer needs at least one input \
                     row, its bias row, and one output",
                    layers.len()
                )));
            }
            if let Some(previous) = layers.last() {
                let width = previous.dims()[1];
                if rows != width + 1 {
                    return Err(candle_core::Error::Msg(format!(
                        "{prefix}.{} has {rows} rows (inputs and a bias), the layer before gives \
                         {width} outputs",
                        layers.len(),
                    )));
                }
            }
            // A copy: a variable of a live agent would otherwise be shared, not read.
            layers.push(Var::from_tensor(&t.to_dtype(DType::F32)?.copy()?)?);
        }
        if layers.is_empty() {
            return Err(candle_core::Error::Msg(format!("no layer {prefix}.0")));
        }
        Ok(Self { layers })
    }

    /// Every width from the input to the output (`[in, hidden.., out]`; empty for a network of
    /// no layers, which neither constructor makes).
    pub fn layer_widths(&self) -> Vec<usize> {
        let mut widths: Vec<usize> = self
            .layers
            .first()
            .map(|l| l.dims()[0].saturating_sub(1))
            .into_iter()
            .collect();
        widths.extend(self.layers.iter().map(|l| l.dims()[1]));
        widths
    }

    /// Input and output widths (`(0, 0)` for a network of no layers, which neither constructor
    /// makes).
    pub fn widths(&self) -> (usize, usize) {
        match (self.layers.first(), self.layers.last()) {
            (Some(first), Some(last)) => (first.dims()[0].saturating_sub(1), last.dims()[1]),
            _ => (0, 0),
        }
    }

    /// Loads parameters saved by [`Self::named`].
    ///
    /// # Errors
    /// A missing tensor or one of the wrong shape.
    pub fn load(&self, prefix: &str, tensors: &HashMap<String, Tensor>) -> candle_core::Result<()> {
        for (i, var) in self.layers.iter().enumerate() {
            let name = format!("{prefix}.{i}");
            let t = tensors
                .get(&name)
                .ok_or_else(|| candle_core::Error::Msg(format!("checkpoint lacks {name}")))?;
            if t.shape() != var.shape() {
                return Err(candle_core::Error::Msg(format!(
                    "{name} has shape {:?}, expected {:?}",
                    t.shape(),
                    var.shape()
                )));
            }
            var.set(&t.to_dtype(DType::F32)?)?;
        }
        Ok(())
    }
}

/// Adam in the networks' float.
pub type Adam = auc_numerics::Adam<f32>;

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn loss(y: &Tensor) -> Tensor {
        let n = y.elem_count();
        let w: Vec<f32> = (0..n).map(|i| ((i as f32) * 0.7).sin()).collect();
        (y * Tensor::from_vec(w, y.shape(), y.device()).unwrap())
            .unwrap()
            .sum_all()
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
        for relu in [false, true] {
            let xv = Var::from_tensor(&Tensor::from_vec(x.clone(), (b, inputs), &device).unwrap())
                .unwrap();
            let wv =
                Var::from_tensor(&Tensor::from_vec(w.clone(), (inputs + 1, out), &device).unwrap())
                    .unwrap();
            let y = xv
                .as_tensor()
                .apply_op2(
                    wv.as_tensor(),
                    Dense {
                        relu,
                        weight_grad: true,
                    },
                )
                .unwrap();
            // The same layer from candle's own ops.
            let ones = Tensor::ones((b, 1), DType::F32, &device).unwrap();
            let mut reference = Tensor::cat(&[xv.as_tensor(), &ones], 1)
                .unwrap()
                .matmul(wv.as_tensor())
                .unwrap();
            if relu {
                reference = reference.relu().unwrap();
            }
            let diff: f32 = (&y - &reference)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar()
                .unwrap();
            assert!(diff < 1e-5, "forward differs by {diff}");
            let grads = loss(&y).backward().unwrap();
            let reference_grads = loss(&reference).backward().unwrap();
            let grad = |store: &candle_core::backprop::GradStore, var: &Var| -> Vec<f32> {
                store
                    .get(var.as_tensor())
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1()
                    .unwrap()
            };
            for var in [&xv, &wv] {
                let (a, r) = (grad(&grads, var), grad(&reference_grads, var));
                for (a, r) in a.iter().zip(&r) {
                    assert!(
                        (a - r).abs() < 1e-5,
                        "relu {relu}: gradient {a} vs candle's {r}"
                    );
                }
            }
        }
    }
}
