//! The model's settings.

use auc_ipc::{SettingError, setting};
use serde::{Deserialize, Serialize};

/// Settings of the model and its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GplvmConfig {
    /// Latent dimensions `Q` (fewer than the PDPs, or 1 for a single PDP).
    pub latent_dims: usize,
    /// Inducing points `M`.
    pub inducing: usize,
    /// Minibatch size `B` of feedback samples per iteration.
    pub batch_size: usize,
    /// Reparameterised samples `J` of `q(X)` per iteration.
    pub latent_samples: usize,
    /// Adam's step size.
    pub learning_rate: f64,
    /// Iterations of the first fit (and of each refit as the log doubles). 3000: with a kernel
    /// per PDP the fit at N = 200 was still short of its optimum at 1500 (synthetic task, seeds
    /// 110–119: 1.029× ICM's trajectory RMSE at 1500, 0.986× at 3000).
    pub initial_iterations: usize,
    /// Iterations after each new feedback item (warm start).
    pub update_iterations: usize,
    /// `K_t`'s factor is recomputed (and `ℓ_t` learned) every this many iterations.
    pub prior_refresh: usize,
    /// Initial time lengthscale `ℓ_t`, as a fraction of the episode.
    pub time_lengthscale: f64,
    /// Variance `σ_w²` of the white part of the time prior.
    pub latent_white_noise: f64,
    /// Initial likelihood noise variance (standardised units); with `answer_noise_fixed`, the
    /// noise of every answer's pseudo-target, never learned.
    pub noise: f64,
    /// Whether an answer's pseudo-target (a direction's value applied ± its step, a "keep"'s
    /// value applied) has the fixed noise `noise`, the learned noise left to given values. A
    /// pseudo-target is where the model is told to go, not a measurement: a noise learned from
    /// a few of them explains them all by one constant (a walker user's first 8–15 answers —
    /// "decrease" early, "increase" later — left the reference at one value for two episodes).
    /// On: walker-walk's tuning users (seeds from 2000, 20 users) 35.8 → 24.3 samples to reach
    /// `τ_d`, better on 14, worse on none; quadruped-walk's (10) 40.7 → 27.7, better on 9
    /// (docs/notes/convergence.md).
    pub answer_noise_fixed: bool,
    /// Jitter on kernel diagonals.
    pub jitter: f64,
    /// Gauss–Hermite points per latent dimension for predictions.
    pub quadrature_points: usize,
    /// Each fit's step size decays geometrically from `learning_rate` to this fraction of it.
    pub final_learning_rate_fraction: f64,
    /// Whether the GPs from latent space to the PDPs have a linear mean function.
    pub linear_mean: bool,
    /// Prior variance `α` of the linear mean's weights (standardised units), which are then
    /// Bayesian — a Gaussian posterior per PDP, the linear kernel `α xᵀx'` — so a PDP named
    /// a few times gets the uncertainty of its weights in its variance; 0: point estimates.
    pub linear_prior_variance: f64,
    /// Initial signal variance of the latent → PDP kernel (standardised units).
    pub signal_variance: f64,
    /// Initial ARD lengthscales of the latent → PDP kernel (latent units: the latent points have
    /// about unit spread). Long ones make the nonlinear part close to a low-order polynomial.
    /// 3 (measured on the synthetic task at N = 40, seeds 100–109: 1.29× ICM's trajectory RMSE
    /// from 1, 1.14× from 2, 1.13× from 3, 1.20× from 5, 1.60× from 10; at N = 200 the same
    /// from 1 and 3): the fit starts smooth and shortens them where the ELBO pays for it.
    pub latent_lengthscale: f64,
    /// Whether each PDP's latent → PDP GP has its own signal variance (else one for all). On:
    /// on the synthetic task it helps (with one shared kernel, N = 40, seeds 100–129: 0.831× →
    /// 0.758× ICM's trajectory RMSE; with a kernel per PDP 0.765× → 0.734×, and at N = 200 it
    /// is what keeps the hidden RMSE below ICM's). With one shared kernel it made the drone
    /// swarm's closed loop worse on all six seeds measured (a PDP whose targets vary little got
    /// a small amplitude, and its reference answered the user's directions more slowly); with
    /// a kernel per PDP the swarm's last-episode PDP error over seeds 0–11 is higher on average
    /// (0.0498 against 0.0459) but within the seed-to-seed spread (README, "What it learns").
    pub signal_per_pdp: bool,
    /// Whether each PDP's latent → PDP GP has its own ARD lengthscales (else one set for all):
    /// a PDP that follows the latents nonlinearly (the synthetic task's product term) can then
    /// bend where the others stay nearly linear. On, with `lengthscale_spread`: the only
    /// setting measured that beats ICM at both sizes of the synthetic task.
    pub lengthscale_per_pdp: bool,
    /// With a lengthscale per PDP, the standard deviation of a normal prior on each PDP's log
    /// lengthscales around their mean over the PDPs (0: none): a PDP named a few times keeps
    /// the others' lengthscales unless its data pull it away. Without it a PDP named 8 times
    /// at N = 40 fitted its own and its error doubled (synthetic task, seeds 100–109: 1.24× ICM
    /// with a lengthscale per PDP, 1.35× with a signal per PDP too); with 0.3 and a signal per
    /// PDP 0.93× (0.1: 1.05×, 1.0: 1.14×). The README's GPLVM bench section has the rest.
    pub lengthscale_spread: f64,
    /// A user's newer word supersedes an older one: a sample's target on a PDP masks out the
    /// targets on that PDP of the samples before it within this many seconds (0: every word is
    /// kept). Without it, directions taken relative to the reference flown average with the
    /// older targets at the same moment, and the reference moves by ever smaller amounts.
    pub supersede_window: f64,
    /// A direction learned as what it says (`[learner.answer_likelihood]`; none: as a Gaussian
    /// pseudo-target a step from the value applied).
    pub answer_likelihood: Option<AnswerLikelihood>,
    /// How long before an answer's moment the behaviour it judges was asked for (s): an answer
    /// at `t` is taken about the reference flown at `t − answer_delay`. None: the domain's (0 on
    /// the swarm, whose user judges the PDPs as applied; 0.75 s on the DMC tasks, the policy's
    /// response and the user's perception of a measured velocity).
    pub answer_delay: Option<f64>,
    /// The predicted band widened to what the answers say of it (`[learner.band_calibration]`,
    /// on by default: the model's own band is 4–7 times too narrow on the closed loop;
    /// `max_scale = 1` keeps the model's band): [`crate::calibration`].
    pub band_calibration: Option<BandCalibration>,
    /// The pipeline's feedback rate limit (`crate::limit`), per source: items it may send at
    /// once. With `feedback_rate` 4 and a burst of 1, one item per 0.25 s of episode time.
    pub feedback_burst: f64,
    /// Per source: items per second of episode time, past the burst.
    pub feedback_rate: f64,
    /// Over every source together (many clients, or one `auc client --send` process each
    /// time): items at once.
    pub feedback_burst_all: f64,
    /// Over every source together: items per second of episode time, past the burst.
    pub feedback_rate_all: f64,
    /// Inducing times of a sparse GP layer from time to the latent points (0: a latent point
    /// per sample, tied to time by the prior only). With the layer, `q(X)` is a full Gaussian
    /// over time — the latent points of nearby samples are correlated in the posterior, not
    /// only in the prior — at a cost independent of `N`; without it `q(X)` is mean-field per
    /// sample, which biases the fit toward hyperparameters whose posterior decouples samples.
    pub latent_inducing: usize,
    /// Inducing times of each PDP's private GP on time (0: no private part). With them every
    /// PDP is `f_d(x(t)) + √κ_d h_d(t)`, `h_d` a unit GP on time of its own: the part of a PDP
    /// that the shared latents do not carry (ICM's `κ` term). With the latent → PDP kernel
    /// linear (the linear mean, a small RBF part) the model is then ICM with latent processes.
    pub private_inducing: usize,
    /// Initial `κ` of the private parts (standardised units).
    pub private_variance: f64,
    /// Where the latent means (and the time lengthscale) start.
    pub initialisation: Initialisation,
    /// Initial time lengthscales (fractions of the episode) of further starts of each first fit,
    /// fitted beside the one from `time_lengthscale`, each on its own thread (see
    /// [`crate::ensemble::Ensemble`]; none for a model started from ICM, which takes ICM's).
    pub restarts: Vec<f64>,
    /// The prediction averages every start whose full-batch ELBO is within this many nats of
    /// the best start's (0: the best alone). 3, a likelihood ratio of about 20: on the synthetic
    /// task (a signal variance per PDP, N = 40) 10 nats gave 0.960× ICM and 3 nats 0.987×, but
    /// with 10 the walker's closed loop got worse (seed 0's last refit mixed in a poor start).
    pub ensemble_within: f64,
    /// Seed of every random draw (minibatches, ε, initial inducing points).
    pub seed: u64,
}

/// The answer likelihood: a direction says the user's target lay above ("increase") or below
/// ("decrease") the value the run applied then, learned through a probit
/// `ε + (1 − 2ε) Φ(±(f − applied) / σ)` in the ELBO (Gauss–Hermite over `q(f)`) instead of as a
/// Gaussian pseudo-target a step away; a "keep" is a Gaussian of width `σ` at the value applied,
/// given values stay Gaussian with the learned noise. An answer about an
/// older behaviour then stays true as the behaviour moves past it (Chu & Ghahramani's preference
/// GP is the classic form).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AnswerLikelihood {
    /// The mistake rate `ε`: the chance an answer says the wrong direction.
    pub mistake: f64,
    /// The width `σ`, in steps of the PDP: how far from the applied value the target must lie
    /// before the user says so reliably.
    pub scale: f64,
}

/// How the predicted band is calibrated on the answers ([`crate::calibration`]): each answer
/// is judged against what the model predicted at its moment before it took the answer in, and
/// the band's width is scaled by the factor under which those answers are likeliest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BandCalibration {
    /// The chance an answer is not what the user's target says (any of the three answers).
    pub mistake: f64,
    /// How near the applied value the target lies when the user says "keep", in fractions of
    /// the PDP's range.
    pub keep_within: f64,
    /// The widest the band is made, as a multiple of the model's.
    pub max_scale: f64,
    /// Answers judged before the band is scaled at all.
    pub min_answers: usize,
}

impl Default for BandCalibration {
    fn default() -> Self {
        Self {
            mistake: 0.1,
            keep_within: 0.03,
            max_scale: 20.0,
            min_answers: 10,
        }
    }
}

impl Default for AnswerLikelihood {
    fn default() -> Self {
        Self {
            mistake: 0.1,
            scale: 0.5,
        }
    }
}

/// Where a model's first fit starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Initialisation {
    /// Latent means from PCA of the targets, missing ones interpolated in time.
    Pca,
    /// A multitask GP ([`crate::icm::Icm`], rank `Q`) fitted first: the latent means are its
    /// shared latent functions at the sample times, the time lengthscale its own, the linear
    /// mean (if any) its mixing matrix.
    Icm,
}

impl Default for GplvmConfig {
    fn default() -> Self {
        Self {
            latent_dims: 2,
            inducing: 32,
            batch_size: 100,
            latent_samples: 1,
            learning_rate: 0.05,
            initial_iterations: 3000,
            update_iterations: 100,
            prior_refresh: 100,
            time_lengthscale: 0.1,
            latent_white_noise: 1e-4,
            noise: 0.01,
            answer_noise_fixed: true,
            jitter: 1e-6,
            quadrature_points: 5,
            final_learning_rate_fraction: 0.1,
            linear_mean: false,
            signal_variance: 1.0,
            linear_prior_variance: 0.0,
            latent_lengthscale: 3.0,
            signal_per_pdp: true,
            lengthscale_per_pdp: true,
            lengthscale_spread: 0.3,
            supersede_window: 0.5,
            answer_likelihood: None,
            answer_delay: None,
            band_calibration: Some(BandCalibration::default()),
            feedback_burst: 1.0,
            feedback_rate: 4.0,
            feedback_burst_all: 4.0,
            feedback_rate_all: 8.0,
            latent_inducing: 0,
            private_inducing: 0,
            private_variance: 0.1,
            initialisation: Initialisation::Pca,
            restarts: vec![0.15, 0.2],
            ensemble_within: 3.0,
            seed: 0,
        }
    }
}

impl GplvmConfig {
    /// The interim model's settings, fitted to a first item while an interactive learner's
    /// refit runs ([`crate::Learner::respond_after`]): one start, at most
    /// [`crate::INTERIM_ITERATIONS`] iterations.
    pub fn interim(&self) -> Self {
        Self {
            initial_iterations: crate::INTERIM_ITERATIONS.min(self.initial_iterations),
            restarts: Vec::new(),
            ..self.clone()
        }
    }

    /// The feedback rate limit these settings ask for.
    pub fn feedback_limit(&self) -> crate::limit::LimitSettings {
        crate::limit::LimitSettings {
            burst: self.feedback_burst,
            rate: self.feedback_rate,
            burst_all: self.feedback_burst_all,
            rate_all: self.feedback_rate_all,
        }
    }

    /// These settings with the model started from a fitted multitask GP ([`crate::icm::Icm`]):
    /// ICM's latent functions as the latent points (a GP layer from time with 32 inducing
    /// times, so `q(X)` is a full Gaussian), ICM's mixing as the linear mean (its weights
    /// Bayesian, prior variance 1: the linear kernel), a private GP per
    /// PDP (32 inducing times) for ICM's `κ` part, a nonlinear part that starts small (signal
    /// variance 0.01, lengthscales 1) and grows where the ELBO pays for it, a step size of 0.01
    /// (at 0.05 the first steps undo the start). One kernel for all PDPs, as ICM has; the
    /// iterations are these settings' (at the default's 3000 it ends further from ICM than at
    /// 1500: 1.06× against under 1.03× its trajectory error on the tests' seeds 0–2).
    #[must_use]
    pub fn icm_started(&self) -> Self {
        Self {
            initialisation: Initialisation::Icm,
            linear_mean: true,
            linear_prior_variance: 1.0,
            latent_inducing: 32,
            private_inducing: 32,
            signal_variance: 0.01,
            latent_lengthscale: 1.0,
            learning_rate: 0.01,
            signal_per_pdp: false,
            lengthscale_per_pdp: false,
            restarts: Vec::new(),
            ..self.clone()
        }
    }

    /// Checks every setting (keys relative to the `[learner]` section).
    ///
    /// # Errors
    /// The first setting that cannot be used.
    pub fn validate(&self) -> Result<(), SettingError> {
        for (key, value) in [
            ("latent_dims", self.latent_dims),
            ("inducing", self.inducing),
            ("batch_size", self.batch_size),
            ("latent_samples", self.latent_samples),
            ("initial_iterations", self.initial_iterations),
            ("prior_refresh", self.prior_refresh),
            ("quadrature_points", self.quadrature_points),
        ] {
            setting::at_least(key, value, 1)?;
        }
        for (key, value) in [
            ("learning_rate", self.learning_rate),
            ("time_lengthscale", self.time_lengthscale),
            ("latent_white_noise", self.latent_white_noise),
            ("noise", self.noise),
            ("jitter", self.jitter),
            ("signal_variance", self.signal_variance),
            ("latent_lengthscale", self.latent_lengthscale),
            ("private_variance", self.private_variance),
        ] {
            setting::positive(key, value)?;
        }
        for &value in &self.restarts {
            setting::positive("restarts", value)?;
        }
        setting::non_negative("ensemble_within", self.ensemble_within)?;
        setting::non_negative("lengthscale_spread", self.lengthscale_spread)?;
        setting::non_negative("supersede_window", self.supersede_window)?;
        if let Some(delay) = self.answer_delay {
            setting::non_negative("answer_delay", delay)?;
        }
        if let Some(band) = &self.band_calibration {
            setting::within("band_calibration.mistake", band.mistake, 0.0, 0.49)?;
            setting::non_negative("band_calibration.keep_within", band.keep_within)?;
            setting::finite("band_calibration.max_scale", band.max_scale)?;
            if band.max_scale < 1.0 {
                return Err(SettingError::new(
                    "band_calibration.max_scale",
                    band.max_scale,
                    "must be at least 1 (the band is never narrowed)",
                ));
            }
        }
        if let Some(answers) = &self.answer_likelihood {
            setting::within("answer_likelihood.mistake", answers.mistake, 0.0, 0.49)?;
            setting::positive("answer_likelihood.scale", answers.scale)?;
        }
        for (key, value) in [
            ("feedback_burst", self.feedback_burst),
            ("feedback_burst_all", self.feedback_burst_all),
        ] {
            setting::finite(key, value)?;
            if value < 1.0 {
                return Err(SettingError::new(
                    key,
                    value,
                    "must be at least 1 (one item at a time)",
                ));
            }
        }
        setting::positive("feedback_rate", self.feedback_rate)?;
        setting::positive("feedback_rate_all", self.feedback_rate_all)?;
        setting::non_negative("linear_prior_variance", self.linear_prior_variance)?;
        setting::fraction(
            "final_learning_rate_fraction",
            self.final_learning_rate_fraction,
        )?;
        Ok(())
    }
}
