//! The priority-function contract: allocation metrics in, a ranking of robots out.

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;
use rand::Rng;

use crate::allocation::Assignment;
use crate::fleet::{AllocationMetrics, FleetClock, Intervention, Ranking, RobotMetrics, RobotStates};
use crate::rng::FleetRng;
use crate::sets::ScoreSystems;
use crate::snapshot::{StateAppExt, StateError};

/// What a priority function sees of the fleet at the start of a step.
#[derive(Clone, Copy, Debug)]
pub struct PriorityContext<'a> {
    /// The current timestep.
    pub t: u64,
    /// Allocation metrics, by robot index.
    pub metrics: &'a [RobotMetrics],
    /// The human helping each robot since the previous step, by robot index.
    pub human_of: &'a [Option<usize>],
    /// Whether the allocator's rules keep each robot's human this step whatever the ranking
    /// (a hard reset under way, or a teleoperation within t_T: [`Assignment::is_held`]), by
    /// robot index. A helped robot that is not held loses its human unless it is ranked.
    ///
    /// [`Assignment::is_held`]: crate::allocation::Assignment::is_held
    pub held: &'a [bool],
    /// M, the number of humans.
    pub humans: usize,
    /// Whether each robot can be reached by the supervisors this step, by robot index (all true
    /// without an outage model, [`connectivity`](crate::connectivity); a context built by hand
    /// may leave it empty: all can). The allocator never gives an unreachable robot a human,
    /// whatever its rank.
    pub reachable: &'a [bool],
}

/// A priority function p̂: ranks the robots with positive priority, highest first.
///
/// Robots it leaves out have priority 0 and get no human. The allocator of the core reads the
/// ranking; exactly one priority function is active in a fleet.
///
/// Violators first, then the riskiest robots above a threshold:
///
/// ```
/// use fleet_framework::prelude::*;
///
/// struct ViolatorsThenRisk { threshold: f32, builder: RankBuilder }
///
/// impl PriorityFunction for ViolatorsThenRisk {
///     fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>) {
///         self.builder.clear();
///         for (i, m) in context.metrics.iter().enumerate() {
///             let violating = f64::from(u8::from(m.constraint));
///             let risk = if m.risk >= self.threshold { f64::from(m.risk) } else { 0.0 };
///             // Keys compare lexicographically; all zeros mean priority 0.
///             self.builder.push(i, [violating, risk, 0.0], rng);
///         }
///         self.builder.finish(ranking);
///     }
/// }
///
/// let metrics = [
///     RobotMetrics { risk: 0.9, ..Default::default() },
///     RobotMetrics { constraint: true, ..Default::default() },
///     RobotMetrics { risk: 0.1, ..Default::default() },
/// ];
/// let (human_of, held) = ([None; 3], [false; 3]);
/// let context = PriorityContext { t: 0, metrics: &metrics, human_of: &human_of, held: &held, humans: 1, reachable: &[] };
/// let mut p = ViolatorsThenRisk { threshold: 0.5, builder: RankBuilder::default() };
/// let mut ranking = Vec::new();
/// p.rank(&context, &mut fleet_framework::rng::stream(1, "doc"), &mut ranking);
/// assert_eq!(ranking, [1, 0]);
/// ```
pub trait PriorityFunction: Send + Sync + 'static {
    /// Writes the ranking into `ranking` (cleared beforehand). Ties are broken with `rng`.
    fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>);
    /// Its state for a snapshot ([`snapshot`](crate::snapshot)): whatever `rank` carries from one
    /// call to the next (running statistics, a budget spent); a function that keeps nothing
    /// returns `Ok(Vec::new())`. The default says it is not implemented: runs with it cannot be
    /// resumed.
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Err(StateError::NotImplemented("PriorityFunction::save_state"))
    }
    /// Restores what [`PriorityFunction::save_state`] wrote.
    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Err(StateError::NotImplemented("PriorityFunction::restore_state"))
    }
    /// Why robot `i` is in the ranking `rank` just wrote with `context`: which of constraint
    /// violation, uncertainty and risk put it there, for the people who watch the fleet
    /// (`fleet serve`'s pages; [`RankReasons`]). The default names none, as for a random order.
    fn reasons(&self, _context: &PriorityContext<'_>, _i: usize) -> Reasons {
        Reasons::default()
    }
}

/// Which of C.U.R.'s components rank a robot ([`PriorityFunction::reasons`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Reasons {
    /// C: it is in a constraint state, and that counts.
    pub constraint: bool,
    /// U: its uncertainty is above the threshold.
    pub uncertainty: bool,
    /// R: its risk is above the threshold.
    pub risk: bool,
}

impl Reasons {
    /// The reasons as letters, "C", "UR", or "" for none.
    pub fn letters(&self) -> String {
        [(self.constraint, 'C'), (self.uncertainty, 'U'), (self.risk, 'R')]
            .iter()
            .filter(|(on, _)| *on)
            .map(|(_, c)| *c)
            .collect()
    }
}

/// The reasons of the highest-ranked robots, each step, when inserted (`fleet serve` does):
/// `reasons[k]` is why `Ranking.0[k]` is ranked, for the first `top` of the ranking.
#[derive(Resource, Clone, Debug, Default)]
pub struct RankReasons {
    /// How many of the ranking to explain.
    pub top: usize,
    /// Their reasons, in ranking order.
    pub reasons: Vec<Reasons>,
}

/// Lexicographic priority keys, sorted highest first with seeded random tie-breaks.
///
/// Push one key per robot; components are priorities ≥ 0 (negative or NaN count as 0), and keys
/// of all zeros mean priority 0 and are left out.
#[derive(Clone, Debug, Default)]
pub struct RankBuilder {
    entries: Vec<([u64; 3], u64, usize)>,
}

impl RankBuilder {
    /// Starts a new ranking, keeping the allocation.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// Adds robot `i` with priority `key` (compared component by component).
    pub fn push(&mut self, i: usize, key: [f64; 3], rng: &mut FleetRng) {
        // The bits of a non-negative float order like the float: integer keys sort faster.
        let bits = key.map(|k| if k > 0.0 { k.to_bits() } else { 0 });
        if bits.iter().any(|b| *b > 0) {
            self.entries.push((bits, rng.random(), i));
        }
    }

    /// Writes the robots, highest key first, into `ranking`.
    pub fn finish(&mut self, ranking: &mut Vec<usize>) {
        self.entries.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(b.1.cmp(&a.1)));
        ranking.clear();
        ranking.extend(self.entries.iter().map(|e| e.2));
    }
}

/// The active priority function, as a resource.
#[derive(Resource)]
pub struct Priority<P: PriorityFunction> {
    /// The function.
    pub function: P,
    /// Its generator, for tie-breaks and random priorities.
    pub rng: FleetRng,
}

/// Makes `P` the fleet's priority function: its system is the one writer of [`Ranking`].
pub struct PriorityPlugin<P: PriorityFunction> {
    function: std::sync::Mutex<Option<P>>,
}

impl<P: PriorityFunction> PriorityPlugin<P> {
    /// A plugin that installs `function`.
    pub fn new(function: P) -> Self {
        Self { function: std::sync::Mutex::new(Some(function)) }
    }
}

impl<P: PriorityFunction> Plugin for PriorityPlugin<P> {
    fn build(&self, app: &mut App) {
        let function = self
            .function
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
            .expect("invariant: a PriorityPlugin is built once");
        let seed = app.world().resource::<crate::FleetSeed>().0;
        app.add_state_part("priority", save_priority::<P>, restore_priority::<P>);
        app.insert_resource(Priority { function, rng: crate::rng::stream(seed, "priority") })
            .add_systems(Update, rank_robots::<P>.in_set(ScoreSystems::Rank));
    }
}

fn save_priority<P: PriorityFunction>(world: &World) -> Result<Vec<u8>, StateError> {
    let priority = world.resource::<Priority<P>>();
    let what = format!("the priority function {}", crate::snapshot::type_label::<P>());
    crate::snapshot::save_with_stream(&what, priority.function.save_state(), &priority.rng)
}

fn restore_priority<P: PriorityFunction>(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    let priority = &mut *world.resource_mut::<Priority<P>>();
    crate::snapshot::restore_with_stream(
        bytes,
        |state| priority.function.restore_state(state),
        &mut priority.rng,
    )
}

/// Score/Rank: runs the priority function and stores its ranking.
#[expect(
    clippy::too_many_arguments,
    reason = "a bevy system takes one parameter per resource or query it touches"
)]
pub fn rank_robots<P: PriorityFunction>(
    mut priority: ResMut<Priority<P>>,
    clock: Res<FleetClock>,
    metrics: Res<AllocationMetrics>,
    config: Res<crate::FleetConfig>,
    robots: Res<RobotStates>,
    interventions: Query<&Intervention>,
    mut held: Local<Vec<bool>>,
    mut ranking: ResMut<Ranking>,
    reasons: Option<ResMut<RankReasons>>,
    reachability: Res<crate::humans::Reachability>,
) {
    held.clear();
    held.resize(metrics.0.len(), false);
    for iv in &interventions {
        held[iv.robot] = Assignment::of(iv, metrics.0[iv.robot].constraint).is_held(config.min_teleop);
    }
    let context = PriorityContext {
        t: clock.t,
        metrics: &metrics.0,
        human_of: &robots.human,
        held: &held,
        humans: config.humans,
        reachable: &reachability.reachable,
    };
    let Priority { function, rng } = &mut *priority;
    ranking.0.clear();
    function.rank(&context, rng, &mut ranking.0);
    if let Some(mut reasons) = reasons {
        let reasons = &mut *reasons;
        reasons.reasons.clear();
        let top = reasons.top.min(ranking.0.len());
        reasons.reasons.extend(ranking.0[..top].iter().map(|&i| function.reasons(&context, i)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_builder_orders_lexicographically_and_drops_zeros() {
        let mut rng = crate::rng::stream(1, "t");
        let mut b = RankBuilder::default();
        b.push(0, [0.0, 0.0, 0.0], &mut rng);
        b.push(1, [0.0, 0.9, 0.0], &mut rng);
        b.push(2, [1.0, 0.0, 0.0], &mut rng);
        b.push(3, [0.0, 0.9, 0.5], &mut rng);
        let mut out = vec![99];
        b.finish(&mut out);
        assert_eq!(out, vec![2, 3, 1]);
    }

    #[test]
    fn ties_are_broken_by_the_seed_not_the_index() {
        let mut firsts = std::collections::BTreeSet::new();
        for seed in 0..20 {
            let mut rng = crate::rng::stream(seed, "t");
            let mut b = RankBuilder::default();
            for i in 0..4 {
                b.push(i, [1.0, 0.0, 0.0], &mut rng);
            }
            let mut out = Vec::new();
            b.finish(&mut out);
            firsts.insert(out[0]);
        }
        assert!(firsts.len() > 1, "every seed put the same robot first: {firsts:?}");
    }
}
