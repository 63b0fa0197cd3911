//! What the DeepMind Control domains share: dm_control's task constants, the forward-velocity
//! PDP (its range the commands the behaviour policy was trained to follow, so every value a
//! user can ask for is one the controller can fly) and the user's wish for it.

use auc_ipc::PdpSpec;

use crate::{CommandRange, DmcTask, Wish};

/// A DeepMind Control task, as dm_control's task module defines it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DmcPhysics {
    /// Its model (MJCF) and its reward and observation code.
    pub task: DmcTask,
    /// `_DEFAULT_TIME_LIMIT` (s).
    pub time_limit: f64,
    /// `_CONTROL_TIMESTEP` (s), or `None` for one physics step per control step.
    pub control_timestep: Option<f64>,
    /// The speed the task rewards (m/s): `_WALK_SPEED`, `_RUN_SPEED`.
    pub target_speed: f64,
}

/// The one PDP of a DMC domain: its forward velocity over the behaviour policy's commands,
/// starting from `default` (m/s).
pub fn velocity_pdp(commands: &CommandRange, default: f64) -> Vec<PdpSpec> {
    vec![PdpSpec::bounded(
        "forward velocity",
        (commands.low, commands.high),
        default,
        "m/s",
    )]
}

/// The user's wish for a DMC domain's velocity: one mood, inside the commands less 15 % of
/// their span at each end (velocities well inside those the policy was trained to follow).
pub fn velocity_wish(commands: &CommandRange) -> Vec<Wish> {
    let margin = 0.15 * (commands.high - commands.low);
    vec![Wish {
        band: (commands.low + margin, commands.high - margin),
        mood1: 1.0,
        mood2: 0.0,
    }]
}

/// When a DMC domain's user starts judging: after its first 3 s from rest.
pub const SETTLE: f64 = 3.0;

/// How long a DMC domain's user sees a commanded velocity after the reference asked for it (s):
/// the behaviour policy's response (0.1–0.6 s) and the user's perception, an average over the
/// last half second. Measured on the oracle's episodes (the target flown as the reference) of
/// users 1000–1007 on each task (`examples/answer_delay.rs`): the perceived velocity lags the
/// target by 0.5–1.25 s (the shift that fits each best; median 0.81 s on the walker and the
/// cheetah, 0.75 s on the quadruped). See `docs/notes/convergence.md`.
pub const ANSWER_DELAY: f64 = 0.75;
