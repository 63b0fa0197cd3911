//! DeepMind Control's cheetah, run task: its forward velocity.

use crate::dmc::{ANSWER_DELAY, DmcPhysics, SETTLE, velocity_pdp, velocity_wish};
use crate::{CommandRange, Definition, DmcTask, Physics, Watches};

/// The commands its behaviour policy follows: up to 4 m/s, for SAC's cheetah reaches 6 m/s
/// only after several hundred thousand steps, and commands it cannot reach give a tracking
/// reward of ~0 (no gradient).
pub const COMMANDS: CommandRange = CommandRange {
    low: 0.0,
    high: 4.0,
    mean_hold: 3.0,
    margin: 1.5,
};

/// The cheetah-run domain.
pub static DEFINITION: Definition = Definition {
    name: "cheetah-run",
    physics: Physics::Dmc(DmcPhysics {
        task: DmcTask::CheetahRun,
        time_limit: 10.0,
        control_timestep: None,
        target_speed: 10.0,
    }),
    symbols: &["v"],
    pdps: |_| velocity_pdp(&COMMANDS, 2.0),
    watches: Watches::Measured,
    settle: SETTLE,
    answer_delay: ANSWER_DELAY,
    commands: Some(COMMANDS),
    wish: |_| velocity_wish(&COMMANDS),
};
