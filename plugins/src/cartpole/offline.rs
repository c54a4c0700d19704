//! Cartpole's offline data for pretraining a learner: the supervisor's demonstrations, and
//! transitions labelled with c of their next state for the safety critic.

use fleet_framework::{Episodes, OFFLINE_ROBOTS, roll_out_episodes};

use super::*;

impl Cartpole {
    /// Offline task demonstrations: the supervisor from fresh starts.
    pub fn task_demos(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let sup = CartpoleSupervisor::new(&self.config);
        let mut data = self.rollout(
            transitions,
            rng,
            |s, _| sup.action(s),
            self.config.start_spread.get(),
            self.config.horizon.get(),
        );
        for t in &mut data {
            t.success = t.done && !t.constraint;
        }
        data
    }

    /// Offline constraint data: transitions labelled with c of their next state.
    pub fn constraint_data(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        // Random forces from states spread over most of the safe set: many fall within a few
        // steps.
        let spread = self.config.angle_limit.get() * 0.8;
        self.rollout(transitions, rng, |_, rng| rng.random_range(-1.0..=1.0), spread, 20)
    }
}

/// Offline episodes on carts of their own: each from a state drawn uniformly within `spread` of
/// upright and centred, `policy` acting on the true state, until the pole falls, the cart leaves
/// the rail or the length is up. The records hold what the sensors reported.
struct Offline<P> {
    spread: f32,
    policy: P,
    /// Each cart's sensed state before the step.
    observed: Vec<[f32; 4]>,
}

impl<P> Offline<P> {
    fn draw(&self, rng: &mut FleetRng) -> [f32; 4] {
        let spread = self.spread;
        [(); 4].map(|_| if spread > 0.0 { rng.random_range(-spread..=spread) } else { 0.0 })
    }
}

impl<P: FnMut(&[f32; 4], &mut FleetRng) -> f32> Episodes<Cartpole> for Offline<P> {
    type Record = Transition;

    fn start(&mut self, env: &mut Cartpole, robot: usize, rng: &mut FleetRng) {
        env.set_state(robot, self.draw(rng));
    }

    fn act(&mut self, env: &Cartpole, rng: &mut FleetRng, actions: &mut Batch) {
        for i in 0..actions.rows() {
            self.observed[i] = env.observed(i);
            actions.row_mut(i)[0] = (self.policy)(&env.state(i), rng);
        }
    }

    fn record(
        &mut self,
        env: &Cartpole,
        robot: usize,
        action: &[f32],
        moved: &Moved,
        last: bool,
        _rng: &mut FleetRng,
    ) -> (Transition, bool) {
        let constraint = env.violates(&env.state(robot));
        let done = constraint || last;
        let transition = Transition {
            observation: self.observed[robot].to_vec(),
            action: action.to_vec(),
            next_observation: env.observed(robot).to_vec(),
            reward: moved.reward,
            constraint,
            success: false,
            done,
        };
        (transition, done)
    }
}

impl Cartpole {
    /// `policy`'s episodes of at most `length` steps from states within `spread` of upright, on
    /// up to [`OFFLINE_ROBOTS`] carts of their own, until `transitions` are recorded.
    fn rollout(
        &self,
        transitions: usize,
        rng: &mut FleetRng,
        policy: impl FnMut(&[f32; 4], &mut FleetRng) -> f32,
        spread: f32,
        length: u32,
    ) -> Vec<Transition> {
        let n = OFFLINE_ROBOTS.min(transitions.max(1));
        let mut env = Self::bare(self.config.clone(), n, rng);
        let mut episodes = Offline { spread, policy, observed: vec![[0.0; 4]; n] };
        for i in 0..n {
            episodes.start(&mut env, i, rng);
        }
        env.draw_noise(rng);
        roll_out_episodes(&mut env, &mut episodes, length, transitions, rng)
    }
}
