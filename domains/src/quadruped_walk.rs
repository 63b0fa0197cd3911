//! DeepMind Control's quadruped, walk task: its forward velocity (its torso frame's).

use crate::dmc::{ANSWER_DELAY, DmcPhysics, SETTLE, velocity_pdp, velocity_wish};
use crate::{CommandRange, Definition, DmcTask, Physics, Watches};

/// The commands its behaviour policy follows.
pub const COMMANDS: CommandRange = CommandRange {
    low: 0.0,
    high: 1.0,
    mean_hold: 5.0,
    margin: 0.25,
};

/// The quadruped-walk domain.
pub static DEFINITION: Definition = Definition {
    name: "quadruped-walk",
    physics: Physics::Dmc(DmcPhysics {
        task: DmcTask::QuadrupedWalk,
        time_limit: 20.0,
        control_timestep: Some(0.02),
        target_speed: 0.5,
    }),
    symbols: &["v"],
    pdps: |_| velocity_pdp(&COMMANDS, 0.5),
    watches: Watches::Measured,
    settle: SETTLE,
    answer_delay: ANSWER_DELAY,
    commands: Some(COMMANDS),
    wish: |_| velocity_wish(&COMMANDS),
};
