//! Environments, agents and priority functions that scenes name: each registers under a name
//! with its own typed config, and a scene's `environment: Name(config)` or
//! `Custom(name: "Name", config: (…))` is read straight into that config type from the scene's
//! text — so a typo in it is an error with the scene's line, column and field, and its enums are
//! enums.
//!
//! Its parts: the contracts a part implements ([`NamedEnvironment`], [`NamedAgent`],
//! [`NamedPriority`] and what they are given: `contracts`), a scene's choice of one
//! ([`EnvironmentChoice`], [`AgentChoice`], [`PriorityChoice`]: `choice`), reading and writing a
//! choice as text (`read`), and here the [`Registry`] with the one in scope.
//!
//! The built-in environments and agents register exactly as a user's do:
//!
//! ```
//! use fleet_framework::prelude::*;
//! use fleet_framework::{ConfigError, ExpertFn, NamedEnvironment, Registry, SceneContext};
//! use serde::{Deserialize, Serialize};
//!
//! /// Robots on a line that must reach 0.
//! struct Line { x: Vec<f32>, start: f32 }
//!
//! #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct LineConfig { start: f32 }
//!
//! impl Environment for Line {
//!     fn spaces(&self) -> Spaces {
//!         Spaces::continuous(1, vec![-1.0], vec![1.0])
//!     }
//!     fn robots(&self) -> usize { self.x.len() }
//!     fn horizon(&self) -> u32 { 50 }
//!     fn observe(&self, i: usize, observation: &mut [f32]) { observation[0] = self.x[i]; }
//!     fn constraint(&self, i: usize) -> bool { self.x[i].abs() > 10.0 }
//!     fn step(&mut self, actions: &Batch, moving: &[bool], _rng: &mut FleetRng, moved: &mut [Moved]) {
//!         for i in 0..self.x.len() {
//!             if moving[i] {
//!                 self.x[i] += actions.row(i)[0];
//!                 moved[i] = Moved::sparse(self.x[i].abs() < 0.5);
//!             }
//!         }
//!     }
//!     fn reset(&mut self, i: usize, _rng: &mut FleetRng) { self.x[i] = self.start; }
//! }
//!
//! impl NamedEnvironment for Line {
//!     const NAME: &'static str = "Line";
//!     type Config = LineConfig;
//!     fn check(config: &LineConfig, _scene: &SceneContext<'_>) -> Result<LineConfig, ConfigError> {
//!         if !config.start.is_finite() {
//!             return Err(ConfigError::new("start", "must be a finite number"));
//!         }
//!         Ok(config.clone())
//!     }
//!     fn from_config(config: &LineConfig, robots: usize, _rng: &mut FleetRng) -> Self {
//!         Line { x: vec![config.start; robots], start: config.start }
//!     }
//!     /// Steps towards 0.
//!     fn supervisor(_config: &LineConfig, _env: &Self) -> Box<dyn Supervisor<Self>> {
//!         supervisor_fn(|env: &Line, i, _rng, action| action[0] = -env.x[i].clamp(-1.0, 1.0))
//!     }
//!     fn expert(_config: &LineConfig) -> Option<ExpertFn> {
//!         Some(Box::new(|obs: &[f32], action: &mut [f32]| action[0] = -obs[0].clamp(-1.0, 1.0)))
//!     }
//! }
//!
//! let mut registry = Registry::default();
//! registry.environment::<Line>();
//! let config: fleet_framework::EnvironmentChoice =
//!     registry.scope(|| ron::from_str("Line((start: 3.0))")).expect("a registered environment");
//! assert_eq!(config.name(), "Line");
//! assert_eq!(config.config::<Line>().map(|c| c.start), Some(3.0));
//! let typo: Result<fleet_framework::EnvironmentChoice, _> =
//!     registry.scope(|| ron::from_str("Custom(name: \"Line\", config: (strat: 3.0))"));
//! assert!(typo.unwrap_err().to_string().contains("strat"));
//! ```

mod choice;
mod contracts;
mod read;

pub use choice::*;
pub use contracts::*;
use read::*;

// What the parts share (they take it with `use super::*`).
use std::any::{Any, TypeId};
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::sync::Arc;

use bevy_app::App;
use serde::de::{self, DeserializeOwned, DeserializeSeed, EnumAccess, MapAccess, VariantAccess, Visitor};
use serde::ser::SerializeStructVariant;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::agent::{Agent, AgentPlugin};
use crate::config::ConfigError;
use crate::environment::{
    Env, Environment, EnvironmentPlugin, Moved, Sup, Supervisor, Transition, random_action,
};
use crate::fleet::Batch;
use crate::rng::{self, FleetRng};
use crate::{FleetConfig, FleetSeed};

/// The environments and agents scenes can name. A program registers its own beside the
/// built-in ones, and reads scenes within [`Registry::scope`] (the command line does this for
/// the registry it is given).
#[derive(Clone, Default)]
pub struct Registry {
    environments: Table<dyn EnvironmentSetup>,
    agents: Table<dyn AgentSetup>,
    priorities: Table<dyn PrioritySetup>,
    /// Plugins' own tables (one value per type), such as the corrective plugin's samplers.
    extensions: BTreeMap<TypeId, Arc<dyn Any + Send + Sync>>,
}

thread_local! {
    static CURRENT: RefCell<Vec<Registry>> = const { RefCell::new(Vec::new()) };
}

impl Registry {
    /// Makes environment `E` available to scenes under [`NamedEnvironment::NAME`] (replacing one
    /// registered under that name before).
    pub fn environment<E: NamedEnvironment>(&mut self) -> &mut Self {
        self.environments.insert(E::NAME, Arc::new(ReadEnvironment::<E>(std::marker::PhantomData)));
        self
    }

    /// Makes agent `A` available to scenes under [`NamedAgent::NAME`].
    pub fn agent<A: NamedAgent>(&mut self) -> &mut Self {
        self.agents.insert(A::NAME, Arc::new(ReadAgent::<A>(std::marker::PhantomData)));
        self
    }

    /// Makes priority function `P` available to scenes as `allocation: Custom(name: "<NAME>", …)`.
    pub fn priority<P: NamedPriority>(&mut self) -> &mut Self {
        self.priorities.insert(P::NAME, Arc::new(ReadPriority::<P>(std::marker::PhantomData)));
        self
    }

    /// Keeps `value` for the parts of a program that read scenes of other kinds — a plugin's own
    /// table of named parts, such as the corrective plugin's `SamplerRegistry` — replacing a value
    /// of the same type. Read back with [`Registry::extension`] or, within a scope,
    /// [`Registry::current_extension`].
    pub fn extend<T: Any + Send + Sync>(&mut self, value: T) -> &mut Self {
        self.extensions.insert(TypeId::of::<T>(), Arc::new(value));
        self
    }

    /// The value of type `T` kept with [`Registry::extend`], if any.
    pub fn extension<T: Any + Send + Sync>(&self) -> Option<&T> {
        self.extensions.get(&TypeId::of::<T>()).and_then(|v| v.downcast_ref())
    }

    /// A copy of the value of type `T` in the registry in scope on this thread, if a registry is
    /// in scope and holds one.
    pub fn current_extension<T: Any + Send + Sync + Clone>() -> Option<T> {
        Self::with_current(|registry| registry.and_then(|r| r.extension::<T>().cloned()))
    }

    /// The registered environments' names, sorted.
    pub fn environments(&self) -> Vec<&'static str> {
        self.environments.keys().copied().collect()
    }

    /// The registered agents' names, sorted.
    pub fn agents(&self) -> Vec<&'static str> {
        self.agents.keys().copied().collect()
    }

    /// The registered priority functions' names, sorted.
    pub fn priorities(&self) -> Vec<&'static str> {
        self.priorities.keys().copied().collect()
    }

    /// Runs `f` with this registry as the one scenes are read with (on this thread).
    pub fn scope<R>(&self, f: impl FnOnce() -> R) -> R {
        struct Pop;
        impl Drop for Pop {
            fn drop(&mut self) {
                CURRENT.with(|c| c.borrow_mut().pop());
            }
        }
        CURRENT.with(|c| c.borrow_mut().push(self.clone()));
        let _pop = Pop;
        f()
    }

    /// Whether scenes are being read within some registry's [`Registry::scope`] on this thread.
    pub fn in_scope() -> bool {
        CURRENT.with(|c| !c.borrow().is_empty())
    }

    fn with_current<R>(f: impl FnOnce(Option<&Registry>) -> R) -> R {
        CURRENT.with(|c| f(c.borrow().last()))
    }
}
