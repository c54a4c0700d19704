//! The corrective plugin: one control tick of Δt_s per `app.update()`.
//!
//! A *round* is one execution per robot, each on a new workpiece. At the first tick of a round
//! the confidence is updated and the sampler chooses the schedule; then, tick by tick, the
//! robots sense whether they are low confidence, operators attend them, corrections arrive as
//! [`Correction`] messages (from the simulated operator, an adversary, or from outside — a
//! person or a real robot's interface writes the same message), every robot adapts its
//! increment (eq. 18 and Algorithm 1 when paired; the clock strategy otherwise) and moves; when
//! every robot has finished, the corrections observed join the confidence and the executed
//! behaviours the model (eq. 21). The sets run in this order:
//!
//! [`CorrectiveSystems::Plan`] → [`Sense`](CorrectiveSystems::Sense) →
//! [`Correct`](CorrectiveSystems::Correct) → [`Adapt`](CorrectiveSystems::Adapt) →
//! [`Advance`](CorrectiveSystems::Advance) → [`Observe`](CorrectiveSystems::Observe)

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;
use rand::Rng;

use super::confidence::{ConfidenceConfig, ConfidenceModel, Observations, high_confidence_fraction};
use super::coordination::{Coordination, Team, track};
use super::demonstrations::{SandingTaskConfig, State, Workpiece};
use super::execution::OperatorModel;
use super::margins::{Rates, paired_steps};
use super::sampler::{Feasible, Problem, SamplerChoice, ScheduleSampler};
use super::schedule::{SamplingConfig, Schedule, ScheduleSource};
use super::warping::TaskModel;
use fleet_framework::rng::{FleetRng, stream};

mod records;
mod systems;

pub use records::*;
pub use systems::*;

/// The phases of a control tick, in this order (chained by [`CorrectivePlugin`]).
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CorrectiveSystems {
    /// The tick's messages are updated (a tick runs `Update` alone, without bevy's `First`).
    Messages,
    /// At a round's first tick: conf(t) from the observations, the schedule, the workpieces.
    Plan,
    /// Which robots are low confidence, and which operator is at which robot.
    Sense,
    /// Operators write their corrections.
    Correct,
    /// Each robot's increment: the corrected one's, the others' adaptation.
    Adapt,
    /// The robots move; those that have not started wait for their offset.
    Advance,
    /// At a round's end: observations, eq. 21, the round's record.
    Observe,
}

/// A robot of the schedule.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScheduledRobot {
    /// Its index in the schedule.
    pub index: usize,
}

/// Where a robot is along its execution, in schedule time (the global time at which its
/// scheduled execution would be where it is).
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
pub struct Progress {
    /// t_i.
    pub time: f64,
    /// Whether it has started.
    pub started: bool,
    /// Whether it has finished.
    pub finished: bool,
    /// Whether it runs this tick (started and not finished when the tick began).
    pub running: bool,
    /// Low confidence at its reference sample this tick.
    pub low: bool,
    /// The tick it finished at, counted from the round's start.
    pub finished_at: usize,
    /// The increment chosen this tick.
    pub step: f64,
}

/// The workpiece a robot sands this round.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct CurrentWorkpiece(pub Workpiece);

/// What a robot's execution observed: corrections per reference sample and its behaviour.
#[derive(Component, Clone, Debug, Default, PartialEq)]
pub struct ExecutionRecord {
    /// At each reference sample watched, whether it was corrected.
    pub observed: Vec<Option<bool>>,
    /// The executed behaviour on the reference samples.
    pub executed: Vec<State>,
}

/// An operator who corrects the robots.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Operator {
    /// Its index.
    pub index: usize,
}

/// The robot an operator is at this tick, and the last one they were at.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Attending {
    /// The robot (by index) the operator is at, if any.
    pub robot: Option<usize>,
    /// The robot they were at last.
    pub last: Option<usize>,
}

/// A correction of a robot this tick: the input u ∈ [−1, 1] along the admissible direction
/// (eq. 7). Applied to a low-confidence robot with an operator at it; others ignore it.
#[derive(Message, Clone, Copy, Debug, PartialEq)]
pub struct Correction {
    /// The robot, by index.
    pub robot: usize,
    /// The input.
    pub u: f64,
}

/// A schedule was chosen for a round.
#[derive(Message, Clone, Copy, Debug, PartialEq)]
pub struct ScheduleChosen {
    /// The round.
    pub round: usize,
    /// Its T_total in samples.
    pub total_time: f64,
    /// Where it came from.
    pub source: ScheduleSource,
}

/// A round of executions finished.
#[derive(Message, Clone, Copy, Debug, PartialEq, Eq)]
pub struct RoundFinished {
    /// The round.
    pub round: usize,
    /// Ticks with a low-confidence robot that no operator attended.
    pub overlaps: usize,
    /// Ticks with a correction.
    pub corrections: usize,
}

/// The task model (μ̂, warp statistics, corrections).
#[derive(Resource, Clone, Debug)]
pub struct CorrectiveModel(pub TaskModel);

/// The sanding task, for drawing workpieces.
#[derive(Resource, Clone, Debug)]
pub struct SandingTask {
    /// The task.
    pub task: SandingTaskConfig,
    /// Share of the variable strokes painted on each workpiece.
    pub correction_rate: f64,
}

/// The prior and the corrections observed so far, and the confidence they give.
#[derive(Resource, Clone, Debug)]
pub struct ConfidenceState {
    /// The priors.
    pub model: ConfidenceModel,
    /// z_t, as counts.
    pub observations: Observations,
    /// conf(t) at each reference sample.
    pub conf: Vec<bool>,
    /// Whether a round's observations are recorded (off: the confidence is frozen).
    pub learning: bool,
}

/// The schedule in force, if one has been chosen, with its proof of feasibility.
#[derive(Resource, Clone, Debug, Default)]
pub struct ActiveSchedule {
    /// The schedule.
    pub schedule: Option<Schedule>,
    /// Where it came from.
    pub source: Option<ScheduleSource>,
    /// Why it may run; `None` if the sampler returned a schedule the check refuses.
    pub feasible: Option<Feasible>,
}

/// The team of this app.
#[derive(Resource, Clone, Copy, Debug)]
pub struct TeamConfig(pub Team);

/// The sampler in use.
#[derive(Resource)]
pub struct Sampler(pub Box<dyn ScheduleSampler>);

/// The generators of the plugin, one stream each.
#[derive(Resource, Debug)]
pub struct CorrectiveRngs {
    /// Candidate schedules.
    pub sampling: FleetRng,
    /// Workpieces.
    pub workpieces: FleetRng,
    /// The operator's corrections and errors.
    pub operator: FleetRng,
}

/// The round in progress.
#[derive(Resource, Clone, Debug, Default)]
pub struct Round {
    /// Rounds finished.
    pub number: usize,
    /// Whether a round is in progress.
    pub running: bool,
    /// Ticks of this round so far.
    pub tick: usize,
    /// The tick limit of this round.
    pub limit: usize,
    /// Ticks with an unattended low-confidence robot.
    pub overlaps: usize,
    /// Ticks with a correction.
    pub corrections: usize,
    /// Operator-ticks with no low-confidence robot to attend.
    pub operator_idle: usize,
    /// Times an operator went to a different robot.
    pub switches: usize,
    /// Stretches of low confidence so far: (robot, first tick, one past the last).
    pub stretches: Vec<(usize, usize, usize)>,
    /// Per robot: the first tick of its current stretch, if it is low.
    pub open: Vec<Option<usize>>,
}

/// Who writes the corrections.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Corrector {
    /// The simulated operator of the paper's study.
    #[default]
    Simulated,
    /// An operator who tries to cause an overlap ([`super::adversary`]).
    Adversary,
    /// Nobody inside the app: corrections come as messages from outside.
    External,
}

/// The input each operator holds this tick, by operator index, when corrections come from
/// outside ([`Corrector::External`]): a person's key, gamepad or slider. An operator at a
/// low-confidence robot with an input other than 0 corrects it ([`external_operator`]); an input
/// of 0 is no correction at all (the robot follows its program and its confidence may rise).
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct ExternalInput(pub Vec<f64>);

/// One tick as it happened, for a log of a session ([`TickLog`]).
#[derive(Clone, Debug, PartialEq)]
pub struct TickRow {
    /// Rounds finished before this tick's round.
    pub round: usize,
    /// The tick, counted from the round's start.
    pub tick: usize,
    /// The robots low confidence at this tick.
    pub low: Vec<usize>,
    /// The robot the first operator is at, if any.
    pub attended: Option<usize>,
    /// The first operator's input this tick ([`ExternalInput`]; `None` for the simulated operator).
    pub input: Option<f64>,
    /// The robot a correction was applied to, with its input u and reference sample.
    pub corrected: Option<(usize, f64, usize)>,
    /// The corrected robot's force without the correction (the model's mean there, N).
    pub nominal_force: Option<f64>,
    /// The corrected robot's commanded force (eq. 7, N).
    pub force: Option<f64>,
    /// Each robot's increment this tick, in reference samples.
    pub steps: Vec<f64>,
}

/// A log of every tick, kept when the resource is present (a session inserts it).
#[derive(Resource, Clone, Debug, Default)]
pub struct TickLog(pub Vec<TickRow>);

/// Who writes the corrections now (a study switches from the simulated operator to the adversary).
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct CorrectorInUse(pub Corrector);

/// Corrective shared autonomy for N robots and M operators on a learned task model, one control
/// tick per update. The simulated operator comes with it; for [`Corrector::Adversary`] add the
/// [`AdversaryPlugin`](super::adversary::AdversaryPlugin) too (a study does).
#[derive(Clone, Debug)]
pub struct CorrectivePlugin {
    /// The task model learned from the demonstrations.
    pub model: TaskModel,
    /// The task, for workpieces.
    pub task: SandingTaskConfig,
    /// Prior and confidence test.
    pub confidence: ConfidenceConfig,
    /// The sampler's settings.
    pub sampling: SamplingConfig,
    /// The sampler.
    pub sampler: SamplerChoice,
    /// Robots, operators, coordination.
    pub team: Team,
    /// Share of the variable strokes painted on each workpiece.
    pub correction_rate: f64,
    /// The operator's error rate.
    pub error_rate: f64,
    /// Who corrects.
    pub corrector: Corrector,
    /// The seed of the run.
    pub seed: u64,
    /// The trial, for distinct random streams.
    pub trial: usize,
}

impl Plugin for CorrectivePlugin {
    fn build(&self, app: &mut App) {
        if let Err(e) = self.team.check() {
            panic!("corrective plugin, team: {e}");
        }
        let n = self.model.len();
        let confidence = ConfidenceModel::new(&self.model.variance, self.confidence);
        let observations = Observations::new(n);
        let conf = confidence.confidence(&observations);
        let sampler = super::sampler::build(&self.sampler, &self.sampling);
        let world = app.world_mut();
        for index in 0..self.team.robots {
            world.spawn((ScheduledRobot { index }, Progress::default(), ExecutionRecord::default()));
        }
        for index in 0..self.team.operators {
            world.spawn((
                Operator { index },
                Attending::default(),
                OperatorModel { error_rate: self.error_rate },
            ));
        }
        let purpose = |p: &str| stream(self.seed, &format!("corrective-{p}-{}", self.trial));
        app.insert_resource(CorrectiveModel(self.model.clone()))
            .insert_resource(SandingTask { task: self.task.clone(), correction_rate: self.correction_rate })
            .insert_resource(ConfidenceState { model: confidence, observations, conf, learning: true })
            .insert_resource(TeamConfig(self.team))
            .insert_resource(Sampler(sampler))
            .insert_resource(CorrectiveRngs {
                sampling: purpose("sampling"),
                workpieces: purpose("workpieces"),
                operator: purpose("operator"),
            })
            .init_resource::<ActiveSchedule>()
            .init_resource::<Round>()
            .init_resource::<PairLog>()
            .add_message::<Correction>()
            .add_message::<ScheduleChosen>()
            .add_message::<RoundFinished>()
            .configure_sets(
                Update,
                (
                    CorrectiveSystems::Messages,
                    CorrectiveSystems::Plan,
                    CorrectiveSystems::Sense,
                    CorrectiveSystems::Correct,
                    CorrectiveSystems::Adapt,
                    CorrectiveSystems::Advance,
                    CorrectiveSystems::Observe,
                )
                    .chain(),
            )
            .add_systems(Update, plan_round.in_set(CorrectiveSystems::Plan))
            .add_systems(Update, sense.in_set(CorrectiveSystems::Sense))
            // Within a set, in this order: the increments, then their log; the sanding, then the
            // move.
            .add_systems(
                Update,
                (adapt, log_tick.run_if(resource_exists::<TickLog>)).chain().in_set(CorrectiveSystems::Adapt),
            )
            .add_systems(Update, (sand, advance).chain().in_set(CorrectiveSystems::Advance))
            .add_systems(Update, observe.in_set(CorrectiveSystems::Observe));
        app.insert_resource(CorrectorInUse(self.corrector))
            .insert_resource(ExternalInput(vec![0.0; self.team.operators]))
            .add_systems(
                Update,
                simulated_operator
                    .in_set(CorrectiveSystems::Correct)
                    .run_if(|c: Res<CorrectorInUse>| c.0 == Corrector::Simulated),
            )
            .add_systems(
                Update,
                external_operator
                    .in_set(CorrectiveSystems::Correct)
                    .run_if(|c: Res<CorrectorInUse>| c.0 == Corrector::External),
            );
    }
}
