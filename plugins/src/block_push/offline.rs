//! BlockPush's offline data for pretraining a learner: the supervisor's demonstrations, and
//! transitions labelled with c of their next state for the safety critic.

use fleet_framework::{Episodes, OFFLINE_ROBOTS, roll_out_episodes};

use super::*;

impl BlockPush {
    /// Offline task demonstrations: the supervisor from fresh starts.
    pub fn task_demos(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let copies = self.config.augmentations.get() as usize;
        let base = transitions.div_ceil(copies);
        let supervisor = BlockPushSupervisor::for_table(&self.config);
        let demos = self.collect(
            base,
            self.config.horizon.get(),
            rng,
            |env, rng| env.draw_start(rng),
            |env, i, rng| supervisor.choose(env.cube(i), env.goal(i), rng),
        );
        // Copies under the symmetries of the table and its walls first, then shifted ones; a
        // shift that would bring a wall into play keeps the copy where it was.
        let symmetries = self.config.wall_symmetries();
        let shift = self.config.cube_size.get() * 0.2;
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
        let limit = self.config.table.get() / 2.0 - self.config.edge_band.get();
        let goal_region = self.config.goal_region.get();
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

/// Offline episodes on tables of their own, in state form: each from a cube's start and goal of
/// `start`, `policy` choosing a push, until the cube falls, reaches the goal or the length is up.
/// The records hold what the sensors reported of the cube before and after the push; their
/// labels come from the truth.
struct Offline<S, P> {
    start: S,
    policy: P,
    /// Each cube and its goal before the push.
    before: Vec<([f32; 2], [f32; 2])>,
}

impl<S, P> Episodes<BlockPush> for Offline<S, P>
where
    S: Fn(&BlockPush, &mut FleetRng) -> ([f32; 2], [f32; 2]),
    P: FnMut(&BlockPush, usize, &mut FleetRng) -> usize,
{
    type Record = StateTransition;

    fn start(&mut self, env: &mut BlockPush, robot: usize, rng: &mut FleetRng) {
        let (cube, goal) = (self.start)(env, rng);
        env.place(robot, cube, goal);
    }

    fn act(&mut self, env: &BlockPush, rng: &mut FleetRng, actions: &mut Batch) {
        for i in 0..actions.rows() {
            self.before[i] = (env.cube(i), env.goal(i));
        }
        for i in 0..actions.rows() {
            actions.row_mut(i)[0] = (self.policy)(env, i, rng) as f32;
        }
    }

    fn step(&mut self, env: &mut BlockPush, actions: &Batch, _rng: &mut FleetRng, _moved: &mut [Moved]) {
        let pushes: Vec<Option<usize>> =
            (0..actions.rows()).map(|i| Some(actions.row(i)[0] as usize)).collect();
        env.push(&pushes);
    }

    fn record(
        &mut self,
        env: &BlockPush,
        robot: usize,
        action: &[f32],
        _moved: &Moved,
        last: bool,
        rng: &mut FleetRng,
    ) -> (StateTransition, bool) {
        let (cube, goal) = self.before[robot];
        let next = env.cube(robot);
        let constraint = env.in_constraint(next, env.cube_height(robot));
        let credit = if constraint { 0 } else { env.credit(cube, next, goal) };
        let done = constraint || credit == 5 || last;
        let sensed = |p: [f32; 2], rng: &mut FleetRng| match env.config.observation_noise.get() > 0.0 {
            true => {
                let e = env.sensor_error(rng);
                [p[0] + e[0], p[1] + e[1]]
            }
            false => p,
        };
        let (cube, next) = (sensed(cube, rng), sensed(next, rng));
        let transition = StateTransition {
            cube,
            goal,
            action: action[0] as usize,
            next,
            constraint,
            successes: credit,
            done,
        };
        (transition, done)
    }
}

impl BlockPush {
    /// `policy`'s episodes of at most `length` pushes from starts of `start`, on up to
    /// [`OFFLINE_ROBOTS`] tables of their own, until `transitions` are recorded in state form.
    fn collect(
        &self,
        transitions: usize,
        length: u32,
        rng: &mut FleetRng,
        start: impl Fn(&Self, &mut FleetRng) -> ([f32; 2], [f32; 2]),
        policy: impl FnMut(&Self, usize, &mut FleetRng) -> usize,
    ) -> Vec<StateTransition> {
        let robots = OFFLINE_ROBOTS.min(transitions.max(1));
        let mut env = self.scratch(robots, rng);
        let mut episodes = Offline { start, policy, before: vec![([0.0; 2], [0.0; 2]); robots] };
        for i in 0..robots {
            episodes.start(&mut env, i, rng);
        }
        roll_out_episodes(&mut env, &mut episodes, length, transitions, rng)
    }
}
