//! The tools around runs, each a `fleet` subcommand: sweeps of many runs, on the cores or as
//! Slurm job arrays ([`sweep`]); their tables and comparisons ([`results`], [`aggregate`],
//! [`compare`]); policy evaluation ([`eval`]); how well the priority signals predict what they stand for
//! ([`signals`]); the corrective scheduler's studies ([`schedule`]);
//! people in browsers ([`serve`], feature `serve`: axum, tokio); simulated robots that join a
//! remote fleet ([`robots`], feature `remote`: zenoh); and figures ([`plot`], feature `plot`:
//! plotters). A program that uses the library may leave the three features out.

pub mod aggregate;
pub mod compare;
pub mod eval;
#[cfg(feature = "plot")]
pub mod plot;
pub mod results;
#[cfg(feature = "remote")]
pub mod robots;
pub mod schedule;
#[cfg(feature = "serve")]
pub mod serve;
pub mod signals;
pub mod sweep;
