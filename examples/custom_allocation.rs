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

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use fleet::run::{Progress, RunOptions};
use fleet_framework::ConfigError;
use fleet_framework::prelude::*;
use serde::{Deserialize, Serialize};

/// The scene configuration of the plugin: `config: (risk_threshold: 0.3)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LongestWaitingConfig {
    /// Robots at or above this risk ask for help even when not stuck.
    pub risk_threshold: f32,
}

/// How many times any `LongestWaiting` ranked the fleet (so a test can see it is the one used).
pub static CALLS: AtomicU64 = AtomicU64::new(0);

/// Longest waiting first, among violators and risky robots.
pub struct LongestWaiting {
    config: LongestWaitingConfig,
    last_helped: Vec<u64>,
    builder: RankBuilder,
}

impl NamedPriority for LongestWaiting {
    const NAME: &'static str = "longest_waiting";
    type Config = LongestWaitingConfig;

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
        CALLS.fetch_add(1, Ordering::Relaxed);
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
}

/// The built-in parts and this priority function.
pub fn registry() -> Registry {
    let mut registry = fleet::registry::builtin();
    registry.priority::<LongestWaiting>();
    registry
}

/// Runs the navigation scene with this plugin and `overrides`, writing into `out`.
pub fn run_example(overrides: &[String], out: &Path) -> anyhow::Result<fleet::run::RunSummary> {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation_custom.ron");
    let resolved = registry().scope(|| fleet::scene::load(&scene, overrides))?;
    // The example's own output directory: a second run replaces the first.
    let options = RunOptions {
        out: Some(out.to_owned()),
        trace: true,
        progress: Progress::Auto,
        force: true,
        ..RunOptions::default()
    };
    Ok(fleet::run::run(&resolved, &options)?)
}

#[allow(dead_code)] // a test includes this file for its plugin and calls `run_example`
fn main() -> std::process::ExitCode {
    fleet::cli::main_with(registry())
}
