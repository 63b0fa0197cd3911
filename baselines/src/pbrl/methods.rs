//! The methods: what each does on B-Pref's loop ([`super`]) that the others do not.
//!
//! A method is one implementation of [`PbrlMethod`]: its own settings' check, the stored
//! segment's margin, the reward a transition is stored with, what happens before each
//! environment step, what a feedback round adds after the teacher's labels and how the reward
//! then learns, and the update after the first round. Methods hold no state of their own: what
//! one needs to resume (MRN's count of bi-level updates) lives in the run and its checkpoint.
//! A new method is one more implementation and a [`Method`] variant naming it.

use std::time::Instant;

use candle_core::{Device, Tensor};

use super::{Pbrl, PbrlConfig, controller, features};
use crate::{BaselineError, Method, mrn};

/// One preference-based method on B-Pref's loop.
pub trait PbrlMethod: Sync {
    /// Checks the method's own settings.
    ///
    /// # Errors
    /// [`BaselineError::Setting`] naming the setting.
    fn validate(&self, _config: &PbrlConfig) -> Result<(), BaselineError> {
        Ok(())
    }

    /// Steps kept on each side of the judged segment in a stored one.
    fn window(&self, _config: &PbrlConfig) -> usize {
        0
    }

    /// Whether the method asks the teacher at all.
    fn asks_teacher(&self) -> bool {
        true
    }

    /// The reward a transition is stored with: the learned reward of its features.
    ///
    /// # Errors
    /// Whatever the reward model reports.
    fn stored_reward(
        &self,
        run: &Pbrl,
        _task_reward: f64,
        features: &[f32],
    ) -> Result<f64, BaselineError> {
        Ok(f64::from(run.reward.reward(features)?[0]))
    }

    /// What happens before each environment step: B-Pref's schedule.
    ///
    /// # Errors
    /// Whatever the agent, the teacher or the reward model reports.
    fn before_step(&self, run: &mut Pbrl) -> Result<(), BaselineError> {
        run.preference_schedule()
    }

    /// What a feedback round does after the labelled pairs joined the reward model, before it
    /// learns; `eligible` are the kept episodes segments can be cut from, `count` the round's
    /// queries.
    ///
    /// # Errors
    /// Whatever the reward model reports.
    fn after_labels(
        &self,
        _run: &mut Pbrl,
        _eligible: &[usize],
        _count: usize,
    ) -> Result<(), BaselineError> {
        Ok(())
    }

    /// How the reward learns from what it holds (called once it holds a labelled pair): up to
    /// `reward.max_epochs` epochs with the stop accuracy.
    ///
    /// # Errors
    /// Whatever the reward model reports.
    fn learn_reward(&self, run: &mut Pbrl) -> Result<(), BaselineError> {
        run.reward.learn().map(drop)
    }

    /// The update before each step after the first feedback round: one SAC update.
    ///
    /// # Errors
    /// Whatever the agent reports.
    fn update(&self, run: &mut Pbrl) -> Result<(), BaselineError> {
        run.sac_update()
    }
}

impl Method {
    /// The method's implementation.
    pub fn implementation(self) -> &'static dyn PbrlMethod {
        match self {
            Self::Pebble => &Pebble,
            Self::Surf => &Surf,
            Self::Mrn => &Mrn,
            Self::Sac => &TaskReward,
        }
    }
}

/// PEBBLE (Lee et al. 2021): the loop as it is.
#[derive(Debug, Clone, Copy)]
pub struct Pebble;

impl PbrlMethod for Pebble {}

/// SURF (Park et al. 2022): PEBBLE with pseudo-labels of unlabelled pairs and temporal
/// cropping; stored segments carry `window` steps on each side.
#[derive(Debug, Clone, Copy)]
pub struct Surf;

impl PbrlMethod for Surf {
    fn validate(&self, config: &PbrlConfig) -> Result<(), BaselineError> {
        config.surf.validate(config.segment)
    }

    fn window(&self, config: &PbrlConfig) -> usize {
        config.surf.window
    }

    /// `inv_label_ratio` unlabelled pairs per query join SURF's pool.
    fn after_labels(
        &self,
        run: &mut Pbrl,
        eligible: &[usize],
        count: usize,
    ) -> Result<(), BaselineError> {
        let mut unlabelled = Vec::new();
        for _ in 0..count * run.config.surf.inv_label_ratio {
            let (a, _) = run.sample_segment(eligible)?;
            let (b, _) = run.sample_segment(eligible)?;
            unlabelled.push((a, b));
        }
        run.reward.add_unlabelled(&unlabelled)
    }

    fn learn_reward(&self, run: &mut Pbrl) -> Result<(), BaselineError> {
        run.reward
            .semi_train(&run.config.surf, run.config.segment)
            .map(drop)
    }
}

/// Meta-Reward-Net (Liu et al. 2022): PEBBLE whose every `meta_steps`-th update, while the
/// budget lasts, is the bi-level one ([`crate::mrn`]), followed by relabelling.
#[derive(Debug, Clone, Copy)]
pub struct Mrn;

impl PbrlMethod for Mrn {
    fn update(&self, run: &mut Pbrl) -> Result<(), BaselineError> {
        let c = &run.config;
        // MRN's budget test comes after this step's feedback round (`train_MRN.py`).
        let due = run.progress.env_steps.is_multiple_of(c.mrn.meta_steps)
            && run.progress.queries < c.feedback_budget
            && run.reward.labelled() > 0;
        if due {
            meta_update(run)?;
            run.relabel()
        } else {
            run.sac_update()
        }
    }
}

/// The reference: SAC on the environment's task reward, no teacher — random actions for the
/// seed steps, then one update per step.
#[derive(Debug, Clone, Copy)]
pub struct TaskReward;

impl PbrlMethod for TaskReward {
    fn asks_teacher(&self) -> bool {
        false
    }

    fn stored_reward(
        &self,
        _run: &Pbrl,
        task_reward: f64,
        _features: &[f32],
    ) -> Result<f64, BaselineError> {
        Ok(task_reward)
    }

    fn before_step(&self, run: &mut Pbrl) -> Result<(), BaselineError> {
        if run.progress.env_steps >= run.config.seed_steps {
            run.sac_update()?;
        }
        Ok(())
    }
}

/// MRN's bi-level update in place of one SAC update: the reward steps on the outer
/// preference loss of the looked-ahead critics on the latest round's pairs, then the agent
/// updates on the batch relabelled by it.
fn meta_update(run: &mut Pbrl) -> Result<(), BaselineError> {
    if !run.ready() {
        return Ok(());
    }
    let start = Instant::now();
    let (o, a) = (run.obs_dim, run.act_dim);
    let sac = &mut run.sac;
    let mut batch = sac.sample_batch().map_err(controller)?;
    let rows = batch.rows;
    let features = features(&batch.obs, &batch.act, o, a, rows);
    let r = run.reward.reward(&features)?;
    let value = sac.soft_value(&batch.next_obs).map_err(controller)?;
    let gamma = sac.config().gamma as f32;
    let y: Vec<f32> = (0..rows)
        .map(|i| r[i] + gamma * batch.not_terminal[i] * value[i])
        .collect();
    let x = sac
        .critic_input(&batch.obs, &batch.act, rows)
        .map_err(controller)?;
    let latest = run.reward.latest_pairs(run.config.per_round);
    let mut outer_obs = Vec::with_capacity(2 * latest.len() * o);
    let mut outer_act = Vec::with_capacity(2 * latest.len() * a);
    let mut targets = Vec::with_capacity(2 * latest.len());
    for (first, second, target) in &latest {
        for segment in [first, second] {
            outer_obs.extend_from_slice(&segment[..o]);
            outer_act.extend_from_slice(&segment[o..o + a]);
        }
        targets.extend_from_slice(target);
    }
    let outer = sac
        .critic_input(&outer_obs, &outer_act, 2 * latest.len())
        .map_err(controller)?;
    let targets = Tensor::from_vec(targets, (latest.len(), 2), &Device::Cpu)?;
    let gradient = mrn::outer_gradient(
        sac.critics(),
        &x,
        &y,
        sac.critic_learning_rate(),
        &outer,
        &targets,
        run.config.mrn.outer_weight,
    )?;
    run.reward.meta_step(&features, &gradient.coefficients)?;
    batch.reward = run.reward.reward(&features)?;
    run.sac.update_on(&batch).map_err(controller)?;
    run.progress.meta_updates += 1;
    run.time.meta_updates += start.elapsed().as_secs_f64();
    Ok(())
}
