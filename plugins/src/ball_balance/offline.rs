//! BallBalance's offline data for pretraining a learner: the supervisor's demonstrations, and
//! transitions labelled with c of their next state for the safety critic.

use fleet_framework::{Episodes, OFFLINE_ROBOTS, roll_out_episodes};

use super::*;

impl BallBalance {
    /// Offline task demonstrations: the supervisor from fresh starts.
    pub fn task_demos(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let sup = BallBalanceSupervisor::new(&self.config);
        self.rollout(
            transitions,
            rng,
            self.config.horizon.get(),
            |e, rng| e.draw_start(rng),
            |o, _, a| sup.action(o, a),
        )
    }

    /// Offline constraint data: transitions labelled with c of their next state.
    pub fn constraint_data(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        // Balls anywhere on the plate under random tilt rates: those near the edge roll off.
        let reach = self.config.plate.get() / 2.0 - self.config.ball_radius.get();
        let goal_region = self.config.goal_region.get();
        self.rollout(
            transitions,
            rng,
            40,
            |_, rng| {
                (
                    [rng.random_range(-reach..=reach), rng.random_range(-reach..=reach)],
                    [
                        rng.random_range(-goal_region..=goal_region),
                        rng.random_range(-goal_region..=goal_region),
                    ],
                )
            },
            |_, rng, a| {
                for v in a.iter_mut() {
                    *v = rng.random_range(-1.0..=1.0);
                }
            },
        )
    }
}

/// Offline episodes on tables of their own: each from a ball's start and goal of `start`, `policy` acting on
/// the observation, until the ball leaves the plate, is held at the goal or the length is up.
struct Offline<S, P> {
    start: S,
    policy: P,
    observations: Batch,
}

impl<S, P> Episodes<BallBalance> for Offline<S, P>
where
    S: Fn(&BallBalance, &mut FleetRng) -> ([f32; 2], [f32; 2]),
    P: FnMut(&[f32], &mut FleetRng, &mut [f32]),
{
    type Record = Transition;

    fn start(&mut self, env: &mut BallBalance, robot: usize, rng: &mut FleetRng) {
        let (ball, goal) = (self.start)(env, rng);
        env.place(robot, ball, goal);
    }

    fn act(&mut self, env: &BallBalance, rng: &mut FleetRng, actions: &mut Batch) {
        for i in 0..actions.rows() {
            env.observation(i, self.observations.row_mut(i));
            (self.policy)(self.observations.row(i), rng, actions.row_mut(i));
        }
    }

    fn record(
        &mut self,
        env: &BallBalance,
        robot: usize,
        action: &[f32],
        moved: &Moved,
        last: bool,
        _rng: &mut FleetRng,
    ) -> (Transition, bool) {
        let mut next = vec![0.0; OBSERVATION_DIMS];
        env.observation(robot, &mut next);
        let constraint = env.constraint(robot);
        let done = constraint || moved.success || last;
        let transition = Transition {
            observation: self.observations.row(robot).to_vec(),
            action: action.to_vec(),
            next_observation: next,
            reward: moved.reward,
            constraint,
            success: moved.success,
            done,
        };
        (transition, done)
    }
}

impl BallBalance {
    /// `policy`'s episodes of at most `length` steps from starts of `start`, on up to
    /// [`OFFLINE_ROBOTS`] tables of their own, until `transitions` are recorded.
    fn rollout(
        &self,
        transitions: usize,
        rng: &mut FleetRng,
        length: u32,
        start: impl Fn(&Self, &mut FleetRng) -> ([f32; 2], [f32; 2]),
        policy: impl FnMut(&[f32], &mut FleetRng, &mut [f32]),
    ) -> Vec<Transition> {
        let n = OFFLINE_ROBOTS.min(transitions.max(1));
        let mut env = Self::new(self.config.clone(), n, rng);
        let mut episodes = Offline { start, policy, observations: Batch::zeros(n, OBSERVATION_DIMS) };
        for i in 0..n {
            episodes.start(&mut env, i, rng);
        }
        roll_out_episodes(&mut env, &mut episodes, length, transitions, rng)
    }
}
