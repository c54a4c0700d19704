//! The allocator and the priority functions as plain functions, for a program that keeps its own
//! loop: `fleet.allocate(…)` is one step of the Fleet-DAgger allocator (Algorithm 1 with the hold
//! rules), `fleet.Priority(…)` a scene's priority function ranking robots from their metrics.

use fleet_framework::{
    AllocationPlan, Allocator, Assignment, FleetConfig, InterventionKind, PlanInput, PriorityChoice,
    PriorityContext, PriorityFunction, RobotMetrics,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};

/// One step of the allocator: which assignments stay, which end, and which free human goes to
/// which newly chosen robot. `assignments` are `(human, robot, kind, elapsed,
/// robot_in_constraint)`, kind `"teleop"` or `"reset"`; `ranking` the robots with positive
/// priority, highest first.
#[pyfunction]
#[pyo3(signature = (ranking, assignments, robots, humans, min_teleop))]
pub fn allocate(
    py: Python<'_>,
    ranking: Vec<usize>,
    assignments: Vec<(usize, usize, String, u32, bool)>,
    robots: usize,
    humans: usize,
    min_teleop: u32,
) -> PyResult<Py<PyDict>> {
    if humans > robots {
        return Err(PyValueError::new_err(format!("humans: {humans} is more than the {robots} robots")));
    }
    if let Some(r) = ranking.iter().find(|r| **r >= robots) {
        return Err(PyValueError::new_err(format!("ranking: robot {r} of {robots}")));
    }
    let mut seen_robot = vec![false; robots];
    let mut seen_human = vec![false; humans];
    let mut list = Vec::with_capacity(assignments.len());
    for (k, (human, robot, kind, elapsed, robot_in_constraint)) in assignments.into_iter().enumerate() {
        if human >= humans || robot >= robots {
            return Err(PyValueError::new_err(format!(
                "assignments[{k}]: human {human} of {humans}, robot {robot} of {robots}"
            )));
        }
        if std::mem::replace(&mut seen_human[human], true) || std::mem::replace(&mut seen_robot[robot], true)
        {
            return Err(PyValueError::new_err(format!(
                "assignments[{k}]: each human helps at most one robot and each robot has at most one human"
            )));
        }
        let started_as = match kind.as_str() {
            "teleop" => InterventionKind::Teleop,
            "reset" => InterventionKind::HardReset,
            other => {
                return Err(PyValueError::new_err(format!(
                    "assignments[{k}]: kind \"teleop\" or \"reset\", not {other:?}"
                )));
            }
        };
        list.push(Assignment { human, robot, started_as, elapsed, robot_in_constraint, latency: 0 });
    }
    let input = PlanInput {
        robots,
        humans,
        min_teleop,
        ranking: &ranking,
        assignments: &list,
        away: &[],
        reachable: &[],
    };
    let mut plan = AllocationPlan::default();
    Allocator::default().plan(&input, &mut plan);
    let d = PyDict::new(py);
    d.set_item("keep", plan.keep)?;
    d.set_item("release", plan.release)?;
    d.set_item("assign", plan.assign)?;
    Ok(d.unbind())
}

/// A scene's priority function (its `allocation` field, e.g. `"Cur((uncertainty_threshold:
/// 0.05))"`), built for N robots and M humans; `rank` orders the robots with positive priority.
#[pyclass(module = "fleet")]
pub struct Priority {
    function: Box<dyn PriorityFunction>,
    rng: fleet_framework::rng::FleetRng,
    robots: usize,
    humans: usize,
    metrics: Vec<RobotMetrics>,
    ranking: Vec<usize>,
}

#[pymethods]
impl Priority {
    #[new]
    #[pyo3(signature = (allocation, robots, humans, min_teleop=5, hard_reset=5, seed=0))]
    fn new(
        allocation: &str,
        robots: usize,
        humans: usize,
        min_teleop: u32,
        hard_reset: u32,
        seed: u64,
    ) -> PyResult<Self> {
        let fleet = FleetConfig { robots, humans, min_teleop, hard_reset, steps: 1 };
        if robots == 0 || humans > robots {
            return Err(PyValueError::new_err(format!(
                "robots: at least 1 and humans at most robots, got {robots} and {humans}"
            )));
        }
        let choice: PriorityChoice = crate::registry()
            .scope(|| ron::from_str(allocation))
            .map_err(|e| PyValueError::new_err(format!("allocation: {e}")))?;
        let function = choice.build(&fleet).map_err(|e| PyValueError::new_err(format!("allocation: {e}")))?;
        Ok(Self {
            function,
            rng: fleet_framework::rng::stream(seed, "priority"),
            robots,
            humans,
            metrics: vec![RobotMetrics::default(); robots],
            ranking: Vec::new(),
        })
    }

    /// The ranking at step `t` from per-robot `constraint`, `uncertainty`, `risk` and
    /// `goal_risk` (sequences of N; absent ones are 0), with each robot's human since the
    /// previous step (`human_of`, -1 for none) and whether the rules hold it (`held`).
    #[pyo3(signature = (constraint, uncertainty=None, risk=None, goal_risk=None, human_of=None, held=None, t=0))]
    #[allow(clippy::too_many_arguments)]
    fn rank(
        &mut self,
        constraint: Vec<bool>,
        uncertainty: Option<Vec<f32>>,
        risk: Option<Vec<f32>>,
        goal_risk: Option<Vec<f32>>,
        human_of: Option<Vec<i64>>,
        held: Option<Vec<bool>>,
        t: u64,
    ) -> PyResult<Vec<usize>> {
        let n = self.robots;
        let sized = |name: &str, len: usize| {
            if len == n {
                Ok(())
            } else {
                Err(PyValueError::new_err(format!("{name}: {len} values for {n} robots")))
            }
        };
        sized("constraint", constraint.len())?;
        for (name, values) in [("uncertainty", &uncertainty), ("risk", &risk), ("goal_risk", &goal_risk)] {
            if let Some(v) = values {
                sized(name, v.len())?;
                if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
                    return Err(PyValueError::new_err(format!("{name}: {bad} is not a finite number")));
                }
            }
        }
        for (i, m) in self.metrics.iter_mut().enumerate() {
            *m = RobotMetrics {
                constraint: constraint[i],
                uncertainty: uncertainty.as_ref().map_or(0.0, |v| v[i]),
                risk: risk.as_ref().map_or(0.0, |v| v[i]),
                goal_risk: goal_risk.as_ref().map_or(0.0, |v| v[i]),
            };
        }
        let human_of: Vec<Option<usize>> = match human_of {
            Some(h) => {
                sized("human_of", h.len())?;
                h.iter().map(|&x| usize::try_from(x).ok().filter(|x| *x < self.humans)).collect()
            }
            None => vec![None; n],
        };
        let held = match held {
            Some(h) => {
                sized("held", h.len())?;
                h
            }
            None => vec![false; n],
        };
        let context = PriorityContext {
            t,
            metrics: &self.metrics,
            human_of: &human_of,
            held: &held,
            humans: self.humans,
            reachable: &[],
        };
        self.ranking.clear();
        self.function.rank(&context, &mut self.rng, &mut self.ranking);
        Ok(self.ranking.clone())
    }
}
