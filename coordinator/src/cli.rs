//! Command-line arguments.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Adaptive User Control: partial preferences over plant dynamic parameters, a sparse GPLVM,
/// and adaptive control, on MuJoCo.
#[derive(Debug, Parser)]
#[command(name = "auc", version)]
pub struct Cli {
    /// A TOML configuration (see `auc config` for every field and its default).
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Runs one drone-swarm episode with the default PDPs and prints a summary.
    Demo {
        /// Seed of the initial state (default: the configuration's seed).
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Simulator tools.
    #[command(subcommand)]
    Sim(SimCommand),
    /// Benchmarks, side by side with a baseline in the same run.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Prints the effective configuration as TOML.
    Config,
}

/// `auc sim ...`.
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Prints a domain's sizes, PDPs with their ranges, and timing, as JSON.
    Info {
        /// The domain: drone-swarm, walker-walk, cheetah-run or quadruped-walk.
        #[arg(long)]
        domain: String,
    },
    /// Restores a recorded MuJoCo integration state, applies each row of ACTIONS.json for one
    /// control step and prints `{"rewards": [..], "final_qpos": [..], "final_qvel": [..]}`.
    Replay {
        /// The domain.
        #[arg(long)]
        domain: String,
        /// `{"integration_state": [..]}`: `mj_getState(.., mjSTATE_INTEGRATION)` after a reset.
        #[arg(long)]
        state: PathBuf,
        /// A JSON array with one action row per control step.
        #[arg(long)]
        actions: PathBuf,
    },
}

/// `auc bench ...`.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Physics steps per second of `Env::step` next to a bare `mj_step` loop on the same model.
    Sim {
        /// Only this domain (default: all four).
        #[arg(long)]
        domain: Option<String>,
        /// Control steps per timed pass.
        #[arg(long, default_value_t = 3000)]
        steps: usize,
        /// Timed passes per side, alternating; the best is kept.
        #[arg(long, default_value_t = 9)]
        passes: usize,
        /// Also write the results as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}
