//! Values of a sweep's scenes derived from the results of other cells: the paper's budget
//! matching, written once in the sweep file instead of copied by hand.
//!
//! A preset may say that a field of its scenes is the mean of a metric over another preset's
//! cells of the same axis values (all seeds), at the end of their runs:
//!
//! ```ron
//! (name: "Random", allocation: BudgetRandom((budget: 0, std: 0.05)),
//!  derive: [(path: "allocation.budget", from: "C.U.R.")]),
//! (name: "Behavior Cloning", allocation: BehaviorCloning, set: ["agent.online_updates=false"],
//!  derive: [(path: "agent.pretraining.demonstrations", from: "C.U.R.", add: true)]),
//! ```
//!
//! The sweep runs the reference cells first, takes the mean (rounded to a whole number, since the
//! metrics are counts and the fields they feed are counts), and adds `PATH=VALUE` to every
//! dependent cell's overrides, so each dependent cell's `scene.ron` holds the value and runs
//! alone. The values come only from finished cells' `metrics.csv`, so a resumed sweep derives the
//! same values.

use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Cell, Plan, SweepError, io};
use crate::aggregate::{self, RunSeries};
use fleet_driver::scene::ResolvedScene;
use fleet_framework::scene::SceneError;

/// A field of a preset's scenes set from the results of another preset's cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Derive {
    /// The field it sets, by its dotted `--set` path (e.g. `allocation.budget`).
    pub path: String,
    /// The preset whose cells of the same axis values it is derived from.
    pub from: String,
    /// The metric of their last `metrics.csv` row whose mean over seeds it takes.
    #[serde(default = "default_metric")]
    pub metric: String,
    /// Add the mean to the field's value in the scene instead of replacing it (Behavior
    /// Cloning's offline data: the scene's demonstrations plus C.U.R.'s human time).
    #[serde(default)]
    pub add: bool,
}

fn default_metric() -> String {
    "human_actions".into()
}

/// One derived field of one group, as the plan knows it and `manifest.json` records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DerivedValue {
    /// The group whose cells get the value.
    pub group: usize,
    /// The field, by its dotted path.
    pub path: String,
    /// The group whose cells it comes from.
    pub from_group: usize,
    /// The metric averaged.
    pub metric: String,
    /// Whether the mean is added to `base`.
    pub add: bool,
    /// The field's value in the scene before derivation.
    pub base: f64,
    /// The derived value, once the reference cells have finished.
    pub value: Option<f64>,
}

impl DerivedValue {
    /// How the value is made, in words, for `fleet sweep --check`.
    pub fn describe(&self, plan: &Plan) -> String {
        let seeds = plan.cells.iter().filter(|c| c.group == self.from_group).count();
        let source = format!(
            "the mean `{}` of \"{}\" ({seeds} seeds) at the end of its runs",
            self.metric, plan.groups[self.from_group]
        );
        let how = if self.add { format!("{} + {source}", self.base) } else { source };
        let value = self.value.map_or_else(String::new, |v| format!(" = {v}"));
        format!("\"{}\": {} = {how}{value}", plan.groups[self.group], self.path)
    }
}

/// The mean of `metric` in the last row of each finished cell of `group`, in the plan's order.
fn reference_mean(plan: &Plan, cells_dir: &Path, group: usize, metric: &str) -> Result<f64, SweepError> {
    let j = aggregate::metric_index(metric).expect("invariant: checked when planned");
    let mut values = Vec::new();
    for cell in plan.cells.iter().filter(|c| c.group == group) {
        let path = cells_dir.join(&cell.id).join("metrics.csv");
        let text = io(&path, fs::read_to_string(&path))?;
        let series =
            RunSeries::parse(&text).map_err(|m| SweepError::Output(format!("{}: {m}", path.display())))?;
        let value = series.rows.last().and_then(|row| row[j]).ok_or_else(|| {
            SweepError::Output(format!("{}: no `{metric}` in the last row to derive from", path.display()))
        })?;
        values.push(value);
    }
    aggregate::Stat::of(&values)
        .mean
        .ok_or_else(|| SweepError::Output(format!("no cells of \"{}\" to derive from", plan.groups[group])))
}

/// Computes every derived value from the finished reference cells and re-resolves the dependent
/// cells' scenes with it (the `PATH=VALUE` override is appended to their overrides).
pub fn derive(plan: &mut Plan, cells_dir: &Path) -> Result<(), SweepError> {
    derive_with(plan, cells_dir, |cell, _| fleet_driver::scene::load(&cell.scene.path, &cell.overrides))
}

/// [`derive`], with the dependent cells' scenes resolved by `resolve(cell, assignments)`: `cell`
/// with the derived overrides appended, and those overrides alone.
pub(super) fn derive_with(
    plan: &mut Plan,
    cells_dir: &Path,
    resolve: impl Fn(&Cell, &[String]) -> Result<ResolvedScene, SceneError>,
) -> Result<(), SweepError> {
    let mut assignments: Vec<Vec<String>> = vec![Vec::new(); plan.cells.len()];
    for k in 0..plan.derived.len() {
        let d = &plan.derived[k];
        let mean = reference_mean(plan, cells_dir, d.from_group, &d.metric)?;
        let value = if d.add { d.base + mean.round() } else { mean.round() };
        let (group, assignment) = (d.group, format!("{}={value}", d.path));
        plan.derived[k].value = Some(value);
        for (i, cell) in plan.cells.iter_mut().enumerate().filter(|(_, c)| c.group == group) {
            cell.overrides.push(assignment.clone());
            assignments[i].push(assignment.clone());
            cell.scene = resolve(cell, &assignments[i]).map_err(|e| {
                SweepError::Output(format!("cell {}: the derived {assignment} does not fit: {e}", cell.id))
            })?;
        }
    }
    Ok(())
}
