//! Choosing a schedule: the scheduling problem, its feasibility for either coordination
//! strategy, and the samplers — swappable behind [`ScheduleSampler`], registered by name in the
//! framework's [`Registry`] ([`SamplerRegistration`]) and chosen by a scene like its other parts.
//!
//! Two samplers are built in:
//! - `"anytime"` — the paper's (§II-C): independent random executions and offsets, the shortest
//!   feasible one kept; for two paired robots exactly [`optimize`].
//! - `"sequencing"` — robots placed one after another, each at the earliest offset that keeps
//!   the schedule feasible; the executions are the fastest ones first (the serial schedule's
//!   incumbent), then alternately fresh draws and local changes of the incumbent (one robot's
//!   high-confidence segment redrawn). It scales with the number of robots because an offset
//!   is found by search instead of by chance.

use std::any::Any;
use std::sync::Arc;

use rand::Rng;

use super::coordination::{Coordination, Reach, Roster, Team, reaches, roster};
use super::margins::sufficient_margins;
use super::schedule::{
    Execution, Optimized, SamplingConfig, Schedule, ScheduleSource, fastest_execution, optimize,
    sample_execution, serial_schedule,
};
use super::warping::TaskModel;
use fleet_framework::rng::FleetRng;
use fleet_framework::{Choice, Form, Kind, Named, Registry, config_of};

/// What a schedule is chosen for: the task model, the confidence and the team.
#[derive(Clone, Copy, Debug)]
pub struct Problem<'a> {
    /// The task model.
    pub model: &'a TaskModel,
    /// conf at each reference sample.
    pub conf: &'a [bool],
    /// Robots, operators, coordination.
    pub team: Team,
}

/// Why a schedule may run: the strategy's proof.
#[derive(Clone, Debug, PartialEq)]
pub enum Feasible {
    /// Algorithm 2 holds; the operator attends whichever robot is low.
    Paired,
    /// Every window has an operator.
    Clock(Roster),
}

impl Feasible {
    /// The roster, for the clock strategy.
    pub fn roster(&self) -> Option<&Roster> {
        match self {
            Self::Paired => None,
            Self::Clock(r) => Some(r),
        }
    }
}

impl Problem<'_> {
    /// Whether `schedule` may run (eq. 20 and the strategy's worst case), with the proof.
    pub fn check(&self, schedule: &Schedule) -> Option<Feasible> {
        if schedule.executions.len() != self.team.robots || schedule.offsets.len() != self.team.robots {
            return None;
        }
        if !schedule.within_bounds(self.model, self.conf) {
            return None;
        }
        match self.team.strategy() {
            Coordination::Clock => {
                let offsets = whole_ticks(&schedule.offsets)?;
                let reach = reaches(&schedule.plans(self.model, self.conf));
                let refs: Vec<&Reach> = reach.iter().collect();
                roster(&refs, &offsets, self.team.operators, self.team.switch_time).map(Feasible::Clock)
            }
            _ => schedule.is_feasible(self.model, self.conf).then_some(Feasible::Paired),
        }
    }

    /// The reach of one execution under the clock strategy.
    pub fn reach(&self, execution: &Execution) -> Reach {
        super::coordination::windows(execution, self.conf, &self.model.gradient_min, &self.model.gradient_max)
    }

    /// The fastest schedule in which no two robots ever run together: feasible by construction.
    pub fn serial(&self) -> Schedule {
        match self.team.strategy() {
            Coordination::Clock => {
                let execution = fastest_execution(self.model, self.conf);
                let gap = self.reach(&execution).finish + self.team.switch_time;
                Schedule {
                    offsets: (0..self.team.robots).map(|i| (i * gap) as f64).collect(),
                    executions: vec![execution; self.team.robots],
                }
            }
            _ => serial_schedule(self.model, self.conf, self.team.robots),
        }
    }
}

fn whole_ticks(offsets: &[f64]) -> Option<Vec<usize>> {
    offsets.iter().map(|&t| (t >= 0.0 && t.fract() == 0.0 && t.is_finite()).then_some(t as usize)).collect()
}

/// A strategy for choosing a schedule, given the incumbent (the schedule in force, if any).
///
/// An implementation returns a schedule that [`Problem::check`] accepts — the incumbent if it
/// is still feasible and nothing better is found, else [`Problem::serial`] — and says where it
/// came from.
pub trait ScheduleSampler: Send + Sync + 'static {
    /// Chooses the schedule.
    fn choose(
        &mut self,
        problem: &Problem<'_>,
        incumbent: Option<&Schedule>,
        rng: &mut FleetRng,
    ) -> Optimized;
}

/// The kind of the samplers a corrective study names: `study.sampler: "anytime"` (a sampler
/// whose config is `()` or its defaults), or `Custom(name: "pull_forward", config: (stride: 4))`.
/// A sampler's config is checked in the study's sampling settings ([`SamplingConfig`]:
/// iterations, the chances of a segment's fastest and slowest runs), which every sampler is
/// given and may refuse.
pub struct Samplers;

impl Kind for Samplers {
    type Context<'a> = SamplingConfig;
    type Behaviour = dyn SamplerBehaviour;
    const WHAT: &'static str = "sampler";
    const HINT: &'static str = "register yours with SamplerRegistration::sampler and run the scene with your own \
                                program (fleet::cli::main_with), as examples/custom_sampler.rs shows";
    const FORM: Form = Form::Text;
    const NAMES_AS_TEXT: bool = true;
    fn builtin(registry: &mut Registry) {
        registry.sampler::<Anytime>().sampler::<Sequencing>().sampler::<Serial>();
    }
}

/// A sampler that scenes can name, in the shape of the framework's parts: [`Named`] (a name, a
/// typed config, its check in the study's sampling settings) and how it is built. Register it
/// with [`SamplerRegistration::sampler`].
pub trait NamedSampler: ScheduleSampler + Named<Samplers> {
    /// The sampler, for a config that passed [`Named::check`] in the study's `sampling`
    /// settings.
    fn from_config(config: &Self::Config, sampling: &SamplingConfig) -> Self;
}

/// What a study does with a chosen sampler: implemented for every [`NamedSampler`] when it is
/// registered.
pub trait SamplerBehaviour: Send + Sync {
    /// See [`build`].
    fn build(&self, config: &dyn Any, sampling: &SamplingConfig) -> Box<dyn ScheduleSampler>;
}

struct BuildSampler<S>(std::marker::PhantomData<fn() -> S>);

impl<S: NamedSampler> SamplerBehaviour for BuildSampler<S> {
    fn build(&self, config: &dyn Any, sampling: &SamplingConfig) -> Box<dyn ScheduleSampler> {
        Box::new(S::from_config(config_of::<Samplers, S>(config), sampling))
    }
}

fn behaviour<S: NamedSampler>() -> Arc<dyn SamplerBehaviour> {
    Arc::new(BuildSampler::<S>(std::marker::PhantomData))
}

/// A study's choice of sampler, with its typed config.
pub type SamplerChoice = Choice<Samplers>;

/// Sampler `S` with `config`, as a scene would name it.
pub fn choice<S: NamedSampler>(config: S::Config) -> SamplerChoice {
    Choice::of::<S>(config, behaviour::<S>())
}

/// The sampler `choice` names, for the study's `sampling` settings (checked already with
/// [`Choice::check`]).
pub fn build(choice: &SamplerChoice, sampling: &SamplingConfig) -> Box<dyn ScheduleSampler> {
    choice.behaviour().build(choice.erased_config(), sampling)
}

/// Registers samplers in the framework's [`Registry`], beside environments and agents, so that
/// scenes read within it can name them.
pub trait SamplerRegistration {
    /// Makes sampler `S` available to scenes under its [`Named::NAME`] (the built-in samplers
    /// stay).
    fn sampler<S: NamedSampler>(&mut self) -> &mut Self;
}

impl SamplerRegistration for Registry {
    fn sampler<S: NamedSampler>(&mut self) -> &mut Self {
        self.register::<Samplers, S>(behaviour::<S>())
    }
}

/// The paper's anytime sampler (module doc).
#[derive(Clone, Copy, Debug)]
pub struct Anytime(pub SamplingConfig);

impl Named<Samplers> for Anytime {
    const NAME: &'static str = "anytime";
    type Config = ();
}

impl NamedSampler for Anytime {
    fn from_config((): &(), sampling: &SamplingConfig) -> Self {
        Self(*sampling)
    }
}

impl ScheduleSampler for Anytime {
    fn choose(
        &mut self,
        problem: &Problem<'_>,
        incumbent: Option<&Schedule>,
        rng: &mut FleetRng,
    ) -> Optimized {
        if problem.team.strategy() == Coordination::Paired {
            return optimize(problem.model, problem.conf, incumbent, &self.0, rng);
        }
        let mut best = Best::new(problem, incumbent);
        let robots = problem.team.robots;
        let mut gradients = Vec::with_capacity(problem.model.len());
        for _ in 0..self.0.iterations {
            let executions = draw_executions(problem, &self.0, rng, &mut gradients);
            let mut offsets = vec![0.0];
            for i in 1..robots {
                let step = rng.random_range(0..=executions[i - 1].length().floor() as u64) as f64;
                offsets.push(offsets[i - 1] + step);
            }
            best.offer(Schedule { executions, offsets });
        }
        best.finish()
    }
}

/// The serial baseline: the robots one after the other, never two at once
/// ([`Problem::serial`]), whatever the confidence; what a study compares the scheduler with.
#[derive(Clone, Copy, Debug)]
pub struct Serial;

impl Named<Samplers> for Serial {
    const NAME: &'static str = "serial";
    type Config = ();
}

impl NamedSampler for Serial {
    fn from_config((): &(), _: &SamplingConfig) -> Self {
        Self
    }
}

impl ScheduleSampler for Serial {
    fn choose(&mut self, problem: &Problem<'_>, _: Option<&Schedule>, _: &mut FleetRng) -> Optimized {
        Optimized { schedule: problem.serial(), source: ScheduleSource::Serial, feasible_samples: 0 }
    }
}

/// The sequencing sampler (module doc).
#[derive(Clone, Copy, Debug)]
pub struct Sequencing(pub SamplingConfig);

impl Named<Samplers> for Sequencing {
    const NAME: &'static str = "sequencing";
    type Config = ();
}

impl NamedSampler for Sequencing {
    fn from_config((): &(), sampling: &SamplingConfig) -> Self {
        Self(*sampling)
    }
}

impl ScheduleSampler for Sequencing {
    fn choose(
        &mut self,
        problem: &Problem<'_>,
        incumbent: Option<&Schedule>,
        rng: &mut FleetRng,
    ) -> Optimized {
        let mut best = Best::new(problem, incumbent);
        let robots = problem.team.robots;
        let fastest = fastest_execution(problem.model, problem.conf);
        let mut gradients = Vec::with_capacity(problem.model.len());
        for iteration in 0..self.0.iterations {
            let executions: Vec<Execution> = match (&best.best, iteration) {
                (_, 0) => vec![fastest.clone(); robots],
                (Some(incumbent), _) if iteration % 2 == 1 => {
                    let mut executions = incumbent.executions.clone();
                    let robot = rng.random_range(0..robots);
                    executions[robot] = redraw_segment(problem, &executions[robot], rng);
                    executions
                }
                _ => draw_executions(problem, &self.0, rng, &mut gradients),
            };
            if let Some(schedule) = earliest_offsets(problem, executions, best.time) {
                best.offer(schedule);
            }
        }
        best.finish()
    }
}

/// One candidate execution per robot, drawn as the paper's sampler does.
fn draw_executions(
    problem: &Problem<'_>,
    config: &SamplingConfig,
    rng: &mut FleetRng,
    gradients: &mut Vec<f64>,
) -> Vec<Execution> {
    (0..problem.team.robots)
        .map(|_| {
            sample_execution(problem.model, problem.conf, config, rng, gradients);
            Execution::new(gradients.clone())
        })
        .collect()
}

/// One high-confidence segment of `execution` redrawn, uniformly between its bounds.
fn redraw_segment(problem: &Problem<'_>, execution: &Execution, rng: &mut FleetRng) -> Execution {
    let (m, conf) = (problem.model, problem.conf);
    let starts: Vec<usize> = (0..m.len()).filter(|&k| conf[k] && (k == 0 || !conf[k - 1])).collect();
    let mut g = execution.gradients.clone();
    if let Some(&start) = starts.get(rng.random_range(0..starts.len().max(1))) {
        let lambda: f64 = rng.random();
        for k in (start..m.len()).take_while(|&k| conf[k]) {
            g[k] = m.gradient_min[k] + lambda * (m.gradient_max[k] - m.gradient_min[k]);
        }
    }
    Execution::new(g)
}

/// The schedule with these executions in which each robot starts at the earliest whole tick
/// after the previous robot's start that keeps it feasible; `None` once it cannot beat `bound`.
fn earliest_offsets(problem: &Problem<'_>, executions: Vec<Execution>, bound: f64) -> Option<Schedule> {
    match problem.team.strategy() {
        Coordination::Clock => earliest_clock(problem, executions, bound),
        _ => earliest_paired(problem, executions, bound),
    }
}

fn earliest_paired(problem: &Problem<'_>, executions: Vec<Execution>, bound: f64) -> Option<Schedule> {
    let first = executions[0].length();
    let second = executions[1].length();
    let mut schedule = Schedule { executions, offsets: vec![0.0, 0.0] };
    for tau in 0..=first.floor() as usize {
        let tau = tau as f64;
        if first.max(tau + second) >= bound {
            return None;
        }
        schedule.offsets[1] = tau;
        let plans = schedule.plans(problem.model, problem.conf);
        // Cheap first: the nominal regions must not overlap.
        let (a, b) = (plans[0].low_regions(), plans[1].low_regions());
        if a.iter().any(|x| b.iter().any(|y| x.0 < y.1 && y.0 < x.1)) {
            continue;
        }
        if sufficient_margins(&plans, 1.0) {
            return Some(schedule);
        }
    }
    None
}

fn earliest_clock(problem: &Problem<'_>, executions: Vec<Execution>, bound: f64) -> Option<Schedule> {
    let team = problem.team;
    let reach: Vec<Reach> = executions.iter().map(|e| problem.reach(e)).collect();
    let mut offsets: Vec<usize> = Vec::with_capacity(team.robots);
    // How many windows cover each tick so far: a tick covered by M is closed to new windows.
    let horizon: usize = reach.iter().map(|r| r.finish + team.switch_time).sum::<usize>() + 1;
    let mut cover = vec![0usize; horizon + 1];
    for i in 0..team.robots {
        let from = offsets.last().copied().unwrap_or(0);
        let to = from + if i == 0 { 0 } else { reach[i - 1].finish + team.switch_time };
        // Prefix sums of closed ticks.
        let mut closed = vec![0usize; horizon + 2];
        for t in 0..=horizon {
            closed[t + 1] = closed[t] + usize::from(cover[t] >= team.operators);
        }
        let refs: Vec<&Reach> = reach[..=i].iter().collect();
        let mut placed = None;
        for tau in from..=to {
            if (tau + executions[i].length().ceil() as usize) as f64 >= bound {
                return None;
            }
            let hits = reach[i].windows.iter().any(|w| {
                let (s, e) = ((w.start + tau).min(horizon + 1), (w.end + tau).min(horizon + 1));
                closed[e] > closed[s]
            });
            if hits {
                continue;
            }
            let mut trial = offsets.clone();
            trial.push(tau);
            if roster(&refs, &trial, team.operators, team.switch_time).is_some() {
                placed = Some(tau);
                break;
            }
        }
        let tau = placed?;
        offsets.push(tau);
        for w in &reach[i].windows {
            for c in &mut cover[(w.start + tau).min(horizon)..(w.end + tau).min(horizon)] {
                *c += 1;
            }
        }
    }
    Some(Schedule { executions, offsets: offsets.into_iter().map(|t| t as f64).collect() })
}

/// The shortest feasible schedule offered so far, starting from the incumbent.
struct Best<'p, 'a> {
    problem: &'p Problem<'a>,
    best: Option<Schedule>,
    time: f64,
    source: ScheduleSource,
    feasible: usize,
}

impl<'p, 'a> Best<'p, 'a> {
    fn new(problem: &'p Problem<'a>, incumbent: Option<&Schedule>) -> Self {
        let kept = incumbent.filter(|s| problem.check(s).is_some());
        Self {
            problem,
            time: kept.map_or(f64::INFINITY, Schedule::total_time),
            best: kept.cloned(),
            source: if kept.is_some() { ScheduleSource::Previous } else { ScheduleSource::Serial },
            feasible: 0,
        }
    }

    fn offer(&mut self, candidate: Schedule) {
        if candidate.total_time() >= self.time || self.problem.check(&candidate).is_none() {
            return;
        }
        self.feasible += 1;
        self.time = candidate.total_time();
        self.best = Some(candidate);
        self.source = ScheduleSource::Sampled;
    }

    fn finish(self) -> Optimized {
        let schedule = self.best.unwrap_or_else(|| self.problem.serial());
        Optimized { schedule, source: self.source, feasible_samples: self.feasible }
    }
}

/// The hand-built alternating schedule of two robots and one operator: both at their fastest, the second
/// started at the earliest whole step at which the low-confidence regions of the two robots
/// alternate (each of one robot's regions followed by one of the other's) and the schedule is
/// feasible. `None` if no offset gives one — with fast transits between the passes, the passes
/// cannot interleave under the worst case.
pub fn alternating(problem: &Problem<'_>) -> Option<Schedule> {
    if problem.team.robots != 2 || problem.team.operators != 1 {
        return None;
    }
    let execution = fastest_execution(problem.model, problem.conf);
    let length = execution.length().floor() as usize;
    let mut schedule = Schedule { executions: vec![execution.clone(), execution], offsets: vec![0.0, 0.0] };
    for tau in 0..=length {
        schedule.offsets[1] = tau as f64;
        let regions = schedule.low_confidence_regions(problem.model, problem.conf);
        let alternates = regions.len() >= 2 && regions.windows(2).all(|w| w[0].robot != w[1].robot);
        if alternates && problem.check(&schedule).is_some() {
            return Some(schedule);
        }
    }
    None
}
