//! The agent contract: the fleet's shared policy π_θ and its allocation estimates.

use std::path::Path;

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;

use crate::dataset::{StepTransitions, StepView};
use crate::fleet::{
    AllocationMetrics, Batch, ExecutedActions, FleetClock, NextObservations, Observations, ProposedActions,
    RobotMetrics, RobotStates,
};
use crate::sets::{AggregateSystems, FleetSystems, RecordSystems, ScoreSystems};
use crate::snapshot::{StateAppExt, StateError};

/// A checkpoint that could not be written or read ([`Agent::save`], [`Agent::load`]): what the
/// agent reports, with its own error as the source (it names the file).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct CheckpointError(#[source] pub Box<dyn std::error::Error + Send + Sync>);

impl CheckpointError {
    /// The agent's own error as a checkpoint error.
    pub fn new(error: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self(Box::new(error))
    }
}

/// What one training call did, for the metrics and the progress view.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrainReport {
    /// Gradient steps of the policy.
    pub updates: u32,
    /// Gradient steps of the critics.
    pub critic_updates: u32,
    /// Mean policy loss over those steps, if any were taken.
    pub policy_loss: Option<f32>,
}

/// The arithmetic a learner has done so far: floating-point operations of its matrix products
/// (two per multiply-accumulate, counted from each layer's shape as it is run), by part, and
/// apart from them the parameter values its optimizer updated. Products with a layer's weights
/// are what a learner's step is made of; the rest (activations, losses, Adam) is not counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LearnerWork {
    /// The policy's forward passes in training.
    pub policy_forward: u64,
    /// The policy's backward passes.
    pub policy_backward: u64,
    /// The policy's inference: the fleet's actions and uncertainties.
    pub policy_inference: u64,
    /// The critics' forward passes in training.
    pub critic_forward: u64,
    /// The critics' backward passes.
    pub critic_backward: u64,
    /// The critics' inference: risk estimates, and the targets of their updates (the policy's
    /// next action and the target networks' values).
    pub critic_inference: u64,
    /// Parameter values the optimizer updated (Adam's work, not in the products' count).
    pub optimizer_parameters: u64,
    /// The arithmetic of the products, as a scene names it (`"F32"`, `"Bf16"`); empty for a
    /// learner that does not say.
    pub precision: &'static str,
}

impl LearnerWork {
    /// Floating-point operations of all the products.
    pub fn product_flops(&self) -> u64 {
        self.policy_forward
            + self.policy_backward
            + self.policy_inference
            + self.critic_forward
            + self.critic_backward
            + self.critic_inference
    }

    /// What was done since `earlier` (a count taken before).
    pub fn since(&self, earlier: &LearnerWork) -> LearnerWork {
        LearnerWork {
            policy_forward: self.policy_forward - earlier.policy_forward,
            policy_backward: self.policy_backward - earlier.policy_backward,
            policy_inference: self.policy_inference - earlier.policy_inference,
            critic_forward: self.critic_forward - earlier.critic_forward,
            critic_backward: self.critic_backward - earlier.critic_backward,
            critic_inference: self.critic_inference - earlier.critic_inference,
            optimizer_parameters: self.optimizer_parameters - earlier.optimizer_parameters,
            precision: self.precision,
        }
    }

    /// The parts by name, in the order `summary.json` lists them.
    pub fn parts(&self) -> [(&'static str, u64); 7] {
        [
            ("policy_forward", self.policy_forward),
            ("policy_backward", self.policy_backward),
            ("policy_inference", self.policy_inference),
            ("critic_forward", self.critic_forward),
            ("critic_backward", self.critic_backward),
            ("critic_inference", self.critic_inference),
            ("optimizer_parameters", self.optimizer_parameters),
        ]
    }
}

/// The fleet's policy: one agent acts for every robot, in batches.
///
/// A fixed policy that steers every robot towards the origin and reports its distance from it
/// as its uncertainty, named `Homing` for scenes:
///
/// ```
/// use fleet_framework::prelude::*;
/// use fleet_framework::{AgentContext, ConfigError};
///
/// #[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
/// struct HomingConfig { gain: f32 }
///
/// struct Homing { gain: f32 }
///
/// impl Agent for Homing {
///     fn act(&mut self, observations: &Batch, actions: &mut Batch) {
///         for i in 0..observations.rows() {
///             for (a, o) in actions.row_mut(i).iter_mut().zip(observations.row(i)) {
///                 *a = -self.gain * o;
///             }
///         }
///     }
///     fn estimate(&mut self, observations: &Batch, _actions: &Batch, metrics: &mut [RobotMetrics]) {
///         for (i, m) in metrics.iter_mut().enumerate() {
///             m.uncertainty = observations.row(i).iter().map(|o| o * o).sum::<f32>().sqrt();
///         }
///     }
/// }
///
/// impl Named<Agents> for Homing {
///     const NAME: &'static str = "Homing";
///     type Config = HomingConfig;
/// }
///
/// impl NamedAgent for Homing {
///     fn from_config(config: &HomingConfig, _context: AgentContext<'_>) -> Result<Self, ConfigError> {
///         Ok(Homing { gain: config.gain })
///     }
/// }
///
/// let mut agent = Homing { gain: 0.5 };
/// let mut observations = Batch::zeros(1, 2);
/// observations.row_mut(0).copy_from_slice(&[2.0, -4.0]);
/// let mut actions = Batch::zeros(1, 2);
/// agent.act(&observations, &mut actions);
/// assert_eq!(actions.row(0), &[-1.0, 2.0]);
/// ```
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
    fn save(&self, _dir: &Path) -> Result<(), CheckpointError> {
        Ok(())
    }
    /// Restores what [`Agent::save`] wrote.
    fn load(&mut self, _dir: &Path) -> Result<(), CheckpointError> {
        Ok(())
    }
    /// Its whole state for a snapshot ([`snapshot`](crate::snapshot)), beyond what
    /// [`Agent::save`] keeps: everything `act`, `estimate`, `observe_step` and `train` depend on
    /// (weights, optimizer moments, data, random stream, counters), or why it cannot be saved.
    /// The default says it is not implemented: runs with the agent cannot be resumed.
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Err(StateError::NotImplemented("Agent::save_state"))
    }
    /// Restores what [`Agent::save_state`] wrote into an agent built from the same config.
    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Err(StateError::NotImplemented("Agent::restore_state"))
    }
    /// The arithmetic done since the agent was built (pretraining included), for a learner that
    /// counts it; `None` (the default) for one that does not. Not part of the saved state.
    fn work(&self) -> Option<LearnerWork> {
        None
    }
}

/// The fleet's agent, as a resource.
#[derive(Resource)]
pub struct AgentRes<A: Agent>(pub A);

/// The last training report, for the metrics and the progress view.
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct LastTraining(pub TrainReport);

/// Training so far: gradient steps since the fleet started (pretraining not included).
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrainingTotals {
    /// Policy gradient steps.
    pub policy_updates: u64,
    /// Critic gradient steps.
    pub critic_updates: u64,
}

/// Wall time spent in the agent's calls (act, estimate, observe, train) since the app was built,
/// beside the rest of the step. Measured, so never part of an output that must be reproducible.
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct AgentTime {
    /// Seconds in the agent.
    pub seconds: f64,
}

/// Reads the installed agent's [`Agent::work`] without knowing its type.
#[derive(Resource, Clone, Copy)]
struct WorkProbe(fn(&World) -> Option<LearnerWork>);

fn work_of<A: Agent>(world: &World) -> Option<LearnerWork> {
    world.get_resource::<AgentRes<A>>().and_then(|agent| agent.0.work())
}

/// The fleet agent's [`Agent::work`] so far: `None` without an agent, or for one that does not
/// count its work.
pub fn learner_work(world: &World) -> Option<LearnerWork> {
    world.get_resource::<WorkProbe>().and_then(|probe| (probe.0)(world))
}

/// Runs `f` on the agent, adding its wall time to [`AgentTime`].
fn timed<R>(time: &mut AgentTime, f: impl FnOnce() -> R) -> R {
    let started = std::time::Instant::now();
    let result = f();
    time.seconds += started.elapsed().as_secs_f64();
    result
}

/// Where and how often the agent saves checkpoints: `dir/step-<t>` every `every` steps (0:
/// never) and `dir/final` after the last step of the run.
#[derive(Resource, Clone, Debug, Default, PartialEq, Eq)]
pub struct Checkpoints {
    /// The checkpoint directory; `None` saves nothing.
    pub dir: Option<std::path::PathBuf>,
    /// Interval in fleet steps.
    pub every: u64,
}

/// A checkpoint that could not be written; the run records it and goes on.
#[derive(Resource, Clone, Debug, Default)]
pub struct CheckpointErrors(pub Vec<String>);

/// Runs agent `A` in the fleet loop: Act, Score/Estimate, Aggregate and Train.
pub struct AgentPlugin<A: Agent> {
    agent: std::sync::Mutex<Option<A>>,
}

impl<A: Agent> AgentPlugin<A> {
    /// A plugin that installs `agent`.
    pub fn new(agent: A) -> Self {
        Self { agent: std::sync::Mutex::new(Some(agent)) }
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
        app.add_state_part("agent", save_agent::<A>, restore_agent::<A>);
        app.insert_resource(AgentRes(agent))
            .insert_resource(WorkProbe(work_of::<A>))
            .init_resource::<AgentTime>()
            .init_resource::<LastTraining>()
            .init_resource::<TrainingTotals>()
            .init_resource::<Checkpoints>()
            .init_resource::<CheckpointErrors>()
            .add_systems(Update, propose_actions::<A>.in_set(FleetSystems::Act))
            .add_systems(Update, estimate_metrics::<A>.in_set(ScoreSystems::Estimate))
            .add_systems(Update, observe_transitions::<A>.in_set(AggregateSystems::Absorb))
            .add_systems(Update, train_agent::<A>.in_set(FleetSystems::Train))
            .add_systems(Update, save_checkpoints::<A>.in_set(RecordSystems::Checkpoint));
    }

    fn is_unique(&self) -> bool {
        true
    }
}

fn save_agent<A: Agent>(world: &World) -> Result<Vec<u8>, StateError> {
    let name = crate::snapshot::type_label::<A>();
    world
        .resource::<AgentRes<A>>()
        .0
        .save_state()
        .map_err(|e| StateError::saving(format!("the agent {name}"), e))
}

fn restore_agent<A: Agent>(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    world.resource_mut::<AgentRes<A>>().0.restore_state(bytes)
}

/// Act: one batched inference for the whole fleet.
pub fn propose_actions<A: Agent>(
    mut agent: ResMut<AgentRes<A>>,
    observations: Res<Observations>,
    mut proposed: ResMut<ProposedActions>,
    mut time: ResMut<AgentTime>,
) {
    timed(&mut time, || agent.0.act(&observations.0, &mut proposed.0));
}

/// Score/Estimate: the allocation metrics of every robot.
pub fn estimate_metrics<A: Agent>(
    mut agent: ResMut<AgentRes<A>>,
    observations: Res<Observations>,
    proposed: Res<ProposedActions>,
    robots: Res<RobotStates>,
    mut metrics: ResMut<AllocationMetrics>,
    mut time: ResMut<AgentTime>,
) {
    metrics.0.clear();
    metrics.0.extend(
        robots.constraint.iter().map(|&constraint| RobotMetrics { constraint, ..RobotMetrics::default() }),
    );
    timed(&mut time, || agent.0.estimate(&observations.0, &proposed.0, &mut metrics.0));
}

/// Aggregate: hands the step's transitions to the agent.
pub fn observe_transitions<A: Agent>(
    mut agent: ResMut<AgentRes<A>>,
    transitions: Res<StepTransitions>,
    observations: Res<Observations>,
    actions: Res<ExecutedActions>,
    next: Res<NextObservations>,
    mut time: ResMut<AgentTime>,
) {
    timed(&mut time, || {
        agent.0.observe_step(StepView {
            transitions: &transitions,
            observations: &observations.0,
            actions: &actions.0,
            next_observations: &next.0,
        })
    });
}

/// Train: the agent's updates for this step.
pub fn train_agent<A: Agent>(
    mut agent: ResMut<AgentRes<A>>,
    clock: Res<FleetClock>,
    mut last: ResMut<LastTraining>,
    mut totals: ResMut<TrainingTotals>,
    mut time: ResMut<AgentTime>,
) {
    last.0 = timed(&mut time, || agent.0.train(clock.t));
    totals.policy_updates += u64::from(last.0.updates);
    totals.critic_updates += u64::from(last.0.critic_updates);
}

/// Record: saves the agent at the configured interval and after the run's last step.
pub fn save_checkpoints<A: Agent>(
    agent: Res<AgentRes<A>>,
    clock: Res<FleetClock>,
    config: Res<crate::FleetConfig>,
    checkpoints: Res<Checkpoints>,
    mut errors: ResMut<CheckpointErrors>,
) {
    let Some(dir) = &checkpoints.dir else {
        return;
    };
    let done = clock.t + 1;
    let mut targets = Vec::new();
    // The last step's checkpoint is `final` alone, not also `step-T`.
    if checkpoints.every > 0 && done.is_multiple_of(checkpoints.every) && done < config.steps {
        targets.push(dir.join(format!("step-{done}")));
    }
    if done == config.steps {
        targets.push(dir.join("final"));
    }
    for target in targets {
        if let Err(e) = agent.0.save(&target) {
            errors.0.push(format!("{}: {e}", target.display()));
        }
    }
}
