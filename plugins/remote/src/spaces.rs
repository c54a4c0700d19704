//! `task: Spaces((…))`: the task of robots of your own, which nothing simulates here — the
//! fleet knows their observation and action spaces and their horizon, and learns from what
//! they report and what their humans do. There is no offline data (the learner starts from
//! its untrained policy and D fills with the humans' interventions), no supervisor in the
//! fleet's process (a robot's own `supervise` is its human) and nothing for `fleet robots`,
//! `hosting: InProcess` or `fleet eval` to simulate: each of them says so.
//!
//! ```ron
//! environment: Remote((
//!     task: Spaces((observation_dims: 2, action: Continuous(low: [-1.0, -1.0], high: [1.0, 1.0]), horizon: 150)),
//!     keys: "robots.keys",
//! )),
//! ```

use fleet_framework::rng::FleetRng;
use fleet_framework::{
    ActionSpace, Batch, ConfigError, Environment, Moved, NamedEnvironment, SceneContext, Spaces, Supervisor,
    Transition,
};
use fleet_framework::{Environments, Named};
use serde::{Deserialize, Serialize};

/// The action space of robots of your own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ActionConfig {
    /// A box, one `[low, high]` interval per action value:
    /// `Continuous(low: [-1.0, -1.0], high: [1.0, 1.0])`.
    Continuous {
        /// Lower bounds.
        low: Vec<f32>,
        /// Upper bounds.
        high: Vec<f32>,
    },
    /// `Discrete(n: 4)`: one of `n` actions, sent as its index.
    Discrete {
        /// Number of actions.
        n: usize,
    },
}

/// `Spaces((observation_dims: …, action: …, horizon: …))`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpacesConfig {
    /// Values per observation.
    pub observation_dims: usize,
    /// The actions the robots execute.
    pub action: ActionConfig,
    /// Steps after which an episode ends (the fleet's soft reset).
    pub horizon: u32,
}

impl SpacesConfig {
    /// The spaces the config describes.
    pub fn spaces(&self) -> Spaces {
        let action = match &self.action {
            ActionConfig::Continuous { low, high } => {
                ActionSpace::Continuous { low: low.clone(), high: high.clone() }
            }
            ActionConfig::Discrete { n } => ActionSpace::Discrete { n: *n },
        };
        Spaces { observation_dims: self.observation_dims, image: None, action }
    }
}

/// The spaces of robots of your own, as the environment a `Remote` fleet takes its task from.
/// It is never stepped: the robots run elsewhere, and a scene may name it only as a `Remote`
/// environment's `task`.
pub struct SpacesOnly {
    spaces: Spaces,
    horizon: u32,
    robots: usize,
}

const ONLY_REMOTE: &str = "a Spaces task has no simulation: its robots run elsewhere";

impl Environment for SpacesOnly {
    fn spaces(&self) -> Spaces {
        self.spaces.clone()
    }
    fn robots(&self) -> usize {
        self.robots
    }
    fn horizon(&self) -> u32 {
        self.horizon
    }
    fn observe(&self, _i: usize, _observation: &mut [f32]) {
        unreachable!("invariant: {ONLY_REMOTE}, and only a Remote fleet names it")
    }
    fn constraint(&self, _i: usize) -> bool {
        unreachable!("invariant: {ONLY_REMOTE}, and only a Remote fleet names it")
    }
    fn step(&mut self, _actions: &Batch, _moving: &[bool], _rng: &mut FleetRng, _moved: &mut [Moved]) {
        unreachable!("invariant: {ONLY_REMOTE}, and only a Remote fleet names it")
    }
    fn reset(&mut self, _i: usize, _rng: &mut FleetRng) {
        unreachable!("invariant: {ONLY_REMOTE}, and only a Remote fleet names it")
    }
}

/// The humans of robots of your own act on the robots' side ([`fleet_robot::Body::supervise`]).
struct OnTheRobots;

impl Supervisor<SpacesOnly> for OnTheRobots {
    fn act(&mut self, _env: &SpacesOnly, _i: usize, _rng: &mut FleetRng, _action: &mut [f32]) {
        unreachable!("invariant: {ONLY_REMOTE}, and its humans act on the robots' side")
    }
}

impl Named<Environments> for SpacesOnly {
    const NAME: &'static str = "Spaces";
    type Config = SpacesConfig;

    fn check(config: &SpacesConfig, scene: &SceneContext<'_>) -> Result<SpacesConfig, ConfigError> {
        if scene.environment.name() != "Remote" {
            return Err(ConfigError::new(
                "",
                format!(
                    "{ONLY_REMOTE}: name it as the task of robots that join over the network, \
                     environment: Remote((task: Spaces((…)), keys: \"robots.keys\"))"
                ),
            ));
        }
        if config.observation_dims == 0 {
            return Err(ConfigError::new("observation_dims", "must be at least 1"));
        }
        if config.horizon == 0 {
            return Err(ConfigError::new("horizon", "must be at least 1"));
        }
        match &config.action {
            ActionConfig::Continuous { low, high } => {
                if low.is_empty() || low.len() != high.len() {
                    return Err(ConfigError::new(
                        "action",
                        format!(
                            "{} lower and {} upper bounds: one of each per action value",
                            low.len(),
                            high.len()
                        ),
                    ));
                }
                if let Some(k) =
                    (0..low.len()).find(|&k| !(low[k].is_finite() && high[k].is_finite() && low[k] < high[k]))
                {
                    return Err(ConfigError::new(
                        "action",
                        format!(
                            "value {k}: [{}, {}] is not an interval of finite bounds, low < high",
                            low[k], high[k]
                        ),
                    ));
                }
            }
            ActionConfig::Discrete { n } if *n < 2 => {
                return Err(ConfigError::new("action.n", "at least 2 actions"));
            }
            ActionConfig::Discrete { .. } => {}
        }
        Ok(config.clone())
    }
}

impl NamedEnvironment for SpacesOnly {
    fn from_config(config: &SpacesConfig, robots: usize, _rng: &mut FleetRng) -> Self {
        Self { spaces: config.spaces(), horizon: config.horizon, robots }
    }

    fn supervisor(_config: &SpacesConfig, _env: &Self) -> Box<dyn Supervisor<Self>> {
        Box::new(OnTheRobots)
    }

    /// None: nothing here can demonstrate the task.
    fn demonstrations(_: &SpacesConfig, _: &Self, _: usize, _: &mut FleetRng) -> Vec<Transition> {
        Vec::new()
    }

    /// None: nothing here can run into the robots' constraints.
    fn constraint_data(_: &SpacesConfig, _: &Self, _: usize, _: &mut FleetRng) -> Vec<Transition> {
        Vec::new()
    }
}
