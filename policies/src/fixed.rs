//! A fixed agent for tests and demonstrations: it imitates the supervisor up to configurable
//! noise and reports given estimates, so the fleet loop can be checked without learning.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use fleet_framework::prelude::*;
use fleet_framework::{NonNegative, Probability};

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

/// A function from one observation to the supervisor's action for it.
pub type ExpertFn = Box<dyn Fn(&[f32], &mut [f32]) + Send + Sync>;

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
    pub fn new(
        expert: ExpertFn,
        space: ActionSpace,
        config: ExpertAgentConfig,
        rng: FleetRng,
    ) -> Self {
        Self {
            expert,
            space,
            config,
            rng,
        }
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
}
