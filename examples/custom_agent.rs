//! An agent of one's own, as a user of fleet writes it: a nearest-neighbour policy that learns
//! from the humans' teleoperation alone. It acts as the human did in the closest state it has
//! seen them in, and reports as its uncertainty how far that state is — so C.U.R.'s U sends
//! humans to the robots in states nobody has shown it yet, and every intervention fills a gap.
//!
//! On the navigation scene it needs the humans for about two hundred steps; after that it reaches
//! the goal at the supervisor's own pace with a tenth of their help.
//!
//! The agent is a struct with a serde config, an `impl Agent` (act, estimate, take in the
//! step's human-labelled pairs, save and restore what it learned, so that runs resume) and an
//! `impl NamedAgent` (its name, its checks, how it is built). It is registered by name beside the
//! built-in parts, and a scene selects it with `agent: Custom(name: "NearestDemo", config: (…))`
//! (`scenes/custom_agent.ron`, on the built-in navigation task). It needs no offline data: it
//! starts knowing nothing and asks for help everywhere.
//!
//! The program is a whole `fleet` with the agent added (`fleet::cli::main_with`). Try
//!
//! ```sh
//! cargo run --release --example custom_agent -- run scenes/custom_agent.ron
//! ```

use fleet_framework::prelude::*;
use fleet_framework::snapshot::{decode, encode};
use fleet_framework::{AgentCapabilities, AgentContext, ConfigError, StepView};
use serde::{Deserialize, Serialize};

/// The scene configuration: `config: (radius: 0.5)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NearestDemoConfig {
    /// The distance (in observation units) from the nearest demonstration at which the agent is
    /// wholly uncertain (uncertainty 1); closer, it falls linearly to 0.
    pub radius: f32,
}

/// The humans' pairs (s, π_H(s)) seen so far, and the action of the nearest one as the policy.
pub struct NearestDemo {
    radius: f32,
    observation_dims: usize,
    /// Observations of the pairs, one row of `observation_dims` each.
    observations: Vec<f32>,
    /// The humans' actions in them, one row of `action_dims` each.
    actions: Vec<f32>,
    action_dims: usize,
    /// Per robot: the distance to its nearest pair at the last `act`.
    distance: Vec<f32>,
}

impl NearestDemo {
    fn pairs(&self) -> usize {
        self.observations.len() / self.observation_dims.max(1)
    }

    /// The nearest pair to `observation` and its distance.
    fn nearest(&self, observation: &[f32]) -> Option<(usize, f32)> {
        let d = self.observation_dims;
        (0..self.pairs())
            .map(|k| {
                let s = &self.observations[k * d..(k + 1) * d];
                let squared: f32 = s.iter().zip(observation).map(|(a, b)| (a - b) * (a - b)).sum();
                (k, squared)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(k, squared)| (k, squared.sqrt()))
    }
}

impl Agent for NearestDemo {
    fn act(&mut self, observations: &Batch, actions: &mut Batch) {
        self.distance.resize(observations.rows(), f32::INFINITY);
        for i in 0..observations.rows() {
            let out = actions.row_mut(i);
            match self.nearest(observations.row(i)) {
                Some((k, distance)) => {
                    out.copy_from_slice(&self.actions[k * self.action_dims..(k + 1) * self.action_dims]);
                    self.distance[i] = distance;
                }
                // Nothing seen yet: stand still, and be wholly uncertain.
                None => {
                    out.fill(0.0);
                    self.distance[i] = f32::INFINITY;
                }
            }
        }
    }

    fn estimate(&mut self, _observations: &Batch, _actions: &Batch, metrics: &mut [RobotMetrics]) {
        for (m, distance) in metrics.iter_mut().zip(&self.distance) {
            m.uncertainty = (distance / self.radius).min(1.0);
        }
    }

    // The human-labelled transitions of the step join what the agent imitates.
    fn observe_step(&mut self, step: StepView<'_>) {
        let t = step.transitions;
        for (&robot, &teleop) in t.robots.iter().zip(&t.teleop) {
            if teleop {
                self.observations.extend_from_slice(step.observations.row(robot));
                self.actions.extend_from_slice(step.actions.row(robot));
            }
        }
    }

    // Everything it learned, for `fleet run --resume` (the config is rebuilt from the scene).
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(encode(&(&self.observations, &self.actions, &self.distance)))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        (self.observations, self.actions, self.distance) = decode(state)?;
        Ok(())
    }
}

impl Named<Agents> for NearestDemo {
    const NAME: &'static str = "NearestDemo";
    type Config = NearestDemoConfig;

    fn check(
        config: &NearestDemoConfig,
        _scene: &SceneContext<'_>,
    ) -> Result<NearestDemoConfig, ConfigError> {
        if !(config.radius.is_finite() && config.radius > 0.0) {
            return Err(ConfigError::new(
                "radius",
                format!("must be a positive distance, got {}", config.radius),
            ));
        }
        Ok(config.clone())
    }
}

impl NamedAgent for NearestDemo {
    fn from_config(config: &NearestDemoConfig, context: AgentContext<'_>) -> Result<Self, ConfigError> {
        let spaces = context.environment.spaces();
        Ok(NearestDemo {
            radius: config.radius,
            observation_dims: spaces.observation_dims,
            observations: Vec::new(),
            actions: Vec::new(),
            action_dims: spaces.action.dims(),
            distance: Vec::new(),
        })
    }

    // No offline pretraining, no checkpoint file, and no goal critic for Thrifty to rank by.
    fn capabilities(_config: &NearestDemoConfig) -> AgentCapabilities {
        AgentCapabilities { goal_risk: false, ..AgentCapabilities::default() }
    }
}

/// The built-in parts, and this file's agent.
pub fn registry() -> Registry {
    let mut registry = fleet::registry::builtin();
    registry.agent::<NearestDemo>();
    registry
}

fn main() -> std::process::ExitCode {
    fleet::cli::main_with(registry())
}
