//! `manifest.json`: what a sweep's output directory holds, cell by cell, and the values derived
//! from other groups; written before any cell runs, so any engine can run one cell alone.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::files::write_if_changed;
use super::plan::SlurmResources;
use super::{Plan, SweepError};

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
    /// What each task asks of a Slurm cluster, from the sweep file.
    #[serde(default, skip_serializing_if = "SlurmResources::is_empty")]
    pub slurm: SlurmResources,
    /// The claims the sweep tests, from the sweep file.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub claims: Vec<crate::compare::Claim>,
    /// Whether every cell records its signals, from the sweep file.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub signals: bool,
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
            slurm: self.slurm.clone(),
            claims: self.claims.clone(),
            signals: self.signals,
        }
    }
}

pub(super) fn write_manifest(plan: &Plan, dir: &Path) -> Result<(), SweepError> {
    let manifest =
        serde_json::to_string_pretty(&plan.manifest()).expect("invariant: the manifest serializes");
    write_if_changed(&dir.join("manifest.json"), &format!("{manifest}\n"))
}
