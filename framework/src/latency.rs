//! Switching latency: a human who takes over a robot spends some steps getting there (or getting
//! their bearings) before acting on it.
//!
//! Every new assignment draws its latency L from the scene's [`Steps`] (stream
//! `"switch-latency"`; a fixed number draws nothing). For its first L steps the human is on the
//! robot — the steps count as human time (`human_actions`), the trace's `human_of` names them —
//! but does not act: the robot runs its own policy, or idles in a constraint state (those steps
//! count as waiting time, and nothing enters D). The allocator holds the human through the
//! latency, and t_T counts from the first step the human acts ([`Assignment::is_held`]). A
//! robot that stays ranked high keeps its human and pays nothing again; the latency is paid on
//! every new assignment, a human's first included. Without the plugin every L is 0.
//!
//! The plugin sets the distribution of the core's [`SwitchLatency`], which the allocator draws
//! from ([`humans`](crate::humans)).
//!
//! [`Assignment::is_held`]: crate::Assignment::is_held

use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;

pub use crate::humans::SwitchLatency;
use crate::rng::FleetRng;
use crate::snapshot::{StateAppExt, StateError, decode, encode};
use crate::steps::Steps;

/// Installs switching latencies drawn from `steps`. Add it after the
/// [`FleetPlugin`](crate::FleetPlugin).
#[derive(Clone, Copy, Debug)]
pub struct LatencyPlugin {
    /// Where each assignment's latency comes from.
    pub steps: Steps,
}

impl Plugin for LatencyPlugin {
    fn build(&self, app: &mut App) {
        let mut latency = app.world_mut().resource_mut::<SwitchLatency>();
        latency.steps = self.steps;
        latency.modelled = true;
        app.add_state_part("switch-latency", save, restore);
    }
}

fn save(world: &World) -> Result<Vec<u8>, StateError> {
    let l = world.resource::<SwitchLatency>();
    Ok(encode(&(l.switching_time, l.rng.clone())))
}

fn restore(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    let (switching_time, rng): (u64, FleetRng) = decode(bytes)?;
    let mut l = world.resource_mut::<SwitchLatency>();
    (l.switching_time, l.rng) = (switching_time, rng);
    Ok(())
}
