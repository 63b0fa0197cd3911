//! The simulated plants of AUC, on MuJoCo 3.17.0.
//!
//! * [`Env`]: `reset(seed)` and `step(action)`, returning observation, reward, the measured plant
//!   dynamic parameters (PDPs), safety metrics and `done`.
//! * [`dmc::DmcEnv`]: `walker-walk`, `cheetah-run`, `quadruped-walk`, reproducing dm_control
//!   1.0.50 to the bit (physics, step ordering, resets, observations, rewards). Their PDP is the
//!   forward velocity the task reward reads.
//! * [`swarm::SwarmEnv`]: the potential-field drone swarm of the thesis, whose action is its PDP
//!   vector.
//! * [`replay`]: restoring a recorded integration state and replaying actions.
//! * [`scene`]: the visible geoms and the moving ones' poses, for a viewer.
//! * [`bench`]: `Env::step` against a bare `mj_step` loop on the same model.

pub mod bench;
pub mod dmc;
pub mod domain;
pub mod env;
pub mod error;
pub mod node;
pub mod numpy;
pub mod physics;
pub mod replay;
pub mod rewards;
pub mod scene;
pub mod swarm;

pub use auc_domains::Domain;
pub use domain::make_env;
pub use env::{Env, EnvSpec, PdpSpec, SafetyMetrics, Step};
pub use error::SimError;
