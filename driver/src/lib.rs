//! fleet's scenes and run driver: what a program that runs fleets embeds.
//!
//! A scene goes from its file to a running app here: [`scene`] reads and resolves it (the types
//! and rules of a scene file, with the built-in parts of [`registry`]), [`app`] builds the bevy
//! app of the Fleet-DAgger step, and [`run`] drives it: `fleet run`'s outputs, their resumption,
//! the pretrained policy a sweep shares, each run's provenance. [`eval`] evaluates a policy
//! without humans. The `fleet` command line (`fleet::cli`) and the study tools
//! (`fleet-studies`) stand on this crate.

pub mod app;
pub mod eval;
pub mod registry;
pub mod run;
pub mod scene;

pub use app::{AppOptions, BuildError, build_app, build_app_with};
pub use scene::{ResolvedScene, Scene};
