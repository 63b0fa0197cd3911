//! Synthetic partial feedback from a known correlated ground truth, for tests and benchmarks:
//! two latent processes mixed nonlinearly into four PDPs, each PDP named by the user with its
//! own probability. Three generators ([`Generator`]): the one the learner's defaults were first
//! tuned on, and two of another structure — a setting is kept only if it generalises.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use crate::feedback::Sample;
use crate::model::Prediction;
use crate::space::PdpSpace;

/// Episode length of the synthetic task (s).
pub const DURATION: f64 = 60.0;

/// The times a synthetic model is scored at: 601 points over the episode, 0.1 s apart.
pub fn grid() -> Vec<f64> {
    (0..=600).map(|i| DURATION * i as f64 / 600.0).collect()
}

/// How often the user names each PDP: some often, one rarely.
pub const NAMED: [f64; 4] = [0.8, 0.6, 0.4, 0.2];

/// Standard deviation of the noise on the targets users give.
pub const TARGET_NOISE: f64 = 0.02;

/// The two ground-truth latent processes `(h1, h2)` at time `t` (s).
pub fn latents(t: f64) -> [f64; 2] {
    let tau = t / DURATION;
    [
        (2.0 * std::f64::consts::PI * 2.0 * tau).sin(),
        (2.0 * std::f64::consts::PI * 1.3 * tau + 0.5).cos(),
    ]
}

/// The ground-truth PDPs at time `t` (s): the latent processes mixed nonlinearly.
pub fn truth(t: f64) -> [f64; 4] {
    let [h1, h2] = latents(t);
    [
        h1 + 0.3 * h2,
        (1.5 * h2).tanh(),
        h1 * h2 + 0.5 * h1,
        0.8 * h1 - 0.6 * h2 * h2,
    ]
}

/// The synthetic task's PDP space (unbounded, four PDPs).
pub fn space() -> PdpSpace {
    PdpSpace::unbounded(4, DURATION)
}

/// A set of synthetic feedback and what it left out.
#[derive(Debug, Clone, Serialize)]
pub struct Synthetic {
    /// What made them.
    pub generator: Generator,
    /// The samples (random times, named PDPs with noisy targets).
    pub samples: Vec<Sample>,
    /// The (sample, PDP) pairs the user did not name.
    pub hidden: Vec<(usize, usize)>,
}

impl Synthetic {
    /// `n` samples of the [`Generator::Smooth`] task.
    pub fn generate(seed: u64, n: usize) -> Self {
        Generator::Smooth.generate(seed, n)
    }

    /// Root-mean-square error of predicted means (`[sample][PDP]`) on the hidden entries, each
    /// PDP in units of its [`Generator::scale`].
    pub fn hidden_rmse(&self, mean: &[Vec<f64>]) -> f64 {
        let se: f64 = self
            .hidden
            .iter()
            .map(|&(i, d)| {
                let g = self.generator;
                ((mean[i][d] - g.truth(self.samples[i].t)[d]) / g.scale()[d]).powi(2)
            })
            .sum();
        (se / self.hidden.len().max(1) as f64).sqrt()
    }

    /// Root-mean-square error of a predicted trajectory (`[time][PDP]` at `times`) against the
    /// [`Generator::Smooth`] ground truth, over every PDP.
    pub fn trajectory_rmse(times: &[f64], mean: &[Vec<f64>]) -> f64 {
        Generator::Smooth.trajectory_rmse(times, mean)
    }

    /// The fraction of hidden entries whose ground truth lies inside the prediction's 95 % band
    /// (mean ± 1.96 σ; `prediction` at the sample times).
    pub fn hidden_coverage(&self, prediction: &Prediction) -> f64 {
        let inside = self
            .hidden
            .iter()
            .filter(|&&(i, d)| {
                inside_band(
                    prediction.mean[i][d],
                    prediction.var[i][d],
                    self.generator.truth(self.samples[i].t)[d],
                )
            })
            .count();
        inside as f64 / self.hidden.len().max(1) as f64
    }

    /// Per PDP, the fraction of `times` at which the [`Generator::Smooth`] ground truth lies
    /// inside the prediction's 95 % band (mean ± 1.96 σ; `prediction` at `times`).
    pub fn trajectory_coverage(times: &[f64], prediction: &Prediction) -> [f64; 4] {
        Generator::Smooth.trajectory_coverage(times, prediction)
    }
}

/// A synthetic task: a ground truth and a user who answers about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Generator {
    /// Two sinusoids (2 and 1.3 cycles an episode) mixed nonlinearly into four PDPs of unit
    /// scale ([`truth`]), named with [`NAMED`]'s probabilities at uniformly random times — the
    /// task the learner's defaults were first tuned on.
    Smooth,
    /// Other frequencies and nonlinearities — a beat (0.7 and 3.1 cycles) and a saturated
    /// 1.9-cycle wave — through an exponential, a logistic and a cube into PDPs in raw units of
    /// unequal scales and offsets (about 12 ± 6 m, 0.2 ± 0.1 s, 0–300 N, −4 ± 2), named as
    /// [`NAMED`] says.
    Raw,
    /// A slow ramp with a step and a fast decaying wave (4 cycles), mixed into four PDPs of unit
    /// scale; answers bunched in time (three bursts of about ±2 s, their centres drawn per seed)
    /// and PDPs named rarely (0.5, 0.15, 0.1, 0.05).
    Bunched,
}

impl Generator {
    /// Every generator, in the order `auc bench learner` reports them.
    pub const ALL: [Self; 3] = [Self::Smooth, Self::Raw, Self::Bunched];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Smooth => "smooth",
            Self::Raw => "raw",
            Self::Bunched => "bunched",
        }
    }

    /// The generator named `name` (`smooth`, `raw` or `bunched`).
    ///
    /// # Errors
    /// Another name, with the known ones.
    pub fn from_name(name: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|g| g.name() == name)
            .ok_or_else(|| format!("unknown synthetic task {name:?} (smooth, raw or bunched)"))
    }

    /// The ground-truth PDPs at time `t` (s).
    pub fn truth(self, t: f64) -> [f64; 4] {
        let tau = t / DURATION;
        let cycles = |c: f64, phase: f64| (2.0 * std::f64::consts::PI * c * tau + phase).sin();
        match self {
            Self::Smooth => truth(t),
            Self::Raw => {
                let h1 = cycles(0.7, 0.0) + 0.5 * cycles(3.1, 1.0);
                let h2 = (3.0 * cycles(1.9, 0.3)).tanh();
                [
                    12.0 + 4.0 * h1,
                    0.2 * (0.5 * h2 - 0.3 * h1).exp(),
                    300.0 / (1.0 + (-2.0 * h1 * h2).exp()),
                    -4.0 + 1.5 * (h2 + 0.3 * h1).powi(3),
                ]
            }
            Self::Bunched => {
                let h1 = 2.0 * tau - 1.0 + 0.5 * (8.0 * (tau - 0.6)).tanh();
                let h2 = (-2.0 * tau).exp() * cycles(4.0, 0.0);
                [
                    h1,
                    h1 * h2 + h2,
                    (1.5 * h1).tanh() - h2,
                    0.5 * h1 * h1 - 0.8 * h2,
                ]
            }
        }
    }

    /// Each PDP's scale, the unit its errors are reported in (and its target noise is a share
    /// of): 1 but for the raw units.
    pub fn scale(self) -> [f64; 4] {
        match self {
            Self::Raw => [4.0, 0.1, 100.0, 2.0],
            Self::Smooth | Self::Bunched => [1.0; 4],
        }
    }

    /// How often the user names each PDP.
    pub fn named(self) -> [f64; 4] {
        match self {
            Self::Smooth | Self::Raw => NAMED,
            Self::Bunched => [0.5, 0.15, 0.1, 0.05],
        }
    }

    /// The task's PDP space (unbounded, four PDPs).
    pub fn space(self) -> PdpSpace {
        space()
    }

    /// `n` samples; every sample names at least one PDP, each target with noise of
    /// [`TARGET_NOISE`] of its PDP's scale.
    pub fn generate(self, seed: u64, n: usize) -> Synthetic {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let bursts: Vec<f64> = match self {
            Self::Bunched => (0..3).map(|_| rng.random_range(5.0..55.0)).collect(),
            Self::Smooth | Self::Raw => Vec::new(),
        };
        let (named, scale) = (self.named(), self.scale());
        let mut samples = Vec::with_capacity(n);
        let mut hidden = Vec::new();
        for i in 0..n {
            let t = if bursts.is_empty() {
                rng.random_range(0.0..DURATION)
            } else {
                let centre = bursts[rng.random_range(0..bursts.len())];
                let jitter: f64 = rng.sample(StandardNormal);
                (centre + 2.0 * jitter).clamp(0.0, DURATION)
            };
            let p = self.truth(t);
            let mut targets = BTreeMap::new();
            for (d, probability) in named.iter().enumerate() {
                if rng.random::<f64>() < *probability {
                    let noise: f64 = rng.sample(StandardNormal);
                    targets.insert(d, p[d] + TARGET_NOISE * scale[d] * noise);
                }
            }
            if targets.is_empty() {
                targets.insert(0, p[0]);
            }
            hidden.extend((0..4).filter(|d| !targets.contains_key(d)).map(|d| (i, d)));
            samples.push(Sample::new(t, targets));
        }
        Synthetic {
            generator: self,
            samples,
            hidden,
        }
    }

    /// Root-mean-square error of a predicted trajectory (`[time][PDP]` at `times`) against the
    /// ground truth, over every PDP, each in units of its [`Self::scale`].
    pub fn trajectory_rmse(self, times: &[f64], mean: &[Vec<f64>]) -> f64 {
        let scale = self.scale();
        let se: f64 = times
            .iter()
            .zip(mean)
            .map(|(&t, m)| {
                self.truth(t)
                    .iter()
                    .zip(m)
                    .zip(scale)
                    .map(|((a, b), s)| ((a - b) / s).powi(2))
                    .sum::<f64>()
            })
            .sum();
        (se / (4 * times.len()).max(1) as f64).sqrt()
    }

    /// Per PDP, the fraction of `times` at which the ground truth lies inside the prediction's
    /// 95 % band (mean ± 1.96 σ; `prediction` at `times`).
    pub fn trajectory_coverage(self, times: &[f64], prediction: &Prediction) -> [f64; 4] {
        let mut inside = [0usize; 4];
        for (i, &t) in times.iter().enumerate() {
            for (d, truth) in self.truth(t).into_iter().enumerate() {
                if inside_band(prediction.mean[i][d], prediction.var[i][d], truth) {
                    inside[d] += 1;
                }
            }
        }
        inside.map(|k| k as f64 / times.len().max(1) as f64)
    }
}

/// Whether `truth` lies within 1.96 standard deviations of `mean`.
fn inside_band(mean: f64, var: f64, truth: f64) -> bool {
    (mean - truth).abs() <= 1.96 * var.max(0.0).sqrt()
}
