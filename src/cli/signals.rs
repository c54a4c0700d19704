//! `fleet signals`: how well each priority signal predicts what it stands for.

use std::path::PathBuf;

use super::*;

#[derive(clap::Args)]
pub(super) struct SignalsArgs {
    /// Run directories or sweep output directories (each finished cell is a run, pooled by
    /// group).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// "A violation soon" is within K steps [default: each run's t_T].
    #[arg(long, value_name = "K")]
    within: Option<u32>,
    /// The supervisor disagrees when its action differs from the policy's by more than this
    /// (in half-ranges of the action space, root mean square over dimensions).
    #[arg(long, default_value_t = fleet_studies::signals::DISAGREE)]
    disagree: f32,
    /// Where signals.json and the picture go [default: the first DIR].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace a signals report already in --out that was made from other folders.
    #[arg(long)]
    force: bool,
    /// Print nothing but errors.
    #[arg(short, long)]
    quiet: bool,
}

pub(super) fn run(args: SignalsArgs) -> anyhow::Result<()> {
    let SignalsArgs { dirs, within, disagree, out, force, quiet } = args;
    let target = out.clone().unwrap_or_else(|| dirs[0].clone());
    refuse_replacing(&target, &dirs, &["signals.json", "signals.svg", "signals.png"], force)?;
    if !(disagree.is_finite() && disagree >= 0.0) {
        anyhow::bail!("--disagree {disagree}: give a finite number ≥ 0");
    }
    if within == Some(0) {
        anyhow::bail!("--within 0: a violation soon needs at least 1 step");
    }
    let report =
        fleet_studies::signals::run(&fleet_studies::signals::SignalsOptions { dirs, within, disagree, out })?;
    if !quiet {
        outln!("{}", fleet_studies::signals::markdown(&report).trim_end());
        for file in &report.written {
            outln!("{}", file.display());
        }
    }
    Ok(())
}
