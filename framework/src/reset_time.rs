//! Hard resets of varying length: t_R drawn afresh for every reset from a distribution, instead
//! of the fleet's fixed `hard_reset`.
//!
//! A reset's length is drawn, from the fleet's seeded stream `"reset-time"` and the distribution
//! ([`Steps`]) of the human who performs it, when its first step is performed ([`perform_interventions`](crate::perform_interventions)); the robot is then held
//! for that many reset steps (and t_T, if the reset follows a teleoperation), as for a fixed
//! t_R. Without the plugin every reset lasts `hard_reset` steps.
//!
//! The plugin sets the per-human distributions of the core's [`ResetTimes`], which the core
//! draws from ([`humans`](crate::humans)).

use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;

pub use crate::humans::ResetTimes;
use crate::rng::FleetRng;
use crate::snapshot::{StateAppExt, StateError, decode, encode};
use crate::steps::Steps;

/// Installs reset lengths drawn per reset from each human's distribution. Add it after the
/// [`FleetPlugin`](crate::FleetPlugin).
#[derive(Clone, Debug)]
pub struct ResetTimePlugin {
    /// Where each reset's length comes from, by the index of the human who performs it (one per
    /// human).
    pub by_human: Vec<Steps>,
}

impl ResetTimePlugin {
    /// Every human's resets drawn from `steps`.
    pub fn same_for_all(steps: Steps, humans: usize) -> Self {
        Self { by_human: vec![steps; humans] }
    }
}

impl Plugin for ResetTimePlugin {
    fn build(&self, app: &mut App) {
        let humans = app.world().resource::<crate::FleetConfig>().humans;
        assert_eq!(self.by_human.len(), humans, "invariant: one reset time per human");
        let mut times = app.world_mut().resource_mut::<ResetTimes>();
        times.by_human.clone_from(&self.by_human);
        times.modelled = true;
        app.add_state_part("reset-time", save_reset_times, restore_reset_times);
    }
}

fn save_reset_times(world: &World) -> Result<Vec<u8>, StateError> {
    let r = world.resource::<ResetTimes>();
    Ok(encode(&(r.length.clone(), r.rng.clone())))
}

fn restore_reset_times(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    let (length, rng): (Vec<u32>, FleetRng) = decode(bytes)?;
    let mut r = world.resource_mut::<ResetTimes>();
    if length.len() != r.length.len() {
        return Err(StateError::Mismatch(format!(
            "the state has {} robots, the run {}",
            length.len(),
            r.length.len()
        )));
    }
    (r.length, r.rng) = (length, rng);
    Ok(())
}
