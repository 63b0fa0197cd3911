//! Deterministic evaluation episodes of an agent's mean action.

use auc_controller::sac::Sac;
use serde::{Deserialize, Serialize};

use super::{PreferenceEnv, controller};
use crate::BaselineError;

/// Mean returns of deterministic episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Mean task return.
    pub true_return: f64,
    /// Mean return less the PDP distances.
    pub user_return: f64,
    /// Mean squared PDP distance per step.
    pub pdp_error: f64,
}

/// Mean returns of `episodes` episodes of `agent`'s mean action, from `env.reset(seed + k)`.
///
/// # Errors
/// Whatever the environment or the agent reports.
pub fn evaluate(
    agent: &mut Sac,
    env: &mut dyn PreferenceEnv,
    episodes: u64,
    seed: u64,
) -> Result<Evaluation, BaselineError> {
    let (mut true_return, mut error, mut steps) = (0.0, 0.0, 0usize);
    for k in 0..episodes {
        let mut obs = env.reset(seed.wrapping_add(k)).map_err(controller)?;
        loop {
            let action = agent.act(&obs, true).map_err(controller)?;
            let step = env.step(&action).map_err(controller)?;
            true_return += step.reward;
            error += env.pdp_error();
            steps += 1;
            obs = step.observation;
            if step.terminal || step.truncated {
                break;
            }
        }
    }
    let n = episodes.max(1) as f64;
    Ok(Evaluation {
        true_return: true_return / n,
        user_return: (true_return - error) / n,
        pdp_error: error / steps.max(1) as f64,
    })
}
