//! `fleet eval`: one policy alone (no humans) for K episodes: success rate and mean return.

use fleet_framework::prelude::*;
use fleet_framework::{Moved, rng};
use fleet_plugins::ball_balance::{BallBalance, BallBalanceSupervisor};
use fleet_plugins::block_push::{BlockPush, BlockPushSupervisor};
use fleet_plugins::cartpole::{Cartpole, CartpoleSupervisor};
use fleet_plugins::navigation::{Navigation, NavigationSupervisor};

use crate::app::{SceneAgent, navigation_agent, observation_expert, scene_agent};
use crate::scene::{EnvironmentConfig, ResolvedScene};

/// Which policy to roll out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvalPolicy {
    /// The human supervisors' policy π_H.
    Supervisor,
    /// The scene's agent π_θ.
    Agent,
}

/// What an evaluation found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalReport {
    /// Episodes rolled out.
    pub episodes: usize,
    /// Episodes that succeeded.
    pub successes: usize,
    /// Episodes that ended in a constraint violation.
    pub violations: usize,
    /// Mean total reward per episode.
    pub mean_return: f64,
}

impl EvalReport {
    /// Share of episodes that succeeded.
    pub fn success_rate(&self) -> f64 {
        if self.episodes == 0 { 0.0 } else { self.successes as f64 / self.episodes as f64 }
    }
}

/// Rolls `policy` out for `episodes` episodes of the scene's environment, side by side (one
/// robot per episode), each until success, violation or the horizon.
///
/// `agent` replaces the scene's own (e.g. one loaded from a checkpoint).
pub fn evaluate(
    resolved: &ResolvedScene,
    policy: EvalPolicy,
    episodes: usize,
    agent: Option<SceneAgent>,
) -> EvalReport {
    let scene = &resolved.scene;
    let mut env_rng = rng::stream(scene.seed, "eval-environment");
    match &scene.environment {
        EnvironmentConfig::Navigation(config) => {
            let map = resolved.map.clone().expect("invariant: a resolved navigation scene has its map");
            let env = Navigation::new(map.clone(), config.clone(), episodes, &mut env_rng);
            let agent = needed(policy, agent, || navigation_agent(resolved, &map, &env, true));
            let supervisor = NavigationSupervisor::new(&map, config.supervisor.clone());
            roll_out(env, supervisor, agent, env_rng)
        }
        EnvironmentConfig::BlockPush(config) => {
            let env = BlockPush::new(config.clone(), episodes, &mut env_rng);
            let agent =
                needed(policy, agent, || scene_agent(resolved, &env, observation_expert(resolved), true));
            roll_out(env, BlockPushSupervisor::for_table(config), agent, env_rng)
        }
        EnvironmentConfig::BallBalance(config) => {
            let env = BallBalance::new(config.clone(), episodes, &mut env_rng);
            let agent =
                needed(policy, agent, || scene_agent(resolved, &env, observation_expert(resolved), true));
            roll_out(env, BallBalanceSupervisor::new(config), agent, env_rng)
        }
        EnvironmentConfig::Cartpole(config) => {
            let env = Cartpole::new(config.clone(), episodes, &mut env_rng);
            let agent =
                needed(policy, agent, || scene_agent(resolved, &env, observation_expert(resolved), true));
            roll_out(env, CartpoleSupervisor::new(config), agent, env_rng)
        }
    }
}

/// The agent to roll out: `given`, or the scene's own built by `build`; none for the supervisor.
fn needed(
    policy: EvalPolicy,
    given: Option<SceneAgent>,
    build: impl FnOnce() -> SceneAgent,
) -> Option<SceneAgent> {
    match policy {
        EvalPolicy::Supervisor => None,
        EvalPolicy::Agent => Some(given.unwrap_or_else(build)),
    }
}

/// One episode per robot of `env`, all side by side, with `agent` (or the supervisor when
/// `None`).
fn roll_out<E: Environment>(
    mut env: E,
    mut supervisor: impl Supervisor<E>,
    mut agent: Option<SceneAgent>,
    mut rng: FleetRng,
) -> EvalReport {
    let episodes = env.robots();
    let spaces = env.spaces();
    let mut observations = Batch::zeros(episodes, spaces.observation_dims);
    let mut actions = Batch::zeros(episodes, spaces.action.dims());
    let mut active = vec![true; episodes];
    let mut returns = vec![0.0f64; episodes];
    let mut moved = vec![Moved::default(); episodes];
    let mut supervisor_rng = rng::stream(0, "eval-supervisor");
    let (mut successes, mut violations) = (0, 0);
    for _ in 0..env.horizon() {
        if !active.iter().any(|a| *a) {
            break;
        }
        for i in 0..episodes {
            env.observe(i, observations.row_mut(i));
        }
        match &mut agent {
            Some(agent) => agent.as_agent().act(&observations, &mut actions),
            None => {
                for i in 0..episodes {
                    supervisor.act(&env, i, &mut supervisor_rng, actions.row_mut(i));
                }
            }
        }
        for i in 0..episodes {
            spaces.action.clip(actions.row_mut(i));
        }
        env.step(&actions, &active, &mut rng, &mut moved);
        for i in 0..episodes {
            if !active[i] {
                continue;
            }
            returns[i] += moved[i].reward;
            if moved[i].success {
                successes += 1;
                active[i] = false;
            } else if env.constraint(i) {
                violations += 1;
                active[i] = false;
            }
        }
    }
    let mean_return = if episodes == 0 { 0.0 } else { returns.iter().sum::<f64>() / episodes as f64 };
    EvalReport { episodes, successes, violations, mean_return }
}

/// The scene's agent with the weights of the checkpoint in `dir` (a run directory, its
/// `checkpoints/` or one checkpoint inside it).
pub fn load_agent(resolved: &ResolvedScene, dir: &std::path::Path) -> Result<SceneAgent, String> {
    if let crate::scene::AgentConfig::Expert(_) = resolved.scene.agent {
        return Err(format!(
            "--checkpoint {}: the scene's agent (Expert) has no weights to load",
            dir.display()
        ));
    }
    let checkpoint = [dir.join("checkpoints/final"), dir.join("final"), dir.to_path_buf()]
        .into_iter()
        .find(|d| d.join("agent.json").is_file())
        .ok_or_else(|| format!("{}: no checkpoint here (looked for agent.json in checkpoints/final, final and the directory itself)", dir.display()))?;
    let mut r = rng::stream(resolved.scene.seed, "eval-environment");
    let agent = match &resolved.scene.environment {
        EnvironmentConfig::Navigation(config) => {
            let map = resolved.map.clone().expect("invariant: a resolved navigation scene has its map");
            let env = Navigation::new(map.clone(), config.clone(), 1, &mut r);
            navigation_agent(resolved, &map, &env, false)
        }
        EnvironmentConfig::BlockPush(config) => {
            scene_agent(resolved, &BlockPush::new(config.clone(), 1, &mut r), None, false)
        }
        EnvironmentConfig::BallBalance(config) => {
            scene_agent(resolved, &BallBalance::new(config.clone(), 1, &mut r), None, false)
        }
        EnvironmentConfig::Cartpole(config) => {
            scene_agent(resolved, &Cartpole::new(config.clone(), 1, &mut r), None, false)
        }
    };
    match agent {
        SceneAgent::Expert(_) => {
            Err(format!("--checkpoint {}: the scene's agent (Expert) has no weights to load", dir.display()))
        }
        SceneAgent::Learned(mut agent) => {
            agent.load_from(&checkpoint).map_err(|e| e.to_string())?;
            Ok(SceneAgent::Learned(agent))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn scene(agent_noise: f64) -> ResolvedScene {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
        crate::scene::load(&path, &[format!("agent=Expert((noise: {agent_noise}))")]).expect("valid")
    }

    #[test]
    fn the_supervisor_nearly_always_succeeds_and_a_very_noisy_agent_does_not() {
        let supervisor = evaluate(&scene(0.5), EvalPolicy::Supervisor, 100, None);
        assert!(supervisor.success_rate() >= 0.9, "{supervisor:?}");
        assert_eq!(supervisor.mean_return, supervisor.success_rate());
        let noisy = evaluate(&scene(3.0), EvalPolicy::Agent, 100, None);
        assert!(noisy.success_rate() < 0.5 && noisy.violations > 50, "{noisy:?}");
        assert_eq!(evaluate(&scene(3.0), EvalPolicy::Agent, 100, None), noisy, "seeded");
    }
}
