//! The rapier world shared by the physical environments: one world for the whole fleet, each
//! robot on its own island far from the others, stepped with a fixed dt.
//!
//! Robots never touch each other: island `i` sits at [`FleetWorld::origin`]`(i)`, on a square
//! grid in the x–z plane (y is up) with [`FleetWorld::spacing`] metres between neighbours. One
//! `step` advances every island; robots that must not move this fleet step are held with
//! [`FleetWorld::hold`] and [`FleetWorld::release`], which restore their bodies' poses and
//! velocities exactly.

use rapier3d::prelude::*;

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

/// One rapier world holding every robot of the fleet.
pub struct FleetWorld {
    /// The rapier world.
    pub world: PhysicsWorld,
    spacing: f32,
    columns: usize,
    held: Vec<(RigidBodyHandle, BodyState)>,
}

impl FleetWorld {
    /// The state of the world and of its robots (`robots`: what each environment keeps beside
    /// the world, one entry per robot) for a run's snapshot: every body, collider and joint, the
    /// contacts with their warm-start impulses, the islands and the broad phase, so that the
    /// restored world steps exactly as this one would. Taken between steps (nothing held).
    pub fn save_state<T: serde::Serialize>(&self, robots: &[T]) -> Vec<u8> {
        debug_assert!(self.held.is_empty(), "a world is saved between steps");
        fleet_framework::snapshot::encode(&(&self.world, robots))
    }

    /// Restores what [`FleetWorld::save_state`] wrote into a world built from the same config
    /// (the layout of islands is the builder's), and returns the `robots` entries saved with it.
    pub fn restore_state<T: serde::de::DeserializeOwned>(
        &mut self,
        state: &[u8],
        robots: usize,
    ) -> Result<Vec<T>, String> {
        let (world, saved): (PhysicsWorld, Vec<T>) = fleet_framework::snapshot::decode(state)?;
        if world.bodies.len() != self.world.bodies.len() || saved.len() != robots {
            return Err(format!(
                "a world of {} bodies and {} robots for one of {} bodies and {robots} robots",
                world.bodies.len(),
                saved.len(),
                self.world.bodies.len()
            ));
        }
        self.world = world;
        Ok(saved)
    }

    /// An empty world for `robots` islands `spacing` metres apart, stepped with `dt` seconds and
    /// standard gravity along −y.
    pub fn new(robots: usize, spacing: f32, dt: f32) -> Self {
        let mut world = PhysicsWorld::new();
        world.integration_parameters.dt = dt;
        let columns = (robots.max(1) as f64).sqrt().ceil() as usize;
        Self { world, spacing, columns, held: Vec::new() }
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

    /// Advances the whole world by one dt.
    pub fn step(&mut self) {
        self.world.step();
    }

    /// The saved state of body `handle`.
    pub fn state(&self, handle: RigidBodyHandle) -> BodyState {
        let body = &self.world.bodies[handle];
        BodyState { pose: *body.position(), linvel: body.linvel(), angvel: body.angvel() }
    }

    /// Puts body `handle` into `state` (a teleport: contacts and joints see it at once).
    pub fn set_state(&mut self, handle: RigidBodyHandle, state: BodyState) {
        let body = &mut self.world.bodies[handle];
        body.set_position(state.pose, true);
        body.set_linvel(state.linvel, true);
        body.set_angvel(state.angvel, true);
        body.reset_forces(true);
        body.reset_torques(true);
    }

    /// Remembers the states of `bodies`, so [`FleetWorld::release`] can put them back after the
    /// world has stepped: the robot they belong to does not move.
    pub fn hold(&mut self, bodies: &[RigidBodyHandle]) {
        for &handle in bodies {
            let state = self.state(handle);
            self.held.push((handle, state));
        }
    }

    /// Restores every body remembered by [`FleetWorld::hold`] since the last release.
    pub fn release(&mut self) {
        let held = std::mem::take(&mut self.held);
        for &(handle, state) in &held {
            self.set_state(handle, state);
        }
        self.held = held;
        self.held.clear();
    }
}

/// A field of a physical environment's config that is out of its range.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct PhysicsConfigError {
    /// Dotted path of the field inside the environment's config.
    pub field: &'static str,
    /// What is wrong.
    pub message: String,
}

impl From<PhysicsConfigError> for fleet_framework::ConfigError {
    fn from(e: PhysicsConfigError) -> Self {
        Self::new(e.field, e.message)
    }
}

/// Checks that `value` of `field` is finite and strictly positive.
pub fn positive(field: &'static str, value: f32) -> Result<(), PhysicsConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PhysicsConfigError { field, message: format!("must be a positive number, got {value}") })
    }
}

/// Checks that `value` of `field` is finite and not negative.
pub fn non_negative(field: &'static str, value: f32) -> Result<(), PhysicsConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(PhysicsConfigError { field, message: format!("must be a non-negative number, got {value}") })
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
        let a = w.world.insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 1.0, 0.0)));
        w.world.insert_collider(ColliderBuilder::ball(0.1), Some(a));
        let b = w.world.insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(5.0, 1.0, 0.0)));
        w.world.insert_collider(ColliderBuilder::ball(0.1), Some(b));
        let before = w.state(a);
        w.hold(&[a]);
        for _ in 0..10 {
            w.step();
        }
        w.release();
        assert_eq!(w.state(a), before, "a held body does not move");
        assert!(w.state(b).pose.translation.y < 1.0, "a free body falls");
    }
}
