//! Cartpole on rapier3d: a cart on a rail (a prismatic joint) with a pole on a hinge (a revolute
//! joint); the action is the force on the cart.
//!
//! State and observation: `[x, ẋ, θ, θ̇]`, with θ the pole's angle from upright, positive
//! towards +x. The constraint is the pole falling past `angle_limit` or the cart leaving the rail
//! (|x| > `rail`). The reward is dense, `1 − ½(θ/angle_limit)² − ½(x/rail)²` per step, and
//! success is the paper's definition for its locomotion tasks: reaching the horizon without a
//! violation with a return of at least `success_share` of the supervisor's. The supervisor is LQR
//! on the model linearized about upright (a rigid rod on a cart), discretized with the control
//! period, its gain from the discrete Riccati equation.

use fleet_framework::drawing::{ActionKey, Drawing, Role, View};
use fleet_framework::prelude::*;
use fleet_framework::rng;
use fleet_framework::{ConfigError, ExpertFn};
use rand::Rng;
use rapier3d::prelude::*;

use crate::physics::FleetWorld;

mod lqr;

pub use lqr::{M4, discretize, lqr_gain};

mod config;
mod drawing;
mod offline;
mod supervisor;

pub use config::CartpoleConfig;
pub use supervisor::CartpoleSupervisor;

#[derive(Clone, Copy, Debug)]
struct Rig {
    origin: Vector,
    cart: RigidBodyHandle,
    pole: RigidBodyHandle,
    steps: u32,
    episode_return: f64,
    /// The sensors' error of this step's observation.
    noise: [f32; 4],
}

/// The cartpole environment: a cart and pole per robot in one rapier world.
pub struct Cartpole {
    config: CartpoleConfig,
    world: FleetWorld,
    rigs: Vec<Rig>,
    success_return: f64,
}

const RAIL_HEIGHT: f32 = 1.0;

impl Cartpole {
    /// `robots` cartpoles in fresh states from `rng`. The supervisor's mean return, which success
    /// is measured against, is computed by rolling it out on a scratch fleet.
    ///
    /// The config must have passed [`CartpoleConfig::check`].
    pub fn new(config: CartpoleConfig, robots: usize, rng: &mut FleetRng) -> Self {
        let mut env = Self::bare(config, robots, rng);
        let reference = Self::bare(env.config.clone(), 32, &mut rng::stream(0, "cartpole-reference"));
        env.success_return = f64::from(env.config.success_share.get()) * reference.supervisor_return();
        env
    }

    fn bare(config: CartpoleConfig, robots: usize, rng: &mut FleetRng) -> Self {
        let mut world = FleetWorld::new(
            robots,
            config.rail.get() * 4.0 + 2.0 * config.pole_length.get(),
            config.dt.get(),
        );
        let half = config.pole_length.get() / 2.0;
        let mut rigs = Vec::with_capacity(robots);
        for i in 0..robots {
            let origin = world.origin(i) + Vector::Y * RAIL_HEIGHT;
            let w = world.of_mut(i);
            let rail = w.insert_body(RigidBodyBuilder::fixed().translation(origin));
            let cart = w.insert_body(
                RigidBodyBuilder::dynamic()
                    .translation(origin)
                    .additional_mass_properties(MassProperties::new(
                        Vector::ZERO,
                        config.cart_mass.get(),
                        Vector::splat(config.cart_mass.get() * 0.01),
                    ))
                    .can_sleep(false),
            );
            // A rod of length 2·half: I = m (2 half)² / 12 about its centre.
            let rod_inertia = config.pole_mass.get() * config.pole_length.get().powi(2) / 12.0;
            let pole = w.insert_body(
                RigidBodyBuilder::dynamic()
                    .translation(origin + Vector::Y * half)
                    .additional_mass_properties(MassProperties::new(
                        Vector::ZERO,
                        config.pole_mass.get(),
                        Vector::new(rod_inertia, config.pole_mass.get() * 1e-4, rod_inertia),
                    ))
                    .can_sleep(false),
            );
            w.insert_impulse_joint(rail, cart, PrismaticJointBuilder::new(Vector::X).contacts_enabled(false));
            w.insert_impulse_joint(
                cart,
                pole,
                RevoluteJointBuilder::new(Vector::Z)
                    .local_anchor1(Vector::ZERO)
                    .local_anchor2(Vector::new(0.0, -half, 0.0))
                    .contacts_enabled(false),
            );
            rigs.push(Rig { origin, cart, pole, steps: 0, episode_return: 0.0, noise: [0.0; 4] });
        }
        let mut env = Self { config, world, rigs, success_return: f64::INFINITY };
        for i in 0..robots {
            env.reset(i, rng);
        }
        env
    }

    /// Mean return of the supervisor over one episode of every robot (violations count what
    /// they collected).
    fn supervisor_return(mut self) -> f64 {
        let sup = CartpoleSupervisor::new(&self.config);
        let n = self.rigs.len();
        let mut actions = Batch::zeros(n, 1);
        let mut active = vec![true; n];
        let mut returns = vec![0.0; n];
        let mut moved = vec![Moved::default(); n];
        let mut r = rng::stream(0, "unused");
        for _ in 0..self.config.horizon.get() {
            for i in 0..n {
                actions.row_mut(i)[0] = sup.action(&self.state(i));
            }
            self.step(&actions, &active, &mut r, &mut moved);
            for i in 0..n {
                if active[i] {
                    returns[i] += moved[i].reward;
                    if self.constraint(i) {
                        active[i] = false;
                    }
                }
            }
        }
        returns.iter().sum::<f64>() / n as f64
    }

    /// The return an episode needs to be a success.
    pub fn success_return(&self) -> f64 {
        self.success_return
    }

    /// The config.
    pub fn config(&self) -> &CartpoleConfig {
        &self.config
    }

    /// Robot `i`'s state `[x, ẋ, θ, θ̇]`.
    pub fn state(&self, i: usize) -> [f32; 4] {
        let r = &self.rigs[i];
        let cart = &self.world.of(i).bodies[r.cart];
        let pole = &self.world.of(i).bodies[r.pole];
        let up = *pole.rotation() * Vector::Y;
        let theta = up.x.atan2(up.y);
        [cart.translation().x - r.origin.x, cart.linvel().x, theta, -pole.angvel().z]
    }

    /// Puts robot `i` into state `s` `[x, ẋ, θ, θ̇]` at rest otherwise.
    pub fn set_state(&mut self, i: usize, s: [f32; 4]) {
        let r = self.rigs[i];
        let half = self.config.pole_length.get() / 2.0;
        let [x, v, theta, omega] = s;
        let cart_at = r.origin + Vector::X * x;
        // θ > 0 tilts the pole towards +x: a rotation of −θ about z.
        let rotation = Rotation::from_rotation_z(-theta);
        let offset = rotation * (Vector::Y * half);
        let angvel = Vector::Z * -omega;
        let bodies = &mut self.world.of_mut(i).bodies;
        let cart = &mut bodies[r.cart];
        cart.set_position(Pose::from_translation(cart_at), true);
        cart.set_linvel(Vector::X * v, true);
        cart.set_angvel(Vector::ZERO, true);
        let pole = &mut bodies[r.pole];
        pole.set_position(Pose::from_parts(cart_at + offset, rotation), true);
        pole.set_linvel(Vector::X * v + angvel.cross(offset), true);
        pole.set_angvel(angvel, true);
    }

    fn reward(&self, s: &[f32; 4]) -> f64 {
        let c = &self.config;
        let angle = f64::from(s[2] / c.angle_limit.get());
        let x = f64::from(s[0] / c.rail.get());
        (1.0 - 0.5 * angle * angle - 0.5 * x * x).max(0.0)
    }

    fn violates(&self, s: &[f32; 4]) -> bool {
        s[0].abs() > self.config.rail.get() || s[2].abs() > self.config.angle_limit.get()
    }
}

impl Environment for Cartpole {
    fn spaces(&self) -> Spaces {
        Spaces {
            observation_dims: 4,
            image: None,
            action: ActionSpace::Continuous { low: vec![-1.0], high: vec![1.0] },
        }
    }

    fn robots(&self) -> usize {
        self.rigs.len()
    }

    fn horizon(&self) -> u32 {
        self.config.horizon.get()
    }

    fn observe(&self, i: usize, observation: &mut [f32]) {
        observation.copy_from_slice(&self.observed(i));
    }

    fn constraint(&self, i: usize) -> bool {
        self.violates(&self.state(i))
    }

    fn step(&mut self, actions: &Batch, moving: &[bool], rng: &mut FleetRng, moved: &mut [Moved]) {
        for (i, r) in self.rigs.iter().enumerate() {
            let cart = &mut self.world.of_mut(i).bodies[r.cart];
            cart.reset_forces(true);
            if moving[i] {
                let force = actions.row(i)[0].clamp(-1.0, 1.0) * self.config.max_force.get();
                cart.add_force(Vector::X * force, true);
            }
        }
        for (i, r) in self.rigs.iter().enumerate() {
            if !moving[i] {
                self.world.hold(i, &[r.cart, r.pole]);
            }
        }
        for _ in 0..self.config.substeps.get() {
            self.world.step();
        }
        self.world.release();
        for i in 0..self.rigs.len() {
            if !moving[i] {
                continue;
            }
            let s = self.state(i);
            let reward = if self.violates(&s) { 0.0 } else { self.reward(&s) };
            let rig = &mut self.rigs[i];
            rig.steps += 1;
            rig.episode_return += reward;
            let success = rig.steps >= self.config.horizon.get() && rig.episode_return >= self.success_return;
            moved[i] = Moved { success, successes: u32::from(success), reward };
        }
        self.draw_noise(rng);
    }

    fn reset(&mut self, i: usize, rng: &mut FleetRng) {
        let spread = self.config.start_spread.get();
        let s = [(); 4].map(|_| if spread > 0.0 { rng.random_range(-spread..=spread) } else { 0.0 });
        self.set_state(i, s);
        self.rigs[i].steps = 0;
        self.rigs[i].episode_return = 0.0;
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        let robots: Vec<(u32, f64, [f32; 4])> =
            self.rigs.iter().map(|r| (r.steps, r.episode_return, r.noise)).collect();
        Ok(self.world.save_state(&robots))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        let saved: Vec<(u32, f64, [f32; 4])> = self.world.restore_state(state, self.rigs.len())?;
        for (r, saved) in self.rigs.iter_mut().zip(saved) {
            (r.steps, r.episode_return, r.noise) = saved;
        }
        Ok(())
    }

    /// See `drawing.rs`.
    fn view(&self) -> Option<&dyn Drawable> {
        Some(self)
    }
}

impl Cartpole {
    /// What robot `i`'s sensors report: its state with this step's noise.
    pub fn observed(&self, i: usize) -> [f32; 4] {
        let (s, noise) = (self.state(i), self.rigs[i].noise);
        [0, 1, 2, 3].map(|k| s[k] + noise[k])
    }

    /// Draws every robot's sensor noise for the next observation (nothing when exact).
    fn draw_noise(&mut self, rng: &mut FleetRng) {
        let sigma = self.config.observation_noise.get();
        if sigma > 0.0 {
            for rig in &mut self.rigs {
                rig.noise = [(); 4].map(|_| sigma * rng.sample::<f32, _>(rand_distr::StandardNormal));
            }
        }
    }
}

impl Named<Environments> for Cartpole {
    const NAME: &'static str = "Cartpole";
    type Config = CartpoleConfig;

    fn check(config: &CartpoleConfig, _scene: &SceneContext<'_>) -> Result<CartpoleConfig, ConfigError> {
        config.check()?;
        Ok(config.clone())
    }
}

impl NamedEnvironment for Cartpole {
    fn from_config(config: &CartpoleConfig, robots: usize, rng: &mut FleetRng) -> Self {
        Cartpole::new(config.clone(), robots, rng)
    }

    fn supervisor(config: &CartpoleConfig, _env: &Self) -> Box<dyn Supervisor<Self>> {
        Box::new(CartpoleSupervisor::new(config))
    }

    fn expert(config: &CartpoleConfig) -> Option<ExpertFn> {
        let supervisor = CartpoleSupervisor::new(config);
        Some(Box::new(move |obs: &[f32], out: &mut [f32]| out[0] = supervisor.action(obs)))
    }

    fn demonstrations(
        _config: &CartpoleConfig,
        env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        env.task_demos(transitions, rng)
    }

    fn constraint_data(
        _config: &CartpoleConfig,
        env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        env.constraint_data(transitions, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::lqr::mul_v;
    use super::*;
    use fleet_framework::{NonNegative, Positive};

    fn env(robots: usize) -> (Cartpole, FleetRng) {
        let mut r = rng::stream(3, "test");
        (Cartpole::new(CartpoleConfig::default(), robots, &mut r), r)
    }

    fn episode(
        e: &mut Cartpole,
        r: &mut FleetRng,
        policy: impl Fn(&[f32; 4], &mut FleetRng) -> f32,
    ) -> (usize, usize) {
        let n = e.robots();
        let mut active = vec![true; n];
        let (mut successes, mut violations) = (0, 0);
        let mut actions = Batch::zeros(n, 1);
        let mut moved = vec![Moved::default(); n];
        for _ in 0..e.horizon() {
            for i in 0..n {
                actions.row_mut(i)[0] = policy(&e.state(i), r);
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
    fn the_pole_falls_without_control() {
        let (mut e, mut r) = env(1);
        e.set_state(0, [0.0, 0.0, 0.02, 0.0]);
        let (_, violations) = episode(&mut e, &mut r, |_, _| 0.0);
        assert_eq!(violations, 1);
        let s = e.state(0);
        assert!(s[2] > 0.21, "fell towards +x: {s:?}");
    }

    #[test]
    fn the_linearized_model_matches_the_physics_near_upright() {
        let (mut e, mut r) = env(1);
        let c = e.config().clone();
        let (a, b) = c.linearized();
        let s0 = [0.0f32, 0.0, 0.01, 0.0];
        e.set_state(0, s0);
        let mut actions = Batch::zeros(1, 1);
        actions.row_mut(0)[0] = 0.1;
        let mut moved = vec![Moved::default()];
        e.step(&actions, &[true], &mut r, &mut moved);
        let s1 = e.state(0);
        let (ad, bd) = discretize(&a, &b, f64::from(c.period()));
        let s0d = s0.map(f64::from);
        let predicted = mul_v(&ad, &s0d);
        for k in 0..4 {
            let p = predicted[k] + bd[k] * 0.1 * f64::from(c.max_force.get());
            assert!(
                (p - f64::from(s1[k])).abs() < 0.05 * p.abs().max(1e-3) + 2e-4,
                "state {k}: model {p}, physics {}",
                s1[k]
            );
        }
    }

    #[test]
    fn lqr_balances_and_random_forces_do_not() {
        let (mut e, mut r) = env(40);
        let sup = CartpoleSupervisor::new(e.config());
        let (ok, violations) = episode(&mut e, &mut r, |s, _| sup.action(s));
        assert!(ok >= 39 && violations == 0, "LQR: {ok} successes, {violations} violations");
        for i in 0..40 {
            e.reset(i, &mut r);
        }
        let (ok, _) = episode(&mut e, &mut r, |_, r| r.random_range(-1.0..=1.0));
        assert!(ok <= 4, "random forces: {ok}");
    }

    #[test]
    fn held_robots_do_not_move_and_runs_are_deterministic() {
        let run = || {
            let (mut e, mut r) = env(3);
            let mut actions = Batch::zeros(3, 1);
            actions.row_mut(0)[0] = 0.5;
            let mut moved = vec![Moved::default(); 3];
            let held = e.state(1);
            for _ in 0..20 {
                e.step(&actions, &[true, false, true], &mut r, &mut moved);
            }
            assert_eq!(e.state(1), held, "a robot that does not move keeps its state");
            (0..3).flat_map(|i| e.state(i)).collect::<Vec<f32>>()
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn resets_draw_from_the_initial_distribution() {
        let (mut e, mut r) = env(1);
        for _ in 0..100 {
            e.reset(0, &mut r);
            let s = e.state(0);
            assert!(s.iter().all(|v| v.abs() <= 0.05 + 1e-4), "{s:?}");
        }
    }

    #[test]
    fn bad_values_are_refused_when_read_or_checked() {
        // A value out of its own range is refused as it is read, with what it must be.
        let refused = |text: &str| ron::from_str::<CartpoleConfig>(text).expect_err(text).to_string();
        assert!(refused("(pole_mass: -0.1)").contains("expected a finite number > 0, got -0.1"));
        assert!(refused("(dt: 0.0)").contains("expected a finite number > 0, got 0"));
        assert!(refused("(observation_noise: -0.1)").contains("expected a finite number ≥ 0, got -0.1"));
        assert!(refused("(observation_noise: NaN)").contains("expected a finite number ≥ 0, got NaN"));
        let zero = refused("(substeps: 0)");
        assert!(zero.contains("nonzero"), "{zero}");
        assert!(ron::from_str::<CartpoleConfig>("(observation_noise: 0.0, dt: 0.01, substeps: 1)").is_ok());
        // One that conflicts with another is refused by the check, naming the field.
        let bad = |c: CartpoleConfig| c.check().expect_err("invalid").field;
        assert_eq!(
            bad(CartpoleConfig { start_spread: NonNegative::of(0.3), ..Default::default() }),
            "start_spread"
        );
        assert_eq!(
            bad(CartpoleConfig { success_share: Positive::of(1.5), ..Default::default() }),
            "success_share"
        );
    }

    /// The policy observes the state with fresh noise of the configured σ each step (none by
    /// default); the supervisor and the offline demonstrations' actions use the true state, and
    /// the demonstrations record what the sensors reported.
    #[test]
    fn sensor_noise_is_in_the_observations_only() {
        let (exact, mut r) = env(4);
        let mut observation = [0.0; 4];
        exact.observe(0, &mut observation);
        assert_eq!(observation, exact.state(0));

        let config = CartpoleConfig { observation_noise: NonNegative::of(0.01), ..Default::default() };
        let mut r2 = rng::stream(3, "test");
        let mut noisy = Cartpole::new(config.clone(), 64, &mut r2);
        let (n, mut errors) = (noisy.robots(), Vec::new());
        let actions = Batch::zeros(n, 1);
        let mut moved = vec![Moved::default(); n];
        let mut previous = vec![[0.0f32; 4]; n];
        for step in 0..20 {
            noisy.step(&actions, &vec![true; n], &mut r2, &mut moved);
            for (i, previous) in previous.iter_mut().enumerate() {
                noisy.observe(i, &mut observation);
                let s = noisy.state(i);
                let error: [f32; 4] = [0, 1, 2, 3].map(|k| observation[k] - s[k]);
                assert_ne!(error, *previous, "step {step}: the noise was not drawn afresh");
                *previous = error;
                errors.extend(error);
            }
        }
        let sd = (errors.iter().map(|e| e * e).sum::<f32>() / errors.len() as f32).sqrt();
        assert!((sd - 0.01).abs() < 0.001, "noise sd {sd}");
        let supervisor = CartpoleSupervisor::new(&config);
        let mut action = [0.0];
        let mut sup = supervisor.clone();
        sup.act(&noisy, 5, &mut r2, &mut action);
        assert_eq!(action[0], supervisor.action(&noisy.state(5)));
        noisy.observe(5, &mut observation);
        assert_ne!(action[0], supervisor.action(&observation));

        let demos = noisy.task_demos(200, &mut r2);
        let gain_error = demos
            .iter()
            .map(|t| {
                (t.action[0]
                    - supervisor.action(&[
                        t.observation[0],
                        t.observation[1],
                        t.observation[2],
                        t.observation[3],
                    ]))
                .abs()
            })
            .fold(0.0f32, f32::max);
        assert!(gain_error > 0.0, "the demonstrations recorded the true states");
        let exact_demos = exact.task_demos(200, &mut r);
        for t in &exact_demos {
            let s = [t.observation[0], t.observation[1], t.observation[2], t.observation[3]];
            assert_eq!(t.action[0], supervisor.action(&s));
        }
    }
}
