//! DeepMind Control's walker, walk task: its forward velocity.

use crate::dmc::{ANSWER_DELAY, DmcPhysics, SETTLE, velocity_pdp, velocity_wish};
use crate::{CommandRange, Definition, DmcTask, Physics, Watches};

/// The commands its behaviour policy follows.
pub const COMMANDS: CommandRange = CommandRange {
    low: 0.0,
    high: 2.0,
    mean_hold: 5.0,
    margin: 0.5,
};

/// The walker-walk domain.
pub static DEFINITION: Definition = Definition {
    name: "walker-walk",
    physics: Physics::Dmc(DmcPhysics {
        task: DmcTask::WalkerWalk,
        time_limit: 25.0,
        control_timestep: Some(0.025),
        target_speed: 1.0,
    }),
    symbols: &["v"],
    pdps: |_| velocity_pdp(&COMMANDS, 1.0),
    watches: Watches::Measured,
    settle: SETTLE,
    answer_delay: ANSWER_DELAY,
    commands: Some(COMMANDS),
    wish: |_| velocity_wish(&COMMANDS),
};
