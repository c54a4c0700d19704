//! The `fleet` section of a scene (how many robots and humans, and the two intervention times),
//! and the error of any config value out of its range.

use std::fmt;

use bevy_ecs::resource::Resource;
use serde::{Deserialize, Serialize};

/// A config value that is out of its range, or a part that cannot be built from it: the dotted
/// path of the field inside the config it was checked in, and what is wrong. Configs that nest
/// compose it with [`ConfigError::within`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{}{message}", if field.is_empty() { String::new() } else { format!("field `{field}`: ") })]
pub struct ConfigError {
    /// Dotted path of the field, empty for the config as a whole.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl ConfigError {
    /// An error of `field` (a dotted path, or empty).
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self { field: field.into(), message: message.into() }
    }

    /// The same error seen from the config that holds this one at `parent`.
    pub fn within(mut self, parent: &str) -> Self {
        self.field = match (parent.is_empty(), self.field.is_empty()) {
            (true, _) => self.field,
            (false, true) => parent.to_owned(),
            (false, false) => format!("{parent}.{}", self.field),
        };
        self
    }
}

/// Sizes and times of one fleet run, validated when deserialized.
///
/// ```ron
/// fleet: (robots: 100, humans: 10, min_teleop: 5, hard_reset: 5, steps: 10000)
/// ```
#[derive(Resource, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "RawFleetConfig", into = "RawFleetConfig")]
pub struct FleetConfig {
    /// N, the number of robots (≥ 1).
    pub robots: usize,
    /// M, the number of human supervisors (0 ≤ M ≤ N).
    pub humans: usize,
    /// t_T, the minimum number of timesteps a teleoperation holds its human (≥ 1).
    pub min_teleop: u32,
    /// t_R, the number of timesteps a hard reset takes (≥ 1).
    pub hard_reset: u32,
    /// T, the number of fleet timesteps a run lasts (≥ 1).
    pub steps: u64,
}

#[derive(Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "FleetConfig")]
struct RawFleetConfig {
    robots: i64,
    humans: i64,
    min_teleop: i64,
    hard_reset: i64,
    steps: i64,
}

/// The most robots a fleet may have: far above any experiment, below what one machine holds.
const MAX_ROBOTS: i64 = 1_000_000;

impl TryFrom<RawFleetConfig> for FleetConfig {
    type Error = ConfigError;

    fn try_from(raw: RawFleetConfig) -> Result<Self, Self::Error> {
        // The messages name the field themselves: the error is reported at the fleet's position.
        let error = |message: String| ConfigError::new("", message);
        let at_least_one = |name: &str, value: i64| {
            if value < 1 {
                Err(error(format!("`{name}` must be at least 1, got {value}")))
            } else {
                Ok(value)
            }
        };
        let robots = at_least_one("robots", raw.robots)?;
        if robots > MAX_ROBOTS {
            return Err(error(format!(
                "`robots` is {robots}: at most {MAX_ROBOTS} (every step keeps arrays over all robots in memory)"
            )));
        }
        if raw.humans < 0 {
            return Err(error(format!("`humans` must not be negative, got {}", raw.humans)));
        }
        if raw.humans > robots {
            return Err(error(format!(
                "`humans` ({}) must not exceed `robots` ({robots}): each human helps one robot at a time",
                raw.humans
            )));
        }
        let min_teleop = at_least_one("min_teleop", raw.min_teleop)?;
        let hard_reset = at_least_one("hard_reset", raw.hard_reset)?;
        let steps = at_least_one("steps", raw.steps)?;
        let too_large = |name: &str| error(format!("`{name}` is too large"));
        Ok(Self {
            robots: usize::try_from(robots).map_err(|_| too_large("robots"))?,
            humans: usize::try_from(raw.humans).map_err(|_| too_large("humans"))?,
            min_teleop: u32::try_from(min_teleop).map_err(|_| too_large("min_teleop"))?,
            hard_reset: u32::try_from(hard_reset).map_err(|_| too_large("hard_reset"))?,
            steps: u64::try_from(steps).map_err(|_| too_large("steps"))?,
        })
    }
}

impl From<FleetConfig> for RawFleetConfig {
    fn from(c: FleetConfig) -> Self {
        // The bounds were checked on the way in; these conversions cannot truncate a valid config.
        Self {
            robots: c.robots as i64,
            humans: c.humans as i64,
            min_teleop: i64::from(c.min_teleop),
            hard_reset: i64::from(c.hard_reset),
            steps: c.steps as i64,
        }
    }
}

/// A probability in [0, 1], rejected otherwise when deserialized.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct Probability(f64);

impl Probability {
    /// The value in [0, 1].
    pub fn get(self) -> f64 {
        self.0
    }
}

impl TryFrom<f64> for Probability {
    type Error = ConfigError;
    fn try_from(value: f64) -> Result<Self, ConfigError> {
        if (0.0..=1.0).contains(&value) {
            Ok(Self(value))
        } else {
            Err(ConfigError::new("", format!("a probability must be in [0, 1], got {value}")))
        }
    }
}

impl From<Probability> for f64 {
    fn from(p: Probability) -> f64 {
        p.0
    }
}

/// A number a config's bounded fields hold: `f32` or `f64`.
pub trait ConfigNumber:
    Copy + PartialOrd + fmt::Display + fmt::Debug + Serialize + for<'de> Deserialize<'de> + Send + Sync + 'static
{
    /// 0.
    const ZERO: Self;
    /// Neither NaN nor infinite.
    fn finite(self) -> bool;
}

impl ConfigNumber for f32 {
    const ZERO: Self = 0.0;
    fn finite(self) -> bool {
        self.is_finite()
    }
}

impl ConfigNumber for f64 {
    const ZERO: Self = 0.0;
    fn finite(self) -> bool {
        self.is_finite()
    }
}

/// Declares a config number type that holds only values `$accepts`, rejected with `$expected`
/// otherwise when deserialized or built.
macro_rules! bounded {
    ($(#[$doc:meta])* $name:ident, $accepts:expr, $expected:literal) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
        pub struct $name<T: ConfigNumber = f64>(T);

        impl<T: ConfigNumber> $name<T> {
            /// `value`, or the error that names what it must be.
            pub fn new(value: T) -> Result<Self, ConfigError> {
                let accepts: fn(T) -> bool = $accepts;
                if accepts(value) {
                    Ok(Self(value))
                } else {
                    Err(ConfigError::new("", format!(concat!("expected ", $expected, ", got {}"), value)))
                }
            }

            /// `value`, which must be in range: for constants (a default, a test), where a value
            /// out of range is a bug. Panics otherwise.
            pub fn of(value: T) -> Self {
                Self::new(value).unwrap_or_else(|e| panic!("invariant: {e}"))
            }

            /// The value.
            pub fn get(self) -> T {
                self.0
            }
        }

        impl TryFrom<f64> for $name<f64> {
            type Error = ConfigError;
            fn try_from(value: f64) -> Result<Self, ConfigError> {
                Self::new(value)
            }
        }

        impl TryFrom<f32> for $name<f32> {
            type Error = ConfigError;
            fn try_from(value: f32) -> Result<Self, ConfigError> {
                Self::new(value)
            }
        }

        impl From<$name<f64>> for f64 {
            fn from(v: $name<f64>) -> f64 {
                v.0
            }
        }

        impl From<$name<f32>> for f32 {
            fn from(v: $name<f32>) -> f32 {
                v.0
            }
        }

        impl<T: ConfigNumber> Serialize for $name<T> {
            fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
                self.0.serialize(serializer)
            }
        }

        impl<'de, T: ConfigNumber> Deserialize<'de> for $name<T> {
            fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
                Self::new(T::deserialize(deserializer)?).map_err(serde::de::Error::custom)
            }
        }
    };
}

bounded!(
    /// A finite, non-negative number, rejected otherwise when deserialized (NaN, ∞, negatives):
    /// `f64` unless said (`NonNegative<f32>`).
    NonNegative,
    |v| v.finite() && v >= T::ZERO,
    "a finite number ≥ 0"
);

bounded!(
    /// A finite, positive number, rejected otherwise when deserialized (NaN, ∞, 0, negatives):
    /// `f64` unless said (`Positive<f32>`).
    Positive,
    |v| v.finite() && v > T::ZERO,
    "a finite number > 0"
);

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<FleetConfig, ron::error::SpannedError> {
        ron::from_str(text)
    }

    #[test]
    fn accepts_the_paper_setting() {
        let c =
            parse("(robots: 100, humans: 10, min_teleop: 5, hard_reset: 5, steps: 10000)").expect("valid");
        assert_eq!((c.robots, c.humans, c.min_teleop, c.hard_reset, c.steps), (100, 10, 5, 5, 10000));
    }

    #[test]
    fn rejects_bad_values() {
        for (text, needle) in [
            ("(robots: 0, humans: 0, min_teleop: 1, hard_reset: 1, steps: 1)", "robots"),
            ("(robots: 3, humans: 4, min_teleop: 1, hard_reset: 1, steps: 1)", "must not exceed"),
            ("(robots: 3, humans: -1, min_teleop: 1, hard_reset: 1, steps: 1)", "negative"),
            ("(robots: 3, humans: 1, min_teleop: 0, hard_reset: 1, steps: 1)", "min_teleop"),
            ("(robots: 3, humans: 1, min_teleop: 1, hard_reset: -5, steps: 1)", "hard_reset"),
            ("(robots: 3, humans: 1, min_teleop: 1, hard_reset: 1, steps: 0)", "steps"),
            ("(robots: 3, humans: 1, min_teleop: 1, hard_reset: 1, steps: 1, extra: 2)", "extra"),
        ] {
            let err = parse(text).expect_err(text).to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
    }

    #[test]
    fn numbers_reject_nan_and_out_of_range() {
        assert!(ron::from_str::<Probability>("1.5").is_err());
        assert!(ron::from_str::<Probability>("NaN").is_err());
        assert!(ron::from_str::<NonNegative>("-0.1").is_err());
        assert!(ron::from_str::<NonNegative>("inf").is_err());
        assert_eq!(ron::from_str::<Probability>("0.25").expect("valid").get(), 0.25);
    }
}
