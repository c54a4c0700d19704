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
//! ([`fleet_driver::run::Progress::Lines`]).

use std::fmt;
use std::path::{Path, PathBuf};

mod derive;
mod dir;
mod files;
mod manifest;
mod plan;
mod progress;
mod runner;
pub mod slurm;
mod verify;

pub use derive::{Derive, DerivedValue};
pub use dir::{CellsReport, CollectReport, cell_index, collect, finished, open, run_cells_in};
pub(crate) use files::write_if_changed;
pub use manifest::{Manifest, ManifestCell, ManifestDerived};
pub use plan::{Axis, Cell, Plan, Preset, SweepFile, plan, plan_with};
pub use runner::{SweepOptions, SweepReport, aggregate_plan, default_dir, prepare, run};
pub use verify::{
    CellCheck, DERIVED_FILES, DerivedCheck, VerifyOptions, VerifyReport, first_difference, verify,
};

use fleet_driver::run::RunError;
use fleet_framework::scene::SceneError;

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
