//! The Slurm engine: a sweep's cells as job arrays on a cluster, through Slurm's own commands
//! (`sbatch`, `squeue`, `sacct` or `scontrol`, `scancel`), with no scheduling of our own.
//!
//! `fleet sweep SWEEP.ron --engine slurm` prepares the output directory as the local engine does
//! (manifest, every cell's scene), writes an sbatch script per array into `slurm/`, and submits:
//! the unfinished cells as one array, K cells per task (`--cells-per-task`), at most P tasks at
//! once (`--max-running`, Slurm's `%P`). Each task runs `fleet sweep DIR --cell I …`, which skips
//! a finished cell and resumes one stopped midway, so a task can be run again at any time. When
//! values are derived, the reference cells are a first array and the dependent cells a second
//! one submitted with `--dependency=afterok:<first>`; its tasks derive the values from the
//! reference cells' outputs before they run.
//!
//! Every submission is recorded in `slurm/submissions.json` (job id, script, dependency, the cells
//! of each task); [`status`] asks Slurm about those jobs (`squeue` while they are queued or
//! running; then `sacct` where the cluster keeps accounting, else `scontrol`), reads the exit code
//! each task's script writes into `slurm/exit/`, and the last lines of the task's output file
//! (`slurm/logs/<job>_<task>.out`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::files::{create_dir, write_if_changed};
use super::{Plan, SweepError, derive, dir, io, runner};

pub use super::plan::SlurmResources;

/// Options of a submission.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// Further `sbatch` options (`--slurm-arg`), after the sweep file's.
    pub args: Vec<String>,
    /// Cells per array task.
    pub cells_per_task: usize,
    /// At most this many tasks of an array at once (Slurm's `--array=…%P`).
    pub max_running: Option<usize>,
    /// The `fleet` binary the tasks run; it must be at this path on every node.
    pub program: PathBuf,
}

/// One submitted job array, as `slurm/submissions.json` records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Submission {
    /// Slurm's job id of the array.
    pub job: String,
    /// The sbatch script, relative to the sweep's directory.
    pub script: PathBuf,
    /// The jobs (or array tasks, `<job>_<task>`) it waits for with `afterok`.
    pub after: Vec<String>,
    /// The cells (indices in the manifest) of each array task, by task index.
    pub tasks: Vec<Vec<usize>>,
}

const SUBMISSIONS: &str = "slurm/submissions.json";

fn submissions(dir: &Path) -> Result<Vec<Submission>, SweepError> {
    let path = dir.join(SUBMISSIONS);
    match fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map_err(|e| SweepError::Output(format!("{}: not a list of submissions: {e}", path.display()))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(SweepError::Output(format!("{}: {e}", path.display()))),
    }
}

/// What [`submit`] did.
#[derive(Clone, Debug)]
pub struct SubmitReport {
    /// The arrays submitted, none when every cell has finished or is queued.
    pub submitted: Vec<Submission>,
    /// Cells left out because a task of an earlier submission still holds them.
    pub queued: Vec<String>,
}

/// Prepares the output directory of `plan` and submits its unfinished cells (see the module
/// doc), but for those an earlier submission's task still holds (queued or running), which it
/// leaves to it.
pub fn submit(
    plan: &Plan,
    out: &Path,
    force: bool,
    options: &SlurmOptions,
) -> Result<SubmitReport, SweepError> {
    // sbatch first: a machine without Slurm is told so before anything is written.
    slurm_command("sbatch", &["--version"])?;
    runner::prepare_dir(plan, out, force)?;
    let dir = absolute(out)?;
    let cells_dir = dir.join("cells");
    let mut plan = plan.clone();
    let (first, dependent): (Vec<usize>, Vec<usize>) =
        (0..plan.cells.len()).partition(|&i| !plan.is_dependent(plan.cells[i].group));
    let mut pending = runner::prepare_cells(&plan, &first, &cells_dir)?;
    if !dependent.is_empty() {
        if pending.iter().all(|&i| !plan.is_reference(plan.cells[i].group)) {
            // The reference cells have all finished: derive now, as the local engine does.
            derive::derive(&mut plan, &cells_dir)?;
            super::manifest::write_manifest(&plan, &dir)?;
            pending.extend(runner::prepare_cells(&plan, &dependent, &cells_dir)?);
        } else {
            pending.extend(dependent);
        }
    }
    let mut queued = Vec::new();
    let mut wait_for = Vec::new();
    if dir.join(SUBMISSIONS).is_file() {
        let status = status(&dir)?;
        for (i, state) in status.cells.iter().enumerate() {
            if let CellState::Pending { task, .. } | CellState::Running { task } = state {
                queued.push(i);
                if plan.is_reference(plan.cells[i].group) {
                    wait_for.push(task.clone());
                }
            }
        }
        pending.retain(|i| !queued.contains(i));
        wait_for.sort();
        wait_for.dedup();
    }
    let submitted = submit_cells(&plan, &dir, &pending, options, &wait_for)?;
    Ok(SubmitReport { submitted, queued: queued.into_iter().map(|i| plan.cells[i].id.clone()).collect() })
}

/// One array's script as `--prepare` writes it (or `--check` shows it), for submitting by hand.
#[derive(Clone, Debug)]
pub struct PreparedArray {
    /// The script, relative to the sweep's directory: `slurm/prepared-1.sh`, `…-2.sh`.
    pub script: PathBuf,
    /// Its text.
    pub text: String,
    /// Its cells, by index.
    pub cells: Vec<usize>,
    /// Whether it must wait for the first array (its cells derive values from that one's).
    pub after_first: bool,
}

/// The arrays that would run the unfinished cells of `plan` in `dir` (absolute): the cells that
/// derive nothing, then the dependent ones when their values are not known yet.
pub fn arrays(plan: &Plan, dir: &Path, finished: &[bool], options: &SlurmOptions) -> Vec<PreparedArray> {
    let pending: Vec<usize> =
        (0..plan.cells.len()).filter(|&i| !finished.get(i).copied().unwrap_or(false)).collect();
    let (first, dependent): (Vec<usize>, Vec<usize>) =
        pending.iter().partition(|&&i| !plan.is_dependent(plan.cells[i].group));
    let known = plan.derived.iter().all(|d| d.value.is_some());
    let mut arrays = Vec::new();
    for (cells, after_first) in [(first, false), (dependent, !known)] {
        if cells.is_empty() {
            continue;
        }
        let tasks: Vec<Vec<usize>> =
            cells.chunks(options.cells_per_task.max(1)).map(<[usize]>::to_vec).collect();
        let script = PathBuf::from(format!("slurm/prepared-{}.sh", arrays.len() + 1));
        let text = script_text(plan, dir, &tasks, options);
        arrays.push(PreparedArray { script, text, cells, after_first: after_first && !arrays.is_empty() });
    }
    arrays
}

/// The `sbatch` command line that submits `array` from `dir` (absolute), with the extra options;
/// `first_job` stands for the first array's job id where this one must wait for it.
pub fn sbatch_line(dir: &Path, array: &PreparedArray, options: &SlurmOptions, first_job: &str) -> String {
    let mut words = vec!["sbatch".to_owned()];
    if array.after_first {
        words.push(format!("--dependency=afterok:{first_job}"));
    }
    words.extend(options.args.iter().map(|a| quote_if_needed(a)));
    words.push(quote_if_needed(&dir.join(&array.script).display().to_string()));
    words.join(" ")
}

/// `text` as one shell word: as it is when it holds nothing a shell reads specially.
fn quote_if_needed(text: &str) -> String {
    let plain =
        !text.is_empty() && text.chars().all(|c| c.is_ascii_alphanumeric() || "-_=./:,%@+".contains(c));
    if plain { text.to_owned() } else { quote(text) }
}

/// Prepares the output directory of `plan` as [`submit`] does and writes the scripts it would
/// submit into `slurm/prepared-K.sh`, submitting nothing.
pub fn prepare(
    plan: &Plan,
    out: &Path,
    force: bool,
    options: &SlurmOptions,
) -> Result<Vec<PreparedArray>, SweepError> {
    runner::prepare(plan, out, force)?;
    let dir = absolute(out)?;
    let finished = dir::finished(plan, &dir);
    let arrays = arrays(plan, &dir, &finished, options);
    for folder in ["slurm/logs", "slurm/exit"] {
        create_dir(&dir.join(folder))?;
    }
    for array in &arrays {
        write_if_changed(&dir.join(&array.script), &array.text)?;
    }
    Ok(arrays)
}

/// Submits `cells` of the sweep in `dir`: the cells that derive nothing as one array, the
/// dependent ones as a second array after it (and after `wait_for`, tasks of earlier arrays that
/// still run reference cells) when their values are not known yet.
fn submit_cells(
    plan: &Plan,
    dir: &Path,
    cells: &[usize],
    options: &SlurmOptions,
    wait_for: &[String],
) -> Result<Vec<Submission>, SweepError> {
    let (first, dependent): (Vec<usize>, Vec<usize>) =
        cells.iter().partition(|&&i| !plan.is_dependent(plan.cells[i].group));
    let mut submitted = Vec::new();
    if !first.is_empty() {
        submitted.push(sbatch(plan, dir, &first, &[], options)?);
    }
    if !dependent.is_empty() {
        let known = plan.derived.iter().all(|d| d.value.is_some());
        let mut after: Vec<String> = Vec::new();
        if !known {
            after.extend(submitted.iter().map(|s| s.job.clone()));
            after.extend(wait_for.iter().cloned());
        }
        submitted.push(sbatch(plan, dir, &dependent, &after, options)?);
    }
    Ok(submitted)
}

/// Writes the script of one array over `cells` and submits it.
fn sbatch(
    plan: &Plan,
    dir: &Path,
    cells: &[usize],
    after: &[String],
    options: &SlurmOptions,
) -> Result<Submission, SweepError> {
    let mut record = submissions(dir)?;
    let tasks: Vec<Vec<usize>> = cells.chunks(options.cells_per_task.max(1)).map(<[usize]>::to_vec).collect();
    let script = PathBuf::from(format!("slurm/array-{}.sh", record.len() + 1));
    for folder in ["slurm/logs", "slurm/exit"] {
        create_dir(&dir.join(folder))?;
    }
    write_if_changed(&dir.join(&script), &script_text(plan, dir, &tasks, options))?;
    let mut args: Vec<String> = vec!["--parsable".into()];
    if !after.is_empty() {
        args.push(format!("--dependency=afterok:{}", after.join(":")));
    }
    args.extend(options.args.iter().cloned());
    args.push(dir.join(&script).display().to_string());
    let arg_refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let printed = slurm_command("sbatch", &arg_refs)?;
    // `--parsable` prints `<job id>` or `<job id>;<cluster>`.
    let job = printed.trim().split(';').next().unwrap_or_default().to_owned();
    if job.is_empty() || !job.chars().all(|c| c.is_ascii_digit()) {
        return Err(SweepError::Output(format!("sbatch printed no job id: {printed:?}")));
    }
    let submission = Submission { job, script, after: after.to_vec(), tasks };
    record.push(submission.clone());
    let text = serde_json::to_string_pretty(&record).expect("invariant: submissions serialize");
    write_if_changed(&dir.join(SUBMISSIONS), &format!("{text}\n"))?;
    Ok(submission)
}

/// Quotes `text` for bash (single quotes).
fn quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// The sbatch script of one array: its resources as `#SBATCH` lines, each task's cells, and the
/// command that runs them and records its exit code.
pub fn script_text(plan: &Plan, dir: &Path, tasks: &[Vec<usize>], options: &SlurmOptions) -> String {
    let cells: usize = tasks.iter().map(Vec::len).sum();
    let dir_text = dir.display().to_string();
    let mut s = String::new();
    let _ = writeln!(s, "#!/bin/bash");
    let _ = writeln!(
        s,
        "# Sweep `{}`: {cells} cells as {} array tasks, written by `fleet sweep --engine slurm`.",
        plan.name,
        tasks.len()
    );
    let _ = writeln!(s, "# Each task runs its cells with `fleet sweep DIR --cell I …`: a finished cell is");
    let _ = writeln!(s, "# left as it is, a cell stopped midway resumes from its saved state.");
    let slug: String = plan
        .name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '-' })
        .collect();
    let _ = writeln!(s, "#SBATCH --job-name=fleet-{slug}");
    let throttle = options.max_running.map_or_else(String::new, |p| format!("%{p}"));
    let _ = writeln!(s, "#SBATCH --array=0-{}{throttle}", tasks.len().saturating_sub(1));
    let _ = writeln!(s, "#SBATCH --output={dir_text}/slurm/logs/%A_%a.out");
    let _ = writeln!(s, "#SBATCH --chdir={dir_text}");
    let r = &plan.slurm;
    if let Some(cpus) = r.cpus {
        let _ = writeln!(s, "#SBATCH --cpus-per-task={cpus}");
    }
    if let Some(memory) = &r.memory {
        let _ = writeln!(s, "#SBATCH --mem={memory}");
    }
    if let Some(time) = &r.time {
        let _ = writeln!(s, "#SBATCH --time={time}");
    }
    for arg in &r.args {
        let _ = writeln!(s, "#SBATCH {arg}");
    }
    let _ = writeln!(s);
    let lists: Vec<String> = tasks
        .iter()
        .map(|t| format!("\"{}\"", t.iter().map(usize::to_string).collect::<Vec<_>>().join(" ")))
        .collect();
    let _ = writeln!(s, "tasks=({})", lists.join(" "));
    let _ = writeln!(s, "cells=()");
    let _ = writeln!(s, "for cell in ${{tasks[$SLURM_ARRAY_TASK_ID]}}; do cells+=(--cell \"$cell\"); done");
    let _ = writeln!(
        s,
        "# Slurm's SIGTERM (scancel, the time limit) ends the cells; the exit code is still recorded."
    );
    let _ = writeln!(s, "trap 'echo \"task ended by SIGTERM\" >&2' TERM");
    let _ = writeln!(
        s,
        "{} sweep {} \"${{cells[@]}}\"",
        quote(&options.program.display().to_string()),
        quote(&dir_text)
    );
    let _ = writeln!(s, "code=$?");
    let _ = writeln!(
        s,
        "echo \"$code\" > {}/\"${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}\"",
        quote(&format!("{dir_text}/slurm/exit"))
    );
    let _ = writeln!(s, "exit \"$code\"");
    s
}

/// Runs a Slurm command and returns what it printed, or an error with what it said.
fn slurm_command(program: &str, args: &[&str]) -> Result<String, SweepError> {
    let output = Command::new(program).args(args).output().map_err(|e| {
        SweepError::Output(match e.kind() {
            std::io::ErrorKind::NotFound => format!(
                "`{program}` is not on this machine's PATH: the Slurm engine runs where Slurm's commands are (a cluster's login node)"
            ),
            _ => format!("cannot run `{program}`: {e}"),
        })
    })?;
    if !output.status.success() {
        return Err(SweepError::Output(format!(
            "`{program} {}` failed ({}): {}",
            args.join(" "),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

fn absolute(path: &Path) -> Result<PathBuf, SweepError> {
    io(path, fs::canonicalize(path))
}

/// Where a cell stands.
#[derive(Clone, Debug, PartialEq)]
pub enum CellState {
    /// Finished: its outputs are complete.
    Done,
    /// Its task runs.
    Running {
        /// The array task, `<job>_<task>`.
        task: String,
    },
    /// Its task waits in the queue.
    Pending {
        /// The array task, `<job>_<task>`.
        task: String,
        /// Slurm's reason (e.g. `Dependency`, `Priority`, `DependencyNeverSatisfied`).
        reason: String,
    },
    /// Its task ended without finishing the cell.
    Failed {
        /// The array task, `<job>_<task>`.
        task: String,
        /// Slurm's state of the task (e.g. `CANCELLED`, `FAILED`, `TIMEOUT`), where it knows it.
        state: Option<String>,
        /// The exit code the task's script recorded, else Slurm's.
        exit_code: Option<String>,
        /// The task's output file.
        log: PathBuf,
        /// Its last lines.
        log_tail: Vec<String>,
    },
    /// In no submission (e.g. its outputs were removed after it finished).
    NotSubmitted,
}

impl CellState {
    fn word(&self) -> &'static str {
        match self {
            CellState::Done => "done",
            CellState::Running { .. } => "running",
            CellState::Pending { .. } => "pending",
            CellState::Failed { .. } => "failed",
            CellState::NotSubmitted => "not submitted",
        }
    }
}

/// A sweep's cells and where each stands.
#[derive(Clone, Debug)]
pub struct SweepStatus {
    /// The plan read back from the directory.
    pub plan: Plan,
    /// Each cell's state, in the manifest's order.
    pub cells: Vec<CellState>,
}

impl SweepStatus {
    /// How many cells are in a state named `word` (`done`, `running`, …).
    pub fn count(&self, word: &str) -> usize {
        self.cells.iter().filter(|c| c.word() == word).count()
    }

    /// The report `fleet sweep DIR --status` prints: the counts, then every cell not done.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let _ = write!(s, "{}: {} cells", self.plan.name, self.cells.len());
        let words = ["done", "running", "pending", "failed", "not submitted"];
        let counts: Vec<String> = words
            .iter()
            .map(|w| (w, self.count(w)))
            .filter(|&(w, n)| n > 0 || *w == "done")
            .map(|(w, n)| format!("{n} {w}"))
            .collect();
        let _ = writeln!(s, " — {}", counts.join(", "));
        for (cell, state) in self.plan.cells.iter().zip(&self.cells) {
            match state {
                CellState::Done => {}
                CellState::Running { task } => {
                    let _ = writeln!(s, "  running  cells/{}  (task {task})", cell.id);
                }
                CellState::Pending { task, reason } => {
                    let _ = writeln!(s, "  pending  cells/{}  (task {task}: {reason})", cell.id);
                }
                CellState::Failed { task, state, exit_code, log, log_tail } => {
                    let state = state.as_deref().unwrap_or("ended");
                    let code = exit_code.as_deref().map_or_else(String::new, |c| format!(", exit code {c}"));
                    let _ = writeln!(
                        s,
                        "  failed   cells/{}  (task {task}: {state}{code}; log {})",
                        cell.id,
                        log.display()
                    );
                    for line in log_tail {
                        let _ = writeln!(s, "           | {line}");
                    }
                }
                CellState::NotSubmitted => {
                    let _ = writeln!(s, "  not submitted  cells/{}", cell.id);
                }
            }
        }
        if self.count("failed") > 0 {
            let _ = writeln!(s, "resubmit the failed cells with `fleet sweep DIR --resubmit-failed`");
        }
        s
    }
}

/// Where each cell of the sweep in `dir` stands: done from its outputs; otherwise from Slurm,
/// for the task of the latest submission that holds it.
pub fn status(dir: &Path) -> Result<SweepStatus, SweepError> {
    let dir = absolute(dir)?;
    let plan = dir::open(&dir)?;
    let record = submissions(&dir)?;
    let finished = dir::finished(&plan, &dir);
    // The latest task of every cell.
    let mut task_of: Vec<Option<(String, usize)>> = vec![None; plan.cells.len()];
    for submission in &record {
        for (t, cells) in submission.tasks.iter().enumerate() {
            for &i in cells {
                if let Some(slot) = task_of.get_mut(i) {
                    *slot = Some((submission.job.clone(), t));
                }
            }
        }
    }
    let mut jobs: Vec<String> = task_of
        .iter()
        .zip(&finished)
        .filter(|(_, done)| !**done)
        .filter_map(|(t, _)| t.as_ref().map(|(job, _)| job.clone()))
        .collect();
    jobs.sort();
    jobs.dedup();
    let queued = if jobs.is_empty() { BTreeMap::new() } else { queue(&jobs) };
    let ended = if jobs.is_empty() { BTreeMap::new() } else { ended_states(&jobs) };
    let cells = task_of
        .iter()
        .zip(&finished)
        .map(|(task, &done)| {
            if done {
                return CellState::Done;
            }
            let Some((job, t)) = task else { return CellState::NotSubmitted };
            let task = format!("{job}_{t}");
            if let Some((state, reason)) = queued.get(&task) {
                return if state == "PENDING" || state == "REQUEUED" || state == "REQUEUE_HOLD" {
                    CellState::Pending { task, reason: reason.clone() }
                } else {
                    CellState::Running { task }
                };
            }
            let slurm = ended.get(&task);
            let recorded =
                fs::read_to_string(dir.join("slurm/exit").join(&task)).ok().map(|c| c.trim().to_owned());
            let log = dir.join("slurm/logs").join(format!("{task}.out"));
            let log_tail = fs::read_to_string(&log)
                .map(|text| {
                    let lines: Vec<String> =
                        text.lines().filter(|l| !l.trim().is_empty()).map(String::from).collect();
                    lines[lines.len().saturating_sub(5)..].to_vec()
                })
                .unwrap_or_default();
            CellState::Failed {
                task,
                state: slurm.map(|(state, _)| state.clone()),
                exit_code: recorded.or_else(|| slurm.map(|(_, code)| code.clone())),
                log,
                log_tail,
            }
        })
        .collect();
    Ok(SweepStatus { plan, cells })
}

/// The queued and running array tasks of `jobs`: `<job>_<task>` → (state, reason).
fn queue(jobs: &[String]) -> BTreeMap<String, (String, String)> {
    let mut found = BTreeMap::new();
    let mut read = |list: &str| -> bool {
        let Ok(text) = slurm_command("squeue", &["-h", "-r", "-j", list, "-o", "%i|%T|%r"]) else {
            return false;
        };
        for line in text.lines() {
            let mut parts = line.trim().splitn(3, '|');
            if let (Some(id), Some(state), Some(reason)) = (parts.next(), parts.next(), parts.next()) {
                found.insert(id.to_owned(), (state.to_owned(), reason.to_owned()));
            }
        }
        true
    };
    // squeue refuses the whole list when one job has left Slurm's memory; then one by one.
    if !read(&jobs.join(",")) {
        for job in jobs {
            read(job);
        }
    }
    found
}

/// The final states of the ended array tasks of `jobs`: `<job>_<task>` → (state, exit code),
/// from `sacct` where the cluster keeps accounting, else from `scontrol` (which knows a job for
/// Slurm's `MinJobAge` after it ended).
fn ended_states(jobs: &[String]) -> BTreeMap<String, (String, String)> {
    let mut found = BTreeMap::new();
    let list = jobs.join(",");
    if let Ok(text) = slurm_command("sacct", &["-n", "-P", "-X", "-j", &list, "-o", "JobID,State,ExitCode"]) {
        for line in text.lines() {
            let parts: Vec<&str> = line.trim().split('|').collect();
            if let [id, state, code] = parts[..] {
                // `CANCELLED by 0` → `CANCELLED`.
                let state = state.split_whitespace().next().unwrap_or(state);
                found.insert(id.to_owned(), (state.to_owned(), code.to_owned()));
            }
        }
        if !found.is_empty() {
            return found;
        }
    }
    for job in jobs {
        let Ok(text) = slurm_command("scontrol", &["show", "job", "-o", job]) else { continue };
        for line in text.lines() {
            let field = |key: &str| {
                line.split_whitespace().find_map(|w| w.strip_prefix(key).and_then(|v| v.strip_prefix('=')))
            };
            if let (Some(array), Some(task), Some(state)) =
                (field("ArrayJobId"), field("ArrayTaskId"), field("JobState"))
            {
                found.insert(
                    format!("{array}_{task}"),
                    (state.to_owned(), field("ExitCode").unwrap_or("").to_owned()),
                );
            }
        }
    }
    found
}

/// Submits the failed cells of the sweep in `dir` again, and the cells of tasks that can no
/// longer start because a task they wait for failed (those are cancelled first). The dependent
/// cells wait for the reference cells still queued or running.
pub fn resubmit_failed(dir: &Path, options: &SlurmOptions) -> Result<Vec<Submission>, SweepError> {
    let dir = absolute(dir)?;
    let status = status(&dir)?;
    let plan = &status.plan;
    let mut cells = Vec::new();
    let mut stuck = Vec::new();
    let mut wait_for = Vec::new();
    for (i, state) in status.cells.iter().enumerate() {
        match state {
            CellState::Failed { .. } => cells.push(i),
            CellState::Pending { task, reason } if reason.starts_with("DependencyNeverSatisfied") => {
                cells.push(i);
                stuck.push(task.clone());
            }
            CellState::Pending { task, .. } | CellState::Running { task }
                if plan.is_reference(plan.cells[i].group) =>
            {
                wait_for.push(task.clone());
            }
            _ => {}
        }
    }
    if cells.is_empty() {
        return Ok(Vec::new());
    }
    stuck.sort();
    stuck.dedup();
    if !stuck.is_empty() {
        let args: Vec<&str> = stuck.iter().map(String::as_str).collect();
        slurm_command("scancel", &args)?;
    }
    wait_for.sort();
    wait_for.dedup();
    submit_cells(plan, &dir, &cells, options, &wait_for)
}
