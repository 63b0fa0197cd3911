//! The `auc` command: subcommands, configuration, and (with later issues) process launch,
//! evaluations and the preference client. `main` parses and calls [`run`]; tests call [`run`]
//! in-process.

pub mod cli;
pub mod commands;
pub mod config;
pub mod evaluation;
pub mod pipeline;
pub mod policies;
pub mod registry;
pub mod tui;
pub mod web;

use std::process::ExitCode;

use clap::Parser;

pub use cli::Cli;
pub use config::AucConfig;

/// Parses the process arguments, runs, and turns an error into a message and exit status 1.
pub fn main() -> ExitCode {
    keep_freed_memory();
    // Parsing starts no thread and touches no MuJoCo.
    let cli = Cli::parse();
    // SAFETY: no thread exists yet, nothing has used MuJoCo.
    unsafe { auc_sim::physics::route_mujoco_log(cli.verbose > 0) };
    auc_ipc::link::route_iceoryx2_log(cli.verbose > 0);
    // The learner's tensors are small: candle's thread pool costs more than it saves. One
    // thread unless the user says otherwise (RAYON_NUM_THREADS is read when the pool starts).
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: no other thread exists yet to read the environment concurrently.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    match run(cli, &mut std::io::stdout().lock()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("auc: {}", one_line(&format!("{e:#}")));
            let interrupted = e.chain().any(|c| {
                c.downcast_ref::<auc_ipc::node::NodeError>()
                    .is_some_and(|n| n.interrupted)
            });
            // 130: stopped by a signal, as a shell reports a Ctrl-C.
            if interrupted {
                ExitCode::from(130)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Tells glibc's allocator to keep the memory the tensors free for the next ones: by default a
/// block over its (adaptive) threshold is mapped fresh from the kernel and unmapped when freed,
/// and the heap's top is given back — the reward ensemble's and SAC's batches, megabytes each,
/// were then zero-filled page by page at every step (SURF's reward learning spent a third of
/// its time in the kernel). Blocks up to 32 MiB (glibc's largest threshold) now come from the
/// heap, which is not trimmed.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        unsafe extern "C" {
            fn mallopt(param: std::ffi::c_int, value: std::ffi::c_int) -> std::ffi::c_int;
        }
        const M_TRIM_THRESHOLD: std::ffi::c_int = -1;
        const M_MMAP_THRESHOLD: std::ffi::c_int = -3;
        // SAFETY: mallopt only sets the allocator's parameters; no thread exists yet.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 32 << 20);
            mallopt(M_TRIM_THRESHOLD, std::ffi::c_int::MAX);
        }
    }
}

/// A message on one line: the lines of a message that spans several, trimmed and joined.
fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

/// Runs a parsed command, writing its report to `out`.
///
/// # Errors
/// Whatever the command reports, with context naming the file or value at fault.
pub fn run(cli: Cli, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let config = AucConfig::load(cli.config.as_deref())?;
    commands::dispatch(cli.command, &config, cli.verbose > 0, out)
}
