//! A participant's session of the pilot study (the corrective-autonomy paper, §III, its last
//! paragraph): one operator corrects the robots under two conditions, the **serial** baseline
//! (one robot at a time) and the **parallel** schedules of the scheduler, K executions each.
//!
//! The session starts from a learned confidence: a warm-up of executions corrected by the
//! simulated operator (the same for every participant, like the paper's "final parallel
//! solution found by the scheduler"). Each condition then starts from that state and, when the
//! protocol says so, updates the confidence and the model between its rounds; both conditions
//! sand the same workpieces. The order of the conditions alternates with the participant's
//! number (counterbalanced), or is fixed. Who corrects is the caller's choice: the simulated
//! operator (a fast, deterministic session) or a person through [`Corrector::External`], with a
//! [`SessionPace`] that holds each tick to the wall clock and feeds their input.

use std::ops::ControlFlow;

use bevy_app::App;

use crate::driver::SandingScene;
pub use crate::protocol::{Condition, Order, ProtocolConfig, SimulatedParticipant};
use crate::sampler;
use crate::study::trial_app;
use crate::ticks::{
    ActiveSchedule, ConfidenceState, CorrectiveModel, CorrectiveRngs, Corrector, CorrectorInUse,
    CurrentWorkpiece, PairLog, PairRecord, Round, Sampler, ScheduledRobot, TickLog, TickRow,
};
use crate::warping::TaskModel;
use fleet_framework::rng::stream;
use rand::Rng as _;

/// The careless participant's hands ([`SimulatedParticipant::Careless`]), seeded by the scene's
/// seed and the participant.
pub struct Careless {
    rng: fleet_framework::rng::FleetRng,
    /// The chance of a new input at a tick: Δt_s (about once a second).
    fresh: f64,
    u: f64,
}

impl Careless {
    /// Participant `participant`'s careless hands in a session of `scene`.
    pub fn new(scene: &SandingScene, participant: usize) -> Self {
        let rng = stream(scene.seed, &format!("session-careless-{participant}"));
        Self { rng, fresh: scene.task.sample_period().min(1.0), u: 0.0 }
    }
}

impl SessionPace for Careless {
    fn before_tick(&mut self, app: &mut App, _: &At) {
        if self.rng.random::<f64>() < self.fresh {
            self.u = 2.0 * self.rng.random::<f64>() - 1.0;
        }
        app.world_mut().resource_mut::<crate::ExternalInput>().0 = vec![self.u];
    }
}

/// Where a session is, at a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct At {
    /// The condition.
    pub condition: Condition,
    /// Its place in the order (0 or 1).
    pub position: usize,
    /// The round within the condition.
    pub round: usize,
    /// Rounds in each condition.
    pub rounds: usize,
    /// Whether this tick starts a round: the schedule is chosen in it (planning, not control).
    pub planning: bool,
}

/// How a session's ticks are paced and fed: called around every tick of the conditions (the
/// warm-up runs as fast as it can). The default does nothing: a session as fast as the machine.
pub trait SessionPace {
    /// Before the tick (wait for its time; set [`crate::ExternalInput`]).
    fn before_tick(&mut self, _app: &mut App, _at: &At) {}
    /// After the tick (publish what the world shows now).
    fn after_tick(&mut self, _app: &mut App, _at: &At) {}
    /// After each round of the conditions, with the session so far (the round just finished is
    /// the last of its rounds, its ticks the last of its ticks): where a caller writes the round
    /// down as it happens. `Break` ends the session there, with the rounds so far.
    fn round_finished(&mut self, _output: &SessionOutput) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
}

/// No pacing: the session runs as fast as the machine.
pub struct Fast;

impl SessionPace for Fast {}

/// One round of a session.
#[derive(Clone, Debug)]
pub struct SessionRound {
    /// Its condition.
    pub condition: Condition,
    /// The condition's place in the order.
    pub position: usize,
    /// The round within the condition.
    pub round: usize,
    /// What happened, with the schedule used.
    pub record: PairRecord,
    /// Each robot's workpiece, `painted[pass][section]`.
    pub workpieces: Vec<Vec<Vec<bool>>>,
}

/// A participant's session.
#[derive(Clone, Debug)]
pub struct SessionOutput {
    /// The participant's number.
    pub participant: usize,
    /// The conditions in the order run.
    pub order: [Condition; 2],
    /// Every round of both conditions, in the order run.
    pub rounds: Vec<SessionRound>,
    /// Every tick of both conditions, with its condition.
    pub ticks: Vec<(Condition, TickRow)>,
    /// The task model the session started from (learned, before the warm-up's executions).
    pub model: TaskModel,
}

/// Runs participant `participant`'s session of `scene` (which must have a `protocol`), in `app`
/// (with plugins or resources of a program's own), with `corrector` correcting and `pace` around each tick
/// and after each round. The session is a function of the scene, the participant and the inputs
/// fed to the ticks: fed the same inputs again, it gives the same rounds (how an interrupted
/// session is resumed).
pub fn run_session<P: SessionPace + ?Sized>(
    app: App,
    scene: &SandingScene,
    participant: usize,
    corrector: Corrector,
    pace: &mut P,
) -> SessionOutput {
    let protocol = scene.protocol.clone().unwrap_or_default();
    let study = &scene.study;
    let model = crate::driver::learn(scene, 0);
    let mut app = trial_app(app, scene.trial(&model, 0));
    let rounds_of = |executions: usize| executions / study.team.robots;
    // The warm-up: the simulated operator, the confidence learning.
    for _ in 0..rounds_of(protocol.warmup_executions) {
        finish_round(&mut app, |app| app.update());
    }
    let start = (
        app.world().resource::<CorrectiveModel>().clone(),
        app.world().resource::<ConfidenceState>().clone(),
        app.world().resource::<ActiveSchedule>().clone(),
    );
    let order = protocol.order_of(participant);
    let mut output = SessionOutput { participant, order, rounds: Vec::new(), ticks: Vec::new(), model };
    let rounds = rounds_of(protocol.executions);
    for (position, condition) in order.into_iter().enumerate() {
        let choice = match condition {
            Condition::Serial => sampler::choice::<sampler::Serial>(()),
            Condition::Parallel => study.sampler.clone(),
        };
        let sampler = sampler::build(&choice, &study.sampling());
        let world = app.world_mut();
        world.insert_resource(start.0.clone());
        world.insert_resource(ConfidenceState { learning: protocol.learning, ..start.1.clone() });
        world.insert_resource(start.2.clone());
        world.insert_resource(Sampler(sampler));
        world.insert_resource(CorrectorInUse(corrector));
        world.insert_resource(TickLog::default());
        let seed = scene.seed;
        let purpose = |p: &str| stream(seed, &format!("session-{p}-{participant}-{}", condition.name()));
        let mut rngs = world.resource_mut::<CorrectiveRngs>();
        rngs.sampling = purpose("sampling");
        rngs.operator = purpose("operator");
        rngs.workpieces = if protocol.same_workpieces {
            stream(seed, &format!("session-workpieces-{participant}"))
        } else {
            purpose("workpieces")
        };
        for round in 0..rounds {
            let mut at = At { condition, position, round, rounds, planning: true };
            finish_round(&mut app, |app| {
                at.planning = !app.world().resource::<Round>().running;
                pace.before_tick(app, &at);
                app.update();
                pace.after_tick(app, &at);
            });
            let record =
                app.world().resource::<PairLog>().0.last().cloned().expect("invariant: a round was logged");
            let mut pieces = app.world_mut().query::<(&ScheduledRobot, &CurrentWorkpiece)>();
            let mut pieces: Vec<_> =
                pieces.iter(app.world()).map(|(r, w)| (r.index, w.0.painted.clone())).collect();
            pieces.sort_by_key(|(i, _)| *i);
            let workpieces = pieces.into_iter().map(|(_, w)| w).collect();
            output.rounds.push(SessionRound { condition, position, round, record, workpieces });
            let ticks = std::mem::take(&mut app.world_mut().resource_mut::<TickLog>().0);
            output.ticks.extend(ticks.into_iter().map(|t| (condition, t)));
            if pace.round_finished(&output).is_break() {
                return output;
            }
        }
        app.world_mut().remove_resource::<TickLog>();
    }
    output
}

/// Ticks (`tick(app)` once per tick) until the round under way, or the next one, has finished.
fn finish_round(app: &mut App, mut tick: impl FnMut(&mut App)) {
    let target = app.world().resource::<Round>().number + 1;
    while app.world().resource::<Round>().number < target {
        tick(app);
    }
}
