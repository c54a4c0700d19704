//! `fleet schedule`: a corrective shared-autonomy study, or one participant's session, simulated or
//! with a person at the operator station.

use std::path::PathBuf;

use super::*;

#[derive(clap::Args)]
pub(super) struct ScheduleArgs {
    /// The sanding scene file (.ron).
    scene: PathBuf,
    /// Output directory [default: runs/<scene>-<seed>].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    overrides: StudyOverrides,
    /// Replace the output directory if it holds an earlier study (or anything else).
    #[arg(long)]
    force: bool,
    /// With a scene that has a `protocol`: continue the interrupted session in DIR (its
    /// DIR.incomplete), its finished rounds replayed and required to give the rows on
    /// record; the scene, overrides and participant must be those it was started with.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "force"])]
    resume: Option<PathBuf>,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
    /// With a scene that has a `protocol`: the participant whose session this is (their
    /// number sets the order of the conditions and their workpieces).
    /// [default: 0]
    #[arg(long, value_name = "N")]
    participant: Option<usize>,
    /// A person is the operator of the session, at a page this command serves (it prints
    /// the URL); the ticks keep to the wall clock.
    #[arg(long)]
    serve: bool,
    /// With --serve: the address to listen on (loopback unless told otherwise; port 0 picks
    /// a free one).
    #[arg(
        long,
        visible_alias = "listen",
        value_name = "ADDR",
        default_value = "127.0.0.1:8080",
        requires = "serve"
    )]
    bind: std::net::SocketAddr,
    /// With --serve: start at the latest this many seconds after the server listens, whether
    /// or not the page is open [default: wait until it is].
    #[arg(long, value_name = "SECONDS", requires = "serve", allow_negative_numbers = true)]
    start_after: Option<f64>,
}

pub(super) fn run(args: ScheduleArgs) -> anyhow::Result<()> {
    match args {
        ScheduleArgs {
            scene,
            out,
            overrides,
            force,
            resume,
            quiet,
            participant,
            serve: true,
            bind,
            start_after,
        } => {
            let start_after = seconds_to_wait(start_after)?;
            let resolved = fleet_schedule::load(&scene, &overrides.list_for_study())?;
            let (out, begin) = session_begin(out, force, resume);
            serve_session(&resolved, participant.unwrap_or(0), out, begin, quiet, bind, start_after)?;
        }
        ScheduleArgs { scene, out, overrides, force, resume, quiet, participant, .. } => {
            let resolved = fleet_schedule::load(&scene, &overrides.list_for_study())?;
            if resolved.scene.protocol.is_some() {
                let participant = participant.unwrap_or(0);
                let (out, begin) = session_begin(out, force, resume);
                let (dir, output) =
                    fleet_schedule::session::run_simulated(&resolved, participant, out, begin)?;
                outln!("{}", fleet_schedule::session::summary_line(&resolved, &dir, &output));
                return Ok(());
            }
            anyhow::ensure!(
                participant.is_none(),
                "--participant: {} has no `protocol`, so it describes a study, not a participant's session",
                scene.display()
            );
            anyhow::ensure!(
                resume.is_none(),
                "--resume: {} has no `protocol`: a study is not resumed, it runs again (in seconds to minutes)",
                scene.display()
            );
            let progress = if quiet { Progress::Quiet } else { Progress::Auto };
            let s = fleet_schedule::run(&resolved, out, force, progress)?;
            outln!(
                "{}: task length {:.1} s → {:.1} s, high confidence {:.1}% (ground truth {:.1}%), {} overlaps, sampling {:.2} s for {} schedules",
                s.dir.display(),
                s.first_total_time,
                s.last_total_time,
                100.0 * s.last_high_confidence,
                100.0 * s.ground_truth_high_confidence,
                s.overlaps,
                s.sampling_seconds,
                s.schedules
            );
        }
    }
    Ok(())
}

/// A session's folder and how it begins: `--resume DIR` (or `DIR.incomplete`) continues the
/// interrupted session there, otherwise a new one goes into `--out`.
fn session_begin(
    out: Option<PathBuf>,
    force: bool,
    resume: Option<PathBuf>,
) -> (Option<PathBuf>, fleet_schedule::session::Begin) {
    match resume {
        Some(dir) => {
            let dir = match dir.to_str().and_then(|d| d.strip_suffix(".incomplete")) {
                Some(name) => PathBuf::from(name),
                None => dir,
            };
            (Some(dir), fleet_schedule::session::Begin::Resume)
        }
        None => (out, fleet_schedule::session::Begin::New { force }),
    }
}

/// `fleet schedule SCENE --serve`: the operator's page, the session, its summary.
#[cfg(feature = "serve")]
fn serve_session(
    resolved: &fleet_schedule::ResolvedSandingScene,
    participant: usize,
    out: Option<PathBuf>,
    begin: fleet_schedule::session::Begin,
    quiet: bool,
    bind: std::net::SocketAddr,
    start_after: Option<std::time::Duration>,
) -> anyhow::Result<()> {
    let options =
        fleet_servers::station::OperatorOptions { bind, participant, out, begin, start_after, talk: !quiet };
    let (dir, output, clock) =
        fleet_servers::station::serve(resolved, &options, |url| outln!("operator: {url}"))?;
    outln!("{}", fleet_schedule::session::summary_line(resolved, &dir, &output));
    outln!(
        "clock: {} ticks of {:.3} s, {} late (at most {:.3} s), {} slips; planning {:.2} s for {} rounds",
        clock.ticks,
        clock.period_seconds,
        clock.late_ticks,
        clock.max_late_seconds,
        clock.slips,
        clock.planning_seconds,
        clock.planning_ticks
    );
    Ok(())
}

#[cfg(not(feature = "serve"))]
fn serve_session(
    _: &fleet_schedule::ResolvedSandingScene,
    _: usize,
    _: Option<PathBuf>,
    _: fleet_schedule::session::Begin,
    _: bool,
    _: std::net::SocketAddr,
    _: Option<std::time::Duration>,
) -> anyhow::Result<()> {
    anyhow::bail!("--serve: this build of fleet has no `serve` feature (cargo build --features serve)")
}
