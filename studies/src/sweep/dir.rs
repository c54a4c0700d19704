//! A sweep's output directory as the unit of work of any engine: the plan read back from
//! `manifest.json` and the cells' scenes ([`open`]), cells run by their index ([`run_cells_in`],
//! `fleet sweep DIR --cell I`), the derived values computed in place by the first cell that
//! needs them, and the aggregate collected from whatever cells have finished ([`collect`]).
//!
//! The directory alone is enough: every cell's scene as planned is in `scenes/<id>.ron` (for a
//! cell that derives a value, as it is before derivation; the value's override is applied to it
//! once known), and each cell's run records its own in `cells/<id>/scene.ron`. So a node of a
//! cluster that shares the directory needs neither the sweep file nor the scenes it was made
//! from, and a cell whose folder was removed runs again.

use std::fs;
use std::path::Path;

use super::files::PLANNED;
use super::manifest::{Manifest, write_manifest};
use super::runner::{self, is_finished, prepare_cells, run_cells, write_aggregate};
use super::{Cell, DerivedValue, Plan, SweepError, SweepOptions, derive};
use crate::aggregate::GroupAggregate;

/// The plan of the sweep whose outputs are in `dir`, read back from its `manifest.json` and the
/// cells' scenes (the scenes of cells that wait for a derived value are those before it).
pub fn open(dir: &Path) -> Result<Plan, SweepError> {
    let manifest_path = dir.join("manifest.json");
    let text = fs::read_to_string(&manifest_path).map_err(|e| {
        SweepError::Output(match e.kind() {
            std::io::ErrorKind::NotFound => format!(
                "{}: not a sweep's output directory (it has no manifest.json; `fleet sweep SWEEP.ron` writes one before any cell runs)",
                dir.display()
            ),
            _ => format!("{}: {e}", manifest_path.display()),
        })
    })?;
    let manifest: Manifest = serde_json::from_str(&text)
        .map_err(|e| SweepError::Output(format!("{}: not a sweep manifest: {e}", manifest_path.display())))?;
    let group_of = |label: &str| {
        manifest.groups.iter().position(|g| g == label).ok_or_else(|| {
            SweepError::Output(format!("{}: names no group \"{label}\"", manifest_path.display()))
        })
    };
    let mut derived = Vec::with_capacity(manifest.derived.len());
    for d in &manifest.derived {
        derived.push(DerivedValue {
            group: group_of(&d.group)?,
            path: d.path.clone(),
            from_group: group_of(&d.from)?,
            metric: d.metric.clone(),
            add: d.add,
            base: d.base,
            value: d.value,
        });
    }
    if derived.iter().any(|d| d.value.is_some()) && derived.iter().any(|d| d.value.is_none()) {
        return Err(SweepError::Output(format!(
            "{}: some derived values are set and others not; rerun the sweep from its file to derive them again",
            manifest_path.display()
        )));
    }
    let mut cells = Vec::with_capacity(manifest.cells.len());
    for c in &manifest.cells {
        let group = c.group;
        if group >= manifest.groups.len() {
            return Err(SweepError::Output(format!(
                "{}: cell {} is in group {group}, of {} groups",
                manifest_path.display(),
                c.id,
                manifest.groups.len()
            )));
        }
        let assignments: Vec<String> = derived
            .iter()
            .filter(|d| d.group == group)
            .filter_map(|d| d.value.map(|v| format!("{}={v}", d.path)))
            .collect();
        let planned = planned_path(dir, &c.id);
        let scene = if planned.is_file() {
            fleet_driver::scene::load(&planned, &assignments)
        } else {
            // Written before `scenes/` was: the cell's own record.
            fleet_driver::scene::load(&dir.join("cells").join(&c.id).join("scene.ron"), &[])
        }
        .map_err(|e| SweepError::Output(format!("cell {}: {e}", c.id)))?;
        cells.push(Cell { id: c.id.clone(), group, seed: c.seed, overrides: c.overrides.clone(), scene });
    }
    Ok(Plan {
        name: manifest.sweep,
        source: manifest.source,
        groups: manifest.groups,
        cells,
        derived,
        slurm: manifest.slurm,
        claims: manifest.claims,
        signals: manifest.signals,
    })
}

fn planned_path(dir: &Path, id: &str) -> std::path::PathBuf {
    dir.join(PLANNED).join(format!("{id}.ron"))
}

/// The index of the cell `arg` names: its index in the manifest (from 0) or its id.
pub fn cell_index(plan: &Plan, arg: &str) -> Result<usize, SweepError> {
    let found = match arg.parse::<usize>() {
        Ok(i) => (i < plan.cells.len()).then_some(i),
        Err(_) => plan.cells.iter().position(|c| c.id == arg),
    };
    found.ok_or_else(|| {
        SweepError::Output(format!(
            "the sweep `{}` has no cell {arg}: its {} cells are 0 to {} (or their ids, as in manifest.json)",
            plan.name,
            plan.cells.len(),
            plan.cells.len().saturating_sub(1)
        ))
    })
}

/// What running cells of a directory did.
#[derive(Clone, Debug)]
pub struct CellsReport {
    /// The cells asked for that had finished before, left as they were.
    pub skipped: Vec<String>,
    /// The cells run (resumed from their saved state where they had stopped midway).
    pub ran: Vec<String>,
}

/// Runs the cells `cells` (indices) of the sweep in `dir`, each at most once: a finished cell is
/// left as it is, one stopped midway resumes from its saved state, and only the cells' own
/// directories are written — but for the derived values, which the first cell that needs them
/// computes from the reference cells (all finished) and writes into `manifest.json`.
pub fn run_cells_in(dir: &Path, cells: &[usize], options: &SweepOptions) -> Result<CellsReport, SweepError> {
    let mut plan = open(dir)?;
    let cells_dir = dir.join("cells");
    let waiting = |plan: &Plan, group| plan.derived.iter().any(|d| d.group == group && d.value.is_none());
    if cells.iter().any(|&i| waiting(&plan, plan.cells[i].group)) {
        derive_in(&mut plan, dir)?;
    }
    let pending = prepare_cells(&plan, cells, &cells_dir)?;
    let (ran, skipped): (Vec<usize>, Vec<usize>) = cells.iter().partition(|i| pending.contains(i));
    let failed = run_cells(&plan, &pending, &cells_dir, options, 0);
    if !failed.is_empty() {
        return Err(SweepError::Cells { ran: pending.len(), failed });
    }
    let ids = |list: Vec<usize>| list.into_iter().map(|i| plan.cells[i].id.clone()).collect();
    Ok(CellsReport { skipped: ids(skipped), ran: ids(ran) })
}

/// Computes the derived values from the reference cells, which must all have finished, and
/// writes them into `manifest.json` (atomically: every cell that derives them gets the same).
fn derive_in(plan: &mut Plan, dir: &Path) -> Result<(), SweepError> {
    let cells_dir = dir.join("cells");
    let unfinished: Vec<&str> = plan
        .cells
        .iter()
        .filter(|c| plan.is_reference(c.group) && !is_finished(c, &cells_dir))
        .map(|c| c.id.as_str())
        .collect();
    if !unfinished.is_empty() {
        let from: Vec<&str> = plan.derived.iter().map(|d| plan.groups[d.from_group].as_str()).collect();
        return Err(SweepError::Output(format!(
            "values of this cell are derived from \"{}\", whose cells have not all finished: {} (run them first; `--engine slurm` makes this cell's task wait for them)",
            from.join("\", \""),
            unfinished.join(", ")
        )));
    }
    derive::derive_with(plan, &cells_dir, |cell, assignments| {
        fleet_driver::scene::load(&planned_path(dir, &cell.id), assignments)
    })?;
    write_manifest(plan, dir)
}

/// What [`collect`] aggregated.
#[derive(Clone, Debug)]
pub struct CollectReport {
    /// The groups' aggregates (groups without a finished cell are left out).
    pub groups: Vec<GroupAggregate>,
    /// The files written by the plot.
    pub plots: Vec<std::path::PathBuf>,
    /// Cells aggregated.
    pub collected: usize,
    /// The cells not finished, left out.
    pub missing: Vec<String>,
}

/// Writes `aggregate.csv`, `summary.md` and the plots of the finished cells of the sweep in
/// `dir`: for the same finished cells, the same bytes as the local engine writes.
pub fn collect(dir: &Path) -> Result<CollectReport, SweepError> {
    let plan = open(dir)?;
    let cells_dir = dir.join("cells");
    let (done, missing): (Vec<&Cell>, Vec<&Cell>) =
        plan.cells.iter().partition(|c| is_finished(c, &cells_dir));
    if done.is_empty() {
        return Err(SweepError::Output(format!(
            "{}: none of its {} cells has finished yet: nothing to collect",
            dir.display(),
            plan.cells.len()
        )));
    }
    // The plan of the finished cells alone, groups without one left out.
    let kept: Vec<usize> = (0..plan.groups.len()).filter(|&g| done.iter().any(|c| c.group == g)).collect();
    let finished = Plan {
        name: plan.name.clone(),
        source: plan.source.clone(),
        groups: kept.iter().map(|&g| plan.groups[g].clone()).collect(),
        cells: done
            .iter()
            .map(|c| Cell {
                group: kept.iter().position(|&g| g == c.group).expect("invariant: kept has every done group"),
                ..(*c).clone()
            })
            .collect(),
        derived: Vec::new(),
        slurm: plan.slurm.clone(),
        claims: plan.claims.clone(),
        signals: plan.signals,
    };
    let (groups, plots) = write_aggregate(&finished, dir)?;
    Ok(CollectReport {
        groups,
        plots,
        collected: done.len(),
        missing: missing.iter().map(|c| c.id.clone()).collect(),
    })
}

/// Whether each cell of `plan` has finished in `dir`.
pub fn finished(plan: &Plan, dir: &Path) -> Vec<bool> {
    let cells_dir = dir.join("cells");
    plan.cells.iter().map(|c| runner::is_finished(c, &cells_dir)).collect()
}
