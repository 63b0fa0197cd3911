//! Small fully connected networks on candle, initialised from a seeded generator (candle's own
//! initialisers draw from an unseeded one), and Adam over their parameters with host-side state
//! that a checkpoint can hold.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A multilayer perceptron with ReLU between layers and a linear output.
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<(Var, Var)>,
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
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut draw = |n: usize| -> Vec<f32> {
                (0..n).map(|_| rng.random_range(-bound..bound)).collect()
            };
            let weight = Tensor::from_vec(draw(fan_in * fan_out), (fan_in, fan_out), device)?;
            let bias = Tensor::from_vec(draw(fan_out), fan_out, device)?;
            layers.push((Var::from_tensor(&weight)?, Var::from_tensor(&bias)?));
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
        let mut h = x.clone();
        for (i, (w, b)) in self.layers.iter().enumerate() {
            let (w, b) = if detached {
                (w.as_tensor().detach(), b.as_tensor().detach())
            } else {
                (w.as_tensor().clone(), b.as_tensor().clone())
            };
            h = h.matmul(&w)?.broadcast_add(&b)?;
            if i + 1 < self.layers.len() {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    /// The parameters, in order.
    pub fn vars(&self) -> Vec<&Var> {
        self.layers.iter().flat_map(|(w, b)| [w, b]).collect()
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

    /// The parameters by name (`{prefix}.{layer}.weight` / `.bias`), for a checkpoint.
    pub fn named(&self, prefix: &str) -> Vec<(String, Tensor)> {
        self.layers
            .iter()
            .enumerate()
            .flat_map(|(i, (w, b))| {
                [
                    (format!("{prefix}.{i}.weight"), w.as_tensor().clone()),
                    (format!("{prefix}.{i}.bias"), b.as_tensor().clone()),
                ]
            })
            .collect()
    }

    /// Loads parameters saved by [`Self::named`].
    ///
    /// # Errors
    /// A missing tensor or one of the wrong shape.
    pub fn load(&self, prefix: &str, tensors: &HashMap<String, Tensor>) -> candle_core::Result<()> {
        for (name, var) in self
            .named(prefix)
            .into_iter()
            .map(|(n, _)| n)
            .zip(self.vars())
        {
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

/// Adam over `f32` variables; moments kept on the host so a checkpoint can save them.
#[derive(Debug)]
pub struct Adam {
    /// Step size.
    pub learning_rate: f64,
    vars: Vec<Var>,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    steps: i32,
}

const BETA1: f32 = 0.9;
const BETA2: f32 = 0.999;
const EPS: f32 = 1e-8;

impl Adam {
    /// Adam over `vars` at zero moments.
    pub fn new(vars: Vec<&Var>, learning_rate: f64) -> Self {
        let m = vars.iter().map(|v| vec![0.0; v.elem_count()]).collect();
        let v2 = vars.iter().map(|v| vec![0.0; v.elem_count()]).collect();
        Self {
            learning_rate,
            vars: vars.into_iter().cloned().collect(),
            m,
            v: v2,
            steps: 0,
        }
    }

    /// One step on every variable with a gradient.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn step(&mut self, grads: &GradStore) -> candle_core::Result<()> {
        self.steps += 1;
        let bias1 = 1.0 - BETA1.powi(self.steps);
        let bias2 = 1.0 - BETA2.powi(self.steps);
        let lr = self.learning_rate as f32;
        for ((var, m), v) in self.vars.iter().zip(&mut self.m).zip(&mut self.v) {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g: Vec<f32> = g.flatten_all()?.to_vec1()?;
            let mut theta: Vec<f32> = var.as_tensor().flatten_all()?.to_vec1()?;
            for (((theta, g), m), v) in theta.iter_mut().zip(&g).zip(m.iter_mut()).zip(v.iter_mut())
            {
                *m = BETA1 * *m + (1.0 - BETA1) * g;
                *v = BETA2 * *v + (1.0 - BETA2) * g * g;
                *theta -= lr * (*m / bias1) / ((*v / bias2).sqrt() + EPS);
            }
            var.set(&Tensor::from_vec(theta, var.shape(), var.device())?)?;
        }
        Ok(())
    }

    /// The state by name, for a checkpoint.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn named(&self, prefix: &str) -> candle_core::Result<Vec<(String, Tensor)>> {
        let device = Device::Cpu;
        let mut out = vec![(
            format!("{prefix}.steps"),
            Tensor::new(&[self.steps as f32], &device)?,
        )];
        for (i, (m, v)) in self.m.iter().zip(&self.v).enumerate() {
            out.push((
                format!("{prefix}.{i}.m"),
                Tensor::from_slice(m, m.len(), &device)?,
            ));
            out.push((
                format!("{prefix}.{i}.v"),
                Tensor::from_slice(v, v.len(), &device)?,
            ));
        }
        Ok(out)
    }

    /// Loads state saved by [`Self::named`].
    ///
    /// # Errors
    /// A missing tensor or one of the wrong size.
    pub fn load(
        &mut self,
        prefix: &str,
        tensors: &HashMap<String, Tensor>,
    ) -> candle_core::Result<()> {
        let get = |name: String| {
            tensors
                .get(&name)
                .ok_or_else(|| candle_core::Error::Msg(format!("checkpoint lacks {name}")))
                .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
        };
        self.steps = get(format!("{prefix}.steps"))?[0] as i32;
        for i in 0..self.m.len() {
            let m = get(format!("{prefix}.{i}.m"))?;
            let v = get(format!("{prefix}.{i}.v"))?;
            if m.len() != self.m[i].len() || v.len() != self.v[i].len() {
                return Err(candle_core::Error::Msg(format!(
                    "{prefix}.{i}: optimiser state of the wrong size"
                )));
            }
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }
}
