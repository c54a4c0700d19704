//! Coordinated shared autonomy: one operator corrects two robots that are scheduled so that only
//! one of them may need a correction at a time (Hagenow et al., "Coordinated Multi-Robot Shared
//! Autonomy Based on Scheduling and Demonstrations").
//!
//! The method, and where each equation lives:
//!
//! | Paper | What | Here |
//! |---|---|---|
//! | eq. 1, §III | demonstrations of the sanding task | [`demonstrations::demonstrations`] |
//! | eq. 2–3 | monotonic time warps, weighted loss | [`warping::dtw_path`], [`warping::weighted_loss`], [`warping::align`] |
//! | §II-B1 | mean behaviour μ̂(t) | [`warping::TaskModel::learn`] |
//! | eq. 4–5 | augmented state, mean warp gradient | [`warping::TaskModel::augmented_mean`] |
//! | eq. 6 | demonstration variance σ²_D(t) | [`warping::TaskModel::variance`] |
//! | eq. 7 | bounded PCA correction, final command | [`warping::CorrectionDirection`], [`warping::TaskModel::command`] |
//! | eq. 9 | Beta posterior | [`confidence::posterior`] |
//! | eq. 10–11 | Beta prior from the variance | [`confidence::beta_prior`], [`confidence::prior_moments`] |
//! | eq. 12 | conf(t) from the Beta CDF (statrs) | [`confidence::is_confident`] |
//! | eq. 13 | T_total | [`schedule::Schedule::total_time`] |
//! | eq. 14 | ψ̇^min, ψ̇^max | [`warping::TaskModel::gradient_min`], [`warping::TaskModel::gradient_max`] |
//! | eq. 15–16 | global time, conf_i(t) | [`schedule::RobotPlan::reference_time`], [`schedule::RobotPlan::conf`] |
//! | eq. 17 | ψ̇^F, ψ̇^S | [`margins::Rates::of`] |
//! | eq. 18 | response of the other robot | [`margins::response`] |
//! | Alg. 1 | both robots high confidence | [`margins::high_confidence`] |
//! | Alg. 2 | SUFFICIENT_MARGINS, CHECK_MARGIN | [`margins::sufficient_margins`], [`margins::check_margin`] |
//! | eq. 19–20, §II-C | constraints, anytime sampling, fall-backs | [`schedule::Schedule::is_feasible`], [`schedule::optimize`] |
//! | eq. 21 | append executions and corrections | [`confidence::Observations::record`], [`warping::TaskModel::append_execution`] |
//! | §III | the simulated study | [`study::run_trial`], [`execution::execute_pair`] |
//!
//! Time is counted in samples of the reference demonstration's sample period Δt_s.
//!
//! In the ECS, the robots and the operator are entities; the task model, the corrections
//! observed, the confidence and the active schedule are resources; each `app.update()` of an app
//! with [`CorrectivePlugin`] is one pair of executions: update the confidence, sample a
//! schedule, execute it, record the corrections ([`CorrectiveSystems`], in that order). The
//! numerical core is plain functions the systems call.
//!
//! Interpretation choices:
//! - Eq. 21 moves the mean behaviour μ̂ with every execution; the warp statistics (eq. 5, 14)
//!   and the prior's variance stay those of the demonstrations, so a schedule that was feasible
//!   stays feasible as high-confidence samples only grow (§II-C).
//! - Corrections are observed only where the robot was low confidence (the operator watches
//!   nothing else), so a high-confidence sample never turns low again.
//! - The robots' times t_i are continuous (a correction moves a robot by a fraction of Δt_s),
//!   so the low-confidence regions of eq. 19 and Algorithm 2 are taken in continuous global
//!   time, from the execution warps ([`schedule::regions_of`]): a region begins where its first
//!   low-confidence sample begins and ends where its last one ends. Sampled on the grid t_n, a
//!   low sample with ψ̇_E < 1 can lie between two grid steps, and an execution that passes
//!   through it while the other robot is low overlaps although eq. 20 and SUFFICIENT_MARGINS
//!   saw nothing. T_p and T_c of CHECK_MARGIN are those exact bounds, and "max(conf) = 1" of
//!   eq. 20 is required at every global time, which implies it on the grid.
//! - In Algorithm 2 a low-confidence region also ends and the next starts where the low robot
//!   changes without a gap (adjacent regions are adjacent in the order of their starts); a
//!   region that ends before both robots run needs no margin (the second robot's start shifts
//!   with the first robot's deviation).
//!
//! More robots and operators: [`schedule::Schedule`] holds any number of executions and
//! offsets, [`schedule::Schedule::low_confidence_regions`] gives every robot's regions and
//! [`schedule::Schedule::low_confidence_timeline`] counts low robots on the grid against M
//! operators. The sampler and the margin check are built for two robots and one operator; for N
//! robots and M operators the check generalizes by treating each operator as a resource: the
//! regions form an interval graph, a schedule is feasible when at most M regions overlap at any
//! step, and CHECK_MARGIN is run between each region and the M-th latest-ending region before it
//! (with one operator, the previous one), with all robots not in those two regions responding
//! by eq. 18. The real-time strategy generalizes Algorithm 1 by letting every high-confidence
//! robot track the slowest robot ahead of it.

pub mod confidence;
pub mod demonstrations;
pub mod execution;
pub mod margins;
pub mod plan;
pub mod schedule;
pub mod study;
pub mod warping;

use std::time::{Duration, Instant};

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;
use fleet_framework::rng::{FleetRng, stream};

use confidence::{ConfidenceConfig, ConfidenceModel, Observations, high_confidence_fraction};
use demonstrations::{SandingTaskConfig, Workpiece};
use execution::{OperatorModel, PairOutcome, execute_pair};
use schedule::{SamplingConfig, Schedule, ScheduleSource, optimize, serial_schedule};
use study::PairRecord;
use warping::TaskModel;

/// Why a corrective-autonomy configuration was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CorrectiveError {
    /// A value is out of its range.
    #[error("field `{field}`: {message}")]
    Invalid {
        /// The field, relative to its configuration.
        field: String,
        /// What is wrong.
        message: String,
    },
}

impl CorrectiveError {
    fn invalid(field: &str, message: &str) -> Self {
        Self::Invalid { field: field.to_owned(), message: message.to_owned() }
    }
}

/// The phases of one pair of executions, in this order (chained by [`CorrectivePlugin`]).
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CorrectiveSystems {
    /// conf(t) from the prior and the corrections observed so far.
    Confidence,
    /// The anytime sampler picks the schedule.
    Schedule,
    /// The robots execute it, the operator corrects.
    Execute,
    /// Corrections and executed behaviours join the observations and the model.
    Observe,
}

/// A robot of the corrective-autonomy pair.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScheduledRobot {
    /// Its index in the schedule.
    pub index: usize,
}

/// The workpiece a robot sands this execution.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct CurrentWorkpiece(pub Workpiece);

/// What a robot's last execution observed: corrections per reference sample and its behaviour.
#[derive(Component, Clone, Debug, Default, PartialEq)]
pub struct ExecutionRecord {
    /// At each reference sample watched, whether it was corrected.
    pub observed: Vec<Option<bool>>,
    /// The executed behaviour on the reference samples.
    pub executed: Vec<demonstrations::State>,
}

/// The operator who corrects the robots.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Operator;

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
}

/// The schedule in force, if one has been chosen.
#[derive(Resource, Clone, Debug, Default)]
pub struct ActiveSchedule {
    /// The schedule.
    pub schedule: Option<Schedule>,
    /// Where it came from.
    pub source: Option<ScheduleSource>,
}

/// The sampler's settings.
#[derive(Resource, Clone, Copy, Debug)]
pub struct Sampling(pub SamplingConfig);

/// Wall time spent sampling schedules (not part of any reproducible output).
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct SamplingClock {
    /// Total time.
    pub elapsed: Duration,
    /// Schedules sampled.
    pub schedules: usize,
}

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

/// One record per pair of executions.
#[derive(Resource, Clone, Debug, Default)]
pub struct PairLog(pub Vec<PairRecord>);

/// A schedule was chosen for the next pair.
#[derive(Message, Clone, Copy, Debug, PartialEq)]
pub struct ScheduleChosen {
    /// Its T_total in samples.
    pub total_time: f64,
    /// Where it came from.
    pub source: ScheduleSource,
}

/// A pair of executions finished.
#[derive(Message, Clone, Copy, Debug, PartialEq, Eq)]
pub struct PairExecuted {
    /// Steps with both robots low confidence.
    pub overlaps: usize,
    /// Steps with a correction.
    pub corrections: usize,
}

/// Corrective shared autonomy for two robots and one operator on a learned task model.
#[derive(Clone, Debug)]
pub struct CorrectivePlugin {
    /// The task model learned from the demonstrations.
    pub model: TaskModel,
    /// The task, for workpieces.
    pub task: SandingTaskConfig,
    /// Prior and confidence test.
    pub confidence: ConfidenceConfig,
    /// The sampler.
    pub sampling: SamplingConfig,
    /// Share of the variable strokes painted on each workpiece.
    pub correction_rate: f64,
    /// The operator's error rate.
    pub error_rate: f64,
    /// The seed of the run.
    pub seed: u64,
    /// The trial, for distinct random streams.
    pub trial: usize,
}

impl Plugin for CorrectivePlugin {
    fn build(&self, app: &mut App) {
        let n = self.model.len();
        let confidence = ConfidenceModel::new(&self.model.variance, self.confidence);
        let observations = Observations::new(n);
        let conf = confidence.confidence(&observations);
        let world = app.world_mut();
        for index in 0..2 {
            world.spawn((ScheduledRobot { index }, ExecutionRecord::default()));
        }
        world.spawn((Operator, OperatorModel { error_rate: self.error_rate }));
        let purpose = |p: &str| stream(self.seed, &format!("corrective-{p}-{}", self.trial));
        app.insert_resource(CorrectiveModel(self.model.clone()))
            .insert_resource(SandingTask { task: self.task.clone(), correction_rate: self.correction_rate })
            .insert_resource(ConfidenceState { model: confidence, observations, conf })
            .insert_resource(Sampling(self.sampling))
            .insert_resource(CorrectiveRngs {
                sampling: purpose("sampling"),
                workpieces: purpose("workpieces"),
                operator: purpose("operator"),
            })
            .init_resource::<ActiveSchedule>()
            .init_resource::<SamplingClock>()
            .init_resource::<PairLog>()
            .add_message::<ScheduleChosen>()
            .add_message::<PairExecuted>()
            .configure_sets(
                Update,
                (
                    CorrectiveSystems::Confidence,
                    CorrectiveSystems::Schedule,
                    CorrectiveSystems::Execute,
                    CorrectiveSystems::Observe,
                )
                    .chain(),
            )
            .add_systems(Update, update_confidence.in_set(CorrectiveSystems::Confidence))
            .add_systems(Update, plan_schedule.in_set(CorrectiveSystems::Schedule))
            .add_systems(Update, execute_schedule.in_set(CorrectiveSystems::Execute))
            .add_systems(Update, record_corrections.in_set(CorrectiveSystems::Observe));
    }
}

/// conf(t) from the prior and the observations (eq. 9, 12).
pub fn update_confidence(mut state: ResMut<ConfidenceState>) {
    let conf = state.model.confidence(&state.observations);
    state.conf = conf;
}

/// Samples a schedule for the current confidence, falling back on the previous or serial one.
pub fn plan_schedule(
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    sampling: Res<Sampling>,
    mut rngs: ResMut<CorrectiveRngs>,
    mut active: ResMut<ActiveSchedule>,
    mut clock: ResMut<SamplingClock>,
    mut chosen: MessageWriter<ScheduleChosen>,
) {
    let started = Instant::now();
    let out = optimize(&model.0, &state.conf, active.schedule.as_ref(), &sampling.0, &mut rngs.sampling);
    clock.elapsed += started.elapsed();
    clock.schedules += 1;
    chosen.write(ScheduleChosen { total_time: out.schedule.total_time(), source: out.source });
    active.schedule = Some(out.schedule);
    active.source = Some(out.source);
}

/// Draws a workpiece per robot and executes the active schedule with the operator.
pub fn execute_schedule(
    model: Res<CorrectiveModel>,
    task: Res<SandingTask>,
    state: Res<ConfidenceState>,
    active: Res<ActiveSchedule>,
    operator: Query<&OperatorModel, With<Operator>>,
    mut robots: Query<(&ScheduledRobot, &mut ExecutionRecord)>,
    mut rngs: ResMut<CorrectiveRngs>,
    mut log: ResMut<PairLog>,
    mut commands: Commands,
    entities: Query<(Entity, &ScheduledRobot)>,
    mut executed: MessageWriter<PairExecuted>,
) {
    let (Some(schedule), Ok(&operator)) = (active.schedule.as_ref(), operator.single()) else { return };
    let rngs = &mut *rngs;
    let mut workpieces = vec![None; 2];
    for (entity, robot) in &entities {
        let w = Workpiece::random(&task.task, task.correction_rate, &mut rngs.workpieces);
        commands.entity(entity).insert(CurrentWorkpiece(w.clone()));
        workpieces[robot.index] = Some(w);
    }
    let workpieces: Vec<Workpiece> = workpieces.into_iter().flatten().collect();
    let outcome: PairOutcome =
        execute_pair(schedule, &model.0, &state.conf, &workpieces, operator, &mut rngs.operator);
    for (robot, mut record) in &mut robots {
        record.observed = outcome.observed[robot.index].clone();
        record.executed = outcome.executed[robot.index].clone();
    }
    executed.write(PairExecuted { overlaps: outcome.overlaps, corrections: outcome.corrections });
    log.0.push(PairRecord {
        total_time: schedule.total_time(),
        serial_time: serial_schedule(&model.0, &state.conf, 2).total_time(),
        high_confidence_fraction: high_confidence_fraction(&state.conf),
        overlaps: outcome.overlaps,
        corrections: outcome.corrections,
        executed_steps: outcome.steps,
        source: active.source.unwrap_or(ScheduleSource::Serial),
        schedule: Some((schedule.clone(), state.conf.clone())),
    });
}

/// Appends the corrections observed and the executed behaviours (eq. 21).
pub fn record_corrections(
    robots: Query<&ExecutionRecord, With<ScheduledRobot>>,
    mut state: ResMut<ConfidenceState>,
    mut model: ResMut<CorrectiveModel>,
) {
    for record in &robots {
        if !record.observed.is_empty() {
            state.observations.record(&record.observed);
            model.0.append_execution(&record.executed);
        }
    }
}
