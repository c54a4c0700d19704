//! The built-in priority functions under the names scenes use, registered exactly as a user's
//! own are ([`NamedPriority`]): `Cur((…))`, `CurNoWarmup((…))`, `Ensemble((…))`,
//! `Thrifty((…))`, `BehaviorCloning`, `Random((…))` and `BudgetRandom((…))`.
//!
//! Three of them are C.U.R. with a fixed order or warmup: each is its own type, so that a scene
//! names it and its config says only what it lets a scene choose.

use fleet_framework::prelude::*;
use fleet_framework::{ConfigError, NonNegative, PriorityNeeds, Reasons, Registry};
use serde::{Deserialize, Serialize};

use super::{
    BudgetRandomConfig, BudgetRandomPriority, CurConfig, CurPriority, RandomConfig, RandomPriority,
    ThriftyConfig, ThriftyPriority,
};

/// Registers the built-in priority functions in `registry`.
pub fn register(registry: &mut Registry) -> &mut Registry {
    registry
        .priority::<CurPriority>()
        .priority::<CurNoWarmup>()
        .priority::<Ensemble>()
        .priority::<ThriftyPriority>()
        .priority::<BehaviorCloning>()
        .priority::<RandomPriority>()
        .priority::<BudgetRandomPriority>()
}

impl Named<Priorities> for CurPriority {
    const NAME: &'static str = "Cur";
    type Config = CurConfig;

    /// A run that lies inside the warmup never sends a human to a violator.
    fn warnings(config: &CurConfig, scene: &SceneContext<'_>) -> Vec<ConfigError> {
        let steps = scene.fleet.steps;
        if config.warmup < steps {
            return Vec::new();
        }
        vec![ConfigError::new(
            "warmup",
            format!(
                "{} steps, and the run ({steps} steps) lies inside C.U.R.'s warmup: violators idle \
                 throughout and no human is ever sent to them; use a warmup below the steps (the paper's T/10)",
                config.warmup
            ),
        )]
    }
}

impl NamedPriority for CurPriority {
    fn from_config(config: &CurConfig, _fleet: &FleetConfig) -> Result<Self, ConfigError> {
        CurPriority::new(config.clone())
    }
}

impl Named<Priorities> for ThriftyPriority {
    const NAME: &'static str = "Thrifty";
    type Config = ThriftyConfig;
}

impl NamedPriority for ThriftyPriority {
    fn from_config(config: &ThriftyConfig, _fleet: &FleetConfig) -> Result<Self, ConfigError> {
        Ok(ThriftyPriority::new(config.clone()))
    }

    /// It ranks by goal risk.
    fn needs(_config: &ThriftyConfig) -> PriorityNeeds {
        PriorityNeeds { goal_risk: true }
    }
}

impl Named<Priorities> for RandomPriority {
    const NAME: &'static str = "Random";
    type Config = RandomConfig;
}

impl NamedPriority for RandomPriority {
    fn from_config(config: &RandomConfig, _fleet: &FleetConfig) -> Result<Self, ConfigError> {
        Ok(RandomPriority::new(config.clone()))
    }
}

impl Named<Priorities> for BudgetRandomPriority {
    const NAME: &'static str = "BudgetRandom";
    type Config = BudgetRandomConfig;

    /// A budget beyond the humans' time cannot be spent.
    fn warnings(config: &BudgetRandomConfig, scene: &SceneContext<'_>) -> Vec<ConfigError> {
        let available = scene.fleet.humans as f64 * scene.fleet.steps as f64;
        if config.budget.get() <= available {
            return Vec::new();
        }
        vec![ConfigError::new(
            "budget",
            format!(
                "{} human actions is more than the humans have (M · T = {available}): the budget cannot be spent",
                config.budget.get()
            ),
        )]
    }
}

impl NamedPriority for BudgetRandomPriority {
    fn from_config(config: &BudgetRandomConfig, fleet: &FleetConfig) -> Result<Self, ConfigError> {
        Ok(BudgetRandomPriority::new(config.clone(), fleet.steps))
    }
}

/// C.U.R.(-w): C.U.R. without the warmup (the paper's ablation); its config is C.U.R.'s with
/// `warmup` 0.
#[derive(Clone, Debug)]
pub struct CurNoWarmup(CurPriority);

impl Named<Priorities> for CurNoWarmup {
    const NAME: &'static str = "CurNoWarmup";
    type Config = CurConfig;
}

impl NamedPriority for CurNoWarmup {
    fn from_config(config: &CurConfig, _fleet: &FleetConfig) -> Result<Self, ConfigError> {
        if config.warmup != 0 {
            return Err(ConfigError::new("warmup", "CurNoWarmup has no warmup: use Cur for one"));
        }
        CurPriority::new(config.clone()).map(Self)
    }
}

/// Scene configuration of [`Ensemble`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnsembleConfig {
    /// û: robots with uncertainty at or above this are ranked by it.
    pub uncertainty_threshold: NonNegative,
}

/// Fleet-EnsembleDAgger: uncertain robots above the threshold, then violators (C.U.R. in the
/// order `UC`).
#[derive(Clone, Debug)]
pub struct Ensemble(CurPriority);

impl Named<Priorities> for Ensemble {
    const NAME: &'static str = "Ensemble";
    type Config = EnsembleConfig;
}

impl NamedPriority for Ensemble {
    fn from_config(config: &EnsembleConfig, _fleet: &FleetConfig) -> Result<Self, ConfigError> {
        let cur = CurConfig {
            order: "UC".into(),
            uncertainty_threshold: config.uncertainty_threshold,
            ..CurConfig::default()
        };
        CurPriority::new(cur).map(Self)
    }
}

/// Behavior Cloning's allocation, C-prioritization: humans only hard-reset violators (C.U.R. in
/// the order `C`). A scene names it without a config: `allocation: BehaviorCloning`.
#[derive(Clone, Debug)]
pub struct BehaviorCloning(CurPriority);

impl Named<Priorities> for BehaviorCloning {
    const NAME: &'static str = "BehaviorCloning";
    type Config = ();
}

impl NamedPriority for BehaviorCloning {
    fn from_config(_config: &(), _fleet: &FleetConfig) -> Result<Self, ConfigError> {
        CurPriority::new(CurConfig { order: "C".into(), ..CurConfig::default() }).map(Self)
    }
}

/// The three are C.U.R. itself, ranking, explaining and saving as it does.
macro_rules! as_cur {
    ($($preset:ty),*) => {$(
        impl PriorityFunction for $preset {
            fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>) {
                self.0.rank(context, rng, ranking)
            }
            fn save_state(&self) -> Result<Vec<u8>, StateError> {
                self.0.save_state()
            }
            fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
                self.0.restore_state(state)
            }
            fn reasons(&self, context: &PriorityContext<'_>, i: usize) -> Reasons {
                self.0.reasons(context, i)
            }
        }
    )*};
}

as_cur!(CurNoWarmup, Ensemble, BehaviorCloning);
