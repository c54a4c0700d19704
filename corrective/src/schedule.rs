//! Scheduling around confidence (eq. 13, 15–17, 19–20) by anytime sampling.
//!
//! An execution warp ψ_E is chosen by its gradient at each reference sample: the mean gradient
//! ψ̇_D where the robot is low confidence, anywhere in [ψ̇^min, ψ̇^max] where it is high. A
//! schedule is one execution per robot and the offsets τ = [0, τ]. Sampling keeps the shortest
//! schedule (eq. 13) that meets every constraint of eq. 20.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::CorrectiveError;
use super::margins::sufficient_margins;
pub use super::plan::{Execution, LowRegion, RobotPlan, regions_of};
use super::warping::TaskModel;

/// A schedule: an execution and an offset per robot.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// ψ_E,i.
    pub executions: Vec<Execution>,
    /// τ_i; the first is 0.
    pub offsets: Vec<f64>,
}

impl Schedule {
    /// T_total = max_i(τ_i + |ψ_E,i|) (eq. 13), in samples.
    pub fn total_time(&self) -> f64 {
        self.executions.iter().zip(&self.offsets).map(|(e, t)| t + e.length()).fold(0.0, f64::max)
    }

    /// The robots' plans against a model and a confidence.
    pub fn plans<'a>(&'a self, model: &'a TaskModel, conf: &'a [bool]) -> Vec<RobotPlan<'a>> {
        self.executions
            .iter()
            .zip(&self.offsets)
            .map(|(execution, &offset)| RobotPlan {
                execution,
                offset,
                conf,
                gradient_min: &model.gradient_min,
                gradient_max: &model.gradient_max,
            })
            .collect()
    }

    /// Which robot is low confidence at each global step (eq. 16), `None` where none is;
    /// `Err(step)` at the first step where more than `operators` robots are.
    pub fn low_confidence_timeline(
        &self,
        model: &TaskModel,
        conf: &[bool],
        operators: usize,
    ) -> Result<Vec<Option<usize>>, usize> {
        let plans = self.plans(model, conf);
        let steps = self.total_time().ceil() as usize;
        let mut timeline = Vec::with_capacity(steps + 1);
        for n in 0..=steps {
            let t = n as f64;
            let mut low = plans.iter().enumerate().filter(|(_, p)| !p.conf(t)).map(|(i, _)| i);
            let first = low.next();
            if first.is_some() && low.count() + 1 > operators {
                return Err(n);
            }
            timeline.push(first);
        }
        Ok(timeline)
    }

    /// One robot's timeline in global steps: the stretches it runs, each low or high confidence,
    /// in order (adjacent steps of the same kind joined).
    pub fn timeline(&self, model: &TaskModel, conf: &[bool], robot: usize) -> Vec<Segment> {
        let plans = self.plans(model, conf);
        let mut out: Vec<Segment> = Vec::new();
        for n in 0..self.total_time().ceil() as usize {
            let t = n as f64;
            if !plans[robot].is_running(t) {
                continue;
            }
            let low = !plans[robot].conf(t);
            match out.last_mut() {
                Some(last) if last.low == low && last.end == t => last.end = t + 1.0,
                _ => out.push(Segment { start: t, end: t + 1.0, low }),
            }
        }
        out
    }

    /// Every robot's low-confidence regions in global time, as (robot, start, end), ordered by
    /// start.
    pub fn low_confidence_regions(&self, model: &TaskModel, conf: &[bool]) -> Vec<LowRegion> {
        regions_of(&self.plans(model, conf))
    }

    /// Whether every gradient lies within the demonstrated bounds and follows the mean where
    /// the robot is low confidence (eq. 20).
    pub fn within_bounds(&self, model: &TaskModel, conf: &[bool]) -> bool {
        let tolerance = 1e-9;
        self.executions.iter().all(|e| {
            e.gradients.len() == model.len()
                && e.gradients.iter().enumerate().all(|(k, &g)| {
                    let mean = model.gradient_mean[k];
                    g >= model.gradient_min[k] - tolerance
                        && g <= model.gradient_max[k] + tolerance
                        && (conf[k] || (g - mean).abs() <= tolerance)
                })
        })
    }

    /// Whether the schedule meets eq. 20 for two paired robots: gradients within the demonstrated
    /// bounds, the mean gradient where low confidence, 0 ≤ τ ≤ |ψ_E,1|, never two robots low at
    /// once (at any global time, not only on the grid), and SUFFICIENT_MARGINS.
    pub fn is_feasible(&self, model: &TaskModel, conf: &[bool]) -> bool {
        let first = self.executions.first().map_or(0.0, Execution::length);
        let offsets =
            self.offsets.first() == Some(&0.0) && self.offsets.iter().all(|&t| (0.0..=first).contains(&t));
        self.within_bounds(model, conf) && offsets && sufficient_margins(&self.plans(model, conf), 1.0)
    }
}

/// A stretch of one robot's timeline ([`Schedule::timeline`]), in global steps.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Segment {
    /// Its first step.
    pub start: f64,
    /// One past its last step.
    pub end: f64,
    /// Whether the robot is low confidence there (the operator's).
    pub low: bool,
}

/// The fastest execution: the mean gradient where low confidence, the smallest where high.
pub fn fastest_execution(model: &TaskModel, conf: &[bool]) -> Execution {
    Execution::new(
        (0..model.len())
            .map(|k| if conf[k] { model.gradient_min[k] } else { model.gradient_mean[k] })
            .collect(),
    )
}

/// The fastest serial schedule: the second robot starts when the first is done. It is safe by
/// construction (the robots never run together), so it needs no margin check.
pub fn serial_schedule(model: &TaskModel, conf: &[bool], robots: usize) -> Schedule {
    let execution = fastest_execution(model, conf);
    let length = execution.length();
    Schedule {
        offsets: (0..robots).map(|i| i as f64 * length).collect(),
        executions: vec![execution; robots],
    }
}

/// How the sampler draws candidates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplingConfig {
    /// Candidates drawn per schedule.
    pub iterations: usize,
    /// Chance that a high-confidence segment runs at its fastest rather than at a uniform draw
    /// between the bounds.
    pub fastest_probability: f64,
    /// Chance that it runs at its slowest (a slow transit leaves room for the other robot's
    /// stroke); 0 in the paper.
    pub slowest_probability: f64,
}

impl Default for SamplingConfig {
    fn default() -> Self {
        Self { iterations: 5000, fastest_probability: 0.5, slowest_probability: 0.0 }
    }
}

impl SamplingConfig {
    /// Checks the values; the error names the field.
    pub fn check(&self) -> Result<(), CorrectiveError> {
        if self.iterations == 0 {
            return Err(CorrectiveError::invalid("iterations", "must be at least 1"));
        }
        if !(0.0..=1.0).contains(&self.fastest_probability) {
            return Err(CorrectiveError::invalid("fastest_probability", "must be a probability in [0, 1]"));
        }
        if !(0.0..=1.0 - self.fastest_probability).contains(&self.slowest_probability) {
            return Err(CorrectiveError::invalid(
                "slowest_probability",
                "must be a probability in [0, 1 − fastest_probability]",
            ));
        }
        Ok(())
    }
}

/// Where a chosen schedule came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ScheduleSource {
    /// A feasible sample, shorter than the previous schedule.
    Sampled,
    /// The previous schedule, still feasible and not beaten.
    Previous,
    /// The fastest serial schedule.
    Serial,
}

/// The outcome of one optimization.
#[derive(Clone, Debug)]
pub struct Optimized {
    /// The chosen schedule.
    pub schedule: Schedule,
    /// Where it came from.
    pub source: ScheduleSource,
    /// How many samples met every constraint.
    pub feasible_samples: usize,
}

/// One candidate execution: a draw per high-confidence segment, into `out`.
pub fn sample_execution(
    model: &TaskModel,
    conf: &[bool],
    config: &SamplingConfig,
    rng: &mut impl Rng,
    out: &mut Vec<f64>,
) {
    out.clear();
    let mut lambda = 0.0;
    for k in 0..model.len() {
        if conf[k] {
            if k == 0 || !conf[k - 1] {
                let r = rng.random::<f64>();
                lambda = if r < config.fastest_probability {
                    0.0
                } else if r < config.fastest_probability + config.slowest_probability {
                    1.0
                } else {
                    rng.random::<f64>()
                };
            }
            out.push(model.gradient_min[k] + lambda * (model.gradient_max[k] - model.gradient_min[k]));
        } else {
            out.push(model.gradient_mean[k]);
        }
    }
}

/// Minimizes T_total under eq. 20 for two robots by anytime sampling (§II-C): each iteration draws
/// both executions and an offset τ in [0, |ψ_E,1|]; the shortest feasible candidate wins, unless
/// the previous schedule is still feasible and no longer; with neither, the fastest serial one.
pub fn optimize(
    model: &TaskModel,
    conf: &[bool],
    previous: Option<&Schedule>,
    config: &SamplingConfig,
    rng: &mut impl Rng,
) -> Optimized {
    let mut best: Option<Schedule> = None;
    let mut best_time = f64::INFINITY;
    let mut source = ScheduleSource::Serial;
    if let Some(previous) = previous
        && previous.is_feasible(model, conf)
    {
        best_time = previous.total_time();
        best = Some(previous.clone());
        source = ScheduleSource::Previous;
    }
    let mut feasible_samples = 0;
    let (mut g1, mut g2) = (Vec::with_capacity(model.len()), Vec::with_capacity(model.len()));
    for _ in 0..config.iterations {
        sample_execution(model, conf, config, rng, &mut g1);
        sample_execution(model, conf, config, rng, &mut g2);
        let first = Execution::new(g1.clone());
        let tau = rng.random_range(0..=first.length().floor() as u64) as f64;
        let second = Execution::new(g2.clone());
        let candidate = Schedule { offsets: vec![0.0, tau], executions: vec![first, second] };
        // Cheap test first: only a shorter schedule could win.
        if candidate.total_time() >= best_time {
            continue;
        }
        if !sufficient_margins(&candidate.plans(model, conf), 1.0) {
            continue;
        }
        feasible_samples += 1;
        best_time = candidate.total_time();
        best = Some(candidate);
        source = ScheduleSource::Sampled;
    }
    let schedule = best.unwrap_or_else(|| serial_schedule(model, conf, 2));
    Optimized { schedule, source, feasible_samples }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demonstrations::Phase;
    use crate::warping::CorrectionDirection;

    /// A task of 60 samples: low on [10, 20) and [40, 50), high elsewhere with gradients in [0.5, 2].
    fn model() -> (TaskModel, Vec<bool>) {
        let n = 60;
        let conf: Vec<bool> = (0..n).map(|k| !((10..20).contains(&k) || (40..50).contains(&k))).collect();
        let model = TaskModel {
            mean: vec![[0.0; 3]; n],
            mean_count: 1,
            gradient_mean: vec![1.0; n],
            gradient_min: conf.iter().map(|&c| if c { 0.5 } else { 0.8 }).collect(),
            gradient_max: conf.iter().map(|&c| if c { 2.0 } else { 1.2 }).collect(),
            variance: vec![0.0; n],
            corrections: vec![CorrectionDirection::default(); n],
            phases: vec![Phase::Transit; n],
            positions: vec![0.0; n],
        };
        (model, conf)
    }

    #[test]
    fn executions_invert_their_warp() {
        let e = Execution::new(vec![1.0, 2.0, 0.5]);
        assert_eq!(e.length(), 3.5);
        assert_eq!(e.sample_at(0.5), 0);
        assert_eq!(e.sample_at(2.0), 1);
        assert_eq!(e.inverse(2.0), 1.5);
        assert_eq!(e.sample_at(3.2), 2);
        assert_eq!(e.sample_at(10.0), 2);
    }

    #[test]
    fn the_global_time_of_eq_15_and_16() {
        let (model, conf) = model();
        let s = serial_schedule(&model, &conf, 2);
        let plans = s.plans(&model, &conf);
        // Fastest: 40 high samples at 0.5 and 20 low at 1 make 40 samples.
        assert_eq!(s.executions[0].length(), 40.0);
        assert_eq!(s.offsets, vec![0.0, 40.0]);
        assert_eq!(plans[1].reference_time(10.0), 0.0);
        assert_eq!(plans[1].reference_time(42.0), 4.0);
        assert_eq!(plans[1].reference_time(100.0), 60.0);
        assert!(plans[1].conf(10.0), "not running: high");
        assert!(!plans[0].conf(5.5), "reference sample 11 is low");
        assert!(!plans[1].conf(45.5));
        assert_eq!(s.total_time(), 80.0);
    }

    #[test]
    fn sampling_finds_a_feasible_schedule_shorter_than_serial() {
        let (model, conf) = model();
        let mut rng = fleet_framework::rng::stream(5, "sampling");
        let serial = serial_schedule(&model, &conf, 2);
        let out = optimize(&model, &conf, None, &SamplingConfig::default(), &mut rng);
        assert_eq!(out.source, ScheduleSource::Sampled);
        assert!(out.schedule.is_feasible(&model, &conf));
        assert!(out.schedule.total_time() < serial.total_time() - 10.0, "{}", out.schedule.total_time());
        // The previous schedule is kept unless beaten.
        let again = optimize(
            &model,
            &conf,
            Some(&out.schedule),
            &SamplingConfig { iterations: 1, ..Default::default() },
            &mut rng,
        );
        assert_eq!(again.source, ScheduleSource::Previous);
        assert_eq!(again.schedule, out.schedule);
        // Everything low: only serial schedules are possible.
        let all_low = vec![false; model.len()];
        let out = optimize(
            &model,
            &all_low,
            None,
            &SamplingConfig { iterations: 200, ..Default::default() },
            &mut rng,
        );
        assert_eq!(out.source, ScheduleSource::Serial);
    }

    #[test]
    fn infeasible_schedules_are_recognized() {
        let (model, conf) = model();
        let e = fastest_execution(&model, &conf);
        let overlapping = Schedule { executions: vec![e.clone(), e.clone()], offsets: vec![0.0, 2.0] };
        assert!(overlapping.low_confidence_timeline(&model, &conf, 1).is_err());
        assert!(overlapping.low_confidence_timeline(&model, &conf, 2).is_ok(), "two operators could");
        assert!(!overlapping.is_feasible(&model, &conf));
        let mut fast_low = e.gradients.clone();
        fast_low[12] = 0.8;
        let off_mean =
            Schedule { executions: vec![Execution::new(fast_low), e.clone()], offsets: vec![0.0, 40.0] };
        assert!(!off_mean.is_feasible(&model, &conf), "low confidence follows the mean gradient");
    }
}
