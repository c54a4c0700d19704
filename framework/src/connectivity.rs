//! Robots that lose contact with the supervisors for stretches of time: a two-state Markov model
//! of outages per robot.
//!
//! Each step, before anything else (Observe), every reachable robot loses contact with
//! probability `outage` and every unreachable one regains it with probability `recovery`, from
//! the fleet's seeded stream `"connectivity"`; in the long run a robot is unreachable
//! `outage / (outage + recovery)` of the time, for stretches of `1 / recovery` steps on average.
//! An unreachable robot cannot be assigned a human, and a teleoperation or hard reset under way
//! is cut off (the allocator releases it: [`Allocator::plan`](crate::Allocator::plan)); the
//! robot runs its own policy meanwhile, or idles if it is in a constraint state. A hard reset cut
//! short keeps its progress: the next human to reach the robot finishes its t_R steps. Priority
//! functions see who is reachable ([`PriorityContext::reachable`](crate::PriorityContext)).
//! Without the plugin every robot is always reachable.

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;
use rand::Rng;

use crate::config::Probability;
use crate::humans::Reachability;
use crate::rng::{self, FleetRng, FleetSeed};
use crate::sets::FleetSystems;
use crate::snapshot::{StateAppExt, StateError, decode, encode};

/// The outage model; who is reachable this step is the core's [`Reachability`], which it writes.
#[derive(Resource, Clone, Debug)]
pub struct Connectivity {
    /// Robot-steps spent unreachable so far.
    pub unreachable_time: u64,
    outage: f64,
    recovery: f64,
    rng: FleetRng,
}

/// Installs the outage model: per step, a reachable robot loses contact with probability
/// `outage`, an unreachable one regains it with probability `recovery`. Add it after the
/// [`FleetPlugin`](crate::FleetPlugin).
#[derive(Clone, Copy, Debug)]
pub struct ConnectivityPlugin {
    /// Chance per step that a reachable robot loses contact.
    pub outage: Probability,
    /// Chance per step that an unreachable robot regains it.
    pub recovery: Probability,
}

impl Plugin for ConnectivityPlugin {
    fn build(&self, app: &mut App) {
        let robots = app.world().resource::<crate::FleetConfig>().robots;
        let seed = app.world().resource::<FleetSeed>().0;
        app.insert_resource(Reachability { reachable: vec![true; robots], modelled: true })
            .insert_resource(Connectivity {
                unreachable_time: 0,
                outage: self.outage.get(),
                recovery: self.recovery.get(),
                rng: rng::stream(seed, "connectivity"),
            })
            .add_systems(Update, update_connectivity.in_set(FleetSystems::Observe))
            .add_state_part("connectivity", save_connectivity, restore_connectivity);
    }
}

/// Observe: each robot's contact this step, by the Markov model.
pub fn update_connectivity(mut connectivity: ResMut<Connectivity>, mut reachability: ResMut<Reachability>) {
    let Connectivity { unreachable_time, outage, recovery, rng } = &mut *connectivity;
    for r in reachability.reachable.iter_mut() {
        let p = if *r { *outage } else { *recovery };
        if p > 0.0 && rng.random::<f64>() < p {
            *r = !*r;
        }
        *unreachable_time += u64::from(!*r);
    }
}

type ConnectivityState = (Vec<bool>, u64, FleetRng);

fn save_connectivity(world: &World) -> Result<Vec<u8>, StateError> {
    let c = world.resource::<Connectivity>();
    let reachable = &world.resource::<Reachability>().reachable;
    Ok(encode(&(reachable.clone(), c.unreachable_time, c.rng.clone())))
}

fn restore_connectivity(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    let (reachable, unreachable_time, rng): ConnectivityState = decode(bytes)?;
    let robots = world.resource::<Reachability>().reachable.len();
    if reachable.len() != robots {
        return Err(StateError::Mismatch(format!(
            "the state has {} robots, the run {robots}",
            reachable.len()
        )));
    }
    world.resource_mut::<Reachability>().reachable = reachable;
    let mut c = world.resource_mut::<Connectivity>();
    (c.unreachable_time, c.rng) = (unreachable_time, rng);
    Ok(())
}
