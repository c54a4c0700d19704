//! The `fleet` command line as a library: [`main`] is the stock `fleet`, and [`main_with`] the same
//! command line with a program's own environments, agents and priority functions (see
//! `examples/custom_environment.rs`). A sweep started from such a program runs its cells with
//! that program.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use fleet_framework::Registry;

use fleet_driver::run::{Progress, RunOptions};

/// `print!` that ends the program quietly when stdout is a closed pipe (`fleet … | head -1`), as
/// command-line tools do, instead of panicking.
macro_rules! out {
    ($($arg:tt)*) => { write_stdout(format_args!($($arg)*)) };
}

/// `println!`, the same way.
macro_rules! outln {
    ($($arg:tt)*) => { write_stdout(format_args!("{}\n", format_args!($($arg)*))) };
}

// One module a subcommand, each with its arguments and what it does.
mod check;
mod compare;
mod eval;
#[cfg(feature = "plot")]
mod plot;
#[cfg(feature = "remote")]
mod robots;
mod run;
mod schedule;
#[cfg(feature = "serve")]
mod serve;
mod signals;
mod sweep;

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
    Run(run::RunArgs),
    /// Run a scene with some of its humans as seats for people in browsers (the scene's
    /// `people`); prints each seat's URL and the dashboard's, then writes the outputs of `run`
    /// and seats.json.
    #[cfg(feature = "serve")]
    Serve(serve::ServeArgs),
    /// Roll out one policy alone (no humans) and print success rate and mean return.
    Eval(eval::EvalArgs),
    /// Host simulated robots of a Remote scene's task: each joins the fleet with its key (from
    /// the scene's keys file) and answers its commands until the run is over.
    #[cfg(feature = "remote")]
    Robots(robots::RobotsArgs),
    /// Run the corrective shared-autonomy study of a sanding scene and write its outputs.
    Schedule(schedule::ScheduleArgs),
    /// Validate a scene (with overrides): exit 0, or print what is wrong.
    Check(check::CheckArgs),
    /// Run a sweep's cells (presets × axes × seeds) in parallel, resumably; aggregate and plot.
    /// With `--engine slurm`, submit them to a Slurm cluster as job arrays; with a sweep's
    /// output directory, run one of its cells, or report on, collect or resubmit its cells.
    Sweep(sweep::SweepArgs),
    /// Compare groups at one step: mean, interquartile mean with a 95% bootstrap interval, and
    /// for every pair the difference and the probability of improvement; read the sweep's claims.
    Compare(compare::CompareArgs),
    /// How well each priority signal predicts what it stands for, from runs made with
    /// `--signals`: risk against a violation soon, goal risk against the episode failing,
    /// uncertainty against the supervisor disagreeing (AUC, Brier score, reliability, by episode
    /// step); writes signals.json, signals.svg and signals.png.
    Signals(signals::SignalsArgs),
    /// Plot metrics over time (mean ± 1 std per group) of sweep outputs or run directories.
    #[cfg(feature = "plot")]
    Plot(plot::PlotArgs),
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

/// The stock `fleet`: the built-in environments, agents and priority functions.
pub fn main() -> ExitCode {
    main_with(fleet_driver::registry::builtin())
}

/// `fleet` with `registry`'s environments, agents and priority functions (start from
/// [`fleet_driver::registry::builtin`] and add yours). Every subcommand works as in the stock `fleet`,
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
        Command::Run(args) => run::run(args),
        #[cfg(feature = "serve")]
        Command::Serve(args) => serve::run(args),
        Command::Eval(args) => eval::run(args),
        #[cfg(feature = "remote")]
        Command::Robots(args) => robots::run(args),
        Command::Schedule(args) => schedule::run(args),
        Command::Check(args) => check::run(args),
        Command::Sweep(args) => sweep::run(args, program),
        Command::Compare(args) => compare::run(args),
        Command::Signals(args) => signals::run(args),
        #[cfg(feature = "plot")]
        Command::Plot(args) => plot::run(args),
    }
}

/// `--start-after SECONDS` as a duration: finite and not negative.
fn seconds_to_wait(seconds: Option<f64>) -> anyhow::Result<Option<std::time::Duration>> {
    seconds
        .map(|s| {
            anyhow::ensure!(s.is_finite() && s >= 0.0, "--start-after {s}: a number of seconds, 0 or more");
            Ok(std::time::Duration::from_secs_f64(s))
        })
        .transpose()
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
