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
use super::sampler::{Feasible, Problem, SamplerRegistry, ScheduleSampler};
use super::schedule::{SamplingConfig, Schedule, ScheduleSource};
use super::warping::TaskModel;
use fleet_framework::rng::{FleetRng, stream};

/// The phases of a control tick, in this order (chained by [`CorrectivePlugin`]).
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CorrectiveSystems {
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

/// The closest hand-over between low-confidence stretches of different robots, in ticks
/// (negative: they overlapped); `None` with fewer than two robots' stretches.
pub fn closest_handover(stretches: &[(usize, usize, usize)]) -> Option<i64> {
    let mut best: Option<i64> = None;
    for (i, a) in stretches.iter().enumerate() {
        for b in &stretches[i + 1..] {
            if a.0 != b.0 {
                let gap = (b.1 as i64 - a.2 as i64).max(a.1 as i64 - b.2 as i64);
                best = Some(best.map_or(gap, |x: i64| x.min(gap)));
            }
        }
    }
    best
}

/// How close more than `operators` robots came to being low confidence at once: minus the
/// ticks at which they were; otherwise the smallest radius r such that, around some tick t,
/// more than `operators` robots are low somewhere in [t − r, t + r]. `None` when fewer than
/// `operators + 1` robots were ever low.
pub fn closest_call(stretches: &[(usize, usize, usize)], operators: usize, ticks: usize) -> Option<i64> {
    let robots = stretches.iter().map(|s| s.0 + 1).max().unwrap_or(0);
    let low_robots = (0..robots).filter(|&r| stretches.iter().any(|s| s.0 == r)).count();
    if low_robots <= operators {
        return None;
    }
    let mut overlapping = 0i64;
    let mut best = i64::MAX;
    let mut distances = vec![0i64; robots];
    for t in 0..ticks as i64 {
        for (r, d) in distances.iter_mut().enumerate() {
            *d = stretches
                .iter()
                .filter(|s| s.0 == r)
                .map(|&(_, a, b)| {
                    if t < a as i64 {
                        a as i64 - t
                    } else if t >= b as i64 {
                        t - b as i64 + 1
                    } else {
                        0
                    }
                })
                .min()
                .unwrap_or(i64::MAX);
        }
        distances.sort_unstable();
        let radius = distances[operators];
        if radius == 0 {
            overlapping += 1;
        }
        best = best.min(radius);
    }
    Some(if overlapping > 0 { -overlapping } else { best })
}

/// One round of executions (one per robot; a pair for two robots): the schedule used and what
/// happened.
#[derive(Clone, Debug, PartialEq)]
pub struct PairRecord {
    /// T_total of the schedule, in samples.
    pub total_time: f64,
    /// The fastest serial schedule's T_total under the same confidence, in samples.
    pub serial_time: f64,
    /// Share of reference samples with high confidence when the schedule was made.
    pub high_confidence_fraction: f64,
    /// Steps at which a low-confidence robot had no operator (for two robots and one operator:
    /// both were low).
    pub overlaps: usize,
    /// Steps at which an operator corrected a robot.
    pub corrections: usize,
    /// Steps the pair took.
    pub executed_steps: usize,
    /// Where the schedule came from.
    pub source: ScheduleSource,
    /// The schedule, kept for the first and last pair of a trial only.
    pub schedule: Option<(Schedule, Vec<bool>)>,
    /// Reference samples, summed over the robots, that were high confidence where the
    /// workpiece needed a correction: the robot ran unsupervised where it should not have.
    pub wrongly_high: usize,
    /// Operator-steps with no low-confidence robot to attend.
    pub operator_idle: usize,
    /// Times an operator went to a different robot.
    pub switches: usize,
    /// Mean steps from the round's start until a robot finished.
    pub task_time: f64,
    /// Whether the adversary corrected this round.
    pub adversary: bool,
    /// The fewest steps between one robot leaving low confidence and another entering it
    /// (negative: an overlap); `None` without two robots' low stretches.
    pub closest_handover: Option<i64>,
    /// How close more robots than operators came to being low at once ([`super::ticks::closest_call`]).
    pub closest_call: Option<i64>,
}

/// One record per round.
#[derive(Resource, Clone, Debug, Default)]
pub struct PairLog(pub Vec<PairRecord>);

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
    /// The sampler, by its name in the [`SamplerRegistry`] (an app may add its own first).
    pub sampler: String,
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
        let registry = app.world_mut().get_resource_or_init::<SamplerRegistry>().clone();
        let sampler = registry.build(&self.sampler, self.sampling).unwrap_or_else(|e| panic!("{e}"));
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
            .add_systems(Update, adapt.in_set(CorrectiveSystems::Adapt))
            .add_systems(Update, advance.in_set(CorrectiveSystems::Advance))
            .add_systems(Update, observe.in_set(CorrectiveSystems::Observe));
        app.insert_resource(CorrectorInUse(self.corrector)).add_systems(
            Update,
            simulated_operator
                .in_set(CorrectiveSystems::Correct)
                .run_if(|c: Res<CorrectorInUse>| c.0 == Corrector::Simulated),
        );
    }
}

/// Starts a round when none is in progress: conf(t), the schedule, a workpiece per robot.
#[allow(clippy::too_many_arguments)]
pub fn plan_round(
    mut round: ResMut<Round>,
    model: Res<CorrectiveModel>,
    mut state: ResMut<ConfidenceState>,
    team: Res<TeamConfig>,
    task: Res<SandingTask>,
    mut sampler: ResMut<Sampler>,
    mut rngs: ResMut<CorrectiveRngs>,
    mut active: ResMut<ActiveSchedule>,
    mut chosen: MessageWriter<ScheduleChosen>,
    mut robots: Query<(Entity, &ScheduledRobot, &mut Progress, &mut ExecutionRecord)>,
    mut operators: Query<&mut Attending>,
    mut commands: Commands,
) {
    if round.running {
        return;
    }
    let conf = state.model.confidence(&state.observations);
    state.conf = conf;
    let problem = Problem { model: &model.0, conf: &state.conf, team: team.0 };
    let out = sampler.0.choose(&problem, active.schedule.as_ref(), &mut rngs.sampling);
    active.feasible = problem.check(&out.schedule);
    chosen.write(ScheduleChosen {
        round: round.number,
        total_time: out.schedule.total_time(),
        source: out.source,
    });
    let n = model.0.len();
    let mut ordered: Vec<_> = robots.iter_mut().collect();
    ordered.sort_by_key(|(_, r, _, _)| r.index);
    for (entity, robot, mut progress, mut record) in ordered {
        let w = Workpiece::random(&task.task, task.correction_rate, &mut rngs.workpieces);
        commands.entity(entity).insert(CurrentWorkpiece(w));
        *progress = Progress { started: out.schedule.offsets[robot.index] <= 0.0, ..Progress::default() };
        *record = ExecutionRecord { observed: vec![None; n], executed: model.0.mean.clone() };
    }
    for mut a in &mut operators {
        *a = Attending::default();
    }
    let total = out.schedule.total_time();
    active.schedule = Some(out.schedule);
    active.source = Some(out.source);
    let number = round.number;
    *round = Round { number, running: true, limit: 20 * (total.ceil() as usize + 10), ..Round::default() };
}

/// Which robots are low confidence; which operator is at which robot.
pub fn sense(
    mut round: ResMut<Round>,
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    team: Res<TeamConfig>,
    active: Res<ActiveSchedule>,
    mut robots: Query<(&ScheduledRobot, &mut Progress)>,
    mut operators: Query<(&Operator, &mut Attending)>,
) {
    let Some(schedule) = active.schedule.as_ref() else { return };
    let plans = schedule.plans(&model.0, &state.conf);
    let mut low = vec![false; team.0.robots];
    for (robot, mut p) in &mut robots {
        p.running = p.started && !p.finished;
        p.low = p.running && !plans[robot.index].conf(p.time);
        low[robot.index] = p.low;
    }
    let tick = round.tick;
    round.open.resize(team.0.robots, None);
    for (r, &l) in low.iter().enumerate() {
        match (l, round.open[r]) {
            (true, None) => round.open[r] = Some(tick),
            (false, Some(start)) => {
                round.stretches.push((r, start, tick));
                round.open[r] = None;
            }
            _ => {}
        }
    }
    let mut attended = vec![false; team.0.robots];
    let mut ops: Vec<_> = operators.iter_mut().collect();
    ops.sort_by_key(|(o, _)| o.index);
    for (operator, mut a) in ops {
        let at = match (team.0.strategy(), active.feasible.as_ref().and_then(Feasible::roster)) {
            (Coordination::Clock, Some(roster)) => roster.robot_of(operator.index, tick),
            // Paired, or a schedule without a proof: stay with a low robot, else take the
            // first low robot nobody attends.
            _ => match a.robot {
                Some(i) if low[i] => Some(i),
                _ => (0..team.0.robots).find(|&r| low[r] && !attended[r]),
            },
        };
        if let Some(r) = at {
            if a.last.is_some_and(|last| last != r) {
                round.switches += 1;
            }
            a.last = Some(r);
            attended[r] |= low[r];
        }
        a.robot = at;
        if !at.is_some_and(|r| low[r]) {
            round.operator_idle += 1;
        }
    }
    if low.iter().zip(&attended).any(|(&l, &a)| l && !a) {
        round.overlaps += 1;
    }
}

/// The simulated operator of the paper's study: at a low-confidence robot, corrects where the
/// workpiece needs it, missing a needed correction or giving an unneeded one at the error rate.
pub fn simulated_operator(
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    active: Res<ActiveSchedule>,
    mut rngs: ResMut<CorrectiveRngs>,
    operators: Query<(&Operator, &Attending, &OperatorModel)>,
    robots: Query<(&ScheduledRobot, &Progress, &CurrentWorkpiece)>,
    mut corrections: MessageWriter<Correction>,
) {
    let Some(schedule) = active.schedule.as_ref() else { return };
    let plans = schedule.plans(&model.0, &state.conf);
    let mut ops: Vec<_> = operators.iter().collect();
    ops.sort_by_key(|(o, _, _)| o.index);
    for (_, attending, operator) in ops {
        let Some(i) = attending.robot else { continue };
        let Some((_, p, workpiece)) = robots.iter().find(|(r, _, _)| r.index == i) else { continue };
        if !p.low {
            continue;
        }
        let k = plans[i].sample(p.time).unwrap_or(0);
        let needed = workpiece.0.needs_correction(model.0.phases[k], model.0.positions[k]);
        let draw: f64 = rngs.operator.random();
        let corrects = if needed { draw >= operator.error_rate } else { draw < operator.error_rate };
        if corrects {
            let u = if needed {
                0.5 + 0.5 * rngs.operator.random::<f64>()
            } else {
                2.0 * rngs.operator.random::<f64>() - 1.0
            };
            corrections.write(Correction { robot: i, u });
        }
    }
}

/// Each robot's increment: a corrected robot's from its command (eq. 7), the others' by the
/// strategy (eq. 18 and Algorithm 1 when paired, tracking the clock otherwise); the corrections
/// observed on every low sample the step covers.
#[allow(clippy::too_many_arguments)]
pub fn adapt(
    mut round: ResMut<Round>,
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    team: Res<TeamConfig>,
    active: Res<ActiveSchedule>,
    mut messages: MessageReader<Correction>,
    operators: Query<&Attending>,
    mut robots: Query<(&ScheduledRobot, &mut Progress, &mut ExecutionRecord)>,
) {
    let Some(schedule) = active.schedule.as_ref() else {
        messages.clear();
        return;
    };
    let (m, conf) = (&model.0, &state.conf);
    let plans = schedule.plans(m, conf);
    let robots_n = team.0.robots;
    let attended: Vec<bool> = (0..robots_n).map(|r| operators.iter().any(|a| a.robot == Some(r))).collect();
    let mut input: Vec<Option<f64>> = vec![None; robots_n];
    for c in messages.read() {
        if let Some(slot) = input.get_mut(c.robot) {
            *slot = Some(c.u.clamp(-1.0, 1.0));
        }
    }
    let mut all: Vec<_> = robots.iter_mut().collect();
    all.sort_by_key(|(r, _, _)| r.index);
    let t: Vec<f64> = all.iter().map(|(_, p, _)| p.time).collect();
    let running: Vec<bool> = all.iter().map(|(_, p, _)| p.running).collect();
    let low: Vec<bool> = all.iter().map(|(_, p, _)| p.low).collect();
    let dt = 1.0;
    let mut step = vec![dt; robots_n];
    let mut corrected_any = false;
    for (i, (_, p, record)) in all.iter_mut().enumerate() {
        if !(p.low && attended[i]) {
            continue;
        }
        let k = plans[i].sample(t[i]).unwrap_or(0);
        let corrects = input[i].is_some();
        if let Some(u) = input[i] {
            corrected_any = true;
            let command = m.command(k, u);
            step[i] = dt * schedule.executions[i].gradients[k] / command[3];
            record.executed[k] = [command[0], command[1], command[2]];
        }
        let after = plans[i].reference_time(t[i] + step[i]);
        let last = (after.ceil() as usize).clamp(k + 1, m.len());
        for (z, _) in record.observed[k..last].iter_mut().zip(&conf[k..last]).filter(|(_, c)| !**c) {
            *z.get_or_insert(false) |= corrects;
        }
    }
    if corrected_any {
        round.corrections += 1;
    }
    let rates = |i: usize, ti: f64| if running[i] { plans[i].rates(ti) } else { Rates::IDLE };
    match team.0.strategy() {
        Coordination::Clock => {
            let target = (round.tick + 1) as f64;
            for i in (0..robots_n).filter(|&i| running[i] && !low[i]) {
                let r = rates(i, t[i]);
                step[i] = track(t[i], target, r.slower, r.faster, dt);
            }
        }
        _ => {
            let r = [rates(0, t[0]), rates(1, t[1])];
            paired_steps([t[0], t[1]], [running[0], running[1]], [low[0], low[1]], r, &mut step, dt);
        }
    }
    for (i, (_, p, _)) in all.iter_mut().enumerate() {
        p.step = step[i];
    }
}

/// The robots move; those that have not started wait for their offset (paired: their start
/// shifts with the first robot's deviation; clock: on the clock).
pub fn advance(
    mut round: ResMut<Round>,
    active: Res<ActiveSchedule>,
    team: Res<TeamConfig>,
    mut robots: Query<(&ScheduledRobot, &mut Progress)>,
) {
    let Some(schedule) = active.schedule.as_ref() else { return };
    let tick = round.tick;
    let mut all: Vec<_> = robots.iter_mut().collect();
    all.sort_by_key(|(r, _)| r.index);
    let first_running = all.first().is_some_and(|(_, p)| p.running);
    for (robot, p) in all.iter_mut() {
        let i = robot.index;
        if p.running {
            p.time += p.step;
            if p.time >= schedule.offsets[i] + schedule.executions[i].length() {
                p.finished = true;
                p.finished_at = tick + 1;
            }
        }
    }
    let first_time = all.first().map_or(0.0, |(_, p)| p.time);
    for (robot, p) in all.iter_mut().skip(1) {
        if !p.started {
            p.time = match team.0.strategy() {
                Coordination::Clock => (tick + 1) as f64,
                _ if first_running => first_time,
                _ => p.time + 1.0,
            };
            if p.time >= schedule.offsets[robot.index] {
                p.started = true;
            }
        }
    }
    round.tick += 1;
}

/// At a round's end: the observations join the confidence and the executed behaviours the model
/// (eq. 21, unless learning is off), and the round's record is logged.
#[allow(clippy::too_many_arguments)]
pub fn observe(
    mut round: ResMut<Round>,
    mut state: ResMut<ConfidenceState>,
    mut model: ResMut<CorrectiveModel>,
    team: Res<TeamConfig>,
    active: Res<ActiveSchedule>,
    robots: Query<(&ScheduledRobot, &Progress, &ExecutionRecord, &CurrentWorkpiece)>,
    mut log: ResMut<PairLog>,
    mut finished: MessageWriter<RoundFinished>,
) {
    let done = robots.iter().all(|(_, p, _, _)| p.finished);
    if !round.running || !(done || round.tick >= round.limit) {
        return;
    }
    let Some(schedule) = active.schedule.as_ref() else { return };
    let mut all: Vec<_> = robots.iter().collect();
    all.sort_by_key(|(r, _, _, _)| r.index);
    let conf = state.conf.clone();
    let m = &model.0;
    let wrongly_high: usize = all
        .iter()
        .map(|(_, _, _, w)| {
            (0..m.len()).filter(|&k| conf[k] && w.0.needs_correction(m.phases[k], m.positions[k])).count()
        })
        .sum();
    let task_time =
        all.iter().map(|(_, p, _, _)| p.finished_at as f64).sum::<f64>() / all.len().max(1) as f64;
    let problem = Problem { model: m, conf: &conf, team: team.0 };
    let end = round.tick;
    let open: Vec<(usize, usize)> =
        round.open.iter().enumerate().filter_map(|(r, o)| o.map(|s| (r, s))).collect();
    round.stretches.extend(open.into_iter().map(|(r, s)| (r, s, end)));
    log.0.push(PairRecord {
        closest_handover: closest_handover(&round.stretches),
        closest_call: closest_call(&round.stretches, team.0.operators, round.tick),
        total_time: schedule.total_time(),
        serial_time: problem.serial().total_time(),
        high_confidence_fraction: high_confidence_fraction(&conf),
        overlaps: round.overlaps,
        corrections: round.corrections,
        executed_steps: round.tick,
        source: active.source.unwrap_or(ScheduleSource::Serial),
        schedule: Some((schedule.clone(), conf.clone())),
        wrongly_high,
        operator_idle: round.operator_idle,
        switches: round.switches,
        task_time,
        adversary: false,
    });
    finished.write(RoundFinished {
        round: round.number,
        overlaps: round.overlaps,
        corrections: round.corrections,
    });
    if state.learning {
        for (_, _, record, _) in &all {
            state.observations.record(&record.observed);
            model.0.append_execution(&record.executed);
        }
    }
    round.running = false;
    round.number += 1;
}

#[cfg(test)]
mod tests {
    use super::{closest_call, closest_handover};

    #[test]
    fn the_closest_hand_over_is_negative_for_an_overlap() {
        assert_eq!(closest_handover(&[(0, 0, 10), (1, 14, 20)]), Some(4));
        assert_eq!(closest_handover(&[(0, 0, 10), (1, 8, 20)]), Some(-2));
        assert_eq!(closest_handover(&[(0, 0, 10), (0, 11, 20)]), None, "the same robot twice");
        // One operator: a gap of 4 ticks (10 to 14) is a radius of 3 around its middle.
        assert_eq!(closest_call(&[(0, 0, 10), (1, 14, 20)], 1, 20), Some(3));
        assert_eq!(closest_call(&[(0, 0, 10), (1, 8, 20)], 1, 20), Some(-2));
        // Two operators: two robots low together is no call; a third nearby is.
        let three = [(0, 0, 10), (1, 5, 15), (2, 20, 30)];
        assert_eq!(closest_call(&three, 2, 30), Some(6));
        assert_eq!(closest_call(&three[..2], 2, 30), None);
        assert_eq!(closest_call(&[(0, 0, 10), (1, 5, 15), (2, 9, 12)], 2, 30), Some(-1));
    }
}
