//! `environment: Python((name: …))`: an environment written in Python — a Gymnasium vector
//! environment through `fleet.gym.VectorEnvironment`, or any object with the `fleet.Environment`
//! protocol — stepped by the fleet as its own.
//!
//! The protocol, called with NumPy arrays (robot `i` is row `i`):
//! - `spaces()` → `{"robots": N, "observation_dims": d, "horizon": H, "action": {"low": […],
//!   "high": […]} | {"n": k}}`, once;
//! - `reset(mask, seeds)` → `(observations, constraint)`: resets the robots with `mask[i]`, each
//!   from its seed (`uint64`), and returns every robot's observation (`N × d`, float32) and c(s);
//! - `step(actions, moving)` → `(observations, constraint, reward, success)`: `actions` is
//!   `N × a` float32 (a discrete action is its index); robots with `moving[i]` false are idle in
//!   the fleet (in a constraint state, or being reset): whatever happens to them is ignored, and
//!   they are reset before they move again;
//! - `supervise(i, observation)` → the supervisor's action for robot `i`.
//!
//! Resets are gathered and sent as one call before the fleet next looks at the robots, so a step
//! makes at most two calls into Python. The observations are read out of the returned arrays'
//! memory in one copy (a float32, C-ordered array is not converted).

use std::sync::Mutex;

use fleet_framework::prelude::*;
use fleet_framework::{ConfigError, NamedEnvironment, SceneContext, Transition, roll_out_offline};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::given;

/// `Python((name: "…"))`: the environment object given to the call, which must carry this name
/// (so that a scene's `scene.ron` says what it ran on).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PythonEnvironmentConfig {
    /// The object's `name` (`fleet.gym.VectorEnvironment` takes the Gymnasium id).
    pub name: String,
}

/// An environment whose robots live in a Python object.
pub struct PythonEnvironment {
    object: Py<PyAny>,
    spaces: Spaces,
    horizon: u32,
    /// The robots the fleet uses: the first `robots` of the object's.
    robots: usize,
    /// The object's own number of robots (the rows of every array it takes and gives).
    all: usize,
    state: Mutex<Cache>,
}

/// What the object last returned, and the resets not yet sent.
#[derive(Default)]
struct Cache {
    observations: Vec<f32>,
    constraint: Vec<bool>,
    pending: Vec<bool>,
    seeds: Vec<u64>,
}

impl Cache {
    /// Before anything is known of `robots` robots: every one to be reset, from seeds of `rng`.
    fn fresh(robots: usize, observation_dims: usize, rng: &mut FleetRng) -> Self {
        Cache {
            observations: vec![0.0; robots * observation_dims],
            constraint: vec![false; robots],
            pending: vec![true; robots],
            seeds: (0..robots).map(|_| rng.random::<u32>().into()).collect(),
        }
    }
}

/// What the object's `step` returned, read.
struct Stepped {
    observations: Vec<f32>,
    constraint: Vec<bool>,
    reward: Vec<f64>,
    success: Vec<bool>,
}

/// The object's spaces, as its `spaces()` gives them.
struct Described {
    robots: usize,
    spaces: Spaces,
    horizon: u32,
}

fn describe(py: Python<'_>, object: &Py<PyAny>) -> PyResult<Described> {
    let d = object.call_method0(py, "spaces")?;
    let d = d.bind(py).cast::<PyDict>()?.clone();
    let item = |key: &str| {
        d.get_item(key)?
            .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err(format!("spaces() must give \"{key}\"")))
    };
    let robots: usize = item("robots")?.extract()?;
    let observation_dims: usize = item("observation_dims")?.extract()?;
    let horizon: u32 = item("horizon")?.extract()?;
    let action = item("action")?;
    let action = action.cast::<PyDict>()?;
    let action = match action.get_item("n")? {
        Some(n) => ActionSpace::Discrete { n: n.extract()? },
        None => {
            let low: Vec<f32> = action
                .get_item("low")?
                .ok_or_else(|| {
                    pyo3::exceptions::PyKeyError::new_err("action: \"low\" and \"high\", or \"n\"")
                })?
                .extract()?;
            let high: Vec<f32> = action
                .get_item("high")?
                .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err("action: \"high\""))?
                .extract()?;
            ActionSpace::Continuous { low, high }
        }
    };
    Ok(Described { robots, spaces: Spaces { observation_dims, image: None, action }, horizon })
}

/// Checks what `spaces()` says: a reason, naming the field, for what the fleet cannot use.
fn problem(d: &Described) -> Option<String> {
    if d.robots == 0 {
        return Some("spaces()[\"robots\"] is 0".into());
    }
    if d.spaces.observation_dims == 0 {
        return Some("spaces()[\"observation_dims\"] is 0".into());
    }
    if d.horizon == 0 {
        return Some("spaces()[\"horizon\"] is 0".into());
    }
    match &d.spaces.action {
        ActionSpace::Discrete { n: 0 } => Some("spaces()[\"action\"][\"n\"] is 0".into()),
        ActionSpace::Continuous { low, high } => {
            if low.is_empty() || low.len() != high.len() {
                Some(
                    "spaces()[\"action\"]: \"low\" and \"high\" must have the same length, at least 1".into(),
                )
            } else if low.iter().zip(high).any(|(l, h)| !(l.is_finite() && h.is_finite() && l <= h)) {
                Some("spaces()[\"action\"]: every bound finite, low ≤ high".into())
            } else {
                None
            }
        }
        ActionSpace::Discrete { .. } => None,
    }
}

/// Reads a float32 `rows × cols` array (converting another dtype or layout once, in NumPy).
pub fn read_rows(
    py: Python<'_>,
    value: &Bound<'_, PyAny>,
    rows: usize,
    cols: usize,
    what: &str,
    into: &mut [f32],
) -> PyResult<()> {
    let converted;
    let array = match value.extract::<PyReadonlyArray2<'_, f32>>() {
        Ok(a) if a.is_c_contiguous() => a,
        _ => {
            converted = py.import("numpy")?.call_method1("ascontiguousarray", (value, "float32"))?;
            let converted = converted.call_method1("reshape", ((rows, cols),)).map_err(|e| {
                pyo3::exceptions::PyValueError::new_err(format!(
                    "{what}: expected {rows} × {cols} values: {e}"
                ))
            })?;
            converted.extract::<PyReadonlyArray2<'_, f32>>()?
        }
    };
    if array.shape() != [rows, cols] {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{what}: expected shape ({rows}, {cols}), got {:?}",
            array.shape()
        )));
    }
    into.copy_from_slice(array.as_slice()?);
    Ok(())
}

/// Reads `n` values of type `T` (bool, f64) from an array-like.
fn read_vector<T: numpy::Element + Copy>(
    py: Python<'_>,
    value: &Bound<'_, PyAny>,
    n: usize,
    what: &str,
    dtype: &str,
) -> PyResult<Vec<T>> {
    let array = py.import("numpy")?.call_method1("ascontiguousarray", (value, dtype))?;
    let array = array
        .extract::<PyReadonlyArray1<'_, T>>()
        .map_err(|e| pyo3::exceptions::PyValueError::new_err(format!("{what}: expected {n} values: {e}")))?;
    if array.len() != n {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{what}: expected {n} values, got {}",
            array.len()
        )));
    }
    Ok(array.as_slice()?.to_vec())
}

impl PythonEnvironment {
    fn new(py: Python<'_>, object: Py<PyAny>, robots: usize, rng: &mut FleetRng) -> PyResult<Self> {
        let d = describe(py, &object)?;
        if let Some(problem) = problem(&d) {
            return Err(pyo3::exceptions::PyValueError::new_err(problem));
        }
        let all = d.robots;
        let state = Cache::fresh(all, d.spaces.observation_dims, rng);
        Ok(Self {
            object,
            spaces: d.spaces,
            horizon: d.horizon,
            robots: robots.min(all),
            all,
            state: Mutex::new(state),
        })
    }

    /// Another view of the same object with `robots` robots, every one reset first.
    fn twin(&self, py: Python<'_>, robots: usize, rng: &mut FleetRng) -> Self {
        let state = Cache::fresh(self.all, self.spaces.observation_dims, rng);
        Self {
            object: self.object.clone_ref(py),
            spaces: self.spaces.clone(),
            horizon: self.horizon,
            robots: robots.min(self.all),
            all: self.all,
            state: Mutex::new(state),
        }
    }

    /// Every robot to be reset before it is next looked at, from seeds of `rng`.
    fn reset_all(&self, rng: &mut FleetRng) {
        let mut state = self.lock();
        state.pending.fill(true);
        for s in &mut state.seeds {
            *s = rng.random::<u32>().into();
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Cache> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Sends the resets gathered, if any; an exception is kept for the call and the robots keep
    /// their last values.
    fn flush(&self, state: &mut Cache) {
        if !state.pending.iter().any(|p| *p) {
            return;
        }
        let dims = self.spaces.observation_dims;
        let all = self.all;
        let result = Python::attach(|py| -> PyResult<()> {
            let mask = PyArray1::from_slice(py, &state.pending);
            let seeds = PyArray1::from_slice(py, &state.seeds);
            let answer = self.object.call_method1(py, "reset", (mask, seeds))?;
            let (observations, constraint): (Bound<'_, PyAny>, Bound<'_, PyAny>) =
                answer.bind(py).extract()?;
            read_rows(py, &observations, all, dims, "reset(): observations", &mut state.observations)?;
            state.constraint = read_vector::<bool>(py, &constraint, all, "reset(): constraint", "bool")?;
            Ok(())
        });
        state.pending.fill(false);
        if let Err(e) = result {
            given::raise(e);
        }
    }
}

impl Environment for PythonEnvironment {
    fn spaces(&self) -> Spaces {
        self.spaces.clone()
    }
    fn robots(&self) -> usize {
        self.robots
    }
    fn horizon(&self) -> u32 {
        self.horizon
    }
    fn observe(&self, i: usize, observation: &mut [f32]) {
        let mut state = self.lock();
        self.flush(&mut state);
        let d = self.spaces.observation_dims;
        observation.copy_from_slice(&state.observations[i * d..(i + 1) * d]);
    }
    fn constraint(&self, i: usize) -> bool {
        let mut state = self.lock();
        self.flush(&mut state);
        state.constraint[i]
    }
    fn step(&mut self, actions: &Batch, moving: &[bool], _rng: &mut FleetRng, moved: &mut [Moved]) {
        let (all, dims, columns) = (self.all, self.spaces.observation_dims, self.spaces.action.dims());
        let mut padded = vec![0.0f32; all * columns];
        padded[..self.robots * columns].copy_from_slice(&actions.as_slice()[..self.robots * columns]);
        let mut mask = vec![false; all];
        mask[..self.robots].copy_from_slice(&moving[..self.robots]);
        // The cache out of its lock while Python runs (the step has the environment to itself).
        let mut cache = std::mem::take(self.state.get_mut().unwrap_or_else(|e| e.into_inner()));
        self.flush(&mut cache);
        let result = Python::attach(|py| -> PyResult<Stepped> {
            let actions = PyArray1::from_vec(py, padded).reshape([all, columns])?;
            let answer = self.object.call_method1(py, "step", (actions, PyArray1::from_slice(py, &mask)))?;
            let (o, c, r, s): (Bound<'_, PyAny>, Bound<'_, PyAny>, Bound<'_, PyAny>, Bound<'_, PyAny>) =
                answer.bind(py).extract()?;
            let mut observations = vec![0.0f32; all * dims];
            read_rows(py, &o, all, dims, "step(): observations", &mut observations)?;
            Ok(Stepped {
                observations,
                constraint: read_vector::<bool>(py, &c, all, "step(): constraint", "bool")?,
                reward: read_vector::<f64>(py, &r, all, "step(): reward", "float64")?,
                success: read_vector::<bool>(py, &s, all, "step(): success", "bool")?,
            })
        });
        match result {
            Ok(Stepped { observations, constraint, reward, success }) => {
                for i in 0..self.robots {
                    if !moving[i] {
                        continue;
                    }
                    cache.observations[i * dims..(i + 1) * dims]
                        .copy_from_slice(&observations[i * dims..(i + 1) * dims]);
                    cache.constraint[i] = constraint[i];
                    moved[i] =
                        Moved { success: success[i], successes: u32::from(success[i]), reward: reward[i] };
                }
            }
            Err(e) => given::raise(e),
        }
        *self.state.get_mut().unwrap_or_else(|e| e.into_inner()) = cache;
    }
    fn reset(&mut self, i: usize, rng: &mut FleetRng) {
        let state = self.state.get_mut().unwrap_or_else(|e| e.into_inner());
        state.pending[i] = true;
        state.seeds[i] = rng.random::<u32>().into();
    }
}

/// The object's `supervise(i, observation)`.
struct PythonSupervisor {
    object: Py<PyAny>,
}

impl Supervisor<PythonEnvironment> for PythonSupervisor {
    fn act(&mut self, env: &PythonEnvironment, i: usize, _rng: &mut FleetRng, action: &mut [f32]) {
        let mut observation = vec![0.0f32; env.spaces.observation_dims];
        env.observe(i, &mut observation);
        let columns = action.len();
        let result = Python::attach(|py| -> PyResult<()> {
            let answer =
                self.object.call_method1(py, "supervise", (i, PyArray1::from_vec(py, observation)))?;
            read_rows(py, answer.bind(py), 1, columns, "supervise()", action)
        });
        if let Err(e) = result {
            given::raise(e);
        }
    }
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new())
    }
    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

/// The object given for `config`, or why there is none to use.
fn given_object(py: Python<'_>, config: &PythonEnvironmentConfig) -> Result<Py<PyAny>, ConfigError> {
    match given::environment(py) {
        None => Err(ConfigError::new(
            "name",
            "a Python environment is given to the call that runs the scene: fleet.run(scene, environment=…) from Python",
        )),
        Some((name, _)) if name != config.name => Err(ConfigError::new(
            "name",
            format!("the scene names \"{}\", the environment given is \"{name}\"", config.name),
        )),
        Some((_, object)) => Ok(object),
    }
}

impl Named<Environments> for PythonEnvironment {
    const NAME: &'static str = "Python";
    type Config = PythonEnvironmentConfig;

    fn check(config: &Self::Config, scene: &SceneContext<'_>) -> Result<Self::Config, ConfigError> {
        Python::attach(|py| {
            let object = given_object(py, config)?;
            let d = describe(py, &object).map_err(|e| ConfigError::new("name", format!("spaces(): {e}")))?;
            if let Some(problem) = problem(&d) {
                return Err(ConfigError::new("name", problem));
            }
            if d.robots != scene.fleet.robots {
                return Err(ConfigError::new(
                    "name",
                    format!(
                        "the environment has {} robots and the scene's fleet.robots is {}: they must be the same",
                        d.robots, scene.fleet.robots
                    ),
                ));
            }
            Ok(config.clone())
        })
    }
}

impl NamedEnvironment for PythonEnvironment {
    fn from_config(config: &Self::Config, robots: usize, rng: &mut FleetRng) -> Self {
        Python::attach(|py| {
            let object = given_object(py, config)
                .expect("invariant: the scene was checked with its environment given");
            PythonEnvironment::new(py, object, robots, rng)
                .expect("invariant: the environment's spaces were checked with the scene")
        })
    }

    fn supervisor(_config: &Self::Config, env: &Self) -> Box<dyn Supervisor<Self>> {
        Python::attach(|py| Box::new(PythonSupervisor { object: env.object.clone_ref(py) }))
    }

    fn extend(_config: &Self::Config, app: &mut bevy_app::App) {
        crate::stop::install(app);
    }

    /// The supervisor's demonstrations on the object's own robots (it has no others), which are
    /// all reset afterwards.
    fn demonstrations(
        config: &Self::Config,
        env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        let mut twin = Python::attach(|py| env.twin(py, fleet_framework::OFFLINE_ROBOTS, rng));
        let mut supervisor = Self::supervisor(config, &twin);
        let out = roll_out_offline(&mut twin, transitions, rng, |env, i, rng, action| {
            supervisor.act(env, i, rng, action)
        });
        env.reset_all(rng);
        out
    }

    /// Uniformly random actions on the object's own robots, which are all reset afterwards.
    fn constraint_data(
        _config: &Self::Config,
        env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        let mut twin = Python::attach(|py| env.twin(py, fleet_framework::OFFLINE_ROBOTS, rng));
        let space = twin.spaces.action.clone();
        let out = roll_out_offline(&mut twin, transitions, rng, |_, _, rng, action| {
            fleet_framework::random_action(&space, rng, action)
        });
        env.reset_all(rng);
        out
    }
}
