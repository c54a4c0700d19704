//! `fleet sweep`: many runs of one base scene (allocation presets × `--set` axes × seeds), run in
//! parallel, resumable, then aggregated and plotted.
//!
//! A sweep file names a base scene and its axes:
//!
//! ```ron
//! Sweep(
//!     scene: "../navigation.ron",          // relative to the sweep file
//!     seeds: [1, 2, 3],
//!     set: ["fleet.steps=2000"],            // applied to every cell
//!     presets: [                            // one group each; `allocation` sets the field
//!         (name: "C.U.R.", allocation: Cur((order: "CUR", warmup: 500))),
//!         (name: "BC", allocation: BehaviorCloning, set: ["agent.online_updates=false"]),
//!     ],
//!     axes: [(path: "fleet.humans", label: "M", values: [1, 5, 10])],
//! )
//! ```
//!
//! Its cells are the cartesian product presets × axis values × seeds; a *group* is a cell without
//! its seed. [`plan`] resolves every cell's scene before anything is written, so a bad value fails
//! the whole sweep up front with the sweep file's position of the preset or axis that set it.
//! [`run`] then writes `manifest.json` and every cell's resolved `cells/<id>/scene.ron` first (so
//! any engine can run cell *i* alone with `fleet run cells/<id>/scene.ron --out cells/<id>`),
//! runs the unfinished cells, and writes `aggregate.csv`, `summary.md` and `plot.svg`/`plot.png`.
//!
//! A preset can derive a field of its scenes from another preset's results (`derive`, the
//! paper's budget matching: [`derive`]); such cells run after the cells they depend on.
//!
//! Each cell runs as a child process of the `fleet` binary, exactly the command the manifest
//! names: a crash or abort in one cell (a panic in a plugin, an allocation failure) ends that
//! cell only, the others go on and a rerun resumes; each child gets `RAYON_NUM_THREADS=1` so `J`
//! cells use `J` cores; and there is no shared global state (rayon pool, allocator, plugin
//! registries) between cells. A child reports its live metrics on stderr
//! ([`crate::run::Progress::Lines`]).

use std::collections::{BTreeSet, VecDeque};
use std::fmt;
use std::fs;
use std::io::{BufRead, BufReader, IsTerminal};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Mutex, mpsc};
use std::time::Duration;

use fleet_framework::scene::{self as scene_files, SceneError};
use serde::{Deserialize, Serialize};

mod derive;

pub use derive::{Derive, DerivedValue};

use crate::aggregate::{self, GroupAggregate, RunSeries};
use crate::run::{Progress, RunError};
use crate::scene::{AllocationConfig, ResolvedScene};

/// A sweep file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename = "Sweep")]
pub struct SweepFile {
    /// The sweep's name, for the default output directory `runs/<name>`; the file's stem if left
    /// out.
    #[serde(default)]
    pub name: Option<String>,
    /// The base scene, relative to the sweep file.
    pub scene: PathBuf,
    /// The seeds every group runs with.
    pub seeds: Vec<u64>,
    /// `PATH=VALUE` overrides of every cell, applied first.
    #[serde(default)]
    pub set: Vec<String>,
    /// Allocation presets; none runs the base scene's own allocation.
    #[serde(default)]
    pub presets: Vec<Preset>,
    /// Further axes: a `--set` path and its values.
    #[serde(default)]
    pub axes: Vec<Axis>,
}

/// One allocation preset: a named priority function, and the overrides that go with it (e.g.
/// Behavior Cloning's `agent.online_updates=false`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preset {
    /// The group's name in tables and legends.
    pub name: String,
    /// The scene's `allocation`; the base scene's if left out.
    #[serde(default)]
    pub allocation: Option<AllocationConfig>,
    /// `PATH=VALUE` overrides of this preset, applied after `allocation`.
    #[serde(default)]
    pub set: Vec<String>,
    /// Fields derived from another preset's results, set after its cells have run.
    #[serde(default)]
    pub derive: Vec<Derive>,
}

/// One axis: every value of a scene field by its dotted `--set` path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// The dotted path, as `--set` takes it (e.g. `fleet.humans`).
    pub path: String,
    /// The name in group labels (e.g. `M`); the path if left out.
    #[serde(default)]
    pub label: Option<String>,
    /// The values: RON numbers, booleans, strings or lists (a variant value is a preset, or a
    /// string for a unit variant).
    pub values: Vec<ron::Value>,
}

/// One run of a sweep.
#[derive(Clone, Debug)]
pub struct Cell {
    /// The cell's directory name under `cells/`.
    pub id: String,
    /// Index of its group in [`Plan::groups`].
    pub group: usize,
    /// Its seed.
    pub seed: u64,
    /// The overrides that make its scene from the base scene, in order.
    pub overrides: Vec<String>,
    /// Its resolved scene.
    pub scene: ResolvedScene,
}

/// A checked sweep: every cell resolved.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The sweep's name.
    pub name: String,
    /// The sweep file.
    pub source: PathBuf,
    /// The group labels, in the file's order (presets, then axes, last axis fastest).
    pub groups: Vec<String>,
    /// The cells, group by group, seeds in the file's order.
    pub cells: Vec<Cell>,
    /// The fields derived from other groups' results, by dependent group.
    pub derived: Vec<DerivedValue>,
}

/// `manifest.json` of a sweep's output directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The sweep's name.
    pub sweep: String,
    /// The sweep file, as given.
    pub source: PathBuf,
    /// The group labels, in order.
    pub groups: Vec<String>,
    /// Every cell.
    pub cells: Vec<ManifestCell>,
    /// The derived fields, with their values once the cells they come from have finished.
    #[serde(default)]
    pub derived: Vec<ManifestDerived>,
}

/// A derived field in `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManifestDerived {
    /// The label of the group whose cells get the value.
    pub group: String,
    /// The field, by its dotted path.
    pub path: String,
    /// The label of the group it comes from.
    pub from: String,
    /// The metric averaged over that group's seeds.
    pub metric: String,
    /// Whether the mean is added to the scene's own value, `base`.
    pub add: bool,
    /// The field's value before derivation.
    pub base: f64,
    /// The value the dependent cells run with; `null` until the reference cells have finished.
    pub value: Option<f64>,
}

/// One cell in `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManifestCell {
    /// Directory name under `cells/`.
    pub id: String,
    /// Index of its group.
    pub group: usize,
    /// Its group's label.
    pub label: String,
    /// Its seed.
    pub seed: u64,
    /// The overrides of the base scene.
    pub overrides: Vec<String>,
    /// Its resolved scene, relative to the output directory.
    pub scene: PathBuf,
    /// The command that runs it alone, from the output directory.
    pub command: String,
}

impl Plan {
    /// The manifest of this plan.
    pub fn manifest(&self) -> Manifest {
        let cells = self
            .cells
            .iter()
            .map(|c| ManifestCell {
                id: c.id.clone(),
                group: c.group,
                label: self.groups[c.group].clone(),
                seed: c.seed,
                overrides: c.overrides.clone(),
                scene: Path::new("cells").join(&c.id).join("scene.ron"),
                command: format!("fleet run cells/{0}/scene.ron --out cells/{0}", c.id),
            })
            .collect();
        let derived = self
            .derived
            .iter()
            .map(|d| ManifestDerived {
                group: self.groups[d.group].clone(),
                path: d.path.clone(),
                from: self.groups[d.from_group].clone(),
                metric: d.metric.clone(),
                add: d.add,
                base: d.base,
                value: d.value,
            })
            .collect();
        Manifest {
            sweep: self.name.clone(),
            source: self.source.clone(),
            groups: self.groups.clone(),
            cells,
            derived,
        }
    }

    /// Whether other groups derive values from the cells of `group`.
    pub fn is_reference(&self, group: usize) -> bool {
        self.derived.iter().any(|d| d.from_group == group)
    }
}

/// Why a sweep failed.
#[derive(Debug)]
pub enum SweepError {
    /// The sweep file cannot be read or parsed.
    File(SceneError),
    /// A value of the sweep is unusable; the position is the sweep file's, where known.
    Invalid {
        /// The sweep file.
        path: PathBuf,
        /// 1-based line and column of the preset or axis at fault.
        at: Option<(usize, usize)>,
        /// What set the value (e.g. ``axis `fleet.humans` = 200``).
        what: String,
        /// What is wrong.
        message: String,
    },
    /// Writing the outputs failed.
    Io(RunError),
    /// Some cells failed; the others are complete and a rerun resumes.
    Cells {
        /// How many cells ran.
        ran: usize,
        /// Each failed cell's id and what it reported.
        failed: Vec<(String, String)>,
    },
    /// Aggregating or plotting failed.
    Output(String),
}

impl fmt::Display for SweepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SweepError::File(e) => write!(f, "{e}"),
            SweepError::Invalid { path, at, what, message } => {
                write!(f, "{}", path.display())?;
                if let Some((line, column)) = at {
                    write!(f, ":{line}:{column}")?;
                }
                write!(f, ": {what}: {message}")
            }
            SweepError::Io(e) => write!(f, "{e}"),
            SweepError::Cells { ran, failed } => {
                write!(f, "{} of {ran} cells failed (rerun the sweep to retry them):", failed.len())?;
                for (id, message) in failed {
                    write!(f, "\n  cells/{id}: {message}")?;
                }
                Ok(())
            }
            SweepError::Output(message) => write!(f, "{message}"),
        }
    }
}

impl std::error::Error for SweepError {}

impl From<RunError> for SweepError {
    fn from(e: RunError) -> Self {
        SweepError::Io(e)
    }
}

fn io<T>(path: &Path, result: std::io::Result<T>) -> Result<T, SweepError> {
    result.map_err(|error| SweepError::Io(RunError::io(path, error)))
}

/// Where an override of a cell comes from, to point errors at the sweep file.
#[derive(Clone, Copy)]
enum Source {
    Common,
    Preset(usize),
    Axis(usize, usize),
    Seed,
}

/// The first 1-based (line, column) where `needle` is written in `text`.
fn find_text(text: &str, needle: &str) -> Option<(usize, usize)> {
    let at = text.find(needle)?;
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    Some((line, column))
}

/// An axis value as `--set` text.
fn value_text(value: &ron::Value) -> Result<String, String> {
    ron::to_string(value).map_err(|e| e.to_string())
}

/// Lower-case letters and digits of a label, other runs of characters as one `-`.
fn slug(label: &str) -> String {
    let mut out = String::new();
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('-') && !out.is_empty() {
            out.push('-');
        }
    }
    let mut out: String = out.trim_end_matches('-').chars().take(40).collect();
    while out.ends_with('-') {
        out.pop();
    }
    out
}

/// Reads and checks the sweep file at `path`: every cell's scene is resolved, nothing is written.
pub fn plan(path: &Path) -> Result<Plan, SweepError> {
    let text = fs::read_to_string(path)
        .map_err(|e| SweepError::File(SceneError::Read { path: path.to_owned(), reason: e.to_string() }))?;
    let sweep: SweepFile = scene_files::parse(path, &text).map_err(SweepError::File)?;
    let invalid = |at: Option<(usize, usize)>, what: String, message: String| SweepError::Invalid {
        path: path.to_owned(),
        at,
        what,
        message,
    };
    let field_at = |field: &str| scene_files::locate_field(&text, field);

    if sweep.seeds.is_empty() {
        return Err(invalid(field_at("seeds"), "field `seeds`".into(), "list at least one seed".into()));
    }
    let mut seen = BTreeSet::new();
    if let Some(dup) = sweep.seeds.iter().find(|s| !seen.insert(**s)) {
        return Err(invalid(
            field_at("seeds"),
            "field `seeds`".into(),
            format!("seed {dup} is listed twice"),
        ));
    }
    let mut names = BTreeSet::new();
    for preset in &sweep.presets {
        let at = find_text(&text, &format!("\"{}\"", preset.name)).or_else(|| field_at("presets"));
        if preset.name.trim().is_empty() {
            return Err(invalid(at, "a preset".into(), "its name is empty".into()));
        }
        if !names.insert(preset.name.as_str()) {
            return Err(invalid(
                at,
                format!("preset `{}`", preset.name),
                "two presets have this name".into(),
            ));
        }
    }
    for (p, preset) in sweep.presets.iter().enumerate() {
        let at = find_text(&text, &format!("\"{}\"", preset.name)).or_else(|| field_at("presets"));
        let what = format!("preset `{}`", preset.name);
        for d in &preset.derive {
            let Some(q) = sweep.presets.iter().position(|o| o.name == d.from) else {
                let known: Vec<&str> = sweep.presets.iter().map(|o| o.name.as_str()).collect();
                return Err(invalid(
                    at,
                    what,
                    format!("`derive` names no preset \"{}\"; the presets are: {}", d.from, known.join(", ")),
                ));
            };
            if q == p {
                return Err(invalid(at, what, "a preset cannot derive a value from itself".into()));
            }
            if !sweep.presets[q].derive.is_empty() {
                return Err(invalid(
                    at,
                    what,
                    format!(
                        "preset \"{}\" derives values itself: derive from a preset that does not",
                        d.from
                    ),
                ));
            }
            if aggregate::metric_index(&d.metric).is_none() {
                return Err(invalid(
                    at,
                    what,
                    format!("`{}` is not a metric: use one of {}", d.metric, aggregate::METRICS.join(", ")),
                ));
            }
        }
    }
    let mut paths = BTreeSet::new();
    let mut axis_values = Vec::with_capacity(sweep.axes.len());
    for axis in &sweep.axes {
        let at = find_text(&text, &format!("\"{}\"", axis.path)).or_else(|| field_at("axes"));
        let what = format!("axis `{}`", axis.path);
        if axis.path == "seed" {
            return Err(invalid(at, what, "seeds are their own field: use `seeds: […]`".into()));
        }
        if !paths.insert(axis.path.as_str()) {
            return Err(invalid(at, what, "two axes set this path".into()));
        }
        if axis.values.is_empty() {
            return Err(invalid(at, what, "list at least one value".into()));
        }
        let values = axis
            .values
            .iter()
            .map(value_text)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|m| invalid(at, what.clone(), m))?;
        axis_values.push(values);
    }

    let base = path.parent().unwrap_or(Path::new(".")).join(&sweep.scene);
    let name = sweep.name.clone().unwrap_or_else(|| {
        path.file_stem().map_or_else(|| "sweep".into(), |s| s.to_string_lossy().into_owned())
    });

    // Groups: presets (or the base allocation) × the axes' values, last axis fastest.
    let presets: Vec<Option<usize>> =
        if sweep.presets.is_empty() { vec![None] } else { (0..sweep.presets.len()).map(Some).collect() };
    let mut combos: Vec<Vec<usize>> = vec![vec![]];
    for values in &axis_values {
        combos = combos
            .into_iter()
            .flat_map(|c| (0..values.len()).map(move |v| [&c[..], &[v]].concat()))
            .collect();
    }
    let total_groups = presets.len() * combos.len();
    let width = total_groups.saturating_sub(1).to_string().len().max(2);

    let mut groups = Vec::with_capacity(total_groups);
    let mut cells = Vec::with_capacity(total_groups * sweep.seeds.len());
    for preset in &presets {
        for combo in &combos {
            let group = groups.len();
            let mut parts: Vec<String> = Vec::new();
            let mut overrides: Vec<(String, Source)> =
                sweep.set.iter().map(|s| (s.clone(), Source::Common)).collect();
            if let Some(p) = *preset {
                let preset = &sweep.presets[p];
                parts.push(preset.name.clone());
                if let Some(allocation) = &preset.allocation {
                    let value = ron::to_string(allocation)
                        .map_err(|e| invalid(None, format!("preset `{}`", preset.name), e.to_string()))?;
                    overrides.push((format!("allocation={value}"), Source::Preset(p)));
                }
                overrides.extend(preset.set.iter().map(|s| (s.clone(), Source::Preset(p))));
            }
            for (a, &v) in combo.iter().enumerate() {
                let axis = &sweep.axes[a];
                let value = &axis_values[a][v];
                parts.push(format!("{}={value}", axis.label.as_deref().unwrap_or(&axis.path)));
                overrides.push((format!("{}={value}", axis.path), Source::Axis(a, v)));
            }
            let label = if parts.is_empty() { name.clone() } else { parts.join(", ") };
            for &seed in &sweep.seeds {
                let mut all = overrides.clone();
                all.push((format!("seed={seed}"), Source::Seed));
                let texts: Vec<String> = all.iter().map(|(o, _)| o.clone()).collect();
                let scene = crate::scene::load(&base, &texts)
                    .map_err(|e| cell_error(path, &text, &sweep, &axis_values, &all, &label, seed, e))?;
                let id = format!("{group:0width$}-{}-s{seed}", slug(&label));
                cells.push(Cell { id, group, seed, overrides: texts, scene });
            }
            groups.push(label);
        }
    }
    // Derived fields: a dependent group takes its value from the group of the preset it names
    // with the same axis values.
    let mut derived = Vec::new();
    for (g, group_cells) in cells.chunk_by(|a, b| a.group == b.group).enumerate() {
        let (p, combo) = (g / combos.len(), g % combos.len());
        let Some(Some(preset)) = presets.get(p).map(|p| p.map(|p| &sweep.presets[p])) else { continue };
        for d in &preset.derive {
            let q = sweep.presets.iter().position(|o| o.name == d.from).expect("checked above");
            let at = find_text(&text, &format!("\"{}\"", preset.name));
            let what = format!("preset `{}`", preset.name);
            let scene = &group_cells[0].scene.scene;
            let base = scene_files::value_at(scene, &d.path)
                .map_err(|e| invalid(at, what.clone(), format!("`derive` path `{}`: {}", d.path, e.message)))?
                .as_f64()
                .ok_or_else(|| {
                    invalid(
                        at,
                        what.clone(),
                        format!("`derive` path `{}` is not a number in the scene", d.path),
                    )
                })?;
            derived.push(DerivedValue {
                group: g,
                path: d.path.clone(),
                from_group: q * combos.len() + combo,
                metric: d.metric.clone(),
                add: d.add,
                base,
                value: None,
            });
        }
    }
    Ok(Plan { name, source: path.to_owned(), groups, cells, derived })
}

/// The error of a cell whose scene does not resolve, pointed at what in the sweep file set it.
#[allow(clippy::too_many_arguments)]
fn cell_error(
    path: &Path,
    text: &str,
    sweep: &SweepFile,
    axis_values: &[Vec<String>],
    overrides: &[(String, Source)],
    label: &str,
    seed: u64,
    error: SceneError,
) -> SweepError {
    let source = match &error {
        SceneError::Override { assignment, .. } => {
            // The most specific of the overrides blamed: axes come after presets after the
            // common ones; the seed only when nothing else is blamed.
            let blamed: Vec<Source> = overrides
                .iter()
                .filter(|(o, _)| assignment.split(" --set ").any(|a| a == o))
                .map(|(_, s)| *s)
                .collect();
            blamed.iter().rev().find(|s| !matches!(s, Source::Seed)).or(blamed.last()).copied()
        }
        SceneError::Read { .. } => None,
        _ => None,
    };
    let field_at = |field: &str| scene_files::locate_field(text, field);
    let (at, what) = match source {
        Some(Source::Axis(a, v)) => {
            let axis = &sweep.axes[a];
            let at = find_text(text, &format!("\"{}\"", axis.path));
            (at, format!("axis `{}` = {} (group \"{label}\")", axis.path, axis_values[a][v]))
        }
        Some(Source::Preset(p)) => {
            let name = &sweep.presets[p].name;
            (find_text(text, &format!("\"{name}\"")), format!("preset `{name}`"))
        }
        Some(Source::Common) => (field_at("set"), "field `set`".into()),
        Some(Source::Seed) => (field_at("seeds"), format!("seed {seed}")),
        None => match &error {
            SceneError::Read { .. } => (field_at("scene"), "field `scene`".into()),
            _ => (field_at("scene"), format!("the base scene (group \"{label}\", seed {seed})")),
        },
    };
    SweepError::Invalid { path: path.to_owned(), at, what, message: error.to_string() }
}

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
    let cells_dir = dir.join("cells");
    io(&cells_dir, fs::create_dir_all(&cells_dir))?;
    let mut plan = plan.clone();
    write_manifest(&plan, &dir)?;

    // The cells that others derive values from first; then, their results known, all the others
    // (the dependent cells beside the ones that need nothing derived).
    let (first, dependent): (Vec<usize>, Vec<usize>) = if plan.derived.is_empty() {
        ((0..plan.cells.len()).collect(), Vec::new())
    } else {
        (0..plan.cells.len()).partition(|&i| plan.is_reference(plan.cells[i].group))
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

    let groups = aggregate_plan(&plan, &cells_dir)?;
    write_if_changed(&dir.join("aggregate.csv"), &aggregate::aggregate_csv(&groups))?;
    write_if_changed(&dir.join("summary.md"), &summary_text(&plan, &groups))?;
    let metrics = crate::plot::DEFAULT_METRICS.map(String::from);
    let plots = crate::plot::draw(&groups, &metrics, &dir.join("plot"))
        .map_err(|e| SweepError::Output(e.to_string()))?;
    Ok(SweepReport { dir, skipped, ran, groups, plots })
}

fn write_manifest(plan: &Plan, dir: &Path) -> Result<(), SweepError> {
    let manifest =
        serde_json::to_string_pretty(&plan.manifest()).expect("invariant: the manifest serializes");
    write_if_changed(&dir.join("manifest.json"), &format!("{manifest}\n"))
}

/// Writes the scenes of the cells `indices` and returns those left to run. A cell is finished
/// when its directory has a `summary.json` and the same `scene.ron` as the plan's.
fn prepare_cells(plan: &Plan, indices: &[usize], cells_dir: &Path) -> Result<Vec<usize>, SweepError> {
    let mut pending = Vec::new();
    for &i in indices {
        let cell = &plan.cells[i];
        let cell_dir = cells_dir.join(&cell.id);
        let scene = cell.scene.to_ron();
        let scene_path = cell_dir.join("scene.ron");
        // The same scene, also when an older version of `fleet` wrote it without a field added
        // since with its default value: then the cell's outputs stand and the file is rewritten.
        let same_scene = fs::read_to_string(&scene_path).is_ok_and(|old| {
            old == scene || crate::scene::parse(&scene_path, &old).is_ok_and(|s| s == cell.scene.scene)
        });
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

fn write_if_changed(path: &Path, text: &str) -> Result<(), SweepError> {
    if fs::read_to_string(path).is_ok_and(|old| old == text) {
        return Ok(());
    }
    io(path, fs::write(path, text))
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
        behavior_cloning[cell.group] |= cell.scene.scene.allocation.is_behavior_cloning();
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

/// What a cell's child process tells the sweep.
enum Event {
    Started(usize),
    Progress { cell: usize, done: u64, row: String },
    Finished { cell: usize, result: Result<(), String> },
}

/// Runs the cells `pending` with up to `options.jobs` children at once; returns the failures.
fn run_cells(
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
                    let _ = tx.send(Event::Started(cell));
                    let result = run_cell(&options.program, &plan.cells[cell], cells_dir, |done, row| {
                        let _ = tx.send(Event::Progress { cell, done, row });
                    });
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

/// Runs one cell as `fleet run cells/<id>/scene.ron --out cells/<id>`, single-threaded.
fn run_cell(
    program: &Path,
    cell: &Cell,
    cells_dir: &Path,
    mut progress: impl FnMut(u64, String),
) -> Result<(), String> {
    let dir = cells_dir.join(&cell.id);
    let mut child = Command::new(program)
        .arg("run")
        .arg(dir.join("scene.ron"))
        .arg("--out")
        .arg(&dir)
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

/// A step's metrics for a progress line, from its `metrics.csv` row.
fn live_metrics(row: &str) -> String {
    let cells: Vec<&str> = row.split(',').collect();
    let get = |name: &str| {
        aggregate::metric_index(name).and_then(|j| cells.get(j + 1)).copied().filter(|c| !c.is_empty())
    };
    let rohe =
        get("rohe").and_then(|r| r.parse::<f64>().ok()).map_or_else(|| "-".into(), |r| format!("{r:.2}"));
    format!(
        "successes {} · hard resets {} · idle {} · human {} · ROHE {rohe}",
        get("successes").unwrap_or("0"),
        get("violations").unwrap_or("0"),
        get("idle_time").unwrap_or("0"),
        get("human_actions").unwrap_or("0"),
    )
}

/// The sweep's live view: on a terminal an overall bar with the ETA and one bar per running cell
/// with its live metrics; otherwise a line per started and finished cell.
struct SweepView {
    multi: Option<(indicatif::MultiProgress, indicatif::ProgressBar)>,
    bars: Vec<Option<indicatif::ProgressBar>>,
    plain: bool,
    steps: Vec<u64>,
    done: Vec<u64>,
    last_row: Vec<String>,
    ids: Vec<String>,
    finished: usize,
    total: usize,
}

impl SweepView {
    fn new(plan: &Plan, pending: &[usize], progress: Progress, skipped: usize) -> Self {
        let steps: Vec<u64> = plan.cells.iter().map(|c| c.scene.scene.fleet.steps).collect();
        let terminal = std::io::stderr().is_terminal();
        let show = progress == Progress::Auto;
        if show {
            eprintln!(
                "sweep {}: {} cells in {} groups; {skipped} finished, {} to run",
                plan.name,
                plan.cells.len(),
                plan.groups.len(),
                pending.len()
            );
        }
        let multi = (show && terminal && !pending.is_empty()).then(|| {
            let multi = indicatif::MultiProgress::new();
            let total: u64 = pending.iter().map(|&i| steps[i]).sum();
            let overall = multi.add(indicatif::ProgressBar::new(total));
            overall.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {percent:>3}% of {len} steps · {msg} · eta {eta}",
                )
                .expect("invariant: the template is valid")
                .progress_chars("=> "),
            );
            overall.set_message(format!("0/{} cells", pending.len()));
            overall.enable_steady_tick(Duration::from_millis(500));
            (multi, overall)
        });
        Self {
            multi,
            bars: vec![None; plan.cells.len()],
            plain: show && !terminal,
            done: vec![0; plan.cells.len()],
            last_row: vec![String::new(); plan.cells.len()],
            ids: plan.cells.iter().map(|c| c.id.clone()).collect(),
            steps,
            finished: 0,
            total: pending.len(),
        }
    }

    fn handle(&mut self, event: &Event) {
        match event {
            Event::Started(cell) => {
                if let Some((multi, overall)) = &self.multi {
                    let bar = multi.insert_before(overall, indicatif::ProgressBar::new(self.steps[*cell]));
                    bar.set_style(
                        indicatif::ProgressStyle::with_template(
                            "  {prefix:<28} [{bar:20}] {pos:>6}/{len} {msg}",
                        )
                        .expect("invariant: the template is valid")
                        .progress_chars("=> "),
                    );
                    bar.set_prefix(self.ids[*cell].clone());
                    bar.set_message("starting (pretraining, if any) …");
                    self.bars[*cell] = Some(bar);
                } else if self.plain {
                    eprintln!("started  {}", self.ids[*cell]);
                }
            }
            Event::Progress { cell, done, row } => {
                self.done[*cell] = *done;
                self.last_row[*cell] = row.clone();
                if let (Some((_, overall)), Some(bar)) = (&self.multi, &self.bars[*cell]) {
                    bar.set_position(*done);
                    bar.set_message(live_metrics(row));
                    overall.set_position(self.done.iter().sum());
                }
            }
            Event::Finished { cell, result } => {
                self.finished += 1;
                let outcome = match result {
                    Ok(()) => live_metrics(&self.last_row[*cell]),
                    Err(message) => format!("FAILED: {message}"),
                };
                if let Some((multi, overall)) = &self.multi {
                    if let Some(bar) = self.bars[*cell].take() {
                        bar.finish_and_clear();
                        multi.remove(&bar);
                    }
                    self.done[*cell] = self.steps[*cell];
                    overall.set_position(self.done.iter().sum());
                    overall.set_message(format!("{}/{} cells", self.finished, self.total));
                    let _ = multi.println(format!("finished {} · {outcome}", self.ids[*cell]));
                } else if self.plain {
                    eprintln!("finished {} ({}/{}) · {outcome}", self.ids[*cell], self.finished, self.total);
                }
            }
        }
    }

    fn finish(&self) {
        if let Some((_, overall)) = &self.multi {
            overall.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_values_become_set_text() {
        let values: Vec<ron::Value> = ron::from_str("[1, 0.5, true, \"CUR\", [32, 32]]").expect("values");
        let texts: Vec<String> = values.iter().map(|v| value_text(v).expect("text")).collect();
        assert_eq!(texts, ["1", "0.5", "true", "\"CUR\"", "[32,32]"]);
    }

    #[test]
    fn slugs_and_positions() {
        assert_eq!(slug("C.U.R.(-w), M=5"), "c-u-r-w-m-5");
        assert_eq!(slug("..."), "");
        assert_eq!(find_text("a\n  \"x\"", "\"x\""), Some((2, 3)));
    }
}
