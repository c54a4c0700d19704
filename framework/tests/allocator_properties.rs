//! Properties of the Fleet-DAgger allocator over random rankings and assignment states.

use std::collections::BTreeSet;

use fleet_framework::{AllocationPlan, Allocator, Assignment, InterventionKind, PlanInput};
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct State {
    robots: usize,
    humans: usize,
    min_teleop: u32,
    ranking: Vec<usize>,
    assignments: Vec<Assignment>,
}

impl State {
    fn input(&self) -> PlanInput<'_> {
        PlanInput {
            robots: self.robots,
            humans: self.humans,
            min_teleop: self.min_teleop,
            ranking: &self.ranking,
            assignments: &self.assignments,
            ..PlanInput::default()
        }
    }
}

fn state() -> impl Strategy<Value = State> {
    (1usize..40, 0.0f64..=1.0, 1u32..6).prop_flat_map(|(robots, share, min_teleop)| {
        let humans = ((robots as f64) * share).round() as usize;
        let ranking =
            proptest::sample::subsequence((0..robots).collect::<Vec<_>>(), 0..=robots).prop_shuffle();
        let current = (
            proptest::sample::subsequence((0..robots).collect::<Vec<_>>(), 0..=humans).prop_shuffle(),
            proptest::collection::vec((any::<bool>(), 0u32..8, any::<bool>(), 0u32..3), humans),
            proptest::sample::subsequence((0..humans).collect::<Vec<_>>(), humans).prop_shuffle(),
        );
        (Just(robots), Just(humans), Just(min_teleop), ranking, current).prop_map(
            |(robots, humans, min_teleop, ranking, (assigned_robots, details, human_order))| {
                let assignments = assigned_robots
                    .iter()
                    .zip(&human_order)
                    .zip(&details)
                    .map(|((&robot, &human), &(reset, elapsed, c, latency))| Assignment {
                        human,
                        robot,
                        started_as: if reset {
                            InterventionKind::HardReset
                        } else {
                            InterventionKind::Teleop
                        },
                        elapsed,
                        robot_in_constraint: c,
                        latency,
                    })
                    .collect();
                State { robots, humans, min_teleop, ranking, assignments }
            },
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn allocation_keeps_every_rule(s in state()) {
        let mut plan = AllocationPlan::default();
        Allocator::default().plan(&s.input(), &mut plan);

        // The resulting assignment: kept ones with their human, plus the new ones.
        let mut human_of = vec![None; s.robots];
        for a in &s.assignments {
            if plan.keep.contains(&a.robot) {
                human_of[a.robot] = Some(a.human);
            }
        }
        for &(h, r) in &plan.assign {
            prop_assert!(human_of[r].is_none(), "robot {} assigned twice", r);
            human_of[r] = Some(h);
        }
        // One human per robot and one robot per human.
        let humans: Vec<usize> = human_of.iter().flatten().copied().collect();
        let distinct: BTreeSet<usize> = humans.iter().copied().collect();
        prop_assert_eq!(humans.len(), distinct.len());
        prop_assert!(humans.iter().all(|h| *h < s.humans));
        // Every assignment is either kept or released, exactly once.
        for a in &s.assignments {
            prop_assert_eq!(plan.keep.contains(&a.robot), !plan.release.contains(&a.robot));
            // Minimum times: held assignments are kept.
            if a.is_held(s.min_teleop) {
                prop_assert!(plan.keep.contains(&a.robot), "held robot {} released", a.robot);
            }
        }
        // Nobody outside the ranking gets a human unless held.
        for (r, h) in human_of.iter().enumerate() {
            if h.is_some() {
                let held = s.assignments.iter().any(|a| a.robot == r && a.is_held(s.min_teleop));
                prop_assert!(held || s.ranking.contains(&r), "unranked robot {} helped", r);
            }
        }
        // No positive-priority robot is left unhelped while a human is free, and the helped ones
        // are a prefix of the ranking.
        let free = s.humans - humans.len();
        let first_unhelped = s.ranking.iter().position(|r| human_of[*r].is_none());
        if let Some(k) = first_unhelped {
            prop_assert_eq!(free, 0, "robot {} unhelped with {} humans free", s.ranking[k], free);
            prop_assert!(s.ranking[k..].iter().all(|r| human_of[*r].is_none()
                || s.assignments.iter().any(|a| a.robot == *r && a.is_held(s.min_teleop))));
        }
        // A kept robot keeps the same human (no switch).
        for a in &s.assignments {
            if plan.keep.contains(&a.robot) {
                prop_assert_eq!(human_of[a.robot], Some(a.human));
            }
        }
    }

    #[test]
    fn robots_out_of_reach_are_never_helped(s in state(), seed in any::<u64>()) {
        // Every third robot, shifted by the seed, is out of reach.
        let reachable: Vec<bool> = (0..s.robots).map(|r| !(r as u64 + seed % 3).is_multiple_of(3)).collect();
        let mut plan = AllocationPlan::default();
        Allocator::default().plan(&PlanInput { reachable: &reachable, ..s.input() }, &mut plan);
        let mut human_of = vec![None; s.robots];
        for a in &s.assignments {
            if plan.keep.contains(&a.robot) {
                human_of[a.robot] = Some(a.human);
            }
        }
        for &(h, r) in &plan.assign {
            human_of[r] = Some(h);
        }
        for (r, h) in human_of.iter().enumerate() {
            prop_assert!(reachable[r] || h.is_none(), "robot {} out of reach is helped", r);
        }
        for a in &s.assignments {
            // Cut off out of reach, whatever held it; held and reachable, kept.
            if !reachable[a.robot] {
                prop_assert!(plan.release.contains(&a.robot));
            } else if a.is_held(s.min_teleop) {
                prop_assert!(plan.keep.contains(&a.robot));
            }
        }
        // The reachable ranked robots are served first while humans are free.
        let helped = human_of.iter().flatten().count();
        let free = s.humans - helped;
        if let Some(k) = s.ranking.iter().position(|r| reachable[*r] && human_of[*r].is_none()) {
            prop_assert_eq!(free, 0, "robot {} unhelped with {} humans free", s.ranking[k], free);
        }
    }
}
