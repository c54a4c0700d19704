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

/// The paper's Random baseline. Each step the number of busy humans is drawn from
/// N(μ_t, (std · M)²), rounded and clamped to [0, M], where μ_t spreads what is left of the
/// budget over the steps left, (budget − human actions so far) / (T − t), at most M (and below 0
/// when the run is ahead of its budget): budget / T while the run is on track. The paper asks that Random reach the budget in expectation by T
/// (§6.2); with the fixed mean budget / T of its benchmark code, the holds (a reset or a
/// teleoperation cannot be cut short when the draw is low) make a run overspend (by 6.5% in
/// `tests/protocol.rs`'s setting), and spreading what is left corrects for them. Robots whose human the allocator's
/// rules hold this step (a reset under way, a teleoperation within t_T) count towards it; the
/// rest of the draw goes to the other robots in a uniformly random order — violators among
/// them, not first (the paper's Random is not C-prioritized; `violators_first` is the
/// C-prioritized variant). A robot whose assignment has run its course competes like any other:
/// drawn again, it keeps its human (the no-switch rule); not drawn, its human is free for the
/// robots that are.
#[derive(Clone, Debug)]
pub struct BudgetRandomPriority {
    config: BudgetRandomConfig,
    steps: u64,
    order: Vec<usize>,
    spent: u64,
}

impl BudgetRandomPriority {
    /// The priority function for a run of `steps` steps (unless the config names its own).
    pub fn new(config: BudgetRandomConfig, steps: u64) -> Self {
        let steps = config.steps.unwrap_or(steps).max(1);
        Self { config, steps, order: Vec::new(), spent: 0 }
    }

    /// The mean of the draw for step `t`: what is left of the budget over the steps left, at most
    /// M (budget / T at the start). It goes below 0 once the run has spent more than its share:
    /// a draw rounded and clipped to [0, M] spends more than its mean when the mean is small
    /// against std · M (a mean of 0.1 human with std 0.5 draws a human 18% of the time), and a
    /// negative mean is what brings the run back to its budget.
    pub fn mean_busy(&self, t: u64, humans: usize) -> f64 {
        let left = self.config.budget.get() - self.spent as f64;
        (left / self.steps.saturating_sub(t).max(1) as f64).min(humans as f64)
    }

    /// A draw of how many humans are busy at step `t`.
    pub fn draw_busy(&self, t: u64, humans: usize, rng: &mut FleetRng) -> usize {
        let mean = self.mean_busy(t, humans);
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
        // Robots with a human now had it during the previous step: that step's human actions.
        self.spent += context.human_of.iter().filter(|h| h.is_some()).count() as u64;
        let busy = self.draw_busy(context.t, context.humans, rng);
        let n = context.metrics.len();
        self.order.clear();
        self.order.extend((0..n).filter(|&i| !context.held[i]));
        self.order.shuffle(rng);
        if self.config.violators_first {
            // Stable: violators keep their random order among themselves.
            self.order.sort_by_key(|&i| !context.metrics[i].constraint);
        }
        let held = n - self.order.len();
        ranking.clear();
        ranking.extend(self.order.iter().take(busy.saturating_sub(held)));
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
        let draws: Vec<usize> = (0..20_000).map(|_| p.draw_busy(0, 10, &mut r)).collect();
        let mean = draws.iter().sum::<usize>() as f64 / draws.len() as f64;
        assert!((mean - 3.0).abs() < 0.05, "mean busy humans {mean}");
        assert!(draws.iter().all(|d| *d <= 10));
        let greedy = BudgetRandomPriority::new(BudgetRandomConfig::new(1e9).expect("valid"), 10);
        assert_eq!(greedy.mean_busy(0, 10), 10.0, "budget / T above M is capped at M");
    }

    #[test]
    fn what_is_left_of_the_budget_is_spread_over_the_steps_left() {
        let mut p = BudgetRandomPriority::new(BudgetRandomConfig::new(50.0).expect("valid"), 10);
        assert_eq!(p.mean_busy(0, 10), 5.0);
        // Step 5 sees 8 robots with a human: 8 human actions spent, 42 left over 5 steps.
        let metrics = vec![RobotMetrics::default(); 12];
        let human_of: Vec<Option<usize>> = (0..12).map(|i| (i < 8).then_some(i)).collect();
        let held = vec![true; 12];
        let context =
            PriorityContext { t: 5, metrics: &metrics, human_of: &human_of, held: &held, humans: 10 };
        p.rank(&context, &mut rng::stream(1, "t"), &mut Vec::new());
        assert!((p.mean_busy(5, 10) - 42.0 / 5.0).abs() < 1e-12, "{}", p.mean_busy(5, 10));
        assert_eq!(p.mean_busy(9, 4), 4.0, "capped at M");
    }

    fn context<'a>(
        metrics: &'a [RobotMetrics],
        human_of: &'a [Option<usize>],
        held: &'a [bool],
        humans: usize,
    ) -> PriorityContext<'a> {
        PriorityContext { t: 0, metrics, human_of, held, humans }
    }

    #[test]
    fn held_robots_count_towards_the_draw_and_released_ones_compete_again() {
        let mut config = BudgetRandomConfig::new(50.0).expect("valid");
        config.std = NonNegative::try_from(0.0).expect("zero");
        let metrics = vec![RobotMetrics::default(); 12];
        // Robot 4's human is held by the rules; robot 5's assignment has run its course.
        let mut human_of = vec![None; 12];
        human_of[4] = Some(0);
        human_of[5] = Some(1);
        let mut held = vec![false; 12];
        held[4] = true;
        let mut ranking = Vec::new();
        let mut r = rng::stream(2, "t");
        let mut five_drawn = 0;
        for _ in 0..200 {
            let mut p = BudgetRandomPriority::new(config.clone(), 10); // 5 busy humans per step
            p.rank(&context(&metrics, &human_of, &held, 6), &mut r, &mut ranking);
            assert_eq!(ranking.len(), 4, "5 busy humans, one held on robot 4");
            assert!(!ranking.contains(&4), "a held robot is not ranked");
            five_drawn += usize::from(ranking.contains(&5));
        }
        // Robot 5 is one of 11 unheld robots, 4 of which are drawn: about 73 of 200 times.
        assert!((40..110).contains(&five_drawn), "robot 5 drawn {five_drawn} of 200 times");
    }

    #[test]
    fn violators_are_not_first_unless_asked() {
        let mut config = BudgetRandomConfig::new(20.0).expect("valid");
        config.std = NonNegative::try_from(0.0).expect("zero");
        let metrics: Vec<RobotMetrics> =
            (0..12).map(|i| RobotMetrics { constraint: i == 7 || i == 9, ..Default::default() }).collect();
        let human_of = vec![None; 12];
        let held = vec![false; 12];
        let mut ranking = Vec::new();
        let mut r = rng::stream(3, "t");
        // Two busy humans among twelve robots: the two violators are both drawn 1 time in 66.
        let mut p = BudgetRandomPriority::new(config.clone(), 10);
        let both = (0..660)
            .filter(|_| {
                p.rank(&context(&metrics, &human_of, &held, 4), &mut r, &mut ranking);
                let mut drawn = ranking.clone();
                drawn.sort();
                drawn == vec![7, 9]
            })
            .count();
        assert!(both < 40, "violators drawn together {both} of 660 times");
        config.violators_first = true;
        let mut p = BudgetRandomPriority::new(config, 10);
        p.rank(&context(&metrics, &human_of, &held, 4), &mut r, &mut ranking);
        ranking.sort();
        assert_eq!(ranking, vec![7, 9], "the C-prioritized variant serves violators first");
    }
}
