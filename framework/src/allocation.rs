//! The Fleet-DAgger allocator (Hoque et al., Algorithm 1), with the hold rules of DESIGN.md.
//!
//! [`Allocator::plan`] is the whole decision as a pure function of the ranking and the current
//! assignments; [`allocate_humans`] applies it to the entities.

use bevy_ecs::prelude::*;

use crate::config::FleetConfig;
use crate::fleet::{FleetIndex, HumanStatus, Intervention, InterventionKind, Mode, Ranking, RobotStates};
use crate::metrics::FleetMetrics;

/// An assignment in force at the start of a step, as the allocator sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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
        }
    }

    /// Whether the rules hold the human on this robot regardless of priority: a robot in a
    /// constraint state keeps its human until the hard reset is done (exactly t_R steps, since
    /// only the reset clears the constraint), and a teleoperation keeps its human for at least
    /// t_T steps from its first step — also across a hard reset that interrupts it.
    pub fn is_held(&self, min_teleop: u32) -> bool {
        self.robot_in_constraint || (self.started_as == InterventionKind::Teleop && self.elapsed < min_teleop)
    }
}

/// The allocator's decision for one step.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AllocationPlan {
    /// Robots whose current human stays (held by the rules, or still ranked high enough).
    pub keep: Vec<usize>,
    /// Robots whose human is released.
    pub release: Vec<usize>,
    /// New assignments `(human, robot)`, in rank order.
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
}

impl Allocator {
    /// Decides who helps whom this step.
    ///
    /// `ranking` lists robots with positive priority, highest first; `assignments` are those in
    /// force from the previous step; `away[h]` says human h cannot help this step (an empty slice:
    /// everyone can). Held robots keep their human; the free humans go to the highest-ranked
    /// robots that are not held, in rank order; such a robot that already has a human keeps that
    /// same human; every other assignment ends. A human who is away is not free, and their
    /// assignment ends whatever held it: its robot is released, and ranks like any other.
    /// `reachable[r]` says robot r can be reached this step (an empty slice: all can): an
    /// unreachable robot is never chosen, and its assignment is cut off whatever held it (its
    /// human is free for the others).
    ///
    /// # Panics
    /// If the ranking names a robot index ≥ `robots`: a priority function bug.
    pub fn plan(
        &mut self,
        robots: usize,
        humans: usize,
        min_teleop: u32,
        ranking: &[usize],
        assignments: &[Assignment],
        away: &[bool],
        reachable: &[bool],
        plan: &mut AllocationPlan,
    ) {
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

        let mut free_humans = self.human_busy.iter().enumerate().filter(|(_, busy)| !**busy);
        for &r in &self.new_robots {
            self.robot_flags[r] = NONE;
            let (h, _) =
                free_humans.next().expect("invariant: no more new robots are chosen than humans are free");
            plan.assign.push((h, r));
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

/// Allocate: applies [`Allocator::plan`] to robots, humans and intervention entities, and sets
/// every robot's [`Mode`] for the step.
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
    connectivity: Option<Res<crate::connectivity::Connectivity>>,
) {
    let AllocationScratch { allocator, assignments, entities, plan, released, away } = &mut *scratch;
    let reachable = connectivity.as_ref().map_or(&[][..], |c| &c.reachable[..]);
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
        away[h] = humans.get(entity).is_ok_and(|status| status.away);
    }
    allocator.plan(
        config.robots,
        config.humans,
        config.min_teleop,
        &ranking.0,
        assignments,
        away,
        reachable,
        plan,
    );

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
    for &(h, r) in &plan.assign {
        let kind = if robots.constraint[r] { InterventionKind::HardReset } else { InterventionKind::Teleop };
        let entity =
            commands.spawn(Intervention { human: h, robot: r, started_as: kind, kind, elapsed: 0 }).id();
        robots.human[r] = Some(h);
        robots.intervention[r] = Some(entity);
        humans.get_mut(index.humans[h]).expect("invariant: human entity exists").intervention = Some(entity);
        metrics.switches += 1;
    }

    for ((mode, human), &constraint) in robots.mode.iter_mut().zip(&robots.human).zip(&robots.constraint) {
        *mode = match (human.is_some(), constraint) {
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
        Assignment { human, robot, started_as, elapsed, robot_in_constraint: c }
    }

    fn plan(
        robots: usize,
        humans: usize,
        t_t: u32,
        ranking: &[usize],
        current: &[Assignment],
    ) -> AllocationPlan {
        let mut p = AllocationPlan::default();
        Allocator::default().plan(robots, humans, t_t, ranking, current, &[], &[], &mut p);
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
        alloc.plan(4, 2, 5, &[3, 2], &[a(0, 1, Teleop, 0, false)], &[true, false], &[], &mut p);
        alloc.plan(4, 2, 5, &[3, 2], &[], &[], &[], &mut p);
        assert_eq!(p.assign, vec![(0, 3), (1, 2)]);
    }

    #[test]
    fn an_unreachable_robot_is_not_chosen_and_its_assignment_is_cut_off() {
        let mut p = AllocationPlan::default();
        // Robot 4 ranks first but is out of reach: the two humans go to 1 and 3.
        Allocator::default().plan(5, 2, 3, &[4, 1, 3], &[], &[], &[true, true, true, true, false], &mut p);
        assert_eq!(p.assign, vec![(0, 1), (1, 3)]);
        // Human 1 is resetting robot 2 (held) when it goes out of reach: released, and human 1
        // takes the top reachable robot.
        let reachable = [true, true, false, true, true];
        Allocator::default().plan(5, 2, 3, &[2, 4], &[a(1, 2, HardReset, 1, true)], &[], &reachable, &mut p);
        assert_eq!(p.release, vec![2]);
        assert!(p.keep.is_empty());
        assert_eq!(p.assign, vec![(0, 4)]);
        assert_eq!(p.assign.len() + p.keep.len(), 1, "one ranked reachable robot for two free humans");
    }

    #[test]
    fn a_human_who_is_away_is_not_assigned_and_releases_even_a_held_robot() {
        let mut p = AllocationPlan::default();
        // Human 0 is away; human 1 is free: only one robot is served.
        Allocator::default().plan(5, 2, 3, &[4, 1, 3], &[], &[true, false], &[], &mut p);
        assert_eq!(p.assign, vec![(1, 4)]);
        // Human 1 held robot 2 (constraint, so held) and goes away: robot 2 is released, ranks
        // first, and gets human 0.
        Allocator::default().plan(
            5,
            2,
            3,
            &[2, 4],
            &[a(1, 2, HardReset, 1, true)],
            &[false, true],
            &[],
            &mut p,
        );
        assert_eq!(p.release, vec![2]);
        assert_eq!(p.assign, vec![(0, 2)]);
        assert!(p.keep.is_empty());
        // Everyone away: nothing assigned, every assignment released.
        Allocator::default().plan(3, 1, 3, &[0], &[a(0, 1, Teleop, 0, false)], &[true], &[], &mut p);
        assert_eq!((p.assign.len(), p.keep.len(), p.release.clone()), (0, 0, vec![1]));
    }
}
