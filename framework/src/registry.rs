//! Environments and agents that scenes name: each registers under a name with its own typed
//! config, and a scene's `environment: Name(config)` or `Custom(name: "Name", config: (…))` is
//! read straight into that config type from the scene's text — so a typo in it is an error with
//! the scene's line, column and field, and its enums are enums.
//!
//! The built-in environments and agents register exactly as a user's do:
//!
//! ```
//! use std::path::Path;
//! use fleet_framework::prelude::*;
//! use fleet_framework::{ConfigError, ExpertFn, NamedEnvironment, Registry};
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
//!         Spaces { observation_dims: 1, image: None, action: ActionSpace::Continuous { low: vec![-1.0], high: vec![1.0] } }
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
//! /// Steps towards 0.
//! struct Home;
//! impl Supervisor<Line> for Home {
//!     fn act(&mut self, env: &Line, i: usize, _rng: &mut FleetRng, action: &mut [f32]) {
//!         action[0] = -env.x[i].clamp(-1.0, 1.0);
//!     }
//! }
//!
//! impl NamedEnvironment for Line {
//!     const NAME: &'static str = "Line";
//!     type Config = LineConfig;
//!     fn check(config: &LineConfig, _scene_dir: &Path) -> Result<LineConfig, ConfigError> {
//!         if !config.start.is_finite() {
//!             return Err(ConfigError::new("start", "must be a finite number"));
//!         }
//!         Ok(config.clone())
//!     }
//!     fn from_config(config: &LineConfig, robots: usize, _rng: &mut FleetRng) -> Self {
//!         Line { x: vec![config.start; robots], start: config.start }
//!     }
//!     fn supervisor(_config: &LineConfig, _env: &Self) -> Box<dyn Supervisor<Self>> {
//!         Box::new(Home)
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

use rand::Rng;

use crate::agent::{Agent, AgentPlugin};
use crate::environment::{
    ActionSpace, Env, Environment, EnvironmentPlugin, Moved, Sup, Supervisor, Transition,
};
use crate::fleet::Batch;
use crate::rng::{self, FleetRng};
use crate::{FleetConfig, FleetSeed};

/// The supervisor's action as a function of a robot's observation (`observation → action`).
pub type ExpertFn = Box<dyn Fn(&[f32], &mut [f32]) + Send + Sync>;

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

/// What a scene config type must be: plain serde data that can be compared and printed.
pub trait SceneConfig:
    Serialize + DeserializeOwned + Clone + PartialEq + fmt::Debug + Send + Sync + 'static
{
}

impl<T: Serialize + DeserializeOwned + Clone + PartialEq + fmt::Debug + Send + Sync + 'static> SceneConfig
    for T
{
}

/// An environment that scenes can name. Implement it for your environment, register it with
/// [`Registry::environment`], and a scene can say `environment: <NAME>(config)` (or
/// `Custom(name: "<NAME>", config: (…))`). `run`, `eval`, `check` and `sweep` need nothing else of
/// it.
///
/// A complete one with its supervisor, compiled and run as a test, opens this module's
/// documentation ([`Registry`]).
pub trait NamedEnvironment: Environment + Sized {
    /// The name scenes use.
    const NAME: &'static str;
    /// Its scene configuration.
    type Config: SceneConfig;
    /// Checks `config` and resolves what it names relative to the scene's directory (a file it
    /// reads, say), returning the config that reproduces the run on its own: what a run's
    /// `scene.ron` records. Errors name the field inside the config.
    fn check(config: &Self::Config, _scene_dir: &Path) -> Result<Self::Config, ConfigError> {
        Ok(config.clone())
    }
    /// The environment with `robots` robots; `rng` is the environment's stream, which goes on
    /// driving its soft resets and noise in the run.
    fn from_config(config: &Self::Config, robots: usize, rng: &mut FleetRng) -> Self;
    /// The human supervisors' policy π_H (what teleoperation executes).
    fn supervisor(config: &Self::Config, env: &Self) -> Box<dyn Supervisor<Self>>;
    /// The supervisor's action as a function of an observation, for the `Expert` agent; `None`
    /// (the default) where the observation does not determine it (images, hidden state).
    fn expert(_config: &Self::Config) -> Option<ExpertFn> {
        None
    }
    /// About `transitions` offline task demonstrations, for pretraining a learner. By default
    /// the supervisor from fresh starts on [`OFFLINE_ROBOTS`] robots of their own, each episode
    /// until success, a violation or the horizon ([`roll_out_offline`]).
    fn demonstrations(
        config: &Self::Config,
        _env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        let mut scratch = Self::from_config(config, OFFLINE_ROBOTS, rng);
        let mut supervisor = Self::supervisor(config, &scratch);
        roll_out_offline(&mut scratch, transitions, rng, |env, i, rng, action| {
            supervisor.act(env, i, rng, action)
        })
    }
    /// About `transitions` offline transitions labelled with c of their next state, for the
    /// safety critic. By default uniformly random actions from fresh starts, so that robots run
    /// into the constraint.
    fn constraint_data(
        config: &Self::Config,
        _env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        let mut scratch = Self::from_config(config, OFFLINE_ROBOTS, rng);
        let space = scratch.spaces().action;
        roll_out_offline(&mut scratch, transitions, rng, |_, _, rng, action| {
            random_action(&space, rng, action)
        })
    }
}

/// How many robots of its own an environment's default offline rollouts use.
pub const OFFLINE_ROBOTS: usize = 32;

/// Rolls `policy` out on every robot of `env` until `transitions` transitions are recorded: each
/// robot from its current state, and reset when it succeeds, violates or reaches the horizon.
pub fn roll_out_offline<E: Environment>(
    env: &mut E,
    transitions: usize,
    rng: &mut FleetRng,
    mut policy: impl FnMut(&E, usize, &mut FleetRng, &mut [f32]),
) -> Vec<Transition> {
    let robots = env.robots();
    let spaces = env.spaces();
    let mut observations = Batch::zeros(robots, spaces.observation_dims);
    let mut actions = Batch::zeros(robots, spaces.action.dims());
    let mut next = vec![0.0f32; spaces.observation_dims];
    let moving = vec![true; robots];
    let mut moved = vec![Moved::default(); robots];
    let mut elapsed = vec![0u32; robots];
    let mut out = Vec::with_capacity(transitions);
    while out.len() < transitions && robots > 0 {
        for i in 0..robots {
            env.observe(i, observations.row_mut(i));
            policy(env, i, rng, actions.row_mut(i));
            spaces.action.clip(actions.row_mut(i));
        }
        env.step(&actions, &moving, rng, &mut moved);
        for i in 0..robots {
            env.observe(i, &mut next);
            elapsed[i] += 1;
            let constraint = env.constraint(i);
            let success = moved[i].success;
            let done = success || constraint || elapsed[i] >= env.horizon();
            out.push(Transition {
                observation: observations.row(i).to_vec(),
                action: actions.row(i).to_vec(),
                next_observation: next.clone(),
                reward: moved[i].reward,
                constraint,
                success,
                done,
            });
            if done {
                env.reset(i, rng);
                elapsed[i] = 0;
            }
        }
    }
    out.truncate(transitions);
    out
}

/// A uniformly random action of `space`.
pub fn random_action(space: &ActionSpace, rng: &mut FleetRng, action: &mut [f32]) {
    match space {
        ActionSpace::Continuous { low, high } => {
            for ((a, lo), hi) in action.iter_mut().zip(low).zip(high) {
                *a = rng.random_range(*lo..=*hi);
            }
        }
        ActionSpace::Discrete { n } => action[0] = rng.random_range(0..*n) as f32,
    }
}

/// An environment's offline data, for the agent being built.
pub trait OfflineData {
    /// See [`NamedEnvironment::demonstrations`].
    fn demonstrations(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition>;
    /// See [`NamedEnvironment::constraint_data`].
    fn constraint_data(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition>;
}

struct OfflineOf<'a, E: NamedEnvironment> {
    config: &'a E::Config,
    env: &'a E,
}

impl<E: NamedEnvironment> OfflineData for OfflineOf<'_, E> {
    fn demonstrations(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        E::demonstrations(self.config, self.env, transitions, rng)
    }
    fn constraint_data(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition> {
        E::constraint_data(self.config, self.env, transitions, rng)
    }
}

/// What an agent is built from: the environment it acts in and the run's settings.
pub struct AgentContext<'a> {
    /// The environment (for its spaces).
    pub environment: &'a dyn Environment,
    /// Its offline demonstrations and constraint data.
    pub offline: &'a dyn OfflineData,
    /// The supervisor's action from an observation, where the environment has one.
    pub expert: Option<ExpertFn>,
    /// N, M, t_T, t_R and T.
    pub fleet: &'a FleetConfig,
    /// The run's seed (derive the agent's streams from it with [`rng::stream`]).
    pub seed: u64,
    /// Whether to pretrain on offline data (false for an agent about to load a checkpoint).
    pub pretrain: bool,
    /// Where a pretraining agent reports how far it is: `(phase, done, total)`, e.g.
    /// `("policy", 300, 1000)`; `None` when nobody watches.
    pub progress: Option<&'a PretrainingProgress<'a>>,
}

/// A pretraining progress report: `(phase, steps done, steps in the phase)`.
pub type PretrainingProgress<'a> = dyn Fn(&str, usize, usize) + Sync + 'a;

/// An agent that scenes can name: implement it for your agent, register it with
/// [`Registry::agent`], and a scene can say `agent: <NAME>(config)` (or `Custom(…)`).
/// A complete one, compiled and run as a test, is in [`Agent`](crate::Agent)'s documentation.
pub trait NamedAgent: Agent + Sized {
    /// The name scenes use.
    const NAME: &'static str;
    /// Its scene configuration.
    type Config: SceneConfig;
    /// Checks `config` for the scene's `environment` before anything is built; errors name the
    /// field inside the config.
    fn check(_config: &Self::Config, _environment: &EnvironmentChoice) -> Result<(), ConfigError> {
        Ok(())
    }
    /// The agent, built (and pretrained, if `context.pretrain`) for `context.environment`.
    fn from_config(config: &Self::Config, context: AgentContext<'_>) -> Result<Self, ConfigError>;
    /// What an agent of `config` does, for the parts of a program that treat agents differently
    /// (see [`AgentCapabilities`]). The default: no pretraining, no checkpoint file, goal risk
    /// estimated (a priority function that ranks by it is trusted to get it).
    fn capabilities(_config: &Self::Config) -> AgentCapabilities {
        AgentCapabilities::default()
    }
}

/// What an agent declares about itself, asked instead of its type: whether its pretraining is
/// worth sharing between runs and showing, whether a priority function that ranks by goal risk
/// can use it, and how a checkpoint of it is found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AgentCapabilities {
    /// Building it pretrains on offline data ([`AgentContext::pretrain`]): `fleet` shares the
    /// pretrained state between runs of the same key and shows its progress.
    pub pretrains: bool,
    /// It estimates goal risk (the [`RobotMetrics::risk`](crate::RobotMetrics::risk) of a goal
    /// critic), which Fleet-ThriftyDAgger ranks by.
    pub goal_risk: bool,
    /// The file a checkpoint directory of it holds ([`Agent::save`]), by which `fleet eval
    /// --checkpoint` finds one; `None` for an agent without weights to load.
    pub checkpoint_file: Option<&'static str>,
}

impl Default for AgentCapabilities {
    fn default() -> Self {
        Self { pretrains: false, goal_risk: true, checkpoint_file: None }
    }
}

/// A priority function that scenes can name: implement it for yours, register it with
/// [`Registry::priority`], and a scene can say `allocation: Custom(name: "<NAME>", config: (…))`
/// (or `<NAME>((…))` when the name is an identifier). Its config is read from the scene's text
/// into [`NamedPriority::Config`], so a typo in it is an error with the scene's line and column.
///
/// ```
/// use fleet_framework::prelude::*;
/// use fleet_framework::{ConfigError, PriorityChoice};
/// use serde::{Deserialize, Serialize};
///
/// /// Violators only, lowest index first.
/// struct Violators { skip: usize }
///
/// #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
/// #[serde(deny_unknown_fields)]
/// struct ViolatorsConfig { skip: usize }
///
/// impl PriorityFunction for Violators {
///     fn rank(&mut self, context: &PriorityContext<'_>, _rng: &mut FleetRng, ranking: &mut Vec<usize>) {
///         let violators = context.metrics.iter().enumerate().filter(|(_, m)| m.constraint);
///         ranking.extend(violators.map(|(i, _)| i).skip(self.skip));
///     }
/// }
///
/// impl NamedPriority for Violators {
///     const NAME: &'static str = "violators";
///     type Config = ViolatorsConfig;
///     fn from_config(config: &ViolatorsConfig, fleet: &FleetConfig) -> Result<Self, ConfigError> {
///         if config.skip >= fleet.robots {
///             return Err(ConfigError::new("skip", "must be below the number of robots"));
///         }
///         Ok(Violators { skip: config.skip })
///     }
/// }
///
/// let mut registry = Registry::default();
/// registry.priority::<Violators>();
/// let choice: PriorityChoice = registry
///     .scope(|| ron::from_str("Custom(name: \"violators\", config: (skip: 1))"))
///     .expect("a registered priority function");
/// assert_eq!(choice.config::<Violators>(), Some(&ViolatorsConfig { skip: 1 }));
/// let fleet = FleetConfig { robots: 1, humans: 1, min_teleop: 5, hard_reset: 5, steps: 10 };
/// assert_eq!(choice.check(&fleet).unwrap_err().field, "config.skip");
/// ```
pub trait NamedPriority: crate::PriorityFunction + Sized {
    /// The name scenes use.
    const NAME: &'static str;
    /// Its scene configuration.
    type Config: SceneConfig;
    /// The function for the fleet `fleet`, or what is wrong with `config` (errors name the field
    /// inside the config). `fleet check` calls it too, so a bad value fails before a run.
    fn from_config(config: &Self::Config, fleet: &FleetConfig) -> Result<Self, ConfigError>;
}

/// The environment a scene names, with its typed config.
pub struct EnvironmentChoice(Box<dyn EnvironmentSetup>, Form);

/// The agent a scene names, with its typed config.
pub struct AgentChoice(Box<dyn AgentSetup>, Form);

/// The priority function a scene names (its `allocation`), built-in or a user's, with its typed
/// config.
pub struct PriorityChoice(Box<dyn PrioritySetup>, Form);

/// How a scene wrote a choice, so that it is written back (and overridden) the same way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Form {
    /// `Name(config)`: the config's fields are the choice's (`environment.pad`).
    Named,
    /// `Custom(name: "Name", config: (…))`: they are under `config` (`environment.config.pad`).
    Custom,
}

/// The environment, as the parts of the framework that run it see it.
trait EnvironmentSetup: Send + Sync {
    fn name(&self) -> &'static str;
    fn config(&self) -> &dyn Any;
    fn serialized(&self) -> &dyn erased_serde::Serialize;
    fn debug(&self) -> &dyn fmt::Debug;
    fn boxed(&self) -> Box<dyn EnvironmentSetup>;
    fn check(&self, scene_dir: &Path) -> Result<Box<dyn EnvironmentSetup>, ConfigError>;
    fn with_built(
        &self,
        robots: usize,
        rng: &mut FleetRng,
        f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData),
    );
    fn install(&self, app: &mut App);
    fn with_installed(&self, app: &App, f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData));
    fn expert(&self) -> Option<ExpertFn>;
    fn roll_out(&self, episodes: usize, seed: u64, agent: Option<&mut dyn Agent>) -> crate::eval::EvalReport;
}

trait PrioritySetup: Send + Sync {
    fn name(&self) -> &'static str;
    fn config(&self) -> &dyn Any;
    fn serialized(&self) -> &dyn erased_serde::Serialize;
    fn debug(&self) -> &dyn fmt::Debug;
    fn boxed(&self) -> Box<dyn PrioritySetup>;
    fn check(&self, fleet: &FleetConfig) -> Result<(), ConfigError>;
    fn install(&self, app: &mut App) -> Result<(), ConfigError>;
}

trait AgentSetup: Send + Sync {
    fn name(&self) -> &'static str;
    fn config(&self) -> &dyn Any;
    fn serialized(&self) -> &dyn erased_serde::Serialize;
    fn debug(&self) -> &dyn fmt::Debug;
    fn boxed(&self) -> Box<dyn AgentSetup>;
    fn check(&self, environment: &EnvironmentChoice) -> Result<(), ConfigError>;
    fn build(&self, context: AgentContext<'_>) -> Result<Box<dyn Agent>, ConfigError>;
    fn installer(&self, context: AgentContext<'_>) -> Result<Installer, ConfigError>;
    fn capabilities(&self) -> AgentCapabilities;
}

/// Adds a built agent to an app.
type Installer = Box<dyn FnOnce(&mut App) + Send>;

/// The accessors every setup has alike: its registered name, and its config as a value, as
/// something to serialize and as something to print, and a copy of it.
macro_rules! setup_accessors {
    ($name:expr, $setup:ident) => {
        fn name(&self) -> &'static str {
            $name
        }
        fn config(&self) -> &dyn Any {
            &self.0
        }
        fn serialized(&self) -> &dyn erased_serde::Serialize {
            &self.0
        }
        fn debug(&self) -> &dyn fmt::Debug {
            &self.0
        }
        fn boxed(&self) -> Box<dyn $setup> {
            Box::new(Self(self.0.clone()))
        }
    };
}

struct EnvironmentOf<E: NamedEnvironment>(E::Config);

struct AgentOf<A: NamedAgent>(A::Config);

struct PriorityOf<P: NamedPriority>(P::Config);

impl<P: NamedPriority> PrioritySetup for PriorityOf<P> {
    setup_accessors!(P::NAME, PrioritySetup);
    fn check(&self, fleet: &FleetConfig) -> Result<(), ConfigError> {
        P::from_config(&self.0, fleet).map(drop)
    }
    fn install(&self, app: &mut App) -> Result<(), ConfigError> {
        let fleet = app.world().resource::<FleetConfig>().clone();
        let function = P::from_config(&self.0, &fleet)?;
        app.add_plugins(crate::PriorityPlugin::new(function));
        Ok(())
    }
}

impl<E: NamedEnvironment> EnvironmentSetup for EnvironmentOf<E> {
    setup_accessors!(E::NAME, EnvironmentSetup);
    fn check(&self, scene_dir: &Path) -> Result<Box<dyn EnvironmentSetup>, ConfigError> {
        Ok(Box::new(Self(E::check(&self.0, scene_dir)?)))
    }
    fn with_built(
        &self,
        robots: usize,
        rng: &mut FleetRng,
        f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData),
    ) {
        let env = E::from_config(&self.0, robots, rng);
        f(&env, &OfflineOf::<E> { config: &self.0, env: &env });
    }
    fn install(&self, app: &mut App) {
        let seed = app.world().resource::<FleetSeed>().0;
        let robots = app.world().resource::<FleetConfig>().robots;
        let mut env_rng = rng::stream(seed, "environment");
        let env = E::from_config(&self.0, robots, &mut env_rng);
        let supervisor = E::supervisor(&self.0, &env);
        app.add_plugins(EnvironmentPlugin::new(
            Env { env, rng: env_rng },
            Sup { supervisor, rng: rng::stream(seed, "supervisor") },
        ));
    }
    fn with_installed(&self, app: &App, f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData)) {
        let env = &app.world().resource::<Env<E>>().env;
        f(env, &OfflineOf::<E> { config: &self.0, env });
    }
    fn expert(&self) -> Option<ExpertFn> {
        E::expert(&self.0)
    }
    fn roll_out(&self, episodes: usize, seed: u64, agent: Option<&mut dyn Agent>) -> crate::eval::EvalReport {
        let mut env_rng = rng::stream(seed, "eval-environment");
        let env = E::from_config(&self.0, episodes, &mut env_rng);
        let supervisor = E::supervisor(&self.0, &env);
        crate::eval::roll_out(env, supervisor, agent, env_rng)
    }
}

impl<A: NamedAgent> AgentSetup for AgentOf<A> {
    setup_accessors!(A::NAME, AgentSetup);
    fn check(&self, environment: &EnvironmentChoice) -> Result<(), ConfigError> {
        A::check(&self.0, environment)
    }
    fn build(&self, context: AgentContext<'_>) -> Result<Box<dyn Agent>, ConfigError> {
        Ok(Box::new(A::from_config(&self.0, context)?))
    }
    fn installer(&self, context: AgentContext<'_>) -> Result<Installer, ConfigError> {
        let agent = A::from_config(&self.0, context)?;
        Ok(Box::new(move |app: &mut App| {
            app.add_plugins(AgentPlugin::new(agent));
        }))
    }
    fn capabilities(&self) -> AgentCapabilities {
        A::capabilities(&self.0)
    }
}

impl EnvironmentChoice {
    /// The environment `E` with `config`.
    pub fn new<E: NamedEnvironment>(config: E::Config) -> Self {
        Self(Box::new(EnvironmentOf::<E>(config)), Form::Named)
    }

    /// The config checked, and resolved against the scene's directory (see
    /// [`NamedEnvironment::check`]). Errors name the field as the scene wrote it (under `config`
    /// for `Custom(…)`).
    pub fn check(&self, scene_dir: &Path) -> Result<Self, ConfigError> {
        self.0.check(scene_dir).map(|setup| Self(setup, self.1)).map_err(|e| self.1.within(e))
    }

    /// Calls `f` with a stand-alone environment of `robots` robots and its offline data (for
    /// building an agent, or a look at its spaces).
    pub fn with_built<R>(
        &self,
        robots: usize,
        rng: &mut FleetRng,
        f: impl FnOnce(&dyn Environment, &dyn OfflineData) -> R,
    ) -> R {
        let mut f = Some(f);
        let mut out = None;
        self.0.with_built(robots, rng, &mut |env, offline| {
            out = f.take().map(|f| f(env, offline));
        });
        out.expect("invariant: the environment calls back once")
    }

    /// Installs the environment and its supervisor on a fleet app (after the `FleetPlugin`),
    /// on the run's streams `environment` and `supervisor`.
    pub fn install(&self, app: &mut App) {
        self.0.install(app);
    }

    /// Calls `f` with the environment [`Self::install`] put on `app` and its offline data.
    pub fn with_installed<R>(&self, app: &App, f: impl FnOnce(&dyn Environment, &dyn OfflineData) -> R) -> R {
        let mut f = Some(f);
        let mut out = None;
        self.0.with_installed(app, &mut |env, offline| {
            out = f.take().map(|f| f(env, offline));
        });
        out.expect("invariant: the environment calls back once")
    }

    /// The supervisor's action from an observation, where the environment has one.
    pub fn expert(&self) -> Option<ExpertFn> {
        self.0.expert()
    }

    /// Rolls out `agent` (the supervisor when `None`) for one episode on each of `episodes`
    /// robots side by side, on the stream `eval-environment` of `seed`.
    pub fn roll_out(
        &self,
        episodes: usize,
        seed: u64,
        agent: Option<&mut dyn Agent>,
    ) -> crate::eval::EvalReport {
        self.0.roll_out(episodes, seed, agent)
    }
}

impl AgentChoice {
    /// The agent `A` with `config`.
    pub fn new<A: NamedAgent>(config: A::Config) -> Self {
        Self(Box::new(AgentOf::<A>(config)), Form::Named)
    }

    /// Checks the config for `environment` (see [`NamedAgent::check`]). Errors name the field
    /// as the scene wrote it (under `config` for `Custom(…)`).
    pub fn check(&self, environment: &EnvironmentChoice) -> Result<(), ConfigError> {
        self.0.check(environment).map_err(|e| self.1.within(e))
    }

    /// What the agent declares about itself ([`NamedAgent::capabilities`]).
    pub fn capabilities(&self) -> AgentCapabilities {
        self.0.capabilities()
    }

    /// The agent, boxed.
    pub fn build(&self, context: AgentContext<'_>) -> Result<Box<dyn Agent>, ConfigError> {
        self.0.build(context)
    }

    /// Builds the agent for the environment installed on `app` (pretrained, if `pretrain`,
    /// reporting to `progress`) and installs it, as its own type: `AgentRes<YourAgent>` is the
    /// resource.
    pub fn install(
        &self,
        app: &mut App,
        environment: &EnvironmentChoice,
        pretrain: bool,
        progress: Option<&PretrainingProgress<'_>>,
    ) -> Result<(), ConfigError> {
        let fleet = app.world().resource::<FleetConfig>().clone();
        let seed = app.world().resource::<FleetSeed>().0;
        let expert = environment.expert();
        let installer = environment.with_installed(app, |environment, offline| {
            self.0.installer(AgentContext {
                environment,
                offline,
                expert,
                fleet: &fleet,
                seed,
                pretrain,
                progress,
            })
        })?;
        installer(app);
        Ok(())
    }
}

impl PriorityChoice {
    /// The priority function `P` with `config`, as a scene's `Custom(name: …, config: …)`.
    pub fn new<P: NamedPriority>(config: P::Config) -> Self {
        Self(Box::new(PriorityOf::<P>(config)), Form::Custom)
    }

    /// Checks the config for `fleet` by building the function (see [`NamedPriority::from_config`]).
    /// Errors name the field as the scene wrote it (under `config` for `Custom(…)`).
    pub fn check(&self, fleet: &FleetConfig) -> Result<(), ConfigError> {
        self.0.check(fleet).map_err(|e| self.1.within(e))
    }

    /// Builds the function for the fleet app's [`FleetConfig`] and installs it as the fleet's
    /// priority function.
    pub fn install(&self, app: &mut App) -> Result<(), ConfigError> {
        self.0.install(app).map_err(|e| self.1.within(e))
    }
}

fn priority_visitor() -> ChoiceVisitor<dyn PrioritySetup> {
    ChoiceVisitor {
        what: "priority function",
        hint: "register yours with Registry::priority and run the scene with your own program \
               (fleet::cli::main_with), as examples/custom_allocation.rs shows",
        table: |r: &Registry, name: &str| r.priorities.get(name).cloned(),
        names: |r: &Registry| r.priorities.keys().copied().collect(),
    }
}

macro_rules! choice_traits {
    ($choice:ident, $named:ident, $visitor:ident) => {
        impl $choice {
            /// The name it is registered under.
            pub fn name(&self) -> &'static str {
                self.0.name()
            }

            #[doc = concat!("The config, if it is `T` (a [`", stringify!($named), "`]).")]
            pub fn config<T: $named>(&self) -> Option<&T::Config> {
                if self.0.name() != T::NAME {
                    return None;
                }
                self.0.config().downcast_ref()
            }
        }

        impl Clone for $choice {
            fn clone(&self) -> Self {
                Self(self.0.boxed(), self.1)
            }
        }

        impl PartialEq for $choice {
            fn eq(&self, other: &Self) -> bool {
                // Same registered name, same config: compared as their serialized form, which
                // is what a scene is.
                self.name() == other.name()
                    && serde_json::to_value(self.0.serialized()).ok()
                        == serde_json::to_value(other.0.serialized()).ok()
            }
        }

        impl fmt::Debug for $choice {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.debug_tuple(self.name()).field(self.0.debug()).finish()
            }
        }

        impl Serialize for $choice {
            fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
                let unit = self.0.config().is::<()>();
                serialize_choice(self.name(), self.1, unit, self.0.serialized(), serializer)
            }
        }

        impl<'de> Deserialize<'de> for $choice {
            fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
                deserializer
                    .deserialize_enum(stringify!($choice), &[], $visitor())
                    .map(|(setup, form)| Self(setup, form))
            }
        }
    };
}

choice_traits!(EnvironmentChoice, NamedEnvironment, environment_visitor);
choice_traits!(AgentChoice, NamedAgent, agent_visitor);
choice_traits!(PriorityChoice, NamedPriority, priority_visitor);

fn environment_visitor() -> ChoiceVisitor<dyn EnvironmentSetup> {
    ChoiceVisitor {
        what: "environment",
        hint: "register yours with Registry::environment and run the scene with your own program \
               (fleet::cli::main_with), as examples/custom_environment.rs shows",
        table: |r: &Registry, name: &str| r.environments.get(name).cloned(),
        names: |r: &Registry| r.environments.keys().copied().collect(),
    }
}

fn agent_visitor() -> ChoiceVisitor<dyn AgentSetup> {
    ChoiceVisitor {
        what: "agent",
        hint: "register yours with Registry::agent and run the scene with your own program \
               (fleet::cli::main_with), as examples/custom_environment.rs shows",
        table: |r: &Registry, name: &str| r.agents.get(name).cloned(),
        names: |r: &Registry| r.agents.keys().copied().collect(),
    }
}

impl Form {
    fn within(self, e: ConfigError) -> ConfigError {
        match self {
            Form::Named => e,
            Form::Custom => e.within("config"),
        }
    }
}

/// As the scene wrote it: `Name(config)` (when the name is a RON identifier), or
/// `Custom(name: "…", config: …)`.
fn serialize_choice<S: Serializer>(
    name: &'static str,
    form: Form,
    unit: bool,
    config: &dyn erased_serde::Serialize,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    let named = form == Form::Named && is_identifier(name) && name != "Custom";
    if named && unit {
        serializer.serialize_unit_variant("Choice", 0, name)
    } else if named {
        serializer.serialize_newtype_variant("Choice", 0, name, config)
    } else {
        let mut variant = serializer.serialize_struct_variant("Choice", 0, "Custom", 2)?;
        variant.serialize_field("name", name)?;
        variant.serialize_field("config", config)?;
        variant.end()
    }
}

fn is_identifier(s: &str) -> bool {
    s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_')
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Reads a config of the type registered under a name.
trait Reader<T: ?Sized>: Send + Sync {
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<T>, erased_serde::Error>;
    /// The choice when its config is `()`, which a scene writes as the bare name
    /// (`allocation: BehaviorCloning`); `None` for a config with values.
    fn unit(&self) -> Option<Box<T>>;
}

/// `()` as a value of the config type `C`, if `C` is `()`.
fn unit_config<C: SceneConfig>() -> Option<C> {
    (Box::new(()) as Box<dyn Any>).downcast::<C>().ok().map(|c| *c)
}

struct ReadEnvironment<E>(std::marker::PhantomData<fn() -> E>);

struct ReadAgent<A>(std::marker::PhantomData<fn() -> A>);

struct ReadPriority<P>(std::marker::PhantomData<fn() -> P>);

impl<P: NamedPriority> Reader<dyn PrioritySetup> for ReadPriority<P> {
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<dyn PrioritySetup>, erased_serde::Error> {
        Ok(Box::new(PriorityOf::<P>(erased_serde::deserialize(deserializer)?)))
    }
    fn unit(&self) -> Option<Box<dyn PrioritySetup>> {
        unit_config::<P::Config>().map(|c| Box::new(PriorityOf::<P>(c)) as Box<dyn PrioritySetup>)
    }
}

impl<E: NamedEnvironment> Reader<dyn EnvironmentSetup> for ReadEnvironment<E> {
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<dyn EnvironmentSetup>, erased_serde::Error> {
        Ok(Box::new(EnvironmentOf::<E>(erased_serde::deserialize(deserializer)?)))
    }
    fn unit(&self) -> Option<Box<dyn EnvironmentSetup>> {
        unit_config::<E::Config>().map(|c| Box::new(EnvironmentOf::<E>(c)) as Box<dyn EnvironmentSetup>)
    }
}

impl<A: NamedAgent> Reader<dyn AgentSetup> for ReadAgent<A> {
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<dyn AgentSetup>, erased_serde::Error> {
        Ok(Box::new(AgentOf::<A>(erased_serde::deserialize(deserializer)?)))
    }
    fn unit(&self) -> Option<Box<dyn AgentSetup>> {
        unit_config::<A::Config>().map(|c| Box::new(AgentOf::<A>(c)) as Box<dyn AgentSetup>)
    }
}

type SharedReader<T> = Arc<dyn Reader<T>>;

type Table<T> = BTreeMap<&'static str, SharedReader<T>>;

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

/// A variant or field name, read as an identifier (RON writes them unquoted).
struct Identifier(String);

impl<'de> Deserialize<'de> for Identifier {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct IdentifierVisitor;
        impl Visitor<'_> for IdentifierVisitor {
            type Value = Identifier;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "a name")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Identifier, E> {
                Ok(Identifier(v.to_owned()))
            }
        }
        deserializer.deserialize_identifier(IdentifierVisitor)
    }
}

struct ChoiceVisitor<T: ?Sized + 'static> {
    what: &'static str,
    hint: &'static str,
    table: fn(&Registry, &str) -> Option<SharedReader<T>>,
    names: fn(&Registry) -> Vec<&'static str>,
}

impl<T: ?Sized + 'static> ChoiceVisitor<T> {
    fn reader<E: de::Error>(&self, name: &str) -> Result<SharedReader<T>, E> {
        Registry::with_current(|registry| {
            let Some(registry) = registry else {
                return Err(E::custom(format!(
                    "no {} is registered to read `{name}` with: read scenes within Registry::scope",
                    self.what
                )));
            };
            (self.table)(registry, name).ok_or_else(|| {
                let names = (self.names)(registry);
                E::custom(format!(
                    "no {} is registered as `{name}`; registered: {}; {}",
                    self.what,
                    if names.is_empty() { "none".to_owned() } else { names.join(", ") },
                    self.hint
                ))
            })
        })
    }
}

impl<T: ?Sized + 'static> ChoiceVisitor<T> {
    /// The variant `name`: `Custom(name: "…", config: …)` or `Name(config)`.
    fn read_variant<'de, A: VariantAccess<'de>>(
        self,
        name: &str,
        variant: A,
    ) -> Result<(Box<T>, Form), A::Error> {
        if name == "Custom" {
            return Ok((variant.struct_variant(&["name", "config"], CustomVisitor(self))?, Form::Custom));
        }
        let reader = self.reader(name)?;
        if let Some(choice) = reader.unit() {
            variant.unit_variant()?;
            return Ok((choice, Form::Named));
        }
        Ok((variant.newtype_variant_seed(ReadSeed(reader))?, Form::Named))
    }
}

impl<'de, T: ?Sized + 'static> Visitor<'de> for ChoiceVisitor<T> {
    type Value = (Box<T>, Form);

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "an {} by name: `Name(config)` or `Custom(name: \"…\", config: (…))`", self.what)
    }

    fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<Self::Value, A::Error> {
        let (Identifier(name), variant) = data.variant()?;
        self.read_variant(&name, variant)
    }
}

struct CustomVisitor<T: ?Sized + 'static>(ChoiceVisitor<T>);

impl<'de, T: ?Sized + 'static> Visitor<'de> for CustomVisitor<T> {
    type Value = Box<T>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`Custom(name: \"…\", config: (…))`")
    }

    fn visit_map<M: MapAccess<'de>>(self, mut map: M) -> Result<Self::Value, M::Error> {
        let fields = &["name", "config"];
        let mut buffered = None;
        let name: String = loop {
            match map.next_key::<Identifier>()?.map(|k| k.0).as_deref() {
                Some("name") => break map.next_value()?,
                // Value trees with sorted keys (an override's) put `config` first: it is kept
                // until the name says which type reads it. A scene file writes `name` first.
                Some("config") if buffered.is_none() => {
                    buffered = Some(map.next_value::<serde_json::Value>()?)
                }
                Some(other) => return Err(de::Error::unknown_field(other, fields)),
                None => return Err(de::Error::missing_field("name")),
            }
        };
        let reader = self.0.reader(&name)?;
        if let Some(config) = buffered {
            return match map.next_key::<Identifier>()? {
                None => ReadSeed(reader).deserialize(config).map_err(de::Error::custom),
                Some(other) => Err(de::Error::unknown_field(&other.0, fields)),
            };
        }
        match map.next_key::<Identifier>()?.map(|k| k.0).as_deref() {
            Some("config") => {
                let value = map.next_value_seed(ReadSeed(reader))?;
                match map.next_key::<Identifier>()? {
                    None => Ok(value),
                    Some(other) => Err(de::Error::unknown_field(&other.0, fields)),
                }
            }
            Some(other) => Err(de::Error::unknown_field(other, fields)),
            // No config: the config type's own defaults, as `config: ()` would give.
            None => ReadSeed(reader)
                .deserialize(de::value::MapDeserializer::<_, M::Error>::new(std::iter::empty::<((), ())>())),
        }
    }
}

struct ReadSeed<T: ?Sized + 'static>(SharedReader<T>);

impl<'de, T: ?Sized + 'static> DeserializeSeed<'de> for ReadSeed<T> {
    type Value = Box<T>;

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<Self::Value, D::Error> {
        let mut erased = <dyn erased_serde::Deserializer>::erase(deserializer);
        self.0.read(&mut erased).map_err(de::Error::custom)
    }
}
