//! `fleet serve`: the fleet runs as `fleet run` does, with the first K of its M humans seats for
//! people in browsers (the scene's `people`), served by the binary itself.
//!
//! Each seat has a page, `/seat/<k>?token=…`, and the operator a dashboard, `/dashboard?token=…`;
//! the tokens are random, printed at start, and compared in constant time. The server binds
//! loopback unless told otherwise. A seat's page talks to the fleet over a WebSocket: the fleet
//! sends it once how its robots are teleoperated (`hello`: the action space, the image layout,
//! the environment's keys), then the robot the allocator gave it (`assign`: step, robot, teleop
//! or reset, observation, the policy's proposal, the time left, the environment's drawing) and
//! the fleet's view (`view`: the queue with its reasons, each seat's figures; also the
//! dashboard's); the page answers with an action or the confirmation of a hard reset; an answer for a robot the seat does not hold, for another step, or of the wrong
//! kind is refused with a reason; a malformed message (or one over 4 KiB) gets an error and closes
//! that connection only; a second page on a taken seat is refused. A seat without a page is away
//! (not assigned), and one that does not answer in time lets the policy act
//! ([`fleet_framework::people`]). The first step waits until a person takes a seat (or
//! [`ServeOptions::start_after`] passes); until then, and while the agent pretrains, both pages
//! show where the run stands (`status` messages), and they are told when it has ended. `/`
//! explains how to join. Outputs are those of `fleet run`, plus `seats.json`.

pub(crate) mod http;
mod hub;

use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bevy_ecs::prelude::*;
use fleet_framework::people::{People, SeatStats};
use fleet_framework::{
    AllocationMetrics, FleetClock, FleetMetrics, FleetSystems, Mode, PeoplePlugin, RankReasons, Ranking,
    RobotStates,
};
use serde::Serialize;

pub use http::{MAX_MESSAGE, Tokens};
pub use hub::{Hub, SeatsInput, ToSeat};

use fleet_driver::run::{RunError, RunOptions, RunSummary};

use crate::ServerError;
use fleet_driver::scene::ResolvedScene;

/// Options of `fleet serve` beyond the scene.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// Where the server listens (loopback by default; port 0 picks a free one).
    pub bind: SocketAddr,
    /// The run's outputs.
    pub run: RunOptions,
    /// The fleet's first step waits until a person takes a seat, or at most this long after the
    /// server starts listening (`None`: as long as it takes; zero: it does not wait).
    pub start_after: Option<Duration>,
}

/// The URLs `fleet serve` prints: one per seat, and the dashboard's.
#[derive(Clone, Debug)]
pub struct Urls {
    /// Each seat's page.
    pub seats: Vec<String>,
    /// The dashboard.
    pub dashboard: String,
}

/// Each seat's figures, as `seats.json` holds them.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SeatReport {
    /// The seat.
    pub seat: usize,
    /// Its human index.
    pub human: usize,
    /// What the person did.
    #[serde(flatten)]
    pub stats: SeatStats,
    /// Median seconds from a request to its answer (answered requests only).
    pub median_response_seconds: Option<f64>,
}

#[derive(Resource)]
struct ServeHub {
    hub: Arc<Hub>,
    stats: Arc<Mutex<Vec<SeatStats>>>,
    /// When the last view was published, and at which step.
    last_view: Option<(Instant, u64)>,
    /// The step rate between the last two views.
    rate: f64,
}

/// Runs the scene with its seats served on `options.bind`; `announce` gets the URLs once the
/// server listens, before the first step.
pub fn serve(
    resolved: &ResolvedScene,
    options: &ServeOptions,
    announce: impl FnOnce(&Urls),
) -> Result<(RunSummary, Vec<SeatReport>), ServerError> {
    let people = &resolved.scene.people;
    if people.seats == 0 {
        return Err(ServerError::Scene {
            path: resolved.path.display().to_string(),
            reason: "the scene has no seats for people: give it `people: (seats: K)` (K ≤ M)".into(),
        });
    }
    let seats = people.seats;
    let hub = Hub::new(seats, Duration::from_secs_f64(people.answer_timeout), people.step_rate);
    let tokens = Tokens::random(seats).map_err(|error| ServerError::Bind { bind: options.bind, error })?;
    let router = http::router(hub.clone(), tokens.clone());
    let server = http::Server::start(options.bind, router)
        .map_err(|error| ServerError::Bind { bind: options.bind, error })?;
    let address = server.address;
    let urls = Urls {
        seats: tokens
            .seats
            .iter()
            .enumerate()
            .map(|(k, t)| format!("http://{address}/seat/{k}?token={t}"))
            .collect(),
        dashboard: format!("http://{address}/dashboard?token={}", tokens.dashboard),
    };
    // A resumed serve's curves are in place before the first page can connect and ask for them.
    if options.run.resume {
        load_history(
            &hub,
            &fleet_driver::run::incomplete_dir(options.run.out.as_deref().unwrap_or(Path::new("."))),
        );
    }
    announce(&urls);
    let listening = Instant::now();
    let talk = options.run.progress != fleet_driver::run::Progress::Quiet;
    if options.run.resume && talk {
        eprintln!(
            "note: the tokens are new: pages of the interrupted serve must be opened again with the URLs above"
        );
    }
    hub.status("starting", "The fleet is starting.");

    let stats = Arc::new(Mutex::new(vec![SeatStats::default(); seats]));
    let input = SeatsInput::new(hub.clone());
    let serve_hub = ServeHub { hub: hub.clone(), stats: stats.clone(), last_view: None, rate: 0.0 };
    let waiting = WaitForPeople {
        hub: hub.clone(),
        until: options.start_after.map(|d| listening + d),
        talk,
        waited: false,
    };
    let observer = pretraining_observer(hub.clone());
    let result = fleet_driver::run::run_with(resolved, &options.run, move |app| {
        app.add_plugins(PeoplePlugin::new((0..seats).collect(), Box::new(input)))
            .insert_resource(serve_hub)
            .insert_resource(waiting)
            .insert_resource(observer)
            .insert_resource(RankReasons { top: QUEUE, reasons: Vec::new() })
            .add_systems(bevy_app::Update, wait_for_people.in_set(FleetSystems::Observe))
            .add_systems(bevy_app::Update, publish_view.in_set(FleetSystems::Record));
    });
    // The pages are told that the run has ended, then their sockets close with the server.
    let ended = match &result {
        Ok(summary) => format!(
            "The run has ended after {} steps; its outputs are in {}. This page no longer updates.",
            summary.steps,
            summary.dir.display()
        ),
        Err(e) => format!("The run stopped: {e}. This page no longer updates."),
    };
    hub.status("ended", &ended);
    hub.wait_for_pages_to_close(Duration::from_secs(5));
    server.stop();
    let summary = result?;
    let stats = stats.lock().map(|s| s.clone()).unwrap_or_default();
    let responses = hub.response_seconds();
    let reports: Vec<SeatReport> = stats
        .into_iter()
        .enumerate()
        .map(|(seat, stats)| SeatReport {
            seat,
            human: seat,
            stats,
            median_response_seconds: median(responses.get(seat).cloned().unwrap_or_default()),
        })
        .collect();
    let text = serde_json::to_string_pretty(&reports).expect("invariant: seat reports serialize");
    std::fs::write(summary.dir.join("seats.json"), format!("{text}\n"))
        .map_err(|e| RunError::io(&summary.dir.join("seats.json"), e))?;
    Ok((summary, reports))
}

/// The first step waits here for a person ([`ServeOptions::start_after`]).
#[derive(Resource)]
struct WaitForPeople {
    hub: Arc<Hub>,
    until: Option<Instant>,
    talk: bool,
    waited: bool,
}

/// Observe, once: holds the fleet until a seat is taken or the time to wait is up.
fn wait_for_people(mut waiting: ResMut<WaitForPeople>) {
    if waiting.waited {
        return;
    }
    waiting.waited = true;
    let hub = waiting.hub.clone();
    if let Some(seat) = hub.taken_seat() {
        hub.status("stepping", &format!("Seat {seat} is taken: the fleet steps."));
        return;
    }
    let how_long = match waiting.until {
        None => "until a person takes a seat".to_owned(),
        Some(until) => format!(
            "at most {:.0} s more (--start-after)",
            until.saturating_duration_since(Instant::now()).as_secs_f64()
        ),
    };
    if waiting.until.is_none_or(|u| u > Instant::now()) {
        if waiting.talk {
            eprintln!(
                "waiting for a person to open a seat's URL: the fleet starts when one does ({how_long})"
            );
        }
        hub.status("waiting", "The fleet is ready and waits for a person to take a seat.");
    }
    let text = match hub.wait_for_a_seat(waiting.until) {
        Some(seat) => format!("Seat {seat} is taken: the fleet steps."),
        None => {
            "Nobody has taken a seat: the fleet steps without people (their seats count as away).".to_owned()
        }
    };
    if waiting.talk {
        eprintln!("{}", text.to_lowercase().trim_end_matches('.'));
    }
    hub.status("stepping", &text);
}

/// Publishes the pretraining's progress to the pages, ten times a second at most.
fn pretraining_observer(hub: Arc<Hub>) -> fleet_driver::app::PretrainingObserver {
    let last = Mutex::new(None::<Instant>);
    fleet_driver::app::PretrainingObserver(Arc::new(move |phase: &str, done: usize, total: usize| {
        let Ok(mut last) = last.lock() else { return };
        if done < total && last.is_some_and(|l: Instant| l.elapsed() < Duration::from_millis(100)) {
            return;
        }
        *last = Some(Instant::now());
        hub.status(
            "pretraining",
            &format!("The agent pretrains on offline data: the {phase}, step {done} of {total}."),
        );
    }))
}

/// The curves of an interrupted serve, from its `metrics.csv`, so that a resumed one's dashboard
/// draws them from the start.
fn load_history(hub: &Hub, work: &Path) {
    let Ok(mut reader) = csv::Reader::from_path(work.join("metrics.csv")) else { return };
    let Ok(header) = reader.headers().cloned() else { return };
    let column = |name: &str| header.iter().position(|h| h == name);
    let columns = ["t", "successes", "violations", "idle_time", "rohe"].map(column);
    let Ok(mut curves) = hub.curves.lock() else { return };
    for record in reader.records().map_while(Result::ok) {
        let value =
            |c: Option<usize>| c.and_then(|c| record.get(c)).and_then(|v| v.parse().ok()).unwrap_or(0.0);
        curves.push(columns.map(value));
    }
}

fn median(mut values: Vec<f64>) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    Some(values[values.len() / 2])
}

/// How many of the ranking the pages show, with their reasons.
const QUEUE: usize = 20;

#[derive(Serialize)]
struct View<'a> {
    r#type: &'static str,
    t: u64,
    steps: u64,
    steps_per_second: f64,
    paused: bool,
    mode: Vec<&'static str>,
    human_of: Vec<i64>,
    constraint: &'a [bool],
    queue: Vec<QueueEntry>,
    seats: &'a [SeatStats],
    metrics: serde_json::Value,
    point: [f64; 5],
}

/// One robot of the queue: its rank's reasons (C, U, R) and estimates.
#[derive(Serialize)]
struct QueueEntry {
    robot: usize,
    reasons: String,
    uncertainty: f32,
    risk: f32,
    human: i64,
}

/// Record: the seats' figures every step, and the dashboard's view at most ten times a second.
#[expect(
    clippy::too_many_arguments,
    reason = "a bevy system takes one parameter per resource or query it touches"
)]
fn publish_view(
    clock: Res<FleetClock>,
    robots: Res<RobotStates>,
    ranking: Res<Ranking>,
    metrics: Res<FleetMetrics>,
    estimates: Res<AllocationMetrics>,
    reasons: Res<RankReasons>,
    config: Res<fleet_framework::FleetConfig>,
    people: Res<People>,
    mut serve: ResMut<ServeHub>,
) {
    if let Ok(mut stats) = serve.stats.lock() {
        stats.clone_from(&people.seats);
    }
    let now = Instant::now();
    if let Some((last, t)) = serve.last_view {
        let elapsed = now - last;
        if elapsed < Duration::from_millis(100) {
            return;
        }
        serve.rate = (clock.t - t) as f64 / elapsed.as_secs_f64();
    }
    serve.last_view = Some((now, clock.t));
    let point = [
        clock.t as f64,
        metrics.successes as f64,
        metrics.violations as f64,
        metrics.idle_time as f64,
        metrics.rohe().unwrap_or(0.0),
    ];
    if let Ok(mut curves) = serve.hub.curves.lock() {
        curves.push(point);
    }
    let queue = ranking
        .0
        .iter()
        .take(QUEUE)
        .enumerate()
        .map(|(k, &robot)| QueueEntry {
            robot,
            reasons: reasons.reasons.get(k).map(|r| r.letters()).unwrap_or_default(),
            uncertainty: estimates.0[robot].uncertainty,
            risk: estimates.0[robot].risk,
            human: robots.human[robot].map_or(-1, |h| h as i64),
        })
        .collect();
    let view = View {
        r#type: "view",
        t: clock.t,
        steps: config.steps,
        paused: serve.hub.paused.lock().map(|p| *p).unwrap_or(false),
        steps_per_second: serve.rate,
        mode: robots
            .mode
            .iter()
            .map(|m| match m {
                Mode::Robot => "robot",
                Mode::Teleop => "teleop",
                Mode::Reset => "reset",
                Mode::Idle => "idle",
            })
            .collect(),
        human_of: robots.human.iter().map(|h| h.map_or(-1, |h| h as i64)).collect(),
        constraint: &robots.constraint,
        queue,
        seats: &people.seats,
        metrics: serde_json::json!({
            "successes": metrics.successes,
            "hard resets": metrics.violations,
            "idle time": metrics.idle_time,
            "human actions": metrics.human_actions,
            "ROHE": metrics.rohe(),
        }),
        point,
    };
    // Kept even while nobody watches (`send` would drop it), for the next page that connects.
    serve.hub.view.send_replace(serde_json::to_string(&view).expect("invariant: the view serializes"));
}
