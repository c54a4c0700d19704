//! The agent contract: the fleet's shared policy π_θ and its allocation estimates.

use std::path::Path;

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;

use crate::dataset::{StepTransitions, StepView};
use crate::error::FrameworkError;
use crate::fleet::{
    AllocationMetrics, Batch, ExecutedActions, FleetClock, NextObservations, Observations,
    ProposedActions, Robot, RobotMetrics, RobotStatus,
};
use crate::sets::{FleetSystems, ScoreSystems};

/// What one training call did, for the metrics and the progress view.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrainReport {
    /// Gradient steps taken.
    pub updates: u32,
    /// Mean policy loss over those steps, if any were taken.
    pub policy_loss: Option<f32>,
}

/// The fleet's policy: one agent acts for every robot, in batches.
///
/// A stateless agent (a fixed policy) keeps the provided `observe_step`, `train`, `save` and
/// `load`, which have nothing to learn, store or restore.
pub trait Agent: Send + Sync + 'static {
    /// Proposes an action for every robot: `actions.row(i)` for `observations.row(i)`.
    fn act(&mut self, observations: &Batch, actions: &mut Batch);
    /// Writes uncertainty, risk and goal risk for every robot, given the proposed actions
    /// (`metrics[i].constraint` is already set). Reuse what `act` computed where possible.
    fn estimate(&mut self, observations: &Batch, actions: &Batch, metrics: &mut [RobotMetrics]);
    /// Sees the step's transitions: human-labelled ones for D, all of them for the critics.
    fn observe_step(&mut self, _step: StepView<'_>) {}
    /// Trains after fleet step `t`.
    fn train(&mut self, _t: u64) -> TrainReport {
        TrainReport::default()
    }
    /// Saves weights and counters into `dir`.
    fn save(&self, _dir: &Path) -> Result<(), FrameworkError> {
        Ok(())
    }
    /// Restores what [`Agent::save`] wrote.
    fn load(&mut self, _dir: &Path) -> Result<(), FrameworkError> {
        Ok(())
    }
}

/// The fleet's agent, as a resource.
#[derive(Resource)]
pub struct AgentRes<A: Agent>(pub A);

/// The last training report, for the metrics and the progress view.
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct LastTraining(pub TrainReport);

/// Runs agent `A` in the fleet loop: Act, Score/Estimate, Aggregate and Train.
pub struct AgentPlugin<A: Agent> {
    agent: std::sync::Mutex<Option<A>>,
}

impl<A: Agent> AgentPlugin<A> {
    /// A plugin that installs `agent`.
    pub fn new(agent: A) -> Self {
        Self {
            agent: std::sync::Mutex::new(Some(agent)),
        }
    }
}

impl<A: Agent> Plugin for AgentPlugin<A> {
    fn build(&self, app: &mut App) {
        let agent = self
            .agent
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
            .expect("invariant: an AgentPlugin is built once");
        app.insert_resource(AgentRes(agent))
            .init_resource::<LastTraining>()
            .add_systems(Update, propose_actions::<A>.in_set(FleetSystems::Act))
            .add_systems(Update, estimate_metrics::<A>.in_set(ScoreSystems::Estimate))
            .add_systems(
                Update,
                observe_transitions::<A>
                    .in_set(FleetSystems::Aggregate)
                    .after(crate::dataset::collect_transitions),
            )
            .add_systems(Update, train_agent::<A>.in_set(FleetSystems::Train));
    }

    fn is_unique(&self) -> bool {
        true
    }
}

/// Act: one batched inference for the whole fleet.
pub fn propose_actions<A: Agent>(
    mut agent: ResMut<AgentRes<A>>,
    observations: Res<Observations>,
    mut proposed: ResMut<ProposedActions>,
) {
    agent.0.act(&observations.0, &mut proposed.0);
}

/// Score/Estimate: the allocation metrics of every robot.
pub fn estimate_metrics<A: Agent>(
    mut agent: ResMut<AgentRes<A>>,
    observations: Res<Observations>,
    proposed: Res<ProposedActions>,
    robots: Query<(&Robot, &RobotStatus)>,
    mut metrics: ResMut<AllocationMetrics>,
) {
    metrics
        .0
        .resize(observations.0.rows(), RobotMetrics::default());
    for (robot, status) in &robots {
        metrics.0[robot.index] = RobotMetrics {
            constraint: status.constraint,
            ..RobotMetrics::default()
        };
    }
    agent
        .0
        .estimate(&observations.0, &proposed.0, &mut metrics.0);
}

/// Aggregate: hands the step's transitions to the agent.
pub fn observe_transitions<A: Agent>(
    mut agent: ResMut<AgentRes<A>>,
    transitions: Res<StepTransitions>,
    observations: Res<Observations>,
    actions: Res<ExecutedActions>,
    next: Res<NextObservations>,
) {
    agent.0.observe_step(StepView {
        transitions: &transitions,
        observations: &observations.0,
        actions: &actions.0,
        next_observations: &next.0,
    });
}

/// Train: the agent's updates for this step.
pub fn train_agent<A: Agent>(
    mut agent: ResMut<AgentRes<A>>,
    clock: Res<FleetClock>,
    mut last: ResMut<LastTraining>,
) {
    last.0 = agent.0.train(clock.t);
}
