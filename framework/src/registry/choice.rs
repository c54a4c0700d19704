//! A scene's choice of a registered part with its typed config, and what the framework does
//! with it (check, build, install) without knowing its type.

use super::*;

/// The environment a scene names, with its typed config.
pub struct EnvironmentChoice(Box<dyn EnvironmentSetup>, Form);

/// The agent a scene names, with its typed config.
pub struct AgentChoice(Box<dyn AgentSetup>, Form);

/// The priority function a scene names (its `allocation`), built-in or a user's, with its typed
/// config.
pub struct PriorityChoice(Box<dyn PrioritySetup>, Form);

/// How a scene wrote a choice, so that it is written back (and overridden) the same way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Form {
    /// `Name(config)`: the config's fields are the choice's (`environment.pad`).
    Named,
    /// `Custom(name: "Name", config: (…))`: they are under `config` (`environment.config.pad`).
    Custom,
}

/// The environment, as the parts of the framework that run it see it.
pub(super) trait EnvironmentSetup: Send + Sync {
    fn name(&self) -> &'static str;
    fn config(&self) -> &dyn Any;
    fn serialized(&self) -> &dyn erased_serde::Serialize;
    fn debug(&self) -> &dyn fmt::Debug;
    fn boxed(&self) -> Box<dyn EnvironmentSetup>;
    fn check(&self, scene: &SceneContext<'_>) -> Result<Box<dyn EnvironmentSetup>, ConfigError>;
    fn warnings(&self, scene: &SceneContext<'_>) -> Vec<ConfigError>;
    fn with_built(
        &self,
        robots: usize,
        rng: &mut FleetRng,
        f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData),
    );
    fn install(&self, app: &mut App);
    fn solo(&self, seed: u64) -> Box<dyn crate::solo::SoloRobot>;
    fn with_installed(&self, app: &App, f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData));
    fn expert(&self) -> Option<ExpertFn>;
    fn roll_out(&self, episodes: usize, seed: u64, agent: Option<&mut dyn Agent>) -> crate::eval::EvalReport;
}

pub(super) trait PrioritySetup: Send + Sync {
    fn name(&self) -> &'static str;
    fn config(&self) -> &dyn Any;
    fn serialized(&self) -> &dyn erased_serde::Serialize;
    fn debug(&self) -> &dyn fmt::Debug;
    fn boxed(&self) -> Box<dyn PrioritySetup>;
    fn check(&self, scene: &SceneContext<'_>) -> Result<Box<dyn PrioritySetup>, ConfigError>;
    fn warnings(&self, scene: &SceneContext<'_>) -> Vec<ConfigError>;
    fn install(&self, app: &mut App) -> Result<(), ConfigError>;
    fn build(&self, fleet: &FleetConfig) -> Result<Box<dyn crate::PriorityFunction>, ConfigError>;
    fn needs(&self) -> PriorityNeeds;
}

pub(super) trait AgentSetup: Send + Sync {
    fn name(&self) -> &'static str;
    fn config(&self) -> &dyn Any;
    fn serialized(&self) -> &dyn erased_serde::Serialize;
    fn debug(&self) -> &dyn fmt::Debug;
    fn boxed(&self) -> Box<dyn AgentSetup>;
    fn check(&self, scene: &SceneContext<'_>) -> Result<Box<dyn AgentSetup>, ConfigError>;
    fn warnings(&self, scene: &SceneContext<'_>) -> Vec<ConfigError>;
    fn build(&self, context: AgentContext<'_>) -> Result<Box<dyn Agent>, ConfigError>;
    fn installer(&self, context: AgentContext<'_>) -> Result<Installer, ConfigError>;
    fn capabilities(&self) -> AgentCapabilities;
}

/// Adds a built agent to an app.
pub(super) type Installer = Box<dyn FnOnce(&mut App) + Send>;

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

pub(super) struct EnvironmentOf<E: NamedEnvironment>(pub(super) E::Config);

pub(super) struct AgentOf<A: NamedAgent>(pub(super) A::Config);

pub(super) struct PriorityOf<P: NamedPriority>(pub(super) P::Config);

impl<P: NamedPriority> PrioritySetup for PriorityOf<P> {
    setup_accessors!(P::NAME, PrioritySetup);
    fn check(&self, scene: &SceneContext<'_>) -> Result<Box<dyn PrioritySetup>, ConfigError> {
        Ok(Box::new(Self(P::check(&self.0, scene)?)))
    }
    fn warnings(&self, scene: &SceneContext<'_>) -> Vec<ConfigError> {
        P::warnings(&self.0, scene)
    }
    fn needs(&self) -> PriorityNeeds {
        P::needs(&self.0)
    }
    fn install(&self, app: &mut App) -> Result<(), ConfigError> {
        let fleet = app.world().resource::<FleetConfig>().clone();
        let function = P::from_config(&self.0, &fleet)?;
        app.add_plugins(crate::PriorityPlugin::new(function));
        Ok(())
    }
    fn build(&self, fleet: &FleetConfig) -> Result<Box<dyn crate::PriorityFunction>, ConfigError> {
        Ok(Box::new(P::from_config(&self.0, fleet)?))
    }
}

impl<E: NamedEnvironment> EnvironmentSetup for EnvironmentOf<E> {
    setup_accessors!(E::NAME, EnvironmentSetup);
    fn check(&self, scene: &SceneContext<'_>) -> Result<Box<dyn EnvironmentSetup>, ConfigError> {
        Ok(Box::new(Self(E::check(&self.0, scene)?)))
    }
    fn warnings(&self, scene: &SceneContext<'_>) -> Vec<ConfigError> {
        E::warnings(&self.0, scene)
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
        E::extend(&self.0, app);
    }
    fn solo(&self, seed: u64) -> Box<dyn crate::solo::SoloRobot> {
        Box::new(crate::solo::Solo::new(
            seed,
            |rng| E::from_config(&self.0, 1, rng),
            |env| E::supervisor(&self.0, env),
        ))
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
    fn check(&self, scene: &SceneContext<'_>) -> Result<Box<dyn AgentSetup>, ConfigError> {
        Ok(Box::new(Self(A::check(&self.0, scene)?)))
    }
    fn warnings(&self, scene: &SceneContext<'_>) -> Vec<ConfigError> {
        A::warnings(&self.0, scene)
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

    /// The config checked in its `scene`, and resolved against the scene's directory (see
    /// [`NamedEnvironment::check`]). Errors name the field as the scene wrote it (under `config`
    /// for `Custom(…)`).
    pub fn check(&self, scene: &SceneContext<'_>) -> Result<Self, ConfigError> {
        self.0.check(scene).map(|setup| Self(setup, self.1)).map_err(|e| self.1.within(e))
    }

    /// What the part warns of in its `scene` ([`NamedEnvironment::warnings`] and its kin), each
    /// field as the scene wrote it (under `config` for `Custom(…)`).
    pub fn warnings(&self, scene: &SceneContext<'_>) -> Vec<ConfigError> {
        self.0.warnings(scene).into_iter().map(|e| self.1.within(e)).collect()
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

    /// One robot of the environment simulated on its own (an environment of one robot), on the
    /// streams `environment` and `supervisor` of `seed`: what a robot host runs.
    pub fn solo(&self, seed: u64) -> Box<dyn crate::solo::SoloRobot> {
        self.0.solo(seed)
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

    /// The config checked in its `scene` (see [`NamedAgent::check`]). Errors name the field as
    /// the scene wrote it (under `config` for `Custom(…)`).
    pub fn check(&self, scene: &SceneContext<'_>) -> Result<Self, ConfigError> {
        self.0.check(scene).map(|setup| Self(setup, self.1)).map_err(|e| self.1.within(e))
    }

    /// What the part warns of in its `scene` ([`NamedEnvironment::warnings`] and its kin), each
    /// field as the scene wrote it (under `config` for `Custom(…)`).
    pub fn warnings(&self, scene: &SceneContext<'_>) -> Vec<ConfigError> {
        self.0.warnings(scene).into_iter().map(|e| self.1.within(e)).collect()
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

    /// The config checked in its `scene` (see [`NamedPriority::check`]). Errors name the field
    /// as the scene wrote it (under `config` for `Custom(…)`).
    pub fn check(&self, scene: &SceneContext<'_>) -> Result<Self, ConfigError> {
        self.0.check(scene).map(|setup| Self(setup, self.1)).map_err(|e| self.1.within(e))
    }

    /// What the part warns of in its `scene` ([`NamedEnvironment::warnings`] and its kin), each
    /// field as the scene wrote it (under `config` for `Custom(…)`).
    pub fn warnings(&self, scene: &SceneContext<'_>) -> Vec<ConfigError> {
        self.0.warnings(scene).into_iter().map(|e| self.1.within(e)).collect()
    }

    /// What the function needs of the agent ([`NamedPriority::needs`]).
    pub fn needs(&self) -> PriorityNeeds {
        self.0.needs()
    }

    /// Builds the function for the fleet app's [`FleetConfig`] and installs it as the fleet's
    /// priority function.
    pub fn install(&self, app: &mut App) -> Result<(), ConfigError> {
        self.0.install(app).map_err(|e| self.1.within(e))
    }

    /// The function itself, built for `fleet`: for a program that ranks robots in a loop of its
    /// own rather than in a fleet app.
    pub fn build(&self, fleet: &FleetConfig) -> Result<Box<dyn crate::PriorityFunction>, ConfigError> {
        self.0.build(fleet).map_err(|e| self.1.within(e))
    }
}

pub(super) fn priority_visitor() -> ChoiceVisitor<dyn PrioritySetup> {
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

pub(super) fn environment_visitor() -> ChoiceVisitor<dyn EnvironmentSetup> {
    ChoiceVisitor {
        what: "environment",
        hint: "register yours with Registry::environment and run the scene with your own program \
               (fleet::cli::main_with), as examples/custom_environment.rs shows",
        table: |r: &Registry, name: &str| r.environments.get(name).cloned(),
        names: |r: &Registry| r.environments.keys().copied().collect(),
    }
}

pub(super) fn agent_visitor() -> ChoiceVisitor<dyn AgentSetup> {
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
