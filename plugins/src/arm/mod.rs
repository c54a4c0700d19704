//! An articulated arm on rapier3d: three revolute joints of a multibody, driven by velocity
//! motors, reach for goals on the far side of a wall standing on the table.
//!
//! Written against the public APIs only (the framework's contracts and [`FleetWorld`]), as a
//! user's crate would write it. Each robot is a planar arm in the vertical x–y plane of its
//! island: a fixed base on the table, then links of `links` metres (capsules of radius
//! `link_radius`), each joint about z. The action is the three joints' velocity targets, in
//! [−`max_speed`, `max_speed`] rad/s; the motors track them with force `motor_force` at most,
//! and the links are gravity-compensated (gravity scale 0), as real arms' controllers do. The
//! observation is `[q1, q2, q3, q̇1, q̇2, q̇3, goal x, goal y]`, angles relative to the parent
//! link (q1 from the table's +x), the goal in metres from the base.
//!
//! Constraint: a link touching the table or the wall (rapier's contacts), or a joint at its
//! limit. Success: the end effector within `goal_tolerance` of the goal, which ends the episode.
//! The supervisor ([`ArmSupervisor`]) is resolved-rate inverse kinematics: a proportional pull
//! of the end effector towards the goal, or towards a waypoint over the wall while the straight
//! way is blocked, mapped to joint velocities by the Jacobian's damped pseudo-inverse, with an
//! elbow-up posture in its null space.
//!
//! Offline constraint data for a safety critic are the framework's default (uniformly random
//! joint velocities from fresh poses, whole episodes); `scenes/arm.ron` takes them from the
//! pretrained policy with noise instead (`constraint_source: Policy((noise: 0.3))`), which shows
//! the critic the poses over the wall the fleet reaches.

use fleet_framework::drawing::{ActionKey, Drawing, Role, View};
use fleet_framework::prelude::*;
use fleet_framework::{ConfigError, ExpertFn};
use rand::Rng;
use rapier3d::prelude::*;

use crate::physics::FleetWorld;

mod config;
mod drawing;
mod supervisor;

pub use config::ArmConfig;
pub use supervisor::ArmSupervisor;

/// How close to a limit counts as at the limit, radians.
const LIMIT_MARGIN: f32 = 0.02;

#[derive(Clone, Copy, Debug)]
struct Robot {
    joints: [MultibodyJointHandle; 3],
    link_colliders: [ColliderHandle; 3],
    table: ColliderHandle,
    wall: ColliderHandle,
    goal: [f32; 2],
    /// A link touched the table or the wall during a physics step since the last placement.
    touched: bool,
}

/// The arm environment: one multibody arm, table and wall per robot in one rapier world.
pub struct Arm {
    config: ArmConfig,
    world: FleetWorld,
    robots: Vec<Robot>,
}

impl Arm {
    /// `robots` arms in fresh poses with fresh goals from `rng`. The config must have passed
    /// [`ArmConfig::check`].
    pub fn new(config: ArmConfig, robots: usize, rng: &mut FleetRng) -> Self {
        let reach: f32 = config.lengths().iter().sum();
        let mut world = FleetWorld::new(robots, 3.0 * reach, config.dt.get());
        world.set_gravity(Vector::new(0.0, -9.81, 0.0));
        let mut arms = Vec::with_capacity(robots);
        for i in 0..robots {
            let origin = world.origin(i);
            let w = world.of_mut(i);
            let ground = w.insert_body(RigidBodyBuilder::fixed().translation(origin));
            let table = w.insert_collider(
                ColliderBuilder::cuboid(reach * 1.2, 0.05, 0.3).translation(Vector::new(0.0, -0.05, 0.0)),
                Some(ground),
            );
            let [wx, ww, wh] = config.wall;
            let wall = w.insert_collider(
                ColliderBuilder::cuboid(ww / 2.0, wh / 2.0, 0.1).translation(Vector::new(wx, wh / 2.0, 0.0)),
                Some(ground),
            );
            let base = w.insert_body(
                RigidBodyBuilder::fixed()
                    .translation(origin + Vector::new(0.0, config.base_height.get(), 0.0)),
            );
            let mut parent = base;
            let mut anchor = Vector::ZERO;
            let mut joints = Vec::with_capacity(3);
            let mut link_colliders = Vec::with_capacity(3);
            let limits = config.limits();
            for (&length, &limit) in config.lengths().iter().zip(&limits) {
                let body = w.insert_body(
                    RigidBodyBuilder::dynamic()
                        .translation(origin + Vector::new(0.0, config.base_height.get(), 0.0))
                        .gravity_scale(0.0)
                        .can_sleep(false),
                );
                let collider = w.insert_collider(
                    ColliderBuilder::capsule_from_endpoints(
                        Vector::ZERO,
                        Vector::new(length, 0.0, 0.0),
                        config.link_radius.get(),
                    )
                    .density(500.0)
                    .active_events(ActiveEvents::empty()),
                    Some(body),
                );
                let joint = RevoluteJointBuilder::new(Vector::Z)
                    .local_anchor1(anchor)
                    .local_anchor2(Vector::ZERO)
                    .limits(limit)
                    .motor_velocity(0.0, 1.0e4)
                    .motor_max_force(config.motor_force.get())
                    .contacts_enabled(false);
                let handle = w
                    .insert_multibody_joint(parent, body, joint)
                    .expect("invariant: a chain of three links is a valid multibody");
                joints.push(handle);
                link_colliders.push(collider);
                parent = body;
                anchor = Vector::new(length, 0.0, 0.0);
            }
            arms.push(Robot {
                joints: [joints[0], joints[1], joints[2]],
                link_colliders: [link_colliders[0], link_colliders[1], link_colliders[2]],
                table,
                wall,
                goal: [0.0; 2],
                touched: false,
            });
        }
        let mut env = Self { config, world, robots: arms };
        for i in 0..robots {
            env.reset(i, rng);
        }
        env
    }

    /// The config.
    pub fn config(&self) -> &ArmConfig {
        &self.config
    }

    /// Robot `i`'s joint angles.
    pub fn angles(&self, i: usize) -> [f32; 3] {
        let r = &self.robots[i];
        let mut q = [0.0; 3];
        for (k, joint) in r.joints.iter().enumerate() {
            let (multibody, link) =
                self.world.of(i).multibody_joints.get(*joint).expect("invariant: the arm's joint");
            q[k] = multibody.link(link).expect("invariant: the arm's link").joint().coords()[3];
        }
        q
    }

    /// Robot `i`'s joint velocities.
    pub fn velocities(&self, i: usize) -> [f32; 3] {
        let (multibody, _) = self
            .world
            .of(i)
            .multibody_joints
            .get(self.robots[i].joints[0])
            .expect("invariant: the arm's joint");
        let v = multibody.generalized_velocity();
        [v[0], v[1], v[2]]
    }

    /// Robot `i`'s goal, metres from its base on the table.
    pub fn goal(&self, i: usize) -> [f32; 2] {
        self.robots[i].goal
    }

    /// Places robot `i` at rest with joint angles `q` and goal `goal`.
    pub fn place(&mut self, i: usize, q: [f32; 3], goal: [f32; 2]) {
        let current = self.angles(i);
        let r = self.robots[i];
        let w = self.world.of_mut(i);
        let (multibody, _) = w.multibody_joints.get_mut(r.joints[0]).expect("invariant: the arm's joint");
        for (k, joint) in r.joints.iter().enumerate() {
            let _ = joint;
            let link = multibody.link_mut(k + 1).expect("invariant: three links after the root");
            link.joint.apply_displacement(&[q[k] - current[k]]);
            link.joint.data.set_motor_velocity(JointAxis::AngX, 0.0, 1.0e4);
        }
        multibody.generalized_velocity_mut().fill(0.0);
        multibody.forward_kinematics(&w.bodies, true);
        // Each link's body is put where the joints place it through the body's own setter, which
        // also moves its collider before the next step's contacts: written behind rapier's back
        // (`update_rigid_bodies`), the body moves but its collider stays where it was, and the
        // first move after a reset counts the contact the arm was taken out of.
        let poses: Vec<(RigidBodyHandle, Pose)> =
            multibody.links().map(|link| (link.rigid_body_handle(), *link.local_to_world())).collect();
        for (handle, pose) in poses {
            w.bodies[handle].set_position(pose, true);
        }
        self.robots[i].goal = goal;
        self.robots[i].touched = false;
    }

    fn set_speeds(&mut self, i: usize, speeds: [f32; 3]) {
        let r = self.robots[i];
        let (multibody, _) =
            self.world.of_mut(i).multibody_joints.get_mut(r.joints[0]).expect("invariant: the arm's joint");
        for (k, speed) in speeds.iter().enumerate() {
            let link = multibody.link_mut(k + 1).expect("invariant: three links after the root");
            link.joint.data.set_motor_velocity(JointAxis::AngX, *speed, 1.0e4);
        }
    }

    /// A fresh pose on the near side of the wall, the end effector low (below the wall's top),
    /// and a goal beyond the wall, also low: the straight way runs through the wall.
    fn draw(&self, rng: &mut FleetRng) -> ([f32; 3], [f32; 2]) {
        let c = &self.config;
        let [wx, ww, wh] = c.wall;
        loop {
            let q =
                [rng.random_range(1.2..=2.6), rng.random_range(-2.0..=-0.3), rng.random_range(-1.5..=0.3)];
            let points = c.forward(q);
            let clear = points[1..].iter().all(|p| p[1] > 0.08 && p[0] < wx - ww / 2.0 - 0.05);
            let tip = points[3];
            if clear && tip[1] < wh && tip[0] > -0.6 {
                let [x0, x1, y0, y1] = c.goal_region;
                return (q, [rng.random_range(x0..=x1), rng.random_range(y0..=y1)]);
            }
        }
    }

    fn touching(&self, i: usize) -> bool {
        let r = &self.robots[i];
        let w = self.world.of(i);
        r.link_colliders.iter().any(|&link| {
            [r.table, r.wall]
                .iter()
                .any(|&other| w.contact_pair(link, other).is_some_and(|p| p.has_any_active_contact()))
        })
    }
}

impl Environment for Arm {
    fn spaces(&self) -> Spaces {
        let v = self.config.max_speed.get();
        Spaces {
            observation_dims: 8,
            image: None,
            action: ActionSpace::Continuous { low: vec![-v; 3], high: vec![v; 3] },
        }
    }

    fn robots(&self) -> usize {
        self.robots.len()
    }

    fn horizon(&self) -> u32 {
        self.config.horizon.get()
    }

    fn observe(&self, i: usize, observation: &mut [f32]) {
        let (q, v, g) = (self.angles(i), self.velocities(i), self.robots[i].goal);
        observation[..3].copy_from_slice(&q);
        observation[3..6].copy_from_slice(&v);
        observation[6..].copy_from_slice(&g);
    }

    fn constraint(&self, i: usize) -> bool {
        let q = self.angles(i);
        let at_limit = self
            .config
            .limits()
            .iter()
            .zip(q)
            .any(|([low, high], q)| q <= low + LIMIT_MARGIN || q >= high - LIMIT_MARGIN);
        at_limit || self.robots[i].touched
    }

    fn step(&mut self, actions: &Batch, moving: &[bool], _rng: &mut FleetRng, moved: &mut [Moved]) {
        let v = self.config.max_speed.get();
        let mut held = Vec::new();
        for (i, &moves) in moving.iter().enumerate() {
            if moves {
                let a = actions.row(i);
                self.set_speeds(i, [a[0].clamp(-v, v), a[1].clamp(-v, v), a[2].clamp(-v, v)]);
            } else {
                held.push((i, self.angles(i)));
                self.set_speeds(i, [0.0; 3]);
            }
        }
        // A contact counts when it happens, even if the solver has pushed the link clear by the
        // end of the step.
        for _ in 0..self.config.substeps.get() {
            self.world.step();
            for (i, &moves) in moving.iter().enumerate() {
                if moves && !self.robots[i].touched && self.touching(i) {
                    self.robots[i].touched = true;
                }
            }
        }
        // Robots that did not move are put back exactly where they were (a violator keeps its
        // contact until it is reset).
        for (i, q) in held {
            let (goal, touched) = (self.robots[i].goal, self.robots[i].touched);
            self.place(i, q, goal);
            self.robots[i].touched = touched;
        }
        let c = &self.config;
        for i in 0..self.robots.len() {
            if !moving[i] {
                continue;
            }
            let tip = c.forward(self.angles(i))[3];
            let goal = self.robots[i].goal;
            let reached = (tip[0] - goal[0]).hypot(tip[1] - goal[1]) <= c.goal_tolerance.get();
            moved[i] = Moved::sparse(reached && !self.constraint(i));
        }
    }

    fn reset(&mut self, i: usize, rng: &mut FleetRng) {
        let (q, goal) = self.draw(rng);
        self.place(i, q, goal);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        let robots: Vec<([f32; 2], bool)> = self.robots.iter().map(|r| (r.goal, r.touched)).collect();
        Ok(self.world.save_state(&robots))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        let saved: Vec<([f32; 2], bool)> = self.world.restore_state(state, self.robots.len())?;
        for (r, saved) in self.robots.iter_mut().zip(saved) {
            (r.goal, r.touched) = saved;
        }
        Ok(())
    }

    /// See `drawing.rs`.
    fn view(&self) -> Option<&dyn Drawable> {
        Some(self)
    }
}

impl Named<Environments> for Arm {
    const NAME: &'static str = "Arm";
    type Config = ArmConfig;

    fn check(config: &ArmConfig, _scene: &SceneContext<'_>) -> Result<ArmConfig, ConfigError> {
        config.check()?;
        Ok(config.clone())
    }
}

impl NamedEnvironment for Arm {
    fn from_config(config: &ArmConfig, robots: usize, rng: &mut FleetRng) -> Self {
        Arm::new(config.clone(), robots, rng)
    }

    fn supervisor(config: &ArmConfig, _env: &Self) -> Box<dyn Supervisor<Self>> {
        Box::new(ArmSupervisor::new(config))
    }

    fn expert(config: &ArmConfig) -> Option<ExpertFn> {
        let supervisor = ArmSupervisor::new(config);
        Some(Box::new(move |obs: &[f32], out: &mut [f32]| {
            supervisor.action([obs[0], obs[1], obs[2]], [obs[6], obs[7]], out);
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    #[test]
    fn placing_an_arm_sets_its_joint_angles_and_its_links_follow() {
        let mut r = rng::stream(1, "test");
        let mut arm = Arm::new(ArmConfig::default(), 2, &mut r);
        let q = [1.0, -0.5, 0.3];
        arm.place(1, q, [0.5, 0.2]);
        let got = arm.angles(1);
        for k in 0..3 {
            assert!((got[k] - q[k]).abs() < 1e-5, "{got:?}");
        }
        // The end effector's body sits where the forward kinematics says.
        let tip = arm.config.forward(q)[3];
        let w = arm.world.of(1);
        let body = &w.bodies[w.colliders[arm.robots[1].link_colliders[2]].parent().expect("a link body")];
        let end = body.position() * Vector::new(arm.config.links[2].get(), 0.0, 0.0) - arm.world.origin(1);
        assert!((end.x - tip[0]).abs() < 1e-4 && (end.y - tip[1]).abs() < 1e-4, "{end:?} vs {tip:?}");
    }

    fn step_still(arm: &mut Arm, r: &mut FleetRng) -> Moved {
        let n = arm.robots();
        let actions = Batch::zeros(n, 3);
        let mut moved = vec![Moved::default(); n];
        arm.step(&actions, &vec![true; n], r, &mut moved);
        moved[0]
    }

    #[test]
    fn a_link_through_the_wall_or_a_joint_at_its_limit_is_a_violation() {
        let mut r = rng::stream(2, "test");
        let mut arm = Arm::new(ArmConfig::default(), 1, &mut r);
        // Fresh poses are clear of everything.
        step_still(&mut arm, &mut r);
        assert!(!arm.constraint(0), "a fresh pose is clear: {:?}", arm.angles(0));
        // The first link runs through the wall (x 0.27–0.33, up to 0.3 m high).
        arm.place(0, [0.6, -0.3, 0.0], [0.6, 0.2]);
        step_still(&mut arm, &mut r);
        assert!(arm.constraint(0), "a link in the wall: {:?}", arm.angles(0));
        // The forearm bent down through the table top (the wrist 6 cm below it), placed fresh
        // so that no contact of the wall's pose is carried over.
        let mut arm = Arm::new(ArmConfig::default(), 1, &mut r);
        let table = [2.9, 0.6, 0.0];
        assert!(arm.config.forward(table)[3][1] < -0.05);
        arm.place(0, table, [0.6, 0.2]);
        step_still(&mut arm, &mut r);
        assert!(arm.constraint(0), "through the table: {:?}", arm.angles(0));
        // At the elbow's limit, in free space.
        arm.place(0, [1.6, -2.59, 0.0], [0.6, 0.2]);
        assert!(arm.constraint(0), "the elbow at its limit");
    }

    #[test]
    fn a_fresh_pose_after_a_contact_is_clear_at_its_first_move() {
        let mut r = rng::stream(5, "test");
        let mut arm = Arm::new(ArmConfig::default(), 1, &mut r);
        let fresh = arm.angles(0);
        let goal = arm.goal(0);
        step_still(&mut arm, &mut r);
        assert!(!arm.constraint(0), "a fresh pose is clear: {fresh:?}");
        arm.place(0, fresh, goal);
        for (stuck, what) in [([0.6, -0.3, 0.0], "the wall"), ([2.9, 0.6, 0.0], "the table")] {
            arm.place(0, stuck, goal);
            step_still(&mut arm, &mut r);
            assert!(arm.constraint(0), "a link in {what}");
            // The reset: placed back clear of everything. Its first move must not count the
            // contact it was taken out of.
            arm.place(0, fresh, goal);
            assert!(!arm.constraint(0));
            for k in 0..3 {
                step_still(&mut arm, &mut r);
                assert!(!arm.constraint(0), "move {k} after leaving {what}: {:?}", arm.angles(0));
            }
        }
    }

    #[test]
    fn the_supervisor_reaches_over_the_wall_and_a_straight_reach_does_not() {
        let config = ArmConfig::default();
        let mut r = rng::stream(3, "test");
        let episodes = 40;
        let run = |straight: bool, r: &mut FleetRng| {
            let mut arm = Arm::new(config.clone(), episodes, r);
            let supervisor = ArmSupervisor::new(&config);
            let (mut successes, mut violations) = (0, 0);
            let mut active = vec![true; episodes];
            let mut actions = Batch::zeros(episodes, 3);
            let mut moved = vec![Moved::default(); episodes];
            for _ in 0..config.horizon.get() {
                for i in 0..episodes {
                    let goal = arm.goal(i);
                    if straight {
                        // The same controller with the goal as its only target: through the wall.
                        let mut s = supervisor.clone();
                        s.config.wall = [-10.0, 0.01, 0.01];
                        s.action(arm.angles(i), goal, actions.row_mut(i));
                    } else {
                        supervisor.action(arm.angles(i), goal, actions.row_mut(i));
                    }
                }
                arm.step(&actions, &active, r, &mut moved);
                for i in 0..episodes {
                    if !active[i] {
                        continue;
                    }
                    if moved[i].success {
                        successes += 1;
                        active[i] = false;
                    } else if arm.constraint(i) {
                        violations += 1;
                        active[i] = false;
                    }
                }
            }
            (successes, violations)
        };
        let (successes, violations) = run(false, &mut r);
        assert!(
            successes >= 36 && violations <= 1,
            "supervisor: {successes} successes, {violations} violations"
        );
        let (successes, violations) = run(true, &mut r);
        assert!(violations >= 20, "a straight reach: {successes} successes, {violations} violations");
    }

    #[test]
    fn robots_that_do_not_move_stay_exactly_where_they_are() {
        let mut r = rng::stream(4, "test");
        let mut arm = Arm::new(ArmConfig::default(), 2, &mut r);
        let before = arm.angles(1);
        let mut actions = Batch::zeros(2, 3);
        actions.row_mut(0).copy_from_slice(&[1.0, -1.0, 1.0]);
        actions.row_mut(1).copy_from_slice(&[1.0, -1.0, 1.0]);
        let mut moved = vec![Moved::default(); 2];
        arm.step(&actions, &[true, false], &mut r, &mut moved);
        assert_eq!(arm.angles(1), before);
        assert_eq!(arm.velocities(1), [0.0; 3]);
        assert_ne!(arm.angles(0), before);
    }
}
