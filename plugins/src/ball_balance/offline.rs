//! BallBalance's offline data for pretraining a learner: the supervisor's demonstrations, and
//! transitions labelled with c of their next state for the safety critic.

use super::*;

impl BallBalance {
    /// Offline task demonstrations: the supervisor from fresh starts.
    pub fn task_demos(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let sup = BallBalanceSupervisor::new(&self.config);
        self.rollout(
            transitions,
            rng,
            self.config.horizon,
            |e, rng| e.draw_start(rng),
            |o, _, a| sup.action(o, a),
        )
    }

    /// Offline constraint data: transitions labelled with c of their next state.
    pub fn constraint_data(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        // Balls anywhere on the plate under random tilt rates: those near the edge roll off.
        let reach = self.config.plate / 2.0 - self.config.ball_radius;
        let goal_region = self.config.goal_region;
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
