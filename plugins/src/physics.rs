//! The rapier worlds shared by the physical environments: the whole fleet in one world, or,
//! where the robots step the same in any split, in a few worlds of at most
//! [`ROBOTS_PER_WORLD`] robots; each robot on its own island far from the others, stepped with a
//! fixed dt.
//!
//! Robots never touch each other: island `i` sits at [`FleetWorld::origin`]`(i)`, on a square
//! grid in the x–z plane (y is up) with [`FleetWorld::spacing`] metres between neighbours,
//! whichever world holds it. One `step` advances every world, the worlds side by side on
//! rayon's threads: how robots are split depends on the fleet's size alone, so a run steps the
//! same arithmetic on one thread or many. Robots that must not move this fleet step are held
//! with [`FleetWorld::hold`] and [`FleetWorld::release`], which restore their bodies' poses and
//! velocities exactly.

use rapier3d::prelude::*;
use rayon::prelude::*;

/// The most robots one rapier world holds where an environment splits its fleet. A world's
/// fixed cost per substep is about that of two or three block-pushing robots (`cargo bench --bench
/// physics`), so worlds of up to 64 robots spend little on it, and a fleet of 100 is two worlds
/// that two cores step side by side.
pub const ROBOTS_PER_WORLD: usize = 64;

/// A body's kinematic state, as saved by [`FleetWorld::hold`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// Pose.
    pub pose: Pose,
    /// Linear velocity.
    pub linvel: Vector,
    /// Angular velocity.
    pub angvel: AngVector,
}

/// The rapier worlds holding every robot of the fleet.
pub struct FleetWorld {
    worlds: Vec<PhysicsWorld>,
    /// Robots per world (the last may hold fewer).
    chunk: usize,
    spacing: f32,
    columns: usize,
    held: Vec<(usize, RigidBodyHandle, BodyState)>,
}

impl FleetWorld {
    /// The state of the worlds and of their robots (`robots`: what each environment keeps
    /// beside the world, one entry per robot) for a run's snapshot: every body, collider and
    /// joint, the contacts with their warm-start impulses, the islands and the broad phase, so
    /// that the restored worlds step exactly as these would. Taken between steps (nothing held).
    pub fn save_state<T: serde::Serialize>(&self, robots: &[T]) -> Vec<u8> {
        debug_assert!(self.held.is_empty(), "a world is saved between steps");
        fleet_framework::snapshot::encode(&(&self.worlds, robots))
    }

    /// Restores what [`FleetWorld::save_state`] wrote into worlds built from the same config
    /// (the layout of islands is the builder's), and returns the `robots` entries saved with it.
    pub fn restore_state<T: serde::de::DeserializeOwned>(
        &mut self,
        state: &[u8],
        robots: usize,
    ) -> Result<Vec<T>, fleet_framework::StateError> {
        let (worlds, saved): (Vec<PhysicsWorld>, Vec<T>) = fleet_framework::snapshot::decode(state)?;
        let bodies = |worlds: &[PhysicsWorld]| worlds.iter().map(|w| w.bodies.len()).collect::<Vec<_>>();
        if bodies(&worlds) != bodies(&self.worlds) || saved.len() != robots {
            return Err(fleet_framework::StateError::Mismatch(format!(
                "worlds of {:?} bodies and {} robots for worlds of {:?} bodies and {robots} robots",
                bodies(&worlds),
                saved.len(),
                bodies(&self.worlds)
            )));
        }
        self.worlds = worlds;
        Ok(saved)
    }

    /// One world for `robots` islands `spacing` metres apart, stepped with `dt` seconds and
    /// standard gravity along −y.
    pub fn new(robots: usize, spacing: f32, dt: f32) -> Self {
        Self::split(robots, spacing, dt, usize::MAX)
    }

    /// As [`FleetWorld::new`], in as few worlds of at most `per_world` robots as that takes,
    /// stepped side by side on rayon's threads; the robots split into equal runs of consecutive
    /// indices. Only for environments whose robots step the same in any split: rapier solves
    /// contacts in an order that keeps each island's arithmetic its own, but colours joints
    /// across the whole world, so a robot with joints (cartpole's rail and hinge) rounds
    /// differently beside other robots than in one world of the whole fleet.
    pub fn split(robots: usize, spacing: f32, dt: f32, per_world: usize) -> Self {
        let count = robots.div_ceil(per_world.max(1)).max(1);
        let chunk = robots.div_ceil(count).max(1);
        let worlds = (0..robots.div_ceil(chunk).max(1))
            .map(|_| {
                let mut world = PhysicsWorld::new();
                world.integration_parameters.dt = dt;
                world
            })
            .collect();
        let columns = (robots.max(1) as f64).sqrt().ceil() as usize;
        Self { worlds, chunk, spacing, columns, held: Vec::new() }
    }

    /// Which world holds robot `i`.
    fn world_of(&self, i: usize) -> usize {
        i / self.chunk
    }

    /// The world holding robot `i`'s bodies (its handles are valid there only).
    pub fn of(&self, i: usize) -> &PhysicsWorld {
        &self.worlds[self.world_of(i)]
    }

    /// The world holding robot `i`'s bodies, to change it.
    pub fn of_mut(&mut self, i: usize) -> &mut PhysicsWorld {
        let k = self.world_of(i);
        &mut self.worlds[k]
    }

    /// Sets the gravity of every world.
    pub fn set_gravity(&mut self, gravity: Vector) {
        for world in &mut self.worlds {
            world.gravity = gravity;
        }
    }

    /// How many rapier worlds hold the fleet.
    pub fn worlds(&self) -> usize {
        self.worlds.len()
    }

    /// Distance between neighbouring islands.
    pub fn spacing(&self) -> f32 {
        self.spacing
    }

    /// The origin of robot `i`'s island (on the ground plane y = 0).
    pub fn origin(&self, i: usize) -> Vector {
        let (row, col) = (i / self.columns, i % self.columns);
        Vector::new(col as f32 * self.spacing, 0.0, row as f32 * self.spacing)
    }

    /// Advances every world by one dt, side by side on rayon's threads.
    pub fn step(&mut self) {
        self.worlds.par_iter_mut().for_each(PhysicsWorld::step);
    }

    /// The saved state of robot `i`'s body `handle`.
    pub fn state(&self, i: usize, handle: RigidBodyHandle) -> BodyState {
        let body = &self.of(i).bodies[handle];
        BodyState { pose: *body.position(), linvel: body.linvel(), angvel: body.angvel() }
    }

    /// Puts robot `i`'s body `handle` into `state` (a teleport: contacts and joints see it at
    /// once).
    pub fn set_state(&mut self, i: usize, handle: RigidBodyHandle, state: BodyState) {
        let body = &mut self.of_mut(i).bodies[handle];
        body.set_position(state.pose, true);
        body.set_linvel(state.linvel, true);
        body.set_angvel(state.angvel, true);
        body.reset_forces(true);
        body.reset_torques(true);
    }

    /// Remembers the states of robot `i`'s `bodies`, so [`FleetWorld::release`] can put them
    /// back after the world has stepped: the robot does not move.
    pub fn hold(&mut self, i: usize, bodies: &[RigidBodyHandle]) {
        for &handle in bodies {
            let state = self.state(i, handle);
            self.held.push((i, handle, state));
        }
    }

    /// Restores every body remembered by [`FleetWorld::hold`] since the last release.
    pub fn release(&mut self) {
        let held = std::mem::take(&mut self.held);
        for &(i, handle, state) in &held {
            self.set_state(i, handle, state);
        }
        self.held = held;
        self.held.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn islands_are_spaced_on_a_grid() {
        let w = FleetWorld::new(10, 5.0, 0.01);
        let origins: Vec<Vector> = (0..10).map(|i| w.origin(i)).collect();
        for (i, a) in origins.iter().enumerate() {
            for b in &origins[i + 1..] {
                assert!(a.distance(*b) >= 5.0 - 1e-6, "{a} {b}");
            }
        }
    }

    #[test]
    fn held_bodies_are_restored_after_a_step() {
        let mut w = FleetWorld::new(2, 5.0, 0.01);
        let a = w.of_mut(0).insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 1.0, 0.0)));
        w.of_mut(0).insert_collider(ColliderBuilder::ball(0.1), Some(a));
        let b = w.of_mut(1).insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(5.0, 1.0, 0.0)));
        w.of_mut(1).insert_collider(ColliderBuilder::ball(0.1), Some(b));
        let before = w.state(0, a);
        w.hold(0, &[a]);
        for _ in 0..10 {
            w.step();
        }
        w.release();
        assert_eq!(w.state(0, a), before, "a held body does not move");
        assert!(w.state(1, b).pose.translation.y < 1.0, "a free body falls");
    }
}
