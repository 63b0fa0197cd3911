//! The browser client (`auc client --web`) driven in a real headless Chromium through its
//! DevTools protocol: the page loads for a running swarm run and a walker run, its 3D view
//! changes while the robot moves, clicking increase on one PDP and Send puts exactly that item
//! in the run's feedback log and the next reference moves that PDP up; a wrong token is
//! refused; a browser that floods or sends malformed frames is refused, counted, and the run
//! goes on. Every wait is for an event under its own deadline.
//!
//! Chromium is Debian's `chromium` (`.ci/run` installs it); `AUC_CHROMIUM` names another.
//! `AUC_SCREENSHOTS=DIR` saves the page of each run as `DIR/web-<domain>.png` (the README's).

#![allow(clippy::unwrap_used)]

mod common;

use std::io::BufRead as _;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use common::{Scratch, finish_ok, patience, quick_learner, results, wait_until};
use serde_json::{Value, json};

/// `auc client --run ID --web`, and the URL it printed.
struct Web {
    child: Child,
    url: String,
}

impl Web {
    fn start(scratch: &Scratch, id: &str) -> Self {
        let mut child = scratch
            .command(&["client", "--run", id, "--web"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines() {
                let _ = tx.send(line.unwrap_or_default());
            }
        });
        let line = rx
            .recv_timeout(patience())
            .expect("deadline: the web client's URL");
        let url = line
            .split_whitespace()
            .find(|w| w.starts_with("http://"))
            .unwrap_or_else(|| panic!("no URL in {line:?}"))
            .to_string();
        Self { child, url }
    }

    /// `host:port`.
    fn host(&self) -> &str {
        self.url.split('/').nth(2).unwrap()
    }

    fn counts(&self) -> Value {
        let (status, body) = http_get(self.host(), &format!("{}counts", path_of(&self.url)));
        assert_eq!(status, 200, "{body}");
        serde_json::from_str(&body).unwrap()
    }
}

impl Drop for Web {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn path_of(url: &str) -> String {
    format!("/{}", url.splitn(4, '/').nth(3).unwrap())
}

/// An HTTP/1.1 GET: status and body (status 0 where nothing answered).
fn http_get(host: &str, path: &str) -> (u16, String) {
    auc_coordinator::web::http_get(host, path, patience()).unwrap_or((0, String::new()))
}

/// A headless Chromium and a DevTools session on its page.
struct Chromium {
    child: Child,
    profile: PathBuf,
    session: tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>,
    id: u64,
}

impl Chromium {
    fn launch(name: &str) -> Self {
        let profile =
            std::env::temp_dir().join(format!("auc-chromium-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&profile);
        std::fs::create_dir_all(&profile).unwrap();
        let (binary, mut command) = auc_coordinator::web::headless_chromium(&profile);
        let child = command
            .arg("--remote-debugging-port=0")
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| {
                panic!(
                    "cannot start {binary} ({e}): install Debian's chromium (.ci/run does) or set \
                     AUC_CHROMIUM"
                )
            });
        let active = profile.join("DevToolsActivePort");
        let mut port = String::new();
        wait_until("Chromium's DevTools port", || {
            port = std::fs::read_to_string(&active)
                .ok()
                .and_then(|t| t.lines().next().map(str::to_string))
                .unwrap_or_default();
            !port.is_empty()
        });
        let host = format!("127.0.0.1:{port}");
        let mut page = None;
        wait_until("Chromium's page", || {
            let (_, body) = http_get(&host, "/json/list");
            page = serde_json::from_str::<Value>(&body).ok().and_then(|list| {
                list.as_array()?
                    .iter()
                    .find(|t| t["type"] == "page")?
                    .get("webSocketDebuggerUrl")?
                    .as_str()
                    .map(str::to_string)
            });
            page.is_some()
        });
        let (session, _) = tungstenite::connect(page.unwrap()).unwrap();
        Self {
            child,
            profile,
            session,
            id: 0,
        }
    }

    fn call(&mut self, method: &str, params: Value) -> Value {
        self.id += 1;
        let id = self.id;
        let message = json!({"id": id, "method": method, "params": params}).to_string();
        self.session
            .send(tungstenite::Message::text(message))
            .unwrap();
        loop {
            let reply = self.session.read().unwrap();
            let Ok(text) = reply.to_text() else { continue };
            let value: Value = serde_json::from_str(text).unwrap();
            if value["id"] == id {
                assert!(value.get("error").is_none(), "{method}: {value}");
                return value["result"].clone();
            }
        }
    }

    fn eval(&mut self, expression: &str) -> Value {
        let result = self.call(
            "Runtime.evaluate",
            json!({"expression": expression, "returnByValue": true, "awaitPromise": true}),
        );
        assert!(
            result.get("exceptionDetails").is_none(),
            "{expression}: {result}"
        );
        result["result"]["value"].clone()
    }

    fn wait(&mut self, what: &str, expression: &str) {
        let deadline = Instant::now() + patience();
        while self.eval(expression) != json!(true) {
            assert!(Instant::now() < deadline, "deadline: {what}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn open(&mut self, url: &str) {
        self.call("Page.navigate", json!({ "url": url }));
    }

    fn screenshot(&mut self, path: &Path) {
        use base64::Engine as _;
        let shot = self.call("Page.captureScreenshot", json!({"format": "png"}));
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(shot["data"].as_str().unwrap())
            .unwrap();
        std::fs::write(path, bytes).unwrap();
    }
}

impl Drop for Chromium {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.profile);
    }
}

fn policies() -> &'static str {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../policies")
}

/// A run of `domain` watched in Chromium: the page loads, its 3D view changes as the robot
/// moves, and increase on PDP 0 then Send is taken in as exactly that item and moves the next
/// reference's PDP 0 up.
fn watched(domain: &str) {
    let scratch = Scratch::new(&format!("web-{domain}")).with_config(&quick_learner());
    let (run, dir) = scratch.start(&[
        "--domain",
        domain,
        "--policies",
        policies(),
        "--user",
        "none",
        "--episodes",
        "2",
        "--pace",
        "1",
    ]);
    let id = scratch.run_id(&dir);
    let web = Web::start(&scratch, &id);
    let mut chromium = Chromium::launch(domain);
    chromium.open(&web.url);
    chromium.wait(
        "the page's first frame and reference",
        "!!(window.auc && auc.ready && auc.frames > 2 && auc.references.length > 0 && auc.rendered > 2)",
    );
    // The 3D view is not blank, and it changes while the robot moves.
    let first = chromium.eval("auc.pixels()");
    let step = chromium.eval("auc.step").as_u64().unwrap();
    chromium.wait(
        "the robot twenty steps on",
        &format!("auc.step > {} && auc.rendered > 2", step + 20),
    );
    let rendered = chromium.eval("auc.rendered").as_u64().unwrap();
    chromium.wait("a frame drawn since", &format!("auc.rendered > {rendered}"));
    let second = chromium.eval("auc.pixels()");
    assert_ne!(first, second, "{domain}: the 3D view did not change");
    let blank = chromium.eval(
        "(() => { const c = document.createElement('canvas'); c.width = 8; c.height = 8; \
         return c.toDataURL() === document.querySelector('#view canvas').toDataURL(); })()",
    );
    assert_eq!(blank, json!(false));
    // Paused from the page (so the episode cannot end while the learner answers, however
    // slow the machine), increase on PDP 0, then Send: taken in, exactly that item in the log,
    // and the reference that takes it in is higher there.
    chromium.eval("document.getElementById('pause').click(); true");
    chromium.wait("the run paused", "auc.paused === true");
    chromium.eval(
        "document.getElementById('inc-0').click(); document.getElementById('send').click(); true",
    );
    chromium.wait(
        "the learner's answer",
        "auc.sent.length === 1 && auc.sent[0].status !== null",
    );
    assert_eq!(chromium.eval("auc.sent[0].status"), json!("accepted"));
    if let Some(shots) = std::env::var_os("AUC_SCREENSHOTS") {
        chromium.screenshot(&Path::new(&shots).join(format!("web-{domain}.png")));
    }
    chromium.wait(
        "the reference that takes it in",
        "auc.sent[0].after !== null",
    );
    let sent = chromium.eval("auc.sent[0]");
    let (before, after) = (
        sent["before"]["0"].as_f64().unwrap(),
        sent["after"]["0"].as_f64().unwrap(),
    );
    assert!(after > before, "{domain}: + moved PDP 0 {before} → {after}");
    chromium.eval("document.getElementById('pause').click(); true");
    chromium.wait("the run resumed", "auc.paused === false");
    let log = std::fs::read_to_string(dir.join("feedback.jsonl")).unwrap();
    let lines: Vec<Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 1, "{log}");
    let item = &lines[0];
    let t = sent["t"].as_f64().unwrap();
    assert!(
        log.contains("Increase") || log.contains("increase"),
        "{log}"
    );
    assert!(
        item.to_string().contains(&format!("{t}")),
        "the item is about the moment sent ({t}): {log}"
    );
    drop(chromium);
    finish_ok(run);
    let r = results(&dir);
    assert_eq!(r["feedback_total"], 1, "{r}");
    drop(web);
}

#[test]
fn the_swarm_is_watched_in_a_browser_and_a_click_is_taken_in_as_said() {
    watched("drone-swarm");
}

#[test]
fn the_walker_is_watched_in_a_browser_and_a_click_is_taken_in_as_said() {
    watched("walker-walk");
}

#[test]
fn a_wrong_token_a_flood_and_malformed_frames_are_refused_and_counted_and_the_run_goes_on() {
    let scratch = Scratch::new("web-flood").with_config(&quick_learner());
    let (run, dir) = scratch.start(&["--user", "none", "--episodes", "1", "--pace", "4"]);
    let id = scratch.run_id(&dir);
    let web = Web::start(&scratch, &id);
    let path = path_of(&web.url);
    let token = path.split('/').nth(2).unwrap().to_string();
    let wrong = path.replace(&token, &"0".repeat(token.len()));
    // A wrong token is refused, for the page and for its WebSocket.
    assert_eq!(http_get(web.host(), &wrong).0, 403);
    assert_eq!(http_get(web.host(), "/").0, 403);
    let refused = tungstenite::connect(format!("ws://{}{wrong}ws", web.host()));
    assert!(
        refused.is_err(),
        "a WebSocket with a wrong token was accepted"
    );
    assert_eq!(web.counts()["bad_token"], 3, "{}", web.counts());
    let socket_url = format!("ws://{}{path}ws", web.host());
    let connect = || {
        let (mut socket, _) = tungstenite::connect(&socket_url).unwrap();
        let hello: Value = serde_json::from_str(socket.read().unwrap().to_text().unwrap()).unwrap();
        assert_eq!(hello["type"], "hello");
        socket
    };
    /// Reads until the server closes the connection; its close code.
    fn closed_with<S: std::io::Read + std::io::Write>(
        socket: &mut tungstenite::WebSocket<S>,
    ) -> u16 {
        loop {
            match socket.read() {
                Ok(tungstenite::Message::Close(Some(frame))) => return frame.code.into(),
                Ok(_) => {}
                Err(_) => return 0,
            }
        }
    }
    // Malformed: not JSON; another token; a binary frame; an oversized message. Each closes
    // its connection and is counted.
    for bad in [
        tungstenite::Message::text("not json"),
        tungstenite::Message::text(json!({"type": "pause", "token": "0"}).to_string()),
        tungstenite::Message::binary(vec![1, 2, 3]),
    ] {
        let mut socket = connect();
        socket.send(bad).unwrap();
        assert_eq!(closed_with(&mut socket), 1008);
    }
    let mut socket = connect();
    let _ = socket.send(tungstenite::Message::text("x".repeat(64 * 1024)));
    let _ = closed_with(&mut socket);
    // Two browsers at once: each a feedback source of its own, each hearing its own answer.
    let mut a = connect();
    let mut b = connect();
    let said = |t: f64| {
        tungstenite::Message::text(
            json!({"type": "feedback", "token": token, "episode": 0, "t": t, "pdps": {"1": "-"}})
                .to_string(),
        )
    };
    a.send(said(3.0)).unwrap();
    b.send(said(3.5)).unwrap();
    let answer = |socket: &mut tungstenite::WebSocket<_>| -> Value {
        let deadline = Instant::now() + patience();
        loop {
            assert!(Instant::now() < deadline, "deadline: an answer");
            let message = socket.read().unwrap();
            let Ok(text) = message.to_text() else {
                continue;
            };
            let value: Value = serde_json::from_str(text).unwrap();
            if value["type"] == "ack" {
                return value;
            }
        }
    };
    let (to_a, to_b) = (answer(&mut a), answer(&mut b));
    assert_eq!(
        (&to_a["status"], &to_b["status"]),
        (&json!("accepted"), &json!("accepted"))
    );
    assert_ne!(to_a["to"], to_b["to"], "one source per browser");
    assert_eq!(
        (&to_a["sequence"], &to_b["sequence"]),
        (&json!(0), &json!(0))
    );
    // Gone without a closing handshake (a tab closed): not a fault, not counted.
    drop((a, b));
    // A flood of feedback on one connection: held to the browser's rate; what passes meets the
    // learner's rate limit (one item of a source's burst).
    let mut flood = connect();
    let item =
        json!({"type": "feedback", "token": token, "episode": 0, "t": 5.0, "pdps": {"0": "+"}})
            .to_string();
    for _ in 0..2000 {
        flood
            .send(tungstenite::Message::text(item.clone()))
            .unwrap();
    }
    // Every message is accounted for: passed to the learner or dropped as over the rate.
    let accounted = |c: &Value| {
        c["flooded"].as_u64().unwrap()
            + c["feedback_sent"].as_u64().unwrap()
            + c["feedback_refused"].as_u64().unwrap()
    };
    wait_until("the flood accounted for", || {
        accounted(&web.counts()) == 2002
    });
    let counts = web.counts();
    assert_eq!(counts["malformed"], 3, "{counts}");
    assert_eq!(counts["oversized"], 1, "{counts}");
    assert_eq!(counts["feedback_refused"], 0, "{counts}");
    assert!(counts["flooded"].as_u64().unwrap() > 0, "{counts}");
    assert!(counts["feedback_sent"].as_u64().unwrap() >= 1, "{counts}");
    finish_ok(run);
    drop(flood);
    drop(web);
    let r = results(&dir);
    // The episode ran to its end; the two browsers' items and one of the flood's were taken
    // in, each from a source of its own.
    assert!(r["episodes"][0]["steps"].as_u64().unwrap() > 300, "{r}");
    assert_eq!(r["feedback_total"], 3, "{r}");
    let sources = r["feedback_by_source"].as_object().unwrap();
    assert_eq!(sources.len(), 3, "{r}");
    assert!(sources.values().all(|n| n == 1), "{r}");
    assert_eq!(r["refused"]["malformed"], 0, "{r}");
}
