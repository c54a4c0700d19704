//! `fleet run`: a scene run to its end, its outputs written (docs/DESIGN.md, "Commands and outputs").

use std::path::PathBuf;

use super::*;

#[derive(clap::Args)]
pub(super) struct RunArgs {
    /// The scene file (.ron).
    scene: PathBuf,
    #[command(flatten)]
    overrides: SceneOverrides,
    #[command(flatten)]
    outputs: RunOutputs,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
    /// Progress as `progress DONE STEPS ROW` lines on stderr, for `fleet sweep`.
    #[arg(long, hide = true)]
    progress_lines: bool,
}

pub(super) fn run(args: RunArgs) -> anyhow::Result<()> {
    let RunArgs { scene, overrides, outputs, quiet, progress_lines } = args;
    let set = overrides.list();
    let resolved = fleet_driver::scene::load(&scene, &set)?;
    for warning in fleet_driver::scene::warnings(&resolved) {
        eprintln!("warning: {}: {warning}", scene.display());
    }
    let progress = match (progress_lines, quiet) {
        (true, _) => Progress::Lines,
        (false, true) => Progress::Quiet,
        (false, false) => Progress::Auto,
    };
    let options = outputs.options(progress);
    let summary = match fleet_driver::run::run(&resolved, &options) {
        Err(fleet_driver::run::RunError::Unmet { dir, message, table }) => {
            out!("{table}");
            return Err(fleet_driver::run::RunError::Unmet { dir, message, table: String::new() }.into());
        }
        other => other?,
    };
    out!("{}", fleet_driver::run::summary_table(&summary));
    Ok(())
}
