//! The Fleet-DAgger allocator (Hoque et al., Algorithm 1), with the hold rules of docs/DESIGN.md.
//!
//! [`Allocator::plan`] is the whole decision as a pure function of the ranking and the current
//! assignments; [`allocate_humans`] applies it to the entities.

use bevy_ecs::prelude::*;

use crate::config::FleetConfig;
use crate::fleet::{FleetIndex, HumanStatus, Intervention, InterventionKind, Mode, Ranking, RobotStates};
use crate::humans::{Duty, Reachability, SwitchLatency};
use crate::metrics::FleetMetrics;

/// An assignment in force at the start of a step, as the allocator sees it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Assignment {
    /// The human's index.
    pub human: usize,
    /// The robot's index.
    pub robot: usize,
    /// How the assignment started.
    pub started_as: InterventionKind,
    /// Timesteps completed since its first step.
    pub elapsed: u32,
    /// Whether the robot is in a constraint state at the start of this step.
    pub robot_in_constraint: bool,
    /// Steps the human spends taking over the robot before acting on it (the switching latency;
    /// 0 without the latency model, [`latency`](crate::latency)).
    pub latency: u32,
}

impl Assignment {
    /// The assignment that an intervention entity stands for, with its robot's constraint state
    /// at the start of the step.
    pub fn of(intervention: &Intervention, robot_in_constraint: bool) -> Self {
        Self {
            human: intervention.human,
            robot: intervention.robot,
            started_as: intervention.started_as,
            elapsed: intervention.elapsed,
            robot_in_constraint,
            latency: intervention.latency,
        }
    }

    /// Whether the rules hold the human on this robot regardless of priority: a robot in a
    /// constraint state keeps its human until the hard reset is done (exactly t_R steps, since
    /// only the reset clears the constraint), a human taking over a robot stays through the
    /// switching latency, and a teleoperation keeps its human for at least t_T steps from the
    /// first step the human acts — also across a hard reset that interrupts it.
    pub fn is_held(&self, min_teleop: u32) -> bool {
        let minimum = if self.started_as == InterventionKind::Teleop { min_teleop } else { 0 };
        self.robot_in_constraint || self.elapsed < self.latency.saturating_add(minimum)
    }
}

/// What the allocator decides from, for one step.
#[derive(Clone, Copy, Debug, Default)]
pub struct PlanInput<'a> {
    /// N.
    pub robots: usize,
    /// M.
    pub humans: usize,
    /// t_T.
    pub min_teleop: u32,
    /// Robots with positive priority, highest first.
    pub ranking: &'a [usize],
    /// The assignments in force from the previous step.
    pub assignments: &'a [Assignment],
    /// `away[h]`: human h cannot help this step (empty: everyone can).
    pub away: &'a [bool],
    /// `reachable[r]`: robot r can be reached this step (empty: all can).
    pub reachable: &'a [bool],
}

/// Which free human goes to which newly chosen robot: the swappable part of the allocator.
///
/// The allocator decides *which* robots get a new human (the highest-ranked ones that are not
/// held, Algorithm 1); a matching decides *who* goes where. [`InOrder`] is the paper's (humans by
/// index, robots by rank); [`SkilledFirst`] sends the most skilled free human to the
/// highest-ranked robot. A user's own is installed with [`Matching`]:
///
/// ```
/// use fleet_framework::{HumanMatching, Matching};
///
/// /// The last free human to the first robot.
/// struct Reversed;
///
/// impl HumanMatching for Reversed {
///     fn pair(&mut self, robots: &[usize], humans: &[usize], pairs: &mut Vec<(usize, usize)>) {
///         pairs.extend(humans.iter().rev().copied().zip(robots.iter().copied()));
///     }
/// }
///
/// let _resource = Matching::new(Reversed); // app.insert_resource(...)
/// let mut pairs = Vec::new();
/// Reversed.pair(&[7, 3], &[0, 1, 2], &mut pairs);
/// assert_eq!(pairs, [(2, 7), (1, 3)]);
/// ```
pub trait HumanMatching: Send + Sync + 'static {
    /// Pairs `humans` (the free humans, by index, at least as many as robots) with `robots` (the
    /// newly chosen robots, highest rank first): one `(human, robot)` per robot, in the order of
    /// `robots`, each human at most once, appended to `pairs` (empty on entry).
    fn pair(&mut self, robots: &[usize], humans: &[usize], pairs: &mut Vec<(usize, usize)>);
}

/// The paper's matching (Algorithm 1): the free humans in index order to the chosen robots in
/// rank order.
#[derive(Clone, Copy, Debug, Default)]
pub struct InOrder;

impl HumanMatching for InOrder {
    fn pair(&mut self, robots: &[usize], humans: &[usize], pairs: &mut Vec<(usize, usize)>) {
        pairs.extend(humans.iter().copied().zip(robots.iter().copied()));
    }
}

/// The most skilled free human to the highest-ranked chosen robot, the next to the next.
#[derive(Clone, Debug)]
pub struct SkilledFirst {
    /// Each human's place from the most skilled (0) on.
    place: Vec<usize>,
    free: Vec<usize>,
}

impl SkilledFirst {
    /// A matching by `error[h]`, how badly human h teleoperates (lower is better); ties go to the
    /// lower index.
    pub fn new(error: &[f64]) -> Self {
        let mut order: Vec<usize> = (0..error.len()).collect();
        order.sort_by(|&a, &b| error[a].total_cmp(&error[b]).then(a.cmp(&b)));
        let mut place = vec![0; error.len()];
        for (k, &h) in order.iter().enumerate() {
            place[h] = k;
        }
        Self { place, free: Vec::new() }
    }
}

impl HumanMatching for SkilledFirst {
    fn pair(&mut self, robots: &[usize], humans: &[usize], pairs: &mut Vec<(usize, usize)>) {
        self.free.clear();
        self.free.extend_from_slice(humans);
        let place = &self.place;
        self.free.sort_by_key(|&h| place.get(h).copied().unwrap_or(usize::MAX));
        pairs.extend(self.free.iter().copied().zip(robots.iter().copied()));
    }
}

/// The matching the allocator uses, when a run installs one (without it: [`InOrder`]).
#[derive(Resource)]
pub struct Matching(pub Box<dyn HumanMatching>);

impl Matching {
    /// Installs `matching`.
    pub fn new(matching: impl HumanMatching) -> Self {
        Self(Box::new(matching))
    }
}

/// The allocator's decision for one step.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AllocationPlan {
    /// Robots whose current human stays (held by the rules, or still ranked high enough).
    pub keep: Vec<usize>,
    /// Robots whose human is released.
    pub release: Vec<usize>,
    /// New assignments `(human, robot)`, in rank order of the robots.
    pub assign: Vec<(usize, usize)>,
}

const NONE: u8 = 0;
const HELD: u8 = 1;
const EXPIRED: u8 = 2;
const KEPT: u8 = 3;
const CHOSEN: u8 = 4;

/// The Fleet-DAgger allocation rule, with scratch space reused from step to step.
///
/// Cost per step is O(M + the ranking prefix it reads), independent of N beyond that.
#[derive(Clone, Debug, Default)]
pub struct Allocator {
    robot_flags: Vec<u8>,
    human_busy: Vec<bool>,
    new_robots: Vec<usize>,
    free_humans: Vec<usize>,
}

impl Allocator {
    /// Decides who helps whom this step, with the paper's matching ([`InOrder`]).
    ///
    /// Held robots keep their human; the free humans go to the highest-ranked robots that are
    /// not held, in rank order; such a robot that already has a human keeps that same human;
    /// every other assignment ends. A human who is away is not free, and their assignment ends
    /// whatever held it: its robot is released, and ranks like any other. An unreachable robot
    /// is never chosen, and its assignment is cut off whatever held it (its human is free for the
    /// others).
    ///
    /// # Panics
    /// If the ranking names a robot index ≥ `robots`: a priority function bug.
    pub fn plan(&mut self, input: &PlanInput<'_>, plan: &mut AllocationPlan) {
        self.plan_with(input, &mut InOrder, plan);
    }

    /// [`plan`](Self::plan), with `matching` deciding which free human goes to which newly
    /// chosen robot.
    ///
    /// # Panics
    /// If the ranking names a robot index ≥ `robots` (a priority function bug), or the matching
    /// breaks its contract (a robot left out or paired twice, a human who is not free).
    pub fn plan_with(
        &mut self,
        input: &PlanInput<'_>,
        matching: &mut dyn HumanMatching,
        plan: &mut AllocationPlan,
    ) {
        let PlanInput { robots, humans, min_teleop, ranking, assignments, away, reachable } = *input;
        let unreachable = |r: usize| reachable.get(r).is_some_and(|ok| !ok);
        plan.keep.clear();
        plan.release.clear();
        plan.assign.clear();
        self.new_robots.clear();
        self.robot_flags.resize(robots, NONE);
        self.human_busy.clear();
        self.human_busy.resize(humans, false);
        let mut busy = 0;
        for (h, &is_away) in away.iter().enumerate().take(humans) {
            if is_away {
                self.human_busy[h] = true;
                busy += 1;
            }
        }

        for a in assignments {
            if self.human_busy[a.human] || unreachable(a.robot) {
                // The human is away, or the robot out of reach: the robot is released (and may be
                // chosen again below if it is reachable).
                plan.release.push(a.robot);
            } else if a.is_held(min_teleop) {
                self.robot_flags[a.robot] = HELD;
                self.human_busy[a.human] = true;
                plan.keep.push(a.robot);
                busy += 1;
            } else {
                self.robot_flags[a.robot] = EXPIRED;
            }
        }

        let free = humans.saturating_sub(busy);
        let mut taken = 0;
        for &r in ranking {
            if taken == free {
                break;
            }
            if unreachable(r) {
                continue;
            }
            let flag = self
                .robot_flags
                .get_mut(r)
                .unwrap_or_else(|| panic!("invariant: ranking names robot {r} of {robots}"));
            match *flag {
                NONE => {
                    *flag = CHOSEN;
                    self.new_robots.push(r);
                    taken += 1;
                }
                EXPIRED => {
                    *flag = KEPT;
                    plan.keep.push(r);
                    taken += 1;
                }
                // Held robots are served already; a robot ranked twice counts once.
                _ => {}
            }
        }

        for a in assignments {
            match self.robot_flags[a.robot] {
                EXPIRED => plan.release.push(a.robot),
                KEPT => self.human_busy[a.human] = true,
                _ => {}
            }
            self.robot_flags[a.robot] = NONE;
        }

        self.free_humans.clear();
        self.free_humans
            .extend(self.human_busy.iter().enumerate().filter(|(_, busy)| !**busy).map(|(h, _)| h));
        assert!(
            self.free_humans.len() >= self.new_robots.len(),
            "invariant: no more new robots are chosen than humans are free"
        );
        if self.new_robots.is_empty() {
            return;
        }
        matching.pair(&self.new_robots, &self.free_humans, &mut plan.assign);
        // The matching's contract: every chosen robot once, in rank order, each human free and once.
        assert_eq!(plan.assign.len(), self.new_robots.len(), "matching: one human per chosen robot");
        for (&(h, r), &chosen) in plan.assign.iter().zip(&self.new_robots) {
            assert_eq!(r, chosen, "matching: the robots in the order given");
            assert!(h < humans && !self.human_busy[h], "matching: human {h} is not free");
            self.human_busy[h] = true;
        }
        for &r in &self.new_robots {
            self.robot_flags[r] = NONE;
        }
    }
}

impl SwitchLatency {
    /// The assignments that stay this step (their human still on the robot in `human_of`, once
    /// the allocator released the others) keep their latency; the others end.
    pub fn begin_step(&mut self, assignments: &[Assignment], human_of: &[Option<usize>]) {
        self.latency.fill(0);
        self.switching.fill(false);
        for a in assignments {
            if human_of[a.robot] == Some(a.human) {
                self.latency[a.robot] = a.latency;
                self.switching[a.robot] = a.elapsed < a.latency;
            }
        }
    }
}

/// The scratch state of [`allocate_humans`].
#[derive(Default)]
pub struct AllocationScratch {
    allocator: Allocator,
    assignments: Vec<Assignment>,
    entities: Vec<Entity>,
    plan: AllocationPlan,
    released: Vec<bool>,
    away: Vec<bool>,
}

/// Allocate/Assign: applies [`Allocator::plan_with`] (with the run's [`Matching`], if any) to
/// robots, humans and intervention entities, with the humans who are away (a person not there,
/// a human off duty: [`Duty`]) and the robots out of reach ([`Reachability`]); draws each new
/// assignment's switching latency ([`SwitchLatency`], 0 unless modelled); and sets every robot's [`Mode`] for the step: a human who is still taking
/// over a robot does not act on it yet (the robot runs its own policy, or idles in a constraint
/// state).
#[allow(clippy::too_many_arguments)]
pub fn allocate_humans(
    mut commands: Commands,
    config: Res<FleetConfig>,
    ranking: Res<Ranking>,
    index: Res<FleetIndex>,
    mut scratch: Local<AllocationScratch>,
    interventions: Query<(Entity, &Intervention)>,
    mut robots: ResMut<RobotStates>,
    mut humans: Query<&mut HumanStatus>,
    mut metrics: ResMut<FleetMetrics>,
    reachability: Res<Reachability>,
    duty: Res<Duty>,
    mut matching: Option<ResMut<Matching>>,
    mut latency: ResMut<SwitchLatency>,
) {
    let AllocationScratch { allocator, assignments, entities, plan, released, away } = &mut *scratch;
    let reachable = &reachability.reachable[..];
    let robots = &mut *robots;
    assignments.clear();
    entities.clear();
    for (entity, iv) in &interventions {
        assignments.push(Assignment::of(iv, robots.constraint[iv.robot]));
        entities.push(entity);
    }
    away.clear();
    away.resize(config.humans, false);
    for (h, &entity) in index.humans.iter().enumerate() {
        away[h] = duty.off_duty[h] || humans.get(entity).is_ok_and(|status| status.away);
    }
    let input = PlanInput {
        robots: config.robots,
        humans: config.humans,
        min_teleop: config.min_teleop,
        ranking: &ranking.0,
        assignments,
        away,
        reachable,
    };
    match matching.as_mut() {
        Some(matching) => allocator.plan_with(&input, matching.0.as_mut(), plan),
        None => allocator.plan(&input, plan),
    }

    released.resize(config.robots, false);
    for &r in &plan.release {
        released[r] = true;
    }
    for (k, a) in assignments.iter().enumerate() {
        if !released[a.robot] {
            continue;
        }
        released[a.robot] = false;
        commands.entity(entities[k]).despawn();
        robots.human[a.robot] = None;
        robots.intervention[a.robot] = None;
        humans.get_mut(index.humans[a.human]).expect("invariant: human entity exists").intervention = None;
        // A robot released by a human who is away and given another one counts one switch.
        if !plan.assign.iter().any(|&(_, r)| r == a.robot) {
            metrics.switches += 1;
        }
    }
    // Without the latency model every latency stays 0: nothing to keep, draw or count.
    let modelled = latency.modelled;
    if modelled {
        latency.begin_step(assignments, &robots.human);
    }
    for &(h, r) in &plan.assign {
        let kind = if robots.constraint[r] { InterventionKind::HardReset } else { InterventionKind::Teleop };
        let steps = if modelled { latency.draw(r) } else { 0 };
        let intervention =
            Intervention { human: h, robot: r, started_as: kind, kind, elapsed: 0, latency: steps };
        let entity = commands.spawn(intervention).id();
        robots.human[r] = Some(h);
        robots.intervention[r] = Some(entity);
        humans.get_mut(index.humans[h]).expect("invariant: human entity exists").intervention = Some(entity);
        metrics.switches += 1;
    }

    if modelled {
        latency.count();
    }
    for ((mode, human), (&constraint, &switching)) in
        robots.mode.iter_mut().zip(&robots.human).zip(robots.constraint.iter().zip(&latency.switching))
    {
        let acting = human.is_some() && !switching;
        *mode = match (acting, constraint) {
            (true, true) => Mode::Reset,
            (true, false) => Mode::Teleop,
            (false, true) => Mode::Idle,
            (false, false) => Mode::Robot,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use InterventionKind::*;

    fn a(human: usize, robot: usize, started_as: InterventionKind, elapsed: u32, c: bool) -> Assignment {
        Assignment { human, robot, started_as, elapsed, robot_in_constraint: c, latency: 0 }
    }

    fn input<'a>(
        robots: usize,
        humans: usize,
        min_teleop: u32,
        ranking: &'a [usize],
        assignments: &'a [Assignment],
    ) -> PlanInput<'a> {
        PlanInput { robots, humans, min_teleop, ranking, assignments, ..PlanInput::default() }
    }

    fn plan(
        robots: usize,
        humans: usize,
        t_t: u32,
        ranking: &[usize],
        current: &[Assignment],
    ) -> AllocationPlan {
        let mut p = AllocationPlan::default();
        Allocator::default().plan(&input(robots, humans, t_t, ranking, current), &mut p);
        p
    }

    #[test]
    fn free_humans_go_to_the_top_of_the_ranking_in_order() {
        let p = plan(5, 2, 3, &[4, 1, 3], &[]);
        assert_eq!(p.assign, vec![(0, 4), (1, 1)]);
        assert!(p.keep.is_empty() && p.release.is_empty());
    }

    #[test]
    fn held_robots_keep_their_human_and_others_fill_the_rest() {
        // Robot 2 teleoperated for 1 step of t_T = 3: held although unranked.
        let p = plan(5, 2, 3, &[4, 1, 3], &[a(1, 2, Teleop, 1, false)]);
        assert_eq!(p.keep, vec![2]);
        assert_eq!(p.assign, vec![(0, 4)]);
    }

    #[test]
    fn a_robot_still_ranked_high_keeps_the_same_human() {
        let p = plan(5, 2, 1, &[3, 2], &[a(1, 2, Teleop, 5, false)]);
        assert_eq!(p.keep, vec![2]);
        assert_eq!(p.assign, vec![(0, 3)]);
        assert!(p.release.is_empty());
    }

    #[test]
    fn expired_and_unranked_robots_lose_their_human() {
        let p = plan(5, 2, 2, &[0], &[a(0, 2, Teleop, 2, false), a(1, 3, HardReset, 4, false)]);
        assert_eq!(p.release, vec![2, 3]);
        assert_eq!(p.assign, vec![(0, 0)]);
    }

    #[test]
    fn a_robot_ranked_below_the_free_slots_loses_its_human() {
        // One human, whose teleop expired on robot 2; robot 4 now ranks first.
        let p = plan(5, 1, 1, &[4, 2], &[a(0, 2, Teleop, 3, false)]);
        assert_eq!(p.release, vec![2]);
        assert_eq!(p.assign, vec![(0, 4)]);
    }

    #[test]
    fn a_constrained_robot_holds_its_human_whatever_the_assignment_started_as() {
        let p = plan(3, 1, 1, &[0], &[a(0, 2, Teleop, 9, true)]);
        assert_eq!(p.keep, vec![2]);
        assert!(p.assign.is_empty());
        let p = plan(3, 1, 1, &[0], &[a(0, 2, HardReset, 9, true)]);
        assert_eq!(p.keep, vec![2]);
    }

    #[test]
    fn a_reset_assignment_is_not_held_by_the_teleop_minimum() {
        let p = plan(3, 1, 10, &[0], &[a(0, 2, HardReset, 2, false)]);
        assert_eq!(p.release, vec![2]);
        assert_eq!(p.assign, vec![(0, 0)]);
    }

    #[test]
    fn no_humans_and_empty_rankings() {
        assert_eq!(plan(3, 0, 1, &[0, 1], &[]), AllocationPlan::default());
        assert_eq!(plan(3, 3, 1, &[], &[]), AllocationPlan::default());
    }

    #[test]
    fn every_robot_helped_when_m_equals_n() {
        let p = plan(3, 3, 1, &[2, 0, 1], &[]);
        assert_eq!(p.assign, vec![(0, 2), (1, 0), (2, 1)]);
    }

    #[test]
    fn duplicates_in_a_ranking_count_once() {
        let p = plan(3, 2, 1, &[1, 1, 0], &[]);
        assert_eq!(p.assign, vec![(0, 1), (1, 0)]);
    }

    #[test]
    fn scratch_is_clean_between_calls() {
        let mut alloc = Allocator::default();
        let mut p = AllocationPlan::default();
        let current = [a(0, 1, Teleop, 0, false)];
        alloc.plan(&PlanInput { away: &[true, false], ..input(4, 2, 5, &[3, 2], &current) }, &mut p);
        alloc.plan(&input(4, 2, 5, &[3, 2], &[]), &mut p);
        assert_eq!(p.assign, vec![(0, 3), (1, 2)]);
    }

    #[test]
    fn an_unreachable_robot_is_not_chosen_and_its_assignment_is_cut_off() {
        let mut p = AllocationPlan::default();
        // Robot 4 ranks first but is out of reach: the two humans go to 1 and 3.
        let reachable = [true, true, true, true, false];
        Allocator::default()
            .plan(&PlanInput { reachable: &reachable, ..input(5, 2, 3, &[4, 1, 3], &[]) }, &mut p);
        assert_eq!(p.assign, vec![(0, 1), (1, 3)]);
        // Human 1 is resetting robot 2 (held) when it goes out of reach: released, and human 1
        // takes the top reachable robot.
        let reachable = [true, true, false, true, true];
        let current = [a(1, 2, HardReset, 1, true)];
        Allocator::default()
            .plan(&PlanInput { reachable: &reachable, ..input(5, 2, 3, &[2, 4], &current) }, &mut p);
        assert_eq!(p.release, vec![2]);
        assert!(p.keep.is_empty());
        assert_eq!(p.assign, vec![(0, 4)]);
        assert_eq!(p.assign.len() + p.keep.len(), 1, "one ranked reachable robot for two free humans");
    }

    #[test]
    fn a_human_who_is_away_is_not_assigned_and_releases_even_a_held_robot() {
        let mut p = AllocationPlan::default();
        // Human 0 is away; human 1 is free: only one robot is served.
        Allocator::default()
            .plan(&PlanInput { away: &[true, false], ..input(5, 2, 3, &[4, 1, 3], &[]) }, &mut p);
        assert_eq!(p.assign, vec![(1, 4)]);
        // Human 1 held robot 2 (constraint, so held) and goes away: robot 2 is released, ranks
        // first, and gets human 0.
        let current = [a(1, 2, HardReset, 1, true)];
        Allocator::default()
            .plan(&PlanInput { away: &[false, true], ..input(5, 2, 3, &[2, 4], &current) }, &mut p);
        assert_eq!(p.release, vec![2]);
        assert_eq!(p.assign, vec![(0, 2)]);
        assert!(p.keep.is_empty());
        // Everyone away: nothing assigned, every assignment released.
        let current = [a(0, 1, Teleop, 0, false)];
        Allocator::default().plan(&PlanInput { away: &[true], ..input(3, 1, 3, &[0], &current) }, &mut p);
        assert_eq!((p.assign.len(), p.keep.len(), p.release.clone()), (0, 0, vec![1]));
    }

    #[test]
    fn a_switching_human_is_held_and_the_teleop_minimum_counts_from_the_first_acting_step() {
        // Latency 2, t_T = 3: held for elapsed 0..5, free at 5.
        let held = |elapsed| Assignment { latency: 2, ..a(0, 1, Teleop, elapsed, false) }.is_held(3);
        assert!((0..5).all(held));
        assert!(!held(5));
        // A reset assignment is held through its latency, then by the constraint alone.
        let reset = |elapsed, c| Assignment { latency: 2, ..a(0, 1, HardReset, elapsed, c) }.is_held(3);
        assert!(reset(1, false) && !reset(2, false) && reset(7, true));
    }

    #[test]
    fn skilled_first_sends_the_best_free_human_to_the_top_robot() {
        // Human 2 is the best, then 0, then 1 and 3 (tie: lower index first).
        let mut matching = SkilledFirst::new(&[0.1, 0.5, 0.0, 0.5]);
        let mut p = AllocationPlan::default();
        Allocator::default().plan_with(&input(6, 4, 1, &[5, 4, 3], &[]), &mut matching, &mut p);
        assert_eq!(p.assign, vec![(2, 5), (0, 4), (1, 3)]);
        // Human 2 held on robot 0: the next best goes to the top robot.
        let current = [a(2, 0, Teleop, 0, false)];
        Allocator::default().plan_with(&input(6, 4, 5, &[5, 4], &current), &mut matching, &mut p);
        assert_eq!(p.assign, vec![(0, 5), (1, 4)]);
        assert_eq!(p.keep, vec![0]);
    }

    #[test]
    #[should_panic(expected = "matching: human 0 is not free")]
    fn a_matching_that_breaks_its_contract_is_caught() {
        struct AlwaysHumanZero;
        impl HumanMatching for AlwaysHumanZero {
            fn pair(&mut self, robots: &[usize], _: &[usize], pairs: &mut Vec<(usize, usize)>) {
                pairs.extend(robots.iter().map(|&r| (0, r)));
            }
        }
        let current = [a(0, 0, Teleop, 0, false)];
        Allocator::default().plan_with(
            &input(3, 2, 5, &[2], &current),
            &mut AlwaysHumanZero,
            &mut AllocationPlan::default(),
        );
    }
}
