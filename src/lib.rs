#![doc = include_str!("../README.md")]

// The library's face: a scene, its registry of parts, the app it builds, the command line.
pub mod app;
pub mod cli;
pub mod registry;
pub mod scene;

// The run driver: `fleet run` and what a run writes, resumes from and shares.
pub mod run;

// The tools around runs: sweeps and Slurm, tables, comparisons, evaluation, the scheduler's
// studies, serving people, plots.
pub mod tools;

pub use app::{AppOptions, BuildError, build_app, build_app_with};
pub use run::{human_log, pretrained, provenance, state_file};
pub use scene::{ResolvedScene, Scene};
#[cfg(feature = "plot")]
pub use tools::plot;
#[cfg(feature = "remote")]
pub use tools::robots;
#[cfg(feature = "serve")]
pub use tools::serve;
pub use tools::{aggregate, compare, eval, results, schedule, signals, sweep};
