//! Small fully connected networks on candle, initialised from a seeded generator (candle's own
//! initialisers draw from an unseeded one), and Adam over their parameters with host-side state
//! that a checkpoint can hold.

use std::collections::HashMap;

use auc_numerics::dense::{Activation, dense};
use candle_core::{DType, Device, Tensor, Var};
use rand_chacha::ChaCha8Rng;

/// A multilayer perceptron with ReLU between layers and a linear output; each layer is a
/// [`dense`] op whose weights carry the bias as their last row.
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
        let layers = auc_numerics::dense::layers(sizes, rng, device)?;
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
            let activation = if i + 1 < self.layers.len() {
                Activation::Relu
            } else {
                Activation::Identity
            };
            let w = if detached {
                w.as_tensor().detach()
            } else {
                w.as_tensor().clone()
            };
            h = dense(&h, &w, activation, !detached, true)?;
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
