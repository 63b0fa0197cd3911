//! Adam (Kingma & Ba 2015) over candle variables, in `f32` (the networks of the controller and
//! the baselines) or `f64` (the learner's variational parameters).
//!
//! The moments live on the host in the variables' own float type, and the update is a plain
//! loop: the parameters are small, and a dozen candle operations per parameter per step would
//! cost more than the maths. Each variable keeps its own step count for the bias correction,
//! so a parameter that joins later (or grows, [`Adam::grow`]) starts its own.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, Var, WithDType};

/// A float Adam can update in.
pub trait Float: WithDType {
    /// The square root.
    fn sqrt(self) -> Self;
    /// `self` to the integer power `n`.
    fn powi(self, n: i32) -> Self;
}

impl Float for f32 {
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }

    fn powi(self, n: i32) -> Self {
        f32::powi(self, n)
    }
}

impl Float for f64 {
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }

    fn powi(self, n: i32) -> Self {
        f64::powi(self, n)
    }
}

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

impl AdamConfig {
    /// PyTorch's defaults at step size `learning_rate`.
    pub fn with_learning_rate(learning_rate: f64) -> Self {
        Self {
            learning_rate,
            ..Self::default()
        }
    }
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
struct Slot<T> {
    var: Var,
    m: Vec<T>,
    v: Vec<T>,
    steps: i32,
}

/// Adam over a list of variables of float type `T`.
#[derive(Debug)]
pub struct Adam<T> {
    config: AdamConfig,
    slots: Vec<Slot<T>>,
}

impl<T: Float> Adam<T> {
    /// Adam over `vars`, moments at zero.
    pub fn new(vars: &[&Var], config: AdamConfig) -> Self {
        let slots = vars
            .iter()
            .map(|var| Slot {
                var: (*var).clone(),
                m: vec![T::zero(); var.elem_count()],
                v: vec![T::zero(); var.elem_count()],
                steps: 0,
            })
            .collect();
        Self { config, slots }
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
        let config = self.config;
        for slot in &mut self.slots {
            let Some(g) = grads.get(slot.var.as_tensor()) else {
                continue;
            };
            let g: Vec<T> = g.flatten_all()?.to_vec1()?;
            slot.update(&config, &g)?;
        }
        Ok(())
    }

    /// One step on `var` with an explicitly given gradient (for a parameter whose gradient is
    /// computed in closed form rather than by backpropagation).
    ///
    /// # Errors
    /// When `var` is not managed here or `grad` has the wrong length.
    pub fn step_one(&mut self, var: &Var, grad: &[T]) -> candle_core::Result<()> {
        let config = self.config;
        let slot = self.slot(var, "step_one")?;
        if grad.len() != slot.m.len() {
            return Err(crate::op::error(
                "Adam::step_one",
                "gradient of the wrong length",
            ));
        }
        slot.update(&config, grad)
    }

    /// Replaces variable `old` by `new`, whose leading dimension has grown: the moments of the
    /// existing rows are kept and the new rows start at zero.
    ///
    /// # Errors
    /// When `old` is not managed here or `new` is smaller.
    pub fn grow(&mut self, old: &Var, new: &Var) -> candle_core::Result<()> {
        let slot = self.slot(old, "grow")?;
        if new.elem_count() < slot.m.len() {
            return Err(crate::op::error(
                "Adam::grow",
                "the new variable is smaller",
            ));
        }
        slot.m.resize(new.elem_count(), T::zero());
        slot.v.resize(new.elem_count(), T::zero());
        slot.var = new.clone();
        Ok(())
    }

    fn slot(&mut self, var: &Var, op: &str) -> candle_core::Result<&mut Slot<T>> {
        self.slots
            .iter_mut()
            .find(|s| s.var.as_tensor().id() == var.as_tensor().id())
            .ok_or_else(|| crate::op::error(&format!("Adam::{op}"), "unknown variable"))
    }

    /// The state by name, for a checkpoint: `{prefix}.steps` (the variables step together
    /// where a checkpoint is kept: the largest count) and each variable's `{prefix}.{i}.m`,
    /// `{prefix}.{i}.v`.
    ///
    /// # Errors
    /// On tensor failures.
    pub fn named(&self, prefix: &str) -> candle_core::Result<Vec<(String, Tensor)>> {
        let device = Device::Cpu;
        let steps = self.slots.iter().map(|s| s.steps).max().unwrap_or(0);
        let mut out = vec![(
            format!("{prefix}.steps"),
            Tensor::new(&[steps as f32], &device)?,
        )];
        for (i, slot) in self.slots.iter().enumerate() {
            out.push((
                format!("{prefix}.{i}.m"),
                Tensor::from_slice(&slot.m, slot.m.len(), &device)?,
            ));
            out.push((
                format!("{prefix}.{i}.v"),
                Tensor::from_slice(&slot.v, slot.v.len(), &device)?,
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
        };
        let steps = get(format!("{prefix}.steps"))?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let [steps] = steps.as_slice() else {
            return Err(candle_core::Error::Msg(format!(
                "{prefix}.steps has {} entries, expected 1",
                steps.len()
            )));
        };
        if !(steps.is_finite() && *steps >= 0.0 && *steps <= i32::MAX as f32) {
            return Err(candle_core::Error::Msg(format!(
                "{prefix}.steps = {steps} is not a step count"
            )));
        }
        let mut moments = Vec::with_capacity(self.slots.len());
        for (i, slot) in self.slots.iter().enumerate() {
            let m: Vec<T> = get(format!("{prefix}.{i}.m"))?.flatten_all()?.to_vec1()?;
            let v: Vec<T> = get(format!("{prefix}.{i}.v"))?.flatten_all()?.to_vec1()?;
            if m.len() != slot.m.len() || v.len() != slot.v.len() {
                return Err(candle_core::Error::Msg(format!(
                    "{prefix}.{i}: optimiser state of the wrong size"
                )));
            }
            moments.push((m, v));
        }
        for (slot, (m, v)) in self.slots.iter_mut().zip(moments) {
            slot.steps = *steps as i32;
            slot.m = m;
            slot.v = v;
        }
        Ok(())
    }
}

impl<T: Float> Slot<T> {
    /// One Adam step on this variable with gradient `g`.
    fn update(&mut self, c: &AdamConfig, g: &[T]) -> candle_core::Result<()> {
        let mut theta: Vec<T> = self.var.as_tensor().flatten_all()?.to_vec1()?;
        self.steps += 1;
        let (beta1, beta2) = (T::from_f64(c.beta1), T::from_f64(c.beta2));
        let (lr, eps) = (T::from_f64(c.learning_rate), T::from_f64(c.eps));
        let one = T::one();
        let bias1 = one - beta1.powi(self.steps);
        let bias2 = one - beta2.powi(self.steps);
        for (((theta, &g), m), v) in theta.iter_mut().zip(g).zip(&mut self.m).zip(&mut self.v) {
            *m = beta1 * *m + (one - beta1) * g;
            *v = beta2 * *v + (one - beta2) * g * g;
            *theta -= lr * (*m / bias1) / ((*v / bias2).sqrt() + eps);
        }
        self.var.set(&Tensor::from_vec(
            theta,
            self.var.shape(),
            self.var.device(),
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Adam on `(x − 3)²` from `x = 0`, in `T`.
    fn minimise<T: Float>() -> f64 {
        let x = Var::from_tensor(&Tensor::new(&[T::from_f64(0.0)], &Device::Cpu).unwrap()).unwrap();
        let mut adam = Adam::<T>::new(&[&x], AdamConfig::with_learning_rate(0.1));
        for _ in 0..500 {
            let loss = (x.as_tensor() - 3.0)
                .unwrap()
                .sqr()
                .unwrap()
                .sum_all()
                .unwrap();
            adam.step(&loss.backward().unwrap()).unwrap();
        }
        x.as_tensor().to_vec1::<T>().unwrap()[0].to_f64()
    }

    #[test]
    fn adam_finds_a_minimum_in_either_float() {
        assert!((minimise::<f32>() - 3.0).abs() < 1e-2);
        assert!((minimise::<f64>() - 3.0).abs() < 1e-2);
    }

    #[test]
    fn a_checkpoint_restores_the_moments_and_the_step_count() {
        let x = Var::from_tensor(&Tensor::new(&[1.0f32, 2.0], &Device::Cpu).unwrap()).unwrap();
        let mut adam = Adam::<f32>::new(&[&x], AdamConfig::default());
        adam.step_one(&x, &[0.5, -0.5]).unwrap();
        adam.step_one(&x, &[0.25, 0.0]).unwrap();
        let saved: HashMap<String, Tensor> = adam.named("opt").unwrap().into_iter().collect();
        let y = Var::from_tensor(&Tensor::new(&[1.0f32, 2.0], &Device::Cpu).unwrap()).unwrap();
        let mut restored = Adam::<f32>::new(&[&y], AdamConfig::default());
        restored.load("opt", &saved).unwrap();
        assert_eq!(restored.slots[0].steps, 2);
        assert_eq!(restored.slots[0].m, adam.slots[0].m);
        assert_eq!(restored.slots[0].v, adam.slots[0].v);
        // A missing tensor is named.
        let mut short = saved.clone();
        short.remove("opt.0.v");
        let e = restored.load("opt", &short).unwrap_err();
        assert!(e.to_string().contains("opt.0.v"), "{e}");
    }
}
