//! Budget-matched Random: as much human time in expectation as another run used, given to
//! random robots.

use fleet_framework::NonNegative;
use fleet_framework::prelude::*;
use rand::seq::SliceRandom;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Scene configuration of [`BudgetRandomPriority`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BudgetRandomConfig {
    /// The human actions (robot-timesteps with a human) to spend over the run, e.g. the
    /// `human_actions` of the run to match.
    pub budget: NonNegative,
    /// Standard deviation of the busy humans per step, as a fraction of M.
    #[serde(default = "default_std")]
    pub std: NonNegative,
    /// Rank constraint violators before the random robots.
    #[serde(default)]
    pub violators_first: bool,
    /// T, the run's length the budget is spread over (taken from the fleet when not given).
    #[serde(default)]
    pub steps: Option<u64>,
}

fn default_std() -> NonNegative {
    NonNegative::try_from(0.1).expect("non-negative")
}

impl BudgetRandomConfig {
    /// A budget of `budget` human actions, other fields default.
    pub fn new(budget: f64) -> Result<Self, String> {
        Ok(Self {
            budget: NonNegative::try_from(budget)?,
            std: default_std(),
            violators_first: false,
            steps: None,
        })
    }
}

/// Each step, the number of busy humans is drawn from N(budget / T, (std · M)²), rounded and
/// clamped to [0, M]. Robots that have a human count towards it; the rest goes to robots without
/// one, (optionally) violators first, then in a random order. Robots with a human are not ranked:
/// those within their minimum teleop or reset time keep their human by the allocator's rules, the
/// others are released, so human time follows the draw (ranking them would keep teleoperated
/// robots forever, by the no-switch rule, and leave violators idle).
#[derive(Clone, Debug)]
pub struct BudgetRandomPriority {
    config: BudgetRandomConfig,
    steps: u64,
    order: Vec<usize>,
}

impl BudgetRandomPriority {
    /// The priority function for a run of `steps` steps (unless the config names its own).
    pub fn new(config: BudgetRandomConfig, steps: u64) -> Self {
        let steps = config.steps.unwrap_or(steps).max(1);
        Self { config, steps, order: Vec::new() }
    }

    /// The mean number of busy humans per step, budget / T, capped at M.
    pub fn mean_busy(&self, humans: usize) -> f64 {
        (self.config.budget.get() / self.steps as f64).min(humans as f64)
    }

    /// A draw of how many humans are busy this step.
    pub fn draw_busy(&self, humans: usize, rng: &mut FleetRng) -> usize {
        let mean = self.mean_busy(humans);
        let std = self.config.std.get() * humans as f64;
        let x = match Normal::new(mean, std) {
            Ok(normal) if std > 0.0 => normal.sample(rng),
            _ => mean,
        };
        x.round().clamp(0.0, humans as f64) as usize
    }
}

impl PriorityFunction for BudgetRandomPriority {
    fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>) {
        let busy = self.draw_busy(context.humans, rng);
        let n = context.metrics.len();
        self.order.clear();
        self.order.extend((0..n).filter(|&i| context.human_of[i].is_none()));
        self.order.shuffle(rng);
        if self.config.violators_first {
            // Stable: violators keep their random order among themselves.
            self.order.sort_by_key(|&i| !context.metrics[i].constraint);
        }
        let helped = context.human_of.iter().filter(|h| h.is_some()).count();
        ranking.clear();
        ranking.extend(self.order.iter().take(busy.saturating_sub(helped)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    #[test]
    fn the_budget_is_met_in_expectation_and_clamped_to_m() {
        let p = BudgetRandomPriority::new(BudgetRandomConfig::new(30_000.0).expect("valid"), 10_000);
        let mut r = rng::stream(1, "t");
        let draws: Vec<usize> = (0..20_000).map(|_| p.draw_busy(10, &mut r)).collect();
        let mean = draws.iter().sum::<usize>() as f64 / draws.len() as f64;
        assert!((mean - 3.0).abs() < 0.05, "mean busy humans {mean}");
        assert!(draws.iter().all(|d| *d <= 10));
        let greedy = BudgetRandomPriority::new(BudgetRandomConfig::new(1e9).expect("valid"), 10);
        assert_eq!(greedy.mean_busy(10), 10.0, "budget / T above M is capped at M");
    }

    #[test]
    fn robots_with_a_human_count_towards_the_draw_and_violators_come_first() {
        let mut config = BudgetRandomConfig::new(50.0).expect("valid");
        config.std = NonNegative::try_from(0.0).expect("zero");
        config.violators_first = true;
        let mut p = BudgetRandomPriority::new(config, 10); // 5 busy humans per step
        let metrics: Vec<RobotMetrics> =
            (0..12).map(|i| RobotMetrics { constraint: i == 7 || i == 9, ..Default::default() }).collect();
        let mut human_of = vec![None; 12];
        human_of[4] = Some(0);
        let context = PriorityContext { t: 0, metrics: &metrics, human_of: &human_of, humans: 6 };
        let mut ranking = Vec::new();
        p.rank(&context, &mut rng::stream(2, "t"), &mut ranking);
        assert_eq!(ranking.len(), 4, "5 busy humans, one already helping robot 4");
        assert!(!ranking.contains(&4), "robots with a human are not ranked");
        let mut violators = ranking[..2].to_vec();
        violators.sort();
        assert_eq!(violators, vec![7, 9]);
    }
}
