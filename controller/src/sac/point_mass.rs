//! A small task for tests: a point mass on a plane pushed by a bounded force, rewarded for being
//! near the origin, 40 steps an episode (SAC's tests and the PbRL baselines' use it).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{ControlEnv, EnvStep};
use crate::ControllerError;

/// Steps per episode.
pub const HORIZON: usize = 40;

/// The point mass: position and velocity; reward `−‖p‖` per step.
#[derive(Debug, Clone, Default)]
pub struct PointMass {
    p: [f64; 2],
    v: [f64; 2],
    t: usize,
}

impl PointMass {
    /// At rest at the origin until reset.
    pub fn new() -> Self {
        Self::default()
    }

    /// Distance from the origin.
    pub fn distance(&self) -> f64 {
        self.p[0].hypot(self.p[1])
    }

    fn obs(&self) -> Vec<f64> {
        vec![self.p[0], self.p[1], self.v[0], self.v[1]]
    }
}

impl ControlEnv for PointMass {
    fn observation_dim(&self) -> usize {
        4
    }

    fn action_dim(&self) -> usize {
        2
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, ControllerError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.p = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        self.v = [0.0; 2];
        self.t = 0;
        Ok(self.obs())
    }

    fn step(&mut self, action: &[f64]) -> Result<EnvStep, ControllerError> {
        if action.len() != 2 || action.iter().any(|a| !a.is_finite()) {
            return Err(ControllerError::Shape(format!(
                "the point mass takes 2 finite actions, got {action:?}"
            )));
        }
        for ((p, v), a) in self.p.iter_mut().zip(&mut self.v).zip(action) {
            *v = 0.8 * *v + 0.2 * a.clamp(-1.0, 1.0);
            *p += 0.2 * *v;
        }
        self.t += 1;
        Ok(EnvStep {
            observation: self.obs(),
            reward: -self.distance(),
            terminal: false,
            truncated: self.t >= HORIZON,
        })
    }
}
