//! `fleet serve`: a run with some of its humans as seats for people in browsers.

use std::path::PathBuf;

use super::*;

#[derive(clap::Args)]
pub(super) struct ServeArgs {
    /// The scene file (.ron).
    scene: PathBuf,
    /// Address to listen on (loopback unless told otherwise; port 0 picks a free one).
    #[arg(long, visible_alias = "listen", value_name = "ADDR", default_value = "127.0.0.1:8080")]
    bind: std::net::SocketAddr,
    #[command(flatten)]
    overrides: SceneOverrides,
    #[command(flatten)]
    outputs: RunOutputs,
    /// Start stepping at the latest this many seconds after the server listens, whether or
    /// not a person has taken a seat [default: wait until one does; 0: do not wait].
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    start_after: Option<f64>,
    /// Print nothing but the URLs, the end-of-run table and errors (no progress).
    #[arg(long, short)]
    quiet: bool,
}

pub(super) fn run(args: ServeArgs) -> anyhow::Result<()> {
    let ServeArgs { scene, bind, overrides, outputs, start_after, quiet } = args;
    let start_after = seconds_to_wait(start_after)?;
    let resolved = fleet_driver::scene::load(&scene, &overrides.list())?;
    for warning in fleet_driver::scene::warnings(&resolved) {
        eprintln!("warning: {}: {warning}", scene.display());
    }
    let progress = if quiet { Progress::Quiet } else { Progress::Auto };
    let options = fleet_servers::serve::ServeOptions { bind, run: outputs.options(progress), start_after };
    let (summary, seats) = fleet_servers::serve::serve(&resolved, &options, |urls| {
        for (k, url) in urls.seats.iter().enumerate() {
            outln!("seat {k}: {url}");
        }
        outln!("dashboard: {}", urls.dashboard);
    })?;
    out!("{}", fleet_driver::run::summary_table(&summary));
    for s in &seats {
        outln!(
            "seat {}: {} actions, {} unanswered, {} resets, away {} steps",
            s.seat,
            s.stats.actions,
            s.stats.unanswered,
            s.stats.resets,
            s.stats.away_steps
        );
    }
    Ok(())
}
