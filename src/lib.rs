#![doc = include_str!("../README.md")]

pub mod app;
pub mod eval;
pub mod run;
pub mod scene;
pub mod schedule;

pub use app::{AppOptions, BuildError, build_app, build_app_with};
pub use scene::{ResolvedScene, Scene};
