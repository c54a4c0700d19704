//! `fleet sweep`: a sweep's cells run here or as Slurm job arrays; a sweep's output directory
//! run cell by cell, reported on, collected, resubmitted or verified.

use std::path::PathBuf;

use super::*;

#[derive(clap::Args)]
pub(super) struct SweepArgs {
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
}

pub(super) fn run(args: SweepArgs, program: &super::Program) -> anyhow::Result<()> {
    let SweepArgs {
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
    } = args;
    set.extend(steps.map(|t| format!("fleet.steps={t}")));
    let slurm = fleet_studies::sweep::slurm::SlurmOptions {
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
        let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        if cells.is_some() {
            eprintln!("note: --cells is now --pick (the old name works for one release more)");
        }
        if seed.is_some() {
            eprintln!("note: --seed is now --pick-seed here (the old name works for one release more)");
        }
        let options = fleet_studies::sweep::VerifyOptions {
            named: cell,
            cells: pick.or(cells),
            seed: pick_seed.or(seed).unwrap_or(1),
            program: program.path()?,
            jobs,
        };
        let report = fleet_studies::sweep::verify(&sweep, &options)?;
        let checks = &report.cells;
        let differing = checks.iter().filter(|c| c.difference.is_some()).count();
        for check in checks {
            let notes =
                if check.notes.is_empty() { String::new() } else { format!(" ({})", check.notes.join("; ")) };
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
                (cells, 0) => format!("{cells} of {} cells re-run differ from their outputs", checks.len()),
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
                let plan = fleet_studies::sweep::plan_with(&sweep, &set)?;
                let dir = out.unwrap_or_else(|| fleet_studies::sweep::default_dir(&plan));
                let arrays = fleet_studies::sweep::slurm::prepare(&plan, &dir, force, &slurm)?;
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
                    let line = fleet_studies::sweep::slurm::sbatch_line(&absolute, array, &slurm, "JOB");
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
                let plan = fleet_studies::sweep::plan_with(&sweep, &set)?;
                let dir = out.unwrap_or_else(|| fleet_studies::sweep::default_dir(&plan));
                fleet_studies::sweep::prepare(&plan, &dir, force)?;
                let done = fleet_studies::sweep::finished(&plan, &dir).iter().filter(|&&f| f).count();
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
            EngineArg::Local => {
                sweep_command(SweepFile { path: &sweep, set: &set, out, check, force }, jobs, quiet, program)?
            }
            EngineArg::Slurm => {
                slurm_command(SweepFile { path: &sweep, set: &set, out, check, force }, &slurm)?
            }
        }
    }
    Ok(())
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum EngineArg {
    /// Child processes on this machine.
    Local,
    /// Slurm job arrays.
    Slurm,
}

/// A sweep file as the command line gives it: its path, the overrides of every cell, where its
/// outputs go, and whether to check it only or to write over what is in the way.
struct SweepFile<'a> {
    path: &'a std::path::Path,
    set: &'a [String],
    out: Option<PathBuf>,
    check: bool,
    force: bool,
}

fn sweep_command(
    file: SweepFile<'_>,
    jobs: Option<usize>,
    quiet: bool,
    program: &Program,
) -> anyhow::Result<()> {
    let SweepFile { path: sweep, set, out, check, force } = file;
    let plan = fleet_studies::sweep::plan_with(sweep, set)?;
    if check {
        outln!("ok: {} — {} cells in {} groups", sweep.display(), plan.cells.len(), plan.groups.len());
        for d in &plan.derived {
            outln!("derived after its cells run: {}", d.describe(&plan));
        }
        return Ok(());
    }
    let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    anyhow::ensure!(jobs >= 1, "--jobs must be at least 1");
    let options = fleet_studies::sweep::SweepOptions {
        out,
        jobs,
        program: program.path()?,
        progress: if quiet { Progress::Quiet } else { Progress::Auto },
        force,
    };
    let report = fleet_studies::sweep::run(&plan, &options)?;
    outln!(
        "{} cells run, {} skipped (already finished) → {}",
        report.ran,
        report.skipped,
        report.dir.display()
    );
    out!("{}", fleet_studies::aggregate::summary_markdown(&report.groups));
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
    slurm: &fleet_studies::sweep::slurm::SlurmOptions,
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
            let plan = fleet_studies::sweep::open(dir)?;
            let indices = cells
                .iter()
                .map(|c| fleet_studies::sweep::cell_index(&plan, c))
                .collect::<Result<Vec<_>, _>>()?;
            let jobs = jobs
                .or_else(|| std::env::var("SLURM_CPUS_PER_TASK").ok().and_then(|n| n.parse().ok()))
                .unwrap_or(1);
            anyhow::ensure!(jobs >= 1, "--jobs must be at least 1");
            let options = fleet_studies::sweep::SweepOptions {
                out: Some(dir.to_owned()),
                jobs,
                program: program.path()?,
                progress: Progress::Auto,
                force: false,
            };
            let report = fleet_studies::sweep::run_cells_in(dir, &indices, &options)?;
            for id in &report.skipped {
                outln!("cells/{id}: finished before, nothing to do");
            }
            for id in &report.ran {
                outln!("cells/{id}: finished");
            }
        }
        DirAction::Status => {
            out!("{}", fleet_studies::sweep::slurm::status(dir)?.text());
        }
        DirAction::Collect => {
            let report = fleet_studies::sweep::collect(dir)?;
            let total = report.collected + report.missing.len();
            outln!("{} of {total} cells collected → {}", report.collected, dir.display());
            if !report.missing.is_empty() {
                outln!("not finished, left out: {}", report.missing.join(", "));
            }
            out!("{}", fleet_studies::aggregate::summary_markdown(&report.groups));
            for file in &report.plots {
                outln!("{}", file.display());
            }
        }
        DirAction::Resubmit => {
            let submitted = fleet_studies::sweep::slurm::resubmit_failed(dir, slurm)?;
            if submitted.is_empty() {
                outln!("{}: no failed cells to resubmit", dir.display());
            }
            print_submissions(&submitted);
        }
    }
    Ok(())
}

fn slurm_command(
    file: SweepFile<'_>,
    slurm: &fleet_studies::sweep::slurm::SlurmOptions,
) -> anyhow::Result<()> {
    let SweepFile { path: sweep, set, out, check, force } = file;
    let plan = fleet_studies::sweep::plan_with(sweep, set)?;
    let dir = out.unwrap_or_else(|| fleet_studies::sweep::default_dir(&plan));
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
        let finished = fleet_studies::sweep::finished(&plan, &dir);
        for array in fleet_studies::sweep::slurm::arrays(&plan, &absolute, &finished, slurm) {
            outln!(
                "\n{} (`{}`):",
                array.script.display(),
                fleet_studies::sweep::slurm::sbatch_line(&absolute, &array, slurm, "JOB")
            );
            out!("{}", array.text);
        }
        return Ok(());
    }
    let report = fleet_studies::sweep::slurm::submit(&plan, &dir, force, slurm)?;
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

fn print_submissions(submitted: &[fleet_studies::sweep::slurm::Submission]) {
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
