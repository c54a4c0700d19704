//! fleet's study tools, each behind a `fleet` subcommand: sweeps of many runs, on the cores or as
//! Slurm job arrays, resumed and verified ([`sweep`]); their tables and comparisons ([`results`],
//! [`aggregate`], [`compare`]); how well the priority signals predict what they stand for
//! ([`signals`]); and figures ([`plot`], feature `plot`: plotters). They read and run scenes
//! through `fleet-driver`.

pub mod aggregate;
pub mod compare;
#[cfg(feature = "plot")]
pub mod plot;
pub mod results;
pub mod signals;
pub mod sweep;
pub mod table;
