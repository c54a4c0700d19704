//! `fleet eval`: one policy alone (no humans) for K episodes: success rate and mean return.

use fleet_framework::prelude::*;

use crate::app::build_agent;
use crate::scene::ResolvedScene;

pub use fleet_framework::eval::EvalReport;

/// Which policy to roll out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvalPolicy {
    /// The human supervisors' policy π_H.
    Supervisor,
    /// The scene's agent π_θ.
    Agent,
}

/// The environment `fleet eval` rolls a scene's policy out in: the scene's own, or for robots
/// that run elsewhere (`Remote`), their task simulated here.
pub fn evaluated_environment(scene: &crate::scene::Scene) -> &fleet_framework::EnvironmentChoice {
    #[cfg(feature = "remote")]
    if let Some(remote) = scene.environment.config::<fleet_remote::RemoteEnvironment>() {
        return &remote.task;
    }
    &scene.environment
}

/// Rolls `policy` out for `episodes` episodes of the scene's environment
/// ([`evaluated_environment`]), side by side (one robot per episode), each until success,
/// violation or the horizon. A Remote scene whose robots' task is `Spaces` has nothing here to
/// roll out on: the caller refuses it first, as `fleet eval` does (its robots' environment is
/// never stepped, and stepping it is an invariant's panic).
///
/// `agent` replaces the scene's own (e.g. one loaded from a checkpoint).
pub fn evaluate(
    resolved: &ResolvedScene,
    policy: EvalPolicy,
    episodes: usize,
    agent: Option<Box<dyn Agent>>,
) -> EvalReport {
    let scene = &resolved.scene;
    let environment = evaluated_environment(scene);
    match policy {
        EvalPolicy::Supervisor => environment.roll_out(episodes, scene.seed, None),
        EvalPolicy::Agent => {
            let mut agent = agent.unwrap_or_else(|| {
                build_agent(resolved, episodes, true)
                    .unwrap_or_else(|e| panic!("invariant: a checked scene's agent builds: {e}"))
            });
            environment.roll_out(episodes, scene.seed, Some(agent.as_mut()))
        }
    }
}

/// Why a checkpoint's agent could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadAgentError {
    /// The scene's agent has no weights (the fixed expert).
    #[error("--checkpoint {}: the scene's agent ({agent}) has no weights to load", dir.display())]
    NoWeights {
        /// The directory given.
        dir: std::path::PathBuf,
        /// The agent's registered name.
        agent: &'static str,
    },
    /// No checkpoint in the directory given.
    #[error("{}: no checkpoint here (looked for {file} in checkpoints/final, final and the directory itself)", dir.display())]
    NotFound {
        /// The directory given.
        dir: std::path::PathBuf,
        /// The file a checkpoint of the scene's agent holds.
        file: &'static str,
    },
    /// The scene's agent could not be built.
    #[error("{0}")]
    Build(crate::app::BuildError),
    /// The checkpoint does not fit the scene's agent, or cannot be read.
    #[error("{error}{}", run_scene.as_ref().map_or_else(String::new, |scene| format!(
        "; the run that made it has its own scene: `fleet eval {} --policy agent --checkpoint {}`",
        scene.display(),
        given.display()
    )))]
    Load {
        /// The directory given with `--checkpoint`.
        given: std::path::PathBuf,
        /// The `scene.ron` of the run the checkpoint belongs to, where there is one.
        run_scene: Option<std::path::PathBuf>,
        /// What the agent reported (it names the checkpoint).
        error: fleet_framework::CheckpointError,
    },
}

/// The scene's agent with the weights of the checkpoint in `dir` (a run directory, its
/// `checkpoints/` or one checkpoint inside it).
pub fn load_agent(resolved: &ResolvedScene, dir: &std::path::Path) -> Result<Box<dyn Agent>, LoadAgentError> {
    let agent = &resolved.scene.agent;
    let Some(file) = agent.capabilities().checkpoint_file else {
        return Err(LoadAgentError::NoWeights { dir: dir.to_owned(), agent: agent.name() });
    };
    let checkpoint = [dir.join("checkpoints/final"), dir.join("final"), dir.to_path_buf()]
        .into_iter()
        .find(|d| d.join(file).is_file())
        .ok_or_else(|| LoadAgentError::NotFound { dir: dir.to_owned(), file })?;
    let mut agent = build_agent(resolved, 1, false).map_err(LoadAgentError::Build)?;
    agent.load(&checkpoint).map_err(|error| {
        // The run directory: the one given, or the checkpoint's run above `checkpoints/…`.
        let run_scene = checkpoint
            .ancestors()
            .take(3)
            .filter(|d| !d.as_os_str().is_empty())
            .map(|d| d.join("scene.ron"))
            .find(|p| p.is_file());
        LoadAgentError::Load { given: dir.to_owned(), run_scene, error }
    })?;
    Ok(agent)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn scene(agent_noise: f64) -> ResolvedScene {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/navigation.ron");
        crate::scene::load(&path, &[format!("agent=Expert((noise: {agent_noise}))")]).expect("valid")
    }

    #[test]
    fn a_checkpoint_is_looked_for_by_what_the_agent_declares() {
        let dir = tempfile::tempdir().expect("dir");
        let refused = load_agent(&scene(0.5), dir.path()).err().expect("the expert has no weights");
        assert!(matches!(refused, LoadAgentError::NoWeights { agent: "Expert", .. }), "{refused}");
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/navigation_cur.ron");
        let learned = crate::scene::load(&path, &[]).expect("valid");
        let missing = load_agent(&learned, dir.path()).err().expect("no checkpoint in an empty directory");
        assert!(matches!(missing, LoadAgentError::NotFound { file: "agent.json", .. }), "{missing}");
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
