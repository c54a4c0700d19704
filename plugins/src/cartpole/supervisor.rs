//! The supervisor π_H of [`Cartpole`](super::Cartpole).

use fleet_framework::prelude::*;

use super::{Cartpole, CartpoleConfig, discretize, lqr_gain};

/// π_H for cartpole: LQR on the linearized model.
#[derive(Clone, Debug)]
pub struct CartpoleSupervisor {
    gain: [f64; 4],
    max_force: f64,
}

impl CartpoleSupervisor {
    /// The LQR supervisor for `config`.
    pub fn new(config: &CartpoleConfig) -> Self {
        let (a, b) = config.linearized();
        let (ad, bd) = discretize(&a, &b, f64::from(config.period()));
        let gain = lqr_gain(&ad, &bd, [1.0, 1.0, 10.0, 1.0], 0.1);
        Self { gain, max_force: f64::from(config.max_force.get()) }
    }

    /// The gain K.
    pub fn gain(&self) -> [f64; 4] {
        self.gain
    }

    /// The action (force / max_force, in [−1, 1]) for state `s`.
    pub fn action(&self, s: &[f32]) -> f32 {
        let force: f64 = -(0..4).map(|i| self.gain[i] * f64::from(s[i])).sum::<f64>();
        (force / self.max_force).clamp(-1.0, 1.0) as f32
    }
}

impl Supervisor<Cartpole> for CartpoleSupervisor {
    fn act(&mut self, env: &Cartpole, i: usize, _rng: &mut FleetRng, action: &mut [f32]) {
        action[0] = self.action(&env.state(i));
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // nothing changes between calls
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}
