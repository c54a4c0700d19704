//! `fleet plot`: metrics over time, mean ± 1 std per group.

use std::path::PathBuf;

use super::*;

#[derive(clap::Args)]
pub(super) struct PlotArgs {
    /// Sweep output directories or run directories.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// A metric to draw (repeatable) [default: successes, violations, hard_resets, idle_time, rohe].
    #[arg(long)]
    metric: Vec<String>,
    /// Where plot.svg and plot.png go [default: the first DIR]. (A name ending in .svg or .png
    /// is read as the former file name, for one release more.)
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace a plot.svg or plot.png already in --out that was drawn from other folders.
    #[arg(long)]
    force: bool,
    /// Print nothing but errors.
    #[arg(short, long)]
    quiet: bool,
}

pub(super) fn run(args: PlotArgs) -> anyhow::Result<()> {
    let PlotArgs { dirs, metric, out, force, quiet } = args;
    let groups = fleet_studies::results::load_groups(&dirs)?;
    let metrics = if metric.is_empty() {
        fleet_studies::aggregate::DEFAULT_METRICS.map(String::from).to_vec()
    } else {
        metric
    };
    let stem = match out {
        Some(file) if matches!(file.extension().and_then(|e| e.to_str()), Some("svg" | "png")) => {
            eprintln!(
                "note: --out is now the folder plot.svg and plot.png go into; {} is read as the former file name (for one release more)",
                file.display()
            );
            file
        }
        Some(folder) => {
            refuse_replacing(&folder, &dirs, &["plot.svg", "plot.png"], force)?;
            folder.join("plot")
        }
        None => {
            refuse_replacing(&dirs[0], &dirs, &["plot.svg", "plot.png"], force)?;
            dirs[0].join("plot")
        }
    };
    for file in fleet_studies::plot::draw(&groups, &metrics, &stem)? {
        if !quiet {
            outln!("{}", file.display());
        }
    }
    Ok(())
}
