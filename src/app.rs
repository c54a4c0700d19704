//! Building the fleet app of a scene: the facade that picks each plugin from the scene's enums.

use bevy_app::App;
use fleet_framework::prelude::*;
use fleet_framework::{Checkpoints, Env, rng};
use fleet_plugins::navigation::{Map, Navigation, NavigationPlugin, NavigationSupervisor};
use fleet_plugins::priority::{BudgetRandomPriority, CurPriority, RandomPriority, ThriftyPriority};
use fleet_policies::LearnedAgent;
use fleet_policies::fixed::ExpertAgent;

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
    let scene = &resolved.scene;
    let EnvironmentConfig::Navigation(config) = &scene.environment;
    match &scene.agent {
        AgentConfig::Expert(agent) => {
            let expert = NavigationSupervisor::new(map, config.supervisor.clone());
            let expert_fn = Box::new(move |obs: &[f32], out: &mut [f32]| {
                let mut a = [0.0f32; 2];
                expert.action_at([f64::from(obs[0]), f64::from(obs[1])], &mut a);
                out.copy_from_slice(&a);
            });
            let space = env.spaces().action;
            let rng = rng::stream(scene.seed, "agent");
            SceneAgent::Expert(Box::new(ExpertAgent::new(expert_fn, space, agent.clone(), rng)))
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
            app.add_plugins(NavigationPlugin { config: config.clone(), map: map.clone() });
            let agent =
                navigation_agent(resolved, &map, &app.world().resource::<Env<Navigation>>().env, true);
            match agent {
                SceneAgent::Expert(a) => app.add_plugins(AgentPlugin::new(*a)),
                SceneAgent::Learned(a) => app.add_plugins(AgentPlugin::new(*a)),
            };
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
