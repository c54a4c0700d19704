//! `fleet sweep DIR --verify`: run a sweep's finished cells again into a scratch directory and
//! compare what they write with what the directory holds, byte for byte.
//!
//! Compared: each cell's `scene.ron` and `metrics.csv` (and `trace.jsonl` and `signals.bin` where the cell has them)
//! whole, and its `summary.json` without what is measured rather than computed (the wall time,
//! the steps per second, the learner's rates and times) and without `provenance`. The first
//! difference is named by file, row and column. A cell made where the learners' kernels used
//! another instruction set than here is reported as such: the products give the same bits on
//! every instruction set (`policies/src/kernels/lanes.rs`), but cells made by versions before
//! that did not.
//!
//! Then the study's derived files — `aggregate.csv`, `summary.md`, `compare.md`, `compare.json`
//! and `claims.json`, the tables people read — are written again from the cells (the re-run's
//! outputs for the cells re-run, the committed ones for the others) in a scratch copy of the
//! directory, as `fleet sweep DIR --collect` writes them, and compared with the committed ones
//! line by line.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use rand::seq::SliceRandom;

use super::SweepError;
use crate::results::read_manifest;

/// What `--verify` runs.
#[derive(Clone, Debug)]
pub struct VerifyOptions {
    /// Cells named to run again (an index from 0 or an id, each a finished cell).
    pub named: Vec<String>,
    /// Cells to run again beside the named: all finished cells if `None` and none is named, else
    /// this many chosen at random among the others.
    pub cells: Option<usize>,
    /// The seed of that choice.
    pub seed: u64,
    /// The `fleet` binary that runs each cell.
    pub program: PathBuf,
    /// Cells run at once.
    pub jobs: usize,
}

/// One cell's verdict.
#[derive(Clone, Debug, PartialEq)]
pub struct CellCheck {
    /// The cell's id.
    pub id: String,
    /// The first difference, if any.
    pub difference: Option<String>,
    /// What differs only in form: a scene written before fields it now spells out (with their
    /// defaults), a summary without fields added since.
    pub notes: Vec<String>,
    /// The kernels' instruction set the committed cell was made with, where it is not this
    /// CPU's.
    pub other_kernels: Option<String>,
}

/// The files of a study that are computed from its cells, in the order they are checked.
pub const DERIVED_FILES: [&str; 5] =
    ["aggregate.csv", "summary.md", "compare.md", "compare.json", "claims.json"];

/// What `--verify` found in a study's derived files ([`DERIVED_FILES`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DerivedCheck {
    /// The files written again exactly as committed.
    pub same: Vec<String>,
    /// Each file that differs, with its first difference (file and line).
    pub differences: Vec<String>,
    /// What could not be checked, and why.
    pub notes: Vec<String>,
}

/// Everything `--verify` found: each re-run cell, and the study's derived files.
#[derive(Clone, Debug, PartialEq)]
pub struct VerifyReport {
    /// The cells re-run, in the sweep's order.
    pub cells: Vec<CellCheck>,
    /// The derived files, written again from the cells.
    pub derived: DerivedCheck,
}

/// The first difference between two `metrics.csv`-like texts: row (the header is row 0),
/// column name and both values; or of other texts, the line and the character.
pub fn first_difference(file: &str, committed: &[u8], now: &[u8]) -> Option<String> {
    if committed == now {
        return None;
    }
    let (Ok(a), Ok(b)) = (std::str::from_utf8(committed), std::str::from_utf8(now)) else {
        let at =
            committed.iter().zip(now).position(|(x, y)| x != y).unwrap_or(committed.len().min(now.len()));
        return Some(format!(
            "{file}: byte {at} differs ({} bytes committed, {} now)",
            committed.len(),
            now.len()
        ));
    };
    let (la, lb): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
    let line = la.iter().zip(&lb).position(|(x, y)| x != y).unwrap_or(la.len().min(lb.len()));
    let (Some(x), Some(y)) = (la.get(line), lb.get(line)) else {
        return Some(format!("{file}: {} lines committed, {} now", la.len(), lb.len()));
    };
    if file.ends_with(".csv") {
        let header: Vec<&str> = la.first().map(|h| h.split(',').collect()).unwrap_or_default();
        let (cx, cy): (Vec<&str>, Vec<&str>) = (x.split(',').collect(), y.split(',').collect());
        if let Some(col) = cx.iter().zip(&cy).position(|(p, q)| p != q) {
            let name = header.get(col).copied().unwrap_or("?");
            let t = if line > 0 {
                format!(" (t = {})", cx.first().copied().unwrap_or("?"))
            } else {
                String::new()
            };
            return Some(format!(
                "{file}: row {line}{t}, column {name}: {} committed, {} now",
                cx[col], cy[col]
            ));
        }
    }
    let col = x.chars().zip(y.chars()).position(|(p, q)| p != q).unwrap_or(x.len().min(y.len()));
    Some(format!("{file}: line {}, column {}: `{x}` committed, `{y}` now", line + 1, col + 1))
}

/// Whether the committed scene, read by this version, is the re-run's scene: a scene written
/// before a field existed reads with that field's default.
fn same_scene(committed: &Path, now: &Path) -> bool {
    let (Ok(resolved), Ok(text)) = (fleet_driver::scene::load(committed, &[]), fs::read_to_string(now))
    else {
        return false;
    };
    resolved.to_ron() == text
}

/// `summary.json` without what a re-run cannot reproduce: timings, rates and provenance; and,
/// given the committed text, without the top-level fields it lacks (returned by name).
fn computed_summary(text: &str, committed: Option<&str>) -> Option<(String, Vec<String>)> {
    let mut value: serde_json::Value = serde_json::from_str(text).ok()?;
    let map = value.as_object_mut()?;
    for key in ["wall_seconds", "steps_per_second", "provenance"] {
        map.remove(key);
    }
    let mut added = Vec::new();
    if let Some(committed) = committed {
        let committed: serde_json::Value = serde_json::from_str(committed).ok()?;
        let keys = committed.as_object()?;
        added = map.keys().filter(|k| !keys.contains_key(*k)).cloned().collect();
        map.retain(|k, _| keys.contains_key(k));
    }
    if let Some(learner) = map.get_mut("learner").and_then(|l| l.as_object_mut()) {
        learner.retain(|key, _| matches!(key.as_str(), "gflop" | "flops"));
    }
    Some((serde_json::to_string_pretty(&value).ok()?, added))
}

/// The first byte at which two binary files differ, or their lengths.
fn first_byte_difference(name: &str, old: &[u8], new: &[u8]) -> Option<String> {
    match old.iter().zip(new).position(|(a, b)| a != b) {
        Some(at) => Some(format!("{name}: byte {at} differs")),
        None if old.len() != new.len() => {
            Some(format!("{name}: {} bytes committed, {} now", old.len(), new.len()))
        }
        None => None,
    }
}

/// Compares cell `id`'s committed outputs in `committed` with a re-run's in `now`: every file,
/// so that a scene or summary written with fields added since (a format change) is told apart
/// from metrics that moved. Top-level fields of `summary.json` the committed one lacks are left
/// out of the comparison and named.
pub fn compare_cell(id: &str, committed: &Path, now: &Path) -> CellCheck {
    let read = |dir: &Path, name: &str| fs::read(dir.join(name)).ok();
    let mut differences = Vec::new();
    let mut same = Vec::new();
    let mut notes = Vec::new();
    for name in ["scene.ron", "metrics.csv", "trace.jsonl", fleet_driver::run::SIGNALS_FILE] {
        let Some(old) = read(committed, name) else { continue };
        let mut found = match read(now, name) {
            Some(new) if name == fleet_driver::run::SIGNALS_FILE => first_byte_difference(name, &old, &new),
            Some(new) => first_difference(name, &old, &new),
            None => Some(format!("{name}: not written by the re-run")),
        };
        if name == "scene.ron" && found.is_some() && same_scene(&committed.join(name), &now.join(name)) {
            notes.push(
                "scene.ron: the same scene, written before fields it now spells out with their defaults"
                    .to_owned(),
            );
            found = None;
        }
        match found {
            Some(d) => differences.push(d),
            None => same.push(name),
        }
    }
    if let (Some(old), Some(new)) = (read(committed, "summary.json"), read(now, "summary.json")) {
        let (old, new) = (String::from_utf8_lossy(&old), String::from_utf8_lossy(&new));
        match (computed_summary(&old, None), computed_summary(&new, Some(&old))) {
            (Some((a, _)), Some((b, added))) => {
                match first_difference("summary.json", a.as_bytes(), b.as_bytes()) {
                    Some(d) => differences.push(d),
                    None => same.push("summary.json"),
                }
                if !added.is_empty() {
                    notes.push(format!(
                        "summary.json: fields added since, not compared: {}",
                        added.join(", ")
                    ));
                }
            }
            _ => differences.push("summary.json: does not read as JSON".to_owned()),
        }
    }
    let difference = (!differences.is_empty()).then(|| {
        let mut text = differences.join("; ");
        if !same.is_empty() {
            text.push_str(&format!(" ({} the same)", same.join(", ")));
        }
        text
    });
    let here = fleet_policies::cpu::kernel_isa(&fleet_policies::cpu::features());
    let other_kernels = fs::read_to_string(committed.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["provenance"]["kernels"].as_str().map(str::to_owned))
        .filter(|k| k != here);
    CellCheck { id: id.to_owned(), difference, notes, other_kernels }
}

/// Runs the chosen finished cells of the sweep in `dir` again into a scratch directory, compares
/// each with its committed outputs, then the study's derived files written again from the cells.
pub fn verify(dir: &Path, options: &VerifyOptions) -> Result<VerifyReport, SweepError> {
    let manifest = read_manifest(dir).map_err(|e| SweepError::Output(e.to_string()))?;
    let mut finished: Vec<String> = manifest
        .cells
        .iter()
        .filter(|c| dir.join("cells").join(&c.id).join("summary.json").is_file())
        .map(|c| c.id.clone())
        .collect();
    if finished.is_empty() {
        return Err(SweepError::Output(format!("{}: no finished cell to verify", dir.display())));
    }
    let mut named: Vec<String> = Vec::new();
    for arg in &options.named {
        let id = match arg.parse::<usize>() {
            Ok(i) => manifest.cells.get(i).map(|c| c.id.clone()),
            Err(_) => manifest.cells.iter().find(|c| &c.id == arg).map(|c| c.id.clone()),
        }
        .ok_or_else(|| {
            SweepError::Output(format!(
                "{}: no cell {arg}: its {} cells are 0 to {} (or their ids, as in manifest.json)",
                dir.display(),
                manifest.cells.len(),
                manifest.cells.len().saturating_sub(1)
            ))
        })?;
        if !finished.contains(&id) {
            return Err(SweepError::Output(format!(
                "{}: cell {id} has not finished, so there is nothing to verify",
                dir.display()
            )));
        }
        if !named.contains(&id) {
            named.push(id);
        }
    }
    let order: Vec<String> = finished.clone();
    match options.cells {
        Some(0) => return Err(SweepError::Output("--pick must be at least 1".into())),
        Some(k) => {
            let mut others: Vec<String> = finished.iter().filter(|id| !named.contains(id)).cloned().collect();
            if k < others.len() {
                let mut rng = fleet_framework::rng::stream(options.seed, "verify");
                others.shuffle(&mut rng);
                others.truncate(k);
            }
            named.extend(others);
            finished = named;
        }
        None if !named.is_empty() => finished = named,
        None => {}
    }
    finished.sort_by_key(|id| order.iter().position(|o| o == id));
    let scratch = tempfile::Builder::new()
        .prefix("fleet-verify-")
        .tempdir()
        .map_err(|e| SweepError::Output(format!("cannot make a scratch directory: {e}")))?;
    let queue = std::sync::Mutex::new(finished.clone());
    let errors = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..options.jobs.clamp(1, finished.len()) {
            scope.spawn(|| {
                while let Some(id) = queue.lock().ok().and_then(|mut q| q.pop()) {
                    let out = scratch.path().join(&id);
                    let status = Command::new(&options.program)
                        .arg("run")
                        .arg(dir.join("cells").join(&id).join("scene.ron"))
                        .arg("--out")
                        .arg(&out)
                        .arg("--quiet")
                        .arg("--pretrained")
                        .arg(scratch.path().join("pretrained"))
                        .args(dir.join("cells").join(&id).join("trace.jsonl").is_file().then_some("--trace"))
                        .args(
                            dir.join("cells")
                                .join(&id)
                                .join(fleet_driver::run::SIGNALS_FILE)
                                .is_file()
                                .then_some("--signals"),
                        )
                        .env("RAYON_NUM_THREADS", "1")
                        .stdin(Stdio::null())
                        .stdout(Stdio::null())
                        .stderr(Stdio::piped())
                        .output();
                    match status {
                        Ok(o) if o.status.success() => {}
                        Ok(o) => errors.lock().expect("errors").push(format!(
                            "cell {id}: the re-run failed: {}",
                            String::from_utf8_lossy(&o.stderr).trim()
                        )),
                        Err(e) => {
                            errors.lock().expect("errors").push(format!("cell {id}: cannot start: {e}"))
                        }
                    }
                }
            });
        }
    });
    let errors = errors.into_inner().expect("errors");
    if !errors.is_empty() {
        return Err(SweepError::Output(errors.join("\n")));
    }
    let cells = finished
        .iter()
        .map(|id| compare_cell(id, &dir.join("cells").join(id), &scratch.path().join(id)))
        .collect();
    let derived = verify_derived(dir, scratch.path(), &finished, &scratch.path().join("study"))?;
    Ok(VerifyReport { cells, derived })
}

/// Writes the derived files of the study in `dir` again into `study` (a scratch copy of its
/// manifest, planned scenes and cells: for the cells in `rerun`, the outputs re-run into
/// `rerun_dir/<id>`, for the others the committed ones) and compares them with `dir`'s.
pub fn verify_derived(
    dir: &Path,
    rerun_dir: &Path,
    rerun: &[String],
    study: &Path,
) -> Result<DerivedCheck, SweepError> {
    let io = |path: &Path, e: std::io::Error| SweepError::Output(format!("{}: {e}", path.display()));
    let copy = |from: &Path, to: &Path| fs::copy(from, to).map(|_| ()).map_err(|e| io(from, e));
    fs::create_dir_all(study.join("cells")).map_err(|e| io(study, e))?;
    copy(&dir.join("manifest.json"), &study.join("manifest.json"))?;
    let planned = dir.join(super::files::PLANNED);
    if planned.is_dir() {
        let into = study.join(super::files::PLANNED);
        fs::create_dir_all(&into).map_err(|e| io(&into, e))?;
        for entry in fs::read_dir(&planned).map_err(|e| io(&planned, e))? {
            let path = entry.map_err(|e| io(&planned, e))?.path();
            if path.is_file() {
                copy(&path, &into.join(path.file_name().expect("a file has a name")))?;
            }
        }
    }
    let manifest = read_manifest(dir).map_err(|e| SweepError::Output(e.to_string()))?;
    for cell in &manifest.cells {
        let committed = dir.join("cells").join(&cell.id);
        if !committed.join("summary.json").is_file() {
            continue;
        }
        let from = if rerun.contains(&cell.id) { rerun_dir.join(&cell.id) } else { committed };
        let to = study.join("cells").join(&cell.id);
        fs::create_dir_all(&to).map_err(|e| io(&to, e))?;
        for name in ["scene.ron", "metrics.csv", "summary.json"] {
            copy(&from.join(name), &to.join(name))?;
        }
    }
    let mut check = DerivedCheck::default();
    // A study whose claims were read with `fleet compare DIR --claims SWEEP.ron` while its
    // manifest names none (written before manifests kept them): its comparison cannot be
    // written again from the directory alone.
    let claims_elsewhere = manifest.claims.is_empty() && dir.join("claims.json").is_file();
    if claims_elsewhere {
        check.notes.push(
            "compare.md, compare.json, claims.json: not checked: the manifest names no claims, claims.json does (they were read with `fleet compare DIR --claims SWEEP.ron`)"
                .to_owned(),
        );
    }
    super::collect(study)?;
    // A comparison written with its own metrics or seed (`fleet compare DIR --metric …`) is
    // written again with them: `compare.json` records both.
    let committed_compare = fs::read_to_string(dir.join("compare.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    if let Some(compare) = committed_compare.filter(|_| !claims_elsewhere) {
        let metrics: Vec<String> = compare["metrics"]
            .as_array()
            .map(|m| m.iter().filter_map(|m| m["metric"].as_str().map(str::to_owned)).collect())
            .unwrap_or_default();
        let options = crate::compare::CompareOptions {
            dirs: vec![study.to_owned()],
            metrics,
            seed: compare["seed"].as_u64().unwrap_or(1),
            present_groups_only: true,
            ..Default::default()
        };
        crate::compare::run(&options)
            .map_err(|e| SweepError::Output(format!("comparing the groups again: {e:#}")))?;
    }
    for name in DERIVED_FILES {
        if claims_elsewhere && name.starts_with("c") {
            continue;
        }
        match (fs::read(dir.join(name)), fs::read(study.join(name))) {
            (Ok(old), Ok(new)) => match first_difference(name, &old, &new) {
                Some(d) => check.differences.push(d),
                None => check.same.push(name.to_owned()),
            },
            (Ok(_), Err(_)) => check.differences.push(format!("{name}: not written again from the cells")),
            (Err(_), Ok(_)) => {
                check.notes.push(format!("{name}: not in the directory (the cells write one)"))
            }
            (Err(_), Err(_)) => {}
        }
    }
    Ok(check)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_difference_names_the_row_and_the_column() {
        let a = b"t,successes,violations\n0,1,0\n1,2,0\n";
        let b = b"t,successes,violations\n0,1,0\n1,2,1\n";
        assert_eq!(first_difference("metrics.csv", a, a), None);
        assert_eq!(
            first_difference("metrics.csv", a, b).as_deref(),
            Some("metrics.csv: row 2 (t = 1), column violations: 0 committed, 1 now")
        );
        assert_eq!(
            first_difference("metrics.csv", a, &a[..a.len() - 6]).as_deref(),
            Some("metrics.csv: 3 lines committed, 2 now")
        );
        assert_eq!(
            first_difference("scene.ron", b"Scene(\n  seed: 1,\n)", b"Scene(\n  seed: 2,\n)").as_deref(),
            Some("scene.ron: line 2, column 9: `  seed: 1,` committed, `  seed: 2,` now")
        );
    }

    #[test]
    fn a_summary_is_compared_without_its_timings_and_provenance() {
        let a = r#"{"successes": 3, "wall_seconds": 1.0, "provenance": {"commit": "a"}, "learner": {"gflop": 2.0, "gflop_per_s": 9.0}}"#;
        let b = r#"{"successes": 3, "wall_seconds": 2.5, "provenance": {"commit": "b"}, "learner": {"gflop": 2.0, "gflop_per_s": 4.0}}"#;
        assert_eq!(computed_summary(a, None), computed_summary(b, Some(a)));
        let c = b.replace("\"successes\": 3", "\"successes\": 4");
        assert_ne!(computed_summary(a, None), computed_summary(&c, Some(a)));
    }

    /// A summary written before a field existed: the field is named and left out, the rest
    /// compared; a scene that differs in text and does not read as the same scene is a difference.
    #[test]
    fn fields_added_since_a_cell_was_made_are_named_and_the_rest_still_compared() {
        let dir = tempfile::tempdir().expect("temp dir");
        let (old, new) = (dir.path().join("old"), dir.path().join("new"));
        for (d, summary, scene) in [
            (&old, r#"{"successes": 3}"#, "Scene(\n  seed: 1,\n)"),
            (&new, r#"{"successes": 3, "learner": {"gflop": 2.0}}"#, "Scene(\n  seed: 1,\n  noise: 0.0,\n)"),
        ] {
            fs::create_dir(d).expect("dir");
            fs::write(d.join("summary.json"), summary).expect("summary");
            fs::write(d.join("scene.ron"), scene).expect("scene");
            fs::write(d.join("metrics.csv"), "t,successes\n0,3\n").expect("metrics");
        }
        let check = compare_cell("c", &old, &new);
        assert_eq!(
            check.difference.as_deref(),
            Some(
                "scene.ron: line 3, column 1: `)` committed, `  noise: 0.0,` now (metrics.csv, summary.json the same)"
            )
        );
        assert_eq!(check.notes, ["summary.json: fields added since, not compared: learner"]);
        fs::write(new.join("summary.json"), r#"{"successes": 4, "learner": {"gflop": 2.0}}"#)
            .expect("summary");
        let moved = compare_cell("c", &old, &new).difference.expect("a difference");
        assert!(
            moved.contains("summary.json: line 2") && moved.contains("(metrics.csv the same)"),
            "{moved}"
        );
    }

    /// A scene written before fields it now spells out reads as the same scene: not a difference.
    #[test]
    fn a_scene_written_before_its_defaults_were_spelt_out_is_the_same_scene() {
        let dir = tempfile::tempdir().expect("temp dir");
        let (old, new) = (dir.path().join("old"), dir.path().join("new"));
        let short = "Scene(seed: 2, fleet: (robots: 4, humans: 1, min_teleop: 2, hard_reset: 2, steps: 5),\n  environment: Navigation(()), agent: Expert((noise: 0.5)), allocation: Random((threshold: 0.5)))\n";
        fs::create_dir(&old).expect("dir");
        fs::create_dir(&new).expect("dir");
        fs::write(old.join("scene.ron"), short).expect("scene");
        let resolved = fleet_driver::scene::load(&old.join("scene.ron"), &[]).expect("loads");
        fs::write(new.join("scene.ron"), resolved.to_ron()).expect("scene");
        let check = compare_cell("c", &old, &new);
        assert_eq!(check.difference, None);
        assert_eq!(check.notes.len(), 1, "{:?}", check.notes);
        fs::write(new.join("scene.ron"), resolved.to_ron().replace("seed: 2", "seed: 3")).expect("scene");
        assert!(compare_cell("c", &old, &new).difference.is_some_and(|d| d.starts_with("scene.ron: line")));
    }
}
