//! Adam (Kingma & Ba 2015) over candle variables, with state that can follow a parameter as it
//! grows (new local variational parameters join with zero moments).
//!
//! The moments live in plain `Vec<f64>`s and the update is a plain loop: the parameters are
//! small, and a dozen candle operations per parameter per step would cost more than the maths.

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
    m: Vec<f64>,
    v: Vec<f64>,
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
    pub fn new(vars: &[&Var], config: AdamConfig) -> candle_core::Result<Self> {
        let slots = vars
            .iter()
            .map(|var| Slot {
                var: (*var).clone(),
                m: vec![0.0; var.elem_count()],
                v: vec![0.0; var.elem_count()],
                steps: 0,
            })
            .collect();
        Ok(Self { config, slots })
    }

    /// The step size.
    pub fn learning_rate(&self) -> f64 {
        self.config.learning_rate
    }

    /// Sets the step size.
    pub fn set_learning_rate(&mut self, learning_rate: f64) {
        self.config.learning_rate = learning_rate;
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
            let g: Vec<f64> = g.flatten_all()?.to_vec1()?;
            let mut theta: Vec<f64> = slot.var.as_tensor().flatten_all()?.to_vec1()?;
            slot.steps += 1;
            Self::update(&c, slot.steps, &mut theta, &g, &mut slot.m, &mut slot.v);
            slot.var.set(&Tensor::from_vec(
                theta,
                slot.var.shape(),
                slot.var.device(),
            )?)?;
        }
        Ok(())
    }

    /// One step on `var` with an explicitly given gradient (for a parameter whose gradient is
    /// computed in closed form rather than by backpropagation).
    ///
    /// # Errors
    /// When `var` is not managed here or `grad` has the wrong length.
    pub fn step_one(&mut self, var: &Var, grad: &[f64]) -> candle_core::Result<()> {
        let c = self.config;
        let slot = self
            .slots
            .iter_mut()
            .find(|s| s.var.as_tensor().id() == var.as_tensor().id())
            .ok_or_else(|| candle_core::Error::Msg("Adam::step_one: unknown variable".into()))?;
        if grad.len() != slot.m.len() {
            return Err(candle_core::Error::Msg(
                "Adam::step_one: gradient of the wrong length".into(),
            ));
        }
        let mut theta: Vec<f64> = slot.var.as_tensor().flatten_all()?.to_vec1()?;
        slot.steps += 1;
        Self::update(&c, slot.steps, &mut theta, grad, &mut slot.m, &mut slot.v);
        slot.var.set(&Tensor::from_vec(
            theta,
            slot.var.shape(),
            slot.var.device(),
        )?)
    }

    fn update(
        c: &AdamConfig,
        steps: i32,
        theta: &mut [f64],
        g: &[f64],
        m: &mut [f64],
        v: &mut [f64],
    ) {
        let bias1 = 1.0 - c.beta1.powi(steps);
        let bias2 = 1.0 - c.beta2.powi(steps);
        for (((theta, g), m), v) in theta.iter_mut().zip(g).zip(m).zip(v) {
            *m = c.beta1 * *m + (1.0 - c.beta1) * g;
            *v = c.beta2 * *v + (1.0 - c.beta2) * g * g;
            *theta -= c.learning_rate * (*m / bias1) / ((*v / bias2).sqrt() + c.eps);
        }
    }

    /// Replaces variable `old` by `new`, whose leading dimension has grown: the moments of the
    /// existing rows are kept and the new rows start at zero.
    ///
    /// # Errors
    /// When `old` is not managed here or `new` is smaller.
    pub fn grow(&mut self, old: &Var, new: &Var) -> candle_core::Result<()> {
        let slot = self
            .slots
            .iter_mut()
            .find(|s| s.var.as_tensor().id() == old.as_tensor().id())
            .ok_or_else(|| candle_core::Error::Msg("Adam::grow: unknown variable".into()))?;
        if new.elem_count() < slot.m.len() {
            return Err(candle_core::Error::Msg(
                "Adam::grow: the new variable is smaller".into(),
            ));
        }
        slot.m.resize(new.elem_count(), 0.0);
        slot.v.resize(new.elem_count(), 0.0);
        slot.var = new.clone();
        Ok(())
    }
}
