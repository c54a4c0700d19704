//! The scene configuration of [`Navigation`](super::Navigation): its map and supervisor, and
//! their checks.

use std::num::NonZeroU32;
use std::path::Path;

use fleet_framework::{ConfigError, NonNegative};
use serde::{Deserialize, Serialize};

use super::{DEFAULT_MAP, Map, SupervisorRule};

/// Where the map comes from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum MapSource {
    /// The PointBot map ([`DEFAULT_MAP`]).
    #[default]
    Default,
    /// Map text written into the scene.
    Inline(String),
    /// A text file, relative to the scene file's folder.
    File(String),
}

/// Scene configuration of the navigation environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NavigationConfig {
    /// The map.
    #[serde(default)]
    pub map: MapSource,
    /// Episode length before a soft reset.
    #[serde(default = "default_horizon")]
    pub horizon: NonZeroU32,
    /// Scale of the clipped Gaussian noise added to each move.
    #[serde(default = "default_noise")]
    pub noise: NonNegative,
    /// Standard deviation of the initial position around the centre of `S`.
    #[serde(default = "default_start_std")]
    pub start_std: NonNegative,
    /// How the supervisor steers.
    #[serde(default)]
    pub supervisor: SupervisorRule,
}

fn default_horizon() -> NonZeroU32 {
    NonZeroU32::new(250).expect("invariant: a positive default")
}

fn default_noise() -> NonNegative {
    NonNegative::try_from(0.25).expect("0.25 is non-negative")
}

fn default_start_std() -> NonNegative {
    NonNegative::try_from(1.0).expect("1 is non-negative")
}

impl Default for NavigationConfig {
    fn default() -> Self {
        Self {
            map: MapSource::Default,
            horizon: default_horizon(),
            noise: default_noise(),
            start_std: default_start_std(),
            supervisor: SupervisorRule::default(),
        }
    }
}

impl NavigationConfig {
    /// Loads and checks the map (a `File` relative to `scene_dir`) and the other values, and
    /// returns the config with the map inlined, so it reproduces the run on its own.
    pub fn resolve(&self, scene_dir: &Path) -> Result<(Self, Map), ConfigError> {
        let (text, origin) = match &self.map {
            MapSource::Default => (DEFAULT_MAP.to_owned(), None),
            MapSource::Inline(text) => (text.clone(), None),
            MapSource::File(file) => {
                let path = scene_dir.join(file);
                let text = std::fs::read_to_string(&path).map_err(|e| {
                    ConfigError::new("map", format!("cannot read map file {}: {e}", path.display()))
                })?;
                (text, Some(path))
            }
        };
        let map = Map::parse(&text).map_err(|e| {
            let message = match &origin {
                Some(path) => format!("{}: {e}", path.display()),
                None => e.to_string(),
            };
            ConfigError::new("map", message)
        })?;
        self.supervisor.check(&map).map_err(|e| ConfigError::new("supervisor", e.message))?;
        let mut resolved = self.clone();
        if origin.is_some() {
            resolved.map = MapSource::Inline(text);
        }
        Ok((resolved, map))
    }
}

impl NavigationConfig {
    /// The map of a checked config (its map inlined by [`NavigationConfig::resolve`]).
    ///
    /// # Panics
    /// If the map is still a file, or does not parse: the config was not checked.
    pub fn checked_map(&self) -> Map {
        match &self.map {
            MapSource::Default => Map::default_map(),
            MapSource::Inline(text) => Map::parse(text).expect("invariant: a checked map parses"),
            MapSource::File(file) => {
                panic!("invariant: a checked navigation config has its map inline, not {file}")
            }
        }
    }
}
