//! Fleet-ThriftyDAgger (Hoque et al. §4.2): uncertainty and goal risk, each normalized by
//! running estimates of its mean and standard deviation, combined linearly; then violators.

use fleet_framework::prelude::*;
use fleet_framework::{NonNegative, Probability};
use serde::{Deserialize, Serialize};

/// Scene configuration of [`ThriftyPriority`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThriftyConfig {
    /// α: weight of the goal risk; 1 − α weighs the uncertainty.
    #[serde(default = "half")]
    pub alpha: Probability,
    /// Robots whose combined value exceeds this come first (in standard deviations).
    #[serde(default)]
    pub threshold: f64,
    /// ε in the normalization (x − μ) / (σ + ε).
    #[serde(default = "epsilon")]
    pub epsilon: NonNegative,
}

fn half() -> Probability {
    Probability::try_from(0.5).expect("a probability")
}
fn epsilon() -> NonNegative {
    NonNegative::try_from(1e-6).expect("non-negative")
}

impl Default for ThriftyConfig {
    fn default() -> Self {
        Self { alpha: half(), threshold: 0.0, epsilon: epsilon() }
    }
}

/// Welford's running mean and variance.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunningStats {
    count: u64,
    mean: f64,
    m2: f64,
}

impl RunningStats {
    /// Adds one value.
    pub fn push(&mut self, x: f64) {
        self.count += 1;
        let delta = x - self.mean;
        self.mean += delta / self.count as f64;
        self.m2 += delta * (x - self.mean);
    }

    /// Mean of the values so far.
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Population standard deviation of the values so far.
    pub fn std(&self) -> f64 {
        if self.count == 0 { 0.0 } else { (self.m2 / self.count as f64).sqrt() }
    }
}

/// The Fleet-ThriftyDAgger priority function. Needs an agent with a goal critic.
#[derive(Clone, Debug)]
pub struct ThriftyPriority {
    config: ThriftyConfig,
    uncertainty: RunningStats,
    goal_risk: RunningStats,
    builder: RankBuilder,
}

impl ThriftyPriority {
    /// The priority function for `config`.
    pub fn new(config: ThriftyConfig) -> Self {
        Self {
            config,
            uncertainty: RunningStats::default(),
            goal_risk: RunningStats::default(),
            builder: RankBuilder::default(),
        }
    }

    /// The combined value of one robot under the statistics seen so far.
    pub fn combined(&self, uncertainty: f64, goal_risk: f64) -> f64 {
        let eps = self.config.epsilon.get();
        let alpha = self.config.alpha.get();
        let r = (goal_risk - self.goal_risk.mean()) / (self.goal_risk.std() + eps);
        let u = (uncertainty - self.uncertainty.mean()) / (self.uncertainty.std() + eps);
        alpha * r + (1.0 - alpha) * u
    }
}

impl PriorityFunction for ThriftyPriority {
    fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>) {
        for m in context.metrics {
            self.uncertainty.push(f64::from(m.uncertainty));
            self.goal_risk.push(f64::from(m.goal_risk));
        }
        self.builder.clear();
        for (i, m) in context.metrics.iter().enumerate() {
            let combined = self.combined(f64::from(m.uncertainty), f64::from(m.goal_risk));
            // Shifted so that every value above the threshold is positive, order kept.
            let first =
                if combined > self.config.threshold { 1.0 + combined - self.config.threshold } else { 0.0 };
            self.builder.push(i, [first, f64::from(u8::from(m.constraint)), 0.0], rng);
        }
        self.builder.finish(ranking);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        let stats = |s: &RunningStats| (s.count, s.mean, s.m2);
        Ok(fleet_framework::snapshot::encode(&(stats(&self.uncertainty), stats(&self.goal_risk))))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        type Stats = (u64, f64, f64);
        let (u, g): (Stats, Stats) = fleet_framework::snapshot::decode(state)?;
        let stats = |(count, mean, m2): Stats| RunningStats { count, mean, m2 };
        (self.uncertainty, self.goal_risk) = (stats(u), stats(g));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    #[test]
    fn running_statistics_match_their_definitions() {
        let mut s = RunningStats::default();
        for x in [1.0, 2.0, 3.0, 4.0] {
            s.push(x);
        }
        assert!((s.mean() - 2.5).abs() < 1e-12 && (s.std() - 1.25f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn normalized_combination_ranks_above_threshold_then_violators() {
        let metrics = [
            RobotMetrics { constraint: false, uncertainty: 0.9, goal_risk: 0.9, risk: 0.0 },
            RobotMetrics { constraint: true, uncertainty: 0.1, goal_risk: 0.1, risk: 0.0 },
            RobotMetrics { constraint: false, uncertainty: 0.5, goal_risk: 0.5, risk: 0.0 },
            RobotMetrics { constraint: false, uncertainty: 0.1, goal_risk: 0.1, risk: 0.0 },
        ];
        let human_of = [None; 4];
        let context = PriorityContext {
            t: 0,
            metrics: &metrics,
            human_of: &human_of,
            held: &[false; 4],
            humans: 2,
            reachable: &[],
        };
        let mut p = ThriftyPriority::new(ThriftyConfig::default());
        let mut ranking = Vec::new();
        p.rank(&context, &mut rng::stream(1, "t"), &mut ranking);
        // Mean 0.4, std √0.11 ≈ 0.33: robot 0 is +1.5σ, robot 2 +0.3σ, the others below 0.
        assert_eq!(ranking, vec![0, 2, 1]);
        let expected = (0.9 - 0.4) / (0.11f64.sqrt() + 1e-6);
        assert!((p.combined(0.9, 0.9) - expected).abs() < 1e-6);
    }
}
