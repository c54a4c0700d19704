//! The core's part of a snapshot: the clock, the robots' columns, the interventions in progress,
//! the metrics, training totals, the dataset D and the checkpoint errors so far.

use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

use crate::agent::{CheckpointErrors, TrainingTotals};
use crate::dataset::HumanDataset;
use crate::fleet::{
    FleetClock, FleetIndex, HumanStatus, Intervention, InterventionKind, Mode, Ranking, RobotStates,
};
use crate::metrics::FleetMetrics;
use crate::snapshot::{StateError, decode, encode};

#[derive(Serialize, Deserialize)]
struct CoreState {
    t: u64,
    constraint: Vec<bool>,
    mode: Vec<Mode>,
    episode_step: Vec<u32>,
    reset_elapsed: Vec<u32>,
    reset_due: Vec<bool>,
    human: Vec<Option<usize>>,
    /// In the order the world's query visits them, so a restored world visits them alike.
    interventions: Vec<(usize, usize, InterventionKind, InterventionKind, u32, u32)>,
    ranking: Vec<usize>,
    metrics: [u64; 7],
    reward: f64,
    training: (u64, u64),
    dataset: (Vec<f32>, Vec<f32>, usize, Vec<u32>, Vec<u64>),
    checkpoint_errors: Vec<String>,
}

pub(crate) fn save(world: &World) -> Result<Vec<u8>, StateError> {
    let robots = world.resource::<RobotStates>();
    let m = world.resource::<FleetMetrics>();
    let training = world.get_resource::<TrainingTotals>().copied().unwrap_or_default();
    let dataset = world.resource::<HumanDataset>();
    let mut interventions = Vec::new();
    for entity in world.iter_entities() {
        if let Some(iv) = entity.get::<Intervention>() {
            interventions.push((iv.human, iv.robot, iv.started_as, iv.kind, iv.elapsed, iv.latency));
        }
    }
    let state = CoreState {
        t: world.resource::<FleetClock>().t,
        constraint: robots.constraint.clone(),
        mode: robots.mode.clone(),
        episode_step: robots.episode_step.clone(),
        reset_elapsed: robots.reset_elapsed.clone(),
        reset_due: robots.reset_due.clone(),
        human: robots.human.clone(),
        interventions,
        ranking: world.resource::<Ranking>().0.clone(),
        metrics: [
            m.successes,
            m.hard_resets,
            m.violations,
            m.idle_time,
            m.human_actions,
            m.switches,
            m.waiting_time,
        ],
        reward: m.reward,
        training: (training.policy_updates, training.critic_updates),
        dataset: (
            dataset.observations.clone(),
            dataset.actions.clone(),
            dataset.len,
            dataset.humans.clone(),
            dataset.steps.clone(),
        ),
        checkpoint_errors: world.get_resource::<CheckpointErrors>().map(|e| e.0.clone()).unwrap_or_default(),
    };
    Ok(encode(&state))
}

pub(crate) fn restore(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    let s: CoreState = decode(bytes)?;
    let robots = world.resource::<RobotStates>().len();
    let humans = world.resource::<FleetIndex>().humans.len();
    let columns =
        [s.constraint.len(), s.mode.len(), s.episode_step.len(), s.reset_elapsed.len(), s.reset_due.len()];
    if columns.iter().chain([&s.human.len()]).any(|&n| n != robots) {
        return Err(StateError::Mismatch(format!(
            "it holds columns of {} robots, the fleet has {robots}",
            s.human.len()
        )));
    }
    if let Some(&(h, r, ..)) = s.interventions.iter().find(|&&(h, r, ..)| h >= humans || r >= robots) {
        return Err(StateError::Mismatch(format!(
            "an intervention of human {h} on robot {r} is outside the fleet"
        )));
    }
    world.resource_mut::<FleetClock>().t = s.t;
    world.resource_mut::<Ranking>().0 = s.ranking;
    let human_entities = world.resource::<FleetIndex>().humans.clone();
    let mut links = Vec::with_capacity(s.interventions.len());
    for (human, robot, started_as, kind, elapsed, latency) in s.interventions {
        let entity = world.spawn(Intervention { human, robot, started_as, kind, elapsed, latency }).id();
        if let Some(mut status) = world.get_mut::<HumanStatus>(human_entities[human]) {
            status.intervention = Some(entity);
        }
        links.push((robot, entity));
    }
    {
        let mut states = world.resource_mut::<RobotStates>();
        states.constraint = s.constraint;
        states.mode = s.mode;
        states.episode_step = s.episode_step;
        states.reset_elapsed = s.reset_elapsed;
        states.reset_due = s.reset_due;
        states.human = s.human;
        for (robot, entity) in links {
            states.intervention[robot] = Some(entity);
        }
    }
    let [successes, hard_resets, violations, idle_time, human_actions, switches, waiting_time] = s.metrics;
    *world.resource_mut::<FleetMetrics>() = FleetMetrics {
        successes,
        hard_resets,
        violations,
        idle_time,
        human_actions,
        switches,
        reward: s.reward,
        waiting_time,
    };
    if let Some(mut totals) = world.get_resource_mut::<TrainingTotals>() {
        (totals.policy_updates, totals.critic_updates) = s.training;
    }
    let (observations, actions, len, humans, steps) = s.dataset;
    *world.resource_mut::<HumanDataset>() = HumanDataset { observations, actions, len, humans, steps };
    if let Some(mut errors) = world.get_resource_mut::<CheckpointErrors>() {
        errors.0 = s.checkpoint_errors;
    }
    Ok(())
}
