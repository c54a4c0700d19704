//! `fleet eval`: one policy rolled out alone, with no humans.

use std::path::PathBuf;

use fleet_driver::eval::EvalPolicy;

use super::*;

#[derive(clap::Args)]
pub(super) struct EvalArgs {
    /// The scene file (.ron).
    scene: PathBuf,
    /// Which policy: the supervisor π_H or the scene's agent.
    #[arg(long, value_enum)]
    policy: PolicyArg,
    /// Episodes to roll out.
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// Load the agent's weights from this run directory's checkpoints.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    #[command(flatten)]
    overrides: SceneOverrides,
    /// Print the result line only.
    #[arg(long, short)]
    quiet: bool,
}

pub(super) fn run(args: EvalArgs) -> anyhow::Result<()> {
    let EvalArgs { scene, policy, episodes, checkpoint, overrides, quiet } = args;
    let resolved = fleet_driver::scene::load(&scene, &overrides.list())?;
    let agent = checkpoint.as_ref().map(|dir| fleet_driver::eval::load_agent(&resolved, dir)).transpose()?;
    if episodes == 0 {
        anyhow::bail!("--episodes must be at least 1");
    }
    let policy = match policy {
        PolicyArg::Supervisor => EvalPolicy::Supervisor,
        PolicyArg::Agent => EvalPolicy::Agent,
    };
    let used = match (policy, &checkpoint) {
        (EvalPolicy::Supervisor, _) => "the supervisor".to_owned(),
        (EvalPolicy::Agent, Some(dir)) => {
            format!("the agent ({}) from checkpoint {}", resolved.scene.agent.name(), dir.display())
        }
        (EvalPolicy::Agent, None) => {
            format!("the agent ({}), pretrained as the scene says", resolved.scene.agent.name())
        }
    };
    let environment = fleet_driver::eval::evaluated_environment(&resolved.scene);
    if environment.name() == "Spaces" {
        anyhow::bail!(
            "{}: environment.task: the robots' task is Spaces, which nothing here simulates: there is nothing to evaluate a policy on",
            scene.display()
        );
    }
    let horizon = environment.with_built(
        1,
        &mut fleet_framework::rng::stream(resolved.scene.seed, "eval-horizon"),
        |env, _| env.horizon(),
    );
    if !quiet {
        outln!(
            "eval: {used} on {}{} ({}), {episodes} episodes of at most {horizon} steps, seed {}",
            environment.name(),
            if std::ptr::eq(environment, &resolved.scene.environment) {
                ""
            } else {
                ", the remote robots' task simulated here"
            },
            scene.display(),
            resolved.scene.seed
        );
    }
    let report = fleet_driver::eval::evaluate(&resolved, policy, episodes, agent);
    outln!(
        "{} episodes: success rate {:.3}, mean return {:.3}, violations {}",
        report.episodes,
        report.success_rate(),
        report.mean_return,
        report.violations
    );
    Ok(())
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum PolicyArg {
    Supervisor,
    Agent,
}
