//! The meeting point of the fleet's thread and the web server's: which seats are connected,
//! what each seat is asked this step, the answers, and the latest view for the dashboard.

use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use fleet_framework::drawing::{ActionKey, Drawing};
use fleet_framework::{
    ActionSpace, ImageShape, InterventionKind, PeopleInput, PersonAnswer, PersonRequest, Spaces,
};
use serde::Serialize;
use tokio::sync::{mpsc, watch};

/// A message the server sends a seat's page.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ToSeat {
    /// Sent once the fleet starts (and on connecting after): how the seat's robots are shown and
    /// teleoperated.
    Hello {
        /// The seat.
        seat: usize,
        /// Discrete actions: how many; `None` for a continuous space.
        discrete: Option<usize>,
        /// A continuous space's lower and upper bounds.
        low: Vec<f32>,
        /// Its upper bounds.
        high: Vec<f32>,
        /// The layout of image observations (`[channels, height, width]`), if images.
        image: Option<[usize; 3]>,
        /// The keys and the actions they send.
        keys: Vec<ActionKey>,
    },
    /// The allocator gave the seat this robot for step `t`.
    Assign {
        /// The step.
        t: u64,
        /// The robot.
        robot: usize,
        /// `teleop` (send an action) or `reset` (confirm the hard reset).
        kind: &'static str,
        /// What the robot observes.
        observation: Vec<f32>,
        /// The robot's own policy's action (acts if the seat does not answer in time).
        proposed: Vec<f32>,
        /// Milliseconds left to answer.
        deadline_ms: u64,
        /// The robot as its environment draws it, if it does.
        drawing: Option<Drawing>,
    },

    /// Step `t` is over for this seat (answered or timed out).
    Done {
        /// The step.
        t: u64,
        /// Whether the seat's answer was used.
        answered: bool,
    },
    /// A message the server did not take, and why; a malformed one also closes the connection.
    Error {
        /// What was wrong.
        message: String,
    },
}

/// One seat's connection.
#[derive(Default)]
pub struct Seat {
    /// Its page's outbox while connected.
    pub outbox: Option<mpsc::UnboundedSender<ToSeat>>,
}

/// A request of the current step, as the server checks answers against it.
#[derive(Clone, Debug)]
pub struct Open {
    /// The seat asked.
    pub seat: usize,
    /// The robot.
    pub robot: usize,
    /// What is asked.
    pub kind: InterventionKind,
    /// The answer, once given.
    pub answer: Option<PersonAnswer>,
}

/// The requests of the step being run.
#[derive(Debug)]
pub struct Current {
    /// The step.
    pub t: u64,
    /// Its open requests.
    pub open: Vec<Open>,
    /// When they were sent.
    pub asked_at: Instant,
}

/// Why a seat's answer is refused; the page shows it as `refused: …`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// The fleet's process is stopping.
    #[error("the fleet stopped")]
    Stopped,
    /// No step is waiting for people.
    #[error("step {t} is not waiting for answers")]
    NotWaiting {
        /// The step the answer names.
        t: u64,
    },
    /// The answer is for a step that has ended.
    #[error("step {t} is over: the fleet is at step {now}")]
    Over {
        /// The step the answer names.
        t: u64,
        /// The step waiting now.
        now: u64,
    },
    /// The seat holds no intervention on the robot.
    #[error("this seat does not hold robot {robot} at step {t}")]
    NotHeld {
        /// The robot.
        robot: usize,
        /// The step.
        t: u64,
    },
    /// An action of the wrong length, or not finite.
    #[error("an action has {dims} finite numbers, got {got:?}")]
    Malformed {
        /// The action space's dimensions.
        dims: usize,
        /// What came.
        got: Vec<f32>,
    },
    /// A discrete action that is not one of the actions.
    #[error("a discrete action is one of 0 … {last}, got {got:?}")]
    NotAnAction {
        /// The last action.
        last: usize,
        /// What came.
        got: Vec<f32>,
    },
    /// A reset's confirmation for a robot being teleoperated.
    #[error("robot {robot} wants an action")]
    WantsAction {
        /// The robot.
        robot: usize,
    },
    /// An action for a robot that waits for its hard reset.
    #[error("robot {robot} is in a constraint state: confirm its hard reset")]
    WantsReset {
        /// The robot.
        robot: usize,
    },
    /// A second answer for the same robot and step.
    #[error("robot {robot} was answered already at step {t}")]
    Answered {
        /// The robot.
        robot: usize,
        /// The step.
        t: u64,
    },
}

/// Shared by the fleet's thread and the server.
pub struct Hub {
    /// The seats.
    pub seats: Mutex<Vec<Seat>>,
    /// The step's requests and answers.
    pub current: Mutex<Option<Current>>,
    /// Woken when an answer arrives or a seat disconnects.
    pub changed: Condvar,
    /// The dashboard's latest view (JSON).
    pub view: watch::Sender<String>,
    /// Paused from the dashboard.
    pub paused: Mutex<bool>,
    /// Seconds a seat has to answer.
    pub timeout: Duration,
    /// Steps per second, if set.
    pub step_rate: Option<f64>,
    /// Each seat's response times, seconds.
    pub responses: Mutex<Vec<Vec<f64>>>,
    /// The environment's spaces and keys, once the fleet has started.
    pub setup: Mutex<Option<(Spaces, Vec<ActionKey>)>>,
    /// The metric curves so far, for dashboards that connect late: `[t, successes, hard resets,
    /// idle time, ROHE]` points, thinned to at most [`Hub::CURVE_POINTS`].
    pub curves: Mutex<Curves>,
    /// Pages (seats and dashboards) whose sockets are open; each closes its socket once it has
    /// sent the `ended` status.
    pub open_pages: std::sync::atomic::AtomicUsize,
}

/// The dashboard's metric curves: one point per published view, every other point dropped
/// whenever the curve would grow past [`Hub::CURVE_POINTS`] (the stride then doubles).
#[derive(Debug, Default)]
pub struct Curves {
    /// The points kept.
    pub points: Vec<[f64; 5]>,
    stride: u64,
    seen: u64,
}

impl Curves {
    /// Adds a point (kept if it falls on the stride).
    pub fn push(&mut self, point: [f64; 5]) {
        self.stride = self.stride.max(1);
        if self.seen.is_multiple_of(self.stride) {
            self.points.push(point);
            if self.points.len() > Hub::CURVE_POINTS {
                let kept: Vec<[f64; 5]> = self.points.iter().step_by(2).copied().collect();
                self.points = kept;
                self.stride *= 2;
            }
        }
        self.seen += 1;
    }
}

impl Hub {
    /// A hub for `seats` seats.
    pub fn new(seats: usize, timeout: Duration, step_rate: Option<f64>) -> Arc<Self> {
        Arc::new(Self {
            seats: Mutex::new((0..seats).map(|_| Seat::default()).collect()),
            current: Mutex::new(None),
            changed: Condvar::new(),
            view: watch::channel(String::from("{}")).0,
            paused: Mutex::new(false),
            timeout,
            step_rate,
            responses: Mutex::new(vec![Vec::new(); seats]),
            setup: Mutex::new(None),
            curves: Mutex::new(Curves::default()),
            open_pages: std::sync::atomic::AtomicUsize::new(0),
        })
    }

    /// The most points a dashboard's curve holds.
    pub const CURVE_POINTS: usize = 1000;

    /// The hello message for `seat`, once the fleet has started.
    pub fn hello(&self, seat: usize) -> Option<ToSeat> {
        let setup = self.setup.lock().ok()?;
        let (spaces, keys) = setup.as_ref()?;
        let (discrete, low, high) = match &spaces.action {
            ActionSpace::Discrete { n } => (Some(*n), Vec::new(), Vec::new()),
            ActionSpace::Continuous { low, high } => (None, low.clone(), high.clone()),
        };
        Some(ToSeat::Hello {
            seat,
            discrete,
            low,
            high,
            image: spaces.image.map(|ImageShape { channels, height, width }| [channels, height, width]),
            keys: keys.clone(),
        })
    }

    /// Whether seat `seat` has a page connected.
    pub fn connected(&self, seat: usize) -> bool {
        self.seats.lock().map(|s| s.get(seat).is_some_and(|s| s.outbox.is_some())).unwrap_or(false)
    }

    /// Queues `message` for seat `seat`'s page, if connected.
    pub fn send(&self, seat: usize, message: ToSeat) {
        if let Ok(seats) = self.seats.lock()
            && let Some(outbox) = seats.get(seat).and_then(|s| s.outbox.as_ref())
        {
            let _ = outbox.send(message);
        }
    }

    /// Takes a seat's answer for robot `robot` at step `t`, or says why not.
    pub fn answer(&self, seat: usize, t: u64, robot: usize, answer: PersonAnswer) -> Result<(), Refusal> {
        let mut current = self.current.lock().map_err(|_| Refusal::Stopped)?;
        let Some(current) = current.as_mut() else {
            return Err(Refusal::NotWaiting { t });
        };
        if current.t != t {
            return Err(Refusal::Over { t, now: current.t });
        }
        let Some(open) = current.open.iter_mut().find(|o| o.seat == seat && o.robot == robot) else {
            return Err(Refusal::NotHeld { robot, t });
        };
        match (&answer, open.kind) {
            (PersonAnswer::Action(a), InterventionKind::Teleop) => {
                // The action space, from the fleet's start (a request implies it has started).
                let setup = self.setup.lock().map_err(|_| Refusal::Stopped)?;
                let space = setup.as_ref().map(|(spaces, _)| &spaces.action);
                let dims = space.map_or(0, ActionSpace::dims);
                if a.len() != dims || a.iter().any(|v| !v.is_finite()) {
                    return Err(Refusal::Malformed { dims, got: a.clone() });
                }
                if let Some(ActionSpace::Discrete { n }) = space
                    && !a.iter().all(|v| v.fract() == 0.0 && (0.0..*n as f32).contains(v))
                {
                    return Err(Refusal::NotAnAction { last: n - 1, got: a.clone() });
                }
            }
            (PersonAnswer::ConfirmReset, InterventionKind::HardReset) => {}
            (_, InterventionKind::Teleop) => return Err(Refusal::WantsAction { robot }),
            (_, InterventionKind::HardReset) => return Err(Refusal::WantsReset { robot }),
        }
        if open.answer.is_some() {
            return Err(Refusal::Answered { robot, t });
        }
        open.answer = Some(answer);
        if let Ok(mut responses) = self.responses.lock()
            && let Some(list) = responses.get_mut(seat)
        {
            list.push(current.asked_at.elapsed().as_secs_f64());
        }
        self.changed.notify_all();
        Ok(())
    }

    /// Each seat's response times so far, seconds.
    pub fn response_seconds(&self) -> Vec<Vec<f64>> {
        self.responses.lock().map(|r| r.clone()).unwrap_or_default()
    }

    /// Publishes where the run stands (`phase`: `pretraining`, `waiting`, `stepping`, `ended`)
    /// to every page, as the latest message of the view channel: a page that connects later
    /// gets it too.
    pub fn status(&self, phase: &str, text: &str) {
        let message = serde_json::json!({ "type": "status", "phase": phase, "text": text });
        self.view.send_replace(message.to_string());
    }

    /// Whether `text`, a message of the view channel, is the `ended` status: a page's socket
    /// closes after sending it.
    pub fn is_ended(text: &str) -> bool {
        text.contains(r#""type":"status""#) && text.contains(r#""phase":"ended""#)
    }

    /// Waits until every page has been sent the `ended` status and closed, or `at_most` passes.
    pub fn wait_for_pages_to_close(&self, at_most: Duration) {
        let until = Instant::now() + at_most;
        while self.open_pages.load(std::sync::atomic::Ordering::SeqCst) > 0 && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The first seat with a page, if any.
    pub fn taken_seat(&self) -> Option<usize> {
        self.seats.lock().ok()?.iter().position(|s| s.outbox.is_some())
    }

    /// Waits until a seat is taken or `until` passes (never, if `None`); returns the seat.
    pub fn wait_for_a_seat(&self, until: Option<Instant>) -> Option<usize> {
        loop {
            if let Some(seat) = self.taken_seat() {
                return Some(seat);
            }
            if until.is_some_and(|u| Instant::now() >= u) {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A seat's page connected (its outbox) or left (`None`).
    pub fn set_outbox(&self, seat: usize, outbox: Option<mpsc::UnboundedSender<ToSeat>>) {
        if let Ok(mut seats) = self.seats.lock()
            && let Some(s) = seats.get_mut(seat)
        {
            s.outbox = outbox;
        }
        self.changed.notify_all();
    }
}

/// The people's input of `fleet serve`: the seats' pages through the hub.
pub struct SeatsInput {
    /// The hub.
    pub hub: Arc<Hub>,
    last_step: Option<Instant>,
}

impl SeatsInput {
    /// The input of `hub`'s seats.
    pub fn new(hub: Arc<Hub>) -> Self {
        Self { hub, last_step: None }
    }
}

impl PeopleInput for SeatsInput {
    fn prepare(&mut self, spaces: &Spaces, keys: &[ActionKey]) {
        if let Ok(mut setup) = self.hub.setup.lock() {
            *setup = Some((spaces.clone(), keys.to_vec()));
        }
        let seats = self.hub.seats.lock().map(|s| s.len()).unwrap_or(0);
        for seat in 0..seats {
            if let Some(hello) = self.hub.hello(seat) {
                self.hub.send(seat, hello);
            }
        }
    }

    fn present(&mut self, _t: u64, present: &mut [bool]) {
        // The step rate, and a pause from the dashboard, hold the fleet here.
        if let Some(rate) = self.hub.step_rate
            && let Some(last) = self.last_step
        {
            let period = Duration::from_secs_f64(1.0 / rate);
            if let Some(left) = period.checked_sub(last.elapsed()) {
                std::thread::sleep(left);
            }
        }
        while self.hub.paused.lock().map(|p| *p).unwrap_or(false) {
            std::thread::sleep(Duration::from_millis(20));
        }
        self.last_step = Some(Instant::now());
        for (seat, p) in present.iter_mut().enumerate() {
            *p = self.hub.connected(seat);
        }
    }

    fn exchange(&mut self, t: u64, requests: &[PersonRequest<'_>], answers: &mut Vec<PersonAnswer>) {
        let hub = &self.hub;
        let deadline = Instant::now() + hub.timeout;
        {
            let mut current = hub.current.lock().expect("invariant: the hub's lock is not poisoned");
            *current = Some(Current {
                t,
                open: requests
                    .iter()
                    .map(|r| Open { seat: r.seat, robot: r.robot, kind: r.kind, answer: None })
                    .collect(),
                asked_at: Instant::now(),
            });
        }
        for r in requests {
            hub.send(
                r.seat,
                ToSeat::Assign {
                    t,
                    robot: r.robot,
                    kind: if r.kind == InterventionKind::Teleop { "teleop" } else { "reset" },
                    observation: r.observation.to_vec(),
                    proposed: r.proposed.to_vec(),
                    deadline_ms: hub.timeout.as_millis() as u64,
                    drawing: r.drawing.cloned(),
                },
            );
        }
        // Wait until every connected seat has answered, or the time is up.
        let mut current = hub.current.lock().expect("invariant: the hub's lock is not poisoned");
        loop {
            let waiting = current
                .as_ref()
                .is_some_and(|c| c.open.iter().any(|o| o.answer.is_none() && hub.connected(o.seat)));
            let now = Instant::now();
            if !waiting || now >= deadline {
                break;
            }
            current = hub.changed.wait_timeout(current, deadline - now).expect("invariant: not poisoned").0;
        }
        let done = current.take();
        drop(current);
        for open in done.map(|d| d.open).unwrap_or_default() {
            let answered = open.answer.is_some();
            answers.push(open.answer.unwrap_or(PersonAnswer::NoAnswer));
            hub.send(open.seat, ToSeat::Done { t, answered });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Current, Curves, Hub, Open, Refusal};
    use fleet_framework::{ActionSpace, InterventionKind, PersonAnswer, Spaces};
    use std::time::{Duration, Instant};

    #[test]
    fn a_discrete_action_must_be_one_of_the_actions() {
        let hub = Hub::new(1, Duration::from_secs(1), None);
        let spaces = Spaces { observation_dims: 4, image: None, action: ActionSpace::Discrete { n: 4 } };
        *hub.setup.lock().expect("lock") = Some((spaces, Vec::new()));
        let open = Open { seat: 0, robot: 1, kind: InterventionKind::Teleop, answer: None };
        *hub.current.lock().expect("lock") =
            Some(Current { t: 7, open: vec![open], asked_at: Instant::now() });
        for wrong in [1.5, 4.0, -1.0] {
            let refused = hub.answer(0, 7, 1, PersonAnswer::Action(vec![wrong])).expect_err("refused");
            assert_eq!(refused, Refusal::NotAnAction { last: 3, got: vec![wrong] });
            assert!(refused.to_string().contains("one of 0 … 3"), "{refused}");
        }
        assert!(hub.answer(0, 7, 1, PersonAnswer::Action(vec![3.0])).is_ok());
    }

    #[test]
    fn curves_thin_to_a_bounded_even_stride() {
        let mut curves = Curves::default();
        for t in 0..5000u32 {
            curves.push([f64::from(t), 0.0, 0.0, 0.0, 0.0]);
        }
        let ts: Vec<f64> = curves.points.iter().map(|p| p[0]).collect();
        assert!(ts.len() <= Hub::CURVE_POINTS && ts.len() > Hub::CURVE_POINTS / 2, "{}", ts.len());
        assert_eq!(ts[0], 0.0);
        // Evenly spaced over the whole run: the stride doubled each time the curve filled.
        let stride = ts[1] - ts[0];
        assert!(ts.windows(2).all(|w| w[1] - w[0] == stride), "uneven: {stride}");
        assert!(ts[ts.len() - 1] >= 5000.0 - stride);
    }
}
