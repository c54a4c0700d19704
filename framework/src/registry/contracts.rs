//! The contracts of the parts a scene names: environments, agents and priority functions, their
//! configs and what they are given.

use super::*;

/// The supervisor's action as a function of a robot's observation (`observation → action`).
pub type ExpertFn = Box<dyn Fn(&[f32], &mut [f32]) + Send + Sync>;

/// What a part's [`check`](Named::check) sees of the scene around its config: the same for
/// environments, agents and priority functions.
#[derive(Clone, Copy)]
pub struct SceneContext<'a> {
    /// The scene file's directory: files a config names are relative to it.
    pub scene_dir: &'a Path,
    /// N, M, t_T, t_R and T.
    pub fleet: &'a FleetConfig,
    /// The scene's environment (checked already when an agent or a priority function is).
    pub environment: &'a EnvironmentChoice,
}

/// An environment that scenes can name. Implement it for your environment, register it with
/// [`Registry::environment`], and a scene can say `environment: <NAME>(config)` (or
/// `Custom(name: "<NAME>", config: (…))`). `run`, `eval`, `check` and `sweep` need nothing else of
/// it.
///
/// A complete one with its supervisor, compiled and run as a test, opens this module's
/// documentation ([`Registry`]).
pub trait NamedEnvironment: Environment + Named<Environments> {
    /// The environment with `robots` robots; `rng` is the environment's stream, which goes on
    /// driving its soft resets and noise in the run.
    fn from_config(config: &Self::Config, robots: usize, rng: &mut FleetRng) -> Self;
    /// The human supervisors' policy π_H (what teleoperation executes).
    fn supervisor(config: &Self::Config, env: &Self) -> Box<dyn Supervisor<Self>>;
    /// What the environment adds to the fleet app beyond its [`EnvironmentPlugin`] (called
    /// right after it is installed): systems and resources of its own, such as the links to
    /// robots that run elsewhere. The default adds nothing.
    fn extend(_config: &Self::Config, _app: &mut App) {}
    /// The supervisor's action as a function of an observation, for the `Expert` agent; `None`
    /// (the default) where the observation does not determine it (images, hidden state).
    fn expert(_config: &Self::Config) -> Option<ExpertFn> {
        None
    }
    /// About `transitions` offline task demonstrations, for pretraining a learner. By default
    /// the supervisor from fresh starts on [`OFFLINE_ROBOTS`] robots of their own, each episode
    /// until success, a violation or the horizon ([`roll_out_offline`]).
    fn demonstrations(
        config: &Self::Config,
        _env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        let mut scratch = Self::from_config(config, OFFLINE_ROBOTS, rng);
        let mut supervisor = Self::supervisor(config, &scratch);
        roll_out_offline(&mut scratch, transitions, rng, |env, i, rng, action| {
            supervisor.act(env, i, rng, action)
        })
    }
    /// About `transitions` offline transitions labelled with c of their next state, for the
    /// safety critic. By default uniformly random actions from fresh starts, so that robots run
    /// into the constraint.
    fn constraint_data(
        config: &Self::Config,
        _env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        let mut scratch = Self::from_config(config, OFFLINE_ROBOTS, rng);
        let space = scratch.spaces().action;
        roll_out_offline(&mut scratch, transitions, rng, |_, _, rng, action| {
            random_action(&space, rng, action)
        })
    }
}

/// Moves `action` by noise: Gaussian of `noise` half-ranges per dimension (continuous, then
/// clipped), or with probability `noise` a uniformly random action (discrete).
pub fn perturb(space: &crate::ActionSpace, noise: f32, rng: &mut FleetRng, action: &mut [f32]) {
    use rand::Rng as _;
    match space {
        crate::ActionSpace::Continuous { low, high } => {
            for ((a, lo), hi) in action.iter_mut().zip(low).zip(high) {
                let e: f32 = rng.sample(rand_distr::StandardNormal);
                *a += noise * (hi - lo) / 2.0 * e;
            }
            space.clip(action);
        }
        crate::ActionSpace::Discrete { .. } => {
            if rng.random::<f32>() < noise {
                random_action(space, rng, action);
            }
        }
    }
}

/// An environment's offline data, for the agent being built.
pub trait OfflineData {
    /// See [`NamedEnvironment::demonstrations`].
    fn demonstrations(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition>;
    /// See [`NamedEnvironment::constraint_data`].
    fn constraint_data(&self, transitions: usize, rng: &mut FleetRng) -> Vec<Transition>;
    /// About `transitions` transitions of `policy` ([`roll_out_batched`]) on
    /// [`OFFLINE_ROBOTS`] robots of their own from fresh starts, whole episodes (to success, a
    /// violation or the horizon): the states a fleet running `policy` visits.
    fn roll_out(
        &self,
        transitions: usize,
        rng: &mut FleetRng,
        policy: &mut dyn FnMut(&Batch, &mut FleetRng, &mut Batch),
    ) -> Vec<Transition>;
    /// The same with the supervisor acting, each action moved by `noise` ([`perturb`]).
    fn supervised(&self, transitions: usize, rng: &mut FleetRng, noise: f32) -> Vec<Transition>;
}

/// What an agent is built from: the environment it acts in and the run's settings.
pub struct AgentContext<'a> {
    /// The environment (for its spaces).
    pub environment: &'a dyn Environment,
    /// Its offline demonstrations and constraint data.
    pub offline: &'a dyn OfflineData,
    /// The supervisor's action from an observation, where the environment has one.
    pub expert: Option<ExpertFn>,
    /// N, M, t_T, t_R and T.
    pub fleet: &'a FleetConfig,
    /// The run's seed (derive the agent's streams from it with [`rng::stream`]).
    pub seed: u64,
    /// Whether to pretrain on offline data (false for an agent about to load a checkpoint).
    pub pretrain: bool,
    /// Where a pretraining agent reports how far it is: `(phase, done, total)`, e.g.
    /// `("policy", 300, 1000)`; `None` when nobody watches.
    pub progress: Option<&'a PretrainingProgress<'a>>,
}

/// A pretraining progress report: `(phase, steps done, steps in the phase)`.
pub type PretrainingProgress<'a> = dyn Fn(&str, usize, usize) + Sync + 'a;

/// An agent that scenes can name: implement it for your agent, register it with
/// [`Registry::agent`], and a scene can say `agent: <NAME>(config)` (or `Custom(…)`).
/// A complete one, compiled and run as a test, is in [`Agent`](crate::Agent)'s documentation.
pub trait NamedAgent: Agent + Named<Agents> {
    /// The agent, built (and pretrained, if `context.pretrain`) for `context.environment`.
    fn from_config(config: &Self::Config, context: AgentContext<'_>) -> Result<Self, ConfigError>;
    /// What an agent of `config` does, for the parts of a program that treat agents differently
    /// (see [`AgentCapabilities`]). The default: no pretraining, no checkpoint file, goal risk
    /// estimated (a priority function that ranks by it is trusted to get it).
    fn capabilities(_config: &Self::Config) -> AgentCapabilities {
        AgentCapabilities::default()
    }
}

/// What an agent declares about itself, asked instead of its type: whether its pretraining is
/// worth sharing between runs and showing, whether a priority function that ranks by goal risk
/// can use it, and how a checkpoint of it is found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AgentCapabilities {
    /// Building it pretrains on offline data ([`AgentContext::pretrain`]): `fleet` shares the
    /// pretrained state between runs of the same key and shows its progress.
    pub pretrains: bool,
    /// It estimates goal risk (the [`RobotMetrics::risk`](crate::RobotMetrics::risk) of a goal
    /// critic), which Fleet-ThriftyDAgger ranks by.
    pub goal_risk: bool,
    /// The file a checkpoint directory of it holds ([`Agent::save`]), by which `fleet eval
    /// --checkpoint` finds one; `None` for an agent without weights to load.
    pub checkpoint_file: Option<&'static str>,
}

impl Default for AgentCapabilities {
    fn default() -> Self {
        Self { pretrains: false, goal_risk: true, checkpoint_file: None }
    }
}

/// A priority function that scenes can name: implement it for yours, register it with
/// [`Registry::priority`], and a scene can say `allocation: Custom(name: "<NAME>", config: (…))`
/// (or `<NAME>((…))` when the name is an identifier). Its config is read from the scene's text
/// into its [`Named::Config`], so a typo in it is an error with the scene's line and column.
///
/// ```
/// use fleet_framework::prelude::*;
/// use fleet_framework::{ConfigError, Named, Priorities, PriorityChoice};
/// use serde::{Deserialize, Serialize};
///
/// /// Violators only, lowest index first.
/// struct Violators { skip: usize }
///
/// #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
/// #[serde(deny_unknown_fields)]
/// struct ViolatorsConfig { skip: usize }
///
/// impl PriorityFunction for Violators {
///     fn rank(&mut self, context: &PriorityContext<'_>, _rng: &mut FleetRng, ranking: &mut Vec<usize>) {
///         let violators = context.metrics.iter().enumerate().filter(|(_, m)| m.constraint);
///         ranking.extend(violators.map(|(i, _)| i).skip(self.skip));
///     }
/// }
///
/// impl Named<Priorities> for Violators {
///     const NAME: &'static str = "violators";
///     type Config = ViolatorsConfig;
/// }
///
/// impl NamedPriority for Violators {
///     fn from_config(config: &ViolatorsConfig, fleet: &FleetConfig) -> Result<Self, ConfigError> {
///         if config.skip >= fleet.robots {
///             return Err(ConfigError::new("skip", "must be below the number of robots"));
///         }
///         Ok(Violators { skip: config.skip })
///     }
/// }
///
/// let mut registry = Registry::default();
/// registry.priority::<Violators>();
/// let choice: PriorityChoice = registry
///     .scope(|| ron::from_str("Custom(name: \"violators\", config: (skip: 1))"))
///     .expect("a registered priority function");
/// assert_eq!(choice.config::<Violators>(), Some(&ViolatorsConfig { skip: 1 }));
/// let fleet = FleetConfig { robots: 1, humans: 1, min_teleop: 5, hard_reset: 5, steps: 10 };
/// assert_eq!(Violators::from_config(&ViolatorsConfig { skip: 1 }, &fleet).err().map(|e| e.field).as_deref(), Some("skip"));
/// ```
pub trait NamedPriority: crate::PriorityFunction + Named<Priorities> {
    /// The function for the fleet `fleet`, or what is wrong with `config` (errors name the field
    /// inside the config).
    fn from_config(config: &Self::Config, fleet: &FleetConfig) -> Result<Self, ConfigError>;
    /// What it needs of the agent, checked against the agent's [`AgentCapabilities`] when a
    /// scene is read. The default: nothing.
    fn needs(_config: &Self::Config) -> PriorityNeeds {
        PriorityNeeds::default()
    }
}

/// What a priority function needs of the agent it ranks by ([`NamedPriority::needs`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PriorityNeeds {
    /// It ranks by goal risk ([`AgentCapabilities::goal_risk`]), as Fleet-ThriftyDAgger does.
    pub goal_risk: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_moves_an_action_within_its_space_by_the_seed() {
        let space = crate::ActionSpace::Continuous { low: vec![-1.0, 0.0], high: vec![1.0, 10.0] };
        let mut rng = crate::rng::stream(3, "test");
        let mut a = [0.2, 5.0];
        perturb(&space, 0.0, &mut rng, &mut a);
        assert_eq!(a, [0.2, 5.0], "no noise, no move");
        let (mut moved, mut sum) = (0, [0.0f64; 2]);
        for _ in 0..2000 {
            let mut a = [0.0, 5.0];
            perturb(&space, 0.3, &mut rng, &mut a);
            assert!((-1.0..=1.0).contains(&a[0]) && (0.0..=10.0).contains(&a[1]), "{a:?} clipped");
            moved += usize::from(a != [0.0, 5.0]);
            sum[0] += f64::from(a[0] * a[0]);
            sum[1] += f64::from((a[1] - 5.0) * (a[1] - 5.0));
        }
        assert_eq!(moved, 2000);
        // 0.3 half-ranges: a standard deviation of 0.3 on the first axis, 1.5 on the second.
        let (s0, s1) = ((sum[0] / 2000.0).sqrt(), (sum[1] / 2000.0).sqrt());
        assert!((s0 - 0.3).abs() < 0.03 && (s1 - 1.5).abs() < 0.15, "{s0}, {s1}");
        let discrete = crate::ActionSpace::Discrete { n: 4 };
        let changed = (0..400)
            .filter(|_| {
                let mut a = [2.0];
                perturb(&discrete, 0.5, &mut rng, &mut a);
                assert!([0.0, 1.0, 2.0, 3.0].contains(&a[0]));
                a[0] != 2.0
            })
            .count();
        // Half the time a random action, three in four of which differ: about 150 of 400.
        assert!((110..190).contains(&changed), "{changed}");
        let draw = |seed| {
            let mut r = crate::rng::stream(seed, "test");
            let mut a = [0.0, 5.0];
            perturb(&space, 0.3, &mut r, &mut a);
            a
        };
        assert_eq!(draw(9), draw(9));
    }
}
