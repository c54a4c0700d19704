//! The simulated study of §III: trials of repeated executions in pairs, the confidence updated
//! and the schedule resampled after each pair.

use std::time::Duration;

use bevy_app::App;
use serde::{Deserialize, Serialize};

use super::confidence::ConfidenceConfig;
use super::demonstrations::Phase;
use super::schedule::{SamplingConfig, Schedule, ScheduleSource};
use super::warping::TaskModel;
use super::{CorrectiveError, CorrectivePlugin, PairLog, SamplingClock};

/// The study's size and its simulated operator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StudyConfig {
    /// Independent trials, each from the demonstrations alone.
    pub trials: usize,
    /// Executions per trial, run in pairs (two robots).
    pub executions: usize,
    /// Share of the samples of the variable strokes that need a correction (painted there).
    pub correction_rate: f64,
    /// Chance of missing a needed correction, and of giving an unneeded one.
    pub error_rate: f64,
    /// Sampling iterations per schedule.
    pub sampling_iterations: usize,
    /// Chance a high-confidence segment of a candidate runs at its fastest.
    pub fastest_probability: f64,
}

impl Default for StudyConfig {
    fn default() -> Self {
        Self {
            trials: 5,
            executions: 300,
            correction_rate: 0.5,
            error_rate: 0.01,
            sampling_iterations: 5000,
            fastest_probability: 0.5,
        }
    }
}

impl StudyConfig {
    /// Checks the values; the error names the field.
    pub fn check(&self) -> Result<(), CorrectiveError> {
        if self.trials == 0 {
            return Err(CorrectiveError::invalid("trials", "must be at least 1"));
        }
        if self.executions < 2 || !self.executions.is_multiple_of(2) {
            return Err(CorrectiveError::invalid("executions", "must be a positive even number (pairs)"));
        }
        for (field, p) in [("correction_rate", self.correction_rate), ("error_rate", self.error_rate)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(CorrectiveError::invalid(field, "must be a probability in [0, 1]"));
            }
        }
        self.sampling().check().map_err(|e| match e {
            CorrectiveError::Invalid { field, message } if field == "iterations" => {
                CorrectiveError::invalid("sampling_iterations", &message)
            }
            other => other,
        })
    }

    /// The sampler's settings.
    pub fn sampling(&self) -> SamplingConfig {
        SamplingConfig { iterations: self.sampling_iterations, fastest_probability: self.fastest_probability }
    }

    /// Pairs of executions per trial.
    pub fn pairs(&self) -> usize {
        self.executions / 2
    }
}

/// One pair of executions: the schedule used and what happened.
#[derive(Clone, Debug, PartialEq)]
pub struct PairRecord {
    /// T_total of the schedule, in samples.
    pub total_time: f64,
    /// The fastest serial schedule's T_total under the same confidence, in samples.
    pub serial_time: f64,
    /// Share of reference samples with high confidence when the schedule was made.
    pub high_confidence_fraction: f64,
    /// Steps at which both robots were low confidence.
    pub overlaps: usize,
    /// Steps at which the operator corrected a robot.
    pub corrections: usize,
    /// Steps the pair took.
    pub executed_steps: usize,
    /// Where the schedule came from.
    pub source: ScheduleSource,
    /// The schedule, kept for the first and last pair of a trial only.
    pub schedule: Option<(Schedule, Vec<bool>)>,
}

/// One trial's records and the time its sampling took.
#[derive(Clone, Debug)]
pub struct TrialResult {
    /// One record per pair.
    pub pairs: Vec<PairRecord>,
    /// Wall time spent sampling schedules.
    pub sampling: Duration,
    /// Schedules sampled.
    pub schedules: usize,
}

/// The ground truth share of high-confidence samples: where the chance of a correction, needed
/// or by mistake, is below μ_c.
pub fn ground_truth_high_confidence(
    model: &TaskModel,
    variable_passes: usize,
    study: &StudyConfig,
    mu_c: f64,
) -> f64 {
    let e = study.error_rate;
    let high = model
        .phases
        .iter()
        .filter(|phase| {
            let needed = match phase {
                Phase::Pass(k) if *k < variable_passes => study.correction_rate,
                _ => 0.0,
            };
            needed * (1.0 - e) + (1.0 - needed) * e < mu_c
        })
        .count();
    high as f64 / model.len().max(1) as f64
}

/// Runs one trial: an app with the corrective plugin, one update per pair, `after_pair` called
/// after each (for progress).
pub fn run_trial(
    model: &TaskModel,
    task: &super::demonstrations::SandingTaskConfig,
    confidence: ConfidenceConfig,
    study: &StudyConfig,
    seed: u64,
    trial: usize,
    mut after_pair: impl FnMut(),
) -> TrialResult {
    let mut app = App::new();
    app.add_plugins(CorrectivePlugin {
        model: model.clone(),
        task: task.clone(),
        confidence,
        sampling: study.sampling(),
        correction_rate: study.correction_rate,
        error_rate: study.error_rate,
        seed,
        trial,
    });
    app.finish();
    app.cleanup();
    for _ in 0..study.pairs() {
        app.update();
        after_pair();
    }
    let mut pairs = std::mem::take(&mut app.world_mut().resource_mut::<PairLog>().0);
    let last = pairs.len().saturating_sub(1);
    for (k, p) in pairs.iter_mut().enumerate() {
        if k != 0 && k != last {
            p.schedule = None;
        }
    }
    let clock = app.world().resource::<SamplingClock>();
    TrialResult { pairs, sampling: clock.elapsed, schedules: clock.schedules }
}
