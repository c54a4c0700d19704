//! Environments, agents and priority functions that scenes name: each registers under a name
//! with its own typed config, and a scene's `environment: Name(config)` or
//! `Custom(name: "Name", config: (…))` is read straight into that config type from the scene's
//! text — so a typo in it is an error with the scene's line, column and field, and its enums are
//! enums.
//!
//! Its parts: what every part shares whatever its kind ([`Named`]: a name, a typed config, its
//! check and warnings) and what a kind is ([`Kind`]: `kind`); the contracts of this crate's
//! three kinds ([`NamedEnvironment`], [`NamedAgent`], [`NamedPriority`] and what they are given:
//! `contracts`) and what the framework does with a chosen one of each (`kinds`); a scene's
//! choice of a part of any kind ([`Choice`]: `choice`), reading and writing it as text
//! (`read`); and here the [`Registry`] with the one in scope.
//!
//! The built-in environments and agents register exactly as a user's do:
//!
//! ```
//! use fleet_framework::prelude::*;
//! use fleet_framework::{ConfigError, Environments, ExpertFn, Named, NamedEnvironment, Registry, SceneContext};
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
//! impl Named<Environments> for Line {
//!     const NAME: &'static str = "Line";
//!     type Config = LineConfig;
//!     fn check(config: &LineConfig, _scene: &SceneContext<'_>) -> Result<LineConfig, ConfigError> {
//!         if !config.start.is_finite() {
//!             return Err(ConfigError::new("start", "must be a finite number"));
//!         }
//!         Ok(config.clone())
//!     }
//! }
//!
//! impl NamedEnvironment for Line {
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
mod kind;
mod kinds;
mod read;

pub use choice::*;
pub use contracts::*;
use kind::*;
pub use kind::{Form, Kind, Named, SceneConfig, config_of};
pub use kinds::*;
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
use crate::environment::{Env, Environment, EnvironmentPlugin, Sup, Supervisor, Transition, random_action};
use crate::fleet::Batch;
use crate::offline::{OFFLINE_ROBOTS, roll_out_batched, roll_out_offline};
use crate::rng::{self, FleetRng};
use crate::{FleetConfig, FleetSeed};

/// The parts scenes can name, by kind: environments, agents and priority functions, and the
/// kinds of other applications (a corrective study's samplers). A program registers its own
/// beside the built-in ones, and reads scenes within [`Registry::scope`] (the command line does
/// this for the registry it is given).
#[derive(Clone, Default)]
pub struct Registry {
    /// Per kind (by its type), its parts by name, each an [`Entry`] of that kind.
    kinds: BTreeMap<TypeId, BTreeMap<&'static str, Arc<dyn Any + Send + Sync>>>,
}

thread_local! {
    static CURRENT: RefCell<Vec<Registry>> = const { RefCell::new(Vec::new()) };
}

impl Registry {
    /// Makes part `P` of kind `K` available to scenes under [`Named::NAME`] (replacing one
    /// registered under that name before), with what the kind does with it. A kind's own method
    /// ([`Registry::environment`], say) calls this; a program calls those.
    pub fn register<K: Kind, P: Named<K>>(&mut self, behaviour: Arc<K::Behaviour>) -> &mut Self {
        if let std::collections::btree_map::Entry::Vacant(kind) = self.kinds.entry(TypeId::of::<K>()) {
            kind.insert(BTreeMap::new());
            K::builtin(self);
        }
        let table = self.kinds.get_mut(&TypeId::of::<K>()).expect("invariant: inserted above");
        table.insert(P::NAME, Arc::new(Entry::<K>::of::<P>(behaviour)));
        self
    }

    /// Makes environment `E` available to scenes under its [`Named::NAME`].
    pub fn environment<E: NamedEnvironment>(&mut self) -> &mut Self {
        self.register::<Environments, E>(Arc::new(BehaviourOf::<E>::default()))
    }

    /// Makes agent `A` available to scenes under its [`Named::NAME`].
    pub fn agent<A: NamedAgent>(&mut self) -> &mut Self {
        self.register::<Agents, A>(Arc::new(BehaviourOf::<A>::default()))
    }

    /// Makes priority function `P` available to scenes as `allocation: Custom(name: "<NAME>", …)`.
    pub fn priority<P: NamedPriority>(&mut self) -> &mut Self {
        self.register::<Priorities, P>(Arc::new(BehaviourOf::<P>::default()))
    }

    /// The names of the registered parts of kind `K`, sorted (its built-in ones when none is
    /// registered).
    pub fn names<K: Kind>(&self) -> Vec<&'static str> {
        let names = |registry: &Registry| {
            registry.kinds.get(&TypeId::of::<K>()).map_or_else(Vec::new, |t| t.keys().copied().collect())
        };
        if self.kinds.contains_key(&TypeId::of::<K>()) {
            names(self)
        } else {
            names(&Self::builtin_of::<K>())
        }
    }

    /// The registered environments' names, sorted.
    pub fn environments(&self) -> Vec<&'static str> {
        self.names::<Environments>()
    }

    /// The registered agents' names, sorted.
    pub fn agents(&self) -> Vec<&'static str> {
        self.names::<Agents>()
    }

    /// The registered priority functions' names, sorted.
    pub fn priorities(&self) -> Vec<&'static str> {
        self.names::<Priorities>()
    }

    /// Part `name` of kind `K`: registered here, or among the kind's built-in ones when none of
    /// the kind is.
    fn entry<K: Kind>(&self, name: &str) -> Option<Entry<K>> {
        let any = match self.kinds.get(&TypeId::of::<K>()) {
            Some(table) => table.get(name).cloned(),
            None => Self::builtin_of::<K>().kinds.get(&TypeId::of::<K>()).and_then(|t| t.get(name).cloned()),
        };
        any.map(|entry| {
            entry.downcast_ref::<Entry<K>>().expect("invariant: a kind's table holds its entries").clone()
        })
    }

    /// A registry of kind `K`'s built-in parts alone (none for a kind without).
    fn builtin_of<K: Kind>() -> Registry {
        let mut registry = Registry::default();
        K::builtin(&mut registry);
        registry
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
