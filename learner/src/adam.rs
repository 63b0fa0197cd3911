//! Adam (Kingma & Ba 2015) over candle variables, with state that can follow a parameter as it
//! grows (new local variational parameters join with zero moments).

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

/// Adam's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Step size.
    pub learning_rate: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator guard.
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            learning_rate: 0.01,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

#[derive(Debug)]
struct Slot {
    var: Var,
    m: Tensor,
    v: Tensor,
    steps: i32,
}

/// Adam over a list of variables; each keeps its own step count for bias correction.
#[derive(Debug)]
pub struct Adam {
    config: AdamConfig,
    slots: Vec<Slot>,
}

impl Adam {
    /// Adam over `vars`, moments at zero.
    ///
    /// # Errors
    /// On tensor allocation failure.
    pub fn new(vars: &[&Var], config: AdamConfig) -> candle_core::Result<Self> {
        let slots = vars
            .iter()
            .map(|var| {
                Ok(Slot {
                    var: (*var).clone(),
                    m: var.zeros_like()?,
                    v: var.zeros_like()?,
                    steps: 0,
                })
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Self { config, slots })
    }

    /// One step on every variable that has a gradient in `grads`.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn step(&mut self, grads: &GradStore) -> candle_core::Result<()> {
        let c = self.config;
        for slot in &mut self.slots {
            let Some(g) = grads.get(slot.var.as_tensor()) else {
                continue;
            };
            slot.steps += 1;
            slot.m = ((&slot.m * c.beta1)? + (g * (1.0 - c.beta1))?)?;
            slot.v = ((&slot.v * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let m_hat = (&slot.m / (1.0 - c.beta1.powi(slot.steps)))?;
            let v_hat = (&slot.v / (1.0 - c.beta2.powi(slot.steps)))?;
            let update = (m_hat / (v_hat.sqrt()? + c.eps)?)?;
            slot.var
                .set(&(slot.var.as_tensor() - (update * c.learning_rate)?)?)?;
        }
        Ok(())
    }

    /// Replaces variable `old` by `new`, whose leading dimension has grown: the moments of the
    /// existing rows are kept and the new rows start at zero.
    ///
    /// # Errors
    /// When `old` is not managed here or the shapes do not extend each other.
    pub fn grow(&mut self, old: &Var, new: &Var) -> candle_core::Result<()> {
        let slot = self
            .slots
            .iter_mut()
            .find(|s| s.var.as_tensor().id() == old.as_tensor().id())
            .ok_or_else(|| candle_core::Error::Msg("Adam::grow: unknown variable".into()))?;
        let rows = new.dim(0)? - slot.m.dim(0)?;
        let mut tail_shape = new.dims().to_vec();
        tail_shape[0] = rows;
        let zeros = Tensor::zeros(tail_shape.as_slice(), new.dtype(), new.device())?;
        slot.m = Tensor::cat(&[&slot.m, &zeros], 0)?;
        slot.v = Tensor::cat(&[&slot.v, &zeros], 0)?;
        slot.var = new.clone();
        Ok(())
    }
}
