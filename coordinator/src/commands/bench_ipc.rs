//! `auc bench ipc`: the pipeline's hot path, a simulator state out and a controller command
//! back, between two processes — over iceoryx2 shared memory (what the pipeline uses) and over a
//! Unix stream socket (what one would write without it), the same payload sizes, one run.

use std::io::{Read as _, Write as _};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use auc_ipc::link::{COMMAND, Inbox, Link, SIM_STATE, Wakeup, remove_run_leftovers};
use auc_ipc::message::{Command, MAX_ACTION, MAX_PDPS, SimState};
use iceoryx2::prelude::ipc;
use serde::Serialize;

/// Untimed round trips before the timed ones.
const WARM_UP: usize = 200;
/// How long either end waits for the other before giving up.
const PATIENCE: Duration = Duration::from_secs(10);

/// One transport's round-trip times.
#[derive(Debug, Clone, Serialize)]
pub struct RoundTrips {
    /// The transport.
    pub transport: &'static str,
    /// Timed round trips.
    pub round_trips: usize,
    /// Bytes out and back per round trip.
    pub bytes: [usize; 2],
    /// Median (µs).
    pub median_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
}

fn state(step: u32, done: bool) -> anyhow::Result<SimState> {
    let mut state = SimState::new(0, (0, step, 0.0), &[0.25; 48], (&[1.0; 4], &[1.0; 4]))?;
    state.done = u32::from(done);
    Ok(state)
}

fn command(step: u32) -> Command {
    Command {
        run_id: 0,
        episode: 0,
        step,
        action_len: 4,
        pdp_len: 4,
        action: [0.5; MAX_ACTION],
        pdps: [0.5; MAX_PDPS],
    }
}

/// Waits for the next sample on `inbox`: a short spin, then asleep on its event.
fn next<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static>(
    (inbox, wakeup): (&Inbox<ipc::Service, T>, &Wakeup<ipc::Service>),
) -> anyhow::Result<T> {
    let deadline = Instant::now() + PATIENCE;
    loop {
        for _ in 0..64 {
            if let Some(value) = inbox.receive()? {
                return Ok(value);
            }
            std::hint::spin_loop();
        }
        if Instant::now() > deadline {
            bail!("no message within {PATIENCE:?}");
        }
        wakeup.wait(Duration::from_millis(100))?;
    }
}

fn summary(transport: &'static str, bytes: [usize; 2], mut times: Vec<f64>) -> RoundTrips {
    times.sort_by(f64::total_cmp);
    let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
    RoundTrips {
        transport,
        round_trips: times.len(),
        bytes,
        median_us: at(0.5),
        p99_us: at(0.99),
    }
}

/// Runs `auc bench ipc`.
///
/// # Errors
/// A transport failure, or an echo process that does not start or answer.
pub fn run(
    round_trips: usize,
    json: Option<&Path>,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    anyhow::ensure!(round_trips >= 10, "--round-trips must be at least 10");
    let run = format!("bench-ipc-{}", std::process::id());
    let socket = std::env::temp_dir().join(format!("auc-{run}.sock"));
    let _ = std::fs::remove_file(&socket);
    let listener =
        UnixListener::bind(&socket).with_context(|| format!("binding {}", socket.display()))?;
    let sizes = [size_of::<SimState>(), size_of::<Command>()];
    let (shared, mut echo) = {
        let link = Link::<ipc::Service>::join(&run, "bench")?;
        let states = link.outbox(&SIM_STATE)?;
        let inbox = link.inbox(&COMMAND)?;
        let wakeup = link.wakeup(&COMMAND)?;
        let commands = (&inbox, &wakeup);
        let echo = std::process::Command::new(std::env::current_exe()?)
            .args(["bench", "ipc-echo", "--run", &run, "--socket"])
            .arg(&socket)
            .stdin(Stdio::null())
            .spawn()
            .context("starting the echo process")?;

        // Wait until the echo's subscriber is connected, then time.
        let started = Instant::now();
        while states.send(state(u32::MAX, false)?)? == 0 {
            anyhow::ensure!(
                started.elapsed() < PATIENCE,
                "the echo process never subscribed"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = next(commands)?;
        let mut times = Vec::with_capacity(round_trips);
        for k in 0..WARM_UP + round_trips {
            let step = k as u32;
            let t0 = Instant::now();
            states.send(state(step, false)?)?;
            let mut reply = next(commands)?;
            // A handshake state can reach the echo twice (once more from the topic's history).
            while reply.step == u32::MAX {
                reply = next(commands)?;
            }
            let elapsed = t0.elapsed();
            anyhow::ensure!(
                reply.step == step,
                "the echo answered step {} to {step}",
                reply.step
            );
            if k >= WARM_UP {
                times.push(elapsed.as_secs_f64() * 1e6);
            }
        }
        states.send(state(0, true)?)?;
        (summary("iceoryx2 (shared memory)", sizes, times), echo)
    };

    // The same sizes over a Unix stream socket.
    let (mut stream, _) = listener
        .accept()
        .context("accepting the echo's connection")?;
    let mut sent = vec![0u8; sizes[0]];
    let mut back = vec![0u8; sizes[1]];
    let mut times = Vec::with_capacity(round_trips);
    for k in 0..WARM_UP + round_trips {
        sent[..8].copy_from_slice(&(k as u64).to_le_bytes());
        let t0 = Instant::now();
        stream.write_all(&sent)?;
        stream.read_exact(&mut back)?;
        let elapsed = t0.elapsed();
        anyhow::ensure!(back[..8] == sent[..8], "the echo answered another message");
        if k >= WARM_UP {
            times.push(elapsed.as_secs_f64() * 1e6);
        }
    }
    drop(stream);
    let socket_figures = summary("Unix stream socket", sizes, times);
    let status = echo.wait()?;
    let _ = std::fs::remove_file(&socket);
    // SAFETY: the echo process has exited and this process's nodes of the run are dropped.
    unsafe { remove_run_leftovers::<ipc::Service>(&run) }?;
    anyhow::ensure!(status.success(), "the echo process failed: {status}");

    writeln!(
        out,
        "SimState ({} B) → Command ({} B) round trips between two processes (run {run}), \
         {round_trips} timed",
        sizes[0], sizes[1]
    )?;
    writeln!(
        out,
        "{:<26} {:>12} {:>12}",
        "transport", "median µs", "p99 µs"
    )?;
    for r in [&shared, &socket_figures] {
        writeln!(
            out,
            "{:<26} {:>12.1} {:>12.1}",
            r.transport, r.median_us, r.p99_us
        )?;
    }
    writeln!(
        out,
        "iceoryx2 / socket: median {:.2}, p99 {:.2}",
        shared.median_us / socket_figures.median_us,
        shared.p99_us / socket_figures.p99_us
    )?;
    if let Some(path) = json {
        std::fs::write(
            path,
            serde_json::to_string_pretty(&[shared, socket_figures])?,
        )
        .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Runs the echo end: every state back as a command over iceoryx2 until a state says done, then
/// every socket message back until the socket closes.
///
/// # Errors
/// A transport failure or a silent peer.
pub fn echo(run: &str, socket: &Path) -> anyhow::Result<()> {
    {
        let link = Link::<ipc::Service>::join(run, "echo")?;
        let states = (link.inbox(&SIM_STATE)?, link.wakeup(&SIM_STATE)?);
        let states = (&states.0, &states.1);
        let commands = link.outbox(&COMMAND)?;
        loop {
            let s = next(states)?;
            if s.done == 1 {
                break;
            }
            // The first commands may go out before the benchmark's subscriber is connected.
            let deadline = Instant::now() + PATIENCE;
            while commands.send(command(s.step))? == 0 {
                anyhow::ensure!(Instant::now() < deadline, "nobody takes the commands");
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
    let mut stream =
        UnixStream::connect(socket).with_context(|| format!("connecting {}", socket.display()))?;
    let mut incoming = vec![0u8; size_of::<SimState>()];
    let mut reply = vec![0u8; size_of::<Command>()];
    while stream.read_exact(&mut incoming).is_ok() {
        reply[..8].copy_from_slice(&incoming[..8]);
        stream.write_all(&reply)?;
    }
    Ok(())
}

/// One mode's passes in `auc bench pipeline`.
#[derive(Debug, Clone, Serialize)]
pub struct PipelineSpeed {
    /// `run` or `single`.
    pub mode: &'static str,
    /// Control steps per pass.
    pub steps: u64,
    /// Control steps per second, each pass.
    pub steps_per_s: Vec<f64>,
    /// The median of those.
    pub median_steps_per_s: f64,
}

/// Runs `auc bench pipeline`: `auc run` and `auc single` on the same seed and episodes,
/// alternating, each pass timed whole (from the first node's start to the run directory
/// written).
///
/// # Errors
/// A run that fails, or a results file that cannot be read.
pub fn pipeline(
    config: &crate::config::AucConfig,
    (domain, episodes, passes): (&str, u32, usize),
    (json, browser): (Option<&Path>, bool),
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    anyhow::ensure!(passes >= 1, "--passes must be at least 1");
    let scratch = std::env::temp_dir().join(format!("auc-bench-pipeline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    let mut speeds = vec![("run", Vec::new(), 0u64), ("single", Vec::new(), 0u64)];
    if browser {
        speeds.push(("run+browser", Vec::new(), 0u64));
    }
    let mut attached_after = Vec::new();
    for pass in 0..passes {
        for (mode, times, steps) in &mut speeds {
            let dir = scratch.join(format!("{mode}-{pass}"));
            let args = crate::cli::RunArgs {
                domain: domain.into(),
                episodes,
                seed: Some(config.seed),
                out: Some(dir.clone()),
                interactive: false,
                policies: "policies".into(),
                user: "sim".into(),
                pace: None,
            };
            let mut sink = Vec::new();
            let started = Instant::now();
            let watcher = (*mode == "run+browser").then(|| watch_in_browser(dir.clone()));
            if *mode == "single" {
                super::single::run(config, &args, &mut sink)?;
            } else {
                super::run::run(config, &args, &mut sink)?;
            }
            let elapsed = started.elapsed().as_secs_f64();
            if let Some(watcher) = watcher {
                let attached = watcher
                    .join()
                    .map_err(|_| anyhow::anyhow!("the browser's watcher panicked"))??;
                attached_after.push(attached.as_secs_f64() / elapsed);
            }
            let results: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join("results.json"))?)?;
            *steps = results["episodes"]
                .as_array()
                .map_or(0, |e| e.iter().filter_map(|x| x["steps"].as_u64()).sum());
            times.push(*steps as f64 / elapsed);
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    let summary: Vec<PipelineSpeed> = speeds
        .into_iter()
        .map(|(mode, per_pass, steps)| {
            let mut sorted = per_pass.clone();
            sorted.sort_by(f64::total_cmp);
            PipelineSpeed {
                mode,
                steps,
                steps_per_s: per_pass,
                median_steps_per_s: sorted[sorted.len() / 2],
            }
        })
        .collect();
    writeln!(
        out,
        "{domain}, {episodes} episodes per pass, {passes} passes per mode, alternating"
    )?;
    writeln!(out, "{:<8} {:>8} {:>18}", "mode", "steps", "median steps/s")?;
    for s in &summary {
        writeln!(
            out,
            "{:<8} {:>8} {:>18.0}",
            s.mode, s.steps, s.median_steps_per_s
        )?;
    }
    writeln!(
        out,
        "auc run / auc single: {:.2}",
        summary[0].median_steps_per_s / summary[1].median_steps_per_s
    )?;
    if let Some(watched) = summary.get(2) {
        writeln!(
            out,
            "auc run with a browser / auc run: {:.2} (the page connected {} of the way into each pass)",
            watched.median_steps_per_s / summary[0].median_steps_per_s,
            attached_after
                .iter()
                .map(|f| format!("{:.0} %", 100.0 * f))
                .collect::<Vec<_>>()
                .join(", ")
        )?;
    }
    if let Some(path) = json {
        std::fs::write(path, serde_json::to_string_pretty(&summary)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Waits for the run writing to `dir` to register, attaches `auc client --web` to it and a
/// headless Chromium to that page, and keeps both until the run ends. Returns how long after
/// its start the page connected.
fn watch_in_browser(dir: std::path::PathBuf) -> std::thread::JoinHandle<anyhow::Result<Duration>> {
    std::thread::spawn(move || {
        use std::io::BufRead as _;
        let started = Instant::now();
        let patience = Duration::from_secs(120);
        let id = loop {
            // The last two folders name the pass (the registry may hold the path resolved).
            let tail = |p: &Path| {
                p.iter()
                    .rev()
                    .take(2)
                    .map(|c| c.to_owned())
                    .collect::<Vec<_>>()
            };
            if let Some(e) = crate::registry::list()?
                .into_iter()
                .find(|e| tail(&e.dir) == tail(&dir))
            {
                break e.run;
            }
            anyhow::ensure!(started.elapsed() < patience, "the run never registered");
            std::thread::sleep(Duration::from_millis(2));
        };
        let mut web = std::process::Command::new(std::env::current_exe()?)
            .args(["client", "--run", &id, "--web"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()?;
        let mut line = String::new();
        std::io::BufReader::new(web.stdout.take().context("no stdout")?).read_line(&mut line)?;
        let url = line
            .split_whitespace()
            .find(|w| w.starts_with("http://"))
            .with_context(|| format!("no URL in {line:?}"))?
            .to_string();
        let profile =
            std::env::temp_dir().join(format!("auc-bench-chromium-{}", std::process::id()));
        let (chromium, mut command) = crate::web::headless_chromium(&profile);
        let mut browser = command
            .arg(&url)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .with_context(|| format!("starting {chromium}"))?;
        // Connected once the server counts a WebSocket.
        let counts = format!("{url}counts");
        let attached = loop {
            if crate::registry::find(&id).is_err() {
                break started.elapsed();
            }
            if http_get_json(&counts).is_some_and(|c| c["connections"].as_u64() > Some(0)) {
                break started.elapsed();
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let _ = web.wait();
        let _ = browser.kill();
        let _ = browser.wait();
        let _ = std::fs::remove_dir_all(&profile);
        Ok(attached)
    })
}

/// `GET url` on 127.0.0.1 as JSON, if it answers.
fn http_get_json(url: &str) -> Option<serde_json::Value> {
    let (host, path) = url.strip_prefix("http://")?.split_once('/')?;
    let (_, body) = crate::web::http_get(host, &format!("/{path}"), Duration::from_secs(5))?;
    serde_json::from_str(&body).ok()
}
