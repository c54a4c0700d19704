//! Building the fleet app of a scene: the facade that picks each plugin from the scene's enums.

use bevy_app::App;
use fleet_framework::prelude::*;
use fleet_framework::steps::Steps;
use fleet_framework::{AgentContext, Checkpoints, ConfigError, rng};

use crate::scene::ResolvedScene;

/// Options of an app that do not belong in the scene.
#[derive(Clone, Debug, Default)]
pub struct AppOptions {
    /// Build a trace line every step.
    pub trace: bool,
    /// Record every robot's signals every step ([`fleet_framework::signals`]).
    pub signals: bool,
    /// Fail when two unordered systems touch the same data.
    pub strict_ambiguity: bool,
    /// Where the agent saves its checkpoints (none when `None`).
    pub checkpoints: Option<std::path::PathBuf>,
    /// Say on stderr when a learner starts its pretraining (which can take minutes).
    pub announce_pretraining: bool,
    /// Build the agent without pretraining it (for a run about to restore a saved state).
    pub skip_pretraining: bool,
    /// A store of shared pretrainings ([`crate::run::pretrained`]): a learned agent whose
    /// pretraining is stored there starts from it, and one that pretrains stores its own.
    pub pretrained: Option<std::path::PathBuf>,
    /// The run's folder, for parts that keep a file beside it ([`fleet_framework::RunFolder`]).
    pub run_folder: Option<fleet_framework::RunFolder>,
}

/// Someone else who follows the pretraining (`fleet serve`'s pages): inserted into the app by the
/// `register` of [`build_app_with`], it is called with each phase's name, the steps done and
/// its total steps.
#[derive(bevy_ecs::prelude::Resource, Clone)]
pub struct PretrainingObserver(pub std::sync::Arc<ObservePretraining>);

/// What a [`PretrainingObserver`] calls: the phase's name, the steps done, its total steps.
pub type ObservePretraining = dyn Fn(&str, usize, usize) + Send + Sync;

/// The scene's agent on its own (not in an app), built for a stand-alone copy of the scene's
/// environment with `robots` robots: pretrained as the scene says unless `pretrain` is false
/// (for an agent about to load a checkpoint).
pub fn build_agent(
    resolved: &ResolvedScene,
    robots: usize,
    pretrain: bool,
) -> Result<Box<dyn Agent>, BuildError> {
    with_agent_context(resolved, robots, pretrain, |context| resolved.scene.agent.build(context))
}

/// [`build_agent`] as its own type `A`, for a scene whose agent is `A`.
pub fn build_agent_as<A: NamedAgent>(
    resolved: &ResolvedScene,
    robots: usize,
    pretrain: bool,
) -> Result<A, BuildError> {
    let agent = &resolved.scene.agent;
    let config = agent.config::<A>().ok_or(BuildError::AgentType { found: agent.name(), wanted: A::NAME })?;
    with_agent_context(resolved, robots, pretrain, |context| A::from_config(config, context))
}

fn with_agent_context<R>(
    resolved: &ResolvedScene,
    robots: usize,
    pretrain: bool,
    build: impl FnOnce(AgentContext<'_>) -> Result<R, ConfigError>,
) -> Result<R, BuildError> {
    let scene = &resolved.scene;
    let environment = &scene.environment;
    let mut env_rng = rng::stream(scene.seed, "eval-environment");
    environment
        .with_built(robots, &mut env_rng, |env, offline| {
            build(AgentContext {
                environment: env,
                offline,
                expert: environment.expert(),
                fleet: &scene.fleet,
                seed: scene.seed,
                pretrain,
                progress: None,
            })
        })
        .map_err(BuildError::agent)
}

/// The pretraining's progress on stderr: a bar with its ETA on a terminal, a line per finished
/// phase otherwise.
/// An agent with no offline data takes no pretraining step, and nothing is said.
struct PretrainingView {
    bar: Option<indicatif::ProgressBar>,
    started: std::time::Instant,
    announced: std::sync::atomic::AtomicBool,
}

impl PretrainingView {
    fn start() -> Self {
        use std::io::IsTerminal;
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(0);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {pos}/{len} {msg} steps ({per_sec}, eta {eta})",
                )
                .expect("invariant: the template is valid")
                .progress_chars("=> "),
            );
            bar
        });
        Self { bar, started: std::time::Instant::now(), announced: std::sync::atomic::AtomicBool::new(false) }
    }

    fn report(&self, phase: &str, done: usize, total: usize) {
        if !self.announced.swap(true, std::sync::atomic::Ordering::Relaxed) {
            eprintln!("pretraining the agent on offline data …");
        }
        match &self.bar {
            Some(bar) => {
                if done == 1 {
                    bar.reset();
                    bar.set_length(total as u64);
                    bar.set_message(phase.to_owned());
                }
                bar.set_position(done as u64);
                if done == total {
                    bar.finish_and_clear();
                    eprintln!(
                        "pretrained the {phase}: {total} steps ({:.1} s so far)",
                        self.started.elapsed().as_secs_f64()
                    );
                }
            }
            None if done == total => {
                eprintln!(
                    "pretrained the {phase}: {total} steps ({:.1} s so far)",
                    self.started.elapsed().as_secs_f64()
                );
            }
            None => {}
        }
    }
}

/// Why a scene's app, or its agent, could not be built. Each error names the scene field at
/// fault (`agent.…`, `allocation.config.…`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BuildError {
    /// The environment could not be set up (a fleet that cannot listen at its endpoint).
    #[error("{0}")]
    Environment(ConfigError),
    /// The agent could not be built from its config for the environment.
    #[error("{0}")]
    Agent(ConfigError),
    /// The priority function could not be built from its config for the fleet.
    #[error("{0}")]
    Allocation(ConfigError),
    /// A store of shared pretrainings could not be read or written.
    #[error("shared pretraining: {0}")]
    Pretrained(String),
    /// The scene's agent is not of the type asked for ([`build_agent_as`]).
    #[error("field `agent`: the scene's agent is {found}, not {wanted}")]
    AgentType {
        /// The scene's agent.
        found: &'static str,
        /// The type asked for.
        wanted: &'static str,
    },
}

impl BuildError {
    fn agent(e: ConfigError) -> Self {
        Self::Agent(e.within("agent"))
    }

    fn allocation(e: ConfigError) -> Self {
        Self::Allocation(e.within("allocation"))
    }
}

/// The fleet app of a resolved scene, ready to step with `app.update()`.
///
/// # Panics
/// If a part cannot be built from its config (the agent's, or a `Custom` priority function's
/// beyond what [`crate::scene::resolve`] checks): [`build_app_with`] returns the error instead.
pub fn build_app(resolved: &ResolvedScene, options: AppOptions) -> App {
    build_app_with(resolved, options, |_| {}).unwrap_or_else(|e| panic!("{e}"))
}

/// The fleet app of a resolved scene, after `register` has added the user's own systems or
/// plugins to it (a logger, an extra metric).
pub fn build_app_with(
    resolved: &ResolvedScene,
    options: AppOptions,
    register: impl FnOnce(&mut App),
) -> Result<App, BuildError> {
    let scene = &resolved.scene;
    let mut app = App::new();
    app.add_plugins(FleetPlugin {
        config: scene.fleet.clone(),
        seed: scene.seed,
        trace: options.trace,
        strict_ambiguity: options.strict_ambiguity,
    });
    if let Some(c) = scene.connectivity {
        app.add_plugins(fleet_framework::connectivity::ConnectivityPlugin {
            outage: c.outage,
            recovery: c.recovery,
        });
    }
    // Reset lengths vary when the scene draws them, or when a group of humans has its own.
    let own_reset_times = scene.team.as_ref().map(|team| team.reset_times()).unwrap_or_default();
    if scene.reset_time.is_some() || own_reset_times.iter().any(Option::is_some) {
        let everyone = scene.reset_time.unwrap_or(Steps::Fixed(scene.fleet.hard_reset));
        let by_human = (0..scene.fleet.humans)
            .map(|h| own_reset_times.get(h).copied().flatten().unwrap_or(everyone))
            .collect();
        app.add_plugins(fleet_framework::reset_time::ResetTimePlugin { by_human });
    }
    if let Some(steps) = scene.latency {
        app.add_plugins(fleet_framework::latency::LatencyPlugin { steps });
    }
    if let Some(team) = &scene.team {
        app.add_plugins(fleet_framework::team::TeamPlugin { config: team.clone() });
    }
    if !scene.learning {
        app.insert_resource(fleet_framework::Learning(false));
    }
    register(&mut app);
    if let Some(folder) = &options.run_folder {
        app.insert_resource(folder.clone());
    }
    scene.environment.install(&mut app);
    // An environment that could not be set up (a fleet that cannot listen) fails here, before
    // pretraining.
    if let Some(fleet_framework::SetupFailure(e)) = app.world_mut().remove_resource() {
        return Err(BuildError::Environment(e.within("environment")));
    }
    let learned = scene.agent.capabilities().pretrains;
    // A shared pretraining: the entry stays locked until the agent's state is stored, so runs
    // of the same key that start together pretrain once.
    let entry = match &options.pretrained {
        Some(dir) if learned && !options.skip_pretraining => Some(
            crate::run::pretrained::Entry::lock(dir, &crate::run::pretrained::key(resolved))
                .map_err(|e| BuildError::Pretrained(e.to_string()))?,
        ),
        _ => None,
    };
    let stored = entry.as_ref().and_then(crate::run::pretrained::Entry::load);
    if let (Some(entry), Some(_), true) = (&entry, &stored, options.announce_pretraining) {
        eprintln!("pretrained already: starting from {}", entry.path().display());
    }
    let pretrain = !options.skip_pretraining && stored.is_none();
    let view = (options.announce_pretraining && learned && pretrain).then(PretrainingView::start);
    let observer = app.world().get_resource::<PretrainingObserver>().map(|o| o.0.clone());
    let followed = view.is_some() || observer.is_some();
    let report = |phase: &str, done: usize, total: usize| {
        if let Some(view) = &view {
            view.report(phase, done, total);
        }
        if let Some(observer) = &observer {
            observer(phase, done, total);
        }
    };
    scene
        .agent
        .install(
            &mut app,
            &scene.environment,
            pretrain,
            followed.then_some(&report as &fleet_framework::PretrainingProgress<'_>),
        )
        .map_err(BuildError::agent)?;
    if let Some(entry) = &entry {
        let shared =
            |e: &dyn std::fmt::Display| BuildError::Pretrained(format!("{}: {e}", entry.path().display()));
        match &stored {
            Some(state) => fleet_framework::snapshot::restore_part(app.world_mut(), "agent", state)
                .map_err(|e| shared(&e))?,
            None => {
                let state =
                    fleet_framework::snapshot::save_part(app.world(), "agent").map_err(|e| shared(&e))?;
                entry.store(&state).map_err(|e| shared(&e))?;
            }
        }
    }
    drop(entry);
    scene.allocation.install(&mut app).map_err(BuildError::allocation)?;
    if options.signals {
        let (risk_threshold, uncertainty_threshold) = thresholds(&scene.allocation);
        app.add_plugins(fleet_framework::signals::SignalsPlugin { risk_threshold, uncertainty_threshold });
    }
    app.insert_resource(Checkpoints { dir: options.checkpoints.clone(), every: scene.checkpoint_every });
    app.finish();
    app.cleanup();
    Ok(app)
}

/// The risk and uncertainty thresholds of an allocation whose config has fields of these names
/// (C.U.R. and its relatives), NaN where it has none.
fn thresholds(allocation: &fleet_framework::PriorityChoice) -> (f32, f32) {
    fn find(value: &serde_json::Value, field: &str) -> Option<f64> {
        match value {
            serde_json::Value::Object(map) => map
                .get(field)
                .and_then(serde_json::Value::as_f64)
                .or_else(|| map.values().find_map(|v| find(v, field))),
            serde_json::Value::Array(items) => items.iter().find_map(|v| find(v, field)),
            _ => None,
        }
    }
    let value = serde_json::to_value(allocation).unwrap_or_default();
    let get = |field| find(&value, field).map_or(f32::NAN, |v| v as f32);
    (get("risk_threshold"), get("uncertainty_threshold"))
}
