//! The supervisor π_H of [`BallBalance`](super::BallBalance).

use fleet_framework::prelude::*;

use super::{BallBalance, BallBalanceConfig};

/// π_H for ball balancing: a PD law on the ball's position error gives the acceleration it
/// needs, the tilt that produces it is the target, and the action is the rate that reaches the
/// target within one control period (clipped).
#[derive(Clone, Debug)]
pub struct BallBalanceSupervisor {
    config: BallBalanceConfig,
    /// Proportional gain, 1/s².
    pub kp: f32,
    /// Derivative gain, 1/s.
    pub kd: f32,
}

impl BallBalanceSupervisor {
    /// The PD supervisor for `config`.
    pub fn new(config: &BallBalanceConfig) -> Self {
        Self { config: config.clone(), kp: 16.0, kd: 8.0 }
    }

    /// The action for observation `obs` (see the module docs).
    pub fn action(&self, obs: &[f32], out: &mut [f32]) {
        let c = &self.config;
        let rolling = 5.0 / 7.0 * 9.81;
        for k in 0..2 {
            let (p, v, tilt, goal) = (obs[k], obs[2 + k], obs[4 + k], obs[6 + k]);
            let accel = self.kp * (goal - p) - self.kd * v;
            let target = (accel / rolling).clamp(-1.0, 1.0).asin().clamp(-c.max_tilt.get(), c.max_tilt.get());
            let rate = (target - tilt) / c.period();
            out[k] = (rate / c.max_rate.get()).clamp(-1.0, 1.0);
        }
    }
}

impl Supervisor<BallBalance> for BallBalanceSupervisor {
    fn act(&mut self, env: &BallBalance, i: usize, _rng: &mut FleetRng, action: &mut [f32]) {
        let mut obs = [0.0; 8];
        env.observation(i, &mut obs);
        self.action(&obs, action);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // nothing changes between calls
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}
