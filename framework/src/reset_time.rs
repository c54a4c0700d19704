//! Hard resets of varying length: t_R drawn afresh for every reset from a distribution, instead
//! of the fleet's fixed `hard_reset`.
//!
//! A reset's length is drawn, from the fleet's seeded stream `"reset-time"`, when its first step
//! is performed ([`perform_interventions`](crate::perform_interventions)); the robot is then held
//! for that many reset steps (and t_T, if the reset follows a teleoperation), as for a fixed
//! t_R. Without the plugin every reset lasts `hard_reset` steps.

use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::core::FleetSeed;
use crate::rng::{self, FleetRng};
use crate::snapshot::{StateAppExt, decode, encode};

/// The distribution of a hard reset's length, in steps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum ResetTime {
    /// Uniform on the integers `low ..= high`: `Uniform((low: 3, high: 8))`.
    Uniform(UniformReset),
    /// `min` plus a geometric number of steps, `mean` on average: most resets are short, a few
    /// take long (a person who has to walk to the robot): `Geometric((min: 2, mean: 6.0))`.
    Geometric(GeometricReset),
}

/// Uniform reset lengths.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UniformReset {
    /// The shortest reset, ≥ 1.
    pub low: u32,
    /// The longest reset.
    pub high: u32,
}

/// Geometric reset lengths.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometricReset {
    /// The shortest reset, ≥ 1.
    pub min: u32,
    /// The mean length, ≥ `min`.
    pub mean: f64,
}

/// The longest reset a distribution may ask for (a longer one says little of a run).
pub const LONGEST_RESET: u32 = 1_000_000;

impl ResetTime {
    /// Checks the parameters: `(field, message)` on error.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        match *self {
            ResetTime::Uniform(UniformReset { low, high }) => {
                if low == 0 {
                    return Err(("low", "a reset lasts at least one step".into()));
                }
                if high < low || high > LONGEST_RESET {
                    return Err(("high", format!("must be in {low} ..= {LONGEST_RESET}, got {high}")));
                }
            }
            ResetTime::Geometric(GeometricReset { min, mean }) => {
                if min == 0 || min > LONGEST_RESET {
                    return Err(("min", format!("must be in 1 ..= {LONGEST_RESET}, got {min}")));
                }
                if !(mean.is_finite() && mean >= f64::from(min) && mean <= f64::from(LONGEST_RESET)) {
                    return Err((
                        "mean",
                        format!("must be a number in {min} ..= {LONGEST_RESET}, got {mean}"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// One reset's length.
    pub fn draw(&self, rng: &mut FleetRng) -> u32 {
        match *self {
            ResetTime::Uniform(UniformReset { low, high }) => rng.random_range(low..=high),
            ResetTime::Geometric(GeometricReset { min, mean }) => {
                let extra = mean - f64::from(min);
                if extra <= 0.0 {
                    return min;
                }
                // Failures before a success of probability p = 1 / (1 + extra): mean `extra`.
                let p = 1.0 / (1.0 + extra);
                let u: f64 = 1.0 - rng.random::<f64>(); // in (0, 1]
                let k = (u.ln() / (1.0 - p).ln()).floor();
                (f64::from(min) + k).min(f64::from(LONGEST_RESET)) as u32
            }
        }
    }
}

/// Each robot's current reset length, and the distribution they are drawn from.
#[derive(Resource, Clone, Debug)]
pub struct ResetTimes {
    /// Per robot: the length of its current (or last) hard reset.
    pub length: Vec<u32>,
    distribution: ResetTime,
    rng: FleetRng,
}

impl ResetTimes {
    /// Draws robot `r`'s next reset length.
    pub fn draw(&mut self, r: usize) {
        self.length[r] = self.distribution.draw(&mut self.rng);
    }
}

/// Installs reset lengths drawn from `distribution`. Add it after the
/// [`FleetPlugin`](crate::FleetPlugin).
#[derive(Clone, Copy, Debug)]
pub struct ResetTimePlugin {
    /// Where each reset's length comes from.
    pub distribution: ResetTime,
}

impl Plugin for ResetTimePlugin {
    fn build(&self, app: &mut App) {
        let config = app.world().resource::<crate::FleetConfig>().clone();
        let seed = app.world().resource::<FleetSeed>().0;
        app.insert_resource(ResetTimes {
            length: vec![config.hard_reset; config.robots],
            distribution: self.distribution,
            rng: rng::stream(seed, "reset-time"),
        })
        .add_state_part("reset-time", save_reset_times, restore_reset_times);
    }
}

fn save_reset_times(world: &World) -> Result<Vec<u8>, String> {
    let r = world.resource::<ResetTimes>();
    Ok(encode(&(r.length.clone(), r.rng.clone())))
}

fn restore_reset_times(world: &mut World, bytes: &[u8]) -> Result<(), String> {
    let (length, rng): (Vec<u32>, FleetRng) = decode(bytes)?;
    let mut r = world.resource_mut::<ResetTimes>();
    if length.len() != r.length.len() {
        return Err(format!("the state has {} robots, the run {}", length.len(), r.length.len()));
    }
    (r.length, r.rng) = (length, rng);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_stay_in_range_with_the_stated_means() {
        let mut rng = rng::stream(1, "t");
        let uniform = ResetTime::Uniform(UniformReset { low: 3, high: 7 });
        let draws: Vec<u32> = (0..20_000).map(|_| uniform.draw(&mut rng)).collect();
        assert!(draws.iter().all(|d| (3..=7).contains(d)));
        assert!((3..=7).all(|v| draws.contains(&v)));
        let geometric = ResetTime::Geometric(GeometricReset { min: 2, mean: 6.0 });
        let draws: Vec<u32> = (0..20_000).map(|_| geometric.draw(&mut rng)).collect();
        assert!(draws.iter().all(|d| *d >= 2));
        let mean = draws.iter().map(|d| f64::from(*d)).sum::<f64>() / draws.len() as f64;
        assert!((mean - 6.0).abs() < 0.15, "mean {mean}");
    }

    #[test]
    fn bad_parameters_name_their_field() {
        assert_eq!(ResetTime::Uniform(UniformReset { low: 0, high: 3 }).check().map_err(|e| e.0), Err("low"));
        assert_eq!(
            ResetTime::Uniform(UniformReset { low: 4, high: 3 }).check().map_err(|e| e.0),
            Err("high")
        );
        assert_eq!(
            ResetTime::Geometric(GeometricReset { min: 3, mean: 2.0 }).check().map_err(|e| e.0),
            Err("mean")
        );
        assert_eq!(
            ResetTime::Geometric(GeometricReset { min: 3, mean: f64::NAN }).check().map_err(|e| e.0),
            Err("mean")
        );
        assert!(ResetTime::Geometric(GeometricReset { min: 3, mean: 3.0 }).check().is_ok());
    }
}
