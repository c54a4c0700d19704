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
//! stalls at contact, and the supervisor plans its way around them. A push earns the paper's
//! credit as its reward: 1 for one that brings the cube closer to the goal, 5 for reaching it
//! (within `goal_tolerance`), which ends the episode; the soft reset then places a fresh cube and
//! goal. `successes` counts the goals reached (completed tasks), or with `successes: Credit` the
//! credit itself, as the paper scores its 4-robot physical setup.
//!
//! Observations are either the state `[cube x, cube z, goal x, goal z]` in metres from the table's
//! centre, or an overhead image of the table (two planes, cube and goal, and a third for the
//! walls where there are any, rendered with area coverage so sub-pixel positions show), for the
//! CNN classifier.

mod config;
mod drawing;
mod offline;
mod supervisor;

use fleet_framework::drawing::{ActionKey, Drawing, Role, View};
use fleet_framework::prelude::*;
use fleet_framework::{ConfigError, ExpertFn, ImageShape};
use rand::Rng;
use rapier3d::prelude::*;

use crate::physics::FleetWorld;
pub use config::{BlockObservation, BlockPushConfig, BlockSuccesses, BlockSupervisorConfig, Wall};
pub use supervisor::{BlockPushSupervisor, push_toward};

/// The four pushes, by action index: the direction the cube is pushed, in table (x, z).
pub const PUSHES: [[f32; 2]; 4] = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]];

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
        let mut world = FleetWorld::split(robots, config.table.get() * 3.0, config.dt.get(), per_world);
        let half = config.table.get() / 2.0;
        let a = config.cube_size.get() / 2.0;
        let density = config.cube_mass.get() / config.cube_size.get().powi(3);
        let mut stations = Vec::with_capacity(robots);
        for i in 0..robots {
            let origin = world.origin(i);
            let w = world.of_mut(i);
            let table = ColliderBuilder::cuboid(half, 0.025, half)
                .translation(origin - Vector::Y * 0.025)
                .friction(config.friction.get());
            w.insert_collider(table, None);
            for wall in &config.walls {
                let [cx, cz] = wall.centre;
                let collider = ColliderBuilder::cuboid(wall.size[0] / 2.0, a, wall.size[1] / 2.0)
                    .translation(origin + Vector::new(cx, a, cz))
                    .friction(config.friction.get());
                w.insert_collider(collider, None);
            }
            let cube = w.insert_body(RigidBodyBuilder::dynamic().translation(origin + Vector::Y * a));
            w.insert_collider(
                ColliderBuilder::cuboid(a, a, a).density(density).friction(config.friction.get()),
                Some(cube),
            );
            let pusher = w
                .insert_body(RigidBodyBuilder::kinematic_position_based().translation(Self::parking(origin)));
            w.insert_collider(
                ColliderBuilder::cuboid(config.pusher_thickness() / 2.0, a * 0.5, a * 1.2)
                    .friction(config.friction.get()),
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
        let a = self.config.cube_size.get() / 2.0;
        let body = &mut self.world.of_mut(i).bodies[s.cube];
        body.set_position(Pose::from_translation(s.origin + Vector::new(cube[0], a, cube[1])), true);
        body.set_linvel(Vector::ZERO, true);
        body.set_angvel(Vector::ZERO, true);
        self.stations[i].goal = goal;
    }

    /// Whether a cube centred at `cube` (at height `height`) is in the constraint band or off
    /// the table.
    pub fn in_constraint(&self, cube: [f32; 2], height: f32) -> bool {
        let limit = self.config.table.get() / 2.0 - self.config.edge_band.get();
        let keep_out = self.config.keep_out.get();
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
        let clear = c.keep_out.get() + c.cube_size.get();
        let outside = |p: [f32; 2]| {
            (c.keep_out.get() == 0.0 || Self::distance(p, [0.0, 0.0]) >= clear) && c.free_of_walls(p)
        };
        let mut cube = [uniform(rng, c.start_region.get()), uniform(rng, c.start_region.get())];
        while !outside(cube) {
            cube = [uniform(rng, c.start_region.get()), uniform(rng, c.start_region.get())];
        }
        let mut goal = [uniform(rng, c.goal_region.get()), uniform(rng, c.goal_region.get())];
        // Apart from the cube (given up after 100 draws, for tiny regions), never in the disc.
        for tries in 0.. {
            let apart = Self::distance(cube, goal) >= 2.0 * c.goal_tolerance.get();
            if outside(goal) && (apart || tries >= 100) {
                break;
            }
            goal = [uniform(rng, c.goal_region.get()), uniform(rng, c.goal_region.get())];
        }
        (cube, goal)
    }

    /// Pushes the cubes of the robots with `pushes[i] = Some(action)`; the others stay.
    fn push(&mut self, pushes: &[Option<usize>]) {
        let c = &self.config;
        let a = c.cube_size.get() / 2.0;
        let behind = a + c.gap() + c.pusher_thickness() / 2.0;
        let travel = c.gap() + c.push_distance.get();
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
        let sweep_steps = (travel / c.push_speed.get() / c.dt.get()).ceil() as usize;
        for step in 1..=sweep_steps {
            for (i, start) in starts.iter().enumerate() {
                if let Some((start, rotation, dir, stroke)) = start {
                    let along = (step as f32 * c.push_speed.get() * c.dt.get()).min(*stroke);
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
        let settle_steps = (c.settle_time.get() / c.dt.get()).ceil() as usize;
        for _ in 0..settle_steps {
            self.world.step();
        }
    }

    /// A scratch copy with `robots` fresh robots, for offline data.
    fn scratch(&self, robots: usize, rng: &mut FleetRng) -> Self {
        Self::new(self.config.clone(), robots, rng)
    }

    /// One draw of the error in a cube's sensed position.
    fn sensor_error(&self, rng: &mut FleetRng) -> [f32; 2] {
        let sigma = self.config.observation_noise.get();
        [(); 2].map(|_| sigma * rng.sample::<f32, _>(rand_distr::StandardNormal))
    }

    /// Successes a push from `before` to `after` earns towards `goal`.
    fn credit(&self, before: [f32; 2], after: [f32; 2], goal: [f32; 2]) -> u32 {
        let d = Self::distance(after, goal);
        if d < self.config.goal_tolerance.get() {
            5
        } else if d < Self::distance(before, goal) - 0.1 * self.config.push_distance.get() {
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
        let reach = self.push_distance.get() + self.cube_size.get();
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
    let half = config.table.get() / 2.0;
    let px = config.table.get() / size as f32;
    let a = config.cube_size.get() / 2.0;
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
                    if (x - goal[0]).powi(2) + (z - goal[1]).powi(2) <= config.goal_tolerance.get().powi(2) {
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
        self.config.horizon.get()
    }

    fn success_unit(&self) -> &'static str {
        match self.config.successes {
            BlockSuccesses::Completions => "completed tasks",
            BlockSuccesses::Credit => "credit points (1 per closer push, 5 per goal)",
        }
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
            let successes = match self.config.successes {
                BlockSuccesses::Completions => u32::from(credit == 5),
                BlockSuccesses::Credit => credit,
            };
            moved[i] = Moved { success: credit == 5, successes, reward: f64::from(credit) };
        }
        if self.config.observation_noise.get() > 0.0 {
            for i in 0..self.stations.len() {
                self.stations[i].noise = self.sensor_error(rng);
            }
        }
    }

    fn reset(&mut self, i: usize, rng: &mut FleetRng) {
        let (cube, goal) = self.draw_start(rng);
        self.place(i, cube, goal);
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

    /// See `drawing.rs`.
    fn view(&self) -> Option<&dyn Drawable> {
        Some(self)
    }
}

impl Named<Environments> for BlockPush {
    const NAME: &'static str = "BlockPush";
    type Config = BlockPushConfig;

    fn check(config: &BlockPushConfig, _scene: &SceneContext<'_>) -> Result<BlockPushConfig, ConfigError> {
        config.check()?;
        Ok(config.clone())
    }
}

impl NamedEnvironment for BlockPush {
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
