//! The core plugin: the fleet's entities, the step order, and the systems every run has.

use bevy_app::{App, MainScheduleOrder, Plugin, Update};
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::ScheduleLabel;
use bevy_ecs::schedule::{LogLevel, ScheduleBuildSettings};

use crate::allocation::allocate_humans;
use crate::config::FleetConfig;
use crate::dataset::{HumanDataset, StepTransitions, collect_transitions};
use crate::fleet::{
    AllocationMetrics, FleetClock, FleetIndex, Human, HumanStatus, Intervention, InterventionKind, Mode,
    Ranking, Robot, RobotStates, StepOutcomes,
};
use crate::humans::{Drawings, Duty, HumanInput, Reachability, ResetTimes, SwitchLatency, TeleopQuality};
use crate::metrics::{FleetMetrics, StepRecord, StopRequest, TraceEnabled, UnmetRequirement, record_step};
use crate::rng::FleetSeed;
use crate::sets::{
    AggregateSystems, AllocateSystems, FleetSystems, InterveneSystems, ObserveSystems, RecordSystems,
    ScoreSystems, StepSystems,
};
use crate::snapshot::StateAppExt;

/// Whether the fleet learns while it runs: with `Learning(false)` the [`FleetSystems::Train`] step
/// never runs (the policy and critics stay as they are: a fleet deployed at execution time, its
/// humans there for reliability alone). Without the resource the fleet learns.
#[derive(Resource, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Learning(pub bool);

fn learning(learning: Option<Res<Learning>>) -> bool {
    learning.is_none_or(|l| l.0)
}

/// The core of every fleet app: spawns N robots and M humans, declares the step order once and
/// adds the allocator, the intervention bookkeeping, aggregation of D and recording.
///
/// Add an environment ([`EnvironmentPlugin`](crate::EnvironmentPlugin)), an agent
/// ([`AgentPlugin`](crate::AgentPlugin)) and a priority function
/// ([`PriorityPlugin`](crate::PriorityPlugin)) after it; each `app.update()` is one fleet step.
///
/// `app.update()` runs the `Update` schedule alone, not bevy's `Main` with its other schedules
/// (`First`, `PreUpdate`, the fixed-timestep loop, `PostUpdate`, `Last`): they hold nothing in a
/// headless fleet, and running them empty cost 5% of the instructions of a step at N = 100
/// (`benches/overhead.rs`, BENCHMARKS.md). The startup schedules (`Startup` and its neighbours)
/// run once when the app is finished, in [`Plugin::cleanup`] (`app.finish(); app.cleanup();`, as
/// `App::run` and `fleet_driver::build_app` do), so they still come before the first step.
#[derive(Clone, Debug)]
pub struct FleetPlugin {
    /// Sizes and times.
    pub config: FleetConfig,
    /// The run's seed.
    pub seed: u64,
    /// Build a trace line every step.
    pub trace: bool,
    /// Fail schedule building when two unordered systems touch the same data.
    pub strict_ambiguity: bool,
}

impl FleetPlugin {
    /// The core plugin for `config` and `seed`, without tracing.
    pub fn new(config: FleetConfig, seed: u64) -> Self {
        Self { config, seed, trace: false, strict_ambiguity: false }
    }
}

impl Plugin for FleetPlugin {
    fn build(&self, app: &mut App) {
        let world = app.world_mut();
        let robots = (0..self.config.robots).map(|index| world.spawn(Robot { index }).id()).collect();
        let humans = (0..self.config.humans)
            .map(|index| world.spawn((Human { index }, HumanStatus::default())).id())
            .collect();
        app.insert_resource(FleetIndex { robots, humans })
            .insert_resource(self.config.clone())
            .insert_resource(FleetSeed(self.seed))
            .insert_resource(TraceEnabled(self.trace))
            .insert_resource(RobotStates::new(self.config.robots))
            .insert_resource(StepOutcomes(vec![Default::default(); self.config.robots]))
            .insert_resource(AllocationMetrics(vec![Default::default(); self.config.robots]))
            .init_resource::<FleetClock>()
            .init_resource::<Ranking>()
            .init_resource::<FleetMetrics>()
            .init_resource::<StepRecord>()
            .init_resource::<StopRequest>()
            .init_resource::<UnmetRequirement>()
            .init_resource::<StepTransitions>()
            .init_resource::<HumanDataset>()
            // What the human models decide, with the paper's assumptions until one is added.
            .insert_resource(Reachability { reachable: vec![true; self.config.robots], modelled: false })
            .insert_resource(Duty { off_duty: vec![false; self.config.humans], modelled: false })
            .insert_resource(TeleopQuality::perfect(self.config.humans, self.seed))
            .insert_resource(ResetTimes::fixed(&self.config, self.seed))
            .insert_resource(SwitchLatency::none(self.config.robots, self.seed))
            .insert_resource(HumanInput::none(self.config.robots))
            .init_resource::<Drawings>();

        // A step is one run of `Update`, straight from `app.update()`, without bevy's `Main`
        // schedule around it; the startup schedules run once in `cleanup` instead.
        app.main_mut().update_schedule = Some(Update.intern());

        // The step order, declared once.
        app.configure_sets(
            Update,
            (
                FleetSystems::Observe,
                FleetSystems::Act,
                FleetSystems::Score,
                FleetSystems::Allocate,
                FleetSystems::Intervene,
                FleetSystems::Step,
                FleetSystems::Aggregate,
                FleetSystems::Train,
                FleetSystems::Record,
            )
                .chain(),
        )
        .configure_sets(Update, FleetSystems::Train.run_if(learning))
        .configure_sets(
            Update,
            (ObserveSystems::Gather, ObserveSystems::Write, ObserveSystems::Note)
                .chain()
                .in_set(FleetSystems::Observe),
        )
        .configure_sets(
            Update,
            (ScoreSystems::Estimate, ScoreSystems::Rank, ScoreSystems::Note)
                .chain()
                .in_set(FleetSystems::Score),
        )
        .configure_sets(
            Update,
            (AllocateSystems::Availability, AllocateSystems::Assign).chain().in_set(FleetSystems::Allocate),
        )
        .configure_sets(
            Update,
            (
                InterveneSystems::Draw,
                InterveneSystems::Request,
                InterveneSystems::Perform,
                InterveneSystems::Teleoperate,
            )
                .chain()
                .in_set(FleetSystems::Intervene),
        )
        .configure_sets(
            Update,
            (StepSystems::Advance, StepSystems::Conclude).chain().in_set(FleetSystems::Step),
        )
        .configure_sets(
            Update,
            (AggregateSystems::Collect, AggregateSystems::Absorb).chain().in_set(FleetSystems::Aggregate),
        )
        .configure_sets(
            Update,
            (RecordSystems::Checkpoint, RecordSystems::Write).chain().in_set(FleetSystems::Record),
        )
        .add_systems(Update, allocate_humans.in_set(AllocateSystems::Assign))
        .add_systems(Update, perform_interventions.in_set(InterveneSystems::Perform))
        .add_systems(Update, conclude_step.in_set(StepSystems::Conclude))
        .add_systems(Update, collect_transitions.in_set(AggregateSystems::Collect))
        .add_systems(Update, record_step.in_set(RecordSystems::Write));
        app.add_state_part("fleet", crate::core_state::save, crate::core_state::restore);

        if self.strict_ambiguity {
            app.edit_schedule(Update, |schedule| {
                schedule.set_build_settings(ScheduleBuildSettings {
                    ambiguity_detection: LogLevel::Error,
                    ..Default::default()
                });
            });
        }
    }

    fn cleanup(&self, app: &mut App) {
        let startup = app.world().resource::<MainScheduleOrder>().startup_labels.clone();
        for label in startup {
            let _ = app.world_mut().try_run_schedule(label);
        }
    }
}

/// Intervene: a human on a robot in a constraint state performs the hard reset (one more of its
/// t_R steps, once a person has confirmed it); on any other robot, teleoperation.
pub fn perform_interventions(
    input: Res<HumanInput>,
    mut interventions: Query<&mut Intervention>,
    mut robots: ResMut<RobotStates>,
    mut reset_times: ResMut<ResetTimes>,
) {
    let robots = &mut *robots;
    for mut iv in &mut interventions {
        let r = iv.robot;
        if robots.constraint[r] {
            iv.kind = InterventionKind::HardReset;
            // A human still taking over the robot does not reset it yet.
            if robots.mode[r] != Mode::Reset {
                continue;
            }
            // A reset confirmed from outside (a person's) starts when they confirm it.
            if input.reset_waiting[r] {
                continue;
            }
            // The reset's length, drawn at its first step (t_R unless resets vary).
            if robots.reset_elapsed[r] == 0 {
                reset_times.draw(r, iv.human);
            }
            robots.reset_elapsed[r] += 1;
            robots.reset_due[r] = robots.reset_elapsed[r] >= reset_times.length[r];
        } else {
            iv.kind = InterventionKind::Teleop;
        }
    }
}

/// Step/Conclude: counts the step into the metrics and advances episode clocks and intervention
/// durations.
pub fn conclude_step(
    outcomes: Res<StepOutcomes>,
    mut metrics: ResMut<FleetMetrics>,
    mut robots: ResMut<RobotStates>,
    mut interventions: Query<&mut Intervention>,
) {
    let metrics = &mut *metrics;
    let RobotStates { mode, episode_step, reset_elapsed, reset_due, human, .. } = &mut *robots;
    for (i, o) in outcomes.0.iter().enumerate() {
        metrics.successes += u64::from(o.successes);
        metrics.reward += o.reward;
        metrics.violations += u64::from(o.violated);
        // In a constraint state: waiting for a human (idle) or being reset.
        metrics.idle_time += u64::from(matches!(mode[i], Mode::Idle | Mode::Reset));
        metrics.waiting_time += u64::from(mode[i] == Mode::Idle);
        metrics.human_actions += u64::from(human[i].is_some());
        if o.moved {
            episode_step[i] += 1;
        }
        if o.hard_reset {
            metrics.hard_resets += 1;
            reset_elapsed[i] = 0;
            reset_due[i] = false;
        }
        if o.soft_reset || o.hard_reset {
            episode_step[i] = 0;
        }
    }
    for mut iv in &mut interventions {
        iv.elapsed += 1;
    }
}
