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

use std::path::Path;

use fleet_framework::drawing::{ActionKey, Drawing, Role, View};
use fleet_framework::prelude::*;
use fleet_framework::{ConfigError, ExpertFn};
use rand::Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::physics::{FleetWorld, non_negative, positive};

/// Scene configuration of the arm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    /// The three links' lengths, base to end effector, in metres.
    pub links: [f32; 3],
    /// Radius of the links' capsules.
    pub link_radius: f32,
    /// Height of the first joint above the table.
    pub base_height: f32,
    /// Joint limits in radians: q1 in [low, high] from the table's +x, q2 and q3 in ±`bend`.
    pub shoulder_limits: [f32; 2],
    /// The elbow and wrist bend at most this far either way.
    pub bend: f32,
    /// The wall: x of its centre, its width and height, in metres from the base.
    pub wall: [f32; 3],
    /// Goals are drawn in this box beyond the wall: `[x low, x high, y low, y high]`.
    pub goal_region: [f32; 4],
    /// The end effector succeeds within this distance of the goal.
    pub goal_tolerance: f32,
    /// The largest joint speed an action asks for, rad/s.
    pub max_speed: f32,
    /// The motors' largest torque.
    pub motor_force: f32,
    /// Physics steps per fleet step.
    pub substeps: u32,
    /// Physics time step, s.
    pub dt: f32,
    /// Steps after which an episode ends.
    pub horizon: u32,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            links: [0.4, 0.35, 0.25],
            link_radius: 0.025,
            base_height: 0.05,
            shoulder_limits: [0.15, 2.95],
            bend: 2.6,
            wall: [0.3, 0.06, 0.3],
            goal_region: [0.45, 0.75, 0.06, 0.25],
            goal_tolerance: 0.04,
            max_speed: 1.5,
            motor_force: 200.0,
            substeps: 6,
            dt: 1.0 / 60.0,
            horizon: 150,
        }
    }
}

impl ArmConfig {
    /// Checks every value's range.
    pub fn check(&self) -> Result<(), ConfigError> {
        for (k, l) in self.links.iter().enumerate() {
            positive(["links.0", "links.1", "links.2"][k], *l)?;
        }
        positive("link_radius", self.link_radius)?;
        non_negative("base_height", self.base_height)?;
        positive("bend", self.bend)?;
        positive("goal_tolerance", self.goal_tolerance)?;
        positive("max_speed", self.max_speed)?;
        positive("motor_force", self.motor_force)?;
        positive("dt", self.dt)?;
        let [low, high] = self.shoulder_limits;
        if !(low.is_finite() && high.is_finite() && low < high) {
            return Err(ConfigError::new("shoulder_limits", "must be [low, high] with low < high"));
        }
        let [wx, ww, wh] = self.wall;
        if !(wx.is_finite() && ww > 0.0 && wh > 0.0) {
            return Err(ConfigError::new("wall", "must be [x, width > 0, height > 0]"));
        }
        let [x0, x1, y0, y1] = self.goal_region;
        if !(x0 < x1 && y0 < y1 && y0 > self.link_radius) {
            return Err(ConfigError::new(
                "goal_region",
                "must be [x low < x high, y low < y high], above the table",
            ));
        }
        let reach: f32 = self.links.iter().sum();
        let far = (x1.max(x0.abs()).powi(2) + (y1 - self.base_height).powi(2)).sqrt();
        if far >= reach {
            return Err(ConfigError::new("goal_region", format!("reaches {far:.2} m, the arm {reach:.2} m")));
        }
        if self.substeps == 0 {
            return Err(ConfigError::new("substeps", "must be at least 1"));
        }
        if self.horizon == 0 {
            return Err(ConfigError::new("horizon", "must be at least 1"));
        }
        Ok(())
    }

    /// The joints' limits, `[low, high]` each.
    pub fn limits(&self) -> [[f32; 2]; 3] {
        [self.shoulder_limits, [-self.bend, self.bend], [-self.bend, self.bend]]
    }

    /// The joints' positions and the end effector's, in the base's x–y plane (metres from the
    /// base on the table), for joint angles `q`.
    pub fn forward(&self, q: [f32; 3]) -> [[f32; 2]; 4] {
        let mut points = [[0.0, self.base_height]; 4];
        let mut angle = 0.0;
        for k in 0..3 {
            angle += q[k];
            points[k + 1] =
                [points[k][0] + self.links[k] * angle.cos(), points[k][1] + self.links[k] * angle.sin()];
        }
        points
    }
}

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
        let reach: f32 = config.links.iter().sum();
        let mut world = FleetWorld::new(robots, 3.0 * reach, config.dt);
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
                RigidBodyBuilder::fixed().translation(origin + Vector::new(0.0, config.base_height, 0.0)),
            );
            let mut parent = base;
            let mut anchor = Vector::ZERO;
            let mut joints = Vec::with_capacity(3);
            let mut link_colliders = Vec::with_capacity(3);
            let limits = config.limits();
            for (&length, &limit) in config.links.iter().zip(&limits) {
                let body = w.insert_body(
                    RigidBodyBuilder::dynamic()
                        .translation(origin + Vector::new(0.0, config.base_height, 0.0))
                        .gravity_scale(0.0)
                        .can_sleep(false),
                );
                let collider = w.insert_collider(
                    ColliderBuilder::capsule_from_endpoints(
                        Vector::ZERO,
                        Vector::new(length, 0.0, 0.0),
                        config.link_radius,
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
                    .motor_max_force(config.motor_force)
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
        multibody.update_rigid_bodies(&mut w.bodies, true);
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
        let v = self.config.max_speed;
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
        self.config.horizon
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

    /// The side view: table, wall, goal with its tolerance, and the three links.
    fn draw(&self, i: usize) -> Option<Drawing> {
        let c = &self.config;
        let reach: f32 = c.links.iter().sum();
        let [wx, ww, wh] = c.wall;
        let points = c.forward(self.angles(i));
        let view =
            View::new("side", [-reach * 1.1, reach * 1.1], [-0.1 * reach, c.base_height + reach * 1.1])
                .rect([0.0, -0.05], [reach * 2.4, 0.1], 0.0, Role::Surface)
                .rect([wx, wh / 2.0], [ww, wh], 0.0, Role::Obstacle)
                .circle(self.robots[i].goal, c.goal_tolerance, Role::Goal)
                .line(points.to_vec(), 2.0 * c.link_radius, Role::Tool)
                .circle(points[3], c.link_radius * 1.5, Role::Body);
        Some(Drawing::from(view))
    }

    /// Q/A, W/S and E/D turn the shoulder, elbow and wrist either way at full speed.
    fn keys(&self) -> Vec<ActionKey> {
        let v = self.config.max_speed;
        let joint = |k: usize, sign: f32| {
            let mut action = vec![0.0; 3];
            action[k] = sign * v;
            action
        };
        let names = ["shoulder", "elbow", "wrist"];
        let mut keys = Vec::new();
        for (k, (up, down)) in [("q", "a"), ("w", "s"), ("e", "d")].into_iter().enumerate() {
            keys.push(ActionKey::new(up, &format!("{} +", names[k]), joint(k, 1.0)));
            keys.push(ActionKey::new(down, &format!("{} −", names[k]), joint(k, -1.0)));
        }
        keys
    }

    fn step(&mut self, actions: &Batch, moving: &[bool], _rng: &mut FleetRng, moved: &mut [Moved]) {
        let v = self.config.max_speed;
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
        for _ in 0..self.config.substeps {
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
            let reached = (tip[0] - goal[0]).hypot(tip[1] - goal[1]) <= c.goal_tolerance;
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
}

/// The supervisor: resolved-rate inverse kinematics with obstacle avoidance (see the module).
#[derive(Clone, Debug)]
pub struct ArmSupervisor {
    config: ArmConfig,
}

/// The end effector's speed per metre of distance to its target, 1/s.
const GAIN: f32 = 4.0;
/// How far above the wall the end effector passes, metres.
const CLEARANCE: f32 = 0.12;
/// Links closer than this to the wall or the table (beyond their radius) are pushed away, m.
const INFLUENCE: f32 = 0.06;
/// The push at contact, m/s.
const REPULSION: f32 = 2.0;

impl ArmSupervisor {
    /// The supervisor for arms of `config`.
    pub fn new(config: &ArmConfig) -> Self {
        Self { config: config.clone() }
    }

    /// Joint velocities for joint angles `q` and goal `goal` (an observation's parts).
    pub fn action(&self, q: [f32; 3], goal: [f32; 2], out: &mut [f32]) {
        let c = &self.config;
        let points = c.forward(q);
        let tip = points[3];
        let [wx, ww, wh] = c.wall;
        let (left, top) = (wx - ww / 2.0, wh);
        // Over the wall first: while the end effector is on the near side and low, it rises
        // towards a point above the wall's near edge; once high enough, it heads for the goal.
        let above = top + CLEARANCE;
        let target = if tip[0] < wx + ww / 2.0 + c.link_radius && tip[1] < above - 0.02 {
            [tip[0].min(left - CLEARANCE / 2.0).max(tip[0] - 0.1), above + 0.02]
        } else if tip[0] < wx + ww / 2.0 + CLEARANCE {
            [goal[0].max(wx + ww / 2.0 + CLEARANCE), above.max(goal[1])]
        } else {
            goal
        };
        let mut v = [GAIN * (target[0] - tip[0]), GAIN * (target[1] - tip[1])];
        let speed = v[0].hypot(v[1]);
        let cap = 0.6;
        if speed > cap {
            v = [v[0] * cap / speed, v[1] * cap / speed];
        }
        // Jacobian of the tip position: column k is the tip's velocity for joint k at unit speed.
        let mut jac = [[0.0f32; 3]; 2];
        for k in 0..3 {
            let p = points[k];
            jac[0][k] = -(tip[1] - p[1]);
            jac[1][k] = tip[0] - p[0];
        }
        // Damped pseudo-inverse: J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹.
        let lambda2 = 0.01;
        let a = jac[0].iter().map(|x| x * x).sum::<f32>() + lambda2;
        let b = jac[0].iter().zip(&jac[1]).map(|(x, y)| x * y).sum::<f32>();
        let d = jac[1].iter().map(|x| x * x).sum::<f32>() + lambda2;
        let det = a * d - b * b;
        let inv = [[d / det, -b / det], [-b / det, a / det]];
        let mut pinv = [[0.0f32; 2]; 3];
        for k in 0..3 {
            for r in 0..2 {
                pinv[k][r] = jac[0][k] * inv[0][r] + jac[1][k] * inv[1][r];
            }
        }
        // Null space: an elbow-up posture, and away from the joint limits.
        let posture = [q[0], -1.0, -0.9];
        let null: Vec<f32> = (0..3).map(|k| 1.5 * (posture[k] - q[k])).collect();
        let mut jn = [0.0f32; 2];
        for r in 0..2 {
            jn[r] = (0..3).map(|k| jac[r][k] * null[k]).sum();
        }
        let repel = self.repulsion(&points);
        let limit = c.max_speed;
        for k in 0..3 {
            let task = pinv[k][0] * v[0] + pinv[k][1] * v[1];
            let projected = null[k] - (pinv[k][0] * jn[0] + pinv[k][1] * jn[1]);
            out[k] = (task + projected + repel[k]).clamp(-limit, limit);
        }
    }

    /// Joint velocities that push every link away from the wall and the table when it comes
    /// within [`INFLUENCE`] of them: a repulsive velocity at points along each link, mapped to
    /// the joints through that point's Jacobian transposed.
    fn repulsion(&self, points: &[[f32; 2]; 4]) -> [f32; 3] {
        let c = &self.config;
        let [wx, ww, wh] = c.wall;
        let reach = INFLUENCE + c.link_radius;
        let mut out = [0.0f32; 3];
        for link in 0..3 {
            for s in [0.25f32, 0.5, 0.75, 1.0] {
                let (a, b) = (points[link], points[link + 1]);
                let p = [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])];
                // The nearest point of the wall, and the table's surface below.
                let nearest = [p[0].clamp(wx - ww / 2.0, wx + ww / 2.0), p[1].clamp(0.0, wh)];
                let mut push = [0.0f32; 2];
                let (dx, dy) = (p[0] - nearest[0], p[1] - nearest[1]);
                let d = dx.hypot(dy);
                if d < reach {
                    let (nx, ny) = if d > 1e-6 { (dx / d, dy / d) } else { (0.0, 1.0) };
                    let strength = REPULSION * (1.0 - d / reach);
                    push = [push[0] + strength * nx, push[1] + strength * ny];
                }
                if p[1] < reach {
                    push[1] += REPULSION * (1.0 - p[1].max(0.0) / reach);
                }
                if push == [0.0, 0.0] {
                    continue;
                }
                for (j, o) in out.iter_mut().enumerate().take(link + 1) {
                    let r = [p[0] - points[j][0], p[1] - points[j][1]];
                    *o += -r[1] * push[0] + r[0] * push[1];
                }
            }
        }
        out
    }
}

impl Supervisor<Arm> for ArmSupervisor {
    fn act(&mut self, env: &Arm, i: usize, _rng: &mut FleetRng, action: &mut [f32]) {
        self.action(env.angles(i), env.goal(i), action);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // nothing changes between calls
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

impl NamedEnvironment for Arm {
    const NAME: &'static str = "Arm";
    type Config = ArmConfig;

    fn check(config: &ArmConfig, _scene_dir: &Path) -> Result<ArmConfig, ConfigError> {
        config.check()?;
        Ok(config.clone())
    }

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
        let end = body.position() * Vector::new(arm.config.links[2], 0.0, 0.0) - arm.world.origin(1);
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
        // Lying on the table.
        arm.place(0, [2.9, 0.2, 0.0], [0.6, 0.2]);
        step_still(&mut arm, &mut r);
        assert!(arm.constraint(0), "on the table or at the limit: {:?}", arm.angles(0));
        // At the elbow's limit, in free space.
        arm.place(0, [1.6, -2.59, 0.0], [0.6, 0.2]);
        assert!(arm.constraint(0), "the elbow at its limit");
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
            for _ in 0..config.horizon {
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
