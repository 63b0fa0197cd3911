//! `auc demo`: one drone-swarm episode with the default PDPs, summarised.

use std::time::Instant;

use auc_sim::Env;
use auc_sim::swarm::SwarmEnv;

use crate::config::AucConfig;

/// Runs the episode and prints its summary.
///
/// # Errors
/// An environment that cannot be built or a step that fails.
pub fn run(config: &AucConfig, seed: u64, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let mut env = SwarmEnv::new(config.swarm.clone())?;
    let spec = env.spec().clone();
    let pdps: Vec<f64> = spec.pdps.iter().map(|p| p.default).collect();
    let started = Instant::now();
    env.reset(seed)?;
    let (mut total_reward, mut collisions, mut steps) = (0.0, 0u64, 0usize);
    let (mut min_agent, mut min_obstacle) = (f64::INFINITY, f64::INFINITY);
    loop {
        let step = env.step(&pdps)?;
        steps += 1;
        total_reward += step.reward;
        collisions += u64::from(step.safety.collisions);
        min_agent = min_agent.min(step.safety.min_agent_distance);
        min_obstacle = min_obstacle.min(step.safety.min_obstacle_distance);
        if step.done {
            break;
        }
    }
    let elapsed = started.elapsed();
    let layout = &env.config().layout;
    let arrived = env.drones_at_goal();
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
    writeln!(out, "drones at the goal: {arrived} of {}", layout.n_drones)?;
    writeln!(out, "return: {total_reward:.3}")?;
    writeln!(
        out,
        "closest approach: drone-drone {min_agent:.3} m, drone-obstacle {min_obstacle:.3} m"
    )?;
    writeln!(out, "collision pair-steps: {collisions}")?;
    writeln!(out, "wall time: {:.1} ms", elapsed.as_secs_f64() * 1e3)?;
    Ok(())
}
