//! A priority function for tests: robots ranked by a seeded random draw.

use fleet_framework::Probability;
use fleet_framework::prelude::*;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Scene configuration of [`RandomPriority`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomConfig {
    /// Robots whose draw is at or below this get priority 0.
    pub threshold: Probability,
}

/// Each step, every robot draws a priority uniformly from [0, 1); those above the threshold are
/// ranked by their draw. Exercises teleoperation without any estimates.
#[derive(Clone, Debug)]
pub struct RandomPriority {
    config: RandomConfig,
    builder: RankBuilder,
}

impl RandomPriority {
    /// The priority function for `config`.
    pub fn new(config: RandomConfig) -> Self {
        Self { config, builder: RankBuilder::default() }
    }
}

impl PriorityFunction for RandomPriority {
    fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>) {
        self.builder.clear();
        let threshold = self.config.threshold.get();
        for i in 0..context.metrics.len() {
            let draw: f64 = rng.random();
            let p = if draw > threshold { draw } else { 0.0 };
            self.builder.push(i, [p, 0.0, 0.0], rng);
        }
        self.builder.finish(ranking);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // its scratch is cleared on every call
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    fn rank(threshold: f64, seed: u64) -> Vec<usize> {
        let metrics = vec![RobotMetrics::default(); 200];
        let human_of = vec![None; 200];
        let held = vec![false; 200];
        let context = PriorityContext {
            t: 0,
            metrics: &metrics,
            human_of: &human_of,
            held: &held,
            humans: 5,
            reachable: &[],
        };
        let mut p = RandomPriority::new(RandomConfig {
            threshold: Probability::try_from(threshold).expect("probability"),
        });
        let mut ranking = Vec::new();
        p.rank(&context, &mut rng::stream(seed, "t"), &mut ranking);
        ranking
    }

    #[test]
    fn the_threshold_sets_how_many_robots_are_ranked() {
        let share = |t| rank(t, 3).len() as f64 / 200.0;
        assert!((share(0.8) - 0.2).abs() < 0.08, "{}", share(0.8));
        assert_eq!(share(1.0), 0.0);
        assert_eq!(rank(0.5, 9), rank(0.5, 9), "same seed, same ranking");
        assert_ne!(rank(0.5, 9), rank(0.5, 10));
    }
}
