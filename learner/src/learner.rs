//! The learner as a whole: feedback in, through the durable log, into the model.
//!
//! Every accepted item is logged (synced) before the model sees it, and the model's training
//! schedule is a function of the log alone — a fresh model and a full fit at the 1st, 2nd, 4th,
//! 8th, … sample, a warm-started update for each one in between — so [`Learner::open`] on an
//! existing log rebuilds exactly (bit for bit) the model the live learner had.

use std::path::Path;

use std::collections::BTreeMap;

use crate::calibration::{Answer, HeldOut, band_scale};
use crate::feedback::{Direction, FeedbackItem, FeedbackLog, LogRecord, Preference, Sample};
use crate::space::PdpSpace;
use crate::{Ensemble, GplvmConfig, LearnerError, Prediction, SafetyTerm};

/// Feedback log plus model.
#[derive(Debug)]
pub struct Learner {
    space: PdpSpace,
    config: GplvmConfig,
    log: FeedbackLog,
    model: Option<Ensemble>,
    safety: Option<SafetyTerm>,
    /// Per record, the step each direction it holds was (or would have been) taken with.
    steps: Vec<BTreeMap<usize, f64>>,
    /// Where set ([`Self::respond_after`]), a warm-started update runs only this many of its
    /// iterations when its item comes in; the rest wait for [`Self::continue_update`].
    first_part: Option<usize>,
    /// The fit under way ([`Self::respond_after`]).
    pending: Option<Pending>,
    /// Each answer against what the model predicted at its moment before it took it in
    /// (kept with `band_calibration` on).
    heldout: Vec<HeldOut>,
}

/// A fit that answered before its end ([`Learner::respond_after`]): `done` of its `total`
/// iterations run.
#[derive(Debug)]
struct Pending {
    done: usize,
    total: usize,
    /// A refit's fresh starts, which replace the model when they are done (the model meanwhile
    /// an interim one: the old model warm-started with the new item, or a short fit of one
    /// start for the first item); none for a warm-started update of the model itself.
    fresh: Option<Ensemble>,
}

/// The interim model's fit for a first item, while the refit runs ([`Learner::respond_after`]):
/// one start, this many iterations. With one item the predicted means are the item's values
/// (or pseudo-targets) however long the fit; more iterations only narrow the band away from
/// the item (on the synthetic task's first items, an sd of 0.16–0.18 of a PDP's scale 10 s
/// away after 100, 0.13–0.14 after 150), which the refit soon replaces. 100 take two thirds of
/// 150's time: within 250 ms on a slow machine without AVX-512, where 150 took 262–274 ms.
pub const INTERIM_ITERATIONS: usize = 100;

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
            steps: Vec::new(),
            first_part: None,
            pending: None,
            heldout: Vec::new(),
        };
        for record in learner.log.records().to_vec() {
            let steps = learner.steps_for(&record.item);
            learner.steps.push(steps);
        }
        for (n, sample) in samples.into_iter().enumerate() {
            learner.absorb(n, sample)?;
        }
        Ok(learner)
    }

    /// Validates `item`, turns it into targets (directions relative to `run_at_t`, the run's
    /// PDP vector at the moment the item is about, [`Self::moment_of`]), logs it durably, then
    /// updates the model.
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
        self.receive_from(item, run_at_t, None)
    }

    /// The moment of the behaviour an answer given at `t` is about: `t` less the answer delay
    /// ([`GplvmConfig::answer_delay`]), never before the episode's start. The run's values a
    /// direction is relative to are the reference's at that moment, and the model learns the
    /// answer there.
    pub fn moment_of(&self, t: f64) -> f64 {
        (t - self.config.answer_delay.unwrap_or(0.0)).max(0.0)
    }

    /// [`Self::receive`] for the item of pipeline message `from`, kept in the log.
    ///
    /// # Errors
    /// As [`Self::receive`].
    pub fn receive_from(
        &mut self,
        item: FeedbackItem,
        run_at_t: Option<&[f64]>,
        from: Option<crate::feedback::Origin>,
    ) -> Result<&LogRecord, LearnerError> {
        let steps = self.steps_for(&item);
        let mut sample = item.resolve_stepped(&self.space, run_at_t, &|i| {
            steps.get(&i).copied().unwrap_or(self.space.axes[i].step)
        })?;
        sample.t = self.moment_of(item.t);
        let seq = self.log.append_from(item, sample.clone(), from)?.seq;
        self.steps.push(steps);
        self.absorb(seq as usize, sample)?;
        Ok(&self.log.records()[seq as usize])
    }

    /// The step of each direction in `item`, from the user's last word on that PDP at the
    /// same moment (within the supersede window): half of its step if it said the opposite
    /// (the user's wish lies between: a bisection), the same step after "keep", twice it (at
    /// most the PDP's step) if it said the same again, the PDP's step where there is none.
    /// It depends on the items alone, so a log read back gives the same steps.
    fn steps_for(&self, item: &FeedbackItem) -> BTreeMap<usize, f64> {
        let window = self.config.supersede_window;
        let mut out = BTreeMap::new();
        for (&index, preference) in &item.observed {
            let Preference::Direction(direction) = *preference else {
                continue;
            };
            let Some(axis) = self.space.axes.get(index) else {
                continue;
            };
            let last =
                self.log
                    .records()
                    .iter()
                    .zip(&self.steps)
                    .rev()
                    .find_map(|(record, steps)| {
                        let near = (record.item.t - item.t).abs() < window;
                        match (near, record.item.observed.get(&index), steps.get(&index)) {
                            (true, Some(Preference::Direction(d)), Some(&step)) => Some((*d, step)),
                            _ => None,
                        }
                    });
            let step = match last {
                None => axis.step,
                Some((Direction::Keep, step)) => step,
                Some((previous, step)) if direction == Direction::Keep || previous == direction => {
                    if direction == Direction::Keep {
                        step
                    } else {
                        (2.0 * step).min(axis.step)
                    }
                }
                Some((_, step)) => step / 2.0,
            };
            out.insert(index, step);
        }
        out
    }

    /// Takes in the log's sample `n` (all before it are in): a fresh model and a full fit when
    /// the count reaches a power of two (1, 2, 4, 8, …), otherwise a warm-started update. A
    /// model warm-started from very few samples can stay near what those few said (a latent
    /// space fitted to one item); refitting as the data doubles keeps the total work within
    /// twice that of the last refit, and the schedule a function of the log alone.
    fn absorb(&mut self, n: usize, sample: Sample) -> Result<(), LearnerError> {
        self.finish_update()?;
        self.judge_band(&sample)?;
        let count = n + 1;
        let total = self.config.update_iterations;
        let first = self.first_part.map(|k| k.min(total));
        if let Some(model) = self.model.as_mut().filter(|_| !count.is_power_of_two()) {
            model.add_samples(&[sample])?;
            let first = first.unwrap_or(total);
            model.fit_part(total, 0..first)?;
            self.pending = (first < total).then_some(Pending {
                done: first,
                total,
                fresh: None,
            });
            return Ok(());
        }
        let samples: Vec<Sample> = self.log.samples().into_iter().take(count).collect();
        let safety = self.safety.as_ref();
        let Some(first) = first else {
            self.model = Some(Ensemble::fit_new(
                &self.space,
                &samples,
                &self.config,
                safety,
            )?);
            return Ok(());
        };
        // A refit that answers at once: an interim model now, the fresh starts in parts.
        let fresh = Ensemble::unfitted(&self.space, &samples, &self.config, safety)?;
        match &mut self.model {
            Some(model) => {
                model.add_samples(&[sample])?;
                model.fit_part(total, 0..first)?;
            }
            None => {
                let interim = self.config.interim();
                self.model = Some(Ensemble::fit_new(&self.space, &samples, &interim, safety)?);
            }
        }
        self.pending = Some(Pending {
            done: 0,
            total: self.config.initial_iterations,
            fresh: Some(fresh),
        });
        Ok(())
    }

    /// With `band_calibration` on: the sample's answers against the band the model predicted at
    /// their moment (the model as it stood before it, every update run to its end), and the
    /// band's scale again.
    fn judge_band(&mut self, sample: &Sample) -> Result<(), LearnerError> {
        let (Some(settings), Some(model)) = (&self.config.band_calibration, &self.model) else {
            return Ok(());
        };
        let p = model.predict(&[sample.t])?;
        for (&d, &target) in &sample.targets {
            let (mean, sd) = (p.mean[0][d], p.var[0][d].sqrt());
            if !(sd > 0.0 && sd.is_finite()) {
                continue;
            }
            let answer = match sample.about.get(&d) {
                Some(&a) if target > a => Answer::Above(a),
                Some(&a) if target < a => Answer::Below(a),
                Some(&a) => Answer::Near(a),
                None => Answer::Value(target),
            };
            let axis = &self.space.axes[d];
            self.heldout.push(HeldOut {
                answer,
                mean,
                sd,
                keep: settings.keep_within * (axis.high - axis.low),
            });
        }
        Ok(())
    }

    /// The factor on the predicted band's width the answers so far call for
    /// ([`crate::calibration`]; 1 without `band_calibration`).
    pub fn band_scale(&self) -> f64 {
        self.config
            .band_calibration
            .as_ref()
            .map_or(1.0, |settings| band_scale(&self.heldout, settings))
    }

    /// Lets the learner answer sooner (a person watching the robot): with `Some(k)`, taking an
    /// item in runs the first `k` of its warm-started update's iterations, or — where the item
    /// calls for a refit — gives an interim model (the old one warm-started with the item for
    /// `k` iterations, or for a first item one start fitted for [`INTERIM_ITERATIONS`]), so
    /// the prediction moves at once; [`Self::continue_update`] runs the rest. Once every
    /// update has been run to its end the model is the same, to the bit, as without: an
    /// update under way is finished before the next item, a new safety term, or a refit.
    pub fn respond_after(&mut self, iterations: Option<usize>) {
        self.first_part = iterations;
    }

    /// Whether an update or refit is under way ([`Self::respond_after`]).
    pub fn updating(&self) -> bool {
        self.pending.is_some()
    }

    /// Runs up to `iterations` more of the update or refit under way (a refit's on each of its
    /// starts); whether that finished it (`false` when none was under way).
    ///
    /// # Errors
    /// A numerical failure of the update (the item stays logged and is learned again on the
    /// next rebuild).
    pub fn continue_update(&mut self, iterations: usize) -> Result<bool, LearnerError> {
        let Some(mut pending) = self.pending.take() else {
            return Ok(false);
        };
        let to = (pending.done + iterations.max(1)).min(pending.total);
        match (&mut pending.fresh, &mut self.model) {
            (Some(fresh), _) => fresh.fit_part(pending.total, pending.done..to)?,
            (None, Some(model)) => model.fit_part(pending.total, pending.done..to)?,
            (None, None) => return Ok(false),
        }
        if to < pending.total {
            pending.done = to;
            self.pending = Some(pending);
            return Ok(false);
        }
        if let Some(fresh) = pending.fresh {
            self.model = Some(fresh.scored(&self.config)?);
        }
        Ok(true)
    }

    /// Runs the update or refit under way, if any, to its end.
    fn finish_update(&mut self) -> Result<(), LearnerError> {
        if let Some(pending) = &self.pending {
            self.continue_update(pending.total - pending.done)?;
        }
        Ok(())
    }

    /// Sets the safety term for the updates to come.
    ///
    /// # Errors
    /// An invalid term.
    pub fn set_safety(&mut self, safety: Option<SafetyTerm>) -> Result<(), LearnerError> {
        self.finish_update()?;
        if let Some(model) = &mut self.model {
            model.set_safety(safety.clone())?;
        }
        self.safety = safety;
        Ok(())
    }

    /// Sets the safety term and, once there is a model, runs an update's iterations with it,
    /// so the next prediction already answers to it. (The term comes from states, not from
    /// the log: a model rebuilt from the log alone is the one without it.)
    ///
    /// # Errors
    /// An invalid term, or a numerical failure of the update.
    pub fn refresh_safety(&mut self, safety: SafetyTerm) -> Result<(), LearnerError> {
        self.set_safety(Some(safety))?;
        if let Some(model) = &mut self.model {
            model.fit(self.config.update_iterations)?;
        }
        Ok(())
    }

    /// The model (its kept starts), once there is feedback.
    pub fn model(&self) -> Option<&Ensemble> {
        self.model.as_ref()
    }

    /// Its settings.
    pub fn config(&self) -> &GplvmConfig {
        &self.config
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
            Some(model) => {
                let mut p = model.predict(times)?;
                let scale = self.band_scale();
                if scale != 1.0 {
                    let factor = scale * scale;
                    p.var.iter_mut().flatten().for_each(|v| *v *= factor);
                }
                Ok(p)
            }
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
