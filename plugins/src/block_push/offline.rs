//! BlockPush's offline data for pretraining a learner: the supervisor's demonstrations, and
//! transitions labelled with c of their next state for the safety critic.

use super::*;

impl BlockPush {
    /// Offline task demonstrations: the supervisor from fresh starts.
    pub fn task_demos(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let copies = self.config.augmentations as usize;
        let base = transitions.div_ceil(copies);
        let supervisor = BlockPushSupervisor::for_table(&self.config);
        let demos = self.collect(
            base,
            self.config.horizon as usize,
            rng,
            |env, rng| env.draw_start(rng),
            |env, i, rng| supervisor.choose(env.cube(i), env.goal(i), rng),
        );
        // Copies under the symmetries of the table and its walls first, then shifted ones; a
        // shift that would bring a wall into play keeps the copy where it was.
        let symmetries = self.config.wall_symmetries();
        let shift = self.config.cube_size * 0.2;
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
        let limit = self.config.table / 2.0 - self.config.edge_band;
        let goal_region = self.config.goal_region;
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
