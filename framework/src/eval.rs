//! Evaluation: one policy alone (no humans), one episode per robot, side by side.

use crate::agent::Agent;
use crate::environment::{Environment, Moved, Supervisor};
use crate::fleet::Batch;
use crate::rng::{self, FleetRng};

/// What an evaluation found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalReport {
    /// Episodes rolled out.
    pub episodes: usize,
    /// Episodes that succeeded.
    pub successes: usize,
    /// Episodes that ended in a constraint violation.
    pub violations: usize,
    /// Mean total reward per episode.
    pub mean_return: f64,
}

impl EvalReport {
    /// Share of episodes that succeeded.
    pub fn success_rate(&self) -> f64 {
        if self.episodes == 0 { 0.0 } else { self.successes as f64 / self.episodes as f64 }
    }
}

/// One episode per robot of `env`, all side by side, with `agent` (or the supervisor when
/// `None`).
pub fn roll_out<E: Environment>(
    mut env: E,
    mut supervisor: Box<dyn Supervisor<E>>,
    mut agent: Option<&mut dyn Agent>,
    mut rng: FleetRng,
) -> EvalReport {
    let episodes = env.robots();
    let spaces = env.spaces();
    let mut observations = Batch::zeros(episodes, spaces.observation_dims);
    let mut actions = Batch::zeros(episodes, spaces.action.dims());
    let mut active = vec![true; episodes];
    let mut returns = vec![0.0f64; episodes];
    let mut moved = vec![Moved::default(); episodes];
    let mut supervisor_rng = rng::stream(0, "eval-supervisor");
    let (mut successes, mut violations) = (0, 0);
    for _ in 0..env.horizon() {
        if !active.iter().any(|a| *a) {
            break;
        }
        for i in 0..episodes {
            env.observe(i, observations.row_mut(i));
        }
        match &mut agent {
            Some(agent) => agent.act(&observations, &mut actions),
            None => {
                for i in 0..episodes {
                    supervisor.act(&env, i, &mut supervisor_rng, actions.row_mut(i));
                }
            }
        }
        for i in 0..episodes {
            spaces.action.clip(actions.row_mut(i));
        }
        env.step(&actions, &active, &mut rng, &mut moved);
        for i in 0..episodes {
            if !active[i] {
                continue;
            }
            returns[i] += moved[i].reward;
            if moved[i].success {
                successes += 1;
                active[i] = false;
            } else if env.constraint(i) {
                violations += 1;
                active[i] = false;
            }
        }
    }
    let mean_return = if episodes == 0 { 0.0 } else { returns.iter().sum::<f64>() / episodes as f64 };
    EvalReport { episodes, successes, violations, mean_return }
}
