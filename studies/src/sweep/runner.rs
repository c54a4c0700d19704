//! Running a plan: the cells as child processes of the `fleet` binary, `jobs` at a time,
//! resuming from finished cells, then the aggregate, summary and plot.

use std::collections::VecDeque;
use std::fs;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Mutex, mpsc};

use super::derive;
use super::files::write_if_changed;
use super::manifest::write_manifest;
use super::plan::Cell;
use super::progress::{Event, SweepView};
use super::{Plan, SweepError, io};
use crate::aggregate::{self, GroupAggregate, RunSeries};
use fleet_driver::run::Progress;

/// Options of `fleet sweep` beyond the sweep file.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Output directory (default `runs/<sweep name>`).
    pub out: Option<PathBuf>,
    /// Cells run at once.
    pub jobs: usize,
    /// The `fleet` binary that runs each cell.
    pub program: PathBuf,
    /// Progress reporting: a multi-line view on a terminal, plain lines otherwise, or nothing.
    pub progress: Progress,
    /// Write into `out` even when it holds something other than this sweep's outputs.
    pub force: bool,
}

/// What a finished sweep reports.
#[derive(Clone, Debug)]
pub struct SweepReport {
    /// The output directory.
    pub dir: PathBuf,
    /// Cells already finished before this invocation, not run again.
    pub skipped: usize,
    /// Cells run by this invocation.
    pub ran: usize,
    /// The groups' aggregates.
    pub groups: Vec<GroupAggregate>,
    /// The files written by the plot.
    pub plots: Vec<PathBuf>,
}

/// The default output directory of a sweep: `runs/<name>`.
pub fn default_dir(plan: &Plan) -> PathBuf {
    PathBuf::from("runs").join(&plan.name)
}

/// Writes the manifest and the cells' scenes, runs the unfinished cells, then aggregates and
/// plots. A cell is finished when its directory has a `summary.json` and the same `scene.ron`
/// as the plan's (a changed sweep file reruns the cells it changed). When values are derived,
/// the cells they come from run first, and must all finish; then every other cell runs. The
/// values are computed from those cells' outputs, so a resumed sweep derives the same ones.
pub fn run(plan: &Plan, options: &SweepOptions) -> Result<SweepReport, SweepError> {
    let dir = options.out.clone().unwrap_or_else(|| default_dir(plan));
    prepare_dir(plan, &dir, options.force)?;
    let cells_dir = dir.join("cells");
    let mut plan = plan.clone();

    // The cells that others derive values from first; then, their results known, all the others
    // (the dependent cells beside the ones that need nothing derived).
    let (first, dependent): (Vec<usize>, Vec<usize>) = if plan.derived.is_empty() {
        ((0..plan.cells.len()).collect(), Vec::new())
    } else {
        (0..plan.cells.len()).partition(|&i| !plan.is_dependent(plan.cells[i].group))
    };
    let pending = prepare_cells(&plan, &first, &cells_dir)?;
    let mut skipped = first.len() - pending.len();
    let failed = run_cells(&plan, &pending, &cells_dir, options, skipped);
    let mut ran = pending.len();
    if !failed.is_empty() {
        return Err(SweepError::Cells { ran, failed });
    }
    if !dependent.is_empty() {
        derive::derive(&mut plan, &cells_dir)?;
        write_manifest(&plan, &dir)?;
        let pending = prepare_cells(&plan, &dependent, &cells_dir)?;
        let done = skipped + ran + dependent.len() - pending.len();
        let failed = run_cells(&plan, &pending, &cells_dir, options, done);
        skipped += dependent.len() - pending.len();
        ran += pending.len();
        if !failed.is_empty() {
            return Err(SweepError::Cells { ran, failed });
        }
    }

    let (groups, plots) = write_aggregate(&plan, &dir)?;
    Ok(SweepReport { dir, skipped, ran, groups, plots })
}

/// Makes `dir` the output directory of `plan` before any cell runs: refuses another's (unless
/// `force`), writes `manifest.json` and every cell's scene as planned (`scenes/<id>.ron`, before
/// derived values), so that the directory alone says how to run, derive and collect every cell
/// ([`super::open`]).
pub(super) fn prepare_dir(plan: &Plan, dir: &Path, force: bool) -> Result<(), SweepError> {
    check_sweep_dir(plan, dir, force)?;
    let cells_dir = dir.join("cells");
    io(&cells_dir, fs::create_dir_all(&cells_dir))?;
    write_manifest(plan, dir)?;
    let planned = dir.join(super::files::PLANNED);
    io(&planned, fs::create_dir_all(&planned))?;
    for cell in &plan.cells {
        debug_assert!(
            plan.derived.iter().all(|d| d.value.is_none()),
            "planned scenes come before derivation"
        );
        write_if_changed(&planned.join(format!("{}.ron", cell.id)), &cell.scene.to_ron())?;
    }
    Ok(())
}

/// Writes the output directory of `plan` and runs nothing: the manifest, every cell's scene as
/// planned, and the scenes of the cells that derive nothing in their own folders; then any
/// engine runs `fleet sweep DIR --cell I`.
pub fn prepare(plan: &Plan, dir: &Path, force: bool) -> Result<(), SweepError> {
    prepare_dir(plan, dir, force)?;
    let independent: Vec<usize> =
        (0..plan.cells.len()).filter(|&i| !plan.is_dependent(plan.cells[i].group)).collect();
    prepare_cells(plan, &independent, &dir.join("cells"))?;
    Ok(())
}

/// Writes `aggregate.csv`, `summary.md` and the plots of `plan`'s cells, all finished, into `dir`.
pub(super) fn write_aggregate(
    plan: &Plan,
    dir: &Path,
) -> Result<(Vec<GroupAggregate>, Vec<PathBuf>), SweepError> {
    let groups = aggregate_plan(plan, &dir.join("cells"))?;
    write_if_changed(&dir.join("aggregate.csv"), &aggregate::aggregate_csv(&groups))?;
    write_if_changed(&dir.join("summary.md"), &summary_text(plan, &groups))?;
    // The plots, where this build draws them (the `plot` feature).
    #[cfg(feature = "plot")]
    let mut plots = {
        let metrics = crate::aggregate::DEFAULT_METRICS.map(String::from);
        crate::plot::draw(&groups, &metrics, &dir.join("plot"))
            .map_err(|e| SweepError::Output(e.to_string()))?
    };
    #[cfg(not(feature = "plot"))]
    let mut plots = Vec::new();
    // A directory whose claims were read by `fleet compare DIR --claims SWEEP.ron` while its
    // manifest holds none (one written before manifests kept them) keeps those readings: a
    // comparison without claims would drop them.
    if plan.claims.is_empty() && dir.join("claims.json").is_file() {
        eprintln!(
            "note: {}: compare.md, compare.json and claims.json are kept as they are: its manifest names no claims, its claims.json does (`fleet compare {} --claims SWEEP.ron` writes them again)",
            dir.display(),
            dir.display()
        );
        return Ok((groups, plots));
    }
    // The groups' intervals and the sweep's claims (`fleet compare DIR` writes the same).
    let options = crate::compare::CompareOptions {
        dirs: vec![dir.to_owned()],
        seed: 1,
        present_groups_only: true,
        ..Default::default()
    };
    let report = crate::compare::run(&options)
        .map_err(|e| SweepError::Output(format!("comparing the groups: {e:#}")))?;
    plots.extend(report.written);
    Ok((groups, plots))
}

/// Refuses an output directory that holds something other than this sweep's outputs (another
/// sweep's, a run's, anything) unless `force`; the sweep's own directory resumes.
pub(super) fn check_sweep_dir(plan: &Plan, dir: &Path, force: bool) -> Result<(), SweepError> {
    let manifest = dir.join("manifest.json");
    let Ok(text) = fs::read_to_string(&manifest) else {
        return Ok(fleet_driver::run::check_out_dir(dir, force)?);
    };
    let name = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("sweep").and_then(|n| n.as_str()).map(str::to_owned));
    match name {
        Some(name) if name == plan.name => Ok(()),
        _ if force => Ok(()),
        Some(name) => Err(SweepError::Io(fleet_driver::run::RunError::Exists {
            path: dir.to_owned(),
            what: format!("the output of another sweep (`{name}`)"),
        })),
        None => Err(SweepError::Io(fleet_driver::run::RunError::Exists {
            path: dir.to_owned(),
            what: "a manifest.json that is not a sweep's".to_owned(),
        })),
    }
}

/// Whether `cell` has finished in `cells_dir`: its directory has a `summary.json` and the same
/// `scene.ron` as the plan's (also when an older version of `fleet` wrote it without a field
/// added since, with its default value).
pub(super) fn is_finished(cell: &Cell, cells_dir: &Path) -> bool {
    let cell_dir = cells_dir.join(&cell.id);
    cell_dir.join("summary.json").is_file() && has_scene(cell, &cell_dir)
}

fn has_scene(cell: &Cell, cell_dir: &Path) -> bool {
    let scene_path = cell_dir.join("scene.ron");
    fs::read_to_string(&scene_path).is_ok_and(|old| {
        old == cell.scene.to_ron()
            || fleet_driver::scene::parse(&scene_path, &old).is_ok_and(|s| s == cell.scene.scene)
    })
}

/// Writes the scenes of the cells `indices` and returns those left to run (see [`is_finished`]).
pub(super) fn prepare_cells(
    plan: &Plan,
    indices: &[usize],
    cells_dir: &Path,
) -> Result<Vec<usize>, SweepError> {
    let mut pending = Vec::new();
    for &i in indices {
        let cell = &plan.cells[i];
        let cell_dir = cells_dir.join(&cell.id);
        let scene = cell.scene.to_ron();
        let scene_path = cell_dir.join("scene.ron");
        let same_scene = has_scene(cell, &cell_dir);
        if cell_dir.join("summary.json").is_file() && same_scene {
            write_if_changed(&scene_path, &scene)?;
            continue;
        }
        if !same_scene && cell_dir.exists() {
            // An older cell of another scene: its outputs do not belong to this sweep any more.
            io(&cell_dir, fs::remove_dir_all(&cell_dir))?;
        }
        io(&cell_dir, fs::create_dir_all(&cell_dir))?;
        write_if_changed(&scene_path, &scene)?;
        pending.push(i);
    }
    Ok(pending)
}

/// The markdown summary of a sweep: a heading and the final-metrics table.
fn summary_text(plan: &Plan, groups: &[GroupAggregate]) -> String {
    format!(
        "# {}\n\nFinal metrics per group, mean ± sample standard deviation over seeds.\n\n{}",
        plan.name,
        aggregate::summary_markdown(groups)
    )
}

/// Reads every cell's `metrics.csv` and aggregates the groups, in the plan's order.
pub fn aggregate_plan(plan: &Plan, cells_dir: &Path) -> Result<Vec<GroupAggregate>, SweepError> {
    let mut runs: Vec<Vec<RunSeries>> = vec![Vec::new(); plan.groups.len()];
    for cell in &plan.cells {
        let path = cells_dir.join(&cell.id).join("metrics.csv");
        let text = io(&path, fs::read_to_string(&path))?;
        let series =
            RunSeries::parse(&text).map_err(|m| SweepError::Output(format!("{}: {m}", path.display())))?;
        runs[cell.group].push(series);
    }
    let mut behavior_cloning = vec![false; plan.groups.len()];
    for cell in &plan.cells {
        behavior_cloning[cell.group] |=
            fleet_driver::scene::is_behavior_cloning(&cell.scene.scene.allocation);
    }
    Ok(plan
        .groups
        .iter()
        .zip(&runs)
        .zip(behavior_cloning)
        .map(|((label, runs), bc)| {
            let group = aggregate::aggregate(label, runs);
            // The paper reports no ROHE for Behavior Cloning (its humans only reset robots).
            if bc { group.without("rohe") } else { group }
        })
        .collect())
}

/// The folder of a sweep's shared pretrainings, beside `cells/`.
pub const PRETRAINED_DIR: &str = "pretrained";

/// Runs the cells `pending` with up to `options.jobs` children at once; returns the failures.
pub(super) fn run_cells(
    plan: &Plan,
    pending: &[usize],
    cells_dir: &Path,
    options: &SweepOptions,
    skipped: usize,
) -> Vec<(String, String)> {
    let mut view = SweepView::new(plan, pending, options.progress, skipped);
    if pending.is_empty() {
        return Vec::new();
    }
    let queue = Mutex::new(pending.iter().copied().collect::<VecDeque<_>>());
    let (tx, rx) = mpsc::channel();
    let mut failed = Vec::new();
    std::thread::scope(|scope| {
        for _ in 0..options.jobs.clamp(1, pending.len()) {
            let tx = tx.clone();
            let queue = &queue;
            scope.spawn(move || {
                loop {
                    let next = queue.lock().map(|mut q| q.pop_front()).unwrap_or(None);
                    let Some(cell) = next else { break };
                    let resumed = resumable(&plan.cells[cell], cells_dir);
                    let _ = tx.send(Event::Started { cell, resumed });
                    let result = run_cell(
                        &options.program,
                        &plan.cells[cell],
                        plan.signals,
                        cells_dir,
                        |done, row| {
                            let _ = tx.send(Event::Progress { cell, done, row });
                        },
                    );
                    let _ = tx.send(Event::Finished { cell, result });
                }
            });
        }
        drop(tx);
        for event in rx {
            if let Event::Finished { cell, result: Err(message) } = &event {
                failed.push((plan.cells[*cell].id.clone(), message.clone()));
            }
            view.handle(&event);
        }
    });
    view.finish();
    failed.sort();
    failed
}

/// Whether `cell` stopped midway (a crash, Ctrl-C, a cancelled cluster task) with a saved state
/// of its scene, from which it continues; otherwise it runs from the start.
fn resumable(cell: &Cell, cells_dir: &Path) -> bool {
    let work = fleet_driver::run::incomplete_dir(&cells_dir.join(&cell.id));
    work.join(fleet_driver::run::state_file::STATE_FILE).is_file()
        && fs::read_to_string(work.join("scene.ron")).is_ok_and(|text| text == cell.scene.to_ron())
}

/// Runs one cell as `fleet run cells/<id>/scene.ron --out cells/<id>` (or `--resume cells/<id>`
/// when it stopped midway), single-threaded, sharing pretrainings with the sweep's other cells
/// through `pretrained/` beside `cells/`.
fn run_cell(
    program: &Path,
    cell: &Cell,
    signals: bool,
    cells_dir: &Path,
    mut progress: impl FnMut(u64, String),
) -> Result<(), String> {
    let dir = cells_dir.join(&cell.id);
    let resumable = resumable(cell, cells_dir);
    let mut command = Command::new(program);
    command.arg("run").arg(dir.join("scene.ron"));
    match resumable {
        true => command.arg("--resume").arg(&dir),
        false => command.arg("--out").arg(&dir).arg("--force"),
    };
    // A resumed run keeps what it was started with.
    if signals && !resumable {
        command.arg("--signals");
    }
    if let Some(sweep_dir) = cells_dir.parent() {
        command.arg("--pretrained").arg(sweep_dir.join(PRETRAINED_DIR));
    }
    let mut child = command
        .arg("--progress-lines")
        .env("RAYON_NUM_THREADS", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", program.display()))?;
    let mut tail: VecDeque<String> = VecDeque::new();
    if let Some(stderr) = child.stderr.take() {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            let mut words = line.splitn(4, ' ');
            if let (Some("progress"), Some(done), Some(_), Some(row)) =
                (words.next(), words.next(), words.next(), words.next())
                && let Ok(done) = done.parse()
            {
                progress(done, row.to_owned());
                continue;
            }
            if tail.len() == 10 {
                tail.pop_front();
            }
            tail.push_back(line);
        }
    }
    let status = child.wait().map_err(|e| format!("waiting for the run: {e}"))?;
    if !status.success() {
        let said: Vec<String> = tail.into_iter().collect();
        return Err(format!("the run exited with {status}: {}", said.join(" / ")));
    }
    if !dir.join("summary.json").is_file() {
        return Err("the run exited without writing summary.json".into());
    }
    Ok(())
}
