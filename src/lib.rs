#![doc = include_str!("../README.md")]

// The `fleet` command line: one module a subcommand, over the crates that do the work — scenes
// and runs (`fleet-driver`), the study tools (`fleet-studies`), the corrective application's
// studies (`fleet-schedule`) and the servers for people in browsers (`fleet-servers`).
pub mod cli;

/// The built-in parts that [`cli::main_with`] takes a registry of (`fleet_driver::registry`).
pub use fleet_driver::registry;
