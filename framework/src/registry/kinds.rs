//! This crate's three kinds of part — environments, agents and priority functions — and what the
//! framework does with a chosen one of each (check, build, install) without knowing its type.

use super::*;

/// The kind of the environments scenes name (`environment: Name(config)`).
pub struct Environments;

/// The kind of the agents scenes name (`agent: Name(config)`).
pub struct Agents;

/// The kind of the priority functions scenes name (`allocation: Custom(name: …, config: …)`).
pub struct Priorities;

impl Kind for Environments {
    type Context<'a> = SceneContext<'a>;
    type Behaviour = dyn EnvironmentBehaviour;
    const WHAT: &'static str = "environment";
    const HINT: &'static str = "register yours with Registry::environment and run the scene with your own \
                                program (fleet::cli::main_with), as examples/custom_environment.rs shows";
    const FORM: Form = Form::Named;
}

impl Kind for Agents {
    type Context<'a> = SceneContext<'a>;
    type Behaviour = dyn AgentBehaviour;
    const WHAT: &'static str = "agent";
    const HINT: &'static str = "register yours with Registry::agent and run the scene with your own program \
                                (fleet::cli::main_with), as examples/custom_environment.rs shows";
    const FORM: Form = Form::Named;
}

impl Kind for Priorities {
    type Context<'a> = SceneContext<'a>;
    type Behaviour = dyn PriorityBehaviour;
    const WHAT: &'static str = "priority function";
    const HINT: &'static str = "register yours with Registry::priority and run the scene with your own \
                                program (fleet::cli::main_with), as examples/custom_allocation.rs shows";
    const FORM: Form = Form::Custom;

    /// The function is built for the scene's fleet, so a value it refuses fails in `fleet
    /// check` before a run.
    fn validate(
        behaviour: &dyn PriorityBehaviour,
        config: &dyn Any,
        scene: &SceneContext<'_>,
    ) -> Result<(), ConfigError> {
        behaviour.build(config, scene.fleet).map(drop)
    }
}

/// What the framework does with a chosen environment, its config given erased: implemented for
/// every [`NamedEnvironment`] when it is registered ([`Registry::environment`]).
pub trait EnvironmentBehaviour: Send + Sync {
    /// See [`EnvironmentChoice::with_built`].
    fn with_built(
        &self,
        config: &dyn Any,
        robots: usize,
        rng: &mut FleetRng,
        f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData),
    );
    /// See [`EnvironmentChoice::install`].
    fn install(&self, config: &dyn Any, app: &mut App);
    /// See [`EnvironmentChoice::solo`].
    fn solo(&self, config: &dyn Any, seed: u64) -> Box<dyn crate::solo::SoloRobot>;
    /// See [`EnvironmentChoice::with_installed`].
    fn with_installed(
        &self,
        config: &dyn Any,
        app: &App,
        f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData),
    );
    /// See [`EnvironmentChoice::expert`].
    fn expert(&self, config: &dyn Any) -> Option<ExpertFn>;
    /// See [`EnvironmentChoice::roll_out`].
    fn roll_out(
        &self,
        config: &dyn Any,
        episodes: usize,
        seed: u64,
        agent: Option<&mut dyn Agent>,
    ) -> crate::eval::EvalReport;
}

/// What the framework does with a chosen agent: implemented for every [`NamedAgent`] when it is
/// registered ([`Registry::agent`]).
pub trait AgentBehaviour: Send + Sync {
    /// See [`AgentChoice::build`].
    fn build(&self, config: &dyn Any, context: AgentContext<'_>) -> Result<Box<dyn Agent>, ConfigError>;
    /// The agent built, as what adds it to an app as its own type.
    fn installer(&self, config: &dyn Any, context: AgentContext<'_>) -> Result<Installer, ConfigError>;
    /// See [`AgentChoice::capabilities`].
    fn capabilities(&self, config: &dyn Any) -> AgentCapabilities;
}

/// What the framework does with a chosen priority function: implemented for every
/// [`NamedPriority`] when it is registered ([`Registry::priority`]).
pub trait PriorityBehaviour: Send + Sync {
    /// See [`PriorityChoice::build`].
    fn build(
        &self,
        config: &dyn Any,
        fleet: &FleetConfig,
    ) -> Result<Box<dyn crate::PriorityFunction>, ConfigError>;
    /// See [`PriorityChoice::install`].
    fn install(&self, config: &dyn Any, app: &mut App) -> Result<(), ConfigError>;
    /// See [`PriorityChoice::needs`].
    fn needs(&self, config: &dyn Any) -> PriorityNeeds;
}

/// Adds a built agent to an app.
pub type Installer = Box<dyn FnOnce(&mut App) + Send>;

/// A part's behaviour, by its type.
pub(super) struct BehaviourOf<P>(std::marker::PhantomData<fn() -> P>);

impl<P> Default for BehaviourOf<P> {
    fn default() -> Self {
        Self(std::marker::PhantomData)
    }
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
    fn roll_out(
        &self,
        transitions: usize,
        rng: &mut FleetRng,
        policy: &mut dyn FnMut(&Batch, &mut FleetRng, &mut Batch),
    ) -> Vec<Transition> {
        let mut scratch = E::from_config(self.config, OFFLINE_ROBOTS, rng);
        roll_out_batched(&mut scratch, transitions, rng, policy)
    }
    fn supervised(&self, transitions: usize, rng: &mut FleetRng, noise: f32) -> Vec<Transition> {
        let mut scratch = E::from_config(self.config, OFFLINE_ROBOTS, rng);
        let mut supervisor = E::supervisor(self.config, &scratch);
        let space = scratch.spaces().action;
        roll_out_offline(&mut scratch, transitions, rng, |env, i, rng, action| {
            supervisor.act(env, i, rng, action);
            perturb(&space, noise, rng, action);
        })
    }
}

impl<E: NamedEnvironment> EnvironmentBehaviour for BehaviourOf<E> {
    fn with_built(
        &self,
        config: &dyn Any,
        robots: usize,
        rng: &mut FleetRng,
        f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData),
    ) {
        let config = config_of::<Environments, E>(config);
        let env = E::from_config(config, robots, rng);
        f(&env, &OfflineOf::<E> { config, env: &env });
    }
    fn install(&self, config: &dyn Any, app: &mut App) {
        let config = config_of::<Environments, E>(config);
        let seed = app.world().resource::<FleetSeed>().0;
        let robots = app.world().resource::<FleetConfig>().robots;
        let mut env_rng = rng::stream(seed, "environment");
        let env = E::from_config(config, robots, &mut env_rng);
        let supervisor = E::supervisor(config, &env);
        app.add_plugins(EnvironmentPlugin::new(
            Env { env, rng: env_rng },
            Sup { supervisor, rng: rng::stream(seed, "supervisor") },
        ));
        E::extend(config, app);
    }
    fn solo(&self, config: &dyn Any, seed: u64) -> Box<dyn crate::solo::SoloRobot> {
        let config = config_of::<Environments, E>(config);
        Box::new(crate::solo::Solo::new(
            seed,
            |rng| E::from_config(config, 1, rng),
            |env| E::supervisor(config, env),
        ))
    }
    fn with_installed(
        &self,
        config: &dyn Any,
        app: &App,
        f: &mut dyn FnMut(&dyn Environment, &dyn OfflineData),
    ) {
        let config = config_of::<Environments, E>(config);
        let env = &app.world().resource::<Env<E>>().env;
        f(env, &OfflineOf::<E> { config, env });
    }
    fn expert(&self, config: &dyn Any) -> Option<ExpertFn> {
        E::expert(config_of::<Environments, E>(config))
    }
    fn roll_out(
        &self,
        config: &dyn Any,
        episodes: usize,
        seed: u64,
        agent: Option<&mut dyn Agent>,
    ) -> crate::eval::EvalReport {
        let config = config_of::<Environments, E>(config);
        let mut env_rng = rng::stream(seed, "eval-environment");
        let env = E::from_config(config, episodes, &mut env_rng);
        let supervisor = E::supervisor(config, &env);
        crate::eval::roll_out(env, supervisor, agent, env_rng)
    }
}

impl<A: NamedAgent> AgentBehaviour for BehaviourOf<A> {
    fn build(&self, config: &dyn Any, context: AgentContext<'_>) -> Result<Box<dyn Agent>, ConfigError> {
        Ok(Box::new(A::from_config(config_of::<Agents, A>(config), context)?))
    }
    fn installer(&self, config: &dyn Any, context: AgentContext<'_>) -> Result<Installer, ConfigError> {
        let agent = A::from_config(config_of::<Agents, A>(config), context)?;
        Ok(Box::new(move |app: &mut App| {
            app.add_plugins(AgentPlugin::new(agent));
        }))
    }
    fn capabilities(&self, config: &dyn Any) -> AgentCapabilities {
        A::capabilities(config_of::<Agents, A>(config))
    }
}

impl<P: NamedPriority> PriorityBehaviour for BehaviourOf<P> {
    fn build(
        &self,
        config: &dyn Any,
        fleet: &FleetConfig,
    ) -> Result<Box<dyn crate::PriorityFunction>, ConfigError> {
        Ok(Box::new(P::from_config(config_of::<Priorities, P>(config), fleet)?))
    }
    fn install(&self, config: &dyn Any, app: &mut App) -> Result<(), ConfigError> {
        let fleet = app.world().resource::<FleetConfig>().clone();
        let function = P::from_config(config_of::<Priorities, P>(config), &fleet)?;
        app.add_plugins(crate::PriorityPlugin::new(function));
        Ok(())
    }
    fn needs(&self, config: &dyn Any) -> PriorityNeeds {
        P::needs(config_of::<Priorities, P>(config))
    }
}

impl Choice<Environments> {
    /// The environment `E` with `config`.
    pub fn new<E: NamedEnvironment>(config: E::Config) -> Self {
        Self::of::<E>(config, Arc::new(BehaviourOf::<E>::default()))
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
        self.behaviour().with_built(self.erased_config(), robots, rng, &mut |env, offline| {
            out = f.take().map(|f| f(env, offline));
        });
        out.expect("invariant: the environment calls back once")
    }

    /// Installs the environment and its supervisor on a fleet app (after the `FleetPlugin`),
    /// on the run's streams `environment` and `supervisor`.
    pub fn install(&self, app: &mut App) {
        self.behaviour().install(self.erased_config(), app);
    }

    /// Calls `f` with the environment [`Self::install`] put on `app` and its offline data.
    pub fn with_installed<R>(&self, app: &App, f: impl FnOnce(&dyn Environment, &dyn OfflineData) -> R) -> R {
        let mut f = Some(f);
        let mut out = None;
        self.behaviour().with_installed(self.erased_config(), app, &mut |env, offline| {
            out = f.take().map(|f| f(env, offline));
        });
        out.expect("invariant: the environment calls back once")
    }

    /// One robot of the environment simulated on its own (an environment of one robot), on the
    /// streams `environment` and `supervisor` of `seed`: what a robot host runs.
    pub fn solo(&self, seed: u64) -> Box<dyn crate::solo::SoloRobot> {
        self.behaviour().solo(self.erased_config(), seed)
    }

    /// The supervisor's action from an observation, where the environment has one.
    pub fn expert(&self) -> Option<ExpertFn> {
        self.behaviour().expert(self.erased_config())
    }

    /// Rolls out `agent` (the supervisor when `None`) for one episode on each of `episodes`
    /// robots side by side, on the stream `eval-environment` of `seed`.
    pub fn roll_out(
        &self,
        episodes: usize,
        seed: u64,
        agent: Option<&mut dyn Agent>,
    ) -> crate::eval::EvalReport {
        self.behaviour().roll_out(self.erased_config(), episodes, seed, agent)
    }
}

impl Choice<Agents> {
    /// The agent `A` with `config`.
    pub fn new<A: NamedAgent>(config: A::Config) -> Self {
        Self::of::<A>(config, Arc::new(BehaviourOf::<A>::default()))
    }

    /// What the agent declares about itself ([`NamedAgent::capabilities`]).
    pub fn capabilities(&self) -> AgentCapabilities {
        self.behaviour().capabilities(self.erased_config())
    }

    /// The agent, boxed.
    pub fn build(&self, context: AgentContext<'_>) -> Result<Box<dyn Agent>, ConfigError> {
        self.behaviour().build(self.erased_config(), context)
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
            self.behaviour().installer(
                self.erased_config(),
                AgentContext { environment, offline, expert, fleet: &fleet, seed, pretrain, progress },
            )
        })?;
        installer(app);
        Ok(())
    }
}

impl Choice<Priorities> {
    /// The priority function `P` with `config`, as a scene's `Custom(name: …, config: …)`.
    pub fn new<P: NamedPriority>(config: P::Config) -> Self {
        Self::of::<P>(config, Arc::new(BehaviourOf::<P>::default()))
    }

    /// What the function needs of the agent ([`NamedPriority::needs`]).
    pub fn needs(&self) -> PriorityNeeds {
        self.behaviour().needs(self.erased_config())
    }

    /// Builds the function for the fleet app's [`FleetConfig`] and installs it as the fleet's
    /// priority function.
    pub fn install(&self, app: &mut App) -> Result<(), ConfigError> {
        self.behaviour().install(self.erased_config(), app).map_err(|e| self.within(e))
    }

    /// The function itself, built for `fleet`: for a program that ranks robots in a loop of its
    /// own rather than in a fleet app.
    pub fn build(&self, fleet: &FleetConfig) -> Result<Box<dyn crate::PriorityFunction>, ConfigError> {
        self.behaviour().build(self.erased_config(), fleet).map_err(|e| self.within(e))
    }
}
