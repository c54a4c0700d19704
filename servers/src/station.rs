//! `fleet schedule SCENE --serve`: a person is the corrective operator of a participant's
//! session, at a page served by the binary itself (`/operator?token=…`; the token is random,
//! printed at start and compared in constant time; the server binds loopback unless told
//! otherwise; `/` explains how to join).
//!
//! The page shows every robot's workpiece and tool (the strokes, the paint left, the tool's
//! position and force), which robot needs the operator now and which comes next, and the round's
//! timeline of low and high confidence; it sends the operator's input u ∈ [−1, 1] as it changes
//! (keys held, a gamepad, the mouse). Each control tick the session reads the input held then:
//! an operator at a low-confidence robot with u ≠ 0 corrects it ([`Corrector::External`]), and
//! the page is sent the world as it is after the tick. The ticks keep to the wall clock
//! ([`fleet_schedule::clock`]), the clock's report is `clock.json` beside the session's outputs.
//!
//! The rules are those of `fleet serve`: a wrong or missing token is refused (401) for the page
//! and its socket, a second page while one is open is refused (409), a message over 4 KiB, one
//! that is not JSON text or not a known message gets an error and closes that connection, and an
//! input outside [−1, 1] is refused with a reason while the socket stays open. Without a page the
//! input is 0. The session's first tick waits for the page (or `--start-after`).

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::http::StatusCode;
use axum::response::Response;
use axum::routing::get;
use bevy_app::App;
use fleet_corrective::driver::ResolvedSandingScene;
use fleet_corrective::session::{At, SessionOutput, SessionPace, run_session};
use fleet_corrective::{Corrector, ExternalInput};
use serde::Deserialize;
use tokio::sync::watch;

use crate::ServerError;
use crate::serve::http::{Incoming, MAX_MESSAGE, Server, html, random_token, refused, same_token, token_of};
use fleet_schedule::clock::{ClockReport, RealTimeClock, WallClock};
use fleet_schedule::session::{Begin, Operated, Recording, SessionRecord, default_dir};

const OPERATOR_PAGE: &str = include_str!("pages/operator.html");
const INDEX_PAGE: &str = include_str!("pages/operator_index.html");

/// Options of `fleet schedule --serve`.
#[derive(Clone, Debug)]
pub struct OperatorOptions {
    /// Where the server listens.
    pub bind: SocketAddr,
    /// The participant.
    pub participant: usize,
    /// The session's folder (default `runs/<scene>-<seed>-p<N>`).
    pub out: Option<PathBuf>,
    /// A new session (replacing what the folder holds, with `force`), or the interrupted one
    /// continued.
    pub begin: Begin,
    /// The session starts at the latest this long after the server listens (`None`: when the
    /// page opens).
    pub start_after: Option<Duration>,
    /// Print the clock's slips on stderr.
    pub talk: bool,
}

/// What the page and the session share.
pub struct OperatorHub {
    /// The input held (u), and how many inputs have come.
    input: Mutex<(f64, u64)>,
    /// The latest view (or status) for the page.
    view: watch::Sender<String>,
    /// The round's plan.
    plan: watch::Sender<String>,
    /// Pages connected (0 or 1).
    pages: AtomicUsize,
}

impl OperatorHub {
    fn new() -> Self {
        Self {
            input: Mutex::new((0.0, 0)),
            view: watch::Sender::new(String::new()),
            plan: watch::Sender::new(String::new()),
            pages: AtomicUsize::new(0),
        }
    }

    fn status(&self, phase: &str, text: &str) {
        self.view
            .send_replace(serde_json::json!({ "type": "status", "phase": phase, "text": text }).to_string());
    }

    /// The input in force: the page's, or 0 without a page.
    fn held(&self) -> f64 {
        if self.pages.load(Ordering::SeqCst) == 0 {
            return 0.0;
        }
        self.input.lock().map(|i| i.0).unwrap_or(0.0)
    }
}

#[derive(Clone)]
struct AppState {
    hub: Arc<OperatorHub>,
    token: Arc<String>,
}

fn router(hub: Arc<OperatorHub>, token: String) -> Router {
    Router::new()
        .route("/", get(|| async { html(INDEX_PAGE) }))
        .route("/operator", get(page))
        .route("/ws/operator", get(socket))
        .with_state(AppState { hub, token: Arc::new(token) })
}

async fn page(State(state): State<AppState>, Query(query): Query<HashMap<String, String>>) -> Response {
    match same_token(token_of(&query), &state.token) {
        true => html(OPERATOR_PAGE),
        false => refused(StatusCode::UNAUTHORIZED, "a wrong or missing token"),
    }
}

/// What the page sends.
#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum FromPage {
    /// The operator's input now.
    Input { u: f64 },
}

/// Counts the page's socket while it lives; the input returns to 0 when it closes.
struct OpenPage(Arc<OperatorHub>);

impl Drop for OpenPage {
    fn drop(&mut self) {
        if let Ok(mut input) = self.0.input.lock() {
            input.0 = 0.0;
        }
        self.0.pages.fetch_sub(1, Ordering::SeqCst);
    }
}

async fn socket(
    State(state): State<AppState>,
    Query(query): Query<HashMap<String, String>>,
    ws: WebSocketUpgrade,
) -> Response {
    if !same_token(token_of(&query), &state.token) {
        return refused(StatusCode::UNAUTHORIZED, "a wrong or missing token");
    }
    if state.hub.pages.compare_exchange(0, 1, Ordering::SeqCst, Ordering::SeqCst).is_err() {
        return refused(
            StatusCode::CONFLICT,
            "the operator's page is open elsewhere: one operator, one page",
        );
    }
    let open = OpenPage(state.hub.clone());
    ws.max_message_size(MAX_MESSAGE).on_upgrade(move |socket| async move {
        run_page(socket, &open.0).await;
        drop(open);
    })
}

fn error(message: &str) -> Message {
    Message::Text(serde_json::json!({ "type": "error", "message": message }).to_string().into())
}

fn is_ended(text: &str) -> bool {
    text.contains(r#""type":"status""#) && text.contains(r#""phase":"ended""#)
}

async fn run_page(mut socket: WebSocket, hub: &OperatorHub) {
    let mut view = hub.view.subscribe();
    let mut plan = hub.plan.subscribe();
    view.mark_changed();
    plan.mark_changed();
    loop {
        tokio::select! {
            changed = plan.changed() => {
                if changed.is_err() { return; }
                let text = plan.borrow_and_update().clone();
                if !text.is_empty() && socket.send(Message::Text(text.into())).await.is_err() {
                    return;
                }
            }
            changed = view.changed() => {
                if changed.is_err() { return; }
                let text = view.borrow_and_update().clone();
                if text.is_empty() { continue; }
                let ended = is_ended(&text);
                if socket.send(Message::Text(text.into())).await.is_err() || ended {
                    let _ = socket.send(Message::Close(None)).await;
                    return;
                }
            }
            incoming = socket.recv() => {
                let text = match crate::serve::http::incoming(incoming) {
                    Incoming::Text(text) => text,
                    Incoming::Nothing => continue,
                    Incoming::End(problem) => {
                        if let Some(message) = problem {
                            let _ = socket.send(error(&message)).await;
                        }
                        return;
                    }
                };
                match serde_json::from_str::<FromPage>(text.as_str()) {
                    Ok(FromPage::Input { u }) if u.is_finite() && (-1.0..=1.0).contains(&u) => {
                        if let Ok(mut input) = hub.input.lock() {
                            *input = (u, input.1 + 1);
                        }
                    }
                    Ok(FromPage::Input { u }) => {
                        if socket.send(error(&format!("refused: the input u = {u} is outside [-1, 1]"))).await.is_err() {
                            return;
                        }
                    }
                    Err(e) => {
                        let _ = socket.send(error(&format!("malformed message: {e}"))).await;
                        return;
                    }
                }
            }
        }
    }
}

/// The session's side: the clock, the input, the page's view.
struct ServePace {
    hub: Arc<OperatorHub>,
    clock: RealTimeClock<WallClock>,
    started: Option<Instant>,
    wait_until: Option<Option<Instant>>,
    /// A page has been open during the session: from then on a closed page pauses it (a session
    /// started without one, `--start-after`, runs on without).
    seen_page: bool,
    talk: bool,
    dt: f64,
}

impl ServePace {
    fn wait_for_the_page(&mut self) {
        let Some(until) = self.wait_until.take() else { return };
        if self.hub.pages.load(Ordering::SeqCst) == 0 {
            if self.talk {
                eprintln!("waiting for the operator to open the page: the session starts when they do");
            }
            self.hub.status("waiting", "The robots are ready and wait for the operator's page.");
            while self.hub.pages.load(Ordering::SeqCst) == 0 && until.is_none_or(|u| Instant::now() < u) {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        if self.talk {
            match self.hub.pages.load(Ordering::SeqCst) {
                0 => eprintln!("the session starts without the operator's page (--start-after)"),
                _ => eprintln!("the operator's page is open: the session starts"),
            }
        }
    }

    /// A page closed during the session: the session (and its clock) waits until it is open
    /// again, and the terminal and the page say so.
    fn pause_while_closed(&mut self, at: &At) {
        if self.hub.pages.load(Ordering::SeqCst) > 0 {
            self.seen_page = true;
            return;
        }
        if !self.seen_page {
            return;
        }
        let here = where_in_session(at);
        if self.talk {
            eprintln!("the operator's page closed ({here}): the session waits until it is open again");
        }
        self.hub.status(
            "paused",
            "The page was closed: the session waits, and goes on when the page is open again.",
        );
        let started = Instant::now();
        while self.hub.pages.load(Ordering::SeqCst) == 0 {
            std::thread::sleep(Duration::from_millis(20));
        }
        // A moment for the person to see the page (and read that the session waited) before the
        // robots move again.
        self.hub.status("paused", "The page is open again: the session goes on in a moment.");
        std::thread::sleep(Duration::from_millis(500));
        let seconds = started.elapsed().as_secs_f64();
        self.clock.paused(seconds);
        if self.talk {
            eprintln!("the operator's page is open again after {seconds:.1} s: the session goes on");
        }
    }
}

/// Where a tick is, as the page numbers it: the condition, its place in the order, the round
/// within the condition.
fn where_in_session(at: &At) -> String {
    format!(
        "{} condition ({} of 2), round {} of {}",
        at.condition.name(),
        at.position + 1,
        at.round + 1,
        at.rounds
    )
}

impl SessionPace for ServePace {
    fn before_tick(&mut self, app: &mut App, at: &At) {
        self.wait_for_the_page();
        self.pause_while_closed(at);
        if at.planning {
            if self.talk {
                eprintln!("{}", where_in_session(at));
            }
            self.started = Some(Instant::now());
        } else {
            let round = app.world().resource::<fleet_corrective::Round>();
            let (number, tick) = (round.number, round.tick);
            let slips = self.clock.report().slips;
            if let Some(late) = self.clock.wait(number, tick)
                && self.talk
                && self.clock.report().slips > slips
            {
                match slips {
                    0..10 => eprintln!(
                        "late tick: {}, tick {tick} started {:.3} s late (a tick is {:.3} s): the clock restarts there",
                        where_in_session(at),
                        late.seconds,
                        self.clock.report().period_seconds
                    ),
                    10 => eprintln!("late tick: more ticks are late; clock.json counts them all"),
                    _ => {}
                }
            }
            if fleet_driver::run::state_file::failpoint("slow-tick", self.clock.report().ticks as u64) {
                std::thread::sleep(Duration::from_secs_f64(3.0 * self.clock.report().period_seconds));
            }
        }
        let u = self.hub.held();
        app.world_mut().resource_mut::<ExternalInput>().0 = vec![u];
    }

    fn after_tick(&mut self, app: &mut App, at: &At) {
        if at.planning {
            let seconds = self.started.take().map_or(0.0, |s| s.elapsed().as_secs_f64());
            self.clock.planned(seconds);
            if let Some(plan) = fleet_corrective::view::round_plan(app.world()) {
                let value =
                    placed("plan", serde_json::to_value(&plan).expect("invariant: the plan serializes"), at);
                self.hub.plan.send_replace(value.to_string());
            }
        }
        let u = app.world().resource::<ExternalInput>().0.first().copied().unwrap_or(0.0);
        if let Some(view) = fleet_corrective::view::operator_view(app.world_mut()) {
            let report = self.clock.report();
            let mut value =
                placed("view", serde_json::to_value(&view).expect("invariant: the view serializes"), at);
            value["u"] = u.into();
            value["sample_period"] = self.dt.into();
            value["late_ticks"] = report.late_ticks.into();
            value["max_late_seconds"] = report.max_late_seconds.into();
            self.hub.view.send_replace(value.to_string());
        }
    }
}

/// A message of `kind` for the page: `value` with where the session is.
fn placed(kind: &str, mut value: serde_json::Value, at: &At) -> serde_json::Value {
    value["type"] = kind.into();
    value["condition"] = at.condition.name().into();
    value["position"] = at.position.into();
    value["round_in_condition"] = at.round.into();
    value["rounds"] = at.rounds.into();
    value
}

/// Runs the session with a person at the page; `announce` gets the page's URL once the server
/// listens. Returns the session's folder, the session and the clock's report.
pub fn serve(
    resolved: &ResolvedSandingScene,
    options: &OperatorOptions,
    announce: impl FnOnce(&str),
) -> Result<(PathBuf, SessionOutput, ClockReport), ServerError> {
    let s = &resolved.scene;
    let scene_error = |reason: &str| ServerError::Scene {
        path: resolved.path.display().to_string(),
        reason: reason.into(),
    };
    let Some(protocol) = s.protocol.clone() else {
        return Err(scene_error(
            "--serve runs a participant's session: the scene needs a `protocol` (see scenes/sanding_study.ron)",
        ));
    };
    if s.study.team.operators != 1 {
        return Err(scene_error(&format!(
            "--serve has one page for one operator: the scene's study.team has {} operators",
            s.study.team.operators
        )));
    }
    let dir = options.out.clone().unwrap_or_else(|| default_dir(resolved, options.participant));
    let mut record = SessionRecord::begin(resolved, &dir, options.participant, options.begin, options.talk)?;
    let bind = options.bind;
    let token = random_token().map_err(|error| ServerError::Bind { bind, error })?;
    let hub = Arc::new(OperatorHub::new());
    let server = Server::start(bind, router(hub.clone(), token.clone()))
        .map_err(|error| ServerError::Bind { bind, error })?;
    let address = server.address;
    announce(&format!("http://{address}/operator?token={token}"));
    let listening = Instant::now();
    hub.status(
        "warmup",
        "The robots learn their confidence from the simulated warm-up; the session starts soon.",
    );
    let dt = s.task.sample_period();
    let pace = ServePace {
        hub: hub.clone(),
        clock: RealTimeClock::new(Duration::from_secs_f64(dt / protocol.time_scale), WallClock),
        started: None,
        wait_until: Some(options.start_after.map(|d| listening + d)),
        seen_page: false,
        talk: options.talk,
        dt,
    };
    let app = App::new();
    let mut recording = Recording::new(pace, &mut record);
    let output = run_session(app, s, options.participant, Corrector::External, &mut recording);
    let mut report = recording.pace.clock.report();
    report.replayed_rounds = record.replayed();
    let clock = serde_json::to_string_pretty(&report).expect("invariant: the report serializes") + "\n";
    let written = record.finish(resolved, &output, Operated::Person, &[("clock.json", clock)]);
    let ended = match &written {
        Ok(()) => format!("The session has ended; its outputs are in {}. Thank you.", dir.display()),
        Err(e) => format!("The session stopped: {e}."),
    };
    hub.status("ended", &ended);
    let until = Instant::now() + Duration::from_secs(5);
    while hub.pages.load(Ordering::SeqCst) > 0 && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(10));
    }
    server.stop();
    written?;
    Ok((dir, output, report))
}
