//! C-prioritization: robots in a constraint state first, every other robot priority 0.

use fleet_framework::prelude::*;

/// C-prioritization (the paper's Behavior Cloning allocation): constraint-violating robots get
/// priority 1, ordered among themselves by a seeded random draw so no robot index is favoured;
/// all others get 0, so humans only ever hard-reset.
#[derive(Clone, Debug, Default)]
pub struct ConstraintPriority {
    builder: RankBuilder,
}

impl PriorityFunction for ConstraintPriority {
    fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>) {
        self.builder.clear();
        for (i, m) in context.metrics.iter().enumerate() {
            if m.constraint {
                self.builder.push(i, [1.0, 0.0, 0.0], rng);
            }
        }
        self.builder.finish(ranking);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    #[test]
    fn ranks_exactly_the_violators() {
        let metrics: Vec<RobotMetrics> = [false, true, false, true, true]
            .into_iter()
            .map(|c| RobotMetrics { constraint: c, uncertainty: 0.9, risk: 0.9, ..Default::default() })
            .collect();
        let context = PriorityContext { t: 0, metrics: &metrics, human_of: &[None; 5], humans: 2 };
        let mut ranking = Vec::new();
        ConstraintPriority::default().rank(&context, &mut rng::stream(1, "t"), &mut ranking);
        ranking.sort();
        assert_eq!(ranking, vec![1, 3, 4]);
    }
}
