//! A scheduling strategy of one's own for the corrective plugin, as a user of fleet writes it:
//! "pull forward". It starts from the fastest serial schedule and moves each robot's start
//! earlier, a second at a time, for as long as the problem's check still accepts the schedule.
//!
//! A sampler is a part of the same shape as an environment or an agent: `Named` (its name, its
//! typed config and the check of it), `NamedSampler` (how it is made) and `ScheduleSampler` (what
//! it does). It is registered in the framework's registry beside them
//! (`SamplerRegistration::sampler`) and chosen by a scene: `study.sampler: "pull_forward"` (its
//! config's defaults) or `Custom(name: "pull_forward", config: (stride: 8))`. Whatever it
//! returns, the plugin runs; the check (`Problem::check`) is what keeps it safe, so a sampler
//! only has to keep to it.
//!
//! The program is a whole `fleet` with the sampler registered, so every sanding scene can name
//! it:
//!
//! ```sh
//! cargo run --release --example custom_sampler -- schedule scenes/sanding.ron \
//!     --set 'study.sampler="pull_forward"' --out results/pull_forward
//! ```

use fleet_corrective::sampler::{NamedSampler, Problem, SamplerRegistration, Samplers, ScheduleSampler};
use fleet_corrective::schedule::SamplingConfig;
use fleet_corrective::schedule::{Optimized, Schedule, ScheduleSource};
use fleet_framework::rng::FleetRng;
use fleet_framework::{ConfigError, Named};
use serde::{Deserialize, Serialize};

/// Pull forward: the serial schedule, each start moved earlier while the check accepts it.
pub struct PullForward {
    /// Steps (Δt_s) per move.
    pub stride: usize,
}

impl ScheduleSampler for PullForward {
    fn choose(&mut self, problem: &Problem<'_>, incumbent: Option<&Schedule>, _: &mut FleetRng) -> Optimized {
        let mut schedule = problem.serial();
        for robot in 1..schedule.offsets.len() {
            while schedule.offsets[robot] >= (self.stride as f64) {
                let mut earlier = schedule.clone();
                earlier.offsets[robot] -= self.stride as f64;
                // Robots keep their order: a start never passes the previous robot's.
                if earlier.offsets[robot] < earlier.offsets[robot - 1] || problem.check(&earlier).is_none() {
                    break;
                }
                schedule = earlier;
            }
        }
        // Keep the schedule in force if it is still feasible and no longer.
        if let Some(previous) = incumbent
            && previous.total_time() <= schedule.total_time()
            && problem.check(previous).is_some()
        {
            return Optimized {
                schedule: previous.clone(),
                source: ScheduleSource::Previous,
                feasible_samples: 0,
            };
        }
        Optimized { schedule, source: ScheduleSource::Sampled, feasible_samples: 1 }
    }
}

/// Its scene configuration: `config: (stride: 4)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PullForwardConfig {
    /// Steps (Δt_s) per move.
    pub stride: usize,
}

impl Default for PullForwardConfig {
    /// 4 steps per move: a second at the reduced study's 4 Hz.
    fn default() -> Self {
        Self { stride: 4 }
    }
}

impl Named<Samplers> for PullForward {
    const NAME: &'static str = "pull_forward";
    type Config = PullForwardConfig;

    // It draws no samples, so the study's sampling settings do not concern it; its own stride must
    // move a start.
    fn check(
        config: &PullForwardConfig,
        _sampling: &SamplingConfig,
    ) -> Result<PullForwardConfig, ConfigError> {
        if config.stride == 0 {
            return Err(ConfigError::new("stride", "must be at least 1 step"));
        }
        Ok(config.clone())
    }
}

impl NamedSampler for PullForward {
    fn from_config(config: &PullForwardConfig, _: &SamplingConfig) -> Self {
        PullForward { stride: config.stride }
    }
}

/// The stock registry with this sampler beside the built-in ones.
pub fn registry() -> fleet_framework::Registry {
    let mut registry = fleet::registry::builtin();
    registry.sampler::<PullForward>();
    registry
}

fn main() -> std::process::ExitCode {
    fleet::cli::main_with(registry())
}
