//! What the end-to-end tests share: running `auc` under a watchdog, so a hang fails its test
//! instead of holding up the suite.

// Each test binary uses a part of this module.
#![allow(dead_code)]

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Settings of a learner that fits in moments (few iterations; its three starts still fitted
/// side by side): for tests about the pipeline — its bytes, counts, faults and clients — not
/// about what the model learns, which `learning.rs` and the learner's own tests check with the
/// defaults. `AUC_TEST_DEFAULT_LEARNER=1` runs those tests with the default learner instead
/// (slower; what they check must hold all the same).
/// The `[learner]` section, so a test may add settings of its own below it.
pub fn quick_learner() -> String {
    if std::env::var_os("AUC_TEST_DEFAULT_LEARNER").is_some() {
        return "[learner]\n".into();
    }
    "[learner]\ninitial_iterations = 150\nupdate_iterations = 20\n".into()
}

/// How long one `auc` run may take before the watchdog kills it: far above what any test's run
/// needs, so that only a hang trips it — a few seconds to a minute or two here, the quick Table
/// 5.1 over all four domains several minutes, and past 900 s once on a machine also running
/// two baseline cells and the other evaluation tests. `AUC_TEST_WATCHDOG_S` sets another limit.
pub fn watchdog_limit() -> Duration {
    let seconds = std::env::var("AUC_TEST_WATCHDOG_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2400);
    Duration::from_secs(seconds)
}

/// Collects a pipe on a thread of its own, so a child that writes much cannot block on it.
fn collect(pipe: Option<impl Read + Send + 'static>) -> std::thread::JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut buffer = Vec::new();
        if let Some(mut pipe) = pipe {
            let _ = pipe.read_to_end(&mut buffer);
        }
        buffer
    })
}

fn kill(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

/// Runs `command` to its end with stdin closed, its output collected; a run still going after
/// `limit` is killed and the test fails naming it.
///
/// # Panics
/// When the command cannot be started or ran past `limit`.
pub fn output_within(mut command: Command, limit: Duration) -> Output {
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{command:?} did not start: {e}"));
    let stdout = collect(child.stdout.take());
    let stderr = collect(child.stderr.take());
    let deadline = Instant::now() + limit;
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Ok(None) => {
                kill(&mut child);
                panic!("watchdog: {command:?} ran past {limit:?} and was killed");
            }
            Err(e) => {
                kill(&mut child);
                panic!("waiting for {command:?}: {e}");
            }
        }
    };
    Output {
        status,
        stdout: stdout.join().unwrap_or_default(),
        stderr: stderr.join().unwrap_or_default(),
    }
}

/// `auc ARGS` run from `dir` (the test's own folder when `None`) under the watchdog.
pub fn auc_in(dir: Option<&std::path::Path>, args: &[&str]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_auc"));
    command.args(args);
    if let Some(dir) = dir {
        command.current_dir(dir);
    }
    output_within(command, watchdog_limit())
}

/// `auc ARGS` under the watchdog.
pub fn auc(args: &[&str]) -> Output {
    auc_in(None, args)
}

/// The standard error of a run, as text.
pub fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// How long one wait for an event may take: well inside the watchdog.
pub fn patience() -> Duration {
    watchdog_limit() / 3
}

/// Polls `done` until it holds, failing the test naming `what` after [`patience`].
pub fn wait_until(what: &str, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + patience();
    while !done() {
        assert!(Instant::now() < deadline, "deadline: {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A scratch folder with its own registry of running pipelines, and a configuration file when
/// the test gives one.
pub struct Scratch(pub PathBuf, pub Option<PathBuf>);

impl Scratch {
    pub fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("auc-client-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("runs")).unwrap();
        Self(dir, None)
    }

    /// The scratch with every `auc` run under the settings `toml`.
    pub fn with_config(mut self, toml: &str) -> Self {
        let file = self.0.join("auc.toml");
        std::fs::write(&file, toml).unwrap();
        self.1 = Some(file);
        self
    }

    pub fn command(&self, args: &[&str]) -> Command {
        let mut command = Command::new(env!("CARGO_BIN_EXE_auc"));
        if let Some(config) = &self.1 {
            command.arg("--config").arg(config);
        }
        command.args(args).env("AUC_RUNS_DIR", self.0.join("runs"));
        command
    }

    pub fn auc(&self, args: &[&str]) -> Output {
        output_within(self.command(args), watchdog_limit())
    }

    /// Starts `auc run ARGS --out <scratch>/run` in the background.
    pub fn start(&self, args: &[&str]) -> (Child, PathBuf) {
        self.start_in("run", args)
    }

    /// Starts `auc run ARGS --out <scratch>/<name>` in the background.
    pub fn start_in(&self, name: &str, args: &[&str]) -> (Child, PathBuf) {
        let out = self.0.join(name);
        let mut all = vec!["run"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--out", out.to_str().unwrap()]);
        let child = self
            .command(&all)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        (child, out)
    }

    /// The id of the running pipeline writing to `dir`, once `auc runs` lists it.
    pub fn run_id(&self, dir: &Path) -> String {
        let dir = std::fs::canonicalize(dir.parent().unwrap())
            .unwrap()
            .join(dir.file_name().unwrap());
        let deadline = Instant::now() + patience();
        loop {
            let runs = self.auc(&["runs"]);
            let text = String::from_utf8_lossy(&runs.stdout).into_owned();
            if let Some(line) = text.lines().find(|l| l.ends_with(dir.to_str().unwrap())) {
                return line.split_whitespace().next().unwrap().to_string();
            }
            assert!(
                Instant::now() < deadline,
                "watchdog: the run never registered"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Waits for `child` to end under the watchdog.
pub fn finish(mut child: Child) -> Output {
    let deadline = Instant::now() + watchdog_limit();
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("watchdog: the run did not end");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Waits for `child` to end under the watchdog, and fails the test with its stderr unless it
/// succeeded.
pub fn finish_ok(child: Child) -> Output {
    let ended = finish(child);
    assert!(
        ended.status.success(),
        "{}",
        String::from_utf8_lossy(&ended.stderr)
    );
    ended
}

pub fn results(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap()
}
