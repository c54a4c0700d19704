//! The simulated study of §III: trials of repeated executions in pairs, the confidence updated
//! and the schedule resampled after each pair.

use std::time::Duration;

use bevy_app::{App, Update};
use bevy_ecs::message::{message_update_condition, message_update_system};
use bevy_ecs::schedule::{IntoScheduleConfigs, ScheduleLabel};
use serde::{Deserialize, Serialize};

use super::confidence::{ConfidenceConfig, ConfidenceModel, Observations, high_confidence_fraction};
use super::coordination::Team;
use super::demonstrations::{Phase, SandingTaskConfig, Workpiece};
use super::execution::{OperatorModel, execute_pair};
use super::sampler::SamplerChoice;
use super::schedule::{SamplingConfig, Schedule, optimize, serial_schedule};
use super::warping::TaskModel;
use super::{ConfidenceState, CorrectiveError, CorrectivePlugin, Corrector, CorrectorInUse, PairLog, Round};
use fleet_framework::rng::stream;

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
    /// Chance it runs at its slowest (0 in the paper).
    pub slowest_probability: f64,
    /// The sampler: `"anytime"` (the paper's), `"sequencing"`, `"serial"`, or one a program
    /// registered (`Custom(name: …, config: …)` when it has settings of its own).
    pub sampler: SamplerChoice,
    /// Robots, operators and how they coordinate.
    pub team: Team,
    /// Rounds per trial, after the executions, in which an adversary corrects and the
    /// confidence is frozen.
    pub adversary_rounds: usize,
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
            slowest_probability: 0.0,
            sampler: super::sampler::choice::<super::sampler::Anytime>(()),
            team: Team::default(),
            adversary_rounds: 0,
        }
    }
}

impl StudyConfig {
    /// Checks the values, the sampler's config among them (in the study's sampling settings);
    /// the error names the field.
    pub fn check(&self) -> Result<(), CorrectiveError> {
        if self.trials == 0 {
            return Err(CorrectiveError::invalid("trials", "must be at least 1"));
        }
        self.team.check().map_err(|e| e.within("team"))?;
        let robots = self.team.robots;
        if self.executions == 0 || !self.executions.is_multiple_of(robots) {
            return Err(CorrectiveError::invalid(
                "executions",
                &format!(
                    "must be a positive multiple of the robots ({robots}): one execution per robot per round"
                ),
            ));
        }
        for (field, p) in [("correction_rate", self.correction_rate), ("error_rate", self.error_rate)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(CorrectiveError::invalid(field, "must be a probability in [0, 1]"));
            }
        }
        // The sampling settings are the study's own fields (`iterations` is `sampling_iterations`).
        let as_study = |e: CorrectiveError| match e {
            CorrectiveError::Invalid(e) if e.field == "iterations" => {
                CorrectiveError::invalid("sampling_iterations", &e.message)
            }
            other => other,
        };
        self.sampling().check().map_err(as_study)?;
        self.sampler
            .check(&self.sampling())
            .map(drop)
            .map_err(|e| CorrectiveError::Invalid(e.within("sampler")))
    }

    /// The sampler's settings.
    pub fn sampling(&self) -> SamplingConfig {
        SamplingConfig {
            iterations: self.sampling_iterations,
            fastest_probability: self.fastest_probability,
            slowest_probability: self.slowest_probability,
        }
    }

    /// Rounds (one execution per robot) per trial, adversary rounds not counted.
    pub fn pairs(&self) -> usize {
        self.executions / self.team.robots
    }
}

pub use super::ticks::PairRecord;

/// One trial's records and the time its sampling took.
#[derive(Clone, Debug)]
pub struct TrialResult {
    /// One record per round (the adversary's rounds last).
    pub pairs: Vec<PairRecord>,
    /// Wall time spent choosing schedules.
    pub sampling: Duration,
    /// Schedules chosen.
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

/// One trial of a study: what it learned from its demonstrations, the task, the confidence
/// prior, the study's settings, the scene's seed and the trial's number (each trial draws its own
/// random streams from the seed and its number).
#[derive(Clone, Copy, Debug)]
pub struct Trial<'a> {
    /// The task model learned from the trial's demonstrations.
    pub model: &'a TaskModel,
    /// The sanding task.
    pub task: &'a SandingTaskConfig,
    /// The confidence prior and test.
    pub confidence: ConfidenceConfig,
    /// The study's settings.
    pub study: &'a StudyConfig,
    /// The scene's seed.
    pub seed: u64,
    /// The trial's number, from 0.
    pub number: usize,
}

/// Runs one trial: an app with the corrective plugin, one update per control tick, until the
/// rounds of the study are done (then, with learning frozen, the adversary's rounds);
/// `after_pair` is called after each round (for progress).
pub fn run_trial(trial: Trial<'_>, after_pair: impl FnMut()) -> TrialResult {
    run_trial_in(App::new(), trial, after_pair)
}

/// [`run_trial`] in a given app (one with plugins or resources of a program's own).
pub fn run_trial_in(app: App, trial: Trial<'_>, mut after_pair: impl FnMut()) -> TrialResult {
    let study = trial.study;
    let mut app = trial_app(app, trial);
    let mut sampling = Duration::ZERO;
    let mut schedules = 0;
    for phase in [Corrector::Simulated, Corrector::Adversary] {
        let rounds = if phase == Corrector::Simulated { study.pairs() } else { study.adversary_rounds };
        app.world_mut().resource_mut::<CorrectorInUse>().0 = phase;
        app.world_mut().resource_mut::<ConfidenceState>().learning = phase == Corrector::Simulated;
        for _ in 0..rounds {
            let target = app.world().resource::<Round>().number + 1;
            while app.world().resource::<Round>().number < target {
                let planning = !app.world().resource::<Round>().running;
                let started = std::time::Instant::now();
                app.update();
                if planning {
                    // The first tick of a round is the sampler's; its other work is one tick.
                    sampling += started.elapsed();
                    schedules += 1;
                }
            }
            if let Some(last) = app.world_mut().resource_mut::<PairLog>().0.last_mut() {
                last.adversary = phase == Corrector::Adversary;
            }
            after_pair();
        }
    }
    let mut pairs = std::mem::take(&mut app.world_mut().resource_mut::<PairLog>().0);
    keep_first_and_last_schedules(&mut pairs);
    TrialResult { pairs, sampling, schedules }
}

/// The app of one trial, ready to tick: `app` with the corrective plugin (the simulated operator
/// correcting) and the adversary's, each update one control tick.
pub fn trial_app(mut app: App, trial: Trial<'_>) -> App {
    let Trial { model, task, confidence, study, seed, number: trial } = trial;
    // A tick runs `Update` alone: bevy's `Main` would move seven empty schedules in and out of
    // the world around it, most of a tick's cost (BENCHMARKS.md). The messages are updated at
    // the tick's start instead of in `First`.
    app.main_mut().update_schedule = Some(Update.intern());
    app.add_systems(
        Update,
        message_update_system.run_if(message_update_condition).in_set(super::CorrectiveSystems::Messages),
    );
    app.add_plugins(CorrectivePlugin {
        model: model.clone(),
        task: task.clone(),
        confidence,
        sampling: study.sampling(),
        sampler: study.sampler.clone(),
        team: study.team,
        correction_rate: study.correction_rate,
        error_rate: study.error_rate,
        corrector: Corrector::Simulated,
        seed,
        trial,
    })
    .add_plugins(super::adversary::AdversaryPlugin { seed, trial });
    app.finish();
    app.cleanup();
    app
}

fn keep_first_and_last_schedules(pairs: &mut [PairRecord]) {
    let last = pairs.iter().rposition(|p| !p.adversary).unwrap_or(0);
    for (k, p) in pairs.iter_mut().enumerate() {
        if k != 0 && k != last {
            p.schedule = None;
        }
    }
}

/// The same trial for two paired robots without the ECS: the paper's loop as plain function
/// calls (update the confidence, sample, execute the pair in one go, record). The reference
/// the tick-by-tick plugin is checked against.
pub fn run_trial_batch(trial: Trial<'_>) -> Vec<PairRecord> {
    let Trial { model, task, confidence, study, seed, number: trial } = trial;
    let purpose = |p: &str| stream(seed, &format!("corrective-{p}-{trial}"));
    let (mut sampling, mut workpieces, mut operator) =
        (purpose("sampling"), purpose("workpieces"), purpose("operator"));
    let mut model = model.clone();
    let prior = ConfidenceModel::new(&model.variance, confidence);
    let mut observations = Observations::new(model.len());
    let mut previous: Option<Schedule> = None;
    let mut records = Vec::new();
    for _ in 0..study.pairs() {
        let conf = prior.confidence(&observations);
        let out = optimize(&model, &conf, previous.as_ref(), &study.sampling(), &mut sampling);
        let pieces: Vec<Workpiece> =
            (0..2).map(|_| Workpiece::random(task, study.correction_rate, &mut workpieces)).collect();
        let outcome = execute_pair(
            &out.schedule,
            &model,
            &conf,
            &pieces,
            OperatorModel { error_rate: study.error_rate },
            &mut operator,
        );
        records.push(PairRecord {
            total_time: out.schedule.total_time(),
            serial_time: serial_schedule(&model, &conf, 2).total_time(),
            high_confidence_fraction: high_confidence_fraction(&conf),
            overlaps: outcome.overlaps,
            corrections: outcome.corrections,
            executed_steps: outcome.steps,
            source: out.source,
            schedule: Some((out.schedule.clone(), conf.clone())),
            wrongly_high: 0,
            operator_idle: 0,
            switches: 0,
            task_time: 0.0,
            adversary: false,
            paint_removed: None,
            force_error: None,
            closest_handover: None,
            closest_call: None,
        });
        for (observed, executed) in outcome.observed.iter().zip(&outcome.executed) {
            observations.record(observed);
            model.append_execution(executed);
        }
        previous = Some(out.schedule);
    }
    keep_first_and_last_schedules(&mut records);
    records
}
