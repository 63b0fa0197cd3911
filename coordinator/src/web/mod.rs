//! `auc client --run ID --web`: the preference client in a browser. A page on `127.0.0.1`
//! draws the live robot in 3D with three.js from the geoms' poses the simulator publishes
//! ([`auc_ipc::message::Poses`]), plots each PDP over the episode (applied, the reference mean
//! ± 2σ, where each reference arrived), and sends partial feedback — increase / keep /
//! decrease on any PDPs, one Send — and pause / resume.
//!
//! Two halves: the bridge (this thread) is the run's iceoryx2 client, as the terminal UI is;
//! the server (a tokio thread, axum) serves the page and a WebSocket per browser. They speak
//! through channels: frames, references and answers go out on a broadcast channel; what a page
//! says comes in on a bounded queue, and the bridge checks it as `--send` does before anything
//! reaches the run.
//!
//! Security: the server listens on 127.0.0.1 unless `--listen` says otherwise; every path is
//! under `/r/<token>/`, a random token per server that every request and every WebSocket
//! message must carry (another user of the machine cannot send feedback into the run); a
//! message that is not what the page sends, or over the size limit, closes its connection and
//! is counted; each browser is a feedback source of its own with the learner's rate limit, and
//! its messages are held to a rate of their own before they reach the bridge.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use auc_ipc::link::{CONTROL, POSES, REFERENCE, REQUEST, SIM_STATE};
use auc_ipc::message::{
    Ack, AckStatus, ControlKind, Direction, Feedback, Poses, Preference, Reference, Request,
    RequestKind, RunDomain, SimState,
};
use auc_ipc::sender::FeedbackSender;
use serde::Serialize;

use crate::commands::client::{short_name, source_id};
use crate::pipeline::RUN_ID;

mod server;

/// The page and its script, served from memory.
const INDEX_HTML: &str = include_str!("page/index.html");
const APP_JS: &str = include_str!("page/app.js");

/// Frames (state and poses) go to the browsers at most this often.
const FRAME_INTERVAL: Duration = Duration::from_millis(33);
/// How often the bridge looks at the run.
const POLL: Duration = Duration::from_millis(5);
/// The largest WebSocket message a page sends (a feedback on eight PDPs is ~200 bytes).
pub const MAX_MESSAGE_BYTES: usize = 4096;
/// Browsers at once.
pub const MAX_CONNECTIONS: usize = 16;
/// A browser's messages: this many at once, then this many per second.
pub const MESSAGE_BURST: f64 = 20.0;
/// See [`MESSAGE_BURST`].
pub const MESSAGE_RATE: f64 = 10.0;
/// Samples of an episode's applied PDPs kept for a browser that joins mid-episode.
const KEPT: usize = 4000;

/// Where to listen.
#[derive(Debug, Clone)]
pub struct Options {
    /// The address (127.0.0.1 unless `--listen`).
    pub listen: std::net::IpAddr,
    /// The port (0: any free one).
    pub port: u16,
}

/// What the server counted: connections, and what it refused.
#[derive(Debug, Default)]
pub struct Counts {
    /// WebSocket connections accepted.
    pub connections: AtomicU64,
    /// Requests and connections refused for a wrong or missing token.
    pub bad_token: AtomicU64,
    /// Connections closed for a message that was not what the page sends (not JSON, an unknown
    /// kind, bad fields, a binary frame, another token).
    pub malformed: AtomicU64,
    /// Connections closed for a message over [`MAX_MESSAGE_BYTES`].
    pub oversized: AtomicU64,
    /// Messages dropped for coming faster than a browser's rate ([`MESSAGE_RATE`]).
    pub flooded: AtomicU64,
    /// Connections refused for [`MAX_CONNECTIONS`] already open.
    pub full: AtomicU64,
    /// Feedback messages passed to the learner.
    pub feedback_sent: AtomicU64,
    /// Feedback refused before it was sent (a moment outside the episode, an unknown PDP).
    pub feedback_refused: AtomicU64,
}

impl Counts {
    /// The counts as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        serde_json::json!({
            "connections": get(&self.connections),
            "bad_token": get(&self.bad_token),
            "malformed": get(&self.malformed),
            "oversized": get(&self.oversized),
            "flooded": get(&self.flooded),
            "full": get(&self.full),
            "feedback_sent": get(&self.feedback_sent),
            "feedback_refused": get(&self.feedback_refused),
        })
    }
}

/// What a page says, once the server has parsed it and held it to its rate.
#[derive(Debug, Clone, PartialEq)]
pub enum Said {
    /// Feedback about a moment `(episode, time)`.
    Feedback {
        /// The browser's source id.
        source: u64,
        /// The moment.
        moment: (u32, f64),
        /// What about which PDP.
        pdps: Vec<(usize, Preference)>,
    },
    /// Pause or resume the run.
    Request {
        /// The browser's source id.
        source: u64,
        /// Which.
        kind: RequestKind,
    },
}

/// What the server and the bridge share.
pub struct Shared {
    /// The token every path and message carries.
    pub token: String,
    /// The run's description and scene, sent first to every browser (`source` added).
    pub hello: serde_json::Value,
    /// three.js's module and core, and its licence.
    pub three: [String; 3],
    /// Frames, references and answers for the browsers.
    pub out: tokio::sync::broadcast::Sender<Arc<str>>,
    /// What the browsers say, for the bridge.
    pub said: std::sync::mpsc::SyncSender<Said>,
    /// What a browser that joins now is sent after the hello.
    pub latest: Mutex<Latest>,
    /// The server's counts.
    pub counts: Counts,
    /// Browsers connected now.
    pub open: AtomicU64,
    /// The next browser's number.
    pub next_browser: AtomicU64,
}

/// The run as it stands, for a browser that joins.
#[derive(Debug, Default)]
pub struct Latest {
    /// The latest reference's message.
    pub reference: Option<Arc<str>>,
    /// The latest frame's message.
    pub frame: Option<Arc<str>>,
    /// Whether the run is paused.
    pub paused: bool,
    /// The episode and its `(time, applied PDPs)` so far.
    pub history: (u32, Vec<(f64, Vec<f64>)>),
}

impl Shared {
    /// Browser `k`'s feedback source id: this process's, times a thousand, plus `k`.
    pub fn source_of(k: u64) -> u64 {
        source_id() * 1000 + k
    }

    /// Whether `source` is one of this server's browsers ([`Self::source_of`]).
    pub fn is_browser(source: u64) -> bool {
        source / 1000 == source_id()
    }
}

/// A random token of 128 bits, as hex.
fn token() -> String {
    let bits: u128 = rand::random();
    format!("{bits:032x}")
}

/// The PDPs as a page shows them.
#[derive(Debug, Serialize)]
struct PdpView {
    symbol: String,
    name: String,
    unit: String,
    low: f64,
    high: f64,
    default: f64,
}

/// `{type: "frame", …}`: a state and the poses of the same step (when the simulator sent them).
fn frame_json(state: &SimState, poses: Option<&Poses>) -> serde_json::Value {
    let (p, q): (Vec<f32>, Vec<f32>) = match poses {
        Some(p) if (p.episode, p.step) == (state.episode, state.step) => (
            p.positions().iter().flatten().copied().collect(),
            p.orientations().iter().flatten().copied().collect(),
        ),
        _ => (Vec::new(), Vec::new()),
    };
    serde_json::json!({
        "type": "frame",
        "episode": state.episode,
        "step": state.step,
        "t": state.time,
        "applied": state.applied_pdps(),
        "measured": state.measured_pdps(),
        "done": state.done == 1,
        "p": p,
        "q": q,
    })
}

fn reference_json(r: &Reference, arrived: f64) -> serde_json::Value {
    let knots = r.knot_len as usize;
    let (mean, var): (Vec<&[f64]>, Vec<&[f64]>) = (0..knots).map(|k| r.knot(k)).unzip();
    serde_json::json!({
        "type": "reference",
        "version": r.version,
        "arrived": arrived,
        "times": r.times(),
        "mean": mean,
        "var": var,
    })
}

fn ack_json(ack: &Ack) -> serde_json::Value {
    let status = match ack.status() {
        Ok(AckStatus::Accepted) => "accepted",
        Ok(AckStatus::RateLimited) => "rate-limited",
        Ok(AckStatus::Duplicate) => "duplicate",
        Ok(AckStatus::EpisodeEnd) => "episode-end",
        _ => "refused",
    };
    serde_json::json!({
        "type": "ack",
        "to": ack.source,
        "sequence": ack.sequence,
        "status": status,
        "items": ack.items,
        "version": ack.reference_version,
    })
}

/// Serves the page for run `run` until the run ends or the process is told to stop.
///
/// # Errors
/// No such run, a scene that cannot be built, an address that cannot be bound, three.js not
/// set up, or a transport failure.
pub fn serve(run: &str, options: &Options, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let entry = crate::registry::find(run)?;
    let config = crate::config::AucConfig::load(Some(&entry.dir.join("config.toml")))?;
    let domain: RunDomain = entry.run_domain.clone();
    let (_, env) = crate::pipeline::make_env(&config, &entry.domain)?;
    let scene = auc_sim::scene::Scene::of(&entry.domain, env.physics());
    drop(env);
    let layout = auc_dm_assets::Layout::from_env();
    layout.check_three()?;
    let three = auc_dm_assets::layout::THREE_FILES.map(|f| {
        let path = layout.three_dir.join(f);
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))
    });
    let [a, b, c] = three;
    let three = [a?, b?, c?];
    let pdps: Vec<PdpView> = domain
        .specs
        .iter()
        .enumerate()
        .map(|(i, s)| PdpView {
            symbol: short_name(&entry.domain, i),
            name: s.name.clone(),
            unit: s.unit.clone(),
            low: s.low,
            high: s.high,
            default: s.default,
        })
        .collect();
    let hello = serde_json::json!({
        "type": "hello",
        "run": run,
        "domain": entry.domain,
        "pdps": pdps,
        "duration": domain.duration,
        "scene": scene,
    });
    let (said_tx, said_rx) = std::sync::mpsc::sync_channel(256);
    let (out_tx, _) = tokio::sync::broadcast::channel(256);
    let shared = Arc::new(Shared {
        token: token(),
        hello,
        three,
        out: out_tx,
        said: said_tx,
        latest: Mutex::new(Latest::default()),
        counts: Counts::default(),
        open: AtomicU64::new(0),
        next_browser: AtomicU64::new(0),
    });
    let listener = std::net::TcpListener::bind((options.listen, options.port))
        .with_context(|| format!("listening on {}:{}", options.listen, options.port))?;
    let address = listener.local_addr()?;
    let url = format!("http://{address}/r/{}/", shared.token);
    // Attach before saying the URL: a page that loads at once finds the bridge there.
    let link = crate::commands::client::attach(run)?;
    let server = server::start(listener, shared.clone())?;
    writeln!(out, "run {run}: the browser client is at {url}")?;
    out.flush()?;
    let outcome = bridge(run, &link, &domain, &shared, &said_rx);
    server.stop();
    eprintln!("auc client --web: {}", shared.counts.to_json());
    outcome
}

/// The bridge's loop: the run's messages out to the browsers, the browsers' words in.
fn bridge(
    run: &str,
    link: &crate::commands::client::Attached,
    domain: &RunDomain,
    shared: &Shared,
    said: &std::sync::mpsc::Receiver<Said>,
) -> anyhow::Result<()> {
    let states = link.inbox(&SIM_STATE)?;
    let poses = link.inbox(&POSES)?;
    let references = link.inbox(&REFERENCE)?;
    let control = link.inbox(&CONTROL)?;
    let requests = link.outbox(&REQUEST)?;
    let mut feedback = FeedbackSender::new(link, RUN_ID, source_id())?;
    let expect = domain.expect(RUN_ID);
    let send = |value: serde_json::Value| {
        // No browser connected is no error.
        let _ = shared.out.send(Arc::from(value.to_string()));
    };
    let _ = auc_ipc::node::stop_signal();
    let (mut state, mut pose, mut fresh) = (None::<SimState>, None::<Poses>, false);
    let mut last_frame = Instant::now() - FRAME_INTERVAL;
    let mut looked = Instant::now();
    let mut version = 0;
    loop {
        if let Some(signal) = auc_ipc::node::stop_signal() {
            eprintln!("auc client --web: {signal}: stopping");
            return Ok(());
        }
        while let Some(s) = states.receive()? {
            if s.validate(&expect).is_err() {
                continue;
            }
            let mut latest = shared
                .latest
                .lock()
                .map_err(|_| anyhow::anyhow!("poisoned"))?;
            let history = &mut latest.history;
            if history.0 != s.episode || s.step == 0 {
                *history = (s.episode, Vec::new());
            }
            if history.1.len() < KEPT {
                history.1.push((s.time, s.applied_pdps().to_vec()));
            }
            state = Some(s);
            fresh = true;
        }
        while let Some(p) = poses.receive()? {
            pose = Some(p);
        }
        while let Some(r) = references.receive()? {
            if r.validate(&expect).is_err() || r.version <= version {
                continue;
            }
            version = r.version;
            let message = reference_json(&r, state.map_or(0.0, |s| s.time));
            let text: Arc<str> = Arc::from(message.to_string());
            if let Ok(mut latest) = shared.latest.lock() {
                latest.reference = Some(text.clone());
            }
            let _ = shared.out.send(text);
        }
        while let Some(c) = control.receive()? {
            let paused = match c.validate(RUN_ID) {
                Ok(ControlKind::Pause) => true,
                Ok(ControlKind::Resume) => false,
                _ => continue,
            };
            if let Ok(mut latest) = shared.latest.lock() {
                latest.paused = paused;
            }
            send(serde_json::json!({"type": "control", "paused": paused}));
        }
        feedback.follow(|a| {
            if Shared::is_browser(a.source) {
                send(ack_json(a));
            }
        })?;
        while let Ok(words) = said.try_recv() {
            match words {
                Said::Feedback {
                    source,
                    moment,
                    pdps,
                } => {
                    let next = feedback.add_source(source);
                    let checked = Feedback::new(RUN_ID, next, moment, &pdps)
                        .map_err(anyhow::Error::from)
                        .and_then(|m| m.validate(&expect).map(|()| m).map_err(Into::into));
                    match checked {
                        Ok(message) => {
                            feedback.send(message)?;
                            shared.counts.feedback_sent.fetch_add(1, Ordering::Relaxed);
                            send(serde_json::json!({
                                "type": "sent", "to": source, "sequence": next.1,
                                "t": moment.1, "episode": moment.0,
                            }));
                        }
                        Err(e) => {
                            shared
                                .counts
                                .feedback_refused
                                .fetch_add(1, Ordering::Relaxed);
                            send(serde_json::json!({
                                "type": "refused", "to": source,
                                "reason": format!("not sent: {e}"),
                            }));
                        }
                    }
                }
                Said::Request { source, kind } => {
                    requests.send(Request::new(RUN_ID, source, kind))?;
                }
            }
        }
        if fresh
            && last_frame.elapsed() >= FRAME_INTERVAL
            && let Some(s) = &state
        {
            let text: Arc<str> = Arc::from(frame_json(s, pose.as_ref()).to_string());
            if let Ok(mut latest) = shared.latest.lock() {
                latest.frame = Some(text.clone());
            }
            let _ = shared.out.send(text);
            last_frame = Instant::now();
            fresh = false;
        }
        if looked.elapsed() > Duration::from_secs(1) {
            looked = Instant::now();
            if crate::registry::find(run).is_err() {
                send(serde_json::json!({"type": "ended"}));
                // The browsers get the word before the server goes.
                std::thread::sleep(Duration::from_millis(200));
                return Ok(());
            }
        }
        std::thread::sleep(POLL);
    }
}

/// A page's message, as it must be (anything else closes the connection).
#[derive(Debug, serde::Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
enum PageMessage {
    /// `{"type": "feedback", "token": …, "episode": 0, "t": 4.2, "pdps": {"0": "+", "2": "-"}}`
    Feedback {
        token: String,
        episode: u32,
        t: f64,
        pdps: BTreeMap<String, String>,
    },
    /// `{"type": "pause", "token": …}`
    Pause { token: String },
    /// `{"type": "resume", "token": …}`
    Resume { token: String },
}

/// A headless Chromium — `AUC_CHROMIUM`, else Debian's `chromium` — with software WebGL, a
/// 1280×720 window and its profile in `profile`, not yet started; and the binary's name (for
/// errors). The benchmark and the tests watch the page through it.
pub fn headless_chromium(profile: &std::path::Path) -> (String, std::process::Command) {
    let binary = std::env::var("AUC_CHROMIUM").unwrap_or_else(|_| "chromium".into());
    let mut command = std::process::Command::new(&binary);
    command
        .args([
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--no-first-run",
            "--window-size=1280,720",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        // Its scratch folders (`org.chromium.Chromium.*`) go with the profile, not into /tmp.
        .env("TMPDIR", profile);
    (binary, command)
}

/// `GET path` from `host` over HTTP/1.1: the status and the body, read to its Content-Length
/// (Chromium's DevTools server keeps the connection open); `None` when nothing answers within
/// `timeout`.
pub fn http_get(host: &str, path: &str, timeout: Duration) -> Option<(u16, String)> {
    use std::io::{BufRead as _, Read as _, Write as _};
    let mut stream = std::net::TcpStream::connect(host).ok()?;
    stream.set_read_timeout(Some(timeout)).ok()?;
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut reader = std::io::BufReader::new(stream);
    let mut status = None;
    let mut length = 0;
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line).ok()? == 0 {
            return None;
        }
        if line == "\r\n" {
            break;
        }
        if status.is_none() {
            status = line.split_whitespace().nth(1).and_then(|s| s.parse().ok());
        } else if let Some((name, value)) = line.split_once(':')
            && name.eq_ignore_ascii_case("content-length")
        {
            length = value.trim().parse().ok()?;
        }
    }
    let mut body = vec![0; length];
    reader.read_exact(&mut body).ok()?;
    Some((status?, String::from_utf8_lossy(&body).into_owned()))
}

/// Whether `given` is `token`, compared in time independent of where they differ.
pub fn same_token(given: &str, token: &str) -> bool {
    given.len() == token.len()
        && given
            .bytes()
            .zip(token.bytes())
            .fold(0u8, |d, (a, b)| d | (a ^ b))
            == 0
}

/// Parses one page message from browser `source`, checking its token.
///
/// # Errors
/// Not JSON, an unknown kind or field, another token, a PDP key that is not an index, a word
/// that is not `+`, `-` or `=`, or nothing said.
pub fn parse_message(text: &str, token: &str, source: u64) -> anyhow::Result<Said> {
    let message: PageMessage = serde_json::from_str(text).context("not a page message")?;
    let given = match &message {
        PageMessage::Feedback { token, .. }
        | PageMessage::Pause { token }
        | PageMessage::Resume { token } => token,
    };
    anyhow::ensure!(same_token(given, token), "another token");
    Ok(match message {
        PageMessage::Pause { .. } => Said::Request {
            source,
            kind: RequestKind::Pause,
        },
        PageMessage::Resume { .. } => Said::Request {
            source,
            kind: RequestKind::Resume,
        },
        PageMessage::Feedback {
            episode, t, pdps, ..
        } => {
            anyhow::ensure!(!pdps.is_empty(), "feedback on no PDP");
            let pdps = pdps
                .iter()
                .map(|(k, v)| {
                    let index: usize = k.parse().with_context(|| format!("PDP {k:?}"))?;
                    let said = match v.as_str() {
                        "+" => Direction::Increase,
                        "-" => Direction::Decrease,
                        "=" => Direction::Keep,
                        other => anyhow::bail!("{other:?}: say +, - or ="),
                    };
                    Ok((index, Preference::Direction(said)))
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            Said::Feedback {
                source,
                moment: (episode, t),
                pdps,
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_page_message_is_parsed_with_its_token_and_anything_else_is_refused() {
        let token = "00ff";
        let said = parse_message(
            r#"{"type":"feedback","token":"00ff","episode":1,"t":4.5,"pdps":{"0":"+","2":"-"}}"#,
            token,
            9,
        )
        .unwrap();
        assert_eq!(
            said,
            Said::Feedback {
                source: 9,
                moment: (1, 4.5),
                pdps: vec![
                    (0, Preference::Direction(Direction::Increase)),
                    (2, Preference::Direction(Direction::Decrease)),
                ],
            }
        );
        assert_eq!(
            parse_message(r#"{"type":"pause","token":"00ff"}"#, token, 9).unwrap(),
            Said::Request {
                source: 9,
                kind: RequestKind::Pause
            }
        );
        for bad in [
            "not json",
            r#"{"type":"pause","token":"00fe"}"#,
            r#"{"type":"pause"}"#,
            r#"{"type":"pause","token":"00ff","extra":1}"#,
            r#"{"type":"quit","token":"00ff"}"#,
            r#"{"type":"feedback","token":"00ff","episode":1,"t":4.5,"pdps":{}}"#,
            r#"{"type":"feedback","token":"00ff","episode":1,"t":4.5,"pdps":{"x":"+"}}"#,
            r#"{"type":"feedback","token":"00ff","episode":1,"t":4.5,"pdps":{"0":"++"}}"#,
            r#"{"type":"feedback","token":"00ff","episode":-1,"t":4.5,"pdps":{"0":"+"}}"#,
        ] {
            assert!(parse_message(bad, token, 9).is_err(), "{bad}");
        }
    }
}
