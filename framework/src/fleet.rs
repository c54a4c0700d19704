//! Robots, humans and interventions: the entities of a fleet, and the per-step data they share.

use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

/// A robot of the fleet; `index` is its position in every per-robot array and in the trace.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Robot {
    /// 0-based robot index.
    pub index: usize,
}

/// A human supervisor; `index` is the number the trace's `human_of` reports.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Human {
    /// 0-based human index.
    pub index: usize,
}

/// What a robot does during the current timestep.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Runs the fleet policy.
    #[default]
    Robot,
    /// A human teleoperates it with the supervisor policy π_H.
    Teleop,
    /// A human performs a hard reset; the robot does not move.
    Reset,
    /// In a constraint state with no human: it waits and does not move.
    Idle,
}

impl Mode {
    /// The name used in traces.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Robot => "robot",
            Mode::Teleop => "teleop",
            Mode::Reset => "reset",
            Mode::Idle => "idle",
        }
    }

    /// Whether the robot's environment advances it this step.
    pub fn moves(self) -> bool {
        matches!(self, Mode::Robot | Mode::Teleop)
    }
}

/// The state the core keeps for every robot, beside whatever its environment keeps: one column
/// per field, indexed by robot index like every other per-robot array of the fleet
/// ([`Observations`], [`AllocationMetrics`], [`StepOutcomes`]).
///
/// Robots are entities ([`Robot`]) that users can give components of their own; the core's state
/// of them lives here, in columns, so that the per-robot passes of a step are loops over slices
/// (at N = 100, a step with this state in components took 23% more instructions than a plain
/// loop doing the same work, and takes 9% more with it in columns: BENCHMARKS.md).
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct RobotStates {
    /// c(s) at the start of the current step.
    pub constraint: Vec<bool>,
    /// What the robot does this step (set by the allocator).
    pub mode: Vec<Mode>,
    /// Steps taken in the current episode (for the horizon).
    pub episode_step: Vec<u32>,
    /// Steps of the current hard reset already performed.
    pub reset_elapsed: Vec<u32>,
    /// Whether the hard reset finishes at the end of this step.
    pub reset_due: Vec<bool>,
    /// The helping human's index, if any.
    pub human: Vec<Option<usize>>,
    /// The intervention entity linking the robot to its human, if any.
    pub intervention: Vec<Option<Entity>>,
}

impl RobotStates {
    /// `robots` robots in their initial state: no constraint, no human, autonomous.
    pub fn new(robots: usize) -> Self {
        Self {
            constraint: vec![false; robots],
            mode: vec![Mode::Robot; robots],
            episode_step: vec![0; robots],
            reset_elapsed: vec![0; robots],
            reset_due: vec![false; robots],
            human: vec![None; robots],
            intervention: vec![None; robots],
        }
    }

    /// The number of robots.
    pub fn len(&self) -> usize {
        self.mode.len()
    }

    /// Whether the fleet has no robots.
    pub fn is_empty(&self) -> bool {
        self.mode.is_empty()
    }
}

/// The state of a human supervisor.
#[derive(Component, Clone, Debug, Default)]
pub struct HumanStatus {
    /// The intervention the human performs, if any.
    pub intervention: Option<Entity>,
    /// The human cannot help this step (a person who is not connected): the allocator assigns
    /// them nothing and releases the robot they held.
    pub away: bool,
}

/// The kind of help a human gives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum InterventionKind {
    /// Teleoperation with π_H.
    #[default]
    Teleop,
    /// A hard reset.
    HardReset,
}

/// One human helping one robot: an entity of its own, spawned on assignment and despawned on
/// release.
#[derive(Component, Clone, Debug, PartialEq, Eq)]
pub struct Intervention {
    /// The human's index.
    pub human: usize,
    /// The robot's index.
    pub robot: usize,
    /// How the assignment started: it decides which minimum time holds the human.
    pub started_as: InterventionKind,
    /// What the human does now (a teleoperation turns into a hard reset on a violation).
    pub kind: InterventionKind,
    /// Timesteps completed since the assignment's first step.
    pub elapsed: u32,
    /// Steps the human spends taking over the robot before acting on it (the switching latency,
    /// drawn on assignment; 0 without the latency model).
    pub latency: u32,
}

/// Entities by index, for the systems that go from a robot or human index to its entity.
#[derive(Resource, Clone, Debug, Default)]
pub struct FleetIndex {
    /// Robot entities, by robot index.
    pub robots: Vec<Entity>,
    /// Human entities, by human index.
    pub humans: Vec<Entity>,
}

/// The current fleet timestep t, counted from 0.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FleetClock {
    /// The step being run (or, after Record, the number of steps done).
    pub t: u64,
}

/// A row-major matrix of `f32`, one row per robot: observations and actions of the whole fleet.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
}

impl Batch {
    /// A `rows × cols` batch of zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self { rows, cols, data: vec![0.0; rows * cols] }
    }

    /// Number of rows (robots).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns (observation or action dimensions).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Row `i`, mutable.
    pub fn row_mut(&mut self, i: usize) -> &mut [f32] {
        &mut self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// All values, row after row.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// All values, row after row, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.data
    }
}

/// Every robot's observation at the start of the step (written in Observe).
#[derive(Resource, Clone, Debug, Default)]
pub struct Observations(pub Batch);

/// Every robot's next observation, after Step (written in Step for the transitions of Aggregate).
#[derive(Resource, Clone, Debug, Default)]
pub struct NextObservations(pub Batch);

/// The fleet policy's proposed action for every robot (written in Act).
#[derive(Resource, Clone, Debug, Default)]
pub struct ProposedActions(pub Batch);

/// The action each robot executes: the proposal, or the supervisor's under teleop (Intervene).
#[derive(Resource, Clone, Debug, Default)]
pub struct ExecutedActions(pub Batch);

/// What the agent estimates about one robot, for the priority function.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotMetrics {
    /// c(s) at the start of the step.
    pub constraint: bool,
    /// Epistemic uncertainty of the policy's action (ensemble variance or entropy).
    pub uncertainty: f32,
    /// Estimated probability of a constraint violation (safety critic).
    pub risk: f32,
    /// Estimated probability of not reaching the goal (goal critic), where there is one.
    pub goal_risk: f32,
}

/// Allocation metrics of every robot, by index (written in Score/Estimate).
#[derive(Resource, Clone, Debug, Default)]
pub struct AllocationMetrics(pub Vec<RobotMetrics>);

/// Robots with positive priority, highest first (written once per step in Score/Rank).
#[derive(Resource, Clone, Debug, Default, PartialEq, Eq)]
pub struct Ranking(pub Vec<usize>);

/// What happened to one robot during the environment step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepOutcome {
    /// The robot moved this step.
    pub moved: bool,
    /// The robot succeeded at its task during the step.
    pub success: bool,
    /// Successes credited to the step (see [`Moved::successes`](crate::Moved::successes)).
    pub successes: u32,
    /// Reward collected during the step.
    pub reward: f64,
    /// The robot entered a constraint state during the step.
    pub violated: bool,
    /// The episode ended with a soft reset (success or horizon).
    pub soft_reset: bool,
    /// A hard reset finished and restored a fresh initial state.
    pub hard_reset: bool,
}

/// Outcomes of the environment step, by robot index (written in Step/Advance).
#[derive(Resource, Clone, Debug, Default)]
pub struct StepOutcomes(pub Vec<StepOutcome>);
