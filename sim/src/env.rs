//! The environment interface every domain implements.

use serde::Serialize;

use crate::SimError;
use crate::physics::Physics;

/// One plant dynamic parameter: the quantity a user asks to increase or decrease (the shared
/// vocabulary's description).
pub use auc_ipc::PdpSpec;

/// Sizes and timing of an environment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EnvSpec {
    /// The domain's name (`walker-walk`, `drone-swarm`, ...).
    pub domain: &'static str,
    /// Length of the observation vector.
    pub observation_dim: usize,
    /// Names of the observation blocks, in order, with their lengths.
    pub observation_layout: Vec<(String, usize)>,
    /// Length of the action vector.
    pub action_dim: usize,
    /// What an action is, in words.
    pub action_meaning: &'static str,
    /// Per-entry action bounds (low, high).
    pub action_bounds: Vec<(f64, f64)>,
    /// The plant dynamic parameters `step` reports.
    pub pdps: Vec<PdpSpec>,
    /// Physics time step (s).
    pub timestep: f64,
    /// Physics steps per control step.
    pub n_sub_steps: usize,
    /// Control time step (s).
    pub control_timestep: f64,
    /// Control steps per episode.
    pub episode_steps: usize,
    /// `nq`, `nv`, `nu` of the MuJoCo model.
    pub model_sizes: ModelSizes,
    /// Length of the MuJoCo integration state (`mjSTATE_INTEGRATION`).
    pub integration_state_len: usize,
}

impl EnvSpec {
    /// The episode's length (s): its control steps times the control step.
    pub fn duration(&self) -> f64 {
        self.episode_steps as f64 * self.control_timestep
    }
}

/// A MuJoCo model's main sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ModelSizes {
    /// Generalised coordinates.
    pub nq: usize,
    /// Degrees of freedom.
    pub nv: usize,
    /// Actuators.
    pub nu: usize,
    /// Bodies, world included.
    pub nbody: usize,
}

impl ModelSizes {
    /// The sizes of a compiled model.
    pub fn of(physics: &Physics) -> Self {
        let m = physics.model().ffi();
        let size = |n: i64| usize::try_from(n).unwrap_or(0);
        Self {
            nq: size(m.nq),
            nv: size(m.nv),
            nu: size(m.nu),
            nbody: size(m.nbody),
        }
    }
}

/// Safety metrics of one control step. Distances are clearances between surfaces (negative when
/// bodies overlap); a metric that does not apply to a domain is `+∞` (distances) or 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SafetyMetrics {
    /// Smallest clearance between two agents (m).
    pub min_agent_distance: f64,
    /// Smallest clearance between an agent and an obstacle (m).
    pub min_obstacle_distance: f64,
    /// Number of agent–agent and agent–obstacle pairs in collision at the end of the step.
    pub collisions: u32,
}

impl SafetyMetrics {
    /// The metrics of a domain without agents to collide.
    pub const NOT_APPLICABLE: Self = Self {
        min_agent_distance: f64::INFINITY,
        min_obstacle_distance: f64::INFINITY,
        collisions: 0,
    };
}

/// What one control step produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub observation: Vec<f64>,
    /// Reward of the step.
    pub reward: f64,
    /// The plant dynamic parameters measured after the step.
    pub pdps: Vec<f64>,
    /// Safety metrics after the step.
    pub safety: SafetyMetrics,
    /// Whether the episode has ended.
    pub done: bool,
}

/// A simulated plant: reset to a seeded initial state, then step with actions.
pub trait Env: Send {
    /// Sizes, PDPs and timing.
    fn spec(&self) -> &EnvSpec;

    /// Starts an episode from the seeded initial-state distribution and returns the first
    /// observation.
    ///
    /// # Errors
    /// [`SimError::SeedOutOfRange`] for a seed the distribution cannot take;
    /// [`SimError::PhysicsDiverged`] if the initial state is invalid.
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, SimError>;

    /// Applies `action` for one control step.
    ///
    /// # Errors
    /// [`SimError::LengthMismatch`], [`SimError::NotFinite`] or [`SimError::PdpOutOfRange`] for
    /// a bad action (nothing is applied then); [`SimError::NotRunning`] before a reset or after
    /// the episode ended; [`SimError::PhysicsDiverged`] when MuJoCo reports an invalid state.
    fn step(&mut self, action: &[f64]) -> Result<Step, SimError>;

    /// The current observation.
    fn observation(&self) -> Vec<f64>;

    /// The plant dynamic parameters measured now.
    fn pdps(&self) -> Vec<f64>;

    /// The MuJoCo integration state (`mj_getState(.., mjSTATE_INTEGRATION)`) of
    /// [`Self::physics`].
    fn integration_state(&self) -> Vec<f64> {
        self.physics().integration_state()
    }

    /// Starts an episode from a recorded integration state, as if a reset had produced it.
    ///
    /// # Errors
    /// [`SimError::LengthMismatch`] or [`SimError::NotFinite`] for a bad state.
    fn restore(&mut self, state: &[f64]) -> Result<Vec<f64>, SimError>;

    /// The physics underneath (for benchmarks and inspection).
    fn physics(&self) -> &Physics;
}

/// Where an environment is in its episode: not started, running (with a step count), or ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Episode {
    steps: usize,
    running: bool,
}

impl Episode {
    /// Starts a new episode at step 0.
    pub fn begin(&mut self) {
        *self = Self {
            steps: 0,
            running: true,
        };
    }

    /// Fails unless an episode is running.
    ///
    /// # Errors
    /// [`SimError::NotRunning`], saying whether no episode began or the last one ended.
    pub fn check_running(&self) -> Result<(), SimError> {
        if self.running {
            Ok(())
        } else if self.steps == 0 {
            Err(SimError::NotRunning("before reset"))
        } else {
            Err(SimError::NotRunning("after the episode ended"))
        }
    }

    /// Counts a completed step; the episode ends when `done`.
    pub fn advance(&mut self, done: bool) {
        self.steps += 1;
        self.running = !done;
    }

    /// Ends the episode early (the physics diverged).
    pub fn abort(&mut self) {
        self.steps = self.steps.max(1);
        self.running = false;
    }

    /// Control steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }
}

/// Checks an action's length and finiteness against a spec.
///
/// # Errors
/// [`SimError::LengthMismatch`] or [`SimError::NotFinite`].
pub fn check_action(spec: &EnvSpec, action: &[f64]) -> Result<(), SimError> {
    if action.len() != spec.action_dim {
        return Err(SimError::LengthMismatch {
            what: format!("{} action", spec.domain),
            expected: spec.action_dim,
            got: action.len(),
        });
    }
    crate::physics::check_finite("action", action)
}
