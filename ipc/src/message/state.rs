//! The simulator's state of a step and the controller's command answering it.

use super::*;

/// The simulator's state after a control step (or at an episode's start, step 0).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::SimState")]
pub struct SimState {
    /// The run.
    pub run_id: u64,
    /// Episode index.
    pub episode: u32,
    /// Control steps taken in the episode.
    pub step: u32,
    /// Simulated time in the episode (s).
    pub time: f64,
    /// Entries of `observation` in use.
    pub observation_len: u32,
    /// Entries of the PDP arrays in use.
    pub pdp_len: u32,
    /// The observation.
    pub observation: [f64; MAX_OBSERVATION],
    /// The PDPs as measured from the state.
    pub measured_pdps: [f64; MAX_PDPS],
    /// The PDPs the plant ran the step with.
    pub applied_pdps: [f64; MAX_PDPS],
    /// The step's reward.
    pub reward: f64,
    /// Smallest drone–drone clearance (m; +∞ is sent as a large finite number).
    pub min_agent_distance: f64,
    /// Smallest drone–obstacle clearance (m).
    pub min_obstacle_distance: f64,
    /// Colliding pairs this step.
    pub collisions: u32,
    /// 1 when the episode has ended.
    pub done: u32,
}

impl SimState {
    /// A state of run `run_id` at `(episode, step, time)` with `observation` and the PDPs
    /// `(measured, applied)`; no reward, clearances of 1 m, no collision, not done.
    ///
    /// # Errors
    /// [`MessageError::Length`] for vectors past their capacity.
    pub fn new(
        run_id: u64,
        (episode, step, time): (u32, u32, f64),
        observation: &[f64],
        (measured, applied): (&[f64], &[f64]),
    ) -> Result<Self, MessageError> {
        Ok(Self {
            run_id,
            episode,
            step,
            time,
            observation_len: observation.len() as u32,
            pdp_len: applied.len() as u32,
            observation: fill::<MAX_OBSERVATION>("observation", observation)?,
            measured_pdps: fill::<MAX_PDPS>("measured_pdps", measured)?,
            applied_pdps: fill::<MAX_PDPS>("applied_pdps", applied)?,
            reward: 0.0,
            min_agent_distance: 1.0,
            min_obstacle_distance: 1.0,
            collisions: 0,
            done: 0,
        })
    }

    /// The observation in use.
    pub fn observation(&self) -> &[f64] {
        &self.observation[..(self.observation_len as usize).min(MAX_OBSERVATION)]
    }

    /// The measured PDPs in use.
    pub fn measured_pdps(&self) -> &[f64] {
        &self.measured_pdps[..(self.pdp_len as usize).min(MAX_PDPS)]
    }

    /// The applied PDPs in use.
    pub fn applied_pdps(&self) -> &[f64] {
        &self.applied_pdps[..(self.pdp_len as usize).min(MAX_PDPS)]
    }

    /// Checks the run, the widths against the domain, and that every number is finite.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, expect: &Expect<'_>) -> Result<(), MessageError> {
        same_run(self.run_id, expect)?;
        length(
            "observation_len",
            self.observation_len,
            expect.observation_dim,
        )?;
        length("pdp_len", self.pdp_len, expect.pdps.len())?;
        time("time", self.time, expect)?;
        finite("observation", self.observation())?;
        finite("measured_pdps", self.measured_pdps())?;
        finite("applied_pdps", self.applied_pdps())?;
        finite(
            "reward and clearances",
            &[
                self.reward,
                self.min_agent_distance,
                self.min_obstacle_distance,
            ],
        )?;
        if self.done > 1 {
            return Err(MessageError::UnknownCode {
                field: "done",
                code: self.done,
            });
        }
        Ok(())
    }
}

/// The controller's action for one control step.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Command")]
pub struct Command {
    /// The run.
    pub run_id: u64,
    /// Episode index.
    pub episode: u32,
    /// The step it answers: the simulator applies it to the state of that step.
    pub step: u32,
    /// Entries of `action` in use.
    pub action_len: u32,
    /// Entries of `pdps` in use.
    pub pdp_len: u32,
    /// The action (the drone swarm: the PDPs to apply; the DMC tasks: joint torques).
    pub action: [f64; MAX_ACTION],
    /// The PDPs this action applies (the drone swarm: the action itself; the DMC tasks: the
    /// commanded forward velocity), which the simulator reports back as applied.
    pub pdps: [f64; MAX_PDPS],
}

impl Command {
    /// The action in use.
    pub fn action(&self) -> &[f64] {
        &self.action[..(self.action_len as usize).min(MAX_ACTION)]
    }

    /// The applied PDPs in use.
    pub fn pdps(&self) -> &[f64] {
        &self.pdps[..(self.pdp_len as usize).min(MAX_PDPS)]
    }

    /// Checks the run, the widths and that every entry is finite.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, expect: &Expect<'_>) -> Result<(), MessageError> {
        same_run(self.run_id, expect)?;
        length("action_len", self.action_len, expect.action_dim)?;
        length("pdp_len", self.pdp_len, expect.pdps.len())?;
        finite("action", self.action())?;
        finite("pdps", self.pdps())
    }
}
