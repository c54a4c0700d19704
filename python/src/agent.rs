//! `agent: Python((name: …))`: the fleet's policy written in Python (NumPy, PyTorch, …), called
//! from the fleet's step with one batch for all robots.
//!
//! The protocol (`fleet.Agent`), with NumPy arrays (robot `i` is row `i`):
//! - `act(observations)` → actions, `N × a` (a discrete action is its index);
//! - `estimate(observations, actions)` → a dict with any of `"uncertainty"`, `"risk"`,
//!   `"goal_risk"` (`N` values each; the others are 0), for the priority function; optional;
//! - `observe(step)`: the step's transitions — a dict of `robots`, `teleop`, `constraint`,
//!   `success`, `done` (one entry per robot that moved) and the whole fleet's `observations`,
//!   `actions` (executed: the supervisor's under teleoperation) and `next_observations`; the
//!   human-labelled pairs (teleop true) are the dataset D; optional;
//! - `train(t)` → the gradient steps taken after fleet step `t` (or None); optional;
//! - `pretrain(observations, actions)`: the environment's offline demonstrations, when the scene
//!   asks for some (`demonstrations: K`); optional.

use fleet_framework::prelude::*;
use fleet_framework::{AgentContext, ConfigError, NamedAgent, SceneContext, StepView, TrainReport};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use serde::{Deserialize, Serialize};

use crate::environment::read_rows;
use crate::given;

/// `Python((name: "…", demonstrations: K))`: the agent object given to the call.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PythonAgentConfig {
    /// The object's `name`.
    pub name: String,
    /// Offline demonstrations of the environment's supervisor handed to `pretrain` before the
    /// run (0: none).
    #[serde(default)]
    pub demonstrations: usize,
}

/// The fleet's agent, in Python.
pub struct PythonAgent {
    object: Py<PyAny>,
    action_dims: usize,
    has: Has,
}

/// Which optional methods the object has.
#[derive(Clone, Copy)]
struct Has {
    estimate: bool,
    observe: bool,
    train: bool,
}

fn batch_array<'py>(py: Python<'py>, batch: &Batch) -> PyResult<Bound<'py, PyAny>> {
    let cols = if batch.rows() == 0 { 0 } else { batch.as_slice().len() / batch.rows() };
    Ok(PyArray1::from_slice(py, batch.as_slice()).reshape([batch.rows(), cols])?.into_any())
}

fn given_object(py: Python<'_>, config: &PythonAgentConfig) -> Result<Py<PyAny>, ConfigError> {
    match given::agent(py) {
        None => Err(ConfigError::new(
            "name",
            "a Python agent is given to the call that runs the scene: fleet.run(scene, agent=…) from Python",
        )),
        Some((name, _)) if name != config.name => Err(ConfigError::new(
            "name",
            format!("the scene names \"{}\", the agent given is \"{name}\"", config.name),
        )),
        Some((_, object)) => Ok(object),
    }
}

impl Agent for PythonAgent {
    fn act(&mut self, observations: &Batch, actions: &mut Batch) {
        let (rows, cols) = (actions.rows(), self.action_dims);
        let result = Python::attach(|py| -> PyResult<()> {
            let answer = self.object.call_method1(py, "act", (batch_array(py, observations)?,))?;
            read_rows(py, answer.bind(py), rows, cols, "act()", actions.as_mut_slice())
        });
        if let Err(e) = result {
            given::raise(e);
        }
    }

    fn estimate(&mut self, observations: &Batch, actions: &Batch, metrics: &mut [RobotMetrics]) {
        if !self.has.estimate {
            return;
        }
        let n = metrics.len();
        let result = Python::attach(|py| -> PyResult<()> {
            let answer = self.object.call_method1(
                py,
                "estimate",
                (batch_array(py, observations)?, batch_array(py, actions)?),
            )?;
            let answer = answer.bind(py).cast::<PyDict>()?.clone();
            for key in ["uncertainty", "risk", "goal_risk"] {
                let Some(values) = answer.get_item(key)? else { continue };
                let mut read = vec![0.0f32; n];
                read_rows(py, &values, n, 1, &format!("estimate()[\"{key}\"]"), &mut read)?;
                for (m, v) in metrics.iter_mut().zip(read) {
                    match key {
                        "uncertainty" => m.uncertainty = v,
                        "risk" => m.risk = v,
                        _ => m.goal_risk = v,
                    }
                }
            }
            Ok(())
        });
        if let Err(e) = result {
            given::raise(e);
        }
    }

    fn observe_step(&mut self, step: StepView<'_>) {
        if !self.has.observe {
            return;
        }
        let result = Python::attach(|py| -> PyResult<()> {
            let t = step.transitions;
            let d = PyDict::new(py);
            d.set_item("robots", PyArray1::from_iter(py, t.robots.iter().map(|&r| r as u64)))?;
            d.set_item("teleop", PyArray1::from_slice(py, &t.teleop))?;
            d.set_item("constraint", PyArray1::from_slice(py, &t.constraint))?;
            d.set_item("success", PyArray1::from_slice(py, &t.success))?;
            d.set_item("done", PyArray1::from_slice(py, &t.done))?;
            d.set_item("observations", batch_array(py, step.observations)?)?;
            d.set_item("actions", batch_array(py, step.actions)?)?;
            d.set_item("next_observations", batch_array(py, step.next_observations)?)?;
            self.object.call_method1(py, "observe", (d,))?;
            Ok(())
        });
        if let Err(e) = result {
            given::raise(e);
        }
    }

    fn train(&mut self, t: u64) -> TrainReport {
        if !self.has.train {
            return TrainReport::default();
        }
        let result = Python::attach(|py| -> PyResult<u32> {
            let answer = self.object.call_method1(py, "train", (t,))?;
            Ok(answer.extract::<Option<u32>>(py)?.unwrap_or(0))
        });
        match result {
            Ok(updates) => TrainReport { updates, ..TrainReport::default() },
            Err(e) => {
                given::raise(e);
                TrainReport::default()
            }
        }
    }
}

impl Named<Agents> for PythonAgent {
    const NAME: &'static str = "Python";
    type Config = PythonAgentConfig;

    fn check(config: &Self::Config, _scene: &SceneContext<'_>) -> Result<Self::Config, ConfigError> {
        Python::attach(|py| {
            let object = given_object(py, config)?;
            if !object.bind(py).hasattr("act").unwrap_or(false) {
                return Err(ConfigError::new(
                    "name",
                    format!("the agent \"{}\" has no act(observations)", config.name),
                ));
            }
            if config.demonstrations > 0 && !object.bind(py).hasattr("pretrain").unwrap_or(false) {
                return Err(ConfigError::new(
                    "demonstrations",
                    format!(
                        "the agent \"{}\" has no pretrain(observations, actions) to take them",
                        config.name
                    ),
                ));
            }
            Ok(config.clone())
        })
    }
}

impl NamedAgent for PythonAgent {
    fn from_config(config: &Self::Config, context: AgentContext<'_>) -> Result<Self, ConfigError> {
        let spaces = context.environment.spaces();
        Python::attach(|py| {
            let object = given_object(py, config)?;
            let bound = object.bind(py);
            let has = |name: &str| bound.hasattr(name).unwrap_or(false);
            let has = Has { estimate: has("estimate"), observe: has("observe"), train: has("train") };
            if config.demonstrations > 0 && context.pretrain {
                let mut rng = fleet_framework::rng::stream(context.seed, "python-agent-demonstrations");
                let demonstrations = context.offline.demonstrations(config.demonstrations, &mut rng);
                let (d, a) = (spaces.observation_dims, spaces.action.dims());
                let observations: Vec<f32> =
                    demonstrations.iter().flat_map(|t| t.observation.iter().copied()).collect();
                let actions: Vec<f32> =
                    demonstrations.iter().flat_map(|t| t.action.iter().copied()).collect();
                let n = demonstrations.len();
                let call = || -> PyResult<()> {
                    let o = PyArray1::from_vec(py, observations).reshape([n, d])?;
                    let a = PyArray1::from_vec(py, actions).reshape([n, a])?;
                    bound.call_method1("pretrain", (o, a))?;
                    Ok(())
                };
                call().map_err(|e| ConfigError::new("demonstrations", format!("pretrain() raised: {e}")))?;
            }
            Ok(PythonAgent { object: object.clone_ref(py), action_dims: spaces.action.dims(), has })
        })
    }
}
