//! The scene configuration of [`Cartpole`](super::Cartpole) and its checks.

use fleet_framework::{ConfigError, NonNegative, Positive};
use std::num::NonZeroU32;

use serde::{Deserialize, Serialize};

/// Scene configuration of the cartpole environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartpoleConfig {
    /// Mass of the cart, kg.
    pub cart_mass: Positive<f32>,
    /// Mass of the pole, kg.
    pub pole_mass: Positive<f32>,
    /// Length of the pole, m.
    pub pole_length: Positive<f32>,
    /// The largest force on the cart (action ±1), N.
    pub max_force: Positive<f32>,
    /// Half-length of the rail: the cart leaves it beyond |x| > rail, m.
    pub rail: Positive<f32>,
    /// The pole has fallen beyond this angle from upright, rad.
    pub angle_limit: Positive<f32>,
    /// Fresh states are uniform in ±this on every state variable.
    pub start_spread: NonNegative<f32>,
    /// Physics time step, s.
    pub dt: Positive<f32>,
    /// Physics steps per action.
    pub substeps: NonZeroU32,
    /// Steps per episode.
    pub horizon: NonZeroU32,
    /// Success needs at least this share of the supervisor's mean return.
    pub success_share: Positive<f32>,
    /// Standard deviation of the sensors' noise, added to every state variable the robot's
    /// policy observes (drawn afresh each step); the supervisor acts on the true state, as a
    /// person watching the cart would. 0: exact observations.
    pub observation_noise: NonNegative<f32>,
}

impl Default for CartpoleConfig {
    fn default() -> Self {
        Self {
            cart_mass: Positive::of(1.0),
            pole_mass: Positive::of(0.1),
            pole_length: Positive::of(1.0),
            max_force: Positive::of(10.0),
            rail: Positive::of(2.4),
            angle_limit: Positive::of(0.21),
            start_spread: NonNegative::of(0.05),
            dt: Positive::of(0.005),
            substeps: NonZeroU32::new(4).expect("invariant: a positive default"),
            horizon: NonZeroU32::new(200).expect("invariant: a positive default"),
            success_share: Positive::of(0.95),
            observation_noise: NonNegative::of(0.0),
        }
    }
}

impl CartpoleConfig {
    /// Checks every value.
    pub fn check(&self) -> Result<(), ConfigError> {
        let err = |field, message: String| Err(ConfigError::new(field, message));
        if self.start_spread.get() >= self.angle_limit.get() {
            return err(
                "start_spread",
                format!(
                    "must be below angle_limit ({}), got {}",
                    self.angle_limit.get(),
                    self.start_spread.get()
                ),
            );
        }
        if self.angle_limit.get() >= std::f32::consts::FRAC_PI_2 {
            return err("angle_limit", "must be below π/2 (the pole is upright within it)".into());
        }
        if self.success_share.get() > 1.0 {
            return err("success_share", format!("a share of at most 1, got {}", self.success_share.get()));
        }
        Ok(())
    }

    /// The control period: one action lasts this long, s.
    pub fn period(&self) -> f32 {
        self.dt.get() * self.substeps.get() as f32
    }

    /// The continuous-time model linearized about upright: ṡ = A s + B F.
    pub fn linearized(&self) -> ([[f64; 4]; 4], [f64; 4]) {
        let (big_m, m) = (f64::from(self.cart_mass.get()), f64::from(self.pole_mass.get()));
        let l = f64::from(self.pole_length.get()) / 2.0;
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
