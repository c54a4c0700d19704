//! Navigation's offline data for pretraining a learner: the supervisor's demonstrations, and
//! transitions labelled with c of their next state for the safety critic.

use super::*;

impl Navigation {
    /// Offline task demonstrations: the supervisor from fresh starts.
    pub fn task_demos(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let supervisor = self.supervisor();
        let mut out = Vec::with_capacity(transitions);
        while out.len() < transitions {
            let start = self.initial_position(rng);
            let before = out.len();
            self.rollout(
                start,
                self.config.horizon.get() as usize,
                0.0,
                rng,
                |p, _, a| supervisor.action_at(p, a),
                &mut out,
            );
            if out.len() == before {
                break;
            }
        }
        out.truncate(transitions);
        out
    }

    /// Offline constraint data: transitions labelled with c of their next state.
    pub fn constraint_data(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        let (w, h) = self.map.size();
        let noise = self.config.noise.get();
        let mut out = Vec::with_capacity(transitions);
        while out.len() < transitions {
            let start = [rng.random_range(0.0..w), rng.random_range(0.0..h)];
            let random_action = |_: [f64; 2], rng: &mut FleetRng, a: &mut [f32; 2]| {
                for v in a.iter_mut() {
                    let xi: f64 = rng.sample(StandardNormal);
                    *v = xi.clamp(-1.0, 1.0) as f32;
                }
            };
            self.rollout(start, 10, noise, rng, random_action, &mut out);
        }
        out.truncate(transitions);
        out
    }
}
