//! A scheduling strategy of one's own for the corrective plugin, as a user of fleet writes it:
//! "pull forward". It starts from the fastest serial schedule and moves each robot's start
//! earlier, a second at a time, for as long as the problem's check still accepts the schedule.
//!
//! A sampler implements `ScheduleSampler` and `NamedSampler` (its name, and how it is made from the
//! study's sampling settings), is registered in a `SamplerRegistry`, and is chosen by its name
//! (`study.sampler`). Whatever it returns, the plugin runs; the check
//! (`Problem::check`) is what keeps it safe, so a sampler only has to keep to it.
//!
//! The program is a whole `fleet` with the sampler registered (the registry keeps the samplers
//! beside the environments and agents, `Registry::extend`), so every sanding scene can name it:
//!
//! ```sh
//! cargo run --release --example custom_sampler -- schedule scenes/sanding.ron \
//!     --set 'study.sampler="pull_forward"' --out results/pull_forward
//! ```
//!
//! A program of one's own that builds the app itself inserts the `SamplerRegistry` (here
//! [`samplers`]) as a resource before adding the plugin.

use fleet_corrective::sampler::{NamedSampler, Problem, SamplerRegistry, ScheduleSampler};
use fleet_corrective::schedule::SamplingConfig;
use fleet_corrective::schedule::{Optimized, Schedule, ScheduleSource};
use fleet_framework::rng::FleetRng;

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

impl NamedSampler for PullForward {
    const NAME: &'static str = "pull_forward";

    // It draws no samples: the study's sampling settings do not concern it.
    fn from_config(_: &SamplingConfig) -> Self {
        // 4 steps per move: a second at the reduced study's 4 Hz.
        PullForward { stride: 4 }
    }
}

/// The built-in samplers and this one.
pub fn samplers() -> SamplerRegistry {
    let mut samplers = SamplerRegistry::default();
    samplers.sampler::<PullForward>();
    samplers
}

/// The stock registry with the samplers kept in it.
pub fn registry() -> fleet_framework::Registry {
    let mut registry = fleet::registry::builtin();
    registry.extend(samplers());
    registry
}

fn main() -> std::process::ExitCode {
    fleet::cli::main_with(registry())
}
