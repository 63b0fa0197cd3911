//! `cargo xtask`: the project's entry points on a fresh clone.
//!
//! mujoco-rs's build script needs `libmujoco.so` before anything that links it is compiled, so
//! the library must be in place before cargo builds the workspace. This small binary, which does
//! not link MuJoCo, fetches it (and the dm_control models) first, then hands over to cargo:
//!
//! * `cargo xtask setup` — fetch and unpack into `.deps/` (idempotent, fast when done).
//! * `cargo xtask auc ARGS..` — setup, then `cargo run --release --bin auc -- ARGS..`.
//! * `cargo xtask test ARGS..` — setup, then `cargo test --workspace ARGS..`.

use std::ffi::OsString;
use std::process::{Command, ExitCode};

use auc_dm_assets::Layout;
use auc_dm_assets::setup::{Fetcher, ensure};

const USAGE: &str = "usage: cargo xtask <setup | auc ARGS.. | test ARGS..>";

fn main() -> ExitCode {
    let mut args = std::env::args_os().skip(1);
    let Some(command) = args.next() else {
        eprintln!("{USAGE}");
        return ExitCode::from(2);
    };
    let rest: Vec<OsString> = args.collect();
    let layout = Layout::from_env();
    let quiet = command != "setup";
    match ensure(&layout, &Fetcher::default()) {
        Ok(report) => {
            for warning in &report.warnings {
                eprintln!("setup: {warning}");
            }
            if !quiet {
                for line in report.lines {
                    println!("{line}");
                }
            }
        }
        Err(e) => {
            eprintln!("setup failed: {e}");
            return ExitCode::FAILURE;
        }
    }
    let cargo_args: Vec<OsString> = match command.to_str() {
        Some("setup") => return ExitCode::SUCCESS,
        Some("auc") => [
            "run",
            "--quiet",
            "--release",
            "--package",
            "auc-coordinator",
            "--bin",
            "auc",
            "--",
        ]
        .iter()
        .map(OsString::from)
        .chain(rest)
        .collect(),
        Some("test") => {
            ensure_chromium();
            ["test", "--workspace"]
                .iter()
                .map(OsString::from)
                .chain(rest)
                .collect()
        }
        _ => {
            eprintln!("unknown command {command:?}; {USAGE}");
            return ExitCode::from(2);
        }
    };
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    // The binaries carry an rpath into `.deps`; LD_LIBRARY_PATH also covers a MuJoCo folder the
    // user named and a target directory moved away from the workspace.
    let mut library_path = OsString::from(&layout.mujoco_lib_dir);
    if let Some(existing) = std::env::var_os("LD_LIBRARY_PATH").filter(|p| !p.is_empty()) {
        library_path.push(":");
        library_path.push(existing);
    }
    let status = Command::new(cargo)
        .args(&cargo_args)
        .env("MUJOCO_DYNAMIC_LINK_DIR", &layout.mujoco_lib_dir)
        .env("AUC_DM_CONTROL_DIR", &layout.dm_control_dir)
        .env("LD_LIBRARY_PATH", library_path)
        .status();
    match status {
        Ok(status) if status.success() => ExitCode::SUCCESS,
        Ok(status) => ExitCode::from(u8::try_from(status.code().unwrap_or(1)).unwrap_or(1)),
        Err(e) => {
            eprintln!("cannot run cargo: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The browser client's tests drive a headless Chromium: Debian's `chromium`, installed with
/// apt where it is missing (as root, or through sudo). `AUC_CHROMIUM` names another browser.
fn ensure_chromium() {
    let found = |name: &str| {
        Command::new(name)
            .arg("--version")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    let wanted = std::env::var("AUC_CHROMIUM").unwrap_or_else(|_| "chromium".into());
    if found(&wanted) || std::env::var_os("AUC_CHROMIUM").is_some() {
        return;
    }
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| o.stdout.starts_with(b"0"));
    let apt = |args: &[&str]| {
        let mut command = if root {
            Command::new("apt-get")
        } else {
            let mut c = Command::new("sudo");
            c.args(["-n", "apt-get"]);
            c
        };
        command
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .status()
            .is_ok_and(|s| s.success())
    };
    eprintln!("setup: installing Debian's chromium for the browser client's tests");
    let install = ["install", "-y", "-q", "--no-install-recommends", "chromium"];
    if !(apt(&install) || (apt(&["update", "-q"]) && apt(&install))) {
        eprintln!(
            "setup: could not install chromium; the browser client's tests (coordinator/tests/\
             web.rs) need it: `apt-get install chromium`, or set AUC_CHROMIUM to a Chromium"
        );
    }
}
