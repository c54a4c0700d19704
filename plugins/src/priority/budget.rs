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
    pub fn new(budget: f64) -> Result<Self, fleet_framework::ConfigError> {
        Ok(Self {
            budget: NonNegative::try_from(budget).map_err(|e| e.within("budget"))?,
            std: default_std(),
            violators_first: false,
            steps: None,
        })
    }
}

/// The paper's Random baseline. Each step the number of busy humans is drawn from
/// N(μ_t, (std · M)²), rounded and clamped to [0, M]. Robots whose human the allocator's rules hold
/// this step (a reset under way, a teleoperation within t_T) count towards the draw; the rest of
/// it goes to the other robots in a uniformly random order — violators among them, not first (the
/// paper's Random is not C-prioritized; `violators_first` is the C-prioritized variant). A robot
/// whose assignment has run its course competes like any other: drawn again, it keeps its human
/// (the no-switch rule); not drawn, its human is free for the robots that are.
///
/// The paper asks that Random spend the budget in expectation by T (§6.2). Its benchmark code
/// draws around the fixed mean budget / T, which overspends: a draw cannot cut a hold short, and
/// a draw rounded and clipped at 0 spends more than its mean when that mean is small against
/// std · M (navigation's matched budget is a mean of 0.11 human against a std of 0.5, and a
/// human drawn there stays t_T steps). So μ_t is chosen each step for what the run should spend
/// now, not taken as that: the pace ([`Self::pace`]) is budget / T, less what the run is ahead of
/// its even share budget · t / T, spread over the next `PACE_WINDOW` steps (over the steps
/// left near the end), and μ_t is the mean whose rounded, clipped draw, counting the held
/// robots, busies that many humans in expectation (`draw_mean`). A run on track draws around
/// budget / T whenever that mean is large against std · M and no holds are left over.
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

    /// The busy humans step `t` should have in expectation: budget / T, less what the run has
    /// spent beyond its even share budget · t / T spread over the next `PACE_WINDOW` steps (over
    /// the steps left, once fewer are left: the last steps spend exactly what is left), at most
    /// M. It is below the number of held robots when the run is ahead of its budget, and then no
    /// robot gets a new human.
    pub fn pace(&self, t: u64, humans: usize) -> f64 {
        let budget = self.config.budget.get();
        let steps = self.steps as f64;
        let ahead = self.spent as f64 - budget * t.min(self.steps) as f64 / steps;
        let window = self.steps.saturating_sub(t).clamp(1, PACE_WINDOW) as f64;
        (budget / steps - ahead / window).min(humans as f64)
    }

    /// A draw of how many humans are busy at step `t`, when `held` robots' humans are held by the
    /// rules: at least `held` of them are busy whatever the draw.
    pub fn draw_busy(&self, t: u64, humans: usize, held: usize, rng: &mut FleetRng) -> usize {
        let std = self.config.std.get() * humans as f64;
        let Some(mean) = draw_mean(self.pace(t, humans), held, humans, std) else { return 0 };
        let x = match Normal::new(mean, std) {
            Ok(normal) if std > 0.0 => normal.sample(rng),
            _ => mean,
        };
        x.round().clamp(0.0, humans as f64) as usize
    }
}

/// How many steps ahead a run that has spent more (or less) than its share of the budget makes it
/// up: short against T, so that the human time is spread evenly over the run rather than spent
/// early, long against t_T, so that the draw stays a draw.
pub const PACE_WINDOW: u64 = 100;

/// The mean μ of a draw N(μ, std²), rounded and clipped to [0, M], for which the busy humans,
/// max(draw, held), are `pace` in expectation; `None` when no draw spends that little (the held
/// robots alone reach it). With `std` 0 the draw is its mean.
pub fn draw_mean(pace: f64, held: usize, humans: usize, std: f64) -> Option<f64> {
    if pace <= held as f64 || humans == 0 {
        return None;
    }
    if std <= 0.0 {
        return Some(pace);
    }
    let m = humans as f64;
    if pace >= m {
        return Some(m);
    }
    // E[max(D, h)] = h + Σ_{k > h} P(D ≥ k), with P(D ≥ k) = P(X ≥ k − ½): increasing in μ.
    let expected = |mu: f64| {
        held as f64 + (held + 1..=humans).map(|k| normal_cdf((mu - (k as f64 - 0.5)) / std)).sum::<f64>()
    };
    let (mut lo, mut hi) = (held as f64 - 10.0 * std, m + 10.0 * std);
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if expected(mid) < pace {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

/// Φ(z), the standard normal distribution function (Abramowitz and Stegun 7.1.26 for erf, absolute
/// error below 1.5e-7).
fn normal_cdf(z: f64) -> f64 {
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-x * x).exp();
    if z >= 0.0 { 0.5 * (1.0 + erf) } else { 0.5 * (1.0 - erf) }
}

impl PriorityFunction for BudgetRandomPriority {
    fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>) {
        // Robots with a human now had it during the previous step: that step's human actions.
        self.spent += context.human_of.iter().filter(|h| h.is_some()).count() as u64;
        let n = context.metrics.len();
        self.order.clear();
        self.order.extend((0..n).filter(|&i| !context.held[i]));
        let held = n - self.order.len();
        let busy = self.draw_busy(context.t, context.humans, held, rng);
        self.order.shuffle(rng);
        if self.config.violators_first {
            // Stable: violators keep their random order among themselves.
            self.order.sort_by_key(|&i| !context.metrics[i].constraint);
        }
        ranking.clear();
        ranking.extend(self.order.iter().take(busy.saturating_sub(held)));
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(fleet_framework::snapshot::encode(&self.spent))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        self.spent = fleet_framework::snapshot::decode(state)?;
        Ok(())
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
        let draws: Vec<usize> = (0..20_000).map(|_| p.draw_busy(0, 10, 0, &mut r)).collect();
        let mean = draws.iter().sum::<usize>() as f64 / draws.len() as f64;
        assert!((mean - 3.0).abs() < 0.05, "mean busy humans {mean}");
        assert!(draws.iter().all(|d| *d <= 10));
        let greedy = BudgetRandomPriority::new(BudgetRandomConfig::new(1e9).expect("valid"), 10);
        assert_eq!(greedy.pace(0, 10), 10.0, "budget / T above M is capped at M");
    }

    #[test]
    fn a_run_ahead_of_its_budget_makes_it_up_over_the_pace_window_and_the_last_steps_spend_what_is_left() {
        let mut p = BudgetRandomPriority::new(BudgetRandomConfig::new(10_000.0).expect("valid"), 1_000);
        assert_eq!(p.pace(0, 20), 10.0);
        // Step 5 sees 80 robots with a human: 80 spent against an even share of 50.
        let metrics = vec![RobotMetrics::default(); 100];
        let human_of: Vec<Option<usize>> = (0..100).map(|i| (i < 80).then_some(i)).collect();
        let held = vec![true; 100];
        let context = PriorityContext {
            t: 5,
            metrics: &metrics,
            human_of: &human_of,
            held: &held,
            humans: 80,
            reachable: &[],
        };
        p.rank(&context, &mut rng::stream(1, "t"), &mut Vec::new());
        let expected = 10.0 - 30.0 / PACE_WINDOW as f64;
        assert!((p.pace(5, 20) - expected).abs() < 1e-12, "{}", p.pace(5, 20));
        // Ten steps before the end, what is left (9,920) goes over those ten steps, capped at M.
        assert!((p.pace(990, 2_000) - 9_920.0 / 10.0).abs() < 1e-9, "{}", p.pace(990, 2_000));
        assert_eq!(p.pace(990, 20), 20.0, "capped at M");
    }

    #[test]
    fn the_draw_busies_the_pace_in_expectation_counting_the_held_robots() {
        let mut r = rng::stream(5, "t");
        for (pace, held, humans, std) in
            [(0.11, 0, 10, 0.5), (0.4, 0, 5, 0.25), (2.3, 1, 10, 1.0), (3.7, 3, 10, 0.5)]
        {
            let mean = draw_mean(pace, held, humans, std).expect("a draw reaches the pace");
            let normal = Normal::new(mean, std).expect("normal");
            let draws = 200_000;
            let busy: usize = (0..draws)
                .map(|_| (normal.sample(&mut r).round().clamp(0.0, humans as f64) as usize).max(held))
                .sum();
            let busy = busy as f64 / draws as f64;
            assert!(
                (busy - pace).abs() < 0.01 * pace.max(1.0),
                "pace {pace}, held {held}: {busy} busy on average"
            );
        }
        assert_eq!(draw_mean(0.9, 1, 10, 0.5), None, "the held robot alone is more than the pace");
        assert_eq!(draw_mean(-0.2, 0, 10, 0.5), None, "a run ahead of its budget draws nobody");
        assert_eq!(draw_mean(12.0, 0, 10, 0.5), Some(10.0), "capped at M");
    }

    /// Navigation's matched budget at the paper's scale (1.1% of M·T; a human drawn stays t_T = 5
    /// steps) with the allocator's rules played out: the run spends its budget, and evenly.
    #[test]
    fn a_budget_far_below_std_times_m_is_spent_evenly_over_the_run() {
        const N: usize = 100;
        const M: usize = 10;
        const T: u64 = 10_000;
        const MIN_TELEOP: u32 = 5;
        let budget = 1_128.0;
        let mut config = BudgetRandomConfig::new(budget).expect("valid");
        config.std = NonNegative::try_from(0.05).expect("valid");
        let mut p = BudgetRandomPriority::new(config, T);
        let metrics = vec![RobotMetrics::default(); N];
        let mut elapsed: Vec<Option<u32>> = vec![None; N];
        let (mut ranking, mut r) = (Vec::new(), rng::stream(6, "t"));
        let mut spent_by_half = [0usize; 2];
        for t in 0..T {
            let human_of: Vec<Option<usize>> = elapsed.iter().map(|e| e.map(|_| 0)).collect();
            let held: Vec<bool> = elapsed.iter().map(|e| e.is_some_and(|e| e < MIN_TELEOP)).collect();
            let context = PriorityContext {
                t,
                metrics: &metrics,
                human_of: &human_of,
                held: &held,
                humans: M,
                reachable: &[],
            };
            p.rank(&context, &mut r, &mut ranking);
            for i in 0..N {
                elapsed[i] = match (held[i] || ranking.contains(&i), elapsed[i]) {
                    (true, Some(e)) => Some(e + 1),
                    (true, None) => Some(1),
                    (false, _) => None,
                };
            }
            spent_by_half[usize::from(t >= T / 2)] += elapsed.iter().filter(|e| e.is_some()).count();
        }
        let spent = (spent_by_half[0] + spent_by_half[1]) as f64;
        assert!((spent - budget).abs() <= 0.05 * budget, "budget {budget}: {spent} human actions");
        let [first, second] = spent_by_half.map(|s| s as f64);
        assert!((first - second).abs() <= 0.15 * spent, "first half {first}, second half {second}");
    }

    fn context<'a>(
        metrics: &'a [RobotMetrics],
        human_of: &'a [Option<usize>],
        held: &'a [bool],
        humans: usize,
    ) -> PriorityContext<'a> {
        PriorityContext { t: 0, metrics, human_of, held, humans, reachable: &[] }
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
