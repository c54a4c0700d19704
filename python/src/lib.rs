//! `fleet._fleet`: the Rust side of the Python package `fleet` (`python/fleet/`). The package's
//! own modules wrap these functions; see the README's "From Python" for their use.
//!
//! Everything a scene does from Python runs through the same library as the command line
//! (`fleet_driver::scene`, `fleet_driver::run`, `fleet_driver::eval`, `fleet_studies::sweep`), so a run from Python writes the
//! same bytes as `fleet run`. Python environments and agents are registered as `Python`
//! (`environment.rs`, `agent.rs`); the objects a call is given live in `given.rs` for its duration.

mod agent;
mod allocate;
mod environment;
mod given;
mod stop;
mod tables;

use std::path::PathBuf;

use fleet_driver::run::{Progress, RunError, RunOptions};
use fleet_framework::Registry;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};

// The learners allocate and free large tensors every step (see the `fleet` binary's allocator).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

// Named as the package exports them (`fleet.SceneError` in a traceback, not the extension's
// module).
pyo3::create_exception!(
    fleet,
    FleetError,
    PyException,
    "What the fleet refuses or fails at: a run that cannot start or finish, a sweep, a file."
);
pyo3::create_exception!(
    fleet,
    SceneError,
    FleetError,
    "A scene or an override that is not valid: `file`, `line`, `column` and `field` say where \
     (each None where it does not apply), `reason` what is wrong."
);

/// The registry of the package: the command line's parts and the `Python` environment and agent.
fn registry() -> Registry {
    let mut registry = fleet::registry::builtin();
    registry.environment::<environment::PythonEnvironment>().agent::<agent::PythonAgent>();
    registry
}

/// A scene error as `fleet.SceneError`, with where it is.
fn scene_error(py: Python<'_>, e: &fleet_framework::scene::SceneError) -> PyErr {
    use fleet_framework::scene::SceneError as E;
    // An override is named as the caller wrote it, an entry of `overrides`, not as `--set`.
    let text = match e {
        E::Override { assignment, field, message } => {
            let path = assignment.split(" --set ").map(|a| a.split_once('=').map_or(a, |(p, _)| p).trim());
            let named: Vec<String> = path.map(|p| format!("overrides[{p:?}]")).collect();
            let field = if field.is_empty() { String::new() } else { format!("field `{field}`: ") };
            format!("{}: {field}{message}", named.join(", "))
        }
        other => other.to_string(),
    };
    let err = SceneError::new_err(text);
    let value = err.value(py);
    let (file, line, column, field, reason): (
        Option<String>,
        Option<usize>,
        Option<usize>,
        Option<&str>,
        &str,
    ) = match e {
        E::Read { path, reason } => (Some(path.display().to_string()), None, None, None, reason),
        E::Parse { path, line, column, field, message } => {
            (Some(path.display().to_string()), Some(*line), Some(*column), Some(field), message)
        }
        E::Override { field, message, .. } => (None, None, None, Some(field), message),
        E::Invalid { path, field, message } => {
            (Some(path.display().to_string()), None, None, Some(field), message)
        }
    };
    let _ = value.setattr("file", file);
    let _ = value.setattr("line", line);
    let _ = value.setattr("column", column);
    let _ = value.setattr("field", field);
    let _ = value.setattr("reason", reason);
    err
}

/// The error a call ends with: the exception a Python callback raised, when one did (the cause
/// of whatever the fleet then reports), or the fleet's own as `FleetError`.
fn failure(_py: Python<'_>, error: impl std::fmt::Display) -> PyErr {
    match given::take_raised() {
        Some(raised) => raised,
        None => FleetError::new_err(error.to_string()),
    }
}

fn set_list(
    overrides: Option<Vec<String>>,
    seed: Option<u64>,
    steps: Option<u64>,
    steps_path: &str,
) -> Vec<String> {
    // In the command line's order: `--set`s, then `--seed`, then `--steps`.
    let mut set = overrides.unwrap_or_default();
    set.extend(seed.map(|s| format!("seed={s}")));
    set.extend(steps.map(|t| format!("{steps_path}={t}")));
    set
}

/// Loads and checks a scene with the objects given.
fn load(py: Python<'_>, scene: &std::path::Path, set: &[String]) -> PyResult<fleet_driver::ResolvedScene> {
    fleet_driver::scene::load(scene, set).map_err(|e| match given::take_raised() {
        Some(raised) => raised,
        None => scene_error(py, &e),
    })
}

fn objects(environment: Option<(String, Py<PyAny>)>, agent: Option<(String, Py<PyAny>)>) -> given::Given {
    given::Given { environment, agent }
}

/// Runs a scene as `fleet run` does; returns the summary's values.
#[pyfunction]
#[pyo3(signature = (scene, overrides, seed, steps, out, trace, signals, force, resume, quiet, environment, agent))]
#[allow(clippy::too_many_arguments)]
fn run(
    py: Python<'_>,
    scene: PathBuf,
    overrides: Option<Vec<String>>,
    seed: Option<u64>,
    steps: Option<u64>,
    out: Option<PathBuf>,
    trace: bool,
    signals: bool,
    force: bool,
    resume: bool,
    quiet: bool,
    environment: Option<(String, Py<PyAny>)>,
    agent: Option<(String, Py<PyAny>)>,
) -> PyResult<Py<PyDict>> {
    let set = set_list(overrides, seed, steps, "fleet.steps");
    registry().scope(|| {
        given::with(objects(environment, agent), || {
            let resolved = load(py, &scene, &set)?;
            for warning in fleet_driver::scene::warnings(&resolved) {
                eprintln!("warning: {}: {warning}", scene.display());
            }
            let options = RunOptions {
                out,
                trace,
                signals,
                progress: if quiet { Progress::Quiet } else { Progress::Auto },
                force,
                resume,
                pretrained: None,
            };
            // Other Python threads run meanwhile; the parts' callbacks take the interpreter back
            // for each call.
            let result = py.detach(|| fleet_driver::run::run_with(&resolved, &options, stop::install));
            let summary = match result {
                Ok(summary) => summary,
                Err(RunError::Build { error, .. }) if given::has_raised() => return Err(failure(py, error)),
                Err(e) => return Err(failure(py, e)),
            };
            if !quiet {
                eprint!("{}", fleet_driver::run::summary_table(&summary));
            }
            let text = std::fs::read_to_string(summary.dir.join("summary.json")).map_err(|e| {
                FleetError::new_err(format!("{}: {e}", summary.dir.join("summary.json").display()))
            })?;
            let parsed = py.import("json")?.call_method1("loads", (text,))?;
            let d = parsed.cast::<PyDict>()?.clone();
            d.set_item("dir", summary.dir.display().to_string())?;
            Ok(d.unbind())
        })
    })
}

/// Checks a scene as `fleet check` does; returns its resolved text (`fleet check --print`).
#[pyfunction]
#[pyo3(signature = (scene, overrides, environment, agent))]
fn check(
    py: Python<'_>,
    scene: PathBuf,
    overrides: Option<Vec<String>>,
    environment: Option<(String, Py<PyAny>)>,
    agent: Option<(String, Py<PyAny>)>,
) -> PyResult<(String, Vec<String>)> {
    let set = overrides.unwrap_or_default();
    registry().scope(|| {
        given::with(objects(environment, agent), || {
            let resolved = load(py, &scene, &set)?;
            Ok((resolved.to_ron(), fleet_driver::scene::warnings(&resolved)))
        })
    })
}

/// Rolls a policy out as `fleet eval` does; returns the report's values.
#[pyfunction]
#[pyo3(signature = (scene, policy, episodes, checkpoint, overrides, environment, agent))]
#[expect(
    clippy::too_many_arguments,
    reason = "the Python function's arguments, each a keyword of `fleet.eval`"
)]
fn eval(
    py: Python<'_>,
    scene: PathBuf,
    policy: &str,
    episodes: usize,
    checkpoint: Option<PathBuf>,
    overrides: Option<Vec<String>>,
    environment: Option<(String, Py<PyAny>)>,
    agent: Option<(String, Py<PyAny>)>,
) -> PyResult<Py<PyDict>> {
    let policy = match policy {
        "supervisor" => fleet_driver::eval::EvalPolicy::Supervisor,
        "agent" => fleet_driver::eval::EvalPolicy::Agent,
        other => {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "policy: \"supervisor\" or \"agent\", not {other:?}"
            )));
        }
    };
    if episodes == 0 {
        return Err(pyo3::exceptions::PyValueError::new_err("episodes: at least 1"));
    }
    let set = overrides.unwrap_or_default();
    registry().scope(|| {
        given::with(objects(environment, agent), || {
            let resolved = load(py, &scene, &set)?;
            let evaluated = fleet_driver::eval::evaluated_environment(&resolved.scene);
            if evaluated.name() == "Spaces" {
                return Err(FleetError::new_err(format!(
                    "{}: environment.task: the robots' task is Spaces, which nothing here simulates: there is nothing to evaluate a policy on",
                    scene.display()
                )));
            }
            if evaluated.name() == "Python" && episodes > resolved.scene.fleet.robots {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "episodes: at most the Python environment's {} robots (one episode each, side by side)",
                    resolved.scene.fleet.robots
                )));
            }
            let loaded = checkpoint
                .as_ref()
                .map(|dir| fleet_driver::eval::load_agent(&resolved, dir))
                .transpose()
                .map_err(|e| failure(py, e))?;
            let report = fleet_driver::eval::evaluate(&resolved, policy, episodes, loaded);
            if let Some(raised) = given::take_raised() {
                return Err(raised);
            }
            let d = PyDict::new(py);
            d.set_item("episodes", report.episodes)?;
            d.set_item("successes", report.successes)?;
            d.set_item("success_rate", report.success_rate())?;
            d.set_item("mean_return", report.mean_return)?;
            d.set_item("violations", report.violations)?;
            Ok(d.unbind())
        })
    })
}

/// Runs a sweep as `fleet sweep` does, its cells by `program` (the package's `fleet` command).
#[pyfunction]
#[pyo3(signature = (sweep, overrides, jobs, out, force, quiet, program))]
#[allow(clippy::too_many_arguments)]
fn sweep(
    py: Python<'_>,
    sweep: PathBuf,
    overrides: Option<Vec<String>>,
    jobs: Option<usize>,
    out: Option<PathBuf>,
    force: bool,
    quiet: bool,
    program: PathBuf,
) -> PyResult<Py<PyDict>> {
    let set = overrides.unwrap_or_default();
    let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        return Err(pyo3::exceptions::PyValueError::new_err("jobs: at least 1"));
    }
    registry().scope(|| {
        let plan = fleet_studies::sweep::plan_with(&sweep, &set).map_err(|e| failure(py, e))?;
        let options = fleet_studies::sweep::SweepOptions {
            out,
            jobs,
            program,
            progress: if quiet { Progress::Quiet } else { Progress::Auto },
            force,
        };
        // The cells are processes of their own: nothing here needs Python while they run.
        let report = py.detach(|| fleet_studies::sweep::run(&plan, &options)).map_err(|e| failure(py, e))?;
        let d = PyDict::new(py);
        d.set_item("dir", report.dir.display().to_string())?;
        d.set_item("ran", report.ran)?;
        d.set_item("skipped", report.skipped)?;
        d.set_item("summary", fleet_studies::aggregate::summary_markdown(&report.groups))?;
        Ok(d.unbind())
    })
}

/// The command line itself, on `args` (the program's name first): the package's `fleet` command.
#[pyfunction]
fn main(py: Python<'_>, args: Vec<String>, program: PathBuf) -> u8 {
    let args = args.into_iter().map(std::ffi::OsString::from).collect();
    // The command line answers with an exit status; its errors are printed as `fleet`'s are.
    py.detach(|| fleet::cli::main_from(registry(), args, program))
}

#[pymodule]
fn _fleet(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FleetError", m.py().get_type::<FleetError>())?;
    m.add("SceneError", m.py().get_type::<SceneError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(check, m)?)?;
    m.add_function(wrap_pyfunction!(eval, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(main, m)?)?;
    m.add_function(wrap_pyfunction!(tables::export, m)?)?;
    m.add_function(wrap_pyfunction!(allocate::allocate, m)?)?;
    m.add_class::<allocate::Priority>()?;
    Ok(())
}
