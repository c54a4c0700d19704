//! An environment and an agent of one's own, as a user of fleet writes them: robots drifting in
//! the wind on a square platform, to be steered onto a landing pad before they blow off the edge.
//!
//! The environment is a struct with a serde config (its `wind` an enum), a supervisor and an
//! `impl NamedEnvironment`; the agent a proportional controller with an `impl NamedAgent`. Both
//! are registered by name, beside the built-in ones, and a scene selects them with
//! `environment: Custom(name: "Drift", config: (…))` and `agent: Custom(name: "Proportional", …)`
//! (`scenes/custom_environment.ron`). Offline data for a learner comes from the framework's
//! default supervisor rollout: nothing to write for it.
//!
//! The program is a whole `fleet` with these two added (`fleet::cli::main_with`): every
//! subcommand works on scenes that name them, and a sweep over such a scene runs its cells with
//! this program. Try
//!
//! ```sh
//! cargo run --release --example custom_environment -- run scenes/custom_environment.ron
//! cargo run --release --example custom_environment -- eval scenes/custom_environment.ron --policy supervisor
//! ```

use fleet_framework::prelude::*;
use fleet_framework::{AgentContext, ConfigError, ExpertFn};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The wind that pushes every robot each step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Wind {
    /// No wind.
    Calm,
    /// The same push every step, in metres per step.
    Steady {
        /// Push along x.
        x: f32,
        /// Push along y.
        y: f32,
    },
    /// A fresh random push each step, uniform in [−strength, strength] on each axis.
    Gusty {
        /// The largest push, in metres per step.
        strength: f32,
    },
}

/// The scene configuration: `config: (wind: Gusty(strength: 0.02), pad: 0.1)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriftConfig {
    /// The wind.
    pub wind: Wind,
    /// Radius of the landing pad at the platform's centre, in metres (the platform is 2 m wide).
    #[serde(default = "default_pad")]
    pub pad: f32,
    /// Steps after which an episode ends.
    #[serde(default = "default_horizon")]
    pub horizon: u32,
}

fn default_pad() -> f32 {
    0.1
}

fn default_horizon() -> u32 {
    100
}

/// The largest move a robot makes per step, in metres along each axis.
pub const MAX_SPEED: f32 = 0.1;

/// N robots on a 2 × 2 m platform centred at the origin: each starts somewhere on it and must
/// reach the pad; one that leaves the platform has blown off (the constraint) and waits for a
/// hard reset.
pub struct Drift {
    config: DriftConfig,
    positions: Vec<[f32; 2]>,
}

impl Drift {
    fn start(rng: &mut FleetRng) -> [f32; 2] {
        [rng.random_range(-0.9..=0.9), rng.random_range(-0.9..=0.9)]
    }

    fn wind(&self, rng: &mut FleetRng) -> [f32; 2] {
        match self.config.wind {
            Wind::Calm => [0.0, 0.0],
            Wind::Steady { x, y } => [x, y],
            Wind::Gusty { strength } => {
                [rng.random_range(-strength..=strength), rng.random_range(-strength..=strength)]
            }
        }
    }
}

impl Environment for Drift {
    fn spaces(&self) -> Spaces {
        Spaces::continuous(2, vec![-MAX_SPEED; 2], vec![MAX_SPEED; 2])
    }

    fn robots(&self) -> usize {
        self.positions.len()
    }

    fn horizon(&self) -> u32 {
        self.config.horizon
    }

    fn observe(&self, i: usize, observation: &mut [f32]) {
        observation.copy_from_slice(&self.positions[i]);
    }

    fn constraint(&self, i: usize) -> bool {
        self.positions[i].iter().any(|c| c.abs() > 1.0)
    }

    fn step(&mut self, actions: &Batch, moving: &[bool], rng: &mut FleetRng, moved: &mut [Moved]) {
        for i in 0..self.positions.len() {
            if !moving[i] {
                continue;
            }
            let wind = self.wind(rng);
            let p = &mut self.positions[i];
            for k in 0..2 {
                p[k] += actions.row(i)[k] + wind[k];
            }
            moved[i] = Moved::sparse(p[0].hypot(p[1]) <= self.config.pad);
        }
    }

    fn reset(&mut self, i: usize, rng: &mut FleetRng) {
        self.positions[i] = Drift::start(rng);
    }

    // What changes as the fleet runs, for `fleet run --resume` (the config is rebuilt from the
    // scene; the random stream is saved by the framework).
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(fleet_framework::snapshot::encode(&self.positions))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        self.positions = fleet_framework::snapshot::decode(state)?;
        Ok(())
    }
}

/// The supervisor's action from a robot's position: straight for the pad at full speed.
fn straight_home(position: &[f32], action: &mut [f32]) {
    for k in 0..2 {
        action[k] = (-position[k]).clamp(-MAX_SPEED, MAX_SPEED);
    }
}

impl Named<Environments> for Drift {
    const NAME: &'static str = "Drift";
    type Config = DriftConfig;

    fn check(config: &DriftConfig, _scene: &SceneContext<'_>) -> Result<DriftConfig, ConfigError> {
        if !(config.pad > 0.0 && config.pad < 1.0) {
            return Err(ConfigError::new("pad", format!("must be in (0, 1) m, got {}", config.pad)));
        }
        if config.horizon == 0 {
            return Err(ConfigError::new("horizon", "must be at least 1"));
        }
        if let Wind::Gusty { strength } = config.wind
            && !(0.0..MAX_SPEED).contains(&strength)
        {
            return Err(ConfigError::new(
                "wind.strength",
                format!("must be in [0, {MAX_SPEED}) m per step, or no robot can beat the wind"),
            ));
        }
        Ok(config.clone())
    }
}

impl NamedEnvironment for Drift {
    fn from_config(config: &DriftConfig, robots: usize, rng: &mut FleetRng) -> Self {
        let positions = (0..robots).map(|_| Drift::start(rng)).collect();
        Drift { config: config.clone(), positions }
    }

    // It keeps nothing between calls: a function is enough (and resumable as it is).
    fn supervisor(_config: &DriftConfig, _env: &Self) -> Box<dyn Supervisor<Self>> {
        supervisor_fn(|env: &Drift, i, _rng, action| straight_home(&env.positions[i], action))
    }

    // The same action from an observation (the position), for the `Expert` agent.
    fn expert(_config: &DriftConfig) -> Option<ExpertFn> {
        Some(Box::new(straight_home))
    }
}

/// The agent's scene configuration: `config: (gain: 0.5)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProportionalConfig {
    /// Speed per metre of distance to the pad.
    pub gain: f32,
}

/// A proportional controller towards the origin that reports as its risk how close a robot is to
/// the platform's edge — so C.U.R.'s R ranks the robots about to blow off first.
pub struct Proportional {
    gain: f32,
}

impl Agent for Proportional {
    fn act(&mut self, observations: &Batch, actions: &mut Batch) {
        for i in 0..observations.rows() {
            let (o, a) = (observations.row(i), actions.row_mut(i));
            for k in 0..2 {
                a[k] = (-self.gain * o[k]).clamp(-MAX_SPEED, MAX_SPEED);
            }
        }
    }

    fn estimate(&mut self, observations: &Batch, _actions: &Batch, metrics: &mut [RobotMetrics]) {
        for (i, m) in metrics.iter_mut().enumerate() {
            let edge = observations.row(i).iter().fold(0.0f32, |d, c| d.max(c.abs()));
            m.risk = (edge - 0.5).clamp(0.0, 0.5) * 2.0;
        }
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // a fixed gain: nothing changes
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

impl Named<Agents> for Proportional {
    const NAME: &'static str = "Proportional";
    type Config = ProportionalConfig;

    fn check(
        config: &ProportionalConfig,
        _scene: &SceneContext<'_>,
    ) -> Result<ProportionalConfig, ConfigError> {
        if !(config.gain.is_finite() && config.gain > 0.0) {
            return Err(ConfigError::new("gain", format!("must be positive, got {}", config.gain)));
        }
        Ok(config.clone())
    }
}

impl NamedAgent for Proportional {
    fn from_config(config: &ProportionalConfig, context: AgentContext<'_>) -> Result<Self, ConfigError> {
        if context.environment.spaces().observation_dims != 2 {
            return Err(ConfigError::new(
                "",
                "Proportional steers robots with 2-d positions as observations",
            ));
        }
        Ok(Proportional { gain: config.gain })
    }
}

/// The built-in environments and agents, and this file's.
pub fn registry() -> Registry {
    let mut registry = fleet::registry::builtin();
    registry.environment::<Drift>().agent::<Proportional>();
    registry
}

fn main() -> std::process::ExitCode {
    fleet::cli::main_with(registry())
}
