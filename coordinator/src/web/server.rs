//! The browser client's HTTP and WebSocket server (axum on a tokio thread of its own).

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use axum::Router;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use super::{MAX_CONNECTIONS, MAX_MESSAGE_BYTES, MESSAGE_BURST, MESSAGE_RATE, Shared};

/// The running server: stops when told (or with the process).
pub struct Running {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Running {
    /// Stops the server and waits for its thread.
    pub fn stop(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Serves on `listener` (already bound) in a thread of its own.
///
/// # Errors
/// A runtime that cannot be built.
pub fn start(listener: std::net::TcpListener, shared: Arc<Shared>) -> anyhow::Result<Running> {
    listener.set_nonblocking(true)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::Builder::new()
        .name("web".into())
        .spawn(move || {
            runtime.block_on(async move {
                let listener = match tokio::net::TcpListener::from_std(listener) {
                    Ok(l) => l,
                    Err(e) => {
                        eprintln!("auc client --web: {e}");
                        return;
                    }
                };
                let app = Router::new()
                    .route("/r/{token}/", get(page))
                    .route("/favicon.ico", get(|| async { StatusCode::NO_CONTENT }))
                    .route("/r/{token}/ws", get(socket))
                    .route("/r/{token}/{file}", get(file))
                    .fallback(refused)
                    .with_state(shared);
                let served = axum::serve(listener, app).with_graceful_shutdown(async {
                    let _ = stopped.await;
                });
                if let Err(e) = served.await {
                    eprintln!("auc client --web: {e}");
                }
            });
        })?;
    Ok(Running {
        stop: Some(stop),
        thread: Some(thread),
    })
}

fn good_token(shared: &Shared, token: &str) -> bool {
    let ok = super::same_token(token, &shared.token);
    if !ok {
        shared.counts.bad_token.fetch_add(1, Ordering::Relaxed);
    }
    ok
}

fn forbidden() -> Response {
    (
        StatusCode::FORBIDDEN,
        "wrong token: use the URL `auc client --web` printed\n",
    )
        .into_response()
}

async fn refused(State(shared): State<Arc<Shared>>) -> Response {
    shared.counts.bad_token.fetch_add(1, Ordering::Relaxed);
    forbidden()
}

async fn page(State(shared): State<Arc<Shared>>, Path(token): Path<String>) -> Response {
    if !good_token(&shared, &token) {
        return forbidden();
    }
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        super::INDEX_HTML,
    )
        .into_response()
}

async fn socket(
    State(shared): State<Arc<Shared>>,
    Path(token): Path<String>,
    ws: WebSocketUpgrade,
) -> Response {
    if !good_token(&shared, &token) {
        return forbidden();
    }
    if shared.open.load(Ordering::Relaxed) >= MAX_CONNECTIONS as u64 {
        shared.counts.full.fetch_add(1, Ordering::Relaxed);
        return (StatusCode::SERVICE_UNAVAILABLE, "too many browsers\n").into_response();
    }
    ws.max_message_size(MAX_MESSAGE_BYTES)
        .max_frame_size(MAX_MESSAGE_BYTES)
        .on_upgrade(move |socket| browser(socket, shared))
        .into_response()
}

async fn file(
    State(shared): State<Arc<Shared>>,
    Path((token, file)): Path<(String, String)>,
) -> Response {
    if !good_token(&shared, &token) {
        return forbidden();
    }
    let javascript = "text/javascript; charset=utf-8";
    let body: String = match file.as_str() {
        "app.js" => super::APP_JS.into(),
        "three.module.js" => shared.three[0].clone(),
        "three.core.js" => shared.three[1].clone(),
        "LICENSE-three.txt" => shared.three[2].clone(),
        "counts" => shared.counts.to_json().to_string(),
        _ => return (StatusCode::NOT_FOUND, "no such file\n").into_response(),
    };
    let kind = match file.as_str() {
        "counts" => "application/json",
        "LICENSE-three.txt" => "text/plain; charset=utf-8",
        _ => javascript,
    };
    ([(header::CONTENT_TYPE, kind)], body).into_response()
}

/// A token bucket: [`MESSAGE_BURST`] messages at once, then [`MESSAGE_RATE`] a second.
struct Bucket {
    level: f64,
    at: Instant,
}

impl Bucket {
    fn take(&mut self) -> bool {
        let now = Instant::now();
        self.level = (self.level + MESSAGE_RATE * (now - self.at).as_secs_f64()).min(MESSAGE_BURST);
        self.at = now;
        if self.level >= 1.0 {
            self.level -= 1.0;
            true
        } else {
            false
        }
    }
}

/// Closes `socket` with a policy-violation code and `reason`.
async fn close(mut socket: WebSocket, reason: &str) {
    let _ = socket
        .send(Message::Close(Some(CloseFrame {
            code: 1008,
            reason: reason.into(),
        })))
        .await;
}

/// One browser's connection: the hello and the run as it stands, then the bridge's messages
/// out and the page's in.
async fn browser(mut socket: WebSocket, shared: Arc<Shared>) {
    shared.counts.connections.fetch_add(1, Ordering::Relaxed);
    let _open = Open::new(&shared);
    let k = shared.next_browser.fetch_add(1, Ordering::Relaxed);
    let source = Shared::source_of(k);
    let mut outgoing = shared.out.subscribe();
    let mut hello = shared.hello.clone();
    hello["source"] = source.into();
    let mut first = vec![hello.to_string()];
    if let Ok(latest) = shared.latest.lock() {
        first.push(
            serde_json::json!({"type": "history", "episode": latest.history.0, "rows": latest.history.1})
                .to_string(),
        );
        first.extend(latest.reference.iter().map(|r| r.to_string()));
        first.extend(latest.frame.iter().map(|f| f.to_string()));
        first.push(serde_json::json!({"type": "control", "paused": latest.paused}).to_string());
    }
    let mut ok = true;
    for text in first {
        ok &= socket.send(Message::Text(text.into())).await.is_ok();
    }
    let mut bucket = Bucket {
        level: MESSAGE_BURST,
        at: Instant::now(),
    };
    let mut told = Instant::now() - std::time::Duration::from_secs(1);
    while ok {
        tokio::select! {
            message = outgoing.recv() => match message {
                Ok(text) => {
                    // Answers go to the browser they answer.
                    if let Some(to) = addressed(&text)
                        && to != source
                    {
                        continue;
                    }
                    ok = socket.send(Message::Text(text.to_string().into())).await.is_ok();
                }
                // A browser that fell behind skips frames; the next is newer.
                Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
            },
            incoming = socket.recv() => match incoming {
                Some(Ok(Message::Text(text))) => {
                    if !bucket.take() {
                        shared.counts.flooded.fetch_add(1, Ordering::Relaxed);
                        if told.elapsed().as_secs_f64() >= 1.0 {
                            told = Instant::now();
                            let refusal = serde_json::json!({
                                "type": "refused", "to": source,
                                "reason": format!("over this browser's rate ({MESSAGE_RATE} messages a second): dropped"),
                            });
                            ok = socket.send(Message::Text(refusal.to_string().into())).await.is_ok();
                        }
                        continue;
                    }
                    match super::parse_message(&text, &shared.token, source) {
                        Ok(said) => {
                            if shared.said.try_send(said).is_err() {
                                shared.counts.flooded.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                        Err(e) => {
                            shared.counts.malformed.fetch_add(1, Ordering::Relaxed);
                            close(socket, &format!("{e:#}")).await;
                            return;
                        }
                    }
                }
                Some(Ok(Message::Binary(_))) => {
                    shared.counts.malformed.fetch_add(1, Ordering::Relaxed);
                    close(socket, "the page sends text").await;
                    return;
                }
                Some(Ok(Message::Close(_))) | None => break,
                Some(Ok(_)) => {}
                Some(Err(e)) => {
                    let text = e.to_string();
                    if text.contains("too long") || text.contains("Space limit") {
                        shared.counts.oversized.fetch_add(1, Ordering::Relaxed);
                    } else if !(text.contains("without closing handshake")
                        || text.contains("reset")
                        || text.contains("closed"))
                    {
                        // A browser that went away (a closed tab) is no fault; a frame that
                        // breaks the protocol is.
                        shared.counts.malformed.fetch_add(1, Ordering::Relaxed);
                    }
                    break;
                }
            },
        }
    }
}

/// One open connection, counted in [`Shared::open`] while it lives.
struct Open(Arc<Shared>);

impl Open {
    fn new(shared: &Arc<Shared>) -> Self {
        shared.open.fetch_add(1, Ordering::Relaxed);
        Self(shared.clone())
    }
}

impl Drop for Open {
    fn drop(&mut self) {
        self.0.open.fetch_sub(1, Ordering::Relaxed);
    }
}

/// The browser a message is addressed to (`"to"`), if it is.
fn addressed(text: &str) -> Option<u64> {
    // Only answers carry "to"; frames are the most frequent and are not parsed.
    if !text.contains("\"to\"") {
        return None;
    }
    serde_json::from_str::<serde_json::Value>(text)
        .ok()?
        .get("to")?
        .as_u64()
}
