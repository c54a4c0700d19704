//! Dataset aggregation: the human-labelled dataset D, and the transitions of each step.

use bevy_ecs::prelude::*;

use crate::fleet::{Batch, ExecutedActions, Mode, Observations, RobotStates, StepOutcomes};

/// The transitions of robots that moved this step (teleoperated or autonomous), by robot.
#[derive(Resource, Clone, Debug, Default)]
pub struct StepTransitions {
    /// Robot indices, in index order.
    pub robots: Vec<usize>,
    /// Whether a human chose the action (teleop): only these join D.
    pub teleop: Vec<bool>,
    /// c(s′) of each transition.
    pub constraint: Vec<bool>,
    /// Whether each transition reached the goal.
    pub success: Vec<bool>,
    /// Whether each transition ended its episode (success, horizon or violation).
    pub done: Vec<bool>,
}

/// The dataset D of human teleoperation pairs (s, π_H(s)) as the framework keeps it: its size,
/// and the pairs the last step added (bounded by N; hard resets add nothing). D itself has one
/// owner each for its two uses: the agent keeps what it trains on (it sees every pair in
/// [`Agent::observe_step`](crate::Agent::observe_step); the learner's demonstrations), and
/// `fleet run` appends every pair, as the step that added it ends, to the run's
/// `human_data.bin`.
#[derive(Resource, Clone, Debug, Default)]
pub struct HumanDataset {
    /// The last step's pairs' observations, one row of `observation_dims` per pair.
    pub observations: Vec<f32>,
    /// The last step's pairs' supervisor actions, one row of `action_dims` per pair.
    pub actions: Vec<f32>,
    /// |D|: the pairs added since the run began, the last step's included.
    pub len: usize,
    /// The human who gave each of the last step's pairs (their index).
    pub humans: Vec<u32>,
    /// The step of each of the last step's pairs.
    pub steps: Vec<u64>,
}

impl HumanDataset {
    /// How many pairs the last step added (the rows of the other fields).
    pub fn added(&self) -> usize {
        self.humans.len()
    }
}

/// Aggregate/Collect: builds [`StepTransitions`] and puts the step's teleop pairs into [`HumanDataset`].
#[expect(
    clippy::too_many_arguments,
    reason = "a bevy system takes one parameter per resource or query it touches"
)]
pub fn collect_transitions(
    clock: Res<crate::fleet::FleetClock>,
    input: Res<crate::humans::HumanInput>,
    robots: Res<RobotStates>,
    outcomes: Res<StepOutcomes>,
    observations: Res<Observations>,
    executed: Res<ExecutedActions>,
    mut transitions: ResMut<StepTransitions>,
    mut dataset: ResMut<HumanDataset>,
) {
    let t = &mut *transitions;
    dataset.observations.clear();
    dataset.actions.clear();
    dataset.humans.clear();
    dataset.steps.clear();
    t.robots.clear();
    t.teleop.clear();
    t.constraint.clear();
    t.success.clear();
    t.done.clear();
    for (i, (o, mode)) in outcomes.0.iter().zip(&robots.mode).enumerate() {
        if !o.moved {
            continue;
        }
        // A step left unanswered from outside (by a person) was the policy's: not a human label.
        let teleop = *mode == Mode::Teleop && !input.unanswered[i];
        t.robots.push(i);
        t.teleop.push(teleop);
        t.constraint.push(o.violated);
        t.success.push(o.success);
        t.done.push(o.violated || o.soft_reset);
        if teleop {
            dataset.observations.extend_from_slice(observations.0.row(i));
            dataset.actions.extend_from_slice(executed.0.row(i));
            dataset.humans.push(robots.human[i].map_or(u32::MAX, |h| h as u32));
            dataset.steps.push(clock.t);
            dataset.len += 1;
        }
    }
}

/// Everything an agent needs to learn from one step: the transitions and the batches they index.
#[derive(Clone, Copy, Debug)]
pub struct StepView<'a> {
    /// Which robots moved, and their labels.
    pub transitions: &'a StepTransitions,
    /// s of every robot.
    pub observations: &'a Batch,
    /// The executed action of every robot (π_H(s) under teleop).
    pub actions: &'a Batch,
    /// s′ of every robot (before any reset).
    pub next_observations: &'a Batch,
}
