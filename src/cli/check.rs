//! `fleet check`: a scene of either kind validated, or printed as resolved.

use std::path::PathBuf;

use super::*;

#[derive(clap::Args)]
pub(super) struct CheckArgs {
    /// The scene file (.ron).
    scene: PathBuf,
    #[command(flatten)]
    overrides: CheckOverrides,
    /// Print nothing on success (the exit code says it); warnings and errors still go to
    /// stderr.
    #[arg(long, short)]
    quiet: bool,
    /// Print the scene as resolved (overrides applied, defaults filled in, files it names
    /// inlined) instead of `ok`: what a run of it records as its `scene.ron`.
    #[arg(long)]
    print: bool,
}

pub(super) fn run(args: CheckArgs) -> anyhow::Result<()> {
    match args {
        CheckArgs { scene, overrides, print, quiet } if is_sanding_scene(&scene) => {
            let resolved = fleet_schedule::load(&scene, &overrides.study().list_for_study())?;
            if print {
                out!("{}", fleet_schedule::to_ron(&resolved));
            } else if !quiet && resolved.scene.protocol.is_some() {
                outln!(
                    "ok: {} — a participant's session of the corrective pilot study ({})",
                    scene.display(),
                    resolved.name()
                );
            } else if !quiet {
                outln!("ok: {} — a corrective shared-autonomy study ({})", scene.display(), resolved.name());
            }
        }
        CheckArgs { scene, overrides, print: true, .. } => {
            out!("{}", fleet_driver::scene::load(&scene, &overrides.fleet().list())?.to_ron());
        }
        CheckArgs { scene, overrides, print: false, quiet } => {
            let resolved = fleet_driver::scene::load(&scene, &overrides.fleet().list())?;
            for warning in fleet_driver::scene::warnings(&resolved) {
                eprintln!("warning: {}: {warning}", scene.display());
            }
            let f = &resolved.scene.fleet;
            if !quiet {
                outln!(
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
    }
    Ok(())
}

/// Whether the file at `path` holds a corrective shared-autonomy scene (`SandingScene(…)`) rather
/// than a fleet `Scene(…)`: its first item after comments and blank lines says so.
fn is_sanding_scene(path: &std::path::Path) -> bool {
    let Ok(text) = std::fs::read_to_string(path) else { return false };
    text.lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with("//") && !l.starts_with("#!"))
        .is_some_and(|l| l.starts_with("SandingScene"))
}
