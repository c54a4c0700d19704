//! The web server of `fleet serve`: the pages (embedded in the binary), each seat's WebSocket
//! and the dashboard's, behind random tokens.

use std::collections::HashMap;
use std::sync::Arc;

use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use fleet_framework::PersonAnswer;
use serde::Deserialize;
use tokio::sync::mpsc;

use super::hub::{Hub, ToSeat};

/// The largest message a page may send, bytes.
pub const MAX_MESSAGE: usize = 4096;

const SEAT_PAGE: &str = include_str!("pages/seat.html");
const DASHBOARD_PAGE: &str = include_str!("pages/dashboard.html");
const INDEX_PAGE: &str = include_str!("pages/index.html");

/// The tokens of the seats and of the dashboard.
#[derive(Clone, Debug)]
pub struct Tokens {
    /// One per seat.
    pub seats: Vec<String>,
    /// The dashboard's.
    pub dashboard: String,
}

impl Tokens {
    /// Fresh random tokens (128 bits each, from the operating system).
    pub fn random(seats: usize) -> std::io::Result<Self> {
        Ok(Self {
            seats: (0..seats).map(|_| random_token()).collect::<Result<_, _>>()?,
            dashboard: random_token()?,
        })
    }
}

/// A fresh random token: 128 bits from the operating system, in hex.
pub(crate) fn random_token() -> std::io::Result<String> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes).map_err(|e| std::io::Error::other(e.to_string()))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// A server on its own thread (a tokio current-thread runtime), while the simulation keeps the
/// calling one; it stops, gracefully, with [`Server::stop`].
pub(crate) struct Server {
    /// Where it listens.
    pub address: std::net::SocketAddr,
    stop: tokio::sync::oneshot::Sender<()>,
    thread: std::thread::JoinHandle<()>,
}

impl Server {
    /// Binds `bind` and serves `router` there.
    pub(crate) fn start(bind: std::net::SocketAddr, router: Router) -> std::io::Result<Self> {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        let listener = runtime.block_on(tokio::net::TcpListener::bind(bind))?;
        let address = listener.local_addr()?;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            runtime.block_on(async move {
                // No Nagle delay: a page's small messages (an action, `done`) go out at once, not
                // after the peer's delayed acknowledgement (40 ms here; BENCHMARKS.md).
                let listener =
                    axum::serve::ListenerExt::tap_io(listener, |stream: &mut tokio::net::TcpStream| {
                        let _ = stream.set_nodelay(true);
                    });
                let _ = axum::serve(listener, router)
                    .with_graceful_shutdown(async move {
                        let _ = stopped.await;
                    })
                    .await;
            });
        });
        Ok(Self { address, stop, thread })
    }

    /// Stops the server and waits for its thread.
    pub(crate) fn stop(self) {
        let _ = self.stop.send(());
        let _ = self.thread.join();
    }
}

/// What a page's socket received, sorted: text to read, nothing to do, or the end of the
/// connection (with the error to tell the page first, if any).
pub(crate) enum Incoming {
    /// A text message.
    Text(axum::extract::ws::Utf8Bytes),
    /// A ping or pong.
    Nothing,
    /// The page closed, or must be closed after `Some(error)` is sent to it.
    End(Option<String>),
}

/// Sorts what `socket.recv()` gave: binary messages and protocol errors (too long, not a
/// WebSocket frame) end the connection with an error; the fleet goes on.
pub(crate) fn incoming(received: Option<Result<Message, axum::Error>>) -> Incoming {
    match received {
        Some(Ok(Message::Text(text))) => Incoming::Text(text),
        Some(Ok(Message::Ping(_) | Message::Pong(_))) => Incoming::Nothing,
        Some(Ok(Message::Close(_))) | None => Incoming::End(None),
        Some(Ok(Message::Binary(_))) => Incoming::End(Some("messages are JSON text".into())),
        Some(Err(e)) => Incoming::End(Some(e.to_string())),
    }
}

/// Compares two tokens in time that does not depend on where they differ.
pub(crate) fn same_token(given: &str, expected: &str) -> bool {
    let (a, b) = (given.as_bytes(), expected.as_bytes());
    let mut diff = u8::from(a.len() != b.len());
    for (i, &x) in b.iter().enumerate() {
        diff |= x ^ a.get(i).copied().unwrap_or(0);
    }
    diff == 0
}

#[derive(Clone)]
struct AppState {
    hub: Arc<Hub>,
    tokens: Arc<Tokens>,
}

/// The router of the pages and sockets.
pub fn router(hub: Arc<Hub>, tokens: Tokens) -> Router {
    let state = AppState { hub, tokens: Arc::new(tokens) };
    Router::new()
        .route("/", get(|| async { html(INDEX_PAGE) }))
        .route("/seat/{seat}", get(seat_page))
        .route("/dashboard", get(dashboard_page))
        .route("/ws/seat/{seat}", get(seat_socket))
        .route("/ws/dashboard", get(dashboard_socket))
        .with_state(state)
}

pub(crate) fn token_of(query: &HashMap<String, String>) -> &str {
    query.get("token").map_or("", String::as_str)
}

pub(crate) fn refused(status: StatusCode, message: &str) -> Response {
    (status, message.to_owned()).into_response()
}

pub(crate) fn html(page: &'static str) -> Response {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], page).into_response()
}

fn seat_allowed(state: &AppState, seat: usize, query: &HashMap<String, String>) -> Result<(), Response> {
    match state.tokens.seats.get(seat) {
        None => Err(refused(StatusCode::NOT_FOUND, "no such seat")),
        Some(expected) if same_token(token_of(query), expected) => Ok(()),
        Some(_) => Err(refused(StatusCode::UNAUTHORIZED, "a wrong or missing token")),
    }
}

async fn seat_page(
    State(state): State<AppState>,
    Path(seat): Path<usize>,
    Query(query): Query<HashMap<String, String>>,
) -> Response {
    match seat_allowed(&state, seat, &query) {
        Ok(()) => html(SEAT_PAGE),
        Err(response) => response,
    }
}

async fn dashboard_page(
    State(state): State<AppState>,
    Query(query): Query<HashMap<String, String>>,
) -> Response {
    match same_token(token_of(&query), &state.tokens.dashboard) {
        true => html(DASHBOARD_PAGE),
        false => refused(StatusCode::UNAUTHORIZED, "a wrong or missing token"),
    }
}

/// What a seat's page sends.
#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum FromSeat {
    /// The action for `robot` at step `t`.
    Action { t: u64, robot: usize, action: Vec<f32> },
    /// The hard reset of `robot` may start (step `t`).
    ConfirmReset { t: u64, robot: usize },
}

async fn seat_socket(
    State(state): State<AppState>,
    Path(seat): Path<usize>,
    Query(query): Query<HashMap<String, String>>,
    ws: WebSocketUpgrade,
) -> Response {
    if let Err(response) = seat_allowed(&state, seat, &query) {
        return response;
    }
    // One page per seat: a second connection is refused while the first is open.
    let (tx, rx) = mpsc::unbounded_channel();
    {
        let Ok(mut seats) = state.hub.seats.lock() else {
            return refused(StatusCode::SERVICE_UNAVAILABLE, "the fleet stopped");
        };
        if seats[seat].outbox.is_some() {
            return refused(StatusCode::CONFLICT, "this seat is taken: another page is connected to it");
        }
        if let Some(hello) = state.hub.hello(seat) {
            let _ = tx.send(hello);
        }
        seats[seat].outbox = Some(tx);
    }
    let hub = state.hub.clone();
    ws.max_message_size(MAX_MESSAGE).on_upgrade(move |socket| async move {
        let _open = OpenPage::new(&hub);
        run_seat(socket, seat, hub.clone(), rx).await;
        hub.set_outbox(seat, None);
    })
}

async fn run_seat(
    mut socket: WebSocket,
    seat: usize,
    hub: Arc<Hub>,
    mut rx: mpsc::UnboundedReceiver<ToSeat>,
) {
    let send = |message: &ToSeat| {
        Message::Text(serde_json::to_string(message).expect("invariant: messages serialize").into())
    };
    // The fleet's view (the queue, the seats' figures), as often as it changes: ten a second at most.
    let mut view = hub.view.subscribe();
    loop {
        tokio::select! {
            changed = view.changed() => {
                if changed.is_err() {
                    return;
                }
                let text = view.borrow_and_update().clone();
                let ended = Hub::is_ended(&text);
                if socket.send(Message::Text(text.into())).await.is_err() || ended {
                    let _ = socket.send(Message::Close(None)).await;
                    return;
                }
            }
            outgoing = rx.recv() => {
                let Some(message) = outgoing else { return };
                if socket.send(send(&message)).await.is_err() {
                    return;
                }
            }
            incoming = socket.recv() => {
                let text = match self::incoming(incoming) {
                    Incoming::Text(text) => text,
                    Incoming::Nothing => continue,
                    Incoming::End(error) => {
                        if let Some(message) = error {
                            let _ = socket.send(send(&ToSeat::Error { message })).await;
                        }
                        return;
                    }
                };
                match serde_json::from_str::<FromSeat>(text.as_str()) {
                    Ok(message) => {
                        let (t, robot, answer) = match message {
                            FromSeat::Action { t, robot, action } => (t, robot, PersonAnswer::Action(action)),
                            FromSeat::ConfirmReset { t, robot } => (t, robot, PersonAnswer::ConfirmReset),
                        };
                        if let Err(reason) = hub.answer(seat, t, robot, answer) {
                            let refusal = ToSeat::Error { message: format!("refused: {reason}") };
                            if socket.send(send(&refusal)).await.is_err() {
                                return;
                            }
                        }
                    }
                    Err(e) => {
                        let _ = socket.send(send(&ToSeat::Error { message: format!("malformed message: {e}") })).await;
                        return;
                    }
                }
            }
        }
    }
}

/// Counts a page's socket in [`Hub::open_pages`] while it lives.
struct OpenPage(Arc<Hub>);

impl OpenPage {
    fn new(hub: &Arc<Hub>) -> Self {
        hub.open_pages.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        Self(hub.clone())
    }
}

impl Drop for OpenPage {
    fn drop(&mut self) {
        self.0.open_pages.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
    }
}

/// What the dashboard sends.
#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum FromDashboard {
    Pause,
    Resume,
}

async fn dashboard_socket(
    State(state): State<AppState>,
    Query(query): Query<HashMap<String, String>>,
    ws: WebSocketUpgrade,
) -> Response {
    if !same_token(token_of(&query), &state.tokens.dashboard) {
        return refused(StatusCode::UNAUTHORIZED, "a wrong or missing token");
    }
    let hub = state.hub.clone();
    ws.max_message_size(MAX_MESSAGE).on_upgrade(move |mut socket| async move {
        let _open = OpenPage::new(&hub);
        let mut view = hub.view.subscribe();
        // The curves so far, then the views as they come.
        let history = hub.curves.lock().map(|c| c.points.clone()).unwrap_or_default();
        let history = serde_json::json!({ "type": "history", "points": history }).to_string();
        if socket.send(Message::Text(history.into())).await.is_err() {
            return;
        }
        loop {
            let text = view.borrow_and_update().clone();
            let ended = Hub::is_ended(&text);
            if socket.send(Message::Text(text.into())).await.is_err() || ended {
                let _ = socket.send(Message::Close(None)).await;
                return;
            }
            tokio::select! {
                changed = view.changed() => if changed.is_err() { return },
                incoming = socket.recv() => match incoming {
                    Some(Ok(Message::Text(text))) => match serde_json::from_str::<FromDashboard>(text.as_str()) {
                        Ok(FromDashboard::Pause) => { if let Ok(mut p) = hub.paused.lock() { *p = true; } }
                        Ok(FromDashboard::Resume) => { if let Ok(mut p) = hub.paused.lock() { *p = false; } }
                        Err(_) => return,
                    },
                    Some(Ok(_)) => {}
                    _ => return,
                },
            }
            // At most ten views a second.
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        }
    })
}

#[cfg(test)]
mod tests {
    use super::same_token;

    #[test]
    fn tokens_compare_whole() {
        assert!(same_token("abc", "abc"));
        assert!(!same_token("abd", "abc"));
        assert!(!same_token("ab", "abc"));
        assert!(!same_token("abcd", "abc"));
        assert!(!same_token("", "abc"));
    }
}
