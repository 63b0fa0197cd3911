//! Where the MuJoCo library and the DeepMind Control models live, and the MJCF we build from
//! them.
//!
//! * [`layout`]: the folders `cargo xtask setup` fills (`.deps/` beside the workspace root), and
//!   the environment variables that point elsewhere.
//! * [`dmc`]: the three DeepMind Control Suite tasks as in-memory model files, the quadruped
//!   *walk* variant derived from `quadruped.xml` the way dm_control's `make_model` does.
//! * [`swarm`]: the drone-swarm MJCF, generated from a [`swarm::SwarmLayout`].
//! * `setup` (feature `setup`): fetching the two wheels with pip and unpacking what we need.
//!
//! This crate never runs physics.

pub mod dmc;
pub mod error;
pub mod layout;
#[cfg(feature = "setup")]
pub mod setup;
pub mod swarm;

pub use dmc::{DmcTask, ModelFiles};
pub use error::AssetError;
pub use layout::Layout;
pub use swarm::{Obstacle, SwarmLayout};

/// The MuJoCo release mujoco-rs `=7.0.0` binds.
pub const MUJOCO_VERSION: &str = "3.17.0";
/// The dm_control release whose models and rewards we reproduce (the one that accepts MuJoCo
/// 3.17.0).
pub const DM_CONTROL_VERSION: &str = "1.0.50";
/// The three.js release the browser client draws with (from the npm registry).
pub const THREE_VERSION: &str = "0.187.0";
