//! `fleet run`: steps a scene's app and writes its outputs (docs/DESIGN.md, "Commands and outputs").
//!
//! A run writes into `DIR.incomplete` beside its final directory and renames it into place when
//! it finishes, so a directory under its final name is always complete.
//!
//! The run driver's parts: the saved state a run resumes from ([`state_file`]), the log of every
//! human-labelled pair ([`human_log`]), pretraining shared between runs ([`pretrained`]) and the
//! provenance every summary carries ([`provenance`]).

pub mod human_log;
pub mod pretrained;
pub mod provenance;
pub mod state_file;

use std::fs::{self, File};
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use fleet_framework::{
    AgentTime, CheckpointErrors, FleetMetrics, HumanDataset, StepRecord, StepTransitions, StopRequest,
    TrainingTotals,
};

use crate::run::human_log::HumanLog;

use crate::app::{AppOptions, build_app_with};
use crate::run::state_file::RunState;
use crate::scene::ResolvedScene;

/// How a run reports progress.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Progress {
    /// A live bar on a terminal, plain lines otherwise.
    #[default]
    Auto,
    /// Nothing.
    Quiet,
    /// Lines for a parent process to read (`fleet sweep` runs its cells so): about a hundred
    /// `progress DONE STEPS ROW` lines on stderr, ROW being the step's `metrics.csv` row.
    Lines,
}

/// Options of `fleet run` beyond the scene.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Output directory (default `runs/<scene>-<seed>`).
    pub out: Option<PathBuf>,
    /// Write `trace.jsonl`.
    pub trace: bool,
    /// Write `signals.bin` ([`fleet_framework::signals`]).
    pub signals: bool,
    /// Progress reporting.
    pub progress: Progress,
    /// Replace what `out` holds (otherwise a non-empty `out` is refused and left as it is).
    pub force: bool,
    /// Continue the interrupted run of this scene in `out` (its `DIR.incomplete`) from its last
    /// saved state, instead of starting one.
    pub resume: bool,
    /// A store of shared pretrainings ([`crate::run::pretrained`]) to start from, or add to.
    pub pretrained: Option<PathBuf>,
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// Where the outputs are.
    pub dir: PathBuf,
    /// Steps run.
    pub steps: u64,
    /// Metrics after the last step.
    pub metrics: FleetMetrics,
    /// Teleop pairs added to the human dataset D during the run.
    pub dataset: usize,
    /// Gradient steps taken during the run.
    pub training: TrainingTotals,
    /// Wall time of the steps.
    pub wall_seconds: f64,
    /// The step a resumed run continued from (`None`: it ran from the start).
    pub resumed_at: Option<u64>,
    /// Why the run could not save its state (a part that does not implement it), if it could
    /// not: such a run cannot be resumed.
    pub not_resumable: Option<String>,
    /// What the learner computed while the fleet stepped, if the agent counts it.
    pub learner: Option<LearnerSummary>,
    /// What the scene's optional models measure, by name, in the order `summary.json` lists
    /// them: `unreachable_time` (robot-steps out of the supervisors' reach, with the outage
    /// model), `switching_time` (human-steps spent taking over robots, with switching latency),
    /// `off_duty_time` (human-steps off shift or on a break, with a team whose availability
    /// varies); with robots that run elsewhere (a `Remote` environment), `unreachable_time`
    /// (robot-steps a robot was not heard from in time, or had not joined), `late_reports`,
    /// `refused_messages` (unknown robots, wrong keys), `unreadable_messages` and `robot_joins`.
    /// Empty without them.
    pub model_times: Vec<(&'static str, u64)>,
    /// What its `successes` count ([`fleet_framework::Environment::success_unit`]).
    pub success_unit: Option<&'static str>,
    /// What made the run ([`crate::run::provenance::json`]): version, commit, kernels, scene digest.
    pub provenance: serde_json::Value,
}

/// The learner's arithmetic over a run's steps, against the machine's f32 peak.
#[derive(Clone, Debug)]
pub struct LearnerSummary {
    /// Its products' floating-point operations during the steps, by part.
    pub work: fleet_framework::LearnerWork,
    /// Wall time in the agent's calls during the steps.
    pub agent_seconds: f64,
    /// The nominal f32 peak of the cores the learner ran on, where it could be told.
    pub peak: Option<fleet_policies::cpu::F32Peak>,
    /// The peak measured on this machine for the arithmetic of the products (f32 fused
    /// multiply-adds, or the bf16 instruction), all the learner's threads, GFLOP/s.
    pub measured_peak: f64,
}

impl LearnerSummary {
    /// GFLOP/s of the products over `seconds`.
    pub fn gflops_over(&self, seconds: f64) -> f64 {
        if seconds > 0.0 { self.work.product_flops() as f64 / seconds / 1e9 } else { 0.0 }
    }

    /// The share of the nominal f32 peak reached over `seconds`.
    pub fn share_over(&self, seconds: f64) -> Option<f64> {
        self.peak.as_ref().map(|p| self.gflops_over(seconds) / p.gflops())
    }

    /// The share of the measured peak reached over `seconds`.
    pub fn measured_share_over(&self, seconds: f64) -> f64 {
        self.gflops_over(seconds) / self.measured_peak
    }
}

impl RunSummary {
    /// Fleet steps per wall second.
    pub fn steps_per_second(&self) -> f64 {
        let run = self.steps - self.resumed_at.unwrap_or(0);
        if self.wall_seconds > 0.0 { run as f64 / self.wall_seconds } else { 0.0 }
    }
}

/// Why a run stopped before its outputs were complete.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A file operation failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What went wrong.
        error: std::io::Error,
    },
    /// The scene names a part the program does not have (nothing was written).
    #[error("{}: {error}", path.display())]
    Build {
        /// The scene file.
        path: PathBuf,
        /// The part and what is wrong with it.
        error: crate::app::BuildError,
    },
    /// The output directory holds something already and `force` was not given (nothing was
    /// written).
    #[error(
        "{}: {what} is already there; give --force to replace it, or --out another directory",
        path.display()
    )]
    Exists {
        /// The output directory.
        path: PathBuf,
        /// What it holds (`a finished run`).
        what: String,
    },
    /// An interrupted run of the same output directory is there and neither `--resume` nor
    /// `--force` was given (nothing was written or removed).
    #[error(
        "{}: an interrupted run is here ({saved}); continue it with the same command and `--resume {}` instead of `--out`, or give --force to start over and discard it",
        path.display(),
        dir.display()
    )]
    Interrupted {
        /// Its `DIR.incomplete`.
        path: PathBuf,
        /// The run's output directory.
        dir: PathBuf,
        /// What state it holds.
        saved: String,
    },
    /// `--resume` found nothing to continue, or a state that does not belong to this run.
    #[error("{}: {message}", path.display())]
    Resume {
        /// The run directory (or the file at fault).
        path: PathBuf,
        /// What is wrong, and what to do.
        message: String,
    },
    /// A part asked the run to stop ([`StopRequest`]) during step `step`, which was not written;
    /// the work directory keeps the outputs before it and the last saved state.
    #[error("{}: the run stopped in step {step}: {message}", path.display())]
    Stopped {
        /// The run's work directory (`DIR.incomplete`).
        path: PathBuf,
        /// The step that did not finish.
        step: u64,
        /// The part's reason.
        message: String,
    },
    /// A part stopped the run at its first step, before anything was run (no robot joined):
    /// nothing is written.
    #[error("the run did not start: {message}")]
    NotStarted {
        /// The part's reason.
        message: String,
    },
    /// The run ran to its end and its outputs are in `dir`, but a part's requirement was not
    /// met ([`fleet_framework::UnmetRequirement`]).
    #[error("{}: {message} (the run's outputs are there)", dir.display())]
    Unmet {
        /// The run's output directory.
        dir: PathBuf,
        /// The part's reason.
        message: String,
        /// The end-of-run table ([`summary_table`]), as a finished run prints it.
        table: String,
    },
    /// The saved state cannot be read.
    #[error(transparent)]
    State(#[from] crate::run::state_file::StateFileError),
    /// The agent could not save a checkpoint.
    #[error("{}: a checkpoint could not be saved: {message}", path.display())]
    Checkpoint {
        /// The checkpoint directory.
        path: PathBuf,
        /// The agent's reason.
        message: String,
    },
}

impl RunError {
    /// A failed file operation on `path`.
    pub fn io(path: &Path, error: std::io::Error) -> Self {
        Self::Io { path: path.to_owned(), error }
    }
}

fn io<T>(path: &Path, result: std::io::Result<T>) -> Result<T, RunError> {
    result.map_err(|error| RunError::io(path, error))
}

/// The default output directory of a scene: `runs/<scene>-<seed>`.
pub fn default_dir(resolved: &ResolvedScene) -> PathBuf {
    PathBuf::from("runs").join(format!("{}-{}", resolved.name(), resolved.scene.seed))
}

/// Refuses an output directory that holds something unless `force`: an empty or missing one is
/// fine.
pub fn check_out_dir(dir: &Path, force: bool) -> Result<(), RunError> {
    if force {
        return Ok(());
    }
    let entries = match fs::read_dir(dir) {
        Ok(entries) => entries.count(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(_) if dir.exists() => {
            return Err(RunError::Exists { path: dir.to_owned(), what: "a file".into() });
        }
        Err(e) => return Err(RunError::io(dir, e)),
    };
    let what = if dir.join("summary.json").is_file() {
        "a finished run".to_owned()
    } else {
        format!("a directory of {entries} entr{}", if entries == 1 { "y" } else { "ies" })
    };
    match entries {
        0 => Ok(()),
        _ => Err(RunError::Exists { path: dir.to_owned(), what }),
    }
}

/// What is left of a job `done` of `total` into it after `elapsed`: `about 2 min left`.
pub fn time_left(elapsed: Duration, done: u64, total: u64) -> String {
    if done == 0 {
        return "time left unknown".to_owned();
    }
    let left = elapsed.as_secs_f64() * (total.saturating_sub(done)) as f64 / done as f64;
    match left {
        s if s < 1.0 => "done in a moment".to_owned(),
        s if s < 90.0 => format!("about {s:.0} s left"),
        s if s < 5400.0 => format!("about {:.0} min left", s / 60.0),
        s => format!("about {:.1} h left", s / 3600.0),
    }
}

/// The directory a run writes into while it is in progress.
pub fn incomplete_dir(dir: &Path) -> PathBuf {
    let mut name = dir.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".incomplete");
    dir.with_file_name(name)
}

/// The file `--signals` writes in a run's directory ([`fleet_framework::signals`]).
pub const SIGNALS_FILE: &str = "signals.bin";

/// Runs the scene and writes `scene.ron`, `metrics.csv`, `summary.json` and, with `trace`,
/// `trace.jsonl`, with `signals`, `signals.bin`.
pub fn run(resolved: &ResolvedScene, options: &RunOptions) -> Result<RunSummary, RunError> {
    run_with(resolved, options, |_| {})
}

/// [`run`], after `register` has added the user's own parts to the app (see
/// [`build_app_with`]).
pub fn run_with(
    resolved: &ResolvedScene,
    options: &RunOptions,
    register: impl FnOnce(&mut bevy_app::App),
) -> Result<RunSummary, RunError> {
    let dir = options.out.clone().unwrap_or_else(|| default_dir(resolved));
    let work = incomplete_dir(&dir);
    let scene_text = resolved.to_ron();
    let state = starting_state(resolved, options, &dir, &work, &scene_text)?;
    let (trace, signals) = match &state {
        Some(state) => (state.trace_len.is_some(), state.signals_len.is_some()),
        None => (options.trace, options.signals),
    };

    // The app first: a scene naming a part that does not exist fails before anything is written.
    // A resumed app skips pretraining: the saved state replaces all it would compute.
    let app_options = AppOptions {
        trace,
        signals,
        checkpoints: Some(work.join("checkpoints")),
        announce_pretraining: options.progress == Progress::Auto && state.is_none(),
        skip_pretraining: state.is_some(),
        pretrained: options.pretrained.clone(),
        run_folder: Some(fleet_framework::RunFolder { dir: dir.clone(), resumed: options.resume }),
        ..AppOptions::default()
    };
    let mut app = build_app_with(resolved, app_options, register)
        .map_err(|error| RunError::Build { path: resolved.path.clone(), error })?;
    if let Some(state) = &state {
        fleet_framework::snapshot::restore(app.world_mut(), &state.parts).map_err(|e| RunError::Resume {
            path: work.join(crate::run::state_file::STATE_FILE),
            message: format!(
                "{e}; the run cannot be resumed from it. {}",
                crate::run::state_file::START_OVER
            ),
        })?;
    }
    let mut outputs = Outputs::open(&work, state.as_ref(), &app, [trace, signals], &scene_text)?;
    let first = state.as_ref().map_or(0, |s| s.steps_done);

    let steps = resolved.scene.fleet.steps;
    let every = state_interval(resolved);
    let scene_digest = crate::run::state_file::digest(scene_text.as_bytes());
    let mut not_resumable = None;
    let mut view = ProgressView::new(options.progress, steps, first);
    let work_before = fleet_framework::learner_work(app.world());
    let agent_time_before = app.world().get_resource::<AgentTime>().map_or(0.0, |t| t.seconds);
    let started = Instant::now();
    for done in first + 1..=steps {
        app.update();
        if let Some(message) = app.world_mut().get_resource_mut::<StopRequest>().and_then(|mut s| s.0.take())
        {
            // The step that asked is not written; what reached the disk before it stays, with the
            // state saved last, for `--resume`.
            outputs.sync()?;
            if state.is_none() && done == 1 {
                // Nothing ran: the new run's directory goes, as if it had never started.
                drop(outputs);
                io(&work, fs::remove_dir_all(&work))?;
                return Err(RunError::NotStarted { message });
            }
            return Err(RunError::Stopped { path: work, step: done, message });
        }
        let row = outputs.write_step(app.world())?;
        let reach = app
            .world()
            .get_resource::<fleet_framework::humans::Reachability>()
            .filter(|r| r.modelled)
            .map(|r| (r.reachable.iter().filter(|&&x| x).count(), r.reachable.len()));
        view.update(app.world().resource::<StepRecord>(), &row, reach);
        if crate::run::state_file::failpoint("after-step", done) {
            std::process::abort(); // as a crash would: buffered rows are lost
        }
        if not_resumable.is_none() && done < steps && done.is_multiple_of(every) {
            // The outputs so far reach the disk before the state that counts on them.
            let [metrics_len, trace_len, signals_len, human_log_len] = outputs.sync()?;
            match fleet_framework::snapshot::save(app.world()) {
                Ok(parts) => {
                    let state = RunState {
                        steps_done: done,
                        metrics_len: metrics_len.unwrap_or(0),
                        trace_len,
                        signals_len,
                        human_log_len: human_log_len.unwrap_or(0),
                        scene_digest,
                        parts,
                    };
                    crate::run::state_file::write(&work, &state)?;
                }
                Err(e) => {
                    if options.progress == Progress::Auto {
                        view.note(&format!("this run cannot be resumed if it stops: {e}"));
                    }
                    not_resumable = Some(e.to_string());
                }
            }
        }
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    let learner = fleet_framework::learner_work(app.world()).map(|work| LearnerSummary {
        work: work.since(&work_before.unwrap_or_default()),
        agent_seconds: app.world().get_resource::<AgentTime>().map_or(0.0, |t| t.seconds) - agent_time_before,
        peak: fleet_policies::cpu::f32_peak(fleet_policies::cpu::learner_threads()),
        measured_peak: fleet_policies::cpu::calibration()
            .peak_gflops(work.precision, fleet_policies::cpu::learner_threads()),
    });
    view.finish();
    outputs.finish()?;

    let world = app.world();
    if let Some(errors) = world.get_resource::<CheckpointErrors>()
        && let Some(first) = errors.0.first()
    {
        return Err(RunError::Checkpoint { path: work.join("checkpoints"), message: first.clone() });
    }
    let summary = RunSummary {
        dir: dir.clone(),
        steps,
        metrics: world.resource::<StepRecord>().metrics.clone(),
        dataset: world.resource::<HumanDataset>().len,
        training: world.get_resource::<TrainingTotals>().copied().unwrap_or_default(),
        wall_seconds,
        resumed_at: state.as_ref().map(|s| s.steps_done),
        not_resumable,
        learner,
        model_times: model_times(world),
        success_unit: world.get_resource::<fleet_framework::SuccessUnit>().map(|u| u.0),
        provenance: crate::run::provenance::json(&scene_text),
    };
    let unmet = world.get_resource::<fleet_framework::UnmetRequirement>().and_then(|u| u.0.clone());
    complete(&work, &dir, &summary)?;
    if let Some(message) = unmet {
        return Err(RunError::Unmet { dir, message, table: summary_table(&summary) });
    }
    Ok(summary)
}

/// The saved state a run continues from: the one in `work` when resuming (or none, said on
/// stderr, when the run stopped before its first); none for a new run, after checking that `dir`
/// may be written and that no interrupted run of it would be discarded.
fn starting_state(
    resolved: &ResolvedScene,
    options: &RunOptions,
    dir: &Path,
    work: &Path,
    scene_text: &str,
) -> Result<Option<RunState>, RunError> {
    if !options.resume {
        check_out_dir(dir, options.force)?;
        // An interrupted run of this output is kept unless the user says to discard it.
        if !options.force && work.join(crate::run::state_file::STATE_FILE).is_file() {
            let saved = match crate::run::state_file::read(work) {
                Ok(Some(state)) => format!("its state saved after {} steps", state.steps_done),
                _ => "a saved state that does not read".to_owned(),
            };
            return Err(RunError::Interrupted { path: work.to_owned(), dir: dir.to_owned(), saved });
        }
        return Ok(None);
    }
    let state = resume_state(dir, work, scene_text)?;
    if state.is_none() {
        eprintln!(
            "note: {}: no state was saved before the run stopped (the first is saved after {} steps, and only by a run whose parts can all save theirs): it starts again from step 0",
            work.display(),
            state_interval(resolved)
        );
    }
    Ok(state)
}

/// The files a run writes as it steps — `metrics.csv`, `trace.jsonl`, `signals.bin` and
/// `human_data.bin` in the work directory — created for a new run, or cut back to their lengths
/// at the saved state for a resumed one.
struct Outputs {
    metrics_path: PathBuf,
    metrics: csv::Writer<BufWriter<File>>,
    trace_path: PathBuf,
    trace: Option<BufWriter<File>>,
    signals_path: PathBuf,
    /// `signals.bin`, and whether its header is still to be written (a new file).
    signals: Option<(BufWriter<File>, bool)>,
    log_path: PathBuf,
    human_log: HumanLog,
}

impl Outputs {
    /// Opens them in `work`; a new run's directory is made afresh, with its `scene.ron`.
    fn open(
        work: &Path,
        state: Option<&RunState>,
        app: &bevy_app::App,
        [trace, signals]: [bool; 2],
        scene_text: &str,
    ) -> Result<Self, RunError> {
        let metrics_path = work.join("metrics.csv");
        let trace_path = work.join("trace.jsonl");
        let signals_path = work.join(SIGNALS_FILE);
        let log_path = work.join(crate::run::human_log::HUMAN_LOG);
        let spaces = &app.world().resource::<fleet_framework::EnvironmentSpaces>().0;
        let (metrics_file, trace_file, signals_file, human_log) = match state {
            Some(state) => {
                let metrics = reopen(&metrics_path, state.metrics_len)?;
                let trace = state.trace_len.map(|len| reopen(&trace_path, len)).transpose()?;
                let signals = state
                    .signals_len
                    .map(|len| reopen(&signals_path, len).map(|f| (f, len == 0)))
                    .transpose()?;
                let logged = app.world().resource::<HumanDataset>().len;
                let log = HumanLog::reopen(reopen(&log_path, state.human_log_len)?, logged, spaces);
                (metrics, trace, signals, log)
            }
            None => {
                if work.exists() {
                    io(work, fs::remove_dir_all(work))?;
                }
                io(work, fs::create_dir_all(work))?;
                io(&work.join("scene.ron"), fs::write(work.join("scene.ron"), scene_text))?;
                let metrics = io(&metrics_path, File::create(&metrics_path))?;
                let trace = trace.then(|| io(&trace_path, File::create(&trace_path))).transpose()?;
                let signals = signals
                    .then(|| io(&signals_path, File::create(&signals_path)).map(|f| (f, true)))
                    .transpose()?;
                (metrics, trace, signals, io(&log_path, HumanLog::create(&log_path, spaces))?)
            }
        };
        let mut metrics = csv::Writer::from_writer(BufWriter::new(metrics_file));
        if state.is_none() {
            io(&metrics_path, metrics.write_record(FleetMetrics::CSV_COLUMNS).map_err(std::io::Error::from))?;
        }
        let trace = trace_file.map(BufWriter::new);
        let signals = signals_file.map(|(file, new)| (BufWriter::new(file), new));
        Ok(Self { metrics_path, metrics, trace_path, trace, signals_path, signals, log_path, human_log })
    }

    /// Writes the step `world` just took: its teleoperated pairs first (they reach the operating
    /// system before the step is reported), then its `metrics.csv` row and trace line. Returns
    /// the row.
    fn write_step(&mut self, world: &bevy_ecs::world::World) -> Result<[String; 10], RunError> {
        let record = world.resource::<StepRecord>();
        let (transitions, dataset) = (world.resource::<StepTransitions>(), world.resource::<HumanDataset>());
        io(&self.log_path, self.human_log.append(record.t, transitions, dataset))?;
        let row = record.metrics.csv_record(record.t);
        io(&self.metrics_path, self.metrics.write_record(&row).map_err(std::io::Error::from))?;
        if let (Some(file), Some(line)) = (self.trace.as_mut(), record.trace.as_deref()) {
            io(&self.trace_path, file.write_all(line.as_bytes()).and_then(|()| file.write_all(b"\n")))?;
        }
        if let Some((file, header_due)) = self.signals.as_mut() {
            let signals = world.resource::<fleet_framework::signals::Signals>();
            if std::mem::take(header_due) {
                let header = signals.header.expect("invariant: the signals plugin writes a header");
                io(&self.signals_path, file.write_all(&header.to_bytes()))?;
            }
            io(&self.signals_path, file.write_all(&signals.bytes))?;
        }
        Ok(row)
    }

    /// Flushes everything to disk and returns the files' lengths (metrics, trace, signals, human
    /// log; `None` for a file the run does not write), which a saved state records.
    fn sync(&mut self) -> Result<[Option<u64>; 4], RunError> {
        io(&self.metrics_path, self.metrics.flush())?;
        let metrics_len = io(&self.metrics_path, sync(self.metrics.get_ref().get_ref()))?;
        let trace_len = match self.trace.as_mut() {
            Some(file) => Some(io(&self.trace_path, file.flush().and_then(|()| sync(file.get_ref())))?),
            None => None,
        };
        let signals_len = match self.signals.as_mut() {
            Some((file, _)) => {
                Some(io(&self.signals_path, file.flush().and_then(|()| sync(file.get_ref())))?)
            }
            None => None,
        };
        let human_log_len = io(&self.log_path, self.human_log.sync())?;
        Ok([Some(metrics_len), trace_len, signals_len, Some(human_log_len)])
    }

    /// Flushes them at the run's end.
    fn finish(mut self) -> Result<(), RunError> {
        io(&self.metrics_path, self.metrics.flush())?;
        if let Some(file) = self.trace.as_mut() {
            io(&self.trace_path, file.flush())?;
        }
        if let Some((file, _)) = self.signals.as_mut() {
            io(&self.signals_path, file.flush())?;
        }
        io(&self.log_path, self.human_log.sync()).map(drop)
    }
}

/// Completes a run: its `summary.json` written, the state it no longer needs removed, and the
/// work directory moved into place as `dir`.
fn complete(work: &Path, dir: &Path, summary: &RunSummary) -> Result<(), RunError> {
    let summary_path = work.join("summary.json");
    io(&summary_path, fs::write(&summary_path, summary_json(summary)))?;
    // Complete: nothing left to resume.
    for name in
        [crate::run::state_file::STATE_FILE.to_owned(), format!("{}.tmp", crate::run::state_file::STATE_FILE)]
    {
        let path = work.join(name);
        if path.exists() {
            io(&path, fs::remove_file(&path))?;
        }
    }
    install(work, dir)
}

/// Steps between two saved states: the scene's `checkpoint_every`, or a tenth of the run.
pub fn state_interval(resolved: &ResolvedScene) -> u64 {
    match resolved.scene.checkpoint_every {
        0 => resolved.scene.fleet.steps.div_ceil(10).max(1),
        every => every,
    }
}

/// Flushes `file` to disk and returns its length.
fn sync(file: &File) -> std::io::Result<u64> {
    file.sync_data()?;
    Ok(file.metadata()?.len())
}

/// Opens an output of an interrupted run to continue it: cut back to `len`, the length it had
/// when the state was saved (rows written after it are written again, the same).
fn reopen(path: &Path, len: u64) -> Result<File, RunError> {
    let file = io(path, fs::OpenOptions::new().write(true).open(path))?;
    let found = io(path, file.metadata())?.len();
    if found < len {
        return Err(RunError::Resume {
            path: path.to_owned(),
            message: format!(
                "{found} bytes, shorter than the {len} it had when the run's state was saved: it was changed since, and the run cannot be resumed. {}",
                crate::run::state_file::START_OVER
            ),
        });
    }
    io(path, file.set_len(len))?;
    let mut file = file;
    io(path, std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0)))?;
    Ok(file)
}

/// The state `--resume` continues from: `None` when the run stopped before its first state was
/// saved (it starts again from step 0). Nothing is changed on the way.
/// The first line (from 1) where `a` and `b` differ, and that line of each, trimmed (an empty one
/// past the end of the shorter).
pub fn first_difference<'a>(a: &'a str, b: &'a str) -> (usize, &'a str, &'a str) {
    let line = a
        .lines()
        .zip(b.lines())
        .position(|(x, y)| x != y)
        .unwrap_or_else(|| a.lines().count().min(b.lines().count()));
    (line + 1, a.lines().nth(line).unwrap_or("").trim(), b.lines().nth(line).unwrap_or("").trim())
}

fn resume_state(dir: &Path, work: &Path, scene_text: &str) -> Result<Option<RunState>, RunError> {
    let error = |path: &Path, message: String| RunError::Resume { path: path.to_owned(), message };
    if !work.is_dir() {
        return Err(match dir.join("summary.json").is_file() {
            true => error(dir, "the run is complete: there is nothing to resume".into()),
            false => error(
                work,
                "no interrupted run is here (a run writes into DIR.incomplete until it finishes)".into(),
            ),
        });
    }
    let scene_path = work.join("scene.ron");
    let written = fs::read_to_string(&scene_path).map_err(|e| error(&scene_path, e.to_string()))?;
    if written != scene_text {
        let (line, there, here) = first_difference(&written, scene_text);
        return Err(error(
            &scene_path,
            format!(
                "the interrupted run is of another scene (from line {line}: `{there}` there, `{here}` here): resume it with the scene it was started with, e.g. `fleet run {} --resume {}`",
                scene_path.display(),
                dir.display()
            ),
        ));
    }
    let Some(state) = crate::run::state_file::read(work)? else { return Ok(None) };
    if state.scene_digest != crate::run::state_file::digest(scene_text.as_bytes()) {
        return Err(error(
            &work.join(crate::run::state_file::STATE_FILE),
            format!(
                "the state was saved for another scene than the run's scene.ron: the run cannot be resumed. {}",
                crate::run::state_file::START_OVER
            ),
        ));
    }
    Ok(Some(state))
}

/// Moves the finished `work` directory to `dir`, replacing an older run there only now.
fn install(work: &Path, dir: &Path) -> Result<(), RunError> {
    if dir.exists() {
        let mut name = dir.file_name().map(|n| n.to_os_string()).unwrap_or_default();
        name.push(format!(".replaced-{}", std::process::id()));
        let old = dir.with_file_name(name);
        io(dir, fs::rename(dir, &old))?;
        io(dir, fs::rename(work, dir))?;
        io(&old, fs::remove_dir_all(&old))?;
    } else {
        io(dir, fs::rename(work, dir))?;
    }
    Ok(())
}

/// The times the run's optional models measured (see [`RunSummary::model_times`]).
fn model_times(world: &bevy_ecs::world::World) -> Vec<(&'static str, u64)> {
    use fleet_framework::{connectivity::Connectivity, latency::SwitchLatency, team::TeamState};
    let mut times = Vec::new();
    if let Some(c) = world.get_resource::<Connectivity>() {
        times.push(("unreachable_time", c.unreachable_time));
    }
    #[cfg(feature = "remote")]
    if let Some(env) = world.get_resource::<fleet_framework::Env<fleet_remote::RemoteEnvironment>>() {
        let c = env.env.counts();
        times.push(("unreachable_time", c.unreachable_time));
        times.push(("late_reports", c.late_reports));
        times.push(("refused_messages", c.refused));
        times.push(("unreadable_messages", c.unreadable));
        times.push(("robot_joins", c.joins));
    }
    if let Some(l) = world.get_resource::<SwitchLatency>().filter(|l| l.modelled) {
        times.push(("switching_time", l.switching_time));
    }
    let varies = world.get_resource::<fleet_framework::humans::Duty>().is_some_and(|d| d.modelled);
    if let Some(t) = world.get_resource::<TeamState>().filter(|_| varies) {
        times.push(("off_duty_time", t.off_duty_time));
    }
    times
}

fn summary_json(s: &RunSummary) -> String {
    let m = &s.metrics;
    let value = serde_json::json!({
        "t": s.steps.saturating_sub(1),
        "successes": m.successes,
        "hard_resets": m.hard_resets,
        "violations": m.violations,
        "idle_time": m.idle_time,
        "human_actions": m.human_actions,
        "switches": m.switches,
        "reward": m.reward,
        "rohe": m.rohe(),
        "waiting_time": m.waiting_time,
        "success_unit": s.success_unit,
        "dataset_size": s.dataset,
        "policy_updates": s.training.policy_updates,
        "critic_updates": s.training.critic_updates,
        "wall_seconds": s.wall_seconds,
        "steps_per_second": s.steps_per_second(),
    });
    let mut value = value;
    if let Some(map) = value.as_object_mut() {
        for &(name, time) in &s.model_times {
            map.insert(name.into(), time.into());
        }
        if let Some(learner) = &s.learner {
            map.insert("learner".into(), learner_json(learner, s.wall_seconds));
        }
        map.insert("provenance".into(), s.provenance.clone());
    }
    let mut text = serde_json::to_string_pretty(&value).expect("invariant: the summary serializes");
    text.push('\n');
    text
}

/// `summary.json`'s `learner`: the products' GFLOP (by part, Adam's parameter updates apart),
/// their rate over the steps and over the agent's own time, the precision they ran in, and the
/// share of the peak measured here for that arithmetic and of the nominal f32 peak.
fn learner_json(l: &LearnerSummary, wall_seconds: f64) -> serde_json::Value {
    let flops: serde_json::Map<String, serde_json::Value> =
        l.work.parts().iter().map(|&(name, n)| (name.to_owned(), n.into())).collect();
    let round = |v: f64, places: i32| (v * 10f64.powi(places)).round() / 10f64.powi(places);
    serde_json::json!({
        "gflop": round(l.work.product_flops() as f64 / 1e9, 3),
        "gflop_per_s": round(l.gflops_over(wall_seconds), 3),
        "agent_seconds": l.agent_seconds,
        "gflop_per_s_in_agent": round(l.gflops_over(l.agent_seconds), 3),
        "precision": (!l.work.precision.is_empty()).then_some(l.work.precision),
        "bf16_kernel": (l.work.precision == "Bf16").then(|| fleet_policies::bf16::kernel().name()),
        "measured_peak_gflop_per_s": round(l.measured_peak, 3),
        "share_of_measured_peak": round(l.measured_share_over(wall_seconds), 4),
        "share_of_measured_peak_in_agent": round(l.measured_share_over(l.agent_seconds), 4),
        "measured": fleet_policies::cpu::calibration().to_string(),
        "f32_peak_gflop_per_s": l.peak.as_ref().map(|p| round(p.gflops(), 3)),
        "share_of_peak": l.share_over(wall_seconds).map(|v| round(v, 4)),
        "share_of_peak_in_agent": l.share_over(l.agent_seconds).map(|v| round(v, 4)),
        "peak": l.peak.as_ref().map(ToString::to_string),
        "cpu_features": fleet_policies::cpu::features(),
        "flops": flops,
    })
}

/// The live view of a run: an indicatif bar on a terminal, a line per tenth otherwise.
struct ProgressView {
    bar: Option<indicatif::ProgressBar>,
    plain: bool,
    lines: bool,
    steps: u64,
    next_line: u64,
    last_message: Instant,
    started: Instant,
    first: u64,
}

impl ProgressView {
    fn new(progress: Progress, steps: u64, first: u64) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = (progress == Progress::Auto && terminal).then(|| {
            let bar = indicatif::ProgressBar::new(steps);
            bar.set_position(first);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {pos}/{len} steps ({per_sec}, eta {eta}) {msg}",
                )
                .expect("invariant: the template is valid")
                .progress_chars("=> "),
            );
            bar
        });
        Self {
            bar,
            plain: progress == Progress::Auto && !terminal,
            lines: progress == Progress::Lines,
            steps,
            next_line: first
                + if progress == Progress::Lines { steps.div_ceil(100) } else { steps.div_ceil(10) },
            first,
            last_message: Instant::now() - Duration::from_secs(1),
            started: Instant::now(),
        }
    }

    /// After a step: its record, its `metrics.csv` row and, where reachability is modelled, how
    /// many robots are reachable of how many.
    fn update(&mut self, record: &StepRecord, row: &[String], reach: Option<(usize, usize)>) {
        let reach = reach.map_or_else(String::new, |(r, n)| format!(" · reachable {r}/{n}"));
        let done = record.t + 1;
        if self.lines {
            if done >= self.next_line || done == self.steps {
                eprint!("progress {done} {} {}", self.steps, csv_line(row));
                self.next_line = done + self.steps.div_ceil(100);
            }
        } else if let Some(bar) = &self.bar {
            bar.set_position(done);
            if self.last_message.elapsed() > Duration::from_millis(100) {
                bar.set_message(format!("{}{reach}", live_metrics(&record.metrics)));
                self.last_message = Instant::now();
            }
        } else if self.plain && (done >= self.next_line || done == self.steps) {
            let left = time_left(self.started.elapsed(), done - self.first, self.steps - self.first);
            eprintln!("step {done}/{} ({left}): {}{reach}", self.steps, live_metrics(&record.metrics));
            self.next_line = done + self.steps.div_ceil(10);
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }

    /// A line for the person watching, above the bar if there is one.
    fn note(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.println(format!("note: {line}")),
            None => eprintln!("note: {line}"),
        }
    }
}

fn live_metrics(m: &FleetMetrics) -> String {
    let rohe = m.rohe().map_or_else(|| "-".to_owned(), |r| format!("{r:.2}"));
    format!(
        "successes {} · hard resets {} · idle {} · human actions {} · ROHE {rohe}",
        m.successes, m.violations, m.idle_time, m.human_actions
    )
}

/// The summary table printed at the end of `fleet run`.
pub fn summary_table(s: &RunSummary) -> String {
    let m = &s.metrics;
    let rohe = m.rohe().map_or_else(|| "-".to_owned(), |r| format!("{r:.3}"));
    let rows = [
        ("successes", m.successes.to_string()),
        ("hard resets (violations)", m.violations.to_string()),
        ("completed resets", m.hard_resets.to_string()),
        ("idle time", m.idle_time.to_string()),
        ("waiting time", m.waiting_time.to_string()),
        ("human actions", m.human_actions.to_string()),
        ("switches", m.switches.to_string()),
        ("reward", m.reward.to_string()),
        ("ROHE", rohe),
        ("teleop pairs", s.dataset.to_string()),
        ("policy updates", s.training.policy_updates.to_string()),
    ];
    // What the scene's optional models measured: robots out of reach, switching, off duty.
    let times: Vec<(String, String)> =
        s.model_times.iter().map(|(name, time)| (name.replace('_', " "), time.to_string())).collect();
    let rows: Vec<(String, String)> =
        rows.into_iter().map(|(name, value)| (name.to_owned(), value)).chain(times).collect();
    let resumed = s.resumed_at.map_or_else(String::new, |t| format!(" (resumed after {t} steps)"));
    let mut out = format!(
        "{} steps{resumed} in {:.2} s ({:.0} steps/s) → {}\n",
        s.steps,
        s.wall_seconds,
        s.steps_per_second(),
        s.dir.display()
    );
    let width = rows.iter().map(|(name, _)| name.chars().count()).max().unwrap_or(0) + 2;
    for (name, value) in rows {
        out.push_str(&format!("  {name:<width$}{value:>12}\n"));
    }
    if let Some(l) = &s.learner {
        let arithmetic = match l.work.precision {
            "Bf16" => format!("bf16 ({})", fleet_policies::bf16::kernel().name()),
            _ => "f32".to_owned(),
        };
        out.push_str(&format!(
            "  learner: {:.1} GFLOP in {arithmetic} products, {:.1} GFLOP/s over the steps, {:.0}% of the \
             {:.0} GFLOP/s measured here ({:.0}% in the agent's own time)",
            l.work.product_flops() as f64 / 1e9,
            l.gflops_over(s.wall_seconds),
            100.0 * l.measured_share_over(s.wall_seconds),
            l.measured_peak,
            100.0 * l.measured_share_over(l.agent_seconds),
        ));
        match (&l.peak, l.share_over(s.wall_seconds)) {
            (Some(peak), Some(share)) => out.push_str(&format!(
                "\n           {:.0}% of the nominal f32 peak of {:.0} GFLOP/s ({peak})\n",
                100.0 * share,
                peak.gflops(),
            )),
            _ => out.push_str(" (this machine's nominal f32 peak is not known)\n"),
        }
    }
    out
}

/// One CSV record as a line (with its newline), quoted where a field needs it.
pub fn csv_line<I, T>(fields: I) -> String
where
    I: IntoIterator<Item = T>,
    T: AsRef<[u8]>,
{
    let mut writer = csv::Writer::from_writer(Vec::with_capacity(128));
    writer.write_record(fields).expect("invariant: writing to memory succeeds");
    String::from_utf8(writer.into_inner().expect("invariant: flushing to memory succeeds"))
        .expect("invariant: the fields are text")
}
