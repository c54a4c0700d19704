//! The corrective-autonomy study as a program runs it: a sanding scene read from RON and checked
//! (its errors placed at the file's line and field, or at the `--set` that wrote them), each
//! trial's task model learned from its own demonstrations, and the trials run on the machine's
//! cores (each with its own random streams, so the results do not depend on how many run at
//! once). Writing the outputs is the caller's (the `fleet schedule` command).

use std::path::{Path, PathBuf};

use bevy_app::App;
use fleet_framework::rng::stream;
use fleet_framework::scene::{self, SceneError};
use serde::{Deserialize, Serialize};

use crate::CorrectiveError;
use crate::confidence::ConfidenceConfig;
use crate::demonstrations::{SandingTaskConfig, demonstrations};
use crate::protocol::ProtocolConfig;
use crate::sampler::{Problem, alternating};
use crate::study::{StudyConfig, Trial, TrialResult, ground_truth_high_confidence, run_trial_in};
use crate::warping::{TaskModel, WarpWeights};

/// A corrective shared-autonomy scene, as written in a `.ron` file.
///
/// ```ron
/// SandingScene(
///     seed: 1,
///     task: (demonstrations: 6, passes: 4, variable_passes: 3),
///     study: (trials: 5, executions: 300, sampling_iterations: 5000),
/// )
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SandingScene {
    /// The seed every random number derives from.
    pub seed: u64,
    /// The sanding task and its demonstrations.
    #[serde(default)]
    pub task: SandingTaskConfig,
    /// Time warping and corrections.
    #[serde(default)]
    pub model: ModelConfig,
    /// Prior and confidence test.
    #[serde(default)]
    pub confidence: ConfidenceConfig,
    /// The simulated study.
    #[serde(default)]
    pub study: StudyConfig,
    /// A participant's session of the pilot study (`fleet schedule SCENE --participant N`),
    /// if the scene describes one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub protocol: Option<ProtocolConfig>,
}

impl SandingScene {
    /// Trial `number` of this scene's study, with the task model it learned.
    pub fn trial<'a>(&'a self, model: &'a TaskModel, number: usize) -> Trial<'a> {
        Trial {
            model,
            task: &self.task,
            confidence: self.confidence,
            study: &self.study,
            seed: self.seed,
            number,
        }
    }
}

/// How the task model is learned from the demonstrations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// The weights of W and W⁺.
    pub weights: WarpWeights,
    /// Half width, in samples, of the moving average that smooths each warp.
    pub smoothing: usize,
    /// The largest correction, in standard deviations of the first principal component.
    pub correction_scale: f64,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self { weights: WarpWeights::default(), smoothing: 3, correction_scale: 2.0 }
    }
}

impl ModelConfig {
    fn check(&self) -> Result<(), CorrectiveError> {
        let w = &self.weights;
        for (field, value) in [
            ("weights.position", w.position),
            ("weights.force", w.force),
            ("weights.tool", w.tool),
            ("weights.warp_gradient", w.warp_gradient),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CorrectiveError::invalid(field, "must be positive"));
            }
        }
        if !(self.correction_scale.is_finite() && self.correction_scale >= 0.0) {
            return Err(CorrectiveError::invalid("correction_scale", "must not be negative"));
        }
        Ok(())
    }
}

/// A sanding scene checked, with the file it came from.
#[derive(Clone, Debug)]
pub struct ResolvedSandingScene {
    /// The scene.
    pub scene: SandingScene,
    /// The file it was read from.
    pub path: PathBuf,
}

impl ResolvedSandingScene {
    /// The scene's name: its file name without extension.
    pub fn name(&self) -> String {
        self.path.file_stem().map_or_else(|| "sanding".into(), |s| s.to_string_lossy().into_owned())
    }
}

/// Reads a sanding scene, applies `overrides` and checks every value; an error names the file,
/// line, column and field (or the override).
pub fn load(path: &Path, overrides: &[String]) -> Result<ResolvedSandingScene, SceneError> {
    let parsed: SandingScene = scene::load(path, overrides)?;
    let section = |name: &str, result: Result<(), CorrectiveError>| result.map_err(|e| e.within(name));
    let checked = section("task", parsed.task.check())
        .and_then(|()| section("model", parsed.model.check()))
        .and_then(|()| section("confidence", parsed.confidence.check()))
        .and_then(|()| section("study", parsed.study.check()))
        .and_then(|()| match &parsed.protocol {
            Some(p) => section("protocol", p.check(parsed.study.team.robots)),
            None => Ok(()),
        });
    if let Err(CorrectiveError::Invalid(e)) = checked {
        return Err(scene::place_error(path, overrides, e.field, e.message));
    }
    Ok(ResolvedSandingScene { scene: parsed, path: path.to_owned() })
}

/// The study as resolved (overrides applied, defaults filled in): what a run of it records as its
/// `scene.ron`.
pub fn to_ron(resolved: &ResolvedSandingScene) -> String {
    scene::to_ron(&resolved.scene)
}

/// The header of `iterations.csv`.
pub const ITERATIONS_HEADER: &str = "trial,iteration,total_time,serial_time,high_confidence_fraction,overlaps,\
corrections,wrongly_high,operator_idle,switches,task_time,adversary";

/// The study's numbers, before they are written.
pub struct StudyOutput {
    /// The first trial's learned model (from its demonstrations only).
    pub model: TaskModel,
    /// One result per trial.
    pub trials: Vec<TrialResult>,
    /// The ground truth high-confidence share, averaged over the trials' models.
    pub ground_truth: f64,
}

/// The task model of trial `trial`, learned from its own demonstrations (each trial draws new
/// ones, so the trials are independent).
pub fn learn(scene: &SandingScene, trial: usize) -> TaskModel {
    let demos = demonstrations(&scene.task, &mut stream(scene.seed, &format!("demonstrations-{trial}")));
    let m = &scene.model;
    TaskModel::learn(&demos, &m.weights, m.smoothing, m.correction_scale)
}

/// Runs the study of a resolved scene, its independent trials on the machine's cores (each has
/// its own random streams, so the results do not depend on how many run at once);
/// `progress(done, total)` is called after each round of executions.
pub fn study(resolved: &ResolvedSandingScene, mut progress: impl FnMut(u64, u64)) -> StudyOutput {
    let s = &resolved.scene;
    let total = (s.study.trials * (s.study.pairs() + s.study.adversary_rounds)) as u64;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(s.study.trials).max(1);
    let (sender, receiver) = std::sync::mpsc::channel::<()>();
    let mut results: Vec<Option<(TaskModel, TrialResult)>> = (0..s.study.trials).map(|_| None).collect();
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|worker| {
                let sender = sender.clone();
                scope.spawn(move || {
                    (worker..s.study.trials)
                        .step_by(threads)
                        .map(|k| {
                            let model = learn(s, k);
                            let trial = run_trial_in(App::new(), s.trial(&model, k), || {
                                // The receiver outlives the workers.
                                let _ = sender.send(());
                            });
                            (k, model, trial)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        drop(sender);
        for (done, ()) in receiver.iter().enumerate() {
            progress(done as u64 + 1, total);
        }
        for worker in workers {
            for (k, model, trial) in worker.join().expect("a trial panicked") {
                results[k] = Some((model, trial));
            }
        }
    });
    let (models, trials): (Vec<TaskModel>, Vec<TrialResult>) =
        results.into_iter().map(|r| r.expect("invariant: every trial ran")).unzip();
    let ground_truth = mean(
        models
            .iter()
            .map(|m| ground_truth_high_confidence(m, s.task.variable_passes, &s.study, s.confidence.mu_c)),
    );
    let model = models.into_iter().next().expect("invariant: a scene has at least one trial");
    StudyOutput { model, trials, ground_truth }
}

/// The rows of `iterations.csv`, header included; times in seconds.
pub fn iterations_csv(output: &StudyOutput, sample_period: f64) -> String {
    let mut csv = format!("{ITERATIONS_HEADER}\n");
    for (trial, result) in output.trials.iter().enumerate() {
        for (k, p) in result.pairs.iter().enumerate() {
            csv.push_str(&format!(
                "{trial},{k},{:.2},{:.2},{:.4},{},{},{},{:.2},{},{:.2},{}\n",
                p.total_time * sample_period,
                p.serial_time * sample_period,
                p.high_confidence_fraction,
                p.overlaps,
                p.corrections,
                p.wrongly_high,
                p.operator_idle as f64 * sample_period,
                p.switches,
                p.task_time * sample_period,
                u8::from(p.adversary),
            ));
        }
    }
    csv
}

/// T_total of the hand-built alternating schedule for the first trial's last confidence, if one
/// is feasible (a diagnostic of whether the passes can interleave at all).
pub fn alternating_time(output: &StudyOutput, s: &SandingScene) -> Option<f64> {
    let last = output.trials.first()?.pairs.iter().rfind(|p| !p.adversary)?;
    let (_, conf) = last.schedule.as_ref()?;
    let problem = Problem { model: &output.model, conf, team: s.study.team };
    alternating(&problem).map(|schedule| schedule.total_time())
}

/// The mean of `values`, 0 for none.
pub fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}
