//! The scene configuration of [`BallBalance`](super::BallBalance) and its checks.

use fleet_framework::{ConfigError, NonNegative, Positive};

use std::num::NonZeroU32;

use serde::{Deserialize, Serialize};

/// Scene configuration of the ball-balancing environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BallBalanceConfig {
    /// Side of the square plate, m.
    pub plate: Positive<f32>,
    /// Mass of the plate, kg.
    pub plate_mass: Positive<f32>,
    /// Radius of the ball, m.
    pub ball_radius: Positive<f32>,
    /// Mass of the ball, kg.
    pub ball_mass: Positive<f32>,
    /// Friction between ball and plate.
    pub friction: NonNegative<f32>,
    /// The largest tilt of the plate, rad.
    pub max_tilt: Positive<f32>,
    /// The largest tilt rate (action ±1), rad/s.
    pub max_rate: Positive<f32>,
    /// Stiffness of the tilt motors.
    pub motor_stiffness: Positive<f32>,
    /// Damping of the tilt motors.
    pub motor_damping: NonNegative<f32>,
    /// Fresh balls start uniformly in the centred square of this half-side, m.
    pub start_region: NonNegative<f32>,
    /// Goals are sampled uniformly in the centred square of this half-side, m.
    pub goal_region: NonNegative<f32>,
    /// The ball is at the goal within this distance, m.
    pub goal_tolerance: Positive<f32>,
    /// ... and slower than this, m/s.
    pub hold_speed: Positive<f32>,
    /// Steps the ball must stay at the goal.
    pub hold_steps: NonZeroU32,
    /// Physics time step, s.
    pub dt: Positive<f32>,
    /// Physics steps per action.
    pub substeps: NonZeroU32,
    /// Steps per episode.
    pub horizon: NonZeroU32,
}

impl Default for BallBalanceConfig {
    fn default() -> Self {
        Self {
            plate: Positive::of(0.6),
            plate_mass: Positive::of(1.0),
            ball_radius: Positive::of(0.02),
            ball_mass: Positive::of(0.05),
            friction: NonNegative::of(0.8),
            max_tilt: Positive::of(0.15),
            max_rate: Positive::of(1.0),
            motor_stiffness: Positive::of(3000.0),
            motor_damping: NonNegative::of(110.0),
            start_region: NonNegative::of(0.15),
            goal_region: NonNegative::of(0.15),
            goal_tolerance: Positive::of(0.03),
            hold_speed: Positive::of(0.05),
            hold_steps: NonZeroU32::new(10).expect("invariant: a positive default"),
            dt: Positive::of(1.0 / 200.0),
            substeps: NonZeroU32::new(4).expect("invariant: a positive default"),
            horizon: NonZeroU32::new(200).expect("invariant: a positive default"),
        }
    }
}

impl BallBalanceConfig {
    /// Checks every value and the regions' layout on the plate.
    pub fn check(&self) -> Result<(), ConfigError> {
        let err = |field, message: String| Err(ConfigError::new(field, message));
        let half = self.plate.get() / 2.0;
        if self.goal_region.get() + self.goal_tolerance.get() > half {
            return err(
                "goal_region",
                format!("goals within {} m reach off a {} m plate", self.goal_region.get(), self.plate.get()),
            );
        }
        if self.start_region.get() >= half {
            return err(
                "start_region",
                format!("{} m reaches off a {} m plate", self.start_region.get(), self.plate.get()),
            );
        }
        if self.max_tilt.get() >= 0.5 {
            return err("max_tilt", "at most 0.5 rad: the ball must stay on the plate".into());
        }
        Ok(())
    }

    /// The control period, s.
    pub fn period(&self) -> f32 {
        self.dt.get() * self.substeps.get() as f32
    }
}
