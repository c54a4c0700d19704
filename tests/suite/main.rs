//! The integration tests of `fleet`, one test binary: a module per subject, all linking the
//! library and running the `fleet` binary once (one link of bevy, rapier and candle instead of
//! one per file). `cargo test --test suite MODULE::` runs one subject, e.g. `serve::`.

// The allocator the `fleet` binary uses, so that the library's runs here are timed as its are.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod common;

mod browser;
mod cli;
mod corrective;
mod custom_agent;
mod custom_allocation;
mod custom_environment;
mod custom_sampler;
mod learning;
mod operator;
mod parsers;
mod people;
mod physics;
mod protocol;
mod python;
mod remote;
mod resume;
mod rules;
mod schedule;
mod serve;
mod signals;
mod slurm;
mod study_session;
mod sweep;
