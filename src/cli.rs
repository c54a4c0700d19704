//! The `fleet` command line as a library: [`main`] is the stock `fleet`, and [`main_with`] the same
//! command line with a program's own environments, agents and priority functions (see
//! `examples/custom_environment.rs`). A sweep started from such a program runs its cells with
//! that program.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use fleet_framework::Registry;

use crate::eval::EvalPolicy;
use crate::run::{Progress, RunOptions};

/// `print!` that ends the program quietly when stdout is a closed pipe (`fleet … | head -1`), as
/// command-line tools do, instead of panicking.
macro_rules! out {
    ($($arg:tt)*) => { write_stdout(format_args!($($arg)*)) };
}

/// `println!`, the same way.
macro_rules! outln {
    ($($arg:tt)*) => { write_stdout(format_args!("{}\n", format_args!($($arg)*))) };
}

fn write_stdout(text: std::fmt::Arguments<'_>) {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    if let Err(e) = stdout.write_fmt(text).and_then(|()| stdout.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: cannot write to stdout: {e}");
        std::process::exit(1);
    }
}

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
    },
    /// Run a scene with some of its humans as seats for people in browsers (the scene's
    /// `people`); prints each seat's URL and the dashboard's, then writes the outputs of `run`
    /// and seats.json.
    #[cfg(feature = "serve")]
    Serve {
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
    },
    /// Roll out one policy alone (no humans) and print success rate and mean return.
    Eval {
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
    },
    /// Host simulated robots of a Remote scene's task: each joins the fleet with its key (from
    /// the scene's keys file) and answers its commands until the run is over.
    #[cfg(feature = "remote")]
    Robots {
        /// The Remote scene file (.ron).
        scene: PathBuf,
        /// The fleet's zenoh endpoint [default: the scene's `environment.listen`].
        #[arg(long, value_name = "ENDPOINT")]
        connect: Option<String>,
        /// How many robots [default: from --first to the last].
        #[arg(long, value_name = "K")]
        robots: Option<usize>,
        /// The first robot's index.
        #[arg(long, value_name = "I", default_value_t = 0)]
        first: usize,
        /// Give up when no fleet welcomed the robots within this many seconds [default: wait].
        #[arg(long, value_name = "SECONDS")]
        join_timeout: Option<f64>,
        /// The robots' keys file (`robot key` per line) [default: where the scene's `keys`
        /// says; a scene whose keys are `Generated` needs the run's file, which the fleet prints].
        #[arg(long, value_name = "FILE")]
        keys: Option<PathBuf>,
        /// With a `tls/` endpoint: the authority that signed the fleet's certificate and the
        /// robots' (PEM).
        #[arg(long, value_name = "FILE", requires_all = ["certificate", "private_key"])]
        root_ca: Option<PathBuf>,
        /// With a `tls/` endpoint: the robots' certificate, signed by --root-ca (PEM).
        #[arg(long, value_name = "FILE", requires = "root_ca")]
        certificate: Option<PathBuf>,
        /// With a `tls/` endpoint: the certificate's private key (PEM).
        #[arg(long, value_name = "FILE", requires = "root_ca")]
        private_key: Option<PathBuf>,
        #[command(flatten)]
        overrides: SceneOverrides,
        /// Print nothing but errors.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Run the corrective shared-autonomy study of a sanding scene and write its outputs.
    Schedule {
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
    },
    /// Validate a scene (with overrides): exit 0, or print what is wrong.
    Check {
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
    },
    /// Run a sweep's cells (presets × axes × seeds) in parallel, resumably; aggregate and plot.
    /// With `--engine slurm`, submit them to a Slurm cluster as job arrays; with a sweep's
    /// output directory, run one of its cells, or report on, collect or resubmit its cells.
    Sweep {
        /// The sweep file (.ron), or a sweep's output directory (with --cell, --status,
        /// --collect or --resubmit-failed).
        sweep: PathBuf,
        /// Cells run at once [default: the available cores; with --cell, the task's
        /// SLURM_CPUS_PER_TASK, else 1].
        #[arg(long)]
        jobs: Option<usize>,
        /// Output directory [default: runs/<sweep>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Check the sweep file and every cell's scene, write nothing (with --engine slurm, also
        /// show the arrays it would submit).
        #[arg(long)]
        check: bool,
        /// Write into the output directory even if it holds something other than this sweep's
        /// outputs (the sweep's own directory resumes without it).
        #[arg(long)]
        force: bool,
        /// Write the output directory (manifest.json, every cell's scene) and run nothing: any
        /// scheduler then runs `fleet sweep DIR --cell I` for each cell.
        #[arg(long, conflicts_with = "check")]
        prepare: bool,
        /// Where the cells run: here, or as Slurm job arrays (submitted with sbatch).
        #[arg(long, value_enum, default_value_t = EngineArg::Local)]
        engine: EngineArg,
        /// An sbatch option for every array task (repeatable), e.g. --slurm-arg=--partition=batch;
        /// after the sweep file's `slurm` settings, so it overrides them.
        #[arg(long = "slurm-arg", value_name = "ARG", allow_hyphen_values = true)]
        slurm_arg: Vec<String>,
        /// Cells per Slurm array task.
        #[arg(long, value_name = "K", default_value_t = 1)]
        cells_per_task: usize,
        /// At most P tasks of an array at once (Slurm's --array=…%P).
        #[arg(long, value_name = "P")]
        max_running: Option<usize>,
        /// Run cell I of the sweep in DIR (its index from 0, or its id; repeatable): nothing to do
        /// when finished, resumed when stopped midway. Without it, the index comes from
        /// SLURM_ARRAY_TASK_ID (or JOB_COMPLETION_INDEX, a Kubernetes Indexed Job's). With
        /// --verify: a cell to re-run and compare.
        #[arg(long, value_name = "I")]
        cell: Vec<String>,
        /// Show which cells of the sweep in DIR are done, running, pending or failed.
        #[arg(long, conflicts_with_all = ["cell", "collect", "resubmit_failed"])]
        status: bool,
        /// Aggregate and plot the finished cells of the sweep in DIR.
        #[arg(long, conflicts_with_all = ["cell", "resubmit_failed"])]
        collect: bool,
        /// Submit the failed cells of the sweep in DIR again, as a new array.
        #[arg(long, conflicts_with_all = ["cell"])]
        resubmit_failed: bool,
        /// Run the finished cells of the sweep in DIR again in a scratch directory and compare
        /// their outputs with DIR's byte for byte, naming the first difference of each (with
        /// --cell, the cells named; with --pick, as many more at random).
        #[arg(long, conflicts_with_all = ["status", "collect", "resubmit_failed"])]
        verify: bool,
        /// With --verify: pick this many cells at random [default: every finished cell].
        #[arg(long, value_name = "K", requires = "verify")]
        pick: Option<usize>,
        /// With --verify --pick: the seed of the choice.
        #[arg(long, value_name = "S", requires = "verify")]
        pick_seed: Option<u64>,
        /// The former name of --pick (one release more).
        #[arg(long, value_name = "K", requires = "verify", hide = true, conflicts_with = "pick")]
        cells: Option<usize>,
        /// The former name of --pick-seed (one release more).
        #[arg(long, value_name = "S", requires = "verify", hide = true, conflicts_with = "pick_seed")]
        seed: Option<u64>,
        /// Override a scene field of every cell by its dotted path, after the sweep file's own
        /// overrides, presets and axes (repeatable), e.g. fleet.humans=1.
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// Override the number of fleet steps T of every cell (after --set), e.g. to shrink a
        /// study. (A sweep's seeds are its `seeds`.)
        #[arg(long)]
        steps: Option<u64>,
        /// No progress output.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Compare groups at one step: mean, interquartile mean with a 95% bootstrap interval, and
    /// for every pair the difference and the probability of improvement; read the sweep's claims.
    Compare {
        /// Sweep output directories or run directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// A metric to compare (repeatable) [default: successes, violations, hard_resets, idle_time, rohe].
        #[arg(long)]
        metric: Vec<String>,
        /// The step to compare at [default: the last step every run reached].
        #[arg(long)]
        at: Option<u64>,
        /// Read the claims of this sweep file [default: those in DIR/manifest.json].
        #[arg(long)]
        claims: Option<PathBuf>,
        /// Where compare.md, compare.json and claims.json go [default: the first DIR] (with
        /// --across: across.md, across.json and the profiles' pictures [default: ./across]).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace a comparison already in --out that was made from other folders (a folder's own
        /// comparison, `fleet compare DIR`, is written again without it).
        #[arg(long)]
        force: bool,
        /// The seed of the bootstrap's draws (where the runs are too many to enumerate).
        #[arg(long, value_name = "S", default_value_t = 1)]
        bootstrap_seed: u64,
        /// The former name of --bootstrap-seed (one release more).
        #[arg(long, value_name = "S", hide = true)]
        seed: Option<u64>,
        /// Print nothing but errors.
        #[arg(short, long)]
        quiet: bool,
        /// Compute nothing: print the claims of each DIR's claims.json (written by an earlier
        /// `fleet compare DIR`) as one table, a column per study.
        #[arg(long, conflicts_with_all = ["metric", "at", "claims", "out", "force"])]
        table: bool,
        /// One verdict over the studies, each DIR a task: per-task normalized scores (0 = the
        /// task's worst group, 1 = its best), their IQM with stratified bootstrap
        /// intervals, probabilities of improvement and performance profiles; writes across.md,
        /// across.json, across.svg and across.png into --out [default: ./across].
        #[arg(long, conflicts_with_all = ["at", "claims", "table"])]
        across: bool,
    },
    /// How well each priority signal predicts what it stands for, from runs made with
    /// `--signals`: risk against a violation soon, goal risk against the episode failing,
    /// uncertainty against the supervisor disagreeing (AUC, Brier score, reliability, by episode
    /// step); writes signals.json, signals.svg and signals.png.
    Signals {
        /// Run directories or sweep output directories (each finished cell is a run, pooled by
        /// group).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// "A violation soon" is within K steps [default: each run's t_T].
        #[arg(long, value_name = "K")]
        within: Option<u32>,
        /// The supervisor disagrees when its action differs from the policy's by more than this
        /// (in half-ranges of the action space, root mean square over dimensions).
        #[arg(long, default_value_t = crate::signals::DISAGREE)]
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
    },
    /// Plot metrics over time (mean ± 1 std per group) of sweep outputs or run directories.
    #[cfg(feature = "plot")]
    Plot {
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
    },
}

/// Refuses to replace the files `names` in `out` unless `force`, or `out` is the one folder read
/// (a folder's own derived files are written again from it): what a command made from other
/// folders is not silently lost.
fn refuse_replacing(
    out: &std::path::Path,
    inputs: &[PathBuf],
    names: &[&str],
    force: bool,
) -> anyhow::Result<()> {
    let same = |a: &std::path::Path, b: &std::path::Path| {
        a == b || matches!((a.canonicalize(), b.canonicalize()), (Ok(a), Ok(b)) if a == b)
    };
    if force || matches!(inputs, [one] if same(one, out)) {
        return Ok(());
    }
    if let Some(name) = names.iter().find(|n| out.join(n).exists()) {
        anyhow::bail!(
            "{} is already there (made from other folders than these); give --out another folder, or --force to replace it",
            out.join(name).display()
        );
    }
    Ok(())
}

/// `fleet compare`'s bootstrap seed, from `--bootstrap-seed` or its former name `--seed` (with a
/// note that names the new one).
fn former_bootstrap_seed(seed: Option<u64>, bootstrap_seed: u64) -> u64 {
    match seed {
        Some(seed) => {
            eprintln!("note: --seed is now --bootstrap-seed here (the old name works for one release more)");
            seed
        }
        None => bootstrap_seed,
    }
}

/// The overrides every subcommand that reads a fleet scene takes: `--seed`, `--steps` and `--set`.
#[derive(clap::Args)]
struct SceneOverrides {
    /// Override the scene's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override the number of fleet steps T.
    #[arg(long)]
    steps: Option<u64>,
    /// Override any scene field by its dotted path, e.g. fleet.humans=1 (repeatable; later ones
    /// win).
    #[arg(long = "set", value_name = "PATH=VALUE")]
    set: Vec<String>,
}

/// The overrides of a corrective study's scene: `--seed`, `--steps` (its executions) and `--set`.
#[derive(clap::Args)]
struct StudyOverrides {
    /// Override the scene's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override the executions per trial (the scene's `study.executions`).
    #[arg(long)]
    steps: Option<u64>,
    /// Override any scene field by its dotted path, e.g. study.trials=1 (repeatable; later ones
    /// win).
    #[arg(long = "set", value_name = "PATH=VALUE")]
    set: Vec<String>,
}

impl SceneOverrides {
    /// The `--set` list, with `--seed` and `--steps` last.
    fn list(self) -> Vec<String> {
        let mut set = self.set;
        set.extend(self.seed.map(|s| format!("seed={s}")));
        set.extend(self.steps.map(|t| format!("fleet.steps={t}")));
        set
    }
}

/// The overrides of `fleet check`, which takes either kind of scene.
#[derive(clap::Args)]
struct CheckOverrides {
    /// Override the scene's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override the number of fleet steps T (of a corrective study's scene: its executions per
    /// trial).
    #[arg(long)]
    steps: Option<u64>,
    /// Override any scene field by its dotted path, e.g. fleet.humans=1 or study.trials=1
    /// (repeatable; later ones win).
    #[arg(long = "set", value_name = "PATH=VALUE")]
    set: Vec<String>,
}

impl CheckOverrides {
    fn fleet(self) -> SceneOverrides {
        SceneOverrides { seed: self.seed, steps: self.steps, set: self.set }
    }

    fn study(self) -> StudyOverrides {
        StudyOverrides { seed: self.seed, steps: self.steps, set: self.set }
    }
}

impl StudyOverrides {
    /// The `--set` list for a corrective study: `--seed` its seed, `--steps` its executions.
    fn list_for_study(self) -> Vec<String> {
        let mut set = self.set;
        set.extend(self.seed.map(|s| format!("seed={s}")));
        set.extend(self.steps.map(|t| format!("study.executions={t}")));
        set
    }
}

/// Where a run writes, as `run` and `serve` take it.
#[derive(clap::Args)]
struct RunOutputs {
    /// Output directory [default: runs/<scene>-<seed>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write trace.jsonl, one line per step.
    #[arg(long)]
    trace: bool,
    /// Also record each robot's estimates (uncertainty, risk, goal risk), its rank and reasons,
    /// a sample of the supervisor's disagreement and what followed, into signals.bin (read by
    /// `fleet signals`).
    #[arg(long)]
    signals: bool,
    /// Replace the output directory if it holds an earlier run (or anything else).
    #[arg(long)]
    force: bool,
    /// Continue the interrupted run in DIR (its DIR.incomplete) from its last saved state;
    /// the scene and overrides must be those it was started with.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "force"])]
    resume: Option<PathBuf>,
    /// Share pretrainings through DIR: start from the one stored there for this scene's
    /// environment, agent, N, M and seed, or pretrain and store it (`fleet sweep` does this for
    /// its cells).
    #[arg(long, value_name = "DIR")]
    pretrained: Option<PathBuf>,
}

impl RunOutputs {
    /// The run's options, with `progress`.
    fn options(self, progress: Progress) -> RunOptions {
        // `--resume runs/x` and `--resume runs/x.incomplete` name the same run.
        let resume = self.resume.map(|dir| match dir.to_str().and_then(|d| d.strip_suffix(".incomplete")) {
            Some(name) => PathBuf::from(name),
            None => dir,
        });
        RunOptions {
            out: resume.clone().or(self.out),
            trace: self.trace,
            signals: self.signals,
            progress,
            force: self.force,
            resume: resume.is_some(),
            pretrained: self.pretrained,
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum EngineArg {
    /// Child processes on this machine.
    Local,
    /// Slurm job arrays.
    Slurm,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum PolicyArg {
    Supervisor,
    Agent,
}

/// The stock `fleet`: the built-in environments, agents and priority functions.
pub fn main() -> ExitCode {
    main_with(crate::registry::builtin())
}

/// `fleet` with `registry`'s environments, agents and priority functions (start from
/// [`crate::registry::builtin`] and add yours). Every subcommand works as in the stock `fleet`,
/// and `sweep` launches this program for its cells.
pub fn main_with(registry: Registry) -> ExitCode {
    let cli = Cli::parse();
    let program =
        Program(std::env::current_exe().map_err(|e| format!("cannot find this program's own path: {e}")));
    finish(registry.scope(|| run(cli, &program)))
}

/// The command that runs a sweep's cells: this program, or why its path is not known (an error
/// only for the subcommands that need it).
struct Program(Result<std::path::PathBuf, String>);

impl Program {
    fn path(&self) -> anyhow::Result<std::path::PathBuf> {
        self.0.clone().map_err(anyhow::Error::msg)
    }
}

/// [`main_with`] on `args` (the program's name first) rather than the process's own, with
/// `program` as the command that runs a sweep's cells: for a program that is not itself an
/// executable of its own, such as the Python package's `fleet` command.
/// Returns the exit status: 0, 1 for an error, 2 for a usage error.
pub fn main_from(registry: Registry, args: Vec<std::ffi::OsString>, program: std::path::PathBuf) -> u8 {
    match Cli::try_parse_from(args) {
        Ok(cli) => match registry.scope(|| run(cli, &Program(Ok(program)))) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("error: {e:#}");
                1
            }
        },
        Err(e) => {
            // Help and version are printed and succeed; a usage error is printed and fails.
            let _ = e.print();
            if e.use_stderr() { 2 } else { 0 }
        }
    }
}

fn finish(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli, program: &Program) -> anyhow::Result<()> {
    match cli.command {
        Command::Run { scene, overrides, outputs, quiet, progress_lines } => {
            let set = overrides.list();
            let resolved = crate::scene::load(&scene, &set)?;
            for warning in crate::scene::warnings(&resolved) {
                eprintln!("warning: {}: {warning}", scene.display());
            }
            let progress = match (progress_lines, quiet) {
                (true, _) => Progress::Lines,
                (false, true) => Progress::Quiet,
                (false, false) => Progress::Auto,
            };
            let options = outputs.options(progress);
            let summary = match crate::run::run(&resolved, &options) {
                Err(crate::run::RunError::Unmet { dir, message, table }) => {
                    out!("{table}");
                    return Err(crate::run::RunError::Unmet { dir, message, table: String::new() }.into());
                }
                other => other?,
            };
            out!("{}", crate::run::summary_table(&summary));
        }
        #[cfg(feature = "serve")]
        Command::Serve { scene, bind, overrides, outputs, start_after, quiet } => {
            let start_after = seconds_to_wait(start_after)?;
            let resolved = crate::scene::load(&scene, &overrides.list())?;
            for warning in crate::scene::warnings(&resolved) {
                eprintln!("warning: {}: {warning}", scene.display());
            }
            let progress = if quiet { Progress::Quiet } else { Progress::Auto };
            let options = crate::serve::ServeOptions { bind, run: outputs.options(progress), start_after };
            let (summary, seats) = crate::serve::serve(&resolved, &options, |urls| {
                for (k, url) in urls.seats.iter().enumerate() {
                    outln!("seat {k}: {url}");
                }
                outln!("dashboard: {}", urls.dashboard);
            })?;
            out!("{}", crate::run::summary_table(&summary));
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
        }
        Command::Eval { scene, policy, episodes, checkpoint, overrides, quiet } => {
            let resolved = crate::scene::load(&scene, &overrides.list())?;
            let agent = checkpoint.as_ref().map(|dir| crate::eval::load_agent(&resolved, dir)).transpose()?;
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
            let environment = crate::eval::evaluated_environment(&resolved.scene);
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
            let report = crate::eval::evaluate(&resolved, policy, episodes, agent);
            outln!(
                "{} episodes: success rate {:.3}, mean return {:.3}, violations {}",
                report.episodes,
                report.success_rate(),
                report.mean_return,
                report.violations
            );
        }
        #[cfg(feature = "remote")]
        Command::Robots {
            scene,
            connect,
            robots,
            first,
            join_timeout,
            keys,
            root_ca,
            certificate,
            private_key,
            overrides,
            quiet,
        } => {
            if let Some(s) = join_timeout {
                anyhow::ensure!(s.is_finite() && s > 0.0, "--join-timeout {s}: a number of seconds above 0");
            }
            let resolved = crate::scene::load(&scene, &overrides.list())?;
            let tls = match (root_ca, certificate, private_key) {
                (Some(root_ca), Some(certificate), Some(private_key)) => {
                    Some(fleet_robot::RobotTls { root_ca, certificate, private_key })
                }
                _ => None,
            };
            let options =
                crate::robots::RobotsOptions { connect, first, robots, join_timeout, keys, tls, quiet };
            crate::robots::host(&resolved, &options)?;
        }
        Command::Schedule {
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
            let resolved = crate::schedule::load(&scene, &overrides.list_for_study())?;
            let (out, begin) = session_begin(out, force, resume);
            serve_session(&resolved, participant.unwrap_or(0), out, begin, quiet, bind, start_after)?;
        }
        Command::Schedule { scene, out, overrides, force, resume, quiet, participant, .. } => {
            let resolved = crate::schedule::load(&scene, &overrides.list_for_study())?;
            if resolved.scene.protocol.is_some() {
                let participant = participant.unwrap_or(0);
                let (out, begin) = session_begin(out, force, resume);
                let (dir, output) =
                    crate::schedule::session::run_simulated(&resolved, participant, out, begin)?;
                outln!("{}", crate::schedule::session::summary_line(&resolved, &dir, &output));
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
            let s = crate::schedule::run(&resolved, out, force, progress)?;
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
        Command::Check { scene, overrides, print, quiet } if is_sanding_scene(&scene) => {
            let resolved = crate::schedule::load(&scene, &overrides.study().list_for_study())?;
            if print {
                out!("{}", crate::schedule::to_ron(&resolved));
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
        Command::Check { scene, overrides, print: true, .. } => {
            out!("{}", crate::scene::load(&scene, &overrides.fleet().list())?.to_ron());
        }
        Command::Check { scene, overrides, print: false, quiet } => {
            let resolved = crate::scene::load(&scene, &overrides.fleet().list())?;
            for warning in crate::scene::warnings(&resolved) {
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
        Command::Sweep {
            sweep,
            jobs,
            out,
            check,
            force,
            prepare,
            engine,
            slurm_arg,
            cells_per_task,
            max_running,
            cell,
            status,
            collect,
            resubmit_failed,
            verify,
            pick,
            pick_seed,
            cells,
            seed,
            mut set,
            steps,
            quiet,
        } => {
            set.extend(steps.map(|t| format!("fleet.steps={t}")));
            let slurm = crate::sweep::slurm::SlurmOptions {
                args: slurm_arg,
                cells_per_task,
                max_running,
                program: program.path()?,
            };
            anyhow::ensure!(cells_per_task >= 1, "--cells-per-task must be at least 1");
            anyhow::ensure!(max_running != Some(0), "--max-running must be at least 1");
            if verify {
                anyhow::ensure!(
                    sweep.is_dir(),
                    "--verify takes a sweep's output directory, not a file: {}",
                    sweep.display()
                );
                let jobs =
                    jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
                if cells.is_some() {
                    eprintln!("note: --cells is now --pick (the old name works for one release more)");
                }
                if seed.is_some() {
                    eprintln!(
                        "note: --seed is now --pick-seed here (the old name works for one release more)"
                    );
                }
                let options = crate::sweep::VerifyOptions {
                    named: cell,
                    cells: pick.or(cells),
                    seed: pick_seed.or(seed).unwrap_or(1),
                    program: program.path()?,
                    jobs,
                };
                let report = crate::sweep::verify(&sweep, &options)?;
                let checks = &report.cells;
                let differing = checks.iter().filter(|c| c.difference.is_some()).count();
                for check in checks {
                    let notes = if check.notes.is_empty() {
                        String::new()
                    } else {
                        format!(" ({})", check.notes.join("; "))
                    };
                    match &check.difference {
                        None => outln!("cells/{}: reproduced{notes}", check.id),
                        Some(d) => outln!("cells/{}: differs: {d}{notes}", check.id),
                    }
                    if let Some(kernels) = &check.other_kernels {
                        outln!(
                            "cells/{}: made with {kernels} kernels, re-run here with {}: this version sums the products in one order on both, so a difference is not the CPU's (unless the cell was made by a version before it)",
                            check.id,
                            fleet_policies::cpu::kernel_isa(&fleet_policies::cpu::features())
                        );
                    }
                }
                let derived = &report.derived;
                for name in &derived.same {
                    outln!("{name}: written again from the cells, the same");
                }
                for difference in &derived.differences {
                    outln!("differs: {difference}");
                }
                for note in &derived.notes {
                    outln!("note: {note}");
                }
                anyhow::ensure!(
                    differing == 0 && derived.differences.is_empty(),
                    "{}: {}",
                    sweep.display(),
                    match (differing, derived.differences.len()) {
                        (0, files) => format!("{files} of its derived files differ from what its cells give"),
                        (cells, 0) =>
                            format!("{cells} of {} cells re-run differ from their outputs", checks.len()),
                        (cells, files) => format!(
                            "{cells} of {} cells re-run differ from their outputs, and {files} of its derived files from what its cells give",
                            checks.len()
                        ),
                    }
                );
                outln!(
                    "{}: {} cells re-run, every output the same; {} derived files written again from the cells, the same",
                    sweep.display(),
                    checks.len(),
                    derived.same.len()
                );
                return Ok(());
            }
            if sweep.is_dir() {
                anyhow::ensure!(
                    set.is_empty(),
                    "{} is a sweep's output directory: its cells' scenes are fixed; --set and --steps are for a sweep file",
                    sweep.display()
                );
                let action = match (status, collect, resubmit_failed) {
                    (true, _, _) => DirAction::Status,
                    (_, true, _) => DirAction::Collect,
                    (_, _, true) => DirAction::Resubmit,
                    _ => DirAction::Cells(cell),
                };
                anyhow::ensure!(
                    !check && out.is_none() && !force && !prepare,
                    "{} is a sweep's output directory: --check, --out, --force and --prepare are for a sweep file",
                    sweep.display()
                );
                sweep_dir_command(&sweep, action, jobs, &slurm, program)?;
            } else {
                anyhow::ensure!(
                    cell.is_empty() && !status && !collect && !resubmit_failed,
                    "--cell, --status, --collect and --resubmit-failed take a sweep's output directory, not a file: {}",
                    sweep.display()
                );
                match engine {
                    EngineArg::Slurm if prepare => {
                        let plan = crate::sweep::plan_with(&sweep, &set)?;
                        let dir = out.unwrap_or_else(|| crate::sweep::default_dir(&plan));
                        let arrays = crate::sweep::slurm::prepare(&plan, &dir, force, &slurm)?;
                        let absolute = std::fs::canonicalize(&dir)?;
                        let to_run: usize = arrays.iter().map(|a| a.cells.len()).sum();
                        let finished = plan.cells.len() - to_run;
                        outln!(
                            "{}: {} cells, {finished} finished, {to_run} to run; {} written, nothing submitted",
                            dir.display(),
                            plan.cells.len(),
                            match arrays.len() {
                                0 => "no script".to_owned(),
                                1 => "1 array script".to_owned(),
                                n => format!("{n} array scripts"),
                            }
                        );
                        for array in &arrays {
                            let line = crate::sweep::slurm::sbatch_line(&absolute, array, &slurm, "JOB");
                            outln!("  {line}");
                        }
                        if arrays.iter().any(|a| a.after_first) {
                            outln!(
                                "  (JOB: the job id the first sbatch prints; the second array derives values from the first's cells)"
                            );
                        }
                        if !arrays.is_empty() {
                            outln!(
                                "submitted by hand, the arrays are not in `fleet sweep {} --status`; `fleet sweep {} --engine slurm` submits and follows them",
                                dir.display(),
                                sweep.display()
                            );
                        }
                    }
                    _ if prepare => {
                        let plan = crate::sweep::plan_with(&sweep, &set)?;
                        let dir = out.unwrap_or_else(|| crate::sweep::default_dir(&plan));
                        crate::sweep::prepare(&plan, &dir, force)?;
                        let done = crate::sweep::finished(&plan, &dir).iter().filter(|&&f| f).count();
                        let state = match done {
                            0 => "none run".to_owned(),
                            n if n == plan.cells.len() => "all finished".to_owned(),
                            n => format!("{n} finished, {} to run", plan.cells.len() - n),
                        };
                        outln!(
                            "{}: {} cells, {state}; run each with `fleet sweep {} --cell I` (I = 0 … {}; a finished one is not run again), then --collect",
                            dir.display(),
                            plan.cells.len(),
                            dir.display(),
                            plan.cells.len() - 1
                        );
                    }
                    EngineArg::Local => sweep_command(&sweep, &set, jobs, out, check, force, quiet, program)?,
                    EngineArg::Slurm => slurm_command(&sweep, &set, out, check, force, &slurm)?,
                }
            }
        }
        Command::Compare { dirs, table: true, .. } => outln!("{}", crate::compare::glance(&dirs)?.trim_end()),
        Command::Compare { seed: Some(seed), bootstrap_seed, .. }
            if bootstrap_seed != 1 && bootstrap_seed != seed =>
        {
            anyhow::bail!(
                "--seed {seed} and --bootstrap-seed {bootstrap_seed}: give one (--seed is the former name of --bootstrap-seed)"
            )
        }
        Command::Compare { dirs, metric, out, force, seed, bootstrap_seed, quiet, across: true, .. } => {
            let seed = former_bootstrap_seed(seed, bootstrap_seed);
            let metrics = if metric.is_empty() { vec!["successes".to_owned()] } else { metric };
            let out = out.unwrap_or_else(|| PathBuf::from("across"));
            refuse_replacing(&out, &[], &["across.md", "across.json", "across.svg", "across.png"], force)?;
            let (_, text, written) = crate::compare::across::run(&dirs, &metrics, seed, &out)?;
            if !quiet {
                outln!("{}", text.trim_end());
                for file in &written {
                    outln!("{}", file.display());
                }
            }
        }
        Command::Compare { dirs, out, force, quiet, metric, at, claims, table: false, .. }
            if !crate::compare::paired::session_dirs(&dirs).is_empty() =>
        {
            let given: Vec<&str> = [
                (!metric.is_empty()).then_some("--metric"),
                at.is_some().then_some("--at"),
                claims.is_some().then_some("--claims"),
            ]
            .into_iter()
            .flatten()
            .collect();
            anyhow::ensure!(
                given.is_empty(),
                "{} {} not apply to session folders: they are compared by their sessions' own measures, each participant's conditions paired (study.md says which); {} for sweep outputs and runs",
                given.join(", "),
                if given.len() == 1 { "does" } else { "do" },
                if given.len() == 1 { "it is" } else { "they are" }
            );
            let target = out.clone().unwrap_or_else(|| crate::compare::paired::default_out(&dirs));
            refuse_replacing(&target, &dirs, &["study.md", "study.json"], force)?;
            let (written, markdown) = crate::compare::paired::run(&dirs, out)?;
            if !quiet {
                outln!("{}", markdown.trim_end());
                for file in &written {
                    outln!("{}", file.display());
                }
            }
        }
        Command::Compare {
            dirs,
            metric,
            at,
            claims,
            out,
            force,
            seed,
            bootstrap_seed,
            quiet,
            table: false,
            across: false,
        } => {
            let seed = former_bootstrap_seed(seed, bootstrap_seed);
            let target = out.clone().unwrap_or_else(|| dirs[0].clone());
            refuse_replacing(&target, &dirs, &["compare.md", "compare.json", "claims.json"], force)?;
            let options = crate::compare::CompareOptions {
                dirs,
                metrics: metric,
                at,
                claims,
                out,
                seed,
                present_groups_only: false,
            };
            let report = crate::compare::run(&options)?;
            if !quiet {
                outln!("{}", report.markdown.trim_end());
                for file in &report.written {
                    outln!("{}", file.display());
                }
            }
        }
        Command::Signals { dirs, within, disagree, out, force, quiet } => {
            let target = out.clone().unwrap_or_else(|| dirs[0].clone());
            refuse_replacing(&target, &dirs, &["signals.json", "signals.svg", "signals.png"], force)?;
            if !(disagree.is_finite() && disagree >= 0.0) {
                anyhow::bail!("--disagree {disagree}: give a finite number ≥ 0");
            }
            if within == Some(0) {
                anyhow::bail!("--within 0: a violation soon needs at least 1 step");
            }
            let report =
                crate::signals::run(&crate::signals::SignalsOptions { dirs, within, disagree, out })?;
            if !quiet {
                outln!("{}", crate::signals::markdown(&report).trim_end());
                for file in &report.written {
                    outln!("{}", file.display());
                }
            }
        }
        #[cfg(feature = "plot")]
        Command::Plot { dirs, metric, out, force, quiet } => {
            let groups = crate::results::load_groups(&dirs)?;
            let metrics = if metric.is_empty() {
                crate::aggregate::DEFAULT_METRICS.map(String::from).to_vec()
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
            for file in crate::plot::draw(&groups, &metrics, &stem)? {
                if !quiet {
                    outln!("{}", file.display());
                }
            }
        }
    }
    Ok(())
}

fn sweep_command(
    sweep: &std::path::Path,
    set: &[String],
    jobs: Option<usize>,
    out: Option<PathBuf>,
    check: bool,
    force: bool,
    quiet: bool,
    program: &Program,
) -> anyhow::Result<()> {
    let plan = crate::sweep::plan_with(sweep, set)?;
    if check {
        outln!("ok: {} — {} cells in {} groups", sweep.display(), plan.cells.len(), plan.groups.len());
        for d in &plan.derived {
            outln!("derived after its cells run: {}", d.describe(&plan));
        }
        return Ok(());
    }
    let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    anyhow::ensure!(jobs >= 1, "--jobs must be at least 1");
    let options = crate::sweep::SweepOptions {
        out,
        jobs,
        program: program.path()?,
        progress: if quiet { Progress::Quiet } else { Progress::Auto },
        force,
    };
    let report = crate::sweep::run(&plan, &options)?;
    outln!(
        "{} cells run, {} skipped (already finished) → {}",
        report.ran,
        report.skipped,
        report.dir.display()
    );
    out!("{}", crate::aggregate::summary_markdown(&report.groups));
    for file in &report.plots {
        outln!("{}", file.display());
    }
    Ok(())
}

/// What `fleet sweep DIR` does with a sweep's output directory.
enum DirAction {
    Cells(Vec<String>),
    Status,
    Collect,
    Resubmit,
}

fn sweep_dir_command(
    dir: &std::path::Path,
    action: DirAction,
    jobs: Option<usize>,
    slurm: &crate::sweep::slurm::SlurmOptions,
    program: &Program,
) -> anyhow::Result<()> {
    match action {
        DirAction::Cells(mut cells) => {
            if cells.is_empty() {
                let index = ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"]
                    .iter()
                    .find_map(|name| std::env::var(name).ok());
                let Some(index) = index else {
                    anyhow::bail!(
                        "{} is a sweep's output directory: say what to do with it: --cell I, --status, --collect or --resubmit-failed",
                        dir.display()
                    );
                };
                cells.push(index);
            }
            let plan = crate::sweep::open(dir)?;
            let indices =
                cells.iter().map(|c| crate::sweep::cell_index(&plan, c)).collect::<Result<Vec<_>, _>>()?;
            let jobs = jobs
                .or_else(|| std::env::var("SLURM_CPUS_PER_TASK").ok().and_then(|n| n.parse().ok()))
                .unwrap_or(1);
            anyhow::ensure!(jobs >= 1, "--jobs must be at least 1");
            let options = crate::sweep::SweepOptions {
                out: Some(dir.to_owned()),
                jobs,
                program: program.path()?,
                progress: Progress::Auto,
                force: false,
            };
            let report = crate::sweep::run_cells_in(dir, &indices, &options)?;
            for id in &report.skipped {
                outln!("cells/{id}: finished before, nothing to do");
            }
            for id in &report.ran {
                outln!("cells/{id}: finished");
            }
        }
        DirAction::Status => {
            out!("{}", crate::sweep::slurm::status(dir)?.text());
        }
        DirAction::Collect => {
            let report = crate::sweep::collect(dir)?;
            let total = report.collected + report.missing.len();
            outln!("{} of {total} cells collected → {}", report.collected, dir.display());
            if !report.missing.is_empty() {
                outln!("not finished, left out: {}", report.missing.join(", "));
            }
            out!("{}", crate::aggregate::summary_markdown(&report.groups));
            for file in &report.plots {
                outln!("{}", file.display());
            }
        }
        DirAction::Resubmit => {
            let submitted = crate::sweep::slurm::resubmit_failed(dir, slurm)?;
            if submitted.is_empty() {
                outln!("{}: no failed cells to resubmit", dir.display());
            }
            print_submissions(&submitted);
        }
    }
    Ok(())
}

fn slurm_command(
    sweep: &std::path::Path,
    set: &[String],
    out: Option<PathBuf>,
    check: bool,
    force: bool,
    slurm: &crate::sweep::slurm::SlurmOptions,
) -> anyhow::Result<()> {
    let plan = crate::sweep::plan_with(sweep, set)?;
    let dir = out.unwrap_or_else(|| crate::sweep::default_dir(&plan));
    if check {
        outln!("ok: {} — {} cells in {} groups", sweep.display(), plan.cells.len(), plan.groups.len());
        let dependent = plan.cells.iter().filter(|c| plan.is_dependent(c.group)).count();
        let tasks = |n: usize| n.div_ceil(slurm.cells_per_task);
        let first = plan.cells.len() - dependent;
        outln!("array 1: {first} cells in {} tasks of at most {} cells", tasks(first), slurm.cells_per_task);
        if dependent > 0 {
            outln!(
                "array 2: {dependent} cells in {} tasks, after array 1 (--dependency=afterok), deriving first:",
                tasks(dependent)
            );
            for d in &plan.derived {
                outln!("  {}", d.describe(&plan));
            }
        }
        outln!("(cells already finished in {} are left out when submitted)", dir.display());
        let absolute = std::path::absolute(&dir)?;
        let finished = crate::sweep::finished(&plan, &dir);
        for array in crate::sweep::slurm::arrays(&plan, &absolute, &finished, slurm) {
            outln!(
                "\n{} (`{}`):",
                array.script.display(),
                crate::sweep::slurm::sbatch_line(&absolute, &array, slurm, "JOB")
            );
            out!("{}", array.text);
        }
        return Ok(());
    }
    let report = crate::sweep::slurm::submit(&plan, &dir, force, slurm)?;
    if !report.queued.is_empty() {
        outln!(
            "{} cells left to the tasks of earlier submissions that hold them (queued or running): {}",
            report.queued.len(),
            report.queued.join(", ")
        );
    }
    let submitted = report.submitted;
    if submitted.is_empty() && report.queued.is_empty() {
        outln!(
            "{}: all {} cells have finished, nothing to submit; `fleet sweep {} --collect` aggregates them",
            dir.display(),
            plan.cells.len(),
            dir.display()
        );
    }
    print_submissions(&submitted);
    Ok(())
}

fn print_submissions(submitted: &[crate::sweep::slurm::Submission]) {
    for s in submitted {
        let cells: usize = s.tasks.iter().map(Vec::len).sum();
        let after =
            if s.after.is_empty() { String::new() } else { format!(", after {}", s.after.join(", ")) };
        outln!(
            "submitted job {}: {cells} cells in {} array tasks{after} ({})",
            s.job,
            s.tasks.len(),
            s.script.display()
        );
    }
}

/// Whether the file at `path` holds a corrective shared-autonomy scene (`SandingScene(…)`) rather
/// than a fleet `Scene(…)`: its first item after comments and blank lines says so.
/// `--start-after SECONDS` as a duration: finite and not negative.
/// A session's folder and how it begins: `--resume DIR` (or `DIR.incomplete`) continues the
/// interrupted session there, otherwise a new one goes into `--out`.
fn session_begin(
    out: Option<PathBuf>,
    force: bool,
    resume: Option<PathBuf>,
) -> (Option<PathBuf>, crate::schedule::session::Begin) {
    match resume {
        Some(dir) => {
            let dir = match dir.to_str().and_then(|d| d.strip_suffix(".incomplete")) {
                Some(name) => PathBuf::from(name),
                None => dir,
            };
            (Some(dir), crate::schedule::session::Begin::Resume)
        }
        None => (out, crate::schedule::session::Begin::New { force }),
    }
}

fn seconds_to_wait(seconds: Option<f64>) -> anyhow::Result<Option<std::time::Duration>> {
    seconds
        .map(|s| {
            anyhow::ensure!(s.is_finite() && s >= 0.0, "--start-after {s}: a number of seconds, 0 or more");
            Ok(std::time::Duration::from_secs_f64(s))
        })
        .transpose()
}

/// `fleet schedule SCENE --serve`: the operator's page, the session, its summary.
#[cfg(feature = "serve")]
fn serve_session(
    resolved: &crate::schedule::ResolvedSandingScene,
    participant: usize,
    out: Option<PathBuf>,
    begin: crate::schedule::session::Begin,
    quiet: bool,
    bind: std::net::SocketAddr,
    start_after: Option<std::time::Duration>,
) -> anyhow::Result<()> {
    let options =
        crate::schedule::serve::OperatorOptions { bind, participant, out, begin, start_after, talk: !quiet };
    let (dir, output, clock) =
        crate::schedule::serve::serve(resolved, &options, |url| outln!("operator: {url}"))?;
    outln!("{}", crate::schedule::session::summary_line(resolved, &dir, &output));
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
    _: &crate::schedule::ResolvedSandingScene,
    _: usize,
    _: Option<PathBuf>,
    _: crate::schedule::session::Begin,
    _: bool,
    _: std::net::SocketAddr,
    _: Option<std::time::Duration>,
) -> anyhow::Result<()> {
    anyhow::bail!("--serve: this build of fleet has no `serve` feature (cargo build --features serve)")
}

fn is_sanding_scene(path: &std::path::Path) -> bool {
    let Ok(text) = std::fs::read_to_string(path) else { return false };
    text.lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with("//") && !l.starts_with("#!"))
        .is_some_and(|l| l.starts_with("SandingScene"))
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    use super::Cli;

    /// Every visible long flag of every subcommand, with its help's first line.
    fn flags() -> Vec<(String, String, String)> {
        let cli = Cli::command();
        let mut out = Vec::new();
        for command in cli.get_subcommands() {
            for arg in command.get_arguments().filter(|a| !a.is_hide_set()) {
                if let Some(long) = arg.get_long() {
                    let help = arg.get_help().map(|h| h.to_string()).unwrap_or_default();
                    out.push((command.get_name().to_owned(), long.to_owned(), help));
                }
            }
        }
        out
    }

    /// One flag, one meaning: `--seed` is the scene's seed wherever it appears (the bootstrap's
    /// and `--verify`'s choice have names of their own), no command has a flag beside its plural
    /// (`--cell` and `--cells`), every command can be made quiet, every command that writes a
    /// folder takes --force, and an address to listen on is --bind (or --listen).
    #[test]
    fn each_flag_means_one_thing_across_the_commands() {
        let flags = flags();
        for (command, long, help) in &flags {
            if long == "seed" {
                assert!(help.starts_with("Override the scene's seed"), "fleet {command} --seed: {help}");
            }
            if long == "steps" {
                assert!(
                    !help.contains("corrective") || command == "check",
                    "fleet {command} --steps: {help}"
                );
            }
            assert!(
                !flags.iter().any(|(c, l, _)| c == command && *l == format!("{long}s")),
                "fleet {command} has --{long} and --{long}s"
            );
        }
        for command in Cli::command().get_subcommands() {
            let has =
                |name: &str| command.get_arguments().any(|a| a.get_long() == Some(name) && !a.is_hide_set());
            assert!(has("quiet"), "fleet {} has no --quiet", command.get_name());
            // What writes a folder can be told to replace what is there.
            assert!(!has("out") || has("force"), "fleet {} has --out but no --force", command.get_name());
        }
        for (command, long, help) in &flags {
            // --out is a folder everywhere, never a file.
            if long == "out" {
                assert!(!help.to_lowercase().contains("file;"), "fleet {command} --out: {help}");
            }
            // An address a server listens on is --bind, also spelt --listen (as the scene's
            // `environment.listen`).
            if long == "bind" {
                let cli = Cli::command();
                let arg = cli
                    .find_subcommand(command)
                    .and_then(|c| c.get_arguments().find(|a| a.get_long() == Some("bind")))
                    .expect("the flag");
                let aliases = arg.get_visible_aliases().unwrap_or_default();
                assert!(aliases.contains(&"listen"), "fleet {command} --bind has no --listen");
                assert!(
                    help.starts_with("Address to listen on")
                        || help.starts_with("With --serve: the address to listen on"),
                    "fleet {command} --bind: {help}"
                );
            }
        }
    }
}
