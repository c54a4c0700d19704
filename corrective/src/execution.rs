//! Simulated executions of a schedule with an operator who corrects the low-confidence robot.
//!
//! Each step of Δt_s, every running robot is high or low confidence at its reference sample.
//! The operator watches the low-confidence robot and corrects it where the workpiece needs it
//! (missing a needed correction, or giving an unneeded one, at the error rate). A correction
//! presses harder along the admissible direction, which also changes the warp gradient, so the
//! corrected robot drifts from the schedule; the other robot adapts in real time: eq. 18 while
//! one robot is low, Algorithm 1 while both are high.

use rand::Rng;

use super::demonstrations::{State, Workpiece};
use super::margins::{Rates, paired_steps};
use super::schedule::Schedule;
use super::warping::TaskModel;

/// What one execution of a schedule by two robots gave.
#[derive(Clone, Debug, PartialEq)]
pub struct PairOutcome {
    /// Steps at which both robots were low confidence at once.
    pub overlaps: usize,
    /// Steps at which the operator corrected a robot.
    pub corrections: usize,
    /// Steps until both robots were done.
    pub steps: usize,
    /// Per robot: at each reference sample it watched, whether it was corrected there.
    pub observed: Vec<Vec<Option<bool>>>,
    /// Per robot: the executed behaviour on the reference samples, for eq. 21.
    pub executed: Vec<Vec<State>>,
    /// Per robot: each step (from 0) at which it was low confidence, with its time t_i then.
    pub low_steps: Vec<Vec<(usize, f64)>>,
}

/// The operator's behaviour in simulation.
#[derive(bevy_ecs::component::Component, Clone, Copy, Debug, PartialEq)]
pub struct OperatorModel {
    /// Chance per step of missing a needed correction, and of giving an unneeded one.
    pub error_rate: f64,
}

/// Executes `schedule` on two workpieces with a simulated operator (the paper's paired strategy:
/// two robots only).
pub fn execute_pair(
    schedule: &Schedule,
    model: &TaskModel,
    conf: &[bool],
    workpieces: &[Workpiece],
    operator: OperatorModel,
    rng: &mut impl Rng,
) -> PairOutcome {
    let plans = schedule.plans(model, conf);
    let robots = plans.len();
    assert_eq!(robots, 2, "the paired strategy executes two robots");
    let n = model.len();
    let dt = 1.0;
    let mut t: Vec<f64> = vec![0.0; robots];
    let mut started: Vec<bool> = (0..robots).map(|i| plans[i].offset <= 0.0).collect();
    let mut finished = vec![false; robots];
    let mut observed = vec![vec![None; n]; robots];
    let mut executed: Vec<Vec<State>> = vec![model.mean.clone(); robots];
    let mut outcome = PairOutcome {
        overlaps: 0,
        corrections: 0,
        steps: 0,
        observed: Vec::new(),
        executed: Vec::new(),
        low_steps: vec![Vec::new(); robots],
    };
    let mut attended: Option<usize> = None;
    let limit = 20 * (schedule.total_time().ceil() as usize + 10);
    while finished.iter().any(|f| !f) && outcome.steps < limit {
        outcome.steps += 1;
        let running: Vec<bool> = (0..robots).map(|i| started[i] && !finished[i]).collect();
        let low: Vec<bool> = (0..robots).map(|i| running[i] && !plans[i].conf(t[i])).collect();
        let lows = low.iter().filter(|&&l| l).count();
        if lows > 1 {
            outcome.overlaps += 1;
        }
        for i in (0..robots).filter(|&i| low[i]) {
            outcome.low_steps[i].push((outcome.steps - 1, t[i]));
        }
        // The operator stays with the robot they are correcting while it is low, else takes the
        // first low one.
        attended = match attended {
            Some(i) if low[i] => Some(i),
            _ => low.iter().position(|&l| l),
        };
        let mut step = vec![dt; robots];
        if let Some(i) = attended {
            let k = plans[i].sample(t[i]).unwrap_or(0);
            let needed = workpieces[i].needs_correction(model.phases[k], model.positions[k]);
            let draw: f64 = rng.random();
            let corrects = if needed { draw >= operator.error_rate } else { draw < operator.error_rate };
            if corrects {
                outcome.corrections += 1;
                let u =
                    if needed { 0.5 + 0.5 * rng.random::<f64>() } else { 2.0 * rng.random::<f64>() - 1.0 };
                let command = model.command(k, u);
                step[i] = dt * schedule.executions[i].gradients[k] / command[3];
                executed[i][k] = [command[0], command[1], command[2]];
            }
            let after = plans[i].reference_time(t[i] + step[i]);
            // Fractional samples: every low sample the step covers gets the observation.
            let last = (after.ceil() as usize).clamp(k + 1, n);
            for s in k..last {
                if !conf[s] {
                    let z = observed[i][s].get_or_insert(false);
                    *z |= corrects;
                }
            }
        }
        let rates = |i: usize| if running[i] { plans[i].rates(t[i]) } else { Rates::IDLE };
        paired_steps(
            [t[0], t[1]],
            [running[0], running[1]],
            [low[0], low[1]],
            [rates(0), rates(1)],
            &mut step,
            dt,
        );
        for i in 0..robots {
            if running[i] {
                t[i] += step[i];
                if t[i] >= plans[i].offset + schedule.executions[i].length() {
                    finished[i] = true;
                }
            }
        }
        // A robot that has not started shifts its start with the first robot's deviation.
        for i in 1..robots {
            if !started[i] {
                t[i] = if running[0] { t[0] } else { t[i] + dt };
                if t[i] >= plans[i].offset {
                    started[i] = true;
                }
            }
        }
    }
    outcome.observed = observed;
    outcome.executed = executed;
    outcome
}
