//! `auc demo`: one drone-swarm episode with the default PDPs, summarised.

use std::time::Instant;

use auc_sim::Env as _;
use auc_sim::swarm::SwarmEnv;

use crate::config::AucConfig;
use auc_eval::swarm::fly;

/// Runs the episode and prints its summary.
///
/// # Errors
/// An environment that cannot be built or a step that fails.
pub fn run(config: &AucConfig, seed: u64, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let mut env = SwarmEnv::new(config.swarm.clone())?;
    let spec = env.spec().clone();
    let pdps = auc_ipc::pdp::defaults(&spec.pdps);
    let started = Instant::now();
    let episode = fly(&mut env, &config.safety.reward, seed, 1, |_| {
        Ok(pdps.clone())
    })?;
    let elapsed = started.elapsed();
    let layout = &env.config().layout;
    let steps = episode.steps;
    writeln!(
        out,
        "AUC demo: drone-swarm, {} drones, {} obstacles, seed {seed}",
        layout.n_drones,
        layout.obstacles.len()
    )?;
    writeln!(out, "PDPs (defaults):")?;
    for (p, v) in spec.pdps.iter().zip(&pdps) {
        writeln!(
            out,
            "  {:<32} {v} {}  (range {} to {})",
            p.name, p.unit, p.low, p.high
        )?;
    }
    writeln!(
        out,
        "steps: {steps} of {} ({:.2} s simulated, {} physics steps of {} s)",
        spec.episode_steps,
        steps as f64 * spec.control_timestep,
        steps * spec.n_sub_steps,
        spec.timestep
    )?;
    writeln!(
        out,
        "drones at the goal: {} of {}",
        episode.arrived, layout.n_drones
    )?;
    writeln!(out, "return: {:.3}", episode.swarm_return)?;
    writeln!(
        out,
        "closest approach: drone-drone {:.3} m, drone-obstacle {:.3} m",
        episode.min_agent_clearance, episode.min_obstacle_clearance
    )?;
    writeln!(out, "collision pair-steps: {}", episode.collisions)?;
    writeln!(out, "wall time: {:.1} ms", elapsed.as_secs_f64() * 1e3)?;
    Ok(())
}
