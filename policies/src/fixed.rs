//! A fixed agent for tests and demonstrations: it imitates the supervisor up to configurable
//! noise and reports given estimates, so the fleet loop can be checked without learning.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use fleet_framework::prelude::*;
use fleet_framework::{AgentCapabilities, AgentContext, ConfigError, NonNegative, Probability, rng};

/// Scene configuration of [`ExpertAgent`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpertAgentConfig {
    /// Standard deviation of the Gaussian noise added to each action dimension.
    pub noise: NonNegative,
    /// The uncertainty it reports for every robot.
    #[serde(default = "zero")]
    pub uncertainty: NonNegative,
    /// The risk it reports for every robot.
    #[serde(default = "zero_probability")]
    pub risk: Probability,
}

fn zero() -> NonNegative {
    NonNegative::try_from(0.0).expect("0 is non-negative")
}

fn zero_probability() -> Probability {
    Probability::try_from(0.0).expect("0 is a probability")
}

pub use fleet_framework::ExpertFn;

/// An agent that acts like the supervisor (from the observation), plus Gaussian noise, clipped
/// to the action space. It does not learn.
pub struct ExpertAgent {
    expert: ExpertFn,
    space: ActionSpace,
    config: ExpertAgentConfig,
    rng: FleetRng,
}

impl ExpertAgent {
    /// An agent following `expert` in `space`, drawing its noise from `rng`.
    pub fn new(expert: ExpertFn, space: ActionSpace, config: ExpertAgentConfig, rng: FleetRng) -> Self {
        Self { expert, space, config, rng }
    }
}

impl Agent for ExpertAgent {
    fn act(&mut self, observations: &Batch, actions: &mut Batch) {
        let noise = self.config.noise.get();
        for i in 0..observations.rows() {
            let out = actions.row_mut(i);
            (self.expert)(observations.row(i), out);
            if noise > 0.0 {
                for a in out.iter_mut() {
                    let xi: f64 = self.rng.sample(StandardNormal);
                    *a += (noise * xi) as f32;
                }
            }
            self.space.clip(out);
        }
    }

    fn estimate(&mut self, _observations: &Batch, _actions: &Batch, metrics: &mut [RobotMetrics]) {
        for m in metrics {
            m.uncertainty = self.config.uncertainty.get() as f32;
            m.risk = self.config.risk.get() as f32;
        }
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(fleet_framework::snapshot::encode(&self.rng))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        self.rng = fleet_framework::snapshot::decode(state)?;
        Ok(())
    }
}

impl Named<Agents> for ExpertAgent {
    const NAME: &'static str = "Expert";
    type Config = ExpertAgentConfig;

    fn check(config: &ExpertAgentConfig, scene: &SceneContext<'_>) -> Result<ExpertAgentConfig, ConfigError> {
        let environment = scene.environment;
        match environment.expert() {
            Some(_) => Ok(config.clone()),
            None => Err(ConfigError::new(
                "",
                format!(
                    "the Expert agent acts from the supervisor's action for an observation, which `{}` does not \
                     give here (e.g. image observations): use a Learned agent",
                    environment.name()
                ),
            )),
        }
    }
}

impl NamedAgent for ExpertAgent {
    /// Nothing to pretrain, no goal risk, no weights.
    fn capabilities(_config: &ExpertAgentConfig) -> AgentCapabilities {
        AgentCapabilities { pretrains: false, goal_risk: false, checkpoint_file: None }
    }

    fn from_config(config: &ExpertAgentConfig, context: AgentContext<'_>) -> Result<Self, ConfigError> {
        let expert = context.expert.ok_or_else(|| {
            ConfigError::new("", "the environment gives no supervisor action for an observation")
        })?;
        let space = context.environment.spaces().action;
        Ok(ExpertAgent::new(expert, space, config.clone(), rng::stream(context.seed, "agent")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    fn agent(noise: f64) -> ExpertAgent {
        let expert: ExpertFn = Box::new(|obs, out| {
            out[0] = obs[0] * 0.5;
            out[1] = -obs[1];
        });
        let space = ActionSpace::Continuous { low: vec![-1.0, -1.0], high: vec![1.0, 1.0] };
        let config = ExpertAgentConfig {
            noise: NonNegative::try_from(noise).expect("valid"),
            uncertainty: NonNegative::try_from(0.3).expect("valid"),
            risk: Probability::try_from(0.7).expect("valid"),
        };
        ExpertAgent::new(expert, space, config, rng::stream(1, "agent"))
    }

    fn observations() -> Batch {
        let mut obs = Batch::zeros(3, 2);
        obs.as_mut_slice().copy_from_slice(&[1.0, 0.5, -0.4, 4.0, 0.2, -0.1]);
        obs
    }

    #[test]
    fn without_noise_it_is_the_expert_clipped_to_the_space() {
        let mut actions = Batch::zeros(3, 2);
        agent(0.0).act(&observations(), &mut actions);
        assert_eq!(actions.as_slice(), &[0.5, -0.5, -0.2, -1.0, 0.1, 0.1]);
    }

    #[test]
    fn noise_perturbs_within_bounds_and_estimates_are_the_configured_ones() {
        let mut a = agent(0.3);
        let mut actions = Batch::zeros(3, 2);
        a.act(&observations(), &mut actions);
        assert_ne!(actions.as_slice(), &[0.5, -0.5, -0.2, -1.0, 0.1, 0.1]);
        assert!(actions.as_slice().iter().all(|v| (-1.0..=1.0).contains(v)));
        let mut metrics = vec![RobotMetrics::default(); 3];
        a.estimate(&observations(), &actions, &mut metrics);
        assert!(metrics.iter().all(|m| (m.uncertainty, m.risk) == (0.3, 0.7)));
    }
}
