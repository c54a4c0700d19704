//! The `fleet` command line: run, check and evaluate fleet-learning scenes.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use fleet::run::{Progress, RunOptions};

#[derive(Parser)]
#[command(
    name = "fleet",
    version,
    about = "Interactive fleet learning: N robots, M humans, one shared policy."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene and write scene.ron, metrics.csv, summary.json (and trace.jsonl).
    Run {
        /// The scene file (.ron).
        scene: PathBuf,
        /// Override the scene's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Override the number of fleet steps T.
        #[arg(long)]
        steps: Option<u64>,
        /// Output directory [default: runs/<scene>-<seed>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write trace.jsonl, one line per step.
        #[arg(long)]
        trace: bool,
        /// Override any scene field by its dotted path, e.g. fleet.humans=1.
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// No progress output.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Validate a scene (with overrides): exit 0, or print what is wrong.
    Check {
        /// The scene file (.ron).
        scene: PathBuf,
        /// Override any scene field by its dotted path.
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run {
            scene,
            seed,
            steps,
            out,
            trace,
            mut set,
            quiet,
        } => {
            set.extend(seed.map(|s| format!("seed={s}")));
            set.extend(steps.map(|t| format!("fleet.steps={t}")));
            let resolved = fleet::scene::load(&scene, &set)?;
            let options = RunOptions {
                out,
                trace,
                progress: if quiet {
                    Progress::Quiet
                } else {
                    Progress::Auto
                },
            };
            let summary = fleet::run::run(&resolved, &options)?;
            print!("{}", fleet::run::summary_table(&summary));
        }
        Command::Check { scene, set } => {
            let resolved = fleet::scene::load(&scene, &set)?;
            let f = &resolved.scene.fleet;
            println!(
                "ok: {} — {} robots, {} humans, t_T = {}, t_R = {}, {} steps, seed {}",
                scene.display(),
                f.robots,
                f.humans,
                f.min_teleop,
                f.hard_reset,
                f.steps,
                resolved.scene.seed
            );
        }
    }
    Ok(())
}
