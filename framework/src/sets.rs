//! The nine steps of one fleet timestep, as ordered system sets.

use bevy_ecs::schedule::SystemSet;

/// One fleet timestep, in this order (chained once by [`FleetPlugin`](crate::FleetPlugin)).
///
/// Plugins add their systems with `.in_set(FleetSystems::…)`; they never order sets themselves.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FleetSystems {
    /// Environments write each robot's observation and constraint flag c(s).
    Observe,
    /// The agent proposes every robot's action (one batched inference for the fleet).
    Act,
    /// The agent writes allocation metrics, then the priority function ranks robots
    /// (see [`ScoreSystems`]).
    Score,
    /// The Fleet-DAgger allocator assigns humans to robots.
    Allocate,
    /// Teleoperation replaces a robot's action with the supervisor's; hard resets count down;
    /// robots in a constraint state without a human idle.
    Intervene,
    /// Environments advance; successes, horizons and finished hard resets reset robots.
    Step,
    /// Human-labelled transitions join the dataset D; constraint and goal labels feed the critics.
    Aggregate,
    /// Policy and critic updates.
    Train,
    /// Metrics, trace and checkpoints.
    Record,
}

/// The two halves of [`FleetSystems::Score`], chained inside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ScoreSystems {
    /// The agent estimates uncertainty, risk and goal risk of each robot.
    Estimate,
    /// The active priority function turns the estimates into the ranking.
    Rank,
}

/// The two halves of [`FleetSystems::Step`], chained inside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StepSystems {
    /// The environment moves robots and applies resets.
    Advance,
    /// The core counts the outcomes: metrics, episode clocks, intervention durations.
    Conclude,
}
