//! The sweep file and its plan: every cell's resolved scene, checked before anything runs.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use fleet_framework::ConfigError;
use fleet_framework::scene::{self as scene_files, SceneError};
use serde::{Deserialize, Serialize};

use super::SweepError;
use super::derive::{Derive, DerivedValue};
use crate::aggregate;
use fleet_driver::scene::ResolvedScene;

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
    /// What each task asks of a Slurm cluster (`fleet sweep --engine slurm`).
    #[serde(default)]
    pub slurm: SlurmResources,
    /// The paper's claims the sweep tests, each a comparison of groups on a metric; `fleet
    /// compare` reads them from the cells (README, "Comparing groups").
    #[serde(default)]
    pub claims: Vec<crate::compare::Claim>,
    /// Whether every cell records its signals (`fleet run --signals`), for `fleet signals`.
    #[serde(default)]
    pub signals: bool,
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
    pub allocation: Option<fleet_framework::PriorityChoice>,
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
    /// The values: RON numbers, booleans, strings or lists (a string for a unit variant).
    #[serde(default)]
    pub values: Vec<ron::Value>,
    /// The values as `--set` text, for values that hold variants (`["None", "Fixed(2)",
    /// "Uniform((low: 1, high: 9))"]`); instead of `values`.
    #[serde(default)]
    pub texts: Vec<String>,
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
    /// What each task asks of a Slurm cluster.
    pub slurm: SlurmResources,
    /// The claims the sweep tests.
    pub claims: Vec<crate::compare::Claim>,
    /// Whether every cell records its signals.
    pub signals: bool,
}

impl Plan {
    /// Whether other groups derive values from the cells of `group`.
    pub fn is_reference(&self, group: usize) -> bool {
        self.derived.iter().any(|d| d.from_group == group)
    }

    /// Whether `group` derives values from another group's results.
    pub fn is_dependent(&self, group: usize) -> bool {
        self.derived.iter().any(|d| d.group == group)
    }
}

/// Where an override of a cell comes from, to point errors at the sweep file.
#[derive(Clone, Copy)]
enum Source {
    Common,
    CommandLine,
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
    plan_with(path, &[])
}

/// As [`plan`], with `set` (the command line's `--set`) applied to every cell after the sweep
/// file's own overrides, presets and axes; with the registry in scope (the built-in one when
/// none is), which the presets' allocations are read with.
pub fn plan_with(path: &Path, set: &[String]) -> Result<Plan, SweepError> {
    fleet_driver::registry::scoped(|| plan_scoped(path, set))
}

fn plan_scoped(path: &Path, set: &[String]) -> Result<Plan, SweepError> {
    if let Some(error) = fleet_driver::scene::wrong_kind(path, "Sweep") {
        return Err(SweepError::File(error));
    }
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
    if let Err(e) = sweep.slurm.check() {
        let e = e.within("slurm");
        return Err(invalid(field_at("slurm"), format!("field `{}`", e.field), e.message));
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
        if !axis.values.is_empty() && !axis.texts.is_empty() {
            return Err(invalid(at, what, "give `values` or `texts`, not both".into()));
        }
        if axis.values.is_empty() && axis.texts.is_empty() {
            return Err(invalid(at, what, "list at least one value".into()));
        }
        let values = if axis.texts.is_empty() {
            axis.values
                .iter()
                .map(value_text)
                .collect::<Result<Vec<_>, _>>()
                .map_err(|m| invalid(at, what.clone(), m))?
        } else {
            axis.texts.iter().map(|t| t.trim().to_owned()).collect()
        };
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
            overrides.extend(set.iter().map(|s| (s.clone(), Source::CommandLine)));
            let label = if parts.is_empty() { name.clone() } else { parts.join(", ") };
            for &seed in &sweep.seeds {
                let mut all = overrides.clone();
                all.push((format!("seed={seed}"), Source::Seed));
                let texts: Vec<String> = all.iter().map(|(o, _)| o.clone()).collect();
                let scene = fleet_driver::scene::load(&base, &texts)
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
    for claim in &sweep.claims {
        let at = find_text(&text, &format!("\"{}\"", claim.text)).or_else(|| field_at("claims"));
        let what = format!("claim \"{}\"", claim.text);
        if crate::aggregate::metric_index(&claim.metric).is_none() {
            return Err(invalid(
                at,
                what,
                format!("no metric `{}` (one of {})", claim.metric, crate::aggregate::METRICS.join(", ")),
            ));
        }
        for name in std::iter::once(&claim.group).chain(&claim.than) {
            if !groups.contains(name) {
                return Err(invalid(at, what, format!("no group `{name}` (groups: {})", groups.join(", "))));
            }
        }
    }
    Ok(Plan {
        name,
        source: path.to_owned(),
        groups,
        cells,
        derived,
        slurm: sweep.slurm.clone(),
        claims: sweep.claims.clone(),
        signals: sweep.signals,
    })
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
        Some(Source::CommandLine) => (None, "the command line's `--set`".into()),
        Some(Source::Seed) => (field_at("seeds"), format!("seed {seed}")),
        None => match &error {
            SceneError::Read { .. } => (field_at("scene"), "field `scene`".into()),
            _ => (field_at("scene"), format!("the base scene (group \"{label}\", seed {seed})")),
        },
    };
    SweepError::Invalid { path: path.to_owned(), at, what, message: error.to_string() }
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

/// What each array task asks of the cluster, from the sweep file's `slurm` field; the cluster's
/// defaults where left out. `--slurm-arg` on the command line adds to and overrides them.
///
/// ```ron
/// slurm: (cpus: 1, memory: "4G", time: "02:00:00", args: ["--partition=batch"]),
/// ```
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmResources {
    /// CPUs per task (`--cpus-per-task`): the task runs that many of its cells at once.
    #[serde(default)]
    pub cpus: Option<u32>,
    /// Memory per task (`--mem`), e.g. `"4G"`.
    #[serde(default)]
    pub memory: Option<String>,
    /// Time limit per task (`--time`), e.g. `"02:00:00"`.
    #[serde(default)]
    pub time: Option<String>,
    /// Further `sbatch` options for every task, e.g. `"--partition=batch"`, `"--account=lab"`.
    #[serde(default)]
    pub args: Vec<String>,
}

impl SlurmResources {
    /// Whether nothing is asked beyond the cluster's defaults.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// Checks the values before they become `#SBATCH` lines of a script: each one line, without
    /// spaces in the memory and time, each extra argument an option.
    pub fn check(&self) -> Result<(), ConfigError> {
        if self.cpus == Some(0) {
            return Err(ConfigError::new("cpus", "must be at least 1"));
        }
        for (name, value) in [("memory", &self.memory), ("time", &self.time)] {
            if let Some(v) = value
                && (v.is_empty() || v.chars().any(|c| c.is_whitespace() || c.is_control()))
            {
                return Err(ConfigError::new(
                    name,
                    format!("{v:?} is not one word, as sbatch takes it (e.g. \"4G\", \"02:00:00\")"),
                ));
            }
        }
        for arg in &self.args {
            if !arg.starts_with('-') || arg.chars().any(char::is_control) {
                return Err(ConfigError::new(
                    "args",
                    format!("{arg:?} is not one sbatch option on one line, e.g. \"--partition=batch\""),
                ));
            }
        }
        Ok(())
    }
}
