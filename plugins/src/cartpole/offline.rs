//! Cartpole's offline data for pretraining a learner: the supervisor's demonstrations, and
//! transitions labelled with c of their next state for the safety critic.

use super::*;

impl Cartpole {
    /// Offline task demonstrations: the supervisor from fresh starts.
    pub fn task_demos(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let sup = CartpoleSupervisor::new(&self.config);
        let mut data = self.rollout(
            transitions,
            rng,
            |s, _| sup.action(s),
            self.config.start_spread,
            self.config.horizon,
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
        let spread = self.config.angle_limit * 0.8;
        self.rollout(transitions, rng, |_, rng| rng.random_range(-1.0..=1.0), spread, 20)
    }
}
