//! The scene configuration of [`BallBalance`](super::BallBalance) and its checks.

use fleet_framework::ConfigError;

use serde::{Deserialize, Serialize};

use crate::physics::{non_negative, positive};

/// Scene configuration of the ball-balancing environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BallBalanceConfig {
    /// Side of the square plate, m.
    pub plate: f32,
    /// Mass of the plate, kg.
    pub plate_mass: f32,
    /// Radius of the ball, m.
    pub ball_radius: f32,
    /// Mass of the ball, kg.
    pub ball_mass: f32,
    /// Friction between ball and plate.
    pub friction: f32,
    /// The largest tilt of the plate, rad.
    pub max_tilt: f32,
    /// The largest tilt rate (action ±1), rad/s.
    pub max_rate: f32,
    /// Stiffness of the tilt motors.
    pub motor_stiffness: f32,
    /// Damping of the tilt motors.
    pub motor_damping: f32,
    /// Fresh balls start uniformly in the centred square of this half-side, m.
    pub start_region: f32,
    /// Goals are sampled uniformly in the centred square of this half-side, m.
    pub goal_region: f32,
    /// The ball is at the goal within this distance, m.
    pub goal_tolerance: f32,
    /// ... and slower than this, m/s.
    pub hold_speed: f32,
    /// Steps the ball must stay at the goal.
    pub hold_steps: u32,
    /// Physics time step, s.
    pub dt: f32,
    /// Physics steps per action.
    pub substeps: u32,
    /// Steps per episode.
    pub horizon: u32,
}

impl Default for BallBalanceConfig {
    fn default() -> Self {
        Self {
            plate: 0.6,
            plate_mass: 1.0,
            ball_radius: 0.02,
            ball_mass: 0.05,
            friction: 0.8,
            max_tilt: 0.15,
            max_rate: 1.0,
            motor_stiffness: 3000.0,
            motor_damping: 110.0,
            start_region: 0.15,
            goal_region: 0.15,
            goal_tolerance: 0.03,
            hold_speed: 0.05,
            hold_steps: 10,
            dt: 1.0 / 200.0,
            substeps: 4,
            horizon: 200,
        }
    }
}

impl BallBalanceConfig {
    /// Checks every value and the regions' layout on the plate.
    pub fn check(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("plate", self.plate),
            ("plate_mass", self.plate_mass),
            ("ball_radius", self.ball_radius),
            ("ball_mass", self.ball_mass),
            ("max_tilt", self.max_tilt),
            ("max_rate", self.max_rate),
            ("motor_stiffness", self.motor_stiffness),
            ("goal_tolerance", self.goal_tolerance),
            ("hold_speed", self.hold_speed),
            ("dt", self.dt),
        ] {
            positive(field, value)?;
        }
        for (field, value) in [
            ("friction", self.friction),
            ("motor_damping", self.motor_damping),
            ("start_region", self.start_region),
            ("goal_region", self.goal_region),
        ] {
            non_negative(field, value)?;
        }
        let err = |field, message: String| Err(ConfigError::new(field, message));
        let half = self.plate / 2.0;
        if self.goal_region + self.goal_tolerance > half {
            return err(
                "goal_region",
                format!("goals within {} m reach off a {} m plate", self.goal_region, self.plate),
            );
        }
        if self.start_region >= half {
            return err(
                "start_region",
                format!("{} m reaches off a {} m plate", self.start_region, self.plate),
            );
        }
        if self.max_tilt >= 0.5 {
            return err("max_tilt", "at most 0.5 rad: the ball must stay on the plate".into());
        }
        if self.substeps == 0 || self.horizon == 0 || self.hold_steps == 0 {
            let field = if self.substeps == 0 {
                "substeps"
            } else if self.horizon == 0 {
                "horizon"
            } else {
                "hold_steps"
            };
            return err(field, "must be at least 1".into());
        }
        Ok(())
    }

    /// The control period, s.
    pub fn period(&self) -> f32 {
        self.dt * self.substeps as f32
    }
}
