//! Building the fleet app of a scene: the facade that picks each plugin from the scene's enums.

use bevy_app::App;
use fleet_framework::prelude::*;
use fleet_framework::rng;
use fleet_plugins::navigation::{Map, NavigationPlugin, NavigationSupervisor};
use fleet_plugins::priority::{ConstraintPriority, SeededRandomPriority};
use fleet_policies::fixed::ExpertAgent;

use crate::scene::{AgentConfig, AllocationConfig, EnvironmentConfig, ResolvedScene};

/// Options of an app that do not belong in the scene.
#[derive(Clone, Copy, Debug, Default)]
pub struct AppOptions {
    /// Build a trace line every step.
    pub trace: bool,
    /// Fail when two unordered systems touch the same data.
    pub strict_ambiguity: bool,
}

/// The scene's agent for a navigation scene on `map`.
pub(crate) fn navigation_agent(resolved: &ResolvedScene, map: &Map) -> ExpertAgent {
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
            let space = ActionSpace::Continuous {
                low: vec![-1.0; 2],
                high: vec![1.0; 2],
            };
            ExpertAgent::new(
                expert_fn,
                space,
                agent.clone(),
                rng::stream(scene.seed, "agent"),
            )
        }
    }
}

/// The fleet app of a resolved scene, ready to step with `app.update()`.
pub fn build_app(resolved: &ResolvedScene, options: AppOptions) -> App {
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
            let map = resolved
                .map
                .clone()
                .expect("invariant: a resolved navigation scene has its map");
            let expert = NavigationSupervisor::new(&map, config.supervisor.clone());
            app.add_plugins(NavigationPlugin {
                config: config.clone(),
                map,
            });
            let space = app
                .world()
                .resource::<fleet_framework::EnvironmentSpaces>()
                .0
                .action
                .clone();
            match &scene.agent {
                AgentConfig::Expert(agent) => {
                    let expert_fn = Box::new(move |obs: &[f32], out: &mut [f32]| {
                        let mut a = [0.0f32; 2];
                        expert.action_at([f64::from(obs[0]), f64::from(obs[1])], &mut a);
                        out.copy_from_slice(&a);
                    });
                    let agent = ExpertAgent::new(
                        expert_fn,
                        space,
                        agent.clone(),
                        rng::stream(scene.seed, "agent"),
                    );
                    app.add_plugins(AgentPlugin::new(agent));
                }
            }
        }
    }
    match &scene.allocation {
        AllocationConfig::Constraint => {
            app.add_plugins(PriorityPlugin::new(ConstraintPriority::default()))
        }
        AllocationConfig::SeededRandom(config) => app.add_plugins(PriorityPlugin::new(
            SeededRandomPriority::new(config.clone()),
        )),
    };
    app.finish();
    app.cleanup();
    app
}
