//! The scene configuration of [`Cartpole`](super::Cartpole) and its checks.

use fleet_framework::ConfigError;
use serde::{Deserialize, Serialize};

use crate::physics::positive;

/// Scene configuration of the cartpole environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartpoleConfig {
    /// Mass of the cart, kg.
    pub cart_mass: f32,
    /// Mass of the pole, kg.
    pub pole_mass: f32,
    /// Length of the pole, m.
    pub pole_length: f32,
    /// The largest force on the cart (action ±1), N.
    pub max_force: f32,
    /// Half-length of the rail: the cart leaves it beyond |x| > rail, m.
    pub rail: f32,
    /// The pole has fallen beyond this angle from upright, rad.
    pub angle_limit: f32,
    /// Fresh states are uniform in ±this on every state variable.
    pub start_spread: f32,
    /// Physics time step, s.
    pub dt: f32,
    /// Physics steps per action.
    pub substeps: u32,
    /// Steps per episode.
    pub horizon: u32,
    /// Success needs at least this share of the supervisor's mean return.
    pub success_share: f32,
    /// Standard deviation of the sensors' noise, added to every state variable the robot's
    /// policy observes (drawn afresh each step); the supervisor acts on the true state, as a
    /// person watching the cart would. 0: exact observations.
    pub observation_noise: f32,
}

impl Default for CartpoleConfig {
    fn default() -> Self {
        Self {
            cart_mass: 1.0,
            pole_mass: 0.1,
            pole_length: 1.0,
            max_force: 10.0,
            rail: 2.4,
            angle_limit: 0.21,
            start_spread: 0.05,
            dt: 0.005,
            substeps: 4,
            horizon: 200,
            success_share: 0.95,
            observation_noise: 0.0,
        }
    }
}

impl CartpoleConfig {
    /// Checks every value.
    pub fn check(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("cart_mass", self.cart_mass),
            ("pole_mass", self.pole_mass),
            ("pole_length", self.pole_length),
            ("max_force", self.max_force),
            ("rail", self.rail),
            ("angle_limit", self.angle_limit),
            ("dt", self.dt),
            ("success_share", self.success_share),
        ] {
            positive(field, value)?;
        }
        let err = |field, message: String| Err(ConfigError::new(field, message));
        if !(self.start_spread.is_finite()
            && self.start_spread >= 0.0
            && self.start_spread < self.angle_limit)
        {
            return err("start_spread", format!("must be in [0, angle_limit), got {}", self.start_spread));
        }
        if !(self.observation_noise.is_finite() && self.observation_noise >= 0.0) {
            return err("observation_noise", format!("must be 0 or more, got {}", self.observation_noise));
        }
        if self.angle_limit >= std::f32::consts::FRAC_PI_2 {
            return err("angle_limit", "must be below π/2 (the pole is upright within it)".into());
        }
        if self.substeps == 0 || self.horizon == 0 {
            return err(if self.substeps == 0 { "substeps" } else { "horizon" }, "must be at least 1".into());
        }
        if self.success_share > 1.0 {
            return err("success_share", format!("a share of at most 1, got {}", self.success_share));
        }
        Ok(())
    }

    /// The control period: one action lasts this long, s.
    pub fn period(&self) -> f32 {
        self.dt * self.substeps as f32
    }

    /// The continuous-time model linearized about upright: ṡ = A s + B F.
    pub fn linearized(&self) -> ([[f64; 4]; 4], [f64; 4]) {
        let (big_m, m) = (f64::from(self.cart_mass), f64::from(self.pole_mass));
        let l = f64::from(self.pole_length) / 2.0;
        let g = 9.81;
        let j = m * l * l / 3.0 + m * l * l;
        let d = (big_m + m) * j - m * m * l * l;
        let a = [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, -m * m * l * l * g / d, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, (big_m + m) * m * g * l / d, 0.0],
        ];
        let b = [0.0, j / d, 0.0, -m * l / d];
        (a, b)
    }
}
