//! Building the fleet app of a scene: the facade that picks each plugin from the scene's enums.

use bevy_app::{App, Plugin};
use fleet_framework::prelude::*;
use fleet_framework::{Checkpoints, Env, rng};
use fleet_plugins::ball_balance::{BallBalance, BallBalancePlugin, BallBalanceSupervisor};
use fleet_plugins::block_push::{BlockObservation, BlockPush, BlockPushPlugin, push_toward};
use fleet_plugins::cartpole::{Cartpole, CartpolePlugin, CartpoleSupervisor};
use fleet_plugins::navigation::{Map, Navigation, NavigationPlugin, NavigationSupervisor};
use fleet_plugins::priority::{BudgetRandomPriority, CurPriority, RandomPriority, ThriftyPriority};
use fleet_policies::LearnedAgent;
use fleet_policies::fixed::{ExpertAgent, ExpertFn};

use crate::scene::{AgentConfig, AllocationConfig, EnvironmentConfig, ResolvedScene};

/// Options of an app that do not belong in the scene.
#[derive(Clone, Debug, Default)]
pub struct AppOptions {
    /// Build a trace line every step.
    pub trace: bool,
    /// Fail when two unordered systems touch the same data.
    pub strict_ambiguity: bool,
    /// Where the agent saves its checkpoints (none when `None`).
    pub checkpoints: Option<std::path::PathBuf>,
}

/// The agent a scene names, built for its environment.
pub enum SceneAgent {
    /// The fixed expert.
    Expert(Box<ExpertAgent>),
    /// The learner, already pretrained on the environment's offline data.
    Learned(Box<LearnedAgent>),
}

/// The scene's agent for the navigation environment `env` on `map`. A learner draws its
/// offline demonstrations and constraint data from `env` and pretrains; `pretrain: false` skips
/// the gradient steps (for an agent about to load a checkpoint).
pub fn navigation_agent(resolved: &ResolvedScene, map: &Map, env: &Navigation, pretrain: bool) -> SceneAgent {
    let EnvironmentConfig::Navigation(config) = &resolved.scene.environment else {
        panic!("navigation_agent needs a navigation scene");
    };
    let expert = NavigationSupervisor::new(map, config.supervisor.clone());
    let expert_fn: ExpertFn = Box::new(move |obs: &[f32], out: &mut [f32]| {
        let mut a = [0.0f32; 2];
        expert.action_at([f64::from(obs[0]), f64::from(obs[1])], &mut a);
        out.copy_from_slice(&a);
    });
    scene_agent(resolved, env, Some(expert_fn), pretrain)
}

/// The supervisor's action as a function of a robot's observation, for the scene's `Expert`
/// agent; `None` where the observation does not determine it (images).
pub fn observation_expert(resolved: &ResolvedScene) -> Option<ExpertFn> {
    match &resolved.scene.environment {
        EnvironmentConfig::Navigation(config) => {
            let map = resolved.map.clone()?;
            let expert = NavigationSupervisor::new(&map, config.supervisor.clone());
            Some(Box::new(move |obs: &[f32], out: &mut [f32]| {
                let mut a = [0.0f32; 2];
                expert.action_at([f64::from(obs[0]), f64::from(obs[1])], &mut a);
                out.copy_from_slice(&a);
            }))
        }
        EnvironmentConfig::BlockPush(config) => match config.observation {
            BlockObservation::State => Some(Box::new(|obs: &[f32], out: &mut [f32]| {
                out[0] = push_toward([obs[0], obs[1]], [obs[2], obs[3]]) as f32;
            })),
            BlockObservation::Image(_) => None,
        },
        EnvironmentConfig::BallBalance(config) => {
            let sup = BallBalanceSupervisor::new(config);
            Some(Box::new(move |obs: &[f32], out: &mut [f32]| sup.action(obs, out)))
        }
        EnvironmentConfig::Cartpole(config) => {
            let sup = CartpoleSupervisor::new(config);
            Some(Box::new(move |obs: &[f32], out: &mut [f32]| out[0] = sup.action(obs)))
        }
    }
}

/// The scene's agent for environment `env`: the fixed expert (following `expert`), or the
/// learner with offline demonstrations and constraint data drawn from `env`, pretrained unless
/// `pretrain` is false (for an agent about to load a checkpoint).
pub fn scene_agent<E: Environment>(
    resolved: &ResolvedScene,
    env: &E,
    expert: Option<ExpertFn>,
    pretrain: bool,
) -> SceneAgent {
    let scene = &resolved.scene;
    match &scene.agent {
        AgentConfig::Expert(agent) => {
            let expert = expert.unwrap_or_else(|| {
                panic!("invariant: a checked scene has an Expert agent only where observations determine the action")
            });
            let space = env.spaces().action;
            let rng = rng::stream(scene.seed, "agent");
            SceneAgent::Expert(Box::new(ExpertAgent::new(expert, space, agent.clone(), rng)))
        }
        AgentConfig::Learned(agent) => {
            let mut agent = agent.clone();
            if !pretrain {
                agent.pretraining.policy_steps = 0;
                agent.pretraining.critic_steps = 0;
            }
            let demos = env.task_demos(
                agent.pretraining.demonstrations,
                &mut rng::stream(scene.seed, "offline-demonstrations"),
            );
            let constraint_data = match agent.safety_critic {
                Some(_) => env.constraint_data(
                    agent.pretraining.constraint_data,
                    &mut rng::stream(scene.seed, "offline-constraints"),
                ),
                None => Vec::new(),
            };
            let learned = LearnedAgent::new(
                agent,
                env.spaces(),
                scene.fleet.humans,
                &demos,
                &constraint_data,
                rng::stream(scene.seed, "agent"),
            )
            .unwrap_or_else(|e| panic!("invariant: a checked agent config builds: {e}"));
            SceneAgent::Learned(Box::new(learned))
        }
    }
}

impl SceneAgent {
    /// The agent behind the contract.
    pub fn as_agent(&mut self) -> &mut dyn Agent {
        match self {
            SceneAgent::Expert(a) => a.as_mut(),
            SceneAgent::Learned(a) => a.as_mut(),
        }
    }
}

fn add_agent(app: &mut App, agent: SceneAgent) {
    match agent {
        SceneAgent::Expert(a) => app.add_plugins(AgentPlugin::new(*a)),
        SceneAgent::Learned(a) => app.add_plugins(AgentPlugin::new(*a)),
    };
}

/// Adds environment plugin `plugin` (which inserts `Env<E>`) and the scene's agent for it.
fn add_environment<E: Environment>(app: &mut App, resolved: &ResolvedScene, plugin: impl Plugin) {
    app.add_plugins(plugin);
    let env = &app.world().resource::<Env<E>>().env;
    let agent = scene_agent(resolved, env, observation_expert(resolved), true);
    add_agent(app, agent);
}

/// Why a scene's app could not be built (a part it names is not available).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("field `{field}`: {message}")]
pub struct BuildError {
    /// The scene field naming the part.
    pub field: &'static str,
    /// What is wrong.
    pub message: String,
}

/// The fleet app of a resolved scene, ready to step with `app.update()`.
///
/// # Panics
/// If the scene names a part the app does not have (a `Custom` priority function): use
/// [`build_app_with`] to register it.
pub fn build_app(resolved: &ResolvedScene, options: AppOptions) -> App {
    build_app_with(resolved, options, |_| {}).unwrap_or_else(|e| panic!("{e}"))
}

/// The fleet app of a resolved scene, after `register` has added the user's own parts (e.g.
/// [`PriorityAppExt::register_priority`](fleet_framework::PriorityAppExt::register_priority)).
pub fn build_app_with(
    resolved: &ResolvedScene,
    options: AppOptions,
    register: impl FnOnce(&mut App),
) -> Result<App, BuildError> {
    let scene = &resolved.scene;
    let mut app = App::new();
    app.add_plugins(FleetPlugin {
        config: scene.fleet.clone(),
        seed: scene.seed,
        trace: options.trace,
        strict_ambiguity: options.strict_ambiguity,
    });
    match &scene.environment {
        EnvironmentConfig::Navigation(config) => {
            let map = resolved.map.clone().expect("invariant: a resolved navigation scene has its map");
            add_environment::<Navigation>(
                &mut app,
                resolved,
                NavigationPlugin { config: config.clone(), map },
            );
        }
        EnvironmentConfig::BlockPush(config) => {
            add_environment::<BlockPush>(&mut app, resolved, BlockPushPlugin { config: config.clone() });
        }
        EnvironmentConfig::BallBalance(config) => {
            add_environment::<BallBalance>(&mut app, resolved, BallBalancePlugin { config: config.clone() });
        }
        EnvironmentConfig::Cartpole(config) => {
            add_environment::<Cartpole>(&mut app, resolved, CartpolePlugin { config: config.clone() });
        }
    }
    register(&mut app);
    if let Some(config) = scene.allocation.cur_config() {
        let cur =
            CurPriority::new(config).unwrap_or_else(|e| panic!("invariant: a checked order parses: {e}"));
        app.add_plugins(PriorityPlugin::new(cur));
    }
    match &scene.allocation {
        AllocationConfig::Cur(_)
        | AllocationConfig::CurNoWarmup(_)
        | AllocationConfig::Ensemble(_)
        | AllocationConfig::BehaviorCloning => {}
        AllocationConfig::Thrifty(config) => {
            app.add_plugins(PriorityPlugin::new(ThriftyPriority::new(config.clone())));
        }
        AllocationConfig::Random(config) => {
            app.add_plugins(PriorityPlugin::new(RandomPriority::new(config.clone())));
        }
        AllocationConfig::BudgetRandom(config) => {
            let budget = BudgetRandomPriority::new(config.clone(), scene.fleet.steps);
            app.add_plugins(PriorityPlugin::new(budget));
        }
        AllocationConfig::Custom { name, config } => {
            app.add_named_priority(name, config)
                .map_err(|message| BuildError { field: "allocation.name", message })?;
        }
    }
    app.insert_resource(Checkpoints { dir: options.checkpoints.clone(), every: scene.checkpoint_every });
    app.finish();
    app.cleanup();
    Ok(app)
}
