//! Offline rollouts: robots of an environment's own, outside the fleet, stepped episode after
//! episode until enough transitions are recorded, for pretraining a learner (the supervisor's
//! demonstrations, a safety critic's constraint data, a policy's own states).
//!
//! There is one loop, [`roll_out_episodes`]; what differs between rollouts is said by an
//! [`Episodes`]: how an episode starts, how the robots act and step, and what a step records.
//! [`roll_out_offline`] and [`roll_out_batched`] are that loop over the [`Environment`] contract
//! itself; a physical environment gives its own `Episodes` where its offline data starts
//! elsewhere than its fleet's robots (balls anywhere on the plate), records more than the
//! contract shows (a cube's true and sensed position) or lasts other than its horizon.

use crate::environment::{ActionSpace, Environment, Moved, Transition};
use crate::fleet::Batch;
use crate::rng::FleetRng;

/// How many robots of its own an environment's offline rollouts use (fewer when fewer
/// transitions are asked for). The rollouts draw from their random streams robot by robot, so
/// another number gives every run other offline data.
pub const OFFLINE_ROBOTS: usize = 32;

/// What one offline rollout does at each point of [`roll_out_episodes`]'s loop. Every method
/// draws from the rollout's one stream, in the loop's order, so a rollout's data is a function
/// of the stream's seed.
pub trait Episodes<E: Environment> {
    /// One recorded transition.
    type Record;

    /// Puts robot `robot` at the start of a new episode (after its last one ended).
    fn start(&mut self, env: &mut E, robot: usize, rng: &mut FleetRng);

    /// Every robot's action for the next step, into the rows of `actions`; keeps what the
    /// records will need of the robots before it (their observations, their states).
    fn act(&mut self, env: &E, rng: &mut FleetRng, actions: &mut Batch);

    /// One step of every robot. By default [`Environment::step`] with every robot moving.
    fn step(&mut self, env: &mut E, actions: &Batch, rng: &mut FleetRng, moved: &mut [Moved]) {
        env.step(actions, &vec![true; actions.rows()], rng, moved);
    }

    /// Robot `robot`'s record of the step just taken (it took `action`, and the environment
    /// reported `moved`), and whether its episode ends with it. `last` says the episode has
    /// reached its length: it ends whatever the record says.
    fn record(
        &mut self,
        env: &E,
        robot: usize,
        action: &[f32],
        moved: &Moved,
        last: bool,
        rng: &mut FleetRng,
    ) -> (Self::Record, bool);
}

/// Steps every robot of `env` from its current state until `transitions` records are taken:
/// each step `episodes` acts for all robots and steps them, then records each robot in turn,
/// starting a robot's next episode when its record ends one or it has run `length` steps.
/// The robots all finish the step in which the count is reached; the surplus is cut.
pub fn roll_out_episodes<E: Environment, P: Episodes<E>>(
    env: &mut E,
    episodes: &mut P,
    length: u32,
    transitions: usize,
    rng: &mut FleetRng,
) -> Vec<P::Record> {
    let robots = env.robots();
    let mut actions = Batch::zeros(robots, env.spaces().action.dims());
    let mut moved = vec![Moved::default(); robots];
    let mut elapsed = vec![0u32; robots];
    let mut out = Vec::with_capacity(transitions);
    while out.len() < transitions && robots > 0 {
        episodes.act(env, rng, &mut actions);
        episodes.step(env, &actions, rng, &mut moved);
        for i in 0..robots {
            elapsed[i] += 1;
            let (record, done) =
                episodes.record(env, i, actions.row(i), &moved[i], elapsed[i] >= length, rng);
            out.push(record);
            if done {
                episodes.start(env, i, rng);
                elapsed[i] = 0;
            }
        }
    }
    out.truncate(transitions);
    out
}

/// Rolls `policy` out on every robot of `env` until `transitions` transitions are recorded: each
/// robot from its current state, and reset when it succeeds, violates or reaches the horizon.
pub fn roll_out_offline<E: Environment>(
    env: &mut E,
    transitions: usize,
    rng: &mut FleetRng,
    mut policy: impl FnMut(&E, usize, &mut FleetRng, &mut [f32]),
) -> Vec<Transition> {
    // Observing a robot draws nothing, so asking robot by robot after all have observed draws
    // the stream in the same order as observing and asking each in turn.
    roll_out_observed(env, transitions, rng, &mut |env, _, rng, actions| {
        for i in 0..actions.rows() {
            policy(env, i, rng, actions.row_mut(i));
        }
    })
}

/// [`roll_out_offline`] with a policy that acts for every robot at once: `policy` gets every
/// robot's observation and writes every robot's action (one batched inference a step).
pub fn roll_out_batched<E: Environment>(
    env: &mut E,
    transitions: usize,
    rng: &mut FleetRng,
    policy: &mut dyn FnMut(&Batch, &mut FleetRng, &mut Batch),
) -> Vec<Transition> {
    roll_out_observed(env, transitions, rng, &mut |_, observations, rng, actions| {
        policy(observations, rng, actions)
    })
}

/// The episodes of [`roll_out_offline`] and [`roll_out_batched`], through the [`Environment`]
/// contract alone: every robot observes, `act` writes every robot's action (clipped to the
/// action space), and each robot's transition is recorded; a robot that succeeds, violates or
/// reaches the horizon is reset.
fn roll_out_observed<E: Environment>(
    env: &mut E,
    transitions: usize,
    rng: &mut FleetRng,
    act: &mut dyn FnMut(&E, &Batch, &mut FleetRng, &mut Batch),
) -> Vec<Transition> {
    let spaces = env.spaces();
    let mut observed = Observed {
        act,
        observations: Batch::zeros(env.robots(), spaces.observation_dims),
        next: vec![0.0; spaces.observation_dims],
        space: spaces.action,
    };
    let horizon = env.horizon();
    roll_out_episodes(env, &mut observed, horizon, transitions, rng)
}

/// [`Episodes`] through the [`Environment`] contract, with the robots' observations before the
/// step.
struct Observed<'a, E> {
    act: &'a mut dyn FnMut(&E, &Batch, &mut FleetRng, &mut Batch),
    observations: Batch,
    next: Vec<f32>,
    space: ActionSpace,
}

impl<E: Environment> Episodes<E> for Observed<'_, E> {
    type Record = Transition;

    fn start(&mut self, env: &mut E, robot: usize, rng: &mut FleetRng) {
        env.reset(robot, rng);
    }

    fn act(&mut self, env: &E, rng: &mut FleetRng, actions: &mut Batch) {
        for i in 0..env.robots() {
            env.observe(i, self.observations.row_mut(i));
        }
        (self.act)(env, &self.observations, rng, actions);
        for i in 0..env.robots() {
            self.space.clip(actions.row_mut(i));
        }
    }

    fn record(
        &mut self,
        env: &E,
        robot: usize,
        action: &[f32],
        moved: &Moved,
        last: bool,
        _rng: &mut FleetRng,
    ) -> (Transition, bool) {
        env.observe(robot, &mut self.next);
        let constraint = env.constraint(robot);
        let done = moved.success || constraint || last;
        let transition = Transition {
            observation: self.observations.row(robot).to_vec(),
            action: action.to_vec(),
            next_observation: self.next.clone(),
            reward: moved.reward,
            constraint,
            success: moved.success,
            done,
        };
        (transition, done)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::environment::Spaces;
    use crate::rng;

    /// Robots on a line, each moved by its action; past 3 is the constraint, at 2 the goal.
    struct Line {
        x: Vec<f32>,
    }

    impl Environment for Line {
        fn spaces(&self) -> Spaces {
            Spaces::continuous(1, vec![-1.0], vec![1.0])
        }
        fn robots(&self) -> usize {
            self.x.len()
        }
        fn horizon(&self) -> u32 {
            4
        }
        fn observe(&self, i: usize, o: &mut [f32]) {
            o[0] = self.x[i];
        }
        fn constraint(&self, i: usize) -> bool {
            self.x[i] > 3.0
        }
        fn step(&mut self, actions: &Batch, moving: &[bool], _rng: &mut FleetRng, moved: &mut [Moved]) {
            for i in 0..self.x.len() {
                if moving[i] {
                    self.x[i] += actions.row(i)[0];
                    moved[i] = Moved::sparse(self.x[i] == 2.0);
                }
            }
        }
        fn reset(&mut self, i: usize, _rng: &mut FleetRng) {
            self.x[i] = 0.0;
        }
    }

    /// Every robot still, every record its robot and position; starts counted per robot.
    struct Still {
        starts: Vec<usize>,
    }

    impl Episodes<Line> for Still {
        type Record = (usize, f32);
        fn start(&mut self, env: &mut Line, robot: usize, _rng: &mut FleetRng) {
            self.starts[robot] += 1;
            env.x[robot] = self.starts[robot] as f32 * 10.0;
        }
        fn act(&mut self, _env: &Line, _rng: &mut FleetRng, actions: &mut Batch) {
            actions.as_mut_slice().fill(0.0);
        }
        fn record(
            &mut self,
            env: &Line,
            robot: usize,
            _action: &[f32],
            _moved: &Moved,
            last: bool,
            _rng: &mut FleetRng,
        ) -> ((usize, f32), bool) {
            ((robot, env.x[robot]), last)
        }
    }

    #[test]
    fn an_episode_ends_at_its_length_and_the_robot_starts_again() {
        let mut env = Line { x: vec![0.0, 0.5] };
        let mut episodes = Still { starts: vec![0, 0] };
        let out = roll_out_episodes(&mut env, &mut episodes, 3, 7, &mut rng::stream(1, "test"));
        // Four steps of two robots are taken (the seventh record falls in the fourth), the
        // eighth is cut; each robot starts again after its third step.
        assert_eq!(out, vec![(0, 0.0), (1, 0.5), (0, 0.0), (1, 0.5), (0, 0.0), (1, 0.5), (0, 10.0)]);
        assert_eq!(episodes.starts, vec![1, 1]);
    }

    #[test]
    fn the_contract_rollout_clips_and_ends_on_success_violation_and_horizon() {
        let mut env = Line { x: vec![0.0, 1.5, 2.5] };
        // Robot 0 asks for 1.5 (clipped to 1), robot 1 for 0.5 (reaches the goal at 2), robot 2
        // for 1 (past 3: a violation).
        let wish = [1.5f32, 0.5, 1.0];
        let out = roll_out_offline(&mut env, 9, &mut rng::stream(1, "test"), |_, i, _, a| a[0] = wish[i]);
        let row = |t: &Transition| {
            (t.observation[0], t.action[0], t.next_observation[0], t.success, t.constraint, t.done)
        };
        let rows: Vec<_> = out.iter().map(row).collect();
        assert_eq!(
            rows[..3],
            [
                (0.0, 1.0, 1.0, false, false, false),
                (1.5, 0.5, 2.0, true, false, true),
                (2.5, 1.0, 3.5, false, true, true),
            ]
        );
        // The two that ended start again from 0; robot 0 goes on from 1 and reaches 2.
        assert_eq!(rows[3], (1.0, 1.0, 2.0, true, false, true));
        assert_eq!(rows[4].0, 0.0);
        assert_eq!(rows[5].0, 0.0);
        assert_eq!(out.len(), 9);
    }

    #[test]
    fn the_contract_rollout_ends_an_episode_at_the_horizon() {
        let mut env = Line { x: vec![-10.0] };
        let out = roll_out_offline(&mut env, 6, &mut rng::stream(1, "test"), |_, _, _, a| a[0] = 0.25);
        let done: Vec<bool> = out.iter().map(|t| t.done).collect();
        assert_eq!(done, [false, false, false, true, false, false]);
        assert_eq!(out[4].observation[0], 0.0, "reset after the horizon of 4 steps");
    }
}
