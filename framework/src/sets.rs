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
    /// Who can help, then the Fleet-DAgger allocator assigns humans to robots (see
    /// [`AllocateSystems`]).
    Allocate,
    /// Teleoperation replaces a robot's action with the supervisor's; hard resets count down;
    /// robots in a constraint state without a human idle (see [`InterveneSystems`]).
    Intervene,
    /// Environments advance; successes, horizons and finished hard resets reset robots.
    Step,
    /// Human-labelled transitions join the dataset D; constraint and goal labels feed the critics
    /// (see [`AggregateSystems`]).
    Aggregate,
    /// Policy and critic updates.
    Train,
    /// Checkpoints, then metrics and trace (see [`RecordSystems`]).
    Record,
}

/// The three parts of [`FleetSystems::Observe`], chained inside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObserveSystems {
    /// Whatever the environment must hear before it can say what its robots see (robots that
    /// run elsewhere join and report).
    Gather,
    /// The environment writes each robot's observation and c(s).
    Write,
    /// Who notes what the observation brought (which robots are reachable, which began an
    /// episode unseen).
    Note,
}

/// The three parts of [`FleetSystems::Score`], chained inside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ScoreSystems {
    /// The agent estimates uncertainty, risk and goal risk of each robot.
    Estimate,
    /// The active priority function turns the estimates into the ranking.
    Rank,
    /// Whoever records the step's signals notes the estimates and the ranking
    /// ([`signals`](crate::signals)); empty otherwise.
    Note,
}

/// The two halves of [`FleetSystems::Step`], chained inside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StepSystems {
    /// The environment moves robots and applies resets.
    Advance,
    /// The core counts the outcomes: metrics, episode clocks, intervention durations.
    Conclude,
}

/// The two halves of [`FleetSystems::Allocate`], chained inside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AllocateSystems {
    /// Models of the humans say who is there ([`HumanStatus::away`](crate::HumanStatus)).
    Availability,
    /// The allocator assigns and releases humans and sets every robot's mode.
    Assign,
}

/// The four parts of [`FleetSystems::Intervene`], chained inside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InterveneSystems {
    /// The environment draws the robots whose humans look at them
    /// ([`Drawings`](crate::humans::Drawings)).
    Draw,
    /// Humans outside the program are asked about the robots they hold
    /// ([`HumanInput`](crate::humans::HumanInput)).
    Request,
    /// The core performs the interventions: hard resets progress.
    Perform,
    /// The environment writes every robot's executed action.
    Teleoperate,
}

/// The two halves of [`FleetSystems::Aggregate`], chained inside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AggregateSystems {
    /// The core collects the step's transitions and its pairs of D.
    Collect,
    /// The agent takes them in (its demonstrations, its critics' labels).
    Absorb,
}

/// The two halves of [`FleetSystems::Record`], chained inside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RecordSystems {
    /// The agent saves its checkpoints (the clock still reads the step just run).
    Checkpoint,
    /// The core writes the step's metrics and trace line and advances the clock; front ends
    /// read them.
    Write,
}
