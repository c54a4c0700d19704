//! A number of timesteps, fixed or drawn afresh each time from a distribution: how long a hard
//! reset takes ([`reset_time`](crate::reset_time)), how long a human needs to take over another
//! robot ([`latency`](crate::latency)).

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::config::ConfigError;
use crate::rng::FleetRng;

/// A number of steps: fixed, or drawn from a distribution each time one is needed.
///
/// ```ron
/// Fixed(5)
/// Uniform((low: 3, high: 8))
/// Geometric((min: 2, mean: 6.0))
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Steps {
    /// Always this many steps: `Fixed(5)`.
    Fixed(u32),
    /// Uniform on the integers `low ..= high`: `Uniform((low: 3, high: 8))`.
    Uniform(UniformSteps),
    /// `min` plus a geometric number of steps, `mean` on average: most are short, a few take long
    /// (a person who has to walk to the robot): `Geometric((min: 2, mean: 6.0))`.
    Geometric(GeometricSteps),
}

/// Uniformly drawn steps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UniformSteps {
    /// The fewest steps.
    pub low: u32,
    /// The most steps.
    pub high: u32,
}

/// Geometrically drawn steps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometricSteps {
    /// The fewest steps.
    pub min: u32,
    /// The mean, ≥ `min`.
    pub mean: f64,
}

/// The most steps a distribution may ask for (a longer stretch says little of a run).
pub const MOST_STEPS: u32 = 1_000_000;

impl Steps {
    /// Checks the parameters, each draw being at least `least`; an error's field is relative to
    /// the variant (`"low"`, `"mean"`, …; empty for `Fixed`).
    pub fn check(&self, least: u32) -> Result<(), ConfigError> {
        let range = |name: &'static str, value: u32| {
            if (least..=MOST_STEPS).contains(&value) {
                Ok(())
            } else {
                Err(ConfigError::new(name, format!("must be in {least} ..= {MOST_STEPS}, got {value}")))
            }
        };
        match *self {
            Steps::Fixed(steps) => range("", steps),
            Steps::Uniform(UniformSteps { low, high }) => {
                range("low", low)?;
                if high < low || high > MOST_STEPS {
                    return Err(ConfigError::new(
                        "high",
                        format!("must be in {low} ..= {MOST_STEPS}, got {high}"),
                    ));
                }
                Ok(())
            }
            Steps::Geometric(GeometricSteps { min, mean }) => {
                range("min", min)?;
                if !(mean.is_finite() && mean >= f64::from(min) && mean <= f64::from(MOST_STEPS)) {
                    return Err(ConfigError::new(
                        "mean",
                        format!("must be a number in {min} ..= {MOST_STEPS}, got {mean}"),
                    ));
                }
                Ok(())
            }
        }
    }

    /// [`Steps::check`] for the value of field `name`: the error's field is the whole path
    /// (`"reset_time"` for a fixed number, `"reset_time.low"`, …).
    pub fn check_field(&self, name: &str, least: u32) -> Result<(), ConfigError> {
        self.check(least).map_err(|e| e.within(name))
    }

    /// Whether every draw is the same number (no random numbers are used).
    pub fn fixed(&self) -> Option<u32> {
        match *self {
            Steps::Fixed(steps) => Some(steps),
            _ => None,
        }
    }

    /// The mean number of steps.
    pub fn mean(&self) -> f64 {
        match *self {
            Steps::Fixed(steps) => f64::from(steps),
            Steps::Uniform(UniformSteps { low, high }) => (f64::from(low) + f64::from(high)) / 2.0,
            Steps::Geometric(GeometricSteps { mean, .. }) => mean,
        }
    }

    /// One draw. A fixed number uses no random numbers.
    pub fn draw(&self, rng: &mut FleetRng) -> u32 {
        match *self {
            Steps::Fixed(steps) => steps,
            Steps::Uniform(UniformSteps { low, high }) => rng.random_range(low..=high),
            Steps::Geometric(GeometricSteps { min, mean }) => {
                let extra = mean - f64::from(min);
                if extra <= 0.0 {
                    return min;
                }
                // Failures before a success of probability p = 1 / (1 + extra): mean `extra`.
                let p = 1.0 / (1.0 + extra);
                let u: f64 = 1.0 - rng.random::<f64>(); // in (0, 1]
                let k = (u.ln() / (1.0 - p).ln()).floor();
                (f64::from(min) + k).min(f64::from(MOST_STEPS)) as u32
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng;

    #[test]
    fn draws_stay_in_range_with_the_stated_means() {
        let mut rng = rng::stream(1, "t");
        let uniform = Steps::Uniform(UniformSteps { low: 3, high: 7 });
        let draws: Vec<u32> = (0..20_000).map(|_| uniform.draw(&mut rng)).collect();
        assert!(draws.iter().all(|d| (3..=7).contains(d)));
        assert!((3..=7).all(|v| draws.contains(&v)));
        for (min, mean) in [(2, 6.0), (0, 1.5)] {
            let geometric = Steps::Geometric(GeometricSteps { min, mean });
            let draws: Vec<u32> = (0..20_000).map(|_| geometric.draw(&mut rng)).collect();
            assert!(draws.iter().all(|d| *d >= min));
            let measured = draws.iter().map(|d| f64::from(*d)).sum::<f64>() / draws.len() as f64;
            assert!((measured - mean).abs() < 0.15, "mean {measured} for {mean}");
            assert_eq!(geometric.mean(), mean);
        }
        let before = rng.clone();
        assert_eq!(Steps::Fixed(4).draw(&mut rng), 4);
        assert_eq!(rng, before, "a fixed number draws nothing");
    }

    #[test]
    fn bad_parameters_name_their_field() {
        let field = |s: Steps, least| s.check(least).map_err(|e| e.field);
        assert_eq!(field(Steps::Uniform(UniformSteps { low: 0, high: 3 }), 1), Err("low".into()));
        assert_eq!(field(Steps::Uniform(UniformSteps { low: 0, high: 3 }), 0), Ok(()));
        assert_eq!(field(Steps::Uniform(UniformSteps { low: 4, high: 3 }), 1), Err("high".into()));
        assert_eq!(field(Steps::Geometric(GeometricSteps { min: 3, mean: 2.0 }), 1), Err("mean".into()));
        assert_eq!(field(Steps::Geometric(GeometricSteps { min: 3, mean: f64::NAN }), 1), Err("mean".into()));
        assert_eq!(field(Steps::Geometric(GeometricSteps { min: 3, mean: 3.0 }), 1), Ok(()));
        assert_eq!(field(Steps::Fixed(0), 1), Err(String::new()));
        assert_eq!(field(Steps::Fixed(0), 0), Ok(()));
        let path = |s: Steps| s.check_field("reset_time", 1).map_err(|e| e.field);
        assert_eq!(path(Steps::Fixed(0)), Err("reset_time".to_owned()));
        assert_eq!(path(Steps::Uniform(UniformSteps { low: 4, high: 3 })), Err("reset_time.high".to_owned()));
    }
}
