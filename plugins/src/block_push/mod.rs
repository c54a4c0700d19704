//! Block pushing: the physical experiment of Fleet-DAgger (§6.3) on rapier3d.
//!
//! Each robot has a square table with a cube on it and a goal sampled in the allowed region.
//! An action is one of four pushes — +x, −x, +z, −z — each pushing one vertical face of the cube
//! orthogonally: a kinematic plate is placed just behind the opposite face and swept
//! `push_distance` (plus a small gap) through the cube at `push_speed`, then lifted away, and the
//! cube slides on the table with friction until the step ends. The cube moves by real contact;
//! nothing sets its position.
//!
//! The constraint is the band of width `edge_band` along the table's edges (the red region of
//! the paper's Figure 3): a cube whose centre enters it, or falls off, violates and waits for a
//! hard reset. An optional keep-out disc of radius `keep_out` at the table's centre is a second
//! constraint region, an obstacle the supervisor pushes around. Optional walls are fixed boxes
//! standing on the table: not constraints, but the cube cannot pass them, a push against one
//! stalls at contact, and the supervisor plans its way around them. Successes are counted as in
//! the paper: 1 for a push that brings the cube closer to the goal, 5 for reaching it (within
//! `goal_tolerance`), which ends the episode; the soft reset then places a fresh cube and goal. Reward equals the successes credited.
//!
//! Observations are either the state `[cube x, cube z, goal x, goal z]` in metres from the table's
//! centre, or an overhead image of the table (two planes, cube and goal, and a third for the
//! walls where there are any, rendered with area coverage so sub-pixel positions show), for the
//! CNN classifier.

mod supervisor;

use std::path::Path;

use fleet_framework::drawing::{ActionKey, Drawing, Role, View};
use fleet_framework::prelude::*;
use fleet_framework::{ConfigError, ExpertFn};
use fleet_framework::{ImageShape, Probability};
use rand::Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::physics::{FleetWorld, non_negative, positive};
pub use supervisor::{BlockPushSupervisor, push_toward};

/// The four pushes, by action index: the direction the cube is pushed, in table (x, z).
pub const PUSHES: [[f32; 2]; 4] = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]];

/// What a robot observes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum BlockObservation {
    /// `[cube x, cube z, goal x, goal z]`, metres from the table's centre.
    State,
    /// A top-down image of the table, `size` × `size` pixels, two planes (cube, goal), and a
    /// third (the walls) on a table with walls.
    Image(usize),
}

/// Scene configuration of the supervisor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockSupervisorConfig {
    /// Chance that the supervisor picks uniformly among all pushes that bring the cube closer
    /// (the equally good choices a human might make) instead of the push along the axis with the
    /// larger error.
    #[serde(default = "no_multimodality")]
    pub multimodality: Probability,
}

fn no_multimodality() -> Probability {
    Probability::try_from(0.0).expect("0 is a probability")
}

impl Default for BlockSupervisorConfig {
    fn default() -> Self {
        Self { multimodality: no_multimodality() }
    }
}

/// A wall standing on the table: an axis-aligned box, as high as the cube, fixed to the table.
/// A cube cannot pass it: a push towards it stalls when the cube's face meets the wall, and a
/// policy that keeps pushing into it makes no progress (it is not a constraint).
///
/// ```ron
/// (centre: (0.0, 0.1), size: (0.4, 0.03))
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// Centre (x, z), m from the table's centre.
    pub centre: [f32; 2],
    /// Extent along x and along z, m.
    pub size: [f32; 2],
}

impl Wall {
    /// Whether a cube of half-side `a` centred at `p` overlaps the wall grown by `margin`.
    pub fn blocks(&self, p: [f32; 2], a: f32, margin: f32) -> bool {
        (0..2).all(|k| (p[k] - self.centre[k]).abs() < self.size[k] / 2.0 + a + margin)
    }

    /// How far a cube of half-side `a` at `p` can move along the unit axis direction `d` before
    /// its face meets the wall (`f32::INFINITY` if it never does).
    fn free_travel(&self, p: [f32; 2], d: [f32; 2], a: f32) -> f32 {
        let (along, across) = if d[0] != 0.0 { (0, 1) } else { (1, 0) };
        if (p[across] - self.centre[across]).abs() >= self.size[across] / 2.0 + a {
            return f32::INFINITY;
        }
        let sign = d[along];
        let gap = sign * (self.centre[along] - p[along]) - self.size[along] / 2.0 - a;
        if gap < -1e-4 { f32::INFINITY } else { gap.max(0.0) }
    }
}

/// Scene configuration of the block-pushing environment: its physical layout and task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BlockPushConfig {
    /// Side of the square table, m.
    pub table: f32,
    /// Width of the constraint band along the table's edges, m.
    pub edge_band: f32,
    /// Radius of a keep-out disc at the table's centre, m: a cube whose centre enters it violates
    /// (an obstacle between starts and goals that the supervisor pushes around); 0 for none.
    pub keep_out: f32,
    /// Side of the cube, m.
    pub cube_size: f32,
    /// Mass of the cube, kg.
    pub cube_mass: f32,
    /// Friction coefficient between cube, table and pusher.
    pub friction: f32,
    /// How far one push moves the pusher against the cube, m.
    pub push_distance: f32,
    /// Speed of the pusher, m/s.
    pub push_speed: f32,
    /// Fresh cubes start uniformly in the centred square of this half-side, m.
    pub start_region: f32,
    /// Goals are sampled uniformly in the centred square of this half-side, m.
    pub goal_region: f32,
    /// The goal is reached within this distance of the cube's centre, m.
    pub goal_tolerance: f32,
    /// Pushes per episode before a soft reset.
    pub horizon: u32,
    /// Physics time step, s.
    pub dt: f32,
    /// Time the cube is left to settle after each push, s.
    pub settle_time: f32,
    /// What robots observe.
    pub observation: BlockObservation,
    /// Offline demonstrations are this many symmetric copies (rotations and mirror images of the
    /// table, then small shifts) of each supervisor action: the paper's 10× data augmentation.
    /// With walls, only the symmetries that keep the walls where they are, and no shift that
    /// brings a wall into reach.
    pub augmentations: u32,
    /// The supervisor.
    pub supervisor: BlockSupervisorConfig,
    /// Standard deviation of the error in the cube's sensed position, m, drawn afresh each push
    /// for every table: what the robot's policy observes (state or image) is the cube there; the
    /// supervisor and the physics use the true position. 0: exact.
    pub observation_noise: f32,
    /// Walls on the table (none by default). A state observation does not show them (they are
    /// the same on every table and in every episode, so a policy learns where they are); an
    /// image shows them in its third plane.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub walls: Vec<Wall>,
}

impl Default for BlockPushConfig {
    fn default() -> Self {
        Self {
            table: 1.0,
            edge_band: 0.1,
            keep_out: 0.0,
            cube_size: 0.05,
            cube_mass: 0.1,
            friction: 0.5,
            push_distance: 0.05,
            push_speed: 0.25,
            start_region: 0.15,
            goal_region: 0.3,
            goal_tolerance: 0.05,
            horizon: 50,
            dt: 1.0 / 120.0,
            settle_time: 0.1,
            observation: BlockObservation::State,
            augmentations: 10,
            supervisor: BlockSupervisorConfig::default(),
            observation_noise: 0.0,
            walls: Vec::new(),
        }
    }
}

impl BlockPushConfig {
    /// Checks every value and the regions' layout on the table.
    pub fn check(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("table", self.table),
            ("cube_size", self.cube_size),
            ("cube_mass", self.cube_mass),
            ("push_distance", self.push_distance),
            ("push_speed", self.push_speed),
            ("goal_tolerance", self.goal_tolerance),
            ("dt", self.dt),
        ] {
            positive(field, value)?;
        }
        for (field, value) in [
            ("edge_band", self.edge_band),
            ("keep_out", self.keep_out),
            ("friction", self.friction),
            ("start_region", self.start_region),
            ("goal_region", self.goal_region),
            ("settle_time", self.settle_time),
            ("observation_noise", self.observation_noise),
        ] {
            non_negative(field, value)?;
        }
        let err = |field, message: String| Err(ConfigError::new(field, message));
        let allowed = self.table / 2.0 - self.edge_band;
        if allowed <= self.cube_size / 2.0 {
            return err("edge_band", format!("leaves no room on a {} m table", self.table));
        }
        if self.goal_region > allowed {
            return err(
                "goal_region",
                format!("{} m reaches outside the allowed region (half-side {allowed} m)", self.goal_region),
            );
        }
        if self.start_region > allowed {
            return err(
                "start_region",
                format!("{} m reaches outside the allowed region (half-side {allowed} m)", self.start_region),
            );
        }
        // Starts and goals are drawn outside the keep-out disc with a cube's clearance: the
        // regions must reach beyond it.
        let clear = self.keep_out + self.cube_size;
        if self.keep_out > 0.0 && (self.start_region <= clear || self.goal_region <= clear) {
            return err(
                "keep_out",
                format!(
                    "a disc of {} m leaves no room for starts and goals: start_region and goal_region \
                     must exceed {clear} m",
                    self.keep_out
                ),
            );
        }
        for (k, wall) in self.walls.iter().enumerate() {
            let field = |name: &str| format!("walls[{k}].{name}");
            if !wall.size.iter().all(|v| v.is_finite() && *v > 0.0) {
                return Err(ConfigError::new(
                    field("size"),
                    format!("must be positive, got {:?}", wall.size),
                ));
            }
            if !wall.centre.iter().all(|v| v.is_finite())
                || (0..2).any(|i| wall.centre[i].abs() + wall.size[i] / 2.0 > self.table / 2.0)
            {
                return Err(ConfigError::new(
                    field("centre"),
                    format!(
                        "the wall at {:?} of {:?} reaches off the {} m table",
                        wall.centre, wall.size, self.table
                    ),
                ));
            }
        }
        if !self.walls.is_empty() {
            // Starts and goals are drawn where no wall is: the regions must leave room for both.
            for (field, region) in [("start_region", self.start_region), ("goal_region", self.goal_region)] {
                let free = (0..=20)
                    .flat_map(|i| (0..=20).map(move |j| (i, j)))
                    .map(|(i, j)| [region * (i as f32 / 10.0 - 1.0), region * (j as f32 / 10.0 - 1.0)])
                    .filter(|p| self.free_of_walls(*p))
                    .count();
                if free < 20 {
                    return err(
                        field,
                        format!("the walls cover nearly all of it ({free} of 441 test points free)"),
                    );
                }
            }
        }
        if self.dt > 0.1 {
            return err("dt", format!("{} s is too coarse for contact (at most 0.1 s)", self.dt));
        }
        if self.horizon == 0 {
            return err("horizon", "must be at least 1".into());
        }
        if self.augmentations == 0 {
            return err("augmentations", "must be at least 1 (1: no augmentation)".into());
        }
        if let BlockObservation::Image(size) = self.observation
            && !(8..=256).contains(&size)
        {
            return err("observation", format!("an image of {size} pixels: choose 8 to 256"));
        }
        Ok(())
    }

    /// Whether a cube centred at `p` is clear of every wall, with a push's margin of room.
    pub fn free_of_walls(&self, p: [f32; 2]) -> bool {
        let a = self.cube_size / 2.0;
        self.walls.iter().all(|w| !w.blocks(p, a, self.gap()))
    }

    /// How far a cube at `p` can move along the unit axis direction `d` before it meets a wall
    /// (`f32::INFINITY` if it never does).
    fn free_travel(&self, p: [f32; 2], d: [f32; 2]) -> f32 {
        let a = self.cube_size / 2.0;
        self.walls.iter().map(|w| w.free_travel(p, d, a)).fold(f32::INFINITY, f32::min)
    }

    fn pusher_thickness(&self) -> f32 {
        self.cube_size * 0.2
    }

    fn gap(&self) -> f32 {
        self.cube_size * 0.1
    }
}

/// One robot's bodies and task.
#[derive(Clone, Copy, Debug)]
struct Station {
    origin: Vector,
    cube: RigidBodyHandle,
    pusher: RigidBodyHandle,
    goal: [f32; 2],
    /// The error in the sensed position of the cube this push.
    noise: [f32; 2],
}

/// The block-pushing environment: one table, cube and pusher per robot in one rapier world.
pub struct BlockPush {
    config: BlockPushConfig,
    world: FleetWorld,
    stations: Vec<Station>,
}

impl BlockPush {
    /// `robots` tables, each with a fresh cube and goal drawn from `rng`.
    ///
    /// The config must have passed [`BlockPushConfig::check`].
    pub fn new(config: BlockPushConfig, robots: usize, rng: &mut FleetRng) -> Self {
        Self::split(config, robots, crate::physics::ROBOTS_PER_WORLD, rng)
    }

    /// As [`BlockPush::new`], with at most `per_world` robots in one rapier world.
    fn split(config: BlockPushConfig, robots: usize, per_world: usize, rng: &mut FleetRng) -> Self {
        let mut world = FleetWorld::split(robots, config.table * 3.0, config.dt, per_world);
        let half = config.table / 2.0;
        let a = config.cube_size / 2.0;
        let density = config.cube_mass / config.cube_size.powi(3);
        let mut stations = Vec::with_capacity(robots);
        for i in 0..robots {
            let origin = world.origin(i);
            let w = world.of_mut(i);
            let table = ColliderBuilder::cuboid(half, 0.025, half)
                .translation(origin - Vector::Y * 0.025)
                .friction(config.friction);
            w.insert_collider(table, None);
            for wall in &config.walls {
                let [cx, cz] = wall.centre;
                let collider = ColliderBuilder::cuboid(wall.size[0] / 2.0, a, wall.size[1] / 2.0)
                    .translation(origin + Vector::new(cx, a, cz))
                    .friction(config.friction);
                w.insert_collider(collider, None);
            }
            let cube = w.insert_body(RigidBodyBuilder::dynamic().translation(origin + Vector::Y * a));
            w.insert_collider(
                ColliderBuilder::cuboid(a, a, a).density(density).friction(config.friction),
                Some(cube),
            );
            let pusher = w
                .insert_body(RigidBodyBuilder::kinematic_position_based().translation(Self::parking(origin)));
            w.insert_collider(
                ColliderBuilder::cuboid(config.pusher_thickness() / 2.0, a * 0.5, a * 1.2)
                    .friction(config.friction),
                Some(pusher),
            );
            stations.push(Station { origin, cube, pusher, goal: [0.0; 2], noise: [0.0; 2] });
        }
        let mut env = Self { config, world, stations };
        for i in 0..robots {
            env.reset(i, rng);
        }
        env
    }

    fn parking(origin: Vector) -> Vector {
        origin + Vector::Y * 2.0
    }

    /// The config.
    pub fn config(&self) -> &BlockPushConfig {
        &self.config
    }

    /// Robot `i`'s cube centre (x, z) from its table's centre.
    pub fn cube(&self, i: usize) -> [f32; 2] {
        let s = &self.stations[i];
        let p = self.world.of(i).bodies[s.cube].translation() - s.origin;
        [p.x, p.z]
    }

    /// Height of robot `i`'s cube centre above its table.
    pub fn cube_height(&self, i: usize) -> f32 {
        let s = &self.stations[i];
        (self.world.of(i).bodies[s.cube].translation() - s.origin).y
    }

    /// Robot `i`'s goal (x, z) from its table's centre.
    pub fn goal(&self, i: usize) -> [f32; 2] {
        self.stations[i].goal
    }

    /// Places robot `i`'s cube at rest at `cube` and sets its goal (for tests and tools).
    pub fn place(&mut self, i: usize, cube: [f32; 2], goal: [f32; 2]) {
        let s = self.stations[i];
        let a = self.config.cube_size / 2.0;
        let body = &mut self.world.of_mut(i).bodies[s.cube];
        body.set_position(Pose::from_translation(s.origin + Vector::new(cube[0], a, cube[1])), true);
        body.set_linvel(Vector::ZERO, true);
        body.set_angvel(Vector::ZERO, true);
        self.stations[i].goal = goal;
    }

    /// Whether a cube centred at `cube` (at height `height`) is in the constraint band or off
    /// the table.
    pub fn in_constraint(&self, cube: [f32; 2], height: f32) -> bool {
        let limit = self.config.table / 2.0 - self.config.edge_band;
        let keep_out = self.config.keep_out;
        cube[0].abs() > limit
            || cube[1].abs() > limit
            || height < 0.0
            || (keep_out > 0.0 && cube[0] * cube[0] + cube[1] * cube[1] < keep_out * keep_out)
    }

    fn distance(a: [f32; 2], b: [f32; 2]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    /// Writes the observation of a cube and goal in the configured format.
    pub fn render(&self, cube: [f32; 2], goal: [f32; 2], out: &mut [f32]) {
        match self.config.observation {
            BlockObservation::State => out.copy_from_slice(&[cube[0], cube[1], goal[0], goal[1]]),
            BlockObservation::Image(size) => render_image(&self.config, size, cube, goal, out),
        }
    }

    fn draw_start(&self, rng: &mut FleetRng) -> ([f32; 2], [f32; 2]) {
        let c = &self.config;
        let uniform = |rng: &mut FleetRng, h: f32| if h > 0.0 { rng.random_range(-h..=h) } else { 0.0 };
        // Outside the keep-out disc with a cube's clearance (the check leaves room for it).
        let clear = c.keep_out + c.cube_size;
        let outside =
            |p: [f32; 2]| (c.keep_out == 0.0 || Self::distance(p, [0.0, 0.0]) >= clear) && c.free_of_walls(p);
        let mut cube = [uniform(rng, c.start_region), uniform(rng, c.start_region)];
        while !outside(cube) {
            cube = [uniform(rng, c.start_region), uniform(rng, c.start_region)];
        }
        let mut goal = [uniform(rng, c.goal_region), uniform(rng, c.goal_region)];
        // Apart from the cube (given up after 100 draws, for tiny regions), never in the disc.
        for tries in 0.. {
            let apart = Self::distance(cube, goal) >= 2.0 * c.goal_tolerance;
            if outside(goal) && (apart || tries >= 100) {
                break;
            }
            goal = [uniform(rng, c.goal_region), uniform(rng, c.goal_region)];
        }
        (cube, goal)
    }

    /// Pushes the cubes of the robots with `pushes[i] = Some(action)`; the others stay.
    fn push(&mut self, pushes: &[Option<usize>]) {
        let c = &self.config;
        let a = c.cube_size / 2.0;
        let behind = a + c.gap() + c.pusher_thickness() / 2.0;
        let travel = c.gap() + c.push_distance;
        let mut starts = vec![None; self.stations.len()];
        for (i, push) in pushes.iter().enumerate() {
            let Some(k) = *push else { continue };
            let s = self.stations[i];
            let d = PUSHES[k.min(3)];
            let dir = Vector::new(d[0], 0.0, d[1]);
            let cube = self.world.of(i).bodies[s.cube].translation();
            // A push towards a wall stalls when the cube's face meets it: the pusher goes no
            // further than the cube can.
            let at = [cube.x - s.origin.x, cube.z - s.origin.z];
            let stroke = travel.min(c.gap() + c.free_travel(at, d));
            let start = Vector::new(cube.x, s.origin.y + a, cube.z) - dir * behind;
            let rotation = if d[0] == 0.0 {
                Rotation::from_rotation_y(std::f32::consts::FRAC_PI_2)
            } else {
                Rotation::IDENTITY
            };
            self.world.of_mut(i).bodies[s.pusher].set_position(Pose::from_parts(start, rotation), true);
            self.world.of_mut(i).bodies[s.cube].wake_up(true);
            starts[i] = Some((start, rotation, dir, stroke));
        }
        let sweep_steps = (travel / c.push_speed / c.dt).ceil() as usize;
        for step in 1..=sweep_steps {
            for (i, start) in starts.iter().enumerate() {
                if let Some((start, rotation, dir, stroke)) = start {
                    let along = (step as f32 * c.push_speed * c.dt).min(*stroke);
                    let s = self.stations[i];
                    self.world.of_mut(i).bodies[s.pusher]
                        .set_next_kinematic_position(Pose::from_parts(*start + *dir * along, *rotation));
                }
            }
            self.world.step();
        }
        for (i, start) in starts.iter().enumerate() {
            if start.is_some() {
                let s = self.stations[i];
                self.world.of_mut(i).bodies[s.pusher]
                    .set_position(Pose::from_translation(Self::parking(s.origin)), true);
            }
        }
        let settle_steps = (c.settle_time / c.dt).ceil() as usize;
        for _ in 0..settle_steps {
            self.world.step();
        }
    }

    /// A scratch copy with `robots` fresh robots, for offline data.
    fn scratch(&self, robots: usize, rng: &mut FleetRng) -> Self {
        Self::new(self.config.clone(), robots, rng)
    }

    /// Rolls out `policy` on `robots` scratch robots from fresh starts (or from `start`), recording
    /// states, until `transitions` are collected.
    fn collect(
        &self,
        transitions: usize,
        rollout: usize,
        rng: &mut FleetRng,
        start: impl Fn(&Self, &mut FleetRng) -> ([f32; 2], [f32; 2]),
        mut policy: impl FnMut(&Self, usize, &mut FleetRng) -> usize,
    ) -> Vec<StateTransition> {
        let robots = 32.min(transitions.max(1));
        let mut env = self.scratch(robots, rng);
        let mut steps = vec![0usize; robots];
        for i in 0..robots {
            let (cube, goal) = start(&env, rng);
            env.place(i, cube, goal);
        }
        let mut out = Vec::with_capacity(transitions);
        while out.len() < transitions {
            let before: Vec<([f32; 2], [f32; 2])> = (0..robots).map(|i| (env.cube(i), env.goal(i))).collect();
            let pushes: Vec<Option<usize>> = (0..robots).map(|i| Some(policy(&env, i, rng))).collect();
            env.push(&pushes);
            for i in 0..robots {
                let (cube, goal) = before[i];
                let next = env.cube(i);
                let constraint = env.in_constraint(next, env.cube_height(i));
                let credit = if constraint { 0 } else { env.credit(cube, next, goal) };
                steps[i] += 1;
                let done = constraint || credit == 5 || steps[i] >= rollout;
                // What the sensors reported before and after the push (labels use the truth).
                let sensed = |p: [f32; 2], rng: &mut FleetRng| match self.config.observation_noise > 0.0 {
                    true => {
                        let e = self.sensor_error(rng);
                        [p[0] + e[0], p[1] + e[1]]
                    }
                    false => p,
                };
                let (cube, next) = (sensed(cube, rng), sensed(next, rng));
                out.push(StateTransition {
                    cube,
                    goal,
                    action: pushes[i].unwrap_or(0),
                    next,
                    constraint,
                    successes: credit,
                    done,
                });
                if done {
                    steps[i] = 0;
                    let (cube, goal) = start(&env, rng);
                    env.place(i, cube, goal);
                }
            }
        }
        out.truncate(transitions);
        out
    }

    /// One draw of the error in a cube's sensed position.
    fn sensor_error(&self, rng: &mut FleetRng) -> [f32; 2] {
        let sigma = self.config.observation_noise;
        [(); 2].map(|_| sigma * rng.sample::<f32, _>(rand_distr::StandardNormal))
    }

    /// Successes a push from `before` to `after` earns towards `goal`.
    fn credit(&self, before: [f32; 2], after: [f32; 2], goal: [f32; 2]) -> u32 {
        let d = Self::distance(after, goal);
        if d < self.config.goal_tolerance {
            5
        } else if d < Self::distance(before, goal) - 0.1 * self.config.push_distance {
            1
        } else {
            0
        }
    }

    fn transition(&self, t: &StateTransition) -> Transition {
        let dims = self.spaces().observation_dims;
        let mut observation = vec![0.0; dims];
        let mut next_observation = vec![0.0; dims];
        self.render(t.cube, t.goal, &mut observation);
        self.render(t.next, t.goal, &mut next_observation);
        Transition {
            observation,
            action: vec![t.action as f32],
            next_observation,
            reward: f64::from(t.successes),
            constraint: t.constraint,
            success: t.successes == 5,
            done: t.done,
        }
    }
}

/// A transition in state form, before rendering.
#[derive(Clone, Copy, Debug)]
struct StateTransition {
    cube: [f32; 2],
    goal: [f32; 2],
    action: usize,
    next: [f32; 2],
    constraint: bool,
    successes: u32,
    done: bool,
}

/// Symmetry `k` of the square table (k in 0..8: four quarter turns, each after an optional
/// mirror image in x) applied to a point or direction.
fn symmetry(k: usize, p: [f32; 2]) -> [f32; 2] {
    let [mut x, mut z] = p;
    if k >= 4 {
        x = -x;
    }
    for _ in 0..(k % 4) {
        (x, z) = (-z, x);
    }
    [x, z]
}

impl BlockPushConfig {
    /// The symmetries of the table (as [`symmetry`] numbers them) that map its walls onto
    /// themselves: all eight without walls, the identity alone for a layout with none. Only
    /// these may augment demonstrations: another one would show pushes through walls that are
    /// not there and blocked where nothing stands.
    fn wall_symmetries(&self) -> Vec<usize> {
        let same = |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).abs() < 1e-4 && (a[1] - b[1]).abs() < 1e-4;
        (0..8)
            .filter(|&k| {
                self.walls.iter().all(|w| {
                    let centre = symmetry(k, w.centre);
                    let size = if k % 2 == 1 { [w.size[1], w.size[0]] } else { w.size };
                    self.walls.iter().any(|o| same(o.centre, centre) && same(o.size, size))
                })
            })
            .collect()
    }

    /// Whether `shifted`, a copy of `exact` moved a little, is still a push that happens on this
    /// table: both clear of every wall, and no wall within reach of either push.
    fn keeps_shift(&self, exact: &StateTransition, shifted: &StateTransition) -> bool {
        if self.walls.is_empty() {
            return true;
        }
        let d = PUSHES[exact.action];
        let reach = self.push_distance + self.cube_size;
        [exact, shifted].iter().all(|t| {
            self.free_of_walls(t.cube) && self.free_of_walls(t.next) && self.free_travel(t.cube, d) > reach
        })
    }
}

impl StateTransition {
    /// The same transition under symmetry `k` of the square table (see [`symmetry`]), shifted
    /// by `shift`.
    fn transformed(&self, k: usize, shift: [f32; 2]) -> Self {
        let map = |p: [f32; 2]| {
            let [x, z] = symmetry(k, p);
            [x + shift[0], z + shift[1]]
        };
        let [dx, dz] = symmetry(k, PUSHES[self.action]);
        let action = PUSHES
            .iter()
            .position(|p| (p[0] - dx).abs() < 0.5 && (p[1] - dz).abs() < 0.5)
            .expect("a symmetry of the square maps a push to a push");
        Self { cube: map(self.cube), goal: map(self.goal), action, next: map(self.next), ..*self }
    }
}

/// Renders the overhead image: plane 0 the cube's footprint, plane 1 the goal disc, and on a
/// table with walls plane 2 the walls, each pixel the covered share of its area.
fn render_image(config: &BlockPushConfig, size: usize, cube: [f32; 2], goal: [f32; 2], out: &mut [f32]) {
    let half = config.table / 2.0;
    let px = config.table / size as f32;
    let a = config.cube_size / 2.0;
    // The length of [c − h, c + h] inside [lo, hi].
    let covered = |lo: f32, hi: f32, c: f32, h: f32| ((c + h).min(hi) - (c - h).max(lo)).max(0.0);
    let overlap = |lo: f32, hi: f32, c: f32| covered(lo, hi, c, a);
    let (cube_plane, rest) = out.split_at_mut(size * size);
    let (goal_plane, wall_plane) = rest.split_at_mut(size * size);
    if !config.walls.is_empty() {
        for row in 0..size {
            let z0 = -half + row as f32 * px;
            for col in 0..size {
                let x0 = -half + col as f32 * px;
                let area: f32 = config
                    .walls
                    .iter()
                    .map(|w| {
                        covered(x0, x0 + px, w.centre[0], w.size[0] / 2.0)
                            * covered(z0, z0 + px, w.centre[1], w.size[1] / 2.0)
                    })
                    .sum();
                wall_plane[row * size + col] = (area / (px * px)).min(1.0);
            }
        }
    }
    const SUB: usize = 4;
    for row in 0..size {
        let z0 = -half + row as f32 * px;
        let oz = overlap(z0, z0 + px, cube[1]);
        for col in 0..size {
            let x0 = -half + col as f32 * px;
            cube_plane[row * size + col] = overlap(x0, x0 + px, cube[0]) * oz / (px * px);
            let mut inside = 0;
            for sz in 0..SUB {
                for sx in 0..SUB {
                    let x = x0 + (sx as f32 + 0.5) * px / SUB as f32;
                    let z = z0 + (sz as f32 + 0.5) * px / SUB as f32;
                    if (x - goal[0]).powi(2) + (z - goal[1]).powi(2) <= config.goal_tolerance.powi(2) {
                        inside += 1;
                    }
                }
            }
            goal_plane[row * size + col] = inside as f32 / (SUB * SUB) as f32;
        }
    }
}

impl Environment for BlockPush {
    fn spaces(&self) -> Spaces {
        let (observation_dims, image) = match self.config.observation {
            BlockObservation::State => (4, None),
            BlockObservation::Image(size) => {
                let channels = if self.config.walls.is_empty() { 2 } else { 3 };
                let shape = ImageShape { channels, height: size, width: size };
                (shape.len(), Some(shape))
            }
        };
        Spaces { observation_dims, image, action: ActionSpace::Discrete { n: 4 } }
    }

    fn robots(&self) -> usize {
        self.stations.len()
    }

    fn horizon(&self) -> u32 {
        self.config.horizon
    }

    fn observe(&self, i: usize, observation: &mut [f32]) {
        let ([x, z], [dx, dz]) = (self.cube(i), self.stations[i].noise);
        self.render([x + dx, z + dz], self.goal(i), observation);
    }

    fn constraint(&self, i: usize) -> bool {
        self.in_constraint(self.cube(i), self.cube_height(i))
    }

    fn step(&mut self, actions: &Batch, moving: &[bool], rng: &mut FleetRng, moved: &mut [Moved]) {
        let before: Vec<[f32; 2]> = (0..self.stations.len()).map(|i| self.cube(i)).collect();
        let pushes: Vec<Option<usize>> = (0..self.stations.len())
            .map(|i| moving[i].then(|| actions.row(i)[0].round().clamp(0.0, 3.0) as usize))
            .collect();
        self.push(&pushes);
        for i in 0..self.stations.len() {
            if !moving[i] {
                continue;
            }
            let after = self.cube(i);
            let credit =
                if self.constraint(i) { 0 } else { self.credit(before[i], after, self.stations[i].goal) };
            moved[i] = Moved { success: credit == 5, successes: credit, reward: f64::from(credit) };
        }
        if self.config.observation_noise > 0.0 {
            for i in 0..self.stations.len() {
                self.stations[i].noise = self.sensor_error(rng);
            }
        }
    }

    fn reset(&mut self, i: usize, rng: &mut FleetRng) {
        let (cube, goal) = self.draw_start(rng);
        self.place(i, cube, goal);
    }

    /// The overhead view of the paper's setup: the table with its red band (and the keep-out
    /// disc), the goal with its tolerance, the cube as it lies. Screen up is −z, as in the
    /// overhead image (row 0 is the table's −z edge).
    fn draw(&self, i: usize) -> Option<Drawing> {
        let c = &self.config;
        let half = c.table / 2.0;
        let inner = c.table - 2.0 * c.edge_band;
        let [x, z] = self.cube(i);
        let [gx, gz] = self.goal(i);
        let s = &self.stations[i];
        let heading = self.world.of(i).bodies[s.cube].rotation() * Vector::X;
        let mut top = View::new("overhead", [-half, half], [-half, half])
            .rect([0.0, 0.0], [c.table, c.table], 0.0, Role::Constraint)
            .rect([0.0, 0.0], [inner, inner], 0.0, Role::Surface);
        if c.keep_out > 0.0 {
            top = top.circle([0.0, 0.0], c.keep_out, Role::Constraint);
        }
        for wall in &c.walls {
            top = top.rect([wall.centre[0], -wall.centre[1]], wall.size, 0.0, Role::Obstacle);
        }
        let top = top.circle([gx, -gz], c.goal_tolerance, Role::Goal).rect(
            [x, -z],
            [c.cube_size, c.cube_size],
            (-heading.z).atan2(heading.x),
            Role::Body,
        );
        Some(Drawing::from(top))
    }

    /// The arrow keys push the cube the way they point on the overhead view.
    fn keys(&self) -> Vec<ActionKey> {
        vec![
            ActionKey::new("ArrowRight", "push +x (right)", vec![0.0]),
            ActionKey::new("ArrowLeft", "push −x (left)", vec![1.0]),
            ActionKey::new("ArrowDown", "push +z (down)", vec![2.0]),
            ActionKey::new("ArrowUp", "push −z (up)", vec![3.0]),
        ]
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        let robots: Vec<([f32; 2], [f32; 2])> = self.stations.iter().map(|r| (r.goal, r.noise)).collect();
        Ok(self.world.save_state(&robots))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        let saved: Vec<([f32; 2], [f32; 2])> = self.world.restore_state(state, self.stations.len())?;
        for (r, saved) in self.stations.iter_mut().zip(saved) {
            (r.goal, r.noise) = saved;
        }
        Ok(())
    }
}

impl Supervisor<BlockPush> for BlockPushSupervisor {
    fn act(&mut self, env: &BlockPush, i: usize, rng: &mut FleetRng, action: &mut [f32]) {
        action[0] = self.choose(env.cube(i), env.goal(i), rng) as f32;
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // nothing changes between calls
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

impl BlockPush {
    /// Offline task demonstrations: the supervisor from fresh starts.
    pub fn task_demos(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let copies = self.config.augmentations as usize;
        let base = transitions.div_ceil(copies);
        let supervisor = BlockPushSupervisor::for_table(&self.config);
        let demos = self.collect(
            base,
            self.config.horizon as usize,
            rng,
            |env, rng| env.draw_start(rng),
            |env, i, rng| supervisor.choose(env.cube(i), env.goal(i), rng),
        );
        // Copies under the symmetries of the table and its walls first, then shifted ones; a
        // shift that would bring a wall into play keeps the copy where it was.
        let symmetries = self.config.wall_symmetries();
        let shift = self.config.cube_size * 0.2;
        let mut out = Vec::with_capacity(base * copies);
        for t in &demos {
            for k in 0..copies {
                let symmetry = symmetries[k % symmetries.len()];
                let exact = t.transformed(symmetry, [0.0, 0.0]);
                let copy = if k < symmetries.len() {
                    exact
                } else {
                    let offset = [rng.random_range(-shift..=shift), rng.random_range(-shift..=shift)];
                    let shifted = t.transformed(symmetry, offset);
                    if self.config.keeps_shift(&exact, &shifted) { shifted } else { exact }
                };
                out.push(self.transition(&copy));
            }
        }
        out.truncate(transitions);
        out
    }

    /// Offline constraint data: transitions labelled with c of their next state.
    pub fn constraint_data(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let limit = self.config.table / 2.0 - self.config.edge_band;
        let goal_region = self.config.goal_region;
        let data = self.collect(
            transitions,
            10,
            rng,
            |_, rng| {
                let r = limit - 0.01;
                let g = goal_region;
                (
                    [rng.random_range(-r..=r), rng.random_range(-r..=r)],
                    [rng.random_range(-g..=g), rng.random_range(-g..=g)],
                )
            },
            |_, _, rng| rng.random_range(0..4),
        );
        data.iter().map(|t| self.transition(t)).collect()
    }
}

impl NamedEnvironment for BlockPush {
    const NAME: &'static str = "BlockPush";
    type Config = BlockPushConfig;

    fn check(config: &BlockPushConfig, _scene_dir: &Path) -> Result<BlockPushConfig, ConfigError> {
        config.check()?;
        Ok(config.clone())
    }

    fn from_config(config: &BlockPushConfig, robots: usize, rng: &mut FleetRng) -> Self {
        BlockPush::new(config.clone(), robots, rng)
    }

    fn supervisor(config: &BlockPushConfig, _env: &Self) -> Box<dyn Supervisor<Self>> {
        Box::new(BlockPushSupervisor::for_table(config))
    }

    fn expert(config: &BlockPushConfig) -> Option<ExpertFn> {
        match config.observation {
            BlockObservation::State if !config.walls.is_empty() => {
                let planner = BlockPushSupervisor::for_table(config);
                Some(Box::new(move |obs: &[f32], out: &mut [f32]| {
                    out[0] = planner.best([obs[0], obs[1]], [obs[2], obs[3]]) as f32;
                }))
            }
            BlockObservation::State => Some(Box::new(|obs: &[f32], out: &mut [f32]| {
                out[0] = push_toward([obs[0], obs[1]], [obs[2], obs[3]]) as f32;
            })),
            BlockObservation::Image(_) => None,
        }
    }

    fn demonstrations(
        _config: &BlockPushConfig,
        env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        env.task_demos(transitions, rng)
    }

    fn constraint_data(
        _config: &BlockPushConfig,
        env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        env.constraint_data(transitions, rng)
    }
}

#[cfg(test)]
mod tests;
