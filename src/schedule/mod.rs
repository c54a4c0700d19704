//! `fleet schedule`: the corrective shared-autonomy study of a sanding scene (DESIGN.md, "CLI and
//! outputs").
//!
//! Each trial generates and aligns its own demonstrations, then runs an app with the corrective
//! plugin, one update per control step, until its rounds of executions (one per robot) are done;
//! the trials run on the machine's cores. Outputs are written into `DIR.incomplete` and renamed
//! into place when complete.

#[cfg(feature = "plot")]
pub mod plot;

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

use bevy_app::App;
use fleet_corrective::CorrectiveError;
use fleet_corrective::confidence::ConfidenceConfig;
use fleet_corrective::demonstrations::{SandingTaskConfig, demonstrations};
use fleet_corrective::sampler::{Problem, SamplerRegistry, alternating};
use fleet_corrective::study::{StudyConfig, TrialResult, ground_truth_high_confidence, run_trial_in};
use fleet_corrective::warping::{TaskModel, WarpWeights};
use fleet_framework::Registry;
use fleet_framework::rng::stream;
use fleet_framework::scene::{self, SceneError};
use serde::{Deserialize, Serialize};

use crate::run::{Progress, RunError, check_out_dir, incomplete_dir, time_left};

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
                return Err(CorrectiveError::Invalid {
                    field: field.into(),
                    message: "must be positive".into(),
                });
            }
        }
        if !(self.correction_scale.is_finite() && self.correction_scale >= 0.0) {
            return Err(CorrectiveError::Invalid {
                field: "correction_scale".into(),
                message: "must not be negative".into(),
            });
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
    if let Some(error) = crate::scene::wrong_kind(path, "SandingScene") {
        return Err(error);
    }
    let parsed: SandingScene = scene::load(path, overrides)?;
    let section = |name: &str, result: Result<(), CorrectiveError>| {
        result.map_err(|CorrectiveError::Invalid { field, message }| (format!("{name}.{field}"), message))
    };
    let checked = section("task", parsed.task.check())
        .and_then(|()| section("model", parsed.model.check()))
        .and_then(|()| section("confidence", parsed.confidence.check()))
        .and_then(|()| section("study", parsed.study.check_with(&samplers())));
    if let Err((field, message)) = checked {
        let overridden = overrides.iter().find(|o| {
            let set = o.split_once('=').map_or(o.as_str(), |(p, _)| p.trim());
            field == set || field.starts_with(&format!("{set}."))
        });
        if let Some(assignment) = overridden {
            return Err(SceneError::Override { assignment: assignment.clone(), field, message });
        }
        let located = fs::read_to_string(path).ok().and_then(|t| scene::locate_field(&t, &field));
        return Err(match located {
            Some((line, column)) => SceneError::Parse { path: path.to_owned(), line, column, field, message },
            None => SceneError::Invalid { path: path.to_owned(), field, message },
        });
    }
    Ok(ResolvedSandingScene { scene: parsed, path: path.to_owned() })
}

/// The study as resolved (overrides applied, defaults filled in): what a run of it records as its
/// `scene.ron`.
pub fn to_ron(resolved: &ResolvedSandingScene) -> String {
    scene::to_ron(&resolved.scene)
}

/// The samplers studies can name: the built-in ones, or those a program keeps in the registry in
/// scope (`registry.extend(samplers)`, then `fleet::cli::main_with(registry)`; see
/// `examples/custom_sampler.rs`).
pub fn samplers() -> SamplerRegistry {
    Registry::current_extension::<SamplerRegistry>().unwrap_or_default()
}

/// The header of `iterations.csv`.
pub const ITERATIONS_HEADER: &str = "trial,iteration,total_time,serial_time,high_confidence_fraction,overlaps,\
corrections,wrongly_high,operator_idle,switches,task_time,adversary";

/// What a finished study reports.
#[derive(Clone, Debug)]
pub struct ScheduleSummary {
    /// Where the outputs are.
    pub dir: PathBuf,
    /// Mean T_total (s) of the first schedule of each trial.
    pub first_total_time: f64,
    /// Mean T_total (s) of the last schedule of each trial.
    pub last_total_time: f64,
    /// Mean high-confidence share of the last schedule of each trial.
    pub last_high_confidence: f64,
    /// The ground truth high-confidence share.
    pub ground_truth_high_confidence: f64,
    /// Steps with a low-confidence robot and no operator at it, over the study's executions.
    pub overlaps: usize,
    /// The same over the adversary's executions.
    pub adversary_overlaps: usize,
    /// Wall time spent sampling schedules.
    pub sampling_seconds: f64,
    /// Schedules sampled.
    pub schedules: usize,
}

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
    // Read on this thread: the registry in scope is this thread's.
    let samplers = samplers();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(s.study.trials).max(1);
    let (sender, receiver) = std::sync::mpsc::channel::<()>();
    let mut results: Vec<Option<(TaskModel, TrialResult)>> = (0..s.study.trials).map(|_| None).collect();
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|worker| {
                let (sender, samplers) = (sender.clone(), &samplers);
                scope.spawn(move || {
                    (worker..s.study.trials)
                        .step_by(threads)
                        .map(|k| {
                            let model = learn(s, k);
                            let mut app = App::new();
                            app.insert_resource(samplers.clone());
                            let trial =
                                run_trial_in(app, &model, &s.task, s.confidence, &s.study, s.seed, k, || {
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
fn alternating_time(output: &StudyOutput, s: &SandingScene) -> Option<f64> {
    let last = output.trials.first()?.pairs.iter().rfind(|p| !p.adversary)?;
    let (_, conf) = last.schedule.as_ref()?;
    let problem = Problem { model: &output.model, conf, team: s.study.team };
    alternating(&problem).map(|schedule| schedule.total_time())
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// Runs the study and writes `scene.ron`, `iterations.csv`, `summary.json` and the pictures
/// (`study.svg`, `study.png`) into `out` (default `runs/<scene>-<seed>`).
/// A directory holding something already is refused unless `force`.
pub fn run(
    resolved: &ResolvedSandingScene,
    out: Option<PathBuf>,
    force: bool,
    progress: Progress,
) -> Result<ScheduleSummary, RunError> {
    let s = &resolved.scene;
    let dir = out.unwrap_or_else(|| PathBuf::from("runs").join(format!("{}-{}", resolved.name(), s.seed)));
    check_out_dir(&dir, force)?;
    let work = incomplete_dir(&dir);
    let io = |path: &Path, r: std::io::Result<()>| r.map_err(|error| RunError::io(path, error));

    let mut view = StudyProgress::new(progress);
    let output = study(resolved, |done, total| view.update(done, total));
    view.finish();
    let dt = s.task.sample_period();
    let sampling: Duration = output.trials.iter().map(|t| t.sampling).sum();
    let schedules: usize = output.trials.iter().map(|t| t.schedules).sum();
    let firsts = || output.trials.iter().filter_map(|t| t.pairs.first());
    let lasts = || output.trials.iter().filter_map(|t| t.pairs.iter().rfind(|p| !p.adversary));
    let all = || output.trials.iter().flat_map(|t| t.pairs.iter().filter(|p| !p.adversary));
    let attacked = || output.trials.iter().flat_map(|t| t.pairs.iter().filter(|p| p.adversary));
    let summary = ScheduleSummary {
        dir: dir.clone(),
        first_total_time: mean(firsts().map(|p| p.total_time * dt)),
        last_total_time: mean(lasts().map(|p| p.total_time * dt)),
        last_high_confidence: mean(lasts().map(|p| p.high_confidence_fraction)),
        ground_truth_high_confidence: output.ground_truth,
        overlaps: all().map(|p| p.overlaps).sum(),
        adversary_overlaps: attacked().map(|p| p.overlaps).sum(),
        sampling_seconds: sampling.as_secs_f64(),
        schedules,
    };
    let json = serde_json::json!({
        "ground_truth_high_confidence": output.ground_truth,
        "sampling_iterations": s.study.sampling_iterations,
        "sampling_seconds": summary.sampling_seconds,
        "sampling_seconds_per_schedule": summary.sampling_seconds / schedules.max(1) as f64,
        "schedules": schedules,
        "trials": s.study.trials,
        "executions": s.study.executions,
        "reference_samples": output.model.len(),
        "sample_period": dt,
        "first_total_time_mean": summary.first_total_time,
        "last_total_time_mean": summary.last_total_time,
        "first_serial_time_mean": mean(firsts().map(|p| p.serial_time * dt)),
        "last_serial_time_mean": mean(lasts().map(|p| p.serial_time * dt)),
        "first_high_confidence_mean": mean(firsts().map(|p| p.high_confidence_fraction)),
        "last_high_confidence_mean": summary.last_high_confidence,
        "executed_time_mean_last": mean(lasts().map(|p| p.executed_steps as f64 * dt)),
        "overlaps": summary.overlaps,
        "corrections": all().map(|p| p.corrections).sum::<usize>(),
        "robots": s.study.team.robots,
        "operators": s.study.team.operators,
        "sampler": s.study.sampler,
        "last_wrongly_high_mean": mean(lasts().map(|p| p.wrongly_high as f64)),
        "last_operator_idle_mean": mean(lasts().map(|p| p.operator_idle as f64 * dt)),
        "last_switches_mean": mean(lasts().map(|p| p.switches as f64)),
        "last_task_time_mean": mean(lasts().map(|p| p.task_time * dt)),
        "adversary_rounds": s.study.adversary_rounds,
        "adversary_executions": attacked().count() * s.study.team.robots,
        "adversary_overlaps": summary.adversary_overlaps,
        "adversary_closest_handover_min": (s.study.team.operators == 1)
            .then(|| attacked().filter_map(|p| p.closest_handover).min())
            .flatten(),
        "adversary_closest_call_min": attacked().filter_map(|p| p.closest_call).min(),
        "alternating_schedule_time": alternating_time(&output, s).map(|t| t * dt),
    });

    if work.exists() {
        fs::remove_dir_all(&work).map_err(|error| RunError::io(&work, error))?;
    }
    io(&work, fs::create_dir_all(&work))?;
    io(&work.join("scene.ron"), fs::write(work.join("scene.ron"), to_ron(resolved)))?;
    io(&work.join("iterations.csv"), fs::write(work.join("iterations.csv"), iterations_csv(&output, dt)))?;
    let text = serde_json::to_string_pretty(&json).expect("invariant: the summary serializes") + "\n";
    io(&work.join("summary.json"), fs::write(work.join("summary.json"), text))?;
    // The pictures, where this build draws them (the `plot` feature).
    #[cfg(feature = "plot")]
    for (name, result) in [
        ("study.svg", plot::svg(&output, dt, &work.join("study.svg"))),
        ("study.png", plot::png(&output, dt, &work.join("study.png"))),
    ] {
        result.map_err(|e| RunError::io(&work.join(name), std::io::Error::other(e)))?;
    }
    if dir.exists() {
        fs::remove_dir_all(&dir).map_err(|error| RunError::io(&dir, error))?;
    }
    fs::rename(&work, &dir).map_err(|error| RunError::io(&dir, error))?;
    Ok(summary)
}

/// The live view of a study: a bar with its ETA on a terminal, a line per tenth otherwise.
struct StudyProgress {
    bar: Option<indicatif::ProgressBar>,
    plain: bool,
    next_line: u64,
    started: std::time::Instant,
}

impl StudyProgress {
    fn new(progress: Progress) -> Self {
        let terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
        Self {
            bar: None,
            plain: progress == Progress::Auto && !terminal,
            next_line: 0,
            started: std::time::Instant::now(),
        }
        .with_bar(progress == Progress::Auto && terminal)
    }

    fn with_bar(mut self, bar: bool) -> Self {
        self.bar = bar.then(|| {
            let bar = indicatif::ProgressBar::new(0);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {pos}/{len} rounds of executions (eta {eta})",
                )
                .expect("invariant: the template is valid")
                .progress_chars("=> "),
            );
            bar
        });
        self
    }

    fn update(&mut self, done: u64, total: u64) {
        if let Some(bar) = &self.bar {
            bar.set_length(total);
            bar.set_position(done);
        } else if self.plain && (done >= self.next_line || done == total) {
            let left = time_left(self.started.elapsed(), done, total);
            eprintln!("round of executions {done}/{total} ({left})");
            self.next_line = done + total.div_ceil(10);
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
