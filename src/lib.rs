#![doc = include_str!("../README.md")]

pub mod app;
pub mod eval;
pub mod run;
pub mod scene;

pub use app::{AppOptions, build_app};
pub use scene::{ResolvedScene, Scene};
