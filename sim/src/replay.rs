//! Restoring a recorded integration state and replaying a sequence of actions.

use crate::{Env, SimError};

/// What a replay produced.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Replay {
    /// The reward of every control step.
    pub rewards: Vec<f64>,
    /// `qpos` after the last step.
    pub final_qpos: Vec<f64>,
    /// `qvel` after the last step.
    pub final_qvel: Vec<f64>,
}

/// Restores `state` (the vector `mj_getState(.., mjSTATE_INTEGRATION)` gives after a dm_control
/// reset) and applies each row of `actions` for one control step.
///
/// Every row is checked before the first step, so a bad row anywhere changes nothing.
///
/// # Errors
/// [`SimError::LengthMismatch`] or [`SimError::NotFinite`] naming the row, for a bad state or
/// action; [`SimError::NotRunning`] if there are more rows than the episode has steps;
/// [`SimError::PhysicsDiverged`] if the physics diverges.
pub fn replay(env: &mut dyn Env, state: &[f64], actions: &[Vec<f64>]) -> Result<Replay, SimError> {
    let spec = env.spec();
    for (row, action) in actions.iter().enumerate() {
        crate::env::check_action(spec, action).map_err(|e| match e {
            SimError::LengthMismatch { expected, got, .. } => SimError::LengthMismatch {
                what: format!("actions row {row}"),
                expected,
                got,
            },
            SimError::NotFinite { index, value, .. } => SimError::NotFinite {
                what: format!("actions row {row}"),
                index,
                value,
            },
            other => other,
        })?;
    }
    if actions.len() > spec.episode_steps {
        return Err(SimError::LengthMismatch {
            what: format!(
                "actions (rows; the {} episode has that many steps)",
                spec.domain
            ),
            expected: spec.episode_steps,
            got: actions.len(),
        });
    }
    env.restore(state)?;
    let mut rewards = Vec::with_capacity(actions.len());
    for action in actions {
        rewards.push(env.step(action)?.reward);
    }
    let data = env.physics().data();
    Ok(Replay {
        rewards,
        final_qpos: data.qpos().to_vec(),
        final_qvel: data.qvel().to_vec(),
    })
}
