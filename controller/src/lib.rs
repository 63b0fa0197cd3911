//! The controller of AUC: model reference adaptive control tracking a time-varying reference
//! derived from the learner's PDP trajectory, and PDP-conditioned SAC policies.
//!
//! * [`behaviour`]: PDP-conditioned behaviour policies and the drone-swarm safety model.
//! * [`mrac`]: the plant, control law, reference model and Lyapunov adaptation law of thesis
//!   §3.1, integrated with RK4.
//! * [`sac`]: soft actor-critic on candle, seeded, with checkpoints that resume exactly.
//! * [`swarm_model`]: the drone swarm's linearised plant, `A = f(T_OR, T_CA, T_CR)`.
//! * [`shield`]: on the swarm, every applied PDP at least its default near a collision.
//! * [`tracking`]: per domain, what turns a reference segment into a command.
//! * [`schedule`]: cutting a PDP trajectory into piecewise-constant reference segments, each at
//!   least as long as the closed loop's settling time.

pub mod behaviour;
pub mod error;
pub mod mrac;
pub mod node;
pub mod sac;
pub mod safety;
pub mod schedule;
pub mod shield;
pub mod swarm_model;
pub mod tracking;

pub use error::ControllerError;
