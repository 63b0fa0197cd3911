//! Errors of the environments.

use auc_dm_assets::AssetError;

/// What can go wrong building, resetting or stepping an environment.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A domain name we do not know.
    #[error(transparent)]
    UnknownDomain(#[from] auc_domains::UnknownDomain),
    /// A DeepMind Control environment asked of a domain that is not one.
    #[error("{domain} is not a DeepMind Control task")]
    NotDmc {
        /// The domain.
        domain: &'static str,
    },
    /// The model files could not be found or built.
    #[error(transparent)]
    Asset(#[from] AssetError),
    /// MuJoCo refused the model.
    #[error("MuJoCo could not load the {domain} model: {message}")]
    ModelLoad {
        /// The domain.
        domain: String,
        /// MuJoCo's message.
        message: String,
    },
    /// The model lacks a named element the environment reads.
    #[error("the {domain} model has no {kind} named '{name}'")]
    MissingElement {
        /// The domain.
        domain: String,
        /// Element kind ("body", "sensor", ...).
        kind: &'static str,
        /// Its name.
        name: String,
    },
    /// An input vector of the wrong length.
    #[error("{what} has {got} entries, expected {expected}")]
    LengthMismatch {
        /// What the vector is ("action", "integration state", ...).
        what: String,
        /// The length required.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A NaN or infinite number where a finite one is required.
    #[error("{what}[{index}] is {value}, expected a finite number")]
    NotFinite {
        /// What the vector is.
        what: String,
        /// The offending index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A plant dynamic parameter outside its range.
    #[error("PDP '{name}' = {value} is outside its range [{low}, {high}]")]
    PdpOutOfRange {
        /// The PDP's name.
        name: String,
        /// The value given.
        value: f64,
        /// Lower bound.
        low: f64,
        /// Upper bound.
        high: f64,
    },
    /// A seed the reset distribution cannot take.
    #[error("seed {seed} is out of range: {reason}")]
    SeedOutOfRange {
        /// The seed given.
        seed: u64,
        /// Why.
        reason: &'static str,
    },
    /// `step` was called before `reset` or after the episode ended.
    #[error("step called {0}; call reset first")]
    NotRunning(&'static str),
    /// MuJoCo raised warnings: the simulation state is invalid (dm_control's `PhysicsError`).
    #[error("physics diverged at t = {time}: MuJoCo warnings {warnings}")]
    PhysicsDiverged {
        /// Simulation time when detected.
        time: f64,
        /// The warnings raised, by name.
        warnings: String,
    },
    /// A configuration that cannot be used.
    #[error("invalid configuration: {0}")]
    Config(String),
}
