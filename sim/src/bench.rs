//! `Env::step` against a bare `mj_step` loop on the same model, in the same run.
//!
//! The environment runs whole episodes with seeded random actions (the swarm with its default
//! PDPs); only the steps are timed, not the resets. The bare loop then replays the very controls
//! the environment wrote, from the same initial states, as `n_sub_steps` calls of `mj_step` per
//! control step on a fresh `MjData` of the same `MjModel` — the physics alone, with no
//! observation, reward or plant.

use std::time::{Duration, Instant};

use mujoco_rs::prelude::MjData;
use serde::Serialize;

use crate::numpy::RandomState;
use crate::{Env, SimError};

/// Throughput of one domain.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchResult {
    /// The domain.
    pub domain: String,
    /// Control steps timed per pass.
    pub control_steps: usize,
    /// Physics steps per control step.
    pub n_sub_steps: usize,
    /// Physics steps per second through `Env::step` (best pass).
    pub env_physics_steps_per_s: f64,
    /// Physics steps per second of the bare `mj_step` loop (best pass).
    pub bare_physics_steps_per_s: f64,
    /// `env / bare`.
    pub ratio: f64,
}

/// Times `control_steps` control steps through `env` and through a bare loop, `passes` times
/// each (alternating), and keeps each side's best pass.
///
/// # Errors
/// Whatever `reset` or `step` report.
pub fn bench_env(
    env: &mut dyn Env,
    control_steps: usize,
    passes: usize,
    seed: u32,
) -> Result<BenchResult, SimError> {
    let spec = env.spec().clone();
    let mut random = RandomState::new(seed);
    let actions: Vec<Vec<f64>> = (0..control_steps)
        .map(|_| {
            if spec.domain == crate::swarm::DOMAIN {
                spec.pdps.iter().map(|p| p.default).collect()
            } else {
                spec.action_bounds
                    .iter()
                    .map(|&(lo, hi)| random.uniform(lo, hi))
                    .collect()
            }
        })
        .collect();

    let mut best_env = Duration::MAX;
    let mut best_bare = Duration::MAX;
    for _ in 0..passes.max(1) {
        // Environment: episodes back to back, resets untimed. Record what the bare loop needs.
        let mut elapsed = Duration::ZERO;
        let mut starts: Vec<(usize, Vec<f64>)> = Vec::new();
        let mut ctrls: Vec<Vec<f64>> = Vec::with_capacity(control_steps);
        let mut episode = 0u64;
        let mut done = true;
        for (k, action) in actions.iter().enumerate() {
            if done {
                env.reset(u64::from(seed) + episode)?;
                episode += 1;
                starts.push((k, env.integration_state()));
            }
            let t = Instant::now();
            let step = env.step(action)?;
            elapsed += t.elapsed();
            done = step.done;
            ctrls.push(env.physics().data().ctrl().to_vec());
        }
        best_env = best_env.min(elapsed);

        // Bare loop on the same model.
        let model = env.physics().model();
        let mut data = MjData::new(model);
        let mut elapsed = Duration::ZERO;
        let mut next_start = 0;
        for (k, ctrl) in ctrls.iter().enumerate() {
            if next_start < starts.len() && starts[next_start].0 == k {
                data.set_state(&starts[next_start].1, crate::physics::INTEGRATION_STATE)
                    .map_err(|e| SimError::Config(e.to_string()))?;
                next_start += 1;
            }
            let t = Instant::now();
            data.ctrl_mut().copy_from_slice(ctrl);
            for _ in 0..spec.n_sub_steps {
                data.step();
            }
            elapsed += t.elapsed();
        }
        best_bare = best_bare.min(elapsed);
    }
    let physics_steps = (control_steps * spec.n_sub_steps) as f64;
    let env_rate = physics_steps / best_env.as_secs_f64();
    let bare_rate = physics_steps / best_bare.as_secs_f64();
    Ok(BenchResult {
        domain: spec.domain.into(),
        control_steps,
        n_sub_steps: spec.n_sub_steps,
        env_physics_steps_per_s: env_rate,
        bare_physics_steps_per_s: bare_rate,
        ratio: env_rate / bare_rate,
    })
}
