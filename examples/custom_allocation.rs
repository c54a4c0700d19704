//! A priority function of one's own, as a user of fleet writes it: "longest waiting first".
//!
//! Robots in a constraint state, or at risk above a threshold, are ranked by how long they have
//! gone without a human. The plugin is a struct with a serde config, registered by name beside
//! the built-in parts, and a scene selects it with
//! `allocation: Custom(name: "longest_waiting", config: (…))`; the config is read from the
//! scene's text into its type, so a typo in it is an error with the scene's line and column.
//!
//! The program is a whole `fleet` with the plugin registered (`fleet::cli::main_with`):
//! `cargo run --release --example custom_allocation -- run scenes/navigation_custom.ron`.

use fleet_framework::prelude::*;
use fleet_framework::{ConfigError, Reasons, snapshot};
use serde::{Deserialize, Serialize};

/// The scene configuration of the plugin: `config: (risk_threshold: 0.3)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LongestWaitingConfig {
    /// Robots at or above this risk ask for help even when not stuck.
    pub risk_threshold: f32,
}

/// Longest waiting first, among violators and risky robots.
pub struct LongestWaiting {
    config: LongestWaitingConfig,
    last_helped: Vec<u64>,
    builder: RankBuilder,
}

impl Named<Priorities> for LongestWaiting {
    const NAME: &'static str = "longest_waiting";
    type Config = LongestWaitingConfig;
}

impl NamedPriority for LongestWaiting {
    fn from_config(config: &Self::Config, fleet: &FleetConfig) -> Result<Self, ConfigError> {
        if !(0.0..=1.0).contains(&config.risk_threshold) {
            return Err(ConfigError::new(
                "risk_threshold",
                format!("must be in [0, 1], got {}", config.risk_threshold),
            ));
        }
        Ok(Self {
            config: config.clone(),
            last_helped: vec![0; fleet.robots],
            builder: RankBuilder::default(),
        })
    }
}

impl PriorityFunction for LongestWaiting {
    fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>) {
        self.builder.clear();
        for (i, m) in context.metrics.iter().enumerate() {
            if context.human_of[i].is_some() {
                self.last_helped[i] = context.t;
            }
            if m.constraint || m.risk >= self.config.risk_threshold {
                let waited = (context.t - self.last_helped[i]) as f64;
                // +1 so that a robot helped a moment ago still has positive priority.
                self.builder.push(i, [waited + 1.0, 0.0, 0.0], rng);
            }
        }
        self.builder.finish(ranking);
    }

    /// What it carries from step to step, for a run's saved state: when each robot was last
    /// helped (the builder is scratch). With it, runs resume exactly.
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(snapshot::encode(&self.last_helped))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        let last_helped: Vec<u64> = snapshot::decode(state)?;
        if last_helped.len() != self.last_helped.len() {
            return Err(StateError::Mismatch(format!(
                "{} robots saved, {} here",
                last_helped.len(),
                self.last_helped.len()
            )));
        }
        self.last_helped = last_helped;
        Ok(())
    }

    /// Why a robot is ranked, for the people watching (`fleet serve`): stuck, or at risk.
    fn reasons(&self, context: &PriorityContext<'_>, i: usize) -> Reasons {
        let m = &context.metrics[i];
        Reasons { constraint: m.constraint, risk: m.risk >= self.config.risk_threshold, ..Reasons::default() }
    }
}

/// The built-in parts and this priority function.
pub fn registry() -> Registry {
    let mut registry = fleet::registry::builtin();
    registry.priority::<LongestWaiting>();
    registry
}

fn main() -> std::process::ExitCode {
    fleet::cli::main_with(registry())
}
