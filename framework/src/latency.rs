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
//! [`Assignment::is_held`]: crate::Assignment::is_held

use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;

use crate::allocation::Assignment;
use crate::rng::{self, FleetRng, FleetSeed};
use crate::snapshot::{StateAppExt, StateError, decode, encode};
use crate::steps::Steps;

/// Each robot's current switching latency, and the distribution it is drawn from.
#[derive(Resource, Clone, Debug)]
pub struct SwitchLatency {
    /// Per robot: the latency of the current assignment (0 without a human).
    pub latency: Vec<u32>,
    /// Per robot: its human is still taking over this step.
    pub switching: Vec<bool>,
    /// Human-steps spent taking over robots so far.
    pub switching_time: u64,
    steps: Steps,
    rng: FleetRng,
}

impl SwitchLatency {
    /// The assignments that stay this step (their human still on the robot in `human_of`, once
    /// the allocator released the others) keep their latency; the others end.
    pub fn begin_step(&mut self, assignments: &[Assignment], human_of: &[Option<usize>]) {
        self.latency.fill(0);
        self.switching.fill(false);
        for a in assignments {
            if human_of[a.robot] == Some(a.human) {
                self.latency[a.robot] = a.latency;
                self.switching[a.robot] = a.elapsed < a.latency;
            }
        }
    }

    /// Draws the latency of a new assignment to robot `r`.
    pub fn draw(&mut self, r: usize) -> u32 {
        let l = self.steps.draw(&mut self.rng);
        self.latency[r] = l;
        self.switching[r] = l > 0;
        l
    }

    /// Counts this step's switching into [`switching_time`](Self::switching_time).
    pub fn count(&mut self) {
        self.switching_time += self.switching.iter().filter(|s| **s).count() as u64;
    }
}

/// Installs switching latencies drawn from `steps`. Add it after the
/// [`FleetPlugin`](crate::FleetPlugin).
#[derive(Clone, Copy, Debug)]
pub struct LatencyPlugin {
    /// Where each assignment's latency comes from.
    pub steps: Steps,
}

impl Plugin for LatencyPlugin {
    fn build(&self, app: &mut App) {
        let robots = app.world().resource::<crate::FleetConfig>().robots;
        let seed = app.world().resource::<FleetSeed>().0;
        app.insert_resource(SwitchLatency {
            latency: vec![0; robots],
            switching: vec![false; robots],
            switching_time: 0,
            steps: self.steps,
            rng: rng::stream(seed, "switch-latency"),
        })
        .add_state_part("switch-latency", save, restore);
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
