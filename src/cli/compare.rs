//! `fleet compare`: groups compared at one step, a sweep's claims read, sessions paired, or one
//! verdict across studies.

use std::path::PathBuf;

use super::*;

#[derive(clap::Args)]
pub(super) struct CompareArgs {
    /// Sweep output directories or run directories.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// A metric to compare (repeatable) [default: successes, violations, hard_resets, idle_time, rohe].
    #[arg(long)]
    metric: Vec<String>,
    /// The step to compare at [default: the last step every run reached].
    #[arg(long)]
    at: Option<u64>,
    /// Read the claims of this sweep file [default: those in DIR/manifest.json].
    #[arg(long)]
    claims: Option<PathBuf>,
    /// Where compare.md, compare.json and claims.json go [default: the first DIR] (with
    /// --across: across.md, across.json and the profiles' pictures [default: ./across]).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace a comparison already in --out that was made from other folders (a folder's own
    /// comparison, `fleet compare DIR`, is written again without it).
    #[arg(long)]
    force: bool,
    /// The seed of the bootstrap's draws (where the runs are too many to enumerate).
    #[arg(long, value_name = "S", default_value_t = 1)]
    bootstrap_seed: u64,
    /// The former name of --bootstrap-seed (one release more).
    #[arg(long, value_name = "S", hide = true)]
    seed: Option<u64>,
    /// Print nothing but errors.
    #[arg(short, long)]
    quiet: bool,
    /// Compute nothing: print the claims of each DIR's claims.json (written by an earlier
    /// `fleet compare DIR`) as one table, a column per study.
    #[arg(long, conflicts_with_all = ["metric", "at", "claims", "out", "force"])]
    table: bool,
    /// One verdict over the studies, each DIR a task: per-task normalized scores (0 = the
    /// task's worst group, 1 = its best), their IQM with stratified bootstrap
    /// intervals, probabilities of improvement and performance profiles; writes across.md,
    /// across.json, across.svg and across.png into --out [default: ./across].
    #[arg(long, conflicts_with_all = ["at", "claims", "table"])]
    across: bool,
}

pub(super) fn run(args: CompareArgs) -> anyhow::Result<()> {
    match args {
        CompareArgs { dirs, table: true, .. } => {
            outln!("{}", fleet_studies::compare::glance(&dirs)?.trim_end())
        }
        CompareArgs { seed: Some(seed), bootstrap_seed, .. }
            if bootstrap_seed != 1 && bootstrap_seed != seed =>
        {
            anyhow::bail!(
                "--seed {seed} and --bootstrap-seed {bootstrap_seed}: give one (--seed is the former name of --bootstrap-seed)"
            )
        }
        CompareArgs { dirs, metric, out, force, seed, bootstrap_seed, quiet, across: true, .. } => {
            let seed = former_bootstrap_seed(seed, bootstrap_seed);
            let metrics = if metric.is_empty() { vec!["successes".to_owned()] } else { metric };
            let out = out.unwrap_or_else(|| PathBuf::from("across"));
            refuse_replacing(&out, &[], &["across.md", "across.json", "across.svg", "across.png"], force)?;
            let (_, text, written) = fleet_studies::compare::across::run(&dirs, &metrics, seed, &out)?;
            if !quiet {
                outln!("{}", text.trim_end());
                for file in &written {
                    outln!("{}", file.display());
                }
            }
        }
        CompareArgs { dirs, out, force, quiet, metric, at, claims, table: false, .. }
            if !fleet_studies::compare::paired::session_dirs(&dirs).is_empty() =>
        {
            let given: Vec<&str> = [
                (!metric.is_empty()).then_some("--metric"),
                at.is_some().then_some("--at"),
                claims.is_some().then_some("--claims"),
            ]
            .into_iter()
            .flatten()
            .collect();
            anyhow::ensure!(
                given.is_empty(),
                "{} {} not apply to session folders: they are compared by their sessions' own measures, each participant's conditions paired (study.md says which); {} for sweep outputs and runs",
                given.join(", "),
                if given.len() == 1 { "does" } else { "do" },
                if given.len() == 1 { "it is" } else { "they are" }
            );
            let target = out.clone().unwrap_or_else(|| fleet_studies::compare::paired::default_out(&dirs));
            refuse_replacing(&target, &dirs, &["study.md", "study.json"], force)?;
            let (written, markdown) = fleet_studies::compare::paired::run(&dirs, out)?;
            if !quiet {
                outln!("{}", markdown.trim_end());
                for file in &written {
                    outln!("{}", file.display());
                }
            }
        }
        CompareArgs {
            dirs,
            metric,
            at,
            claims,
            out,
            force,
            seed,
            bootstrap_seed,
            quiet,
            table: false,
            across: false,
        } => {
            let seed = former_bootstrap_seed(seed, bootstrap_seed);
            let target = out.clone().unwrap_or_else(|| dirs[0].clone());
            refuse_replacing(&target, &dirs, &["compare.md", "compare.json", "claims.json"], force)?;
            let options = fleet_studies::compare::CompareOptions {
                dirs,
                metrics: metric,
                at,
                claims,
                out,
                seed,
                present_groups_only: false,
            };
            let report = fleet_studies::compare::run(&options)?;
            if !quiet {
                outln!("{}", report.markdown.trim_end());
                for file in &report.written {
                    outln!("{}", file.display());
                }
            }
        }
    }
    Ok(())
}

/// `fleet compare`'s bootstrap seed, from `--bootstrap-seed` or its former name `--seed` (with a
/// note that names the new one).
fn former_bootstrap_seed(seed: Option<u64>, bootstrap_seed: u64) -> u64 {
    match seed {
        Some(seed) => {
            eprintln!("note: --seed is now --bootstrap-seed here (the old name works for one release more)");
            seed
        }
        None => bootstrap_seed,
    }
}
