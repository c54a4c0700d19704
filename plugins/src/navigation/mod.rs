//! Navigation: the PointBot task of the public Fleet-DAgger benchmark.
//!
//! A point robot in a 100 × 100 world of 5 × 5 cells moves by (dx, dy) ∈ [−1, 1]² plus
//! 0.25·clip(ξ, −1, 1) noise per axis, from near the start `S` through a corridor to the goal
//! `G`. Entering an obstacle cell (or leaving the map) violates the constraint: the robot stops
//! there until a human hard-resets it. Reaching `G` is a success (reward 1) and ends the episode,
//! as does the horizon of 250 steps. The map is part of the scene.

mod config;
mod drawing;
mod map;
mod offline;
mod supervisor;

use fleet_framework::drawing::{ActionKey, Drawing, Role, View};
use fleet_framework::prelude::*;
use fleet_framework::{ConfigError, ExpertFn};
use rand::Rng;
use rand_distr::StandardNormal;

pub use config::{MapSource, NavigationConfig};
pub use map::{CELL, Cell, DEFAULT_MAP, Map, MapError};
pub use supervisor::{NavigationSupervisor, SupervisorRule};

/// The navigation environment: the positions of all robots on one map.
pub struct Navigation {
    map: Map,
    config: NavigationConfig,
    positions: Vec<[f64; 2]>,
}

impl Navigation {
    /// `robots` robots on `map`, each at a fresh initial position drawn from `rng`.
    pub fn new(map: Map, config: NavigationConfig, robots: usize, rng: &mut FleetRng) -> Self {
        let mut env = Self { map, config, positions: vec![[0.0; 2]; robots] };
        for i in 0..robots {
            env.positions[i] = env.initial_position(rng);
        }
        env
    }

    /// The map.
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// Robot `i`'s position (x, y).
    pub fn position(&self, i: usize) -> [f64; 2] {
        self.positions[i]
    }

    /// Places robot `i` at `position` (for tests and tools).
    pub fn set_position(&mut self, i: usize, position: [f64; 2]) {
        self.positions[i] = position;
    }

    /// A fresh initial position: the centre of `S` plus N(0, start_std² I), drawn again while it
    /// falls into an obstacle (a fresh state is never a constraint state).
    pub fn initial_position(&self, rng: &mut FleetRng) -> [f64; 2] {
        let (cx, cy) = Map::centre(self.map.start());
        let std = self.config.start_std.get();
        for _ in 0..1000 {
            let dx: f64 = rng.sample(StandardNormal);
            let dy: f64 = rng.sample(StandardNormal);
            let (x, y) = (cx + std * dx, cy + std * dy);
            if !self.map.is_obstacle(x, y) {
                return [x, y];
            }
        }
        [cx, cy]
    }

    /// The next position from `p` under action `a` (clipped to [−1, 1]); `noise` scales the
    /// clipped Gaussian term (0 for demonstrations). A position in an obstacle does not move.
    pub fn next_position(&self, p: [f64; 2], a: &[f32], noise: f64, rng: &mut FleetRng) -> [f64; 2] {
        if self.map.is_obstacle(p[0], p[1]) {
            return p;
        }
        let mut next = p;
        for (k, v) in next.iter_mut().enumerate() {
            let action = f64::from(a[k]).clamp(-1.0, 1.0);
            let xi: f64 = if noise > 0.0 { rng.sample(StandardNormal) } else { 0.0 };
            *v += action + noise * xi.clamp(-1.0, 1.0);
        }
        next
    }

    fn supervisor(&self) -> NavigationSupervisor {
        NavigationSupervisor::new(&self.map, self.config.supervisor.clone())
    }

    fn rollout(
        &self,
        start: [f64; 2],
        steps: usize,
        noise: f64,
        rng: &mut FleetRng,
        mut policy: impl FnMut([f64; 2], &mut FleetRng, &mut [f32; 2]),
        out: &mut Vec<Transition>,
    ) {
        let mut p = start;
        for _ in 0..steps {
            let mut a = [0.0f32; 2];
            policy(p, rng, &mut a);
            let next = self.next_position(p, &a, noise, rng);
            let constraint = self.map.is_obstacle(next[0], next[1]);
            let success = !constraint && self.map.is_goal(next[0], next[1]);
            out.push(Transition {
                observation: vec![p[0] as f32, p[1] as f32],
                action: a.to_vec(),
                next_observation: vec![next[0] as f32, next[1] as f32],
                reward: if success { 1.0 } else { 0.0 },
                constraint,
                success,
                done: constraint || success,
            });
            if constraint || success {
                break;
            }
            p = next;
        }
        if let Some(last) = out.last_mut() {
            last.done = true;
        }
    }
}

impl Environment for Navigation {
    fn spaces(&self) -> Spaces {
        Spaces {
            observation_dims: 2,
            image: None,
            action: ActionSpace::Continuous { low: vec![-1.0, -1.0], high: vec![1.0, 1.0] },
        }
    }

    fn robots(&self) -> usize {
        self.positions.len()
    }

    fn horizon(&self) -> u32 {
        self.config.horizon.get()
    }

    // Per-robot accessors, called 2N times a step: inlinable across crates, so a caller's loop
    // (the fleet's systems, a hand-written loop) pays no call for them.
    #[inline]
    fn observe(&self, i: usize, observation: &mut [f32]) {
        observation[0] = self.positions[i][0] as f32;
        observation[1] = self.positions[i][1] as f32;
    }

    #[inline]
    fn constraint(&self, i: usize) -> bool {
        let [x, y] = self.positions[i];
        self.map.is_obstacle(x, y)
    }

    fn step(&mut self, actions: &Batch, moving: &[bool], rng: &mut FleetRng, moved: &mut [Moved]) {
        let noise = self.config.noise.get();
        for i in 0..self.positions.len() {
            if !moving[i] {
                continue;
            }
            let next = self.next_position(self.positions[i], actions.row(i), noise, rng);
            self.positions[i] = next;
            let success = !self.map.is_obstacle(next[0], next[1]) && self.map.is_goal(next[0], next[1]);
            moved[i] = Moved::sparse(success);
        }
    }

    fn reset(&mut self, i: usize, rng: &mut FleetRng) {
        self.positions[i] = self.initial_position(rng);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(fleet_framework::snapshot::encode(&self.positions))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        let positions: Vec<[f64; 2]> = fleet_framework::snapshot::decode(state)?;
        if positions.len() != self.positions.len() {
            return Err(StateError::Mismatch(format!(
                "{} robots' positions for {} robots",
                positions.len(),
                self.positions.len()
            )));
        }
        self.positions = positions;
        Ok(())
    }

    /// See `drawing.rs`.
    fn view(&self) -> Option<&dyn Drawable> {
        Some(self)
    }
}

impl Named<Environments> for Navigation {
    const NAME: &'static str = "Navigation";
    type Config = NavigationConfig;

    fn check(config: &NavigationConfig, scene: &SceneContext<'_>) -> Result<NavigationConfig, ConfigError> {
        config.resolve(scene.scene_dir).map(|(resolved, _)| resolved)
    }
}

impl NamedEnvironment for Navigation {
    fn from_config(config: &NavigationConfig, robots: usize, rng: &mut FleetRng) -> Self {
        Navigation::new(config.checked_map(), config.clone(), robots, rng)
    }

    fn supervisor(_config: &NavigationConfig, env: &Self) -> Box<dyn Supervisor<Self>> {
        Box::new(env.supervisor())
    }

    fn expert(config: &NavigationConfig) -> Option<ExpertFn> {
        let expert = NavigationSupervisor::new(&config.checked_map(), config.supervisor.clone());
        Some(Box::new(move |obs: &[f32], out: &mut [f32]| {
            let mut a = [0.0f32; 2];
            expert.action_at([f64::from(obs[0]), f64::from(obs[1])], &mut a);
            out.copy_from_slice(&a);
        }))
    }

    fn demonstrations(
        _config: &NavigationConfig,
        env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        env.task_demos(transitions, rng)
    }

    fn constraint_data(
        _config: &NavigationConfig,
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
    use fleet_framework::{NonNegative, rng};

    fn env(robots: usize, seed: u64) -> (Navigation, FleetRng) {
        let mut r = rng::stream(seed, "test");
        (Navigation::new(Map::default_map(), NavigationConfig::default(), robots, &mut r), r)
    }

    #[test]
    fn initial_states_are_near_the_start_and_free() {
        let (e, _) = env(500, 3);
        for i in 0..500 {
            let [x, y] = e.position(i);
            assert!(!e.constraint(i));
            assert!((x - 7.5).abs() < 6.0 && (y - 67.5).abs() < 6.0, "{x},{y}");
        }
    }

    #[test]
    fn moves_follow_the_dynamics() {
        let (mut e, mut r) = env(2, 1);
        e.set_position(0, [7.5, 60.0]);
        e.set_position(1, [7.5, 50.0]);
        let mut actions = Batch::zeros(2, 2);
        actions.row_mut(0).copy_from_slice(&[3.0, -0.5]);
        let mut moved = vec![Moved::default(); 2];
        e.step(&actions, &[true, false], &mut r, &mut moved);
        let [x, y] = e.position(0);
        assert!((x - 8.5).abs() <= 0.25 + 1e-9 && (y - 59.5).abs() <= 0.25 + 1e-9, "{x},{y}");
        assert_eq!(e.position(1), [7.5, 50.0], "robots that do not move stay");
    }

    #[test]
    fn obstacles_hold_robots_and_the_goal_is_a_success() {
        let (mut e, mut r) = env(1, 1);
        e.set_position(0, [2.0, 60.0]);
        assert!(e.constraint(0));
        assert_eq!(e.next_position([2.0, 60.0], &[1.0, 1.0], 0.25, &mut r), [2.0, 60.0]);
        e.set_position(0, [54.0, 7.5]);
        let mut actions = Batch::zeros(1, 2);
        actions.row_mut(0).copy_from_slice(&[1.0, 0.0]);
        let mut moved = vec![Moved::default()];
        e.config =
            NavigationConfig { noise: NonNegative::try_from(0.0).expect("zero"), ..Default::default() };
        e.step(&actions, &[true], &mut r, &mut moved);
        assert_eq!(moved[0], Moved::sparse(true));
    }

    #[test]
    fn the_supervisor_reaches_the_goal_without_noise() {
        let (e, mut r) = env(1, 5);
        let demos = e.task_demos(2000, &mut r);
        assert_eq!(demos.len(), 2000);
        let episodes = demos.iter().filter(|t| t.done).count();
        let successes = demos.iter().filter(|t| t.success).count();
        assert!(episodes >= 10 && successes == episodes, "{successes} of {episodes} demonstrations succeed");
        assert!(demos.iter().all(|t| !t.constraint));
    }

    #[test]
    fn constraint_data_is_labelled_with_c_of_the_next_state() {
        let (e, mut r) = env(1, 5);
        let data = e.constraint_data(1000, &mut r);
        assert_eq!(data.len(), 1000);
        let violations = data.iter().filter(|t| t.constraint).count();
        assert!(violations > 50, "random states are mostly in obstacles: {violations}");
        for t in &data {
            let [x, y] = [f64::from(t.next_observation[0]), f64::from(t.next_observation[1])];
            // f32 rounding can move a point across a cell border only when it sits on one.
            if (x / CELL).fract().abs() > 1e-3 && (y / CELL).fract().abs() > 1e-3 {
                assert_eq!(t.constraint, e.map().is_obstacle(x, y));
            }
        }
    }

    #[test]
    fn map_files_are_read_beside_the_scene_and_inlined() {
        let dir = std::env::temp_dir().join(format!("fleet-nav-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        std::fs::write(dir.join("tiny.txt"), "#####\n#S G#\n#####\n").expect("write");
        let config = NavigationConfig {
            map: MapSource::File("tiny.txt".into()),
            supervisor: SupervisorRule::ShortestPath,
            ..Default::default()
        };
        let (resolved, map) = config.resolve(&dir).expect("valid");
        assert_eq!(resolved.map, MapSource::Inline("#####\n#S G#\n#####\n".into()));
        assert_eq!(map.cols(), 5);
        let missing = NavigationConfig { map: MapSource::File("nope.txt".into()), ..Default::default() };
        let err = missing.resolve(&dir).expect_err("missing");
        assert!(err.field == "map" && err.message.contains("nope.txt"), "{err:?}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
