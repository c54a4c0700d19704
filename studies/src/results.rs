//! Reading results into groups for `fleet plot`: a sweep's output directory gives its groups
//! from its manifest, and run directories whose scenes differ only in the seed form one group.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use crate::aggregate::{self, GroupAggregate, METRICS, RunSeries};
use crate::sweep::Manifest;

/// Why a study's results could not be read, or a plot drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// An input directory or file is unusable.
    #[error("{}: {message}", path.display())]
    Input {
        /// The directory or file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A metric name is not a column of `metrics.csv`.
    #[error("unknown metric `{0}`: use one of {list}", list = METRICS.join(", "))]
    Metric(String),
    /// Drawing or writing a figure failed.
    #[error("drawing {}: {message}", path.display())]
    Draw {
        /// The figure file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

fn input(path: &Path, message: impl Into<String>) -> PlotError {
    PlotError::Input { path: path.to_owned(), message: message.into() }
}

fn read_series(path: &Path) -> Result<RunSeries, PlotError> {
    let text = fs::read_to_string(path).map_err(|e| input(path, e.to_string()))?;
    RunSeries::parse(&text).map_err(|e| input(path, e.to_string()))
}

/// A run directory's name without its seed suffix (`navigation-3` → `navigation`,
/// `00-cur-s2` → `00-cur`).
fn run_label(dir: &Path) -> String {
    let name = dir
        .canonicalize()
        .unwrap_or_else(|_| dir.to_owned())
        .file_name()
        .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned());
    match name.rsplit_once('-') {
        Some((stem, seed))
            if !stem.is_empty()
                && !seed.is_empty()
                && seed.trim_start_matches('s').chars().all(|c| c.is_ascii_digit())
                && seed != "s" =>
        {
            stem.to_owned()
        }
        _ => name,
    }
}

/// What the `successes` of the run in `dir` count, as its `summary.json` says (runs made before
/// it said so: `None`).
fn success_unit(dir: &Path) -> Option<String> {
    let text = fs::read_to_string(dir.join("summary.json")).ok()?;
    let value: serde_json::Value = serde_json::from_str(&text).ok()?;
    value["success_unit"].as_str().map(str::to_owned)
}

/// The resolved scene of a run directory, if it has a readable one.
fn run_scene(dir: &Path) -> Option<fleet_driver::Scene> {
    let path = dir.join("scene.ron");
    let text = fs::read_to_string(&path).ok()?;
    fleet_driver::scene::parse(&path, &text).ok()
}

/// Whether the run in `dir` is Behavior Cloning's, whose ROHE is not reported.
fn is_behavior_cloning(dir: &Path) -> bool {
    run_scene(dir).is_some_and(|s| fleet_driver::scene::is_behavior_cloning(&s.allocation))
}

/// What groups run directories: their resolved scene without its seed.
fn run_key(dir: &Path) -> String {
    run_scene(dir)
        .map(|mut scene| {
            scene.seed = 0;
            fleet_framework::scene::to_ron(&scene)
        })
        .unwrap_or_else(|| format!("dir:{}", dir.display()))
}

/// Reads the groups of `dirs` and aggregates them, in order: see [`load_runs`].
pub fn load_groups(dirs: &[PathBuf]) -> Result<Vec<GroupAggregate>, PlotError> {
    Ok(load_runs(dirs)?
        .into_iter()
        .map(|g| {
            let group = aggregate::aggregate(&g.label, &g.runs);
            if g.behavior_cloning { group.without("rohe") } else { group }
        })
        .collect())
}

/// Reads the groups of `dirs`, in order: a sweep's output directory (with `manifest.json`)
/// gives its groups (finished cells only); run directories (with `metrics.csv`) whose scenes
/// differ only in the seed form one group, named after the first directory without its seed
/// suffix. With several directories a sweep's labels are prefixed by its name.
pub fn load_runs(dirs: &[PathBuf]) -> Result<Vec<crate::aggregate::Group>, PlotError> {
    // (label, runs) in order of first appearance; run groups are found again by their key.
    // The third field: Behavior Cloning's group, drawn without ROHE.
    let mut groups: Vec<(String, Vec<RunSeries>, bool, Option<String>)> = Vec::new();
    let mut run_groups: HashMap<String, usize> = HashMap::new();
    for dir in dirs {
        let manifest_path = dir.join("manifest.json");
        if manifest_path.is_file() {
            let manifest = read_manifest(dir)?;
            let mut runs: Vec<Vec<RunSeries>> = vec![Vec::new(); manifest.groups.len()];
            let mut bc = vec![false; manifest.groups.len()];
            let mut units: Vec<Option<String>> = vec![None; manifest.groups.len()];
            for cell in &manifest.cells {
                let cell_dir = dir.join("cells").join(&cell.id);
                if cell.group < runs.len() && cell_dir.join("summary.json").is_file() {
                    runs[cell.group].push(read_series(&cell_dir.join("metrics.csv"))?);
                    bc[cell.group] |= is_behavior_cloning(&cell_dir);
                    if units[cell.group].is_none() {
                        units[cell.group] = success_unit(&cell_dir);
                    }
                }
            }
            for (((label, runs), bc), unit) in manifest.groups.iter().zip(runs).zip(bc).zip(units) {
                if runs.is_empty() {
                    continue;
                }
                let label =
                    if dirs.len() > 1 { format!("{}: {label}", manifest.sweep) } else { label.clone() };
                groups.push((label, runs, bc, unit));
            }
        } else if dir.join("metrics.csv").is_file() {
            let series = read_series(&dir.join("metrics.csv"))?;
            let key = run_key(dir);
            match run_groups.get(&key) {
                Some(&g) => groups[g].1.push(series),
                None => {
                    run_groups.insert(key, groups.len());
                    groups.push((run_label(dir), vec![series], is_behavior_cloning(dir), success_unit(dir)));
                }
            }
        } else {
            return Err(input(dir, "neither a sweep's output (manifest.json) nor a run (metrics.csv)"));
        }
    }
    if groups.is_empty() {
        let path = dirs.first().cloned().unwrap_or_default();
        return Err(input(&path, "no finished runs"));
    }
    // Two groups of the same name are told apart by their position.
    let mut seen: HashMap<String, usize> = HashMap::new();
    Ok(groups
        .into_iter()
        .map(|(label, runs, behavior_cloning, success_unit)| {
            let count = seen.entry(label.clone()).or_insert(0);
            *count += 1;
            let label = if *count > 1 { format!("{label} ({count})") } else { label };
            crate::aggregate::Group { label, runs, behavior_cloning, success_unit }
        })
        .collect())
}

/// The `manifest.json` of the sweep output directory `dir`.
pub fn read_manifest(dir: &Path) -> Result<Manifest, PlotError> {
    let path = dir.join("manifest.json");
    let text = fs::read_to_string(&path).map_err(|e| input(&path, e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| input(&path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_labels_drop_the_seed() {
        assert_eq!(run_label(Path::new("runs/navigation-3")), "navigation");
        assert_eq!(run_label(Path::new("cells/00-cur-s2")), "00-cur");
        assert_eq!(run_label(Path::new("runs/plain")), "plain");
    }
}
