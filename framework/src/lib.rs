#![doc = include_str!("../README.md")]

pub mod action;
mod agent;
mod allocation;
mod config;
pub mod connectivity;
mod core;
mod core_state;
mod dataset;
pub mod drawing;
mod environment;
mod error;
pub mod eval;
mod fleet;
pub mod humans;
pub mod latency;
mod metrics;
pub mod offline;
pub mod people;
mod priority;
mod registry;
pub mod reset_time;
pub mod rng;
mod ron_text;
pub mod scene;
mod sets;
pub mod signals;
pub mod snapshot;
pub mod solo;
pub mod steps;
mod suggest;
pub mod team;

pub use agent::{
    Agent, AgentPlugin, AgentRes, AgentTime, CheckpointError, CheckpointErrors, Checkpoints, LastTraining,
    LearnerWork, TrainReport, TrainingTotals, learner_work,
};
pub use allocation::{
    AllocationPlan, Allocator, Assignment, HumanMatching, InOrder, Matching, PlanInput, SkilledFirst,
    allocate_humans,
};
pub use config::{ConfigError, ConfigNumber, FleetConfig, NonNegative, Positive, Probability};
pub use core::{FleetPlugin, Learning, conclude_step, perform_interventions};
pub use dataset::{HumanDataset, StepTransitions, StepView, collect_transitions};
pub use environment::{
    ActionSpace, Drawable, Env, Environment, EnvironmentKeys, EnvironmentPlugin, EnvironmentSpaces,
    ImageShape, Moved, RemoteRobots, Spaces, StepPlan, SuccessUnit, Sup, Supervisor, Transition,
    observe_robots, random_action, supervisor_fn,
};
pub use error::FrameworkError;
pub use fleet::{
    AllocationMetrics, Batch, ExecutedActions, FleetClock, FleetIndex, Human, HumanStatus, Intervention,
    InterventionKind, Mode, NextObservations, Observations, ProposedActions, Ranking, Robot, RobotMetrics,
    RobotStates, StepOutcome, StepOutcomes,
};
pub use metrics::{
    FleetMetrics, RunFolder, SetupFailure, StepRecord, StopRequest, TraceEnabled, UnmetRequirement,
};
pub use offline::{Episodes, OFFLINE_ROBOTS, roll_out_batched, roll_out_episodes, roll_out_offline};
pub use people::{PeopleInput, PeoplePlugin, PersonAnswer, PersonRequest};
pub use priority::{
    Priority, PriorityContext, PriorityFunction, PriorityPlugin, RankBuilder, RankReasons, Reasons,
};
pub use registry::{
    AgentBehaviour, AgentCapabilities, AgentChoice, AgentContext, Agents, Choice, EnvironmentBehaviour,
    EnvironmentChoice, Environments, ExpertFn, Form, Installer, Kind, Named, NamedAgent, NamedEnvironment,
    NamedPriority, OfflineData, PretrainingProgress, Priorities, PriorityBehaviour, PriorityChoice,
    PriorityNeeds, Registry, SceneConfig, SceneContext, config_of, perturb,
};
pub use rng::FleetSeed;
pub use sets::{
    AggregateSystems, AllocateSystems, FleetSystems, InterveneSystems, ObserveSystems, RecordSystems,
    ScoreSystems, StepSystems,
};
pub use snapshot::StateError;

/// The names most plugins need.
pub mod prelude {
    pub use crate::{
        ActionSpace, Agent, AgentPlugin, Agents, Batch, Drawable, Env, Environment, EnvironmentPlugin,
        Environments, FleetConfig, FleetPlugin, FleetSystems, Moved, Named, NamedAgent, NamedEnvironment,
        NamedPriority, Priorities, PriorityContext, PriorityFunction, PriorityPlugin, RankBuilder, Registry,
        RobotMetrics, SceneContext, Spaces, StateError, Supervisor, Transition, rng::FleetRng, supervisor_fn,
    };
}
