//! The scene schema: which environment, agent and allocation a fleet run composes.

use std::path::{Path, PathBuf};

use fleet_framework::scene::{self, SceneError};
use fleet_framework::steps::Steps;
use fleet_framework::team::{TeamConfig, Teleop};
use fleet_framework::{
    AgentChoice, ConfigError, EnvironmentChoice, FleetConfig, Named, Priorities, PriorityChoice, Probability,
    SceneContext,
};
use fleet_plugins::priority::BehaviorCloning;
use serde::{Deserialize, Serialize};

/// A fleet experiment, as written in a `.ron` scene file.
///
/// ```ron
/// Scene(
///     seed: 1,
///     fleet: (robots: 100, humans: 10, min_teleop: 5, hard_reset: 5, steps: 10000),
///     environment: Navigation(()),
///     agent: Expert((noise: 0.3)),
///     allocation: BehaviorCloning,
/// )
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The seed every random number of the run derives from.
    pub seed: u64,
    /// N, M, t_T, t_R and T.
    pub fleet: FleetConfig,
    /// The task the robots perform: a registered environment by name, with its config
    /// (`Navigation(())`, `BlockPush((…))`, or `Custom(name: "…", config: (…))`).
    pub environment: EnvironmentChoice,
    /// The fleet's policy: a registered agent by name, with its config (`Expert((noise: 0.3))`,
    /// `Learned((…))`, or `Custom(…)`).
    pub agent: AgentChoice,
    /// The priority function that ranks robots for the humans: a registered one by name, with
    /// its config (`Cur((warmup: 1000))`, `BehaviorCloning`, or `Custom(name: "…", config: (…))`).
    pub allocation: PriorityChoice,
    /// Save the agent every this many steps (besides the final save); 0 saves only at the end.
    #[serde(default)]
    pub checkpoint_every: u64,
    /// People in browsers as some of the humans, for `fleet serve` (none by default).
    #[serde(default)]
    pub people: PeopleConfig,
    /// Robots that lose contact with the supervisors for stretches: the outage model
    /// ([`fleet_framework::connectivity`]); `None` (the default): always reachable.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub connectivity: Option<ConnectivityConfig>,
    /// Hard resets of varying length: each one's t_R drawn from this distribution
    /// ([`fleet_framework::reset_time`]); `None` (the default): `fleet.hard_reset` steps each.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reset_time: Option<Steps>,
    /// Switching latency: the steps a human spends taking over a robot before acting on it,
    /// fixed or drawn per assignment ([`fleet_framework::latency`]); `None` (the default): none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency: Option<Steps>,
    /// Different people: groups of humans with their own teleoperation quality, reset time and
    /// availability, and the matching of humans to robots ([`fleet_framework::team`]); `None`
    /// (the default): M interchangeable humans, always there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub team: Option<TeamConfig>,
    /// Whether the fleet learns while it runs (the default). `false` deploys it as it is: the
    /// policy and critics stay as pretrained (the Train step never runs), the humans only keep
    /// the fleet going; everything else, metrics included, is the same.
    #[serde(default = "learning_default", skip_serializing_if = "is_learning")]
    pub learning: bool,
}

fn learning_default() -> bool {
    true
}

fn is_learning(learning: &bool) -> bool {
    *learning
}

/// The outage model of a scene: per step, a reachable robot loses contact with probability
/// `outage` and an unreachable one regains it with probability `recovery`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConnectivityConfig {
    /// Chance per step that a reachable robot loses contact.
    pub outage: Probability,
    /// Chance per step that an unreachable robot regains it.
    pub recovery: Probability,
}

/// `fleet serve`'s people: the first `seats` of the M humans are seats for people in browsers;
/// the others stay algorithmic supervisors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PeopleConfig {
    /// Seats for people (humans 0 … seats − 1); at most M.
    pub seats: usize,
    /// Steps per second the fleet runs at; `None`: as fast as the people answer.
    pub step_rate: Option<f64>,
    /// Seconds a seat has to answer before the robot's own policy acts for that step.
    pub answer_timeout: f64,
}

impl Default for PeopleConfig {
    fn default() -> Self {
        Self { seats: 0, step_rate: None, answer_timeout: 10.0 }
    }
}

impl PeopleConfig {
    /// Checks the values against the fleet's M.
    pub fn check(&self, humans: usize) -> Result<(), ConfigError> {
        if self.seats > humans {
            return Err(ConfigError::new(
                "seats",
                format!("{} seats for {humans} humans: at most M", self.seats),
            ));
        }
        if !(self.answer_timeout.is_finite() && self.answer_timeout > 0.0) {
            return Err(ConfigError::new(
                "answer_timeout",
                format!("must be a positive number of seconds, got {}", self.answer_timeout),
            ));
        }
        if let Some(rate) = self.step_rate
            && !(rate.is_finite() && rate > 0.0)
        {
            return Err(ConfigError::new(
                "step_rate",
                format!("must be a positive number of steps per second, got {rate}"),
            ));
        }
        Ok(())
    }
}

/// Whether `allocation` is Behavior Cloning's, for which no ROHE is reported.
pub fn is_behavior_cloning(allocation: &PriorityChoice) -> bool {
    allocation.name() == <BehaviorCloning as Named<Priorities>>::NAME
}

/// A scene checked and resolved: files it names are read and inlined, so [`ResolvedScene::scene`]
/// reproduces the run on its own.
#[derive(Clone, Debug)]
pub struct ResolvedScene {
    /// The resolved scene.
    pub scene: Scene,
    /// The file it was read from.
    pub path: PathBuf,
}

impl ResolvedScene {
    /// The scene's name: its file name without extension.
    pub fn name(&self) -> String {
        self.path.file_stem().map_or_else(|| "scene".into(), |s| s.to_string_lossy().into_owned())
    }

    /// The resolved scene as RON text (what `scene.ron` of a run holds).
    pub fn to_ron(&self) -> String {
        scene::to_ron(&self.scene)
    }
}

/// Reads the scene at `path`, applies `overrides` (`PATH=VALUE`), and checks and resolves it,
/// with the environments and agents of the registry in scope (the built-in ones when none is:
/// see [`crate::registry::scoped`]).
///
/// A check that fails after parsing points at the override that set the field, or else at the
/// field's line and column in the file.
pub fn load(path: &Path, overrides: &[String]) -> Result<ResolvedScene, SceneError> {
    crate::registry::scoped(|| load_scoped(path, overrides))
}

/// Parses scene `text` read from `path` (for the messages), without checking it further.
pub fn parse(path: &Path, text: &str) -> Result<Scene, SceneError> {
    crate::registry::scoped(|| scene::parse(path, text))
}

/// Settings that are valid but make a run say little: what the scene's parts warn of
/// ([`Named::warnings`] of each part: the whole run
/// inside C.U.R.'s warmup, a Random budget beyond the humans' time, a learning rate far above
/// what trains), and no humans for an allocation that assigns them. Each as the sentence `check` and `run` print after `warning: `.
pub fn warnings(resolved: &ResolvedScene) -> Vec<String> {
    let (scene, dir) = (&resolved.scene, resolved.path.parent().unwrap_or(Path::new(".")));
    let fleet = &scene.fleet;
    let context = SceneContext { scene_dir: dir, fleet, environment: &scene.environment };
    let mut out: Vec<String> = [
        ("environment", scene.environment.warnings(&context)),
        ("allocation", scene.allocation.warnings(&context)),
        ("agent", scene.agent.warnings(&context)),
    ]
    .into_iter()
    .flat_map(|(part, warnings)| warnings.into_iter().map(move |w| w.within(part)))
    .map(|w| format!("{}: {}", w.field, w.message))
    .collect();
    if fleet.humans == 0 && !is_behavior_cloning(&scene.allocation) {
        out.push(
            "fleet.humans = 0: the allocation has nobody to assign, so no robot is ever helped or reset \
             and ROHE is undefined"
                .to_owned(),
        );
    }
    out
}

/// The kinds of file `fleet` reads, by their top-level name, and the command that takes each.
const FILE_KINDS: [(&str, &str, &str); 3] = [
    ("Scene", "a fleet scene", "fleet run"),
    ("Sweep", "a sweep", "fleet sweep"),
    ("SandingScene", "a corrective shared-autonomy study", "fleet schedule"),
];

/// If the file at `path` is of another kind than `expected` (a top-level name of
/// `Scene`, `Sweep` or `SandingScene`), the error that says which command takes it, at its
/// top-level name.
pub fn wrong_kind(path: &Path, expected: &str) -> Option<SceneError> {
    let text = std::fs::read_to_string(path).ok()?;
    let (line, found) = text.lines().enumerate().find_map(|(i, l)| {
        let l = l.trim_start();
        (!l.is_empty() && !l.starts_with("//") && !l.starts_with("#!")).then_some((i, l))
    })?;
    let name: String = found.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
    let (_, what, command) = FILE_KINDS.iter().find(|(kind, ..)| *kind == name && *kind != expected)?;
    let (_, wanted, _) = FILE_KINDS.iter().find(|(kind, ..)| *kind == expected)?;
    let column = text.lines().nth(line).map_or(1, |l| l.len() - l.trim_start().len() + 1);
    Some(SceneError::Parse {
        path: path.to_owned(),
        line: line + 1,
        column,
        field: String::new(),
        message: format!(
            "this is {what} (`{name}(…)`), not {wanted}: run it with `{command} {}`",
            path.display()
        ),
    })
}

fn load_scoped(path: &Path, overrides: &[String]) -> Result<ResolvedScene, SceneError> {
    if let Some(error) = wrong_kind(path, "Scene") {
        return Err(error);
    }
    let scene: Scene = scene::load(path, overrides)?;
    resolve(scene, path).map_err(|e| match e {
        SceneError::Invalid { path, field, message } => scene::place_error(&path, overrides, field, message),
        other => other,
    })
}

/// Checks and resolves an already parsed scene read from `path`.
pub fn resolve(mut scene: Scene, path: &Path) -> Result<ResolvedScene, SceneError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let within = |part: &str, e: ConfigError| {
        let e = e.within(part);
        SceneError::Invalid { path: path.to_owned(), field: e.field, message: e.message }
    };
    let unchecked = scene.environment.clone();
    let context = SceneContext { scene_dir: dir, fleet: &scene.fleet, environment: &unchecked };
    scene.environment = unchecked.check(&context).map_err(|e| within("environment", e))?;
    let invalid = |field: &str, message: String| SceneError::Invalid {
        path: path.to_owned(),
        field: field.to_owned(),
        message,
    };
    scene.people.check(scene.fleet.humans).map_err(|e| within("people", e))?;
    // Robots that run elsewhere are out of reach while they are silent, and their supervisor acts
    // on their side: an outage model or teleoperation mistakes added in the fleet would be
    // neither.
    #[cfg(feature = "remote")]
    if scene.environment.config::<fleet_remote::RemoteEnvironment>().is_some() {
        if scene.connectivity.is_some() {
            return Err(invalid(
                "connectivity",
                "a Remote environment's robots are out of reach exactly while they do not answer; an outage model cannot be added to them".into(),
            ));
        }
        if scene.team.as_ref().is_some_and(|t| t.groups.iter().any(|g| g.teleop != Teleop::Perfect)) {
            return Err(invalid(
                "team",
                "a Remote environment's supervisor acts on the robots' side, where the fleet's teleoperation noise and mistakes do not reach".into(),
            ));
        }
    }
    if let Some(reset_time) = &scene.reset_time {
        reset_time.check(1).map_err(|e| within("reset_time", e))?;
    }
    if let Some(latency) = &scene.latency {
        latency.check(0).map_err(|e| within("latency", e))?;
    }
    if let Some(team) = &scene.team {
        // The action space only matters to noisy teleoperation, which needs continuous actions.
        let noisy = team.groups.iter().any(|g| matches!(g.teleop, Teleop::Noise(_)));
        let action = noisy.then(|| {
            let mut rng = fleet_framework::rng::stream(scene.seed, "check");
            scene.environment.with_built(1, &mut rng, |env, _| env.spaces().action.clone())
        });
        team.check(scene.fleet.humans, action.as_ref()).map_err(|e| within("team", e))?;
    }
    let context = SceneContext { scene_dir: dir, fleet: &scene.fleet, environment: &scene.environment };
    scene.allocation = scene.allocation.check(&context).map_err(|e| within("allocation", e))?;
    // What the priority function needs of the agent, against what the agent declares.
    if scene.allocation.needs().goal_risk && !scene.agent.capabilities().goal_risk {
        return Err(invalid(
            "allocation",
            format!(
                "{} ranks by goal risk: the agent needs a goal critic (agent: Learned((goal_critic: …)))",
                scene.allocation.name()
            ),
        ));
    }
    let context = SceneContext { scene_dir: dir, fleet: &scene.fleet, environment: &scene.environment };
    scene.agent = scene.agent.check(&context).map_err(|e| within("agent", e))?;
    Ok(ResolvedScene { scene, path: path.to_owned() })
}
