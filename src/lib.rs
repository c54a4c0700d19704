#![doc = include_str!("../README.md")]

pub mod aggregate;
pub mod app;
pub mod cli;
pub mod compare;
pub mod eval;
pub mod human_log;
#[cfg(feature = "plot")]
pub mod plot;
pub mod pretrained;
pub mod provenance;
pub mod registry;
pub mod results;
pub mod run;
pub mod scene;
pub mod schedule;
#[cfg(feature = "serve")]
pub mod serve;
pub mod state_file;
pub mod sweep;

pub use app::{AppOptions, BuildError, build_app, build_app_with};
pub use scene::{ResolvedScene, Scene};
