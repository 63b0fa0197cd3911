//! The learner as a whole: feedback in, through the durable log, into the model.
//!
//! Every accepted item is logged (synced) before the model sees it, and the model's training
//! schedule is a function of the log alone — a fresh model and a full fit at the 1st, 2nd, 4th,
//! 8th, … sample, a warm-started update for each one in between — so [`Learner::open`] on an
//! existing log rebuilds exactly (bit for bit) the model the live learner had.

use std::path::Path;

use crate::feedback::{FeedbackItem, FeedbackLog, LogRecord, Sample};
use crate::space::PdpSpace;
use crate::{Gplvm, GplvmConfig, LearnerError, Prediction, SafetyTerm};

/// Feedback log plus model.
#[derive(Debug)]
pub struct Learner {
    space: PdpSpace,
    config: GplvmConfig,
    log: FeedbackLog,
    model: Option<Gplvm>,
    safety: Option<SafetyTerm>,
}

impl Learner {
    /// Opens the log at `path` (creating it if absent) and rebuilds the model from it.
    ///
    /// # Errors
    /// A log that cannot be read or holds a bad record (named by line), an invalid space, or a
    /// numerical failure while rebuilding.
    pub fn open(path: &Path, space: PdpSpace, config: GplvmConfig) -> Result<Self, LearnerError> {
        space.validate()?;
        let log = FeedbackLog::open(path, &space)?;
        let samples = log.samples();
        let mut learner = Self {
            space,
            config,
            log,
            model: None,
            safety: None,
        };
        for (n, sample) in samples.into_iter().enumerate() {
            learner.absorb(n, sample)?;
        }
        Ok(learner)
    }

    /// Validates `item`, turns it into targets (directions relative to `run_at_t`, the run's
    /// PDP vector at the item's time), logs it durably, then updates the model.
    ///
    /// # Errors
    /// A refused item ([`LearnerError::Feedback`]: nothing is logged or learned), a log write
    /// failure (nothing is learned), or a numerical failure of the update (the item stays
    /// logged and is learned again on the next rebuild).
    pub fn receive(
        &mut self,
        item: FeedbackItem,
        run_at_t: Option<&[f64]>,
    ) -> Result<&LogRecord, LearnerError> {
        let sample = item.resolve(&self.space, run_at_t)?;
        let seq = self.log.append(item, sample.clone())?.seq;
        self.absorb(seq as usize, sample)?;
        Ok(&self.log.records()[seq as usize])
    }

    /// Takes in the log's sample `n` (all before it are in): a fresh model and a full fit when
    /// the count reaches a power of two (1, 2, 4, 8, …), otherwise a warm-started update. A
    /// model warm-started from very few samples can stay near what those few said (a latent
    /// space fitted to one item); refitting as the data doubles keeps the total work within
    /// twice that of the last refit, and the schedule a function of the log alone.
    fn absorb(&mut self, n: usize, sample: Sample) -> Result<(), LearnerError> {
        let count = n + 1;
        match &mut self.model {
            Some(model) if !count.is_power_of_two() => {
                model.add_samples(&[sample])?;
                model.fit(self.config.update_iterations)?;
            }
            _ => {
                let samples: Vec<Sample> = self.log.samples().into_iter().take(count).collect();
                let mut model = Gplvm::new(&self.space, &samples, self.config.clone())?;
                model.set_safety(self.safety.clone())?;
                model.fit(self.config.initial_iterations)?;
                self.model = Some(model);
            }
        }
        Ok(())
    }

    /// Sets the safety term for the updates to come.
    ///
    /// # Errors
    /// An invalid term.
    pub fn set_safety(&mut self, safety: Option<SafetyTerm>) -> Result<(), LearnerError> {
        if let Some(model) = &mut self.model {
            model.set_safety(safety.clone())?;
        }
        self.safety = safety;
        Ok(())
    }

    /// The model, once there is feedback.
    pub fn model(&self) -> Option<&Gplvm> {
        self.model.as_ref()
    }

    /// The log.
    pub fn log(&self) -> &FeedbackLog {
        &self.log
    }

    /// The PDP space.
    pub fn space(&self) -> &PdpSpace {
        &self.space
    }

    /// The predicted PDP trajectory at `times` (s): the model's prediction, or — before any
    /// feedback — every PDP at its default with zero variance.
    ///
    /// # Errors
    /// Whatever prediction reports.
    pub fn predict(&self, times: &[f64]) -> Result<Prediction, LearnerError> {
        match &self.model {
            Some(model) => model.predict(times),
            None => {
                let defaults: Vec<f64> = self.space.axes.iter().map(|a| a.default).collect();
                Ok(Prediction {
                    mean: vec![defaults; times.len()],
                    var: vec![vec![0.0; self.space.dims()]; times.len()],
                })
            }
        }
    }
}
