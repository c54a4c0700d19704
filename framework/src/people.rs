//! People as some of the M humans: their actions come from outside the program (a browser seat,
//! a joystick, a real operator's console) instead of the algorithmic supervisor π_H.
//!
//! [`PeoplePlugin`] names which humans are people and installs a [`PeopleInput`], the one thing
//! a front end implements. Each step:
//!
//! - before allocation (Allocate), the input says who is there ([`PeopleInput::present`]); a
//!   person who is not is *away* ([`HumanStatus::away`]): assigned nothing, and the robot they
//!   held is released to the others;
//! - in Intervene, the input is asked once for every robot a person holds
//!   ([`PeopleInput::exchange`]): an action for a teleoperated robot, or the confirmation of a
//!   hard reset for a robot in a constraint state (confirmed once, it then lasts t_R steps; until
//!   then it does not progress). A teleoperation the person does not answer in time lets the
//!   robot's own policy act for that step: it is counted, and it never enters D as a human label.
//!
//! The input decides how long to wait (a step rate, a time-out); the fleet waits for its answer.
//! Each person's pairs enter D with the human's index and the step ([`HumanDataset`](crate::HumanDataset)).

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

use crate::drawing::{ActionKey, Drawing};
use crate::environment::{EnvironmentKeys, EnvironmentSpaces, Spaces};
use crate::fleet::{
    Batch, FleetClock, FleetIndex, HumanStatus, InterventionKind, Mode, Observations, ProposedActions,
    RobotStates,
};
use crate::humans::{Drawings, HumanInput};
use crate::sets::{AllocateSystems, InterveneSystems};
use crate::snapshot::{StateAppExt, StateError, decode, encode};

/// What a person is asked this step about one robot they hold.
#[derive(Clone, Copy, Debug)]
pub struct PersonRequest<'a> {
    /// The person's seat: their position in [`People::humans`].
    pub seat: usize,
    /// Their human index.
    pub human: usize,
    /// The robot.
    pub robot: usize,
    /// Teleoperation (an action is wanted) or a hard reset (a confirmation is wanted).
    pub kind: InterventionKind,
    /// The robot's observation at the start of the step.
    pub observation: &'a [f32],
    /// The robot's own policy's action, which acts if the person does not answer.
    pub proposed: &'a [f32],
    /// The robot as its environment draws it, if it does ([`Drawable::draw`](crate::Drawable::draw)).
    pub drawing: Option<&'a Drawing>,
}

/// A person's answer to a [`PersonRequest`].
#[derive(Clone, Debug, PartialEq)]
pub enum PersonAnswer {
    /// The action to execute (teleoperation); clipped to the action space.
    Action(Vec<f32>),
    /// The hard reset may start.
    ConfirmReset,
    /// No answer in time.
    NoAnswer,
}

/// Where the people's presence and answers come from.
pub trait PeopleInput: Send + Sync + 'static {
    /// Called once, before the first step: the environment's spaces and the keys it is
    /// teleoperated with ([`Drawable::keys`](crate::Drawable::keys)).
    fn prepare(&mut self, _spaces: &Spaces, _keys: &[ActionKey]) {}

    /// Sets `present[seat]` for every seat: whether that person can help this step (connected).
    fn present(&mut self, t: u64, present: &mut [bool]);

    /// Answers this step's `requests`, one answer each in the same order, into `answers` (cleared
    /// by the caller). May wait for the people, as long as the input allows.
    fn exchange(&mut self, t: u64, requests: &[PersonRequest<'_>], answers: &mut Vec<PersonAnswer>);
}

/// What a person did over the run.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeatStats {
    /// Teleoperation steps answered with an action (each a pair in D).
    pub actions: u64,
    /// Teleoperation steps not answered in time (the policy acted).
    pub unanswered: u64,
    /// Hard resets confirmed.
    pub resets: u64,
    /// Steps the person was away.
    pub away_steps: u64,
}

/// The people among the humans and their input; what they answered this step is the core's
/// [`HumanInput`], which [`ask_people`] writes.
#[derive(Resource)]
pub struct People {
    /// The human index of each seat.
    pub humans: Vec<usize>,
    /// Each seat's figures.
    pub seats: Vec<SeatStats>,
    prepared: bool,
    confirmed: Vec<Option<usize>>,
    seat_of: Vec<Option<usize>>,
    input: Box<dyn PeopleInput>,
    present: Vec<bool>,
    answers: Vec<PersonAnswer>,
}

impl People {
    /// The seat of human `h`, if a person.
    pub fn seat_of(&self, human: usize) -> Option<usize> {
        self.seat_of.get(human).copied().flatten()
    }
}

/// Makes the humans `humans` (indices) people whose answers come from `input`. Add it after the
/// [`FleetPlugin`](crate::FleetPlugin).
pub struct PeoplePlugin {
    humans: Vec<usize>,
    input: std::sync::Mutex<Option<Box<dyn PeopleInput>>>,
}

impl PeoplePlugin {
    /// People at the human indices `humans` (each below M, no repeats), answering through `input`.
    pub fn new(humans: Vec<usize>, input: Box<dyn PeopleInput>) -> Self {
        Self { humans, input: std::sync::Mutex::new(Some(input)) }
    }
}

impl Plugin for PeoplePlugin {
    fn build(&self, app: &mut App) {
        let input = self
            .input
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
            .expect("invariant: a PeoplePlugin is built once");
        let config = app.world().resource::<crate::FleetConfig>().clone();
        let mut seat_of = vec![None; config.humans];
        for (seat, &h) in self.humans.iter().enumerate() {
            assert!(h < config.humans, "PeoplePlugin: human {h} of {}", config.humans);
            assert!(seat_of[h].is_none(), "PeoplePlugin: human {h} is named twice");
            seat_of[h] = Some(seat);
        }
        let n = config.robots;
        let wanted = seat_of.iter().map(Option::is_some).collect();
        app.insert_resource(Drawings { wanted, robots: vec![None; n] })
            .insert_resource(People {
                humans: self.humans.clone(),
                seats: vec![SeatStats::default(); self.humans.len()],
                prepared: false,
                confirmed: vec![None; n],
                seat_of,
                input,
                present: vec![true; self.humans.len()],
                answers: Vec::new(),
            })
            .add_systems(Update, mark_away.in_set(AllocateSystems::Availability))
            .add_systems(Update, ask_people.in_set(InterveneSystems::Request))
            .add_state_part("people", save_people, restore_people);
    }
}

/// Allocate/Availability: who of the people is there.
pub fn mark_away(
    clock: Res<FleetClock>,
    index: Res<FleetIndex>,
    spaces: Option<Res<EnvironmentSpaces>>,
    keys: Option<Res<EnvironmentKeys>>,
    mut people: ResMut<People>,
    mut humans: Query<&mut HumanStatus>,
) {
    let people = &mut *people;
    if !people.prepared
        && let Some(spaces) = spaces
    {
        people.input.prepare(&spaces.0, keys.as_ref().map_or(&[][..], |k| &k.0));
        people.prepared = true;
    }
    people.present.fill(true);
    people.input.present(clock.t, &mut people.present);
    for (seat, &h) in people.humans.iter().enumerate() {
        let away = !people.present[seat];
        people.seats[seat].away_steps += u64::from(away);
        if let Ok(mut status) = humans.get_mut(index.humans[h]) {
            status.away = away;
        }
    }
}

/// Intervene/Request: asks the people about the robots they hold, and writes their answers
/// into [`HumanInput`].
pub fn ask_people(
    clock: Res<FleetClock>,
    robots: Res<RobotStates>,
    observations: Res<Observations>,
    proposed: Res<ProposedActions>,
    drawings: Res<Drawings>,
    mut people: ResMut<People>,
    mut input: ResMut<HumanInput>,
) {
    let (people, input) = (&mut *people, &mut *input);
    if input.actions.cols() != proposed.0.cols() {
        input.actions = Batch::zeros(robots.human.len(), proposed.0.cols());
    }
    input.unanswered.fill(false);
    input.reset_waiting.fill(false);
    input.answered.fill(false);
    let mut requests = Vec::new();
    for (r, human) in robots.human.iter().enumerate() {
        let Some((h, seat)) = human.and_then(|h| people.seat_of(h).map(|s| (h, s))) else {
            people.confirmed[r] = None;
            continue;
        };
        if !robots.constraint[r] {
            people.confirmed[r] = None;
        }
        // A person still taking over the robot (switching latency) is not asked yet.
        if !matches!(robots.mode[r], Mode::Teleop | Mode::Reset) {
            continue;
        }
        let kind = if robots.constraint[r] { InterventionKind::HardReset } else { InterventionKind::Teleop };
        // A reset this person confirmed goes on without asking again.
        if kind == InterventionKind::HardReset && people.confirmed[r] == Some(h) {
            continue;
        }
        requests.push(PersonRequest {
            seat,
            human: h,
            robot: r,
            kind,
            observation: observations.0.row(r),
            proposed: proposed.0.row(r),
            drawing: drawings.robots.get(r).and_then(Option::as_ref),
        });
    }
    if requests.is_empty() {
        return;
    }
    people.answers.clear();
    people.input.exchange(clock.t, &requests, &mut people.answers);
    for (k, request) in requests.iter().enumerate() {
        let answer = people.answers.get(k).unwrap_or(&PersonAnswer::NoAnswer);
        let (r, stats) = (request.robot, &mut people.seats[request.seat]);
        match (request.kind, answer) {
            (InterventionKind::Teleop, PersonAnswer::Action(action))
                if action.len() == input.actions.cols() =>
            {
                input.actions.row_mut(r).copy_from_slice(action);
                input.answered[r] = true;
                stats.actions += 1;
            }
            (InterventionKind::Teleop, _) => {
                input.unanswered[r] = true;
                stats.unanswered += 1;
            }
            (InterventionKind::HardReset, PersonAnswer::ConfirmReset) => {
                people.confirmed[r] = Some(request.human);
                stats.resets += 1;
            }
            (InterventionKind::HardReset, _) => input.reset_waiting[r] = true,
        }
    }
}

type PeopleState = (Vec<SeatStats>, Vec<Option<usize>>);

fn save_people(world: &World) -> Result<Vec<u8>, StateError> {
    let people = world.resource::<People>();
    Ok(encode(&(people.seats.clone(), people.confirmed.clone())))
}

fn restore_people(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    let (seats, confirmed): PeopleState = decode(bytes)?;
    let mut people = world.resource_mut::<People>();
    if seats.len() != people.seats.len() || confirmed.len() != people.confirmed.len() {
        return Err(StateError::Mismatch(format!(
            "the state has {} seats and {} robots, the run {} and {}",
            seats.len(),
            confirmed.len(),
            people.seats.len(),
            people.confirmed.len()
        )));
    }
    people.seats = seats;
    people.confirmed = confirmed;
    Ok(())
}
