//! The environment and supervisor contracts, and the plugin that runs any environment in the
//! fleet loop.

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::drawing::{ActionKey, Drawing};
use crate::fleet::{
    Batch, ExecutedActions, Mode, NextObservations, Observations, ProposedActions, RobotStates, StepOutcome,
    StepOutcomes,
};
use crate::humans::{Drawings, HumanInput, Teleop, TeleopQuality};
use crate::rng::FleetRng;
use crate::sets::{InterveneSystems, ObserveSystems, StepSystems};
use crate::snapshot::{StateAppExt, StateError, restore_with_stream, save_with_stream, type_label};

pub use crate::action::ActionSpace;

/// A uniformly random action of `space`.
pub fn random_action(space: &ActionSpace, rng: &mut FleetRng, action: &mut [f32]) {
    match space {
        ActionSpace::Continuous { low, high } => {
            for ((a, lo), hi) in action.iter_mut().zip(low).zip(high) {
                *a = rng.random_range(*lo..=*hi);
            }
        }
        ActionSpace::Discrete { n } => action[0] = rng.random_range(0..*n) as f32,
    }
}

/// The layout of an image observation: `channels` planes of `height` × `width` pixels,
/// flattened channel-major then row-major (`[c][y][x]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageShape {
    /// Planes (e.g. one for the object, one for the goal).
    pub channels: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

impl ImageShape {
    /// Values in one image.
    pub fn len(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// Whether the image has no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Observation and action spaces.
#[derive(Clone, Debug, PartialEq)]
pub struct Spaces {
    /// Length of one robot's observation vector (an image is flattened, see [`ImageShape`]).
    pub observation_dims: usize,
    /// The image layout, when observations are images (then `observation_dims` is its length).
    pub image: Option<ImageShape>,
    /// The action space.
    pub action: ActionSpace,
}

impl Spaces {
    /// Vector observations of `observation_dims` values, and continuous actions in the box
    /// `[low, high]` (one interval per action dimension).
    pub fn continuous(observation_dims: usize, low: Vec<f32>, high: Vec<f32>) -> Self {
        Self { observation_dims, image: None, action: ActionSpace::Continuous { low, high } }
    }

    /// Vector observations of `observation_dims` values, and `n` discrete actions.
    pub fn discrete(observation_dims: usize, n: usize) -> Self {
        Self { observation_dims, image: None, action: ActionSpace::Discrete { n } }
    }
}

/// One offline transition (s, a, s′) with its labels.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    /// Observation s.
    pub observation: Vec<f32>,
    /// Action a.
    pub action: Vec<f32>,
    /// Next observation s′.
    pub next_observation: Vec<f32>,
    /// Reward of the step.
    pub reward: f64,
    /// c(s′): the step entered a constraint state.
    pub constraint: bool,
    /// The step reached the goal.
    pub success: bool,
    /// The episode ended with this step.
    pub done: bool,
}

/// What the environment reports of one robot's move.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moved {
    /// The robot reached its goal: the episode ends with a soft reset.
    pub success: bool,
    /// Successes the move is credited with in the metrics: 1 for a success in most tasks; a task
    /// may also credit progress without ending the episode (block pushing counts 1 per push that
    /// gets closer to the goal and 5 for reaching it).
    pub successes: u32,
    /// Reward of the step.
    pub reward: f64,
}

impl Moved {
    /// A move that reached the goal (one success) or not, with reward 1 or 0.
    pub fn sparse(success: bool) -> Self {
        Self { success, successes: u32::from(success), reward: if success { 1.0 } else { 0.0 } }
    }
}

/// A task that N robots perform side by side: the contract every environment plugin implements.
///
/// The environment owns the state of all robots (e.g. one rapier world with an island per robot)
/// and is stepped for the whole fleet at once. The core decides who moves and when robots are
/// reset; the environment does the physics. A complete environment with its supervisor and its
/// [`NamedEnvironment`](crate::NamedEnvironment) registration, compiled and run as a test, opens
/// the [`Registry`](crate::Registry)'s documentation; `examples/custom_environment.rs` is a
/// larger one.
pub trait Environment: Send + Sync + 'static {
    /// Observation and action spaces.
    fn spaces(&self) -> Spaces;
    /// Number of robots it holds.
    fn robots(&self) -> usize;
    /// Episode length after which a robot is soft-reset.
    fn horizon(&self) -> u32;
    /// Writes robot `i`'s observation.
    fn observe(&self, i: usize, observation: &mut [f32]);
    /// c(s) of robot `i`: whether it is in a constraint state.
    fn constraint(&self, i: usize) -> bool;
    /// Advances the robots with `moving[i]` by their `actions`; the others do not move. Fills
    /// `moved[i]` for the moving robots.
    fn step(&mut self, actions: &Batch, moving: &[bool], rng: &mut FleetRng, moved: &mut [Moved]);
    /// Puts robot `i` into a fresh initial state (soft or hard reset alike).
    fn reset(&mut self, i: usize, rng: &mut FleetRng);
    /// Its state for a snapshot ([`snapshot`](crate::snapshot)): everything `observe`,
    /// `constraint`, `step` and `reset` depend on besides the random stream they are given, e.g.
    /// with [`snapshot::encode`](crate::snapshot::encode), or why it cannot be saved. The default
    /// says it is not implemented: runs of the environment cannot be resumed.
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Err(StateError::NotImplemented("Environment::save_state"))
    }
    /// Restores what [`Environment::save_state`] wrote into one built from the same config.
    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Err(StateError::NotImplemented("Environment::restore_state"))
    }
    /// How people see and drive its robots (`fleet serve`'s seat page), if it draws them: return
    /// `Some(self)` from an environment that implements [`Drawable`]. The default, `None`, shows the
    /// observation's values (its planes when observations are images) and maps 1–9 and the
    /// arrow keys to actions.
    fn view(&self) -> Option<&dyn Drawable> {
        None
    }
    /// The hooks the step order calls for robots that run elsewhere, if its robots do: return
    /// `Some(self)` from an environment that implements [`RemoteRobots`]. The default, `None`:
    /// every robot is simulated here and always takes part.
    fn remote(&mut self) -> Option<&mut dyn RemoteRobots> {
        None
    }
    /// What the `successes` its moves credit ([`Moved::successes`]) count, in words, for the
    /// tables that show them (`summary.json`'s `success_unit`). The default, "completed tasks":
    /// at most one per episode, as the paper counts successes in its simulation experiments.
    fn success_unit(&self) -> &'static str {
        "completed tasks"
    }
}

/// What a person supervising a robot sees and presses: an environment's capability for `fleet
/// serve` ([`Environment::view`]). Called only for robots a person holds, never by `fleet run`.
pub trait Drawable {
    /// Robot `i`'s situation as a person supervising it sees it: a top view of its table, a
    /// side view of its cart, in world coordinates ([`drawing`](crate::drawing)). The default
    /// draws nothing: the page then shows the observation's values, or its planes when
    /// observations are images.
    fn draw(&self, _i: usize) -> Option<Drawing> {
        None
    }
    /// The keys a person teleoperates with, each an action (the arrow keys for block pushing's
    /// four pushes). The default, empty, lets the page map 1–9 to discrete actions and the arrow
    /// keys to the first two dimensions of a continuous action space.
    fn keys(&self) -> Vec<ActionKey> {
        Vec::new()
    }
}

/// The hooks of an environment whose robots run elsewhere and answer over a link
/// ([`Environment::remote`]): they are sent the step order's whole decision, may miss a step, and
/// may execute the supervisor's action on their side.
pub trait RemoteRobots {
    /// What the step order decided for every robot, just before [`Environment::step`]: for
    /// robots that are sent the whole decision in one message (the supervisor acting on the
    /// robot's side, an episode ending, a hard reset finishing). The default ignores it.
    fn prepare(&mut self, _plan: &StepPlan<'_>) {}
    /// Whether robot `i` took part in the last [`Environment::step`]: `false` for a robot that
    /// did not answer in time. The core then counts no move, no outcome and no reset of it. The
    /// default: every robot always does.
    fn took_part(&self, _i: usize) -> bool {
        true
    }
    /// After [`Environment::step`], for a robot whose supervisor acted on the robot's side
    /// ([`StepPlan::supervised`]): writes the action it executed, which is what joins the
    /// dataset. The default leaves the action the core's supervisor wrote.
    fn executed_action(&self, _i: usize, _action: &mut [f32]) {}
}

/// What an app's environment counts as its successes ([`Environment::success_unit`]).
#[derive(Resource, Clone, Copy, Debug, PartialEq, Eq)]
pub struct SuccessUnit(pub &'static str);

/// The step order's decision for every robot, as [`RemoteRobots::prepare`] is given it.
#[derive(Clone, Copy, Debug)]
pub struct StepPlan<'a> {
    /// Per robot: it moves this step (its own policy or teleoperation).
    pub moving: &'a [bool],
    /// Per robot: teleoperated by the supervisor π_H itself (no answer from outside is used):
    /// the action the core's supervisor wrote stands for it.
    pub supervised: &'a [bool],
    /// Per robot: this move is the last of the episode's horizon, so the robot is soft-reset
    /// after it unless it violated a constraint.
    pub horizon: &'a [bool],
    /// Per robot: its hard reset finishes with this step (it is reset after it).
    pub hard_reset: &'a [bool],
}

/// The human supervisors' policy π_H for environment `E`.
pub trait Supervisor<E: Environment>: Send + Sync + 'static {
    /// Writes the supervisor's action for robot `i`.
    fn act(&mut self, env: &E, i: usize, rng: &mut FleetRng, action: &mut [f32]);
    /// Its state for a snapshot, as [`Environment::save_state`]; a supervisor that keeps
    /// nothing between calls returns `Ok(Vec::new())`. The default says it is not implemented:
    /// runs with it cannot be resumed.
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Err(StateError::NotImplemented("Supervisor::save_state"))
    }
    /// Restores what [`Supervisor::save_state`] wrote.
    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Err(StateError::NotImplemented("Supervisor::restore_state"))
    }
}

/// A supervisor that keeps nothing between calls, from the function that writes robot `i`'s
/// action: what most tasks' π_H is. Its state is empty, so runs with it can be resumed.
///
/// ```
/// # use fleet_framework::prelude::*;
/// # struct Line { x: Vec<f32> }
/// # impl Environment for Line {
/// #     fn spaces(&self) -> Spaces { Spaces::continuous(1, vec![-1.0], vec![1.0]) }
/// #     fn robots(&self) -> usize { self.x.len() }
/// #     fn horizon(&self) -> u32 { 10 }
/// #     fn observe(&self, i: usize, o: &mut [f32]) { o[0] = self.x[i]; }
/// #     fn constraint(&self, _i: usize) -> bool { false }
/// #     fn step(&mut self, _a: &Batch, _m: &[bool], _r: &mut FleetRng, _o: &mut [Moved]) {}
/// #     fn reset(&mut self, i: usize, _r: &mut FleetRng) { self.x[i] = 1.0; }
/// # }
/// let home = fleet_framework::supervisor_fn(|env: &Line, i, _rng, action| action[0] = -env.x[i]);
/// assert_eq!(home.save_state().ok(), Some(Vec::new()));
/// ```
pub fn supervisor_fn<E: Environment>(
    act: impl Fn(&E, usize, &mut FleetRng, &mut [f32]) + Send + Sync + 'static,
) -> Box<dyn Supervisor<E>> {
    Box::new(FnSupervisor(act))
}

struct FnSupervisor<F>(F);

impl<E, F> Supervisor<E> for FnSupervisor<F>
where
    E: Environment,
    F: Fn(&E, usize, &mut FleetRng, &mut [f32]) + Send + Sync + 'static,
{
    fn act(&mut self, env: &E, i: usize, rng: &mut FleetRng, action: &mut [f32]) {
        (self.0)(env, i, rng, action);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new())
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

/// The environment of the fleet, as a resource.
#[derive(Resource)]
pub struct Env<E: Environment> {
    /// The environment.
    pub env: E,
    /// Its generator: dynamics noise and initial states.
    pub rng: FleetRng,
}

/// The supervisor of the fleet, as a resource.
#[derive(Resource)]
pub struct Sup<E: Environment> {
    /// π_H.
    pub supervisor: Box<dyn Supervisor<E>>,
    /// Its generator (for supervisors with randomness, e.g. multimodal choices).
    pub rng: FleetRng,
}

/// Runs environment `E` and its supervisor in the fleet loop: Observe, teleoperation in
/// Intervene, and Step. It installs the [`Env`] and [`Sup`] resources it is given.
pub struct EnvironmentPlugin<E: Environment> {
    parts: std::sync::Mutex<Option<(Env<E>, Sup<E>)>>,
}

impl<E: Environment> EnvironmentPlugin<E> {
    /// A plugin that installs `env` and `supervisor`, each with its random stream.
    pub fn new(env: Env<E>, supervisor: Sup<E>) -> Self {
        Self { parts: std::sync::Mutex::new(Some((env, supervisor))) }
    }
}

impl<E: Environment> Plugin for EnvironmentPlugin<E> {
    fn build(&self, app: &mut App) {
        let (env, supervisor) = self
            .parts
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
            .expect("invariant: an EnvironmentPlugin is built once");
        let spaces = env.env.spaces();
        let keys = env.env.view().map(Drawable::keys).unwrap_or_default();
        let success_unit = env.env.success_unit();
        let n = env.env.robots();
        if let Some(fleet) = app.world().get_resource::<crate::FleetConfig>() {
            assert_eq!(
                n,
                fleet.robots,
                "EnvironmentPlugin<{}>: the environment has {n} robots, the fleet {}",
                std::any::type_name::<E>(),
                fleet.robots
            );
        }
        app.insert_resource(env).insert_resource(supervisor);
        app.add_state_part("environment", save_environment::<E>, restore_environment::<E>).add_state_part(
            "supervisor",
            save_supervisor::<E>,
            restore_supervisor::<E>,
        );
        let world = app.world_mut();
        world.insert_resource(Observations(Batch::zeros(n, spaces.observation_dims)));
        world.insert_resource(NextObservations(Batch::zeros(n, spaces.observation_dims)));
        world.insert_resource(ProposedActions(Batch::zeros(n, spaces.action.dims())));
        world.insert_resource(ExecutedActions(Batch::zeros(n, spaces.action.dims())));
        world.insert_resource(EnvironmentSpaces(spaces));
        world.insert_resource(EnvironmentKeys(keys));
        world.insert_resource(SuccessUnit(success_unit));
        app.add_systems(Update, observe_robots::<E>.in_set(ObserveSystems::Write))
            .add_systems(Update, draw_robots::<E>.in_set(InterveneSystems::Draw))
            .add_systems(Update, teleoperate::<E>.in_set(InterveneSystems::Teleoperate))
            .add_systems(
                Update,
                ask_supervisor::<E>.in_set(crate::sets::ScoreSystems::Estimate).run_if(
                    bevy_ecs::schedule::common_conditions::resource_exists::<crate::signals::Signals>,
                ),
            )
            .add_systems(Update, advance_robots::<E>.in_set(StepSystems::Advance));
    }
}

fn save_environment<E: Environment>(world: &World) -> Result<Vec<u8>, StateError> {
    let env = world.resource::<Env<E>>();
    let what = format!("the environment {}", type_label::<E>());
    save_with_stream(&what, env.env.save_state(), &env.rng)
}

fn restore_environment<E: Environment>(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    let env = &mut *world.resource_mut::<Env<E>>();
    restore_with_stream(bytes, |state| env.env.restore_state(state), &mut env.rng)
}

fn save_supervisor<E: Environment>(world: &World) -> Result<Vec<u8>, StateError> {
    let sup = world.resource::<Sup<E>>();
    let what = format!("the supervisor of {}", type_label::<E>());
    save_with_stream(&what, sup.supervisor.save_state(), &sup.rng)
}

fn restore_supervisor<E: Environment>(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    let sup = &mut *world.resource_mut::<Sup<E>>();
    restore_with_stream(bytes, |state| sup.supervisor.restore_state(state), &mut sup.rng)
}

/// The spaces of the fleet's environment, for agents and tools that do not know its type.
#[derive(Resource, Clone, Debug)]
pub struct EnvironmentSpaces(pub Spaces);

/// The keys a person teleoperates the fleet's environment with ([`Drawable::keys`]).
#[derive(Resource, Clone, Debug, Default)]
pub struct EnvironmentKeys(pub Vec<ActionKey>);

/// Intervene/Draw: draws each robot whose human looks at it ([`Drawable::draw`],
/// [`Drawings`]). Without people (`fleet run`) nobody does, and it draws nothing.
pub fn draw_robots<E: Environment>(
    env: Res<Env<E>>,
    robots: Res<RobotStates>,
    mut drawings: ResMut<Drawings>,
) {
    let Drawings { wanted, robots: drawn } = &mut *drawings;
    if !wanted.contains(&true) {
        return;
    }
    drawn.resize(robots.human.len(), None);
    let view = env.env.view();
    for (r, human) in robots.human.iter().enumerate() {
        let held = human.is_some_and(|h| wanted.get(h).copied().unwrap_or(false));
        drawn[r] = if held { view.and_then(|v| v.draw(r)) } else { None };
    }
}

/// Observe: every robot's observation and its c(s) at the start of the step.
pub fn observe_robots<E: Environment>(
    env: Res<Env<E>>,
    mut observations: ResMut<Observations>,
    mut robots: ResMut<RobotStates>,
) {
    for (i, constraint) in robots.constraint.iter_mut().enumerate() {
        env.env.observe(i, observations.0.row_mut(i));
        *constraint = env.env.constraint(i);
    }
}

/// Score, when the run records its signals ([`crate::signals`]): the supervisor's action for
/// this step's sample of robots, against the policy's. The supervisor is asked with a copy of
/// its random stream, and its own state is put back after the questions, so the run goes on as
/// it would have; a supervisor that cannot save its state is not asked.
#[expect(
    clippy::too_many_arguments,
    reason = "a bevy system takes one parameter per resource or query it touches"
)]
pub fn ask_supervisor<E: Environment>(
    env: Res<Env<E>>,
    mut supervisor: ResMut<Sup<E>>,
    spaces: Res<EnvironmentSpaces>,
    proposed: Res<ProposedActions>,
    robots: Res<RobotStates>,
    clock: Res<crate::fleet::FleetClock>,
    mut signals: ResMut<crate::signals::Signals>,
    mut action: Local<Vec<f32>>,
) {
    let signals = &mut *signals;
    if let Some(header) = signals.header.as_mut() {
        header.horizon = env.env.horizon();
    }
    let n = robots.len();
    signals.records.resize(n, crate::signals::SignalRecord::default());
    let asked: Vec<usize> =
        (0..n).filter(|&i| crate::signals::sampled(clock.t, i) && !robots.constraint[i]).collect();
    if asked.is_empty() {
        return;
    }
    let Sup { supervisor, rng } = &mut *supervisor;
    let Ok(state) = supervisor.save_state() else { return };
    let mut copy = rng.clone();
    let space = &spaces.0.action;
    action.resize(space.dims(), 0.0);
    for i in asked {
        action.fill(0.0);
        supervisor.act(&env.env, i, &mut copy, &mut action);
        space.clip(&mut action);
        signals.records[i].disagreement =
            Some(crate::signals::disagreement(space, &action, proposed.0.row(i)));
    }
    supervisor.restore_state(&state).expect("invariant: a supervisor restores the state it has just saved");
}

/// Intervene: each robot's executed action — the policy's, the supervisor's (or a person's) under
/// teleop, or a no-op for robots that do not move.
#[expect(
    clippy::too_many_arguments,
    reason = "a bevy system takes one parameter per resource or query it touches"
)]
pub fn teleoperate<E: Environment>(
    env: Res<Env<E>>,
    mut supervisor: ResMut<Sup<E>>,
    spaces: Res<EnvironmentSpaces>,
    proposed: Res<ProposedActions>,
    mut executed: ResMut<ExecutedActions>,
    robots: Res<RobotStates>,
    input: Res<HumanInput>,
    mut quality: ResMut<TeleopQuality>,
) {
    let Sup { supervisor, rng } = &mut *supervisor;
    for (i, mode) in robots.mode.iter().enumerate() {
        let out = executed.0.row_mut(i);
        match mode {
            Mode::Robot => out.copy_from_slice(proposed.0.row(i)),
            // An action from outside (a person's); the robot's own policy when none came in time.
            Mode::Teleop if input.answered[i] => out.copy_from_slice(input.actions.row(i)),
            Mode::Teleop if input.unanswered[i] => out.copy_from_slice(proposed.0.row(i)),
            Mode::Teleop => {
                supervisor.act(&env.env, i, rng, out);
                // The human's own quality of teleoperation (perfect unless people differ).
                if let Some(h) = robots.human[i] {
                    quality.execute(h, &spaces.0.action, out);
                }
            }
            Mode::Reset | Mode::Idle => out.fill(0.0),
        }
        spaces.0.action.clip(out);
    }
}

impl TeleopQuality {
    /// Human `h` executes `action`, the supervisor's: as they teleoperate, in `space`.
    pub fn execute(&mut self, h: usize, space: &ActionSpace, action: &mut [f32]) {
        match self.by_human[h] {
            Teleop::Perfect => {}
            Teleop::Noise(sigma) => {
                if let ActionSpace::Continuous { low, high } = space {
                    for ((a, lo), hi) in action.iter_mut().zip(low).zip(high) {
                        let z: f64 = StandardNormal.sample(&mut self.rng);
                        *a += (z * sigma * f64::from(hi - lo) / 2.0) as f32;
                    }
                }
            }
            Teleop::Mistakes(p) => {
                if self.rng.random::<f64>() < p.get() {
                    random_action(space, &mut self.rng, action);
                }
            }
        }
    }
}

/// Scratch space of [`advance_robots`].
#[derive(Default)]
pub struct AdvanceScratch {
    moving: Vec<bool>,
    supervised: Vec<bool>,
    horizon: Vec<bool>,
    moved: Vec<Moved>,
}

/// Step: moves the robots that move, then applies finished hard resets and soft resets
/// (success or horizon), and writes every robot's [`StepOutcome`]. A robot that did not take
/// part ([`RemoteRobots::took_part`]) has no outcome.
pub fn advance_robots<E: Environment>(
    mut env: ResMut<Env<E>>,
    mut executed: ResMut<ExecutedActions>,
    mut next: ResMut<NextObservations>,
    mut outcomes: ResMut<StepOutcomes>,
    robots: Res<RobotStates>,
    input: Res<HumanInput>,
    mut scratch: Local<AdvanceScratch>,
) {
    let Env { env, rng } = &mut *env;
    let n = env.robots();
    let horizon = env.horizon();
    let AdvanceScratch { moving, supervised, horizon: last, moved } = &mut *scratch;
    moving.clear();
    moving.extend(robots.mode.iter().map(|m| m.moves()));
    supervised.clear();
    supervised.extend((0..n).map(|i| {
        robots.mode[i] == Mode::Teleop
            && !input.answered.get(i).copied().unwrap_or(false)
            && !input.unanswered.get(i).copied().unwrap_or(false)
    }));
    last.clear();
    last.extend(robots.episode_step.iter().map(|&s| s + 1 >= horizon));
    if let Some(remote) = env.remote() {
        remote.prepare(&StepPlan { moving, supervised, horizon: last, hard_reset: &robots.reset_due });
    }
    moved.clear();
    moved.resize(n, Moved::default());
    env.step(&executed.0, moving, rng, moved);

    outcomes.0.resize(n, StepOutcome::default());
    for i in 0..n {
        env.observe(i, next.0.row_mut(i));
        let took_part = env.remote().is_none_or(|remote| remote.took_part(i));
        let mut outcome = StepOutcome { moved: moving[i] && took_part, ..StepOutcome::default() };
        if outcome.moved {
            outcome.success = moved[i].success;
            outcome.successes = moved[i].successes;
            outcome.reward = moved[i].reward;
            outcome.violated = env.constraint(i);
            outcome.soft_reset = !outcome.violated && (outcome.success || last[i]);
            if supervised[i]
                && let Some(remote) = env.remote()
            {
                remote.executed_action(i, executed.0.row_mut(i));
            }
        }
        outcome.hard_reset = robots.reset_due[i] && took_part;
        if outcome.soft_reset || outcome.hard_reset {
            env.reset(i, rng);
        }
        outcomes.0[i] = outcome;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Probability;

    #[test]
    fn noise_and_mistakes_move_the_action_as_stated() {
        let space = ActionSpace::Continuous { low: vec![-1.0, 0.0], high: vec![1.0, 4.0] };
        let mut quality = TeleopQuality::perfect(3, 1);
        quality.by_human[1] = Teleop::Noise(0.5);
        quality.by_human[2] = Teleop::Mistakes(Probability::try_from(0.25).expect("a probability"));
        let mut a = [0.5, 2.0];
        quality.execute(0, &space, &mut a);
        assert_eq!(a, [0.5, 2.0], "perfect");
        // Noise: standard deviation 0.5 of half the range (0.5 and 1.0 here).
        let k = 20_000;
        let mut sq = [0.0f64; 2];
        for _ in 0..k {
            let mut a = [0.0, 2.0];
            quality.execute(1, &space, &mut a);
            sq[0] += f64::from(a[0]).powi(2);
            sq[1] += f64::from(a[1] - 2.0).powi(2);
        }
        let sd = sq.map(|s| (s / f64::from(k)).sqrt());
        assert!((sd[0] - 0.5).abs() < 0.02 && (sd[1] - 1.0).abs() < 0.04, "{sd:?}");
        // Mistakes: a quarter of the actions replaced.
        let changed = (0..k)
            .filter(|_| {
                let mut a = [0.123, 1.234];
                quality.execute(2, &space, &mut a);
                a != [0.123, 1.234]
            })
            .count();
        assert!((changed as f64 / f64::from(k) - 0.25).abs() < 0.015, "{changed}");
    }

    #[test]
    fn perfect_humans_draw_nothing() {
        let mut quality = TeleopQuality::perfect(2, 9);
        let space = ActionSpace::Continuous { low: vec![-1.0], high: vec![1.0] };
        let mut a = [0.25];
        quality.execute(1, &space, &mut a);
        assert_eq!((a, quality.rng), ([0.25], crate::rng::stream(9, "teleop-quality")));
    }
}
