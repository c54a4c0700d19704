//! `fleet schedule`: the corrective shared-autonomy study of a sanding scene (docs/DESIGN.md, "Commands and
//! outputs"), its outputs written.
//!
//! The study itself is `fleet_corrective::driver` (re-exported here): each trial generates and
//! aligns its own demonstrations, then runs an app with the corrective plugin, one update per
//! control step, until its rounds of executions (one per robot) are done; the trials run on the
//! machine's cores. This crate adds what the command does around it: the file-kind check, the
//! progress, the summary, and the outputs, written into `DIR.incomplete` and renamed into place
//! when complete; a session of one operator round by round ([`session`]), its clock ([`clock`])
//! and the study's figures ([`plot`], feature `plot`). The operator station that serves a
//! session to a person is `fleet-servers`' `station`.

pub mod clock;
#[cfg(feature = "plot")]
pub mod plot;
pub mod session;

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use fleet_corrective::driver::{
    ITERATIONS_HEADER, ModelConfig, ResolvedSandingScene, SandingScene, StudyOutput, iterations_csv, learn,
    study, to_ron,
};
use fleet_corrective::driver::{alternating_time, mean};
use fleet_framework::scene::SceneError;

use fleet_driver::run::{Progress, RunError, check_out_dir, incomplete_dir, time_left};

/// Reads a sanding scene, applies `overrides` and checks every value; an error names the file,
/// line, column and field (or the override), and a file of another kind names the command that
/// takes it.
pub fn load(path: &Path, overrides: &[String]) -> Result<ResolvedSandingScene, SceneError> {
    if let Some(error) = fleet_driver::scene::wrong_kind(path, "SandingScene") {
        return Err(error);
    }
    fleet_corrective::driver::load(path, overrides)
}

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
        "sampler": s.study.sampler.name(),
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
