//! Ball balancing on rapier3d: a ball rolls on a square plate that two joint motors tilt about
//! the x and z axes; the task is to bring the ball to a goal on the plate and hold it there.
//!
//! The plate hangs on a joint to a fixed base with its three translations and its yaw locked;
//! position motors drive its two tilts to targets that the action moves: the action is the pair
//! of target tilt *rates*, in [−1, 1] × `max_rate`. Tilts are written as the direction the ball
//! rolls: tilt (τx, τz) makes a resting ball accelerate by about (5/7)·g·sin τ along each axis.
//!
//! Observation: `[ball x, ball z, ball ẋ, ball ż, τx, τz, goal x, goal z]`, positions in the
//! plate's frame from its centre. The constraint is the ball leaving the plate. The reward is
//! dense, `1 − distance / (plate / 2)` (at least 0); success is goal-conditioned: the ball within
//! `goal_tolerance` of the goal and slower than `hold_speed` for `hold_steps` steps in a row —
//! the environment Fleet-ThriftyDAgger's goal critic is compared on. The supervisor is a PD
//! controller on the ball's position that commands the tilt its acceleration needs.

use fleet_framework::drawing::{ActionKey, Drawing, Role, View};
use fleet_framework::prelude::*;
use fleet_framework::{ConfigError, ExpertFn};

use rand::Rng;
use rapier3d::prelude::*;

use crate::physics::FleetWorld;

mod config;
mod drawing;
mod offline;
mod supervisor;

pub use config::BallBalanceConfig;
pub use supervisor::BallBalanceSupervisor;

#[derive(Clone, Copy, Debug)]
struct Table {
    origin: Vector,
    plate: RigidBodyHandle,
    ball: RigidBodyHandle,
    joint: ImpulseJointHandle,
    tilt: [f32; 2],
    goal: [f32; 2],
    held: u32,
}

/// The ball-balancing environment: a plate and ball per robot in one rapier world.
pub struct BallBalance {
    config: BallBalanceConfig,
    world: FleetWorld,
    tables: Vec<Table>,
}

const PLATE_HEIGHT: f32 = 0.5;
const PLATE_THICKNESS: f32 = 0.01;

impl BallBalance {
    /// `robots` plates with balls at fresh positions and goals from `rng`.
    ///
    /// The config must have passed [`BallBalanceConfig::check`].
    pub fn new(config: BallBalanceConfig, robots: usize, rng: &mut FleetRng) -> Self {
        let mut world = FleetWorld::new(robots, config.plate.get() * 3.0, config.dt.get());
        let half = config.plate.get() / 2.0;
        let mut tables = Vec::with_capacity(robots);
        for i in 0..robots {
            let origin = world.origin(i) + Vector::Y * PLATE_HEIGHT;
            let w = world.of_mut(i);
            let base = w.insert_body(RigidBodyBuilder::fixed().translation(origin));
            let plate = w.insert_body(RigidBodyBuilder::dynamic().translation(origin).can_sleep(false));
            let plate_density =
                config.plate_mass.get() / (config.plate.get() * config.plate.get() * 2.0 * PLATE_THICKNESS);
            w.insert_collider(
                ColliderBuilder::cuboid(half, PLATE_THICKNESS, half)
                    .density(plate_density)
                    .friction(config.friction.get()),
                Some(plate),
            );
            let joint = GenericJointBuilder::new(JointAxesMask::LIN_AXES | JointAxesMask::ANG_Y)
                .motor_position(
                    JointAxis::AngX,
                    0.0,
                    config.motor_stiffness.get(),
                    config.motor_damping.get(),
                )
                .motor_position(
                    JointAxis::AngZ,
                    0.0,
                    config.motor_stiffness.get(),
                    config.motor_damping.get(),
                )
                .contacts_enabled(false);
            let joint = w.insert_impulse_joint(base, plate, joint);
            let ball = w.insert_body(RigidBodyBuilder::dynamic().can_sleep(false));
            let ball_density = config.ball_mass.get()
                / (4.0 / 3.0 * std::f32::consts::PI * config.ball_radius.get().powi(3));
            w.insert_collider(
                ColliderBuilder::ball(config.ball_radius.get())
                    .density(ball_density)
                    .friction(config.friction.get()),
                Some(ball),
            );
            tables.push(Table { origin, plate, ball, joint, tilt: [0.0; 2], goal: [0.0; 2], held: 0 });
        }
        let mut env = Self { config, world, tables };
        for i in 0..robots {
            env.reset(i, rng);
        }
        env
    }

    /// The config.
    pub fn config(&self) -> &BallBalanceConfig {
        &self.config
    }

    /// The plate's tilt targets (τx, τz) of robot `i`.
    pub fn tilt(&self, i: usize) -> [f32; 2] {
        self.tables[i].tilt
    }

    /// Robot `i`'s goal on the plate.
    pub fn goal(&self, i: usize) -> [f32; 2] {
        self.tables[i].goal
    }

    /// Robot `i`'s ball position and velocity in the plate's frame: `[x, z, ẋ, ż]`, and its
    /// height above the plate's surface.
    pub fn ball(&self, i: usize) -> ([f32; 4], f32) {
        let t = &self.tables[i];
        let plate = &self.world.of(i).bodies[t.plate];
        let ball = &self.world.of(i).bodies[t.ball];
        let inverse = plate.rotation().inverse();
        let p = inverse * (ball.translation() - plate.translation());
        let v = inverse * (ball.linvel() - plate.linvel());
        ([p.x, p.z, v.x, v.z], p.y - PLATE_THICKNESS - self.config.ball_radius.get())
    }

    /// Places robot `i` with a level plate, the ball at rest at `ball` and goal `goal`.
    pub fn place(&mut self, i: usize, ball: [f32; 2], goal: [f32; 2]) {
        let t = self.tables[i];
        let r = self.config.ball_radius.get();
        let bodies = &mut self.world.of_mut(i).bodies;
        let plate = &mut bodies[t.plate];
        plate.set_position(Pose::from_translation(t.origin), true);
        plate.set_linvel(Vector::ZERO, true);
        plate.set_angvel(Vector::ZERO, true);
        let b = &mut bodies[t.ball];
        b.set_position(
            Pose::from_translation(t.origin + Vector::new(ball[0], PLATE_THICKNESS + r, ball[1])),
            true,
        );
        b.set_linvel(Vector::ZERO, true);
        b.set_angvel(Vector::ZERO, true);
        self.tables[i].tilt = [0.0; 2];
        self.tables[i].goal = goal;
        self.tables[i].held = 0;
        self.set_motors(i);
    }

    fn set_motors(&mut self, i: usize) {
        let t = self.tables[i];
        let c = &self.config;
        if let Some(joint) = self.world.of_mut(i).impulse_joints.get_mut(t.joint, true) {
            joint.data.set_motor_position(
                JointAxis::AngX,
                t.tilt[1],
                c.motor_stiffness.get(),
                c.motor_damping.get(),
            );
            joint.data.set_motor_position(
                JointAxis::AngZ,
                -t.tilt[0],
                c.motor_stiffness.get(),
                c.motor_damping.get(),
            );
        }
    }

    /// Whether a ball at `p` (plate frame) and `height` above the plate is off it.
    fn off_plate(&self, p: [f32; 4], height: f32) -> bool {
        let half = self.config.plate.get() / 2.0;
        p[0].abs() > half || p[1].abs() > half || height < -self.config.ball_radius.get()
    }

    fn observation(&self, i: usize, out: &mut [f32]) {
        let (b, _) = self.ball(i);
        let t = &self.tables[i];
        out.copy_from_slice(&[b[0], b[1], b[2], b[3], t.tilt[0], t.tilt[1], t.goal[0], t.goal[1]]);
    }

    fn draw_start(&self, rng: &mut FleetRng) -> ([f32; 2], [f32; 2]) {
        let c = &self.config;
        let uniform = |rng: &mut FleetRng, h: f32| if h > 0.0 { rng.random_range(-h..=h) } else { 0.0 };
        (
            [uniform(rng, c.start_region.get()), uniform(rng, c.start_region.get())],
            [uniform(rng, c.goal_region.get()), uniform(rng, c.goal_region.get())],
        )
    }
}

/// `[ball x, ball z, ball ẋ, ball ż, τx, τz, goal x, goal z]`.
const OBSERVATION_DIMS: usize = 8;

/// A table's state that changes as the fleet runs: tilt, goal, steps held at the goal.
type TableState = ([f32; 2], [f32; 2], u32);

impl Environment for BallBalance {
    fn spaces(&self) -> Spaces {
        Spaces {
            observation_dims: OBSERVATION_DIMS,
            image: None,
            action: ActionSpace::Continuous { low: vec![-1.0; 2], high: vec![1.0; 2] },
        }
    }

    fn robots(&self) -> usize {
        self.tables.len()
    }

    fn horizon(&self) -> u32 {
        self.config.horizon.get()
    }

    fn observe(&self, i: usize, observation: &mut [f32]) {
        self.observation(i, observation);
    }

    fn constraint(&self, i: usize) -> bool {
        let (b, height) = self.ball(i);
        self.off_plate(b, height)
    }

    fn step(&mut self, actions: &Batch, moving: &[bool], _rng: &mut FleetRng, moved: &mut [Moved]) {
        let period = self.config.period();
        for (i, &moves) in moving.iter().enumerate() {
            let t = self.tables[i];
            if moves {
                let c = &self.config;
                for (tilt, a) in self.tables[i].tilt.iter_mut().zip(actions.row(i)) {
                    *tilt = (*tilt + a.clamp(-1.0, 1.0) * c.max_rate.get() * period)
                        .clamp(-c.max_tilt.get(), c.max_tilt.get());
                }
                self.set_motors(i);
            } else {
                self.world.hold(i, &[t.plate, t.ball]);
            }
        }
        for _ in 0..self.config.substeps.get() {
            self.world.step();
        }
        self.world.release();
        let half = self.config.plate.get() / 2.0;
        for i in 0..self.tables.len() {
            if !moving[i] {
                continue;
            }
            let (b, height) = self.ball(i);
            if self.off_plate(b, height) {
                moved[i] = Moved::default();
                continue;
            }
            let goal = self.tables[i].goal;
            let distance = ((b[0] - goal[0]).powi(2) + (b[1] - goal[1]).powi(2)).sqrt();
            let speed = (b[2] * b[2] + b[3] * b[3]).sqrt();
            let t = &mut self.tables[i];
            t.held = if distance < self.config.goal_tolerance.get() && speed < self.config.hold_speed.get() {
                t.held + 1
            } else {
                0
            };
            let success = t.held >= self.config.hold_steps.get();
            let reward = f64::from((1.0 - distance / half).max(0.0));
            moved[i] = Moved { success, successes: u32::from(success), reward };
        }
    }

    fn reset(&mut self, i: usize, rng: &mut FleetRng) {
        let (ball, goal) = self.draw_start(rng);
        self.place(i, ball, goal);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        let robots: Vec<TableState> = self.tables.iter().map(|r| (r.tilt, r.goal, r.held)).collect();
        Ok(self.world.save_state(&robots))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        let saved: Vec<TableState> = self.world.restore_state(state, self.tables.len())?;
        for (r, saved) in self.tables.iter_mut().zip(saved) {
            (r.tilt, r.goal, r.held) = saved;
        }
        Ok(())
    }

    /// See `drawing.rs`.
    fn view(&self) -> Option<&dyn Drawable> {
        Some(self)
    }
}

impl Named<Environments> for BallBalance {
    const NAME: &'static str = "BallBalance";
    type Config = BallBalanceConfig;

    fn check(
        config: &BallBalanceConfig,
        _scene: &SceneContext<'_>,
    ) -> Result<BallBalanceConfig, ConfigError> {
        config.check()?;
        Ok(config.clone())
    }
}

impl NamedEnvironment for BallBalance {
    fn from_config(config: &BallBalanceConfig, robots: usize, rng: &mut FleetRng) -> Self {
        BallBalance::new(config.clone(), robots, rng)
    }

    fn supervisor(config: &BallBalanceConfig, _env: &Self) -> Box<dyn Supervisor<Self>> {
        Box::new(BallBalanceSupervisor::new(config))
    }

    fn expert(config: &BallBalanceConfig) -> Option<ExpertFn> {
        let supervisor = BallBalanceSupervisor::new(config);
        Some(Box::new(move |obs: &[f32], out: &mut [f32]| supervisor.action(obs, out)))
    }

    fn demonstrations(
        _config: &BallBalanceConfig,
        env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        env.task_demos(transitions, rng)
    }

    fn constraint_data(
        _config: &BallBalanceConfig,
        env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        env.constraint_data(transitions, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::{NonNegative, Positive, rng};

    fn env(robots: usize) -> (BallBalance, FleetRng) {
        let mut r = rng::stream(11, "test");
        (BallBalance::new(BallBalanceConfig::default(), robots, &mut r), r)
    }

    fn run(
        e: &mut BallBalance,
        r: &mut FleetRng,
        steps: u32,
        policy: impl Fn(&[f32], &mut FleetRng, &mut [f32]),
    ) -> (usize, usize) {
        let n = e.robots();
        let mut active = vec![true; n];
        let (mut successes, mut violations) = (0, 0);
        let mut actions = Batch::zeros(n, 2);
        let mut obs = vec![0.0; 8];
        let mut moved = vec![Moved::default(); n];
        for _ in 0..steps {
            for i in 0..n {
                e.observe(i, &mut obs);
                policy(&obs, r, actions.row_mut(i));
            }
            e.step(&actions, &active, r, &mut moved);
            for i in 0..n {
                if !active[i] {
                    continue;
                }
                if moved[i].success {
                    successes += 1;
                    active[i] = false;
                } else if e.constraint(i) {
                    violations += 1;
                    active[i] = false;
                }
            }
        }
        (successes, violations)
    }

    #[test]
    fn a_ball_on_a_level_plate_stays_and_a_tilt_rolls_it_downhill() {
        let (mut e, mut r) = env(1);
        e.place(0, [0.05, -0.05], [0.0, 0.0]);
        run(&mut e, &mut r, 50, |_, _, a| a.fill(0.0));
        let (b, height) = e.ball(0);
        assert!((b[0] - 0.05).abs() < 2e-3 && (b[1] + 0.05).abs() < 2e-3, "rests: {b:?}");
        assert!(height.abs() < 2e-3, "on the surface: {height}");
        // Tilt towards +x for 0.1 s, then hold: the ball rolls towards +x.
        run(&mut e, &mut r, 5, |_, _, a| a.copy_from_slice(&[1.0, 0.0]));
        run(&mut e, &mut r, 10, |_, _, a| a.fill(0.0));
        let (after, _) = e.ball(0);
        assert!(after[0] > 0.055 && after[2] > 0.05 && (after[1] + 0.05).abs() < 5e-3, "{after:?}");
        let tilt = e.tilt(0);
        assert!((tilt[0] - 0.1).abs() < 1e-5 && tilt[1] == 0.0, "{tilt:?}");
    }

    #[test]
    fn the_pd_supervisor_reaches_and_holds_the_goal_and_random_tilts_do_not() {
        let (mut e, mut r) = env(40);
        let sup = BallBalanceSupervisor::new(e.config());
        let (ok, violations) = run(&mut e, &mut r, 200, |o, _, a| sup.action(o, a));
        assert!(ok >= 38 && violations == 0, "PD: {ok} successes, {violations} violations");
        for i in 0..40 {
            e.reset(i, &mut r);
        }
        let (ok, violations) = run(&mut e, &mut r, 200, |_, r, a| {
            for v in a.iter_mut() {
                *v = r.random_range(-1.0..=1.0);
            }
        });
        assert!(ok <= 4, "random: {ok} successes, {violations} violations");
    }

    #[test]
    fn held_robots_do_not_move_and_runs_are_deterministic() {
        let go = || {
            let (mut e, mut r) = env(3);
            e.place(1, [0.1, 0.1], [0.0, 0.0]);
            let held = e.ball(1);
            run(&mut e, &mut r, 1, |_, _, a| a.copy_from_slice(&[1.0, -1.0]));
            let mut actions = Batch::zeros(3, 2);
            actions.row_mut(0).copy_from_slice(&[0.5, 0.5]);
            let mut moved = vec![Moved::default(); 3];
            let before = e.ball(1);
            for _ in 0..20 {
                e.step(&actions, &[true, false, true], &mut r, &mut moved);
            }
            assert_eq!(e.ball(1), before, "a robot that does not move keeps its state");
            assert_ne!(held, before);
            (0..3).flat_map(|i| e.ball(i).0).collect::<Vec<f32>>()
        };
        assert_eq!(go(), go());
    }

    #[test]
    fn resets_level_the_plate_and_draw_ball_and_goal_from_their_regions() {
        let (mut e, mut r) = env(1);
        run(&mut e, &mut r, 30, |_, _, a| a.copy_from_slice(&[1.0, -1.0]));
        for _ in 0..100 {
            e.reset(0, &mut r);
            let (b, height) = e.ball(0);
            assert!(b[0].abs() <= 0.15 + 1e-4 && b[1].abs() <= 0.15 + 1e-4 && height.abs() < 1e-4, "{b:?}");
            assert_eq!(e.tilt(0), [0.0, 0.0]);
            let g = e.goal(0);
            assert!(g[0].abs() <= 0.15 && g[1].abs() <= 0.15 && !e.constraint(0));
        }
    }

    #[test]
    fn bad_layouts_are_rejected_naming_the_field() {
        let refused = |text: &str| ron::from_str::<BallBalanceConfig>(text).expect_err(text).to_string();
        assert!(refused("(ball_mass: -1.0)").contains("expected a finite number > 0, got -1"));
        assert!(refused("(dt: 0.0)").contains("expected a finite number > 0, got 0"));
        assert!(refused("(friction: -0.5)").contains("expected a finite number ≥ 0, got -0.5"));
        let bad = |c: BallBalanceConfig| c.check().expect_err("invalid").field;
        assert_eq!(
            bad(BallBalanceConfig { goal_region: NonNegative::of(0.29), ..Default::default() }),
            "goal_region"
        );
        assert_eq!(bad(BallBalanceConfig { max_tilt: Positive::of(0.6), ..Default::default() }), "max_tilt");
    }
}
