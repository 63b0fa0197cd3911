//! A user's target PDP trajectory.
//!
//! ## The generator
//! Two latent "moods" `z₁(t), z₂(t) ∈ (0, 1)` are drawn per user seed, each a logistic of a
//! short random Fourier series over the episode:
//! `z(t) = σ(Σ_{k=1..3} a_k sin(2π k t / D + φ_k))`, `a_k ~ N(0, (1.5/k)²)`, `φ_k ~ U[0, 2π)`,
//! so a mood changes a few times per episode and never jumps. Each PDP's target is a point of
//! its band `[lo, hi]` (a part of its range the plant can reach) set by a mix of the moods:
//! `p_i(t) = lo_i + (hi_i − lo_i) · m_i(t)`, `m_i = w_i1 z₁ + w_i2 z₂ + (1 − w_i1 − w_i2)/2`
//! for weights of either sign — a negative weight means "less of this when the mood rises".
//! PDPs that share a mood are correlated the way one person's wishes are: for the drone swarm,
//! caution (`z₁`) asks for more room around obstacles *and* a tighter swarm (`T_OR` up,
//! `T_CA` down); for a walker, one mood is "go" (faster on the straight, slower later).
//! Integer PDPs are rounded.

use auc_ipc::PdpSpec;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

pub use auc_domains::Wish;

use crate::UserError;

/// One mood: a logistic of a short random Fourier series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Mood {
    amplitude: [f64; 3],
    phase: [f64; 3],
}

impl Mood {
    fn draw(rng: &mut ChaCha8Rng) -> Self {
        let mut amplitude = [0.0; 3];
        let mut phase = [0.0; 3];
        for k in 0..3 {
            let a: f64 = rng.sample(StandardNormal);
            amplitude[k] = a * 1.5 / (k + 1) as f64;
            phase[k] = rng.random_range(0.0..std::f64::consts::TAU);
        }
        Self { amplitude, phase }
    }

    fn at(&self, u: f64) -> f64 {
        let s: f64 = (0..3)
            .map(|k| {
                self.amplitude[k]
                    * (std::f64::consts::TAU * (k + 1) as f64 * u + self.phase[k]).sin()
            })
            .sum();
        1.0 / (1.0 + (-s).exp())
    }
}

/// A user's target for every PDP at every time of the episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetTrajectory {
    specs: Vec<PdpSpec>,
    wishes: Vec<Wish>,
    duration: f64,
    moods: [Mood; 2],
    seed: u64,
}

impl TargetTrajectory {
    /// The user of `seed` for PDPs `specs` over an episode of `duration` seconds.
    ///
    /// # Errors
    /// [`UserError::Invalid`] for a wish per PDP missing, a band outside its PDP's range or
    /// empty, weights whose magnitudes sum past 1, or a duration that is not positive.
    pub fn generate(
        seed: u64,
        specs: &[PdpSpec],
        wishes: &[Wish],
        duration: f64,
    ) -> Result<Self, UserError> {
        if wishes.len() != specs.len() {
            return Err(UserError::Invalid(format!(
                "{} wishes for {} PDPs",
                wishes.len(),
                specs.len()
            )));
        }
        if !(duration.is_finite() && duration > 0.0) {
            return Err(UserError::Invalid(format!(
                "the episode's duration {duration} must be positive"
            )));
        }
        for (spec, wish) in specs.iter().zip(wishes) {
            let (lo, hi) = wish.band;
            if !(lo.is_finite() && hi.is_finite() && spec.low <= lo && lo < hi && hi <= spec.high) {
                return Err(UserError::Invalid(format!(
                    "{}: band [{lo}, {hi}] must be a non-empty part of [{}, {}]",
                    spec.name, spec.low, spec.high
                )));
            }
            let weight = wish.mood1.abs() + wish.mood2.abs();
            if weight.is_nan() || weight > 1.0 + 1e-12 {
                return Err(UserError::Invalid(format!(
                    "{}: mood weights {} and {} sum past 1 in magnitude",
                    spec.name, wish.mood1, wish.mood2
                )));
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0005_e77a_59e7);
        let moods = [Mood::draw(&mut rng), Mood::draw(&mut rng)];
        Ok(Self {
            specs: specs.to_vec(),
            wishes: wishes.to_vec(),
            duration,
            moods,
            seed,
        })
    }

    /// The seed the user was drawn from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The PDPs.
    pub fn specs(&self) -> &[PdpSpec] {
        &self.specs
    }

    /// The episode's length (s).
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// The two moods at time `t` (clamped into the episode).
    pub fn moods(&self, t: f64) -> [f64; 2] {
        let u = (t / self.duration).clamp(0.0, 1.0);
        [self.moods[0].at(u), self.moods[1].at(u)]
    }

    /// The target of every PDP at time `t` (s).
    pub fn at(&self, t: f64) -> Vec<f64> {
        let [z1, z2] = self.moods(t);
        self.specs
            .iter()
            .zip(&self.wishes)
            .map(|(spec, wish)| {
                let rest = 1.0 - wish.mood1.abs() - wish.mood2.abs();
                // A negative weight mixes in 1 − z: less of this when the mood rises.
                let part = |w: f64, z: f64| if w >= 0.0 { w * z } else { -w * (1.0 - z) };
                let m = part(wish.mood1, z1) + part(wish.mood2, z2) + rest / 2.0;
                let (lo, hi) = wish.band;
                let value = lo + (hi - lo) * m;
                if spec.integer { value.round() } else { value }
            })
            .collect()
    }

    /// The root-mean-square gap between `pdps` (one row per time of `times`) and the target,
    /// each PDP in units of its range, over every entry: the PDP error against the user.
    pub fn error(&self, times: &[f64], pdps: &[Vec<f64>]) -> f64 {
        let mut sum = 0.0;
        let mut n = 0usize;
        for (&t, row) in times.iter().zip(pdps) {
            for ((p, target), spec) in row.iter().zip(self.at(t)).zip(&self.specs) {
                let span = spec.high - spec.low;
                sum += ((p - target) / span).powi(2);
                n += 1;
            }
        }
        if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
    }
}
