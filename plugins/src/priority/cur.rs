//! The C.U.R. family (Hoque et al. §4.2): constraint violators, then uncertain robots, then
//! risky ones — and every ablation of that order.

use fleet_framework::ConfigError;
use fleet_framework::prelude::*;
use fleet_framework::{NonNegative, Probability, Reasons};
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// Scene configuration of [`CurPriority`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurConfig {
    /// Which components rank robots, compared left to right: any ordered subset of `C`
    /// (constraint), `U` (uncertainty) and `R` (risk), e.g. `"CUR"`, `"UC"`, `"R"`.
    #[serde(default = "default_order")]
    pub order: String,
    /// û: uncertainty below this counts 0.
    #[serde(default = "default_uncertainty")]
    pub uncertainty_threshold: NonNegative,
    /// r̂: risk below this counts 0.
    #[serde(default = "default_risk")]
    pub risk_threshold: Probability,
    /// t_W: for the first `warmup` steps constraint violators get zero priority in every
    /// component, as in the paper (they idle while the humans teleoperate the others; one that a
    /// human was teleoperating keeps that human for its reset, by the allocation rules).
    #[serde(default)]
    pub warmup: u64,
    /// At most this fraction of M violators count at once; the rest, drawn at random, count 0.
    #[serde(default)]
    pub violator_cap: Option<Probability>,
    /// Latency-aware: a robot a human is already on, with positive priority, ranks right after
    /// the counted violators, ahead of robots without a human, so that the human stays rather
    /// than pays a switching latency elsewhere ([`fleet_framework::latency`]). Off by default.
    #[serde(default, skip_serializing_if = "is_false")]
    pub keep_helped: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn default_order() -> String {
    "CUR".into()
}
fn default_uncertainty() -> NonNegative {
    NonNegative::try_from(0.05).expect("non-negative")
}
fn default_risk() -> Probability {
    Probability::try_from(0.5).expect("a probability")
}

impl Default for CurConfig {
    fn default() -> Self {
        Self {
            order: default_order(),
            uncertainty_threshold: default_uncertainty(),
            risk_threshold: default_risk(),
            warmup: 0,
            violator_cap: None,
            keep_helped: false,
        }
    }
}

/// One component of a C.U.R. order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Component {
    /// Constraint violation.
    C,
    /// Uncertainty.
    U,
    /// Risk.
    R,
}

/// Parses an order string: a non-empty sequence of distinct `C`, `U`, `R`. Errors are the
/// config's field `order`.
pub fn parse_order(order: &str) -> Result<Vec<Component>, ConfigError> {
    let error = |message: String| ConfigError::new("order", message);
    let mut out = Vec::new();
    for ch in order.chars() {
        let c = match ch {
            'C' => Component::C,
            'U' => Component::U,
            'R' => Component::R,
            other => {
                return Err(error(format!("`{other}` is not a component: use C, U and R, e.g. \"CUR\"")));
            }
        };
        if out.contains(&c) {
            return Err(error(format!("`{ch}` appears twice in \"{order}\"")));
        }
        out.push(c);
    }
    if out.is_empty() {
        return Err(error("the order is empty: use e.g. \"CUR\"".into()));
    }
    Ok(out)
}

/// The C.U.R. priority function with any order of its components.
#[derive(Clone, Debug)]
pub struct CurPriority {
    order: Vec<Component>,
    config: CurConfig,
    builder: RankBuilder,
    violators: Vec<usize>,
    counted: Vec<bool>,
    rest: Vec<usize>,
}

impl CurPriority {
    /// The priority function for `config`; rejects an invalid order.
    pub fn new(config: CurConfig) -> Result<Self, ConfigError> {
        Ok(Self {
            order: parse_order(&config.order)?,
            config,
            builder: RankBuilder::default(),
            violators: Vec::new(),
            counted: Vec::new(),
            rest: Vec::new(),
        })
    }
}

impl PriorityFunction for CurPriority {
    fn rank(&mut self, context: &PriorityContext<'_>, rng: &mut FleetRng, ranking: &mut Vec<usize>) {
        let n = context.metrics.len();
        // Which violators count for C: none during warmup; at most the cap, chosen at random.
        self.counted.clear();
        self.counted.resize(n, false);
        if context.t >= self.config.warmup {
            self.violators.clear();
            self.violators.extend((0..n).filter(|&i| context.metrics[i].constraint));
            if let Some(cap) = self.config.violator_cap {
                let limit = (cap.get() * context.humans as f64).floor() as usize;
                if self.violators.len() > limit {
                    self.violators.shuffle(rng);
                    self.violators.truncate(limit);
                }
            }
            for &i in &self.violators {
                self.counted[i] = true;
            }
        }
        let (u_hat, r_hat) = (self.config.uncertainty_threshold.get(), self.config.risk_threshold.get());
        let warming_up = context.t < self.config.warmup;
        self.builder.clear();
        for (i, m) in context.metrics.iter().enumerate() {
            if warming_up && m.constraint {
                // Zero priority: not ranked at all.
                continue;
            }
            let mut key = [0.0; 3];
            for (slot, component) in key.iter_mut().zip(&self.order) {
                *slot = match component {
                    Component::C => f64::from(u8::from(self.counted[i])),
                    Component::U => {
                        let u = f64::from(m.uncertainty);
                        if u >= u_hat && u > 0.0 { u } else { 0.0 }
                    }
                    Component::R => {
                        let r = f64::from(m.risk);
                        if r >= r_hat && r > 0.0 { r } else { 0.0 }
                    }
                };
            }
            self.builder.push(i, key, rng);
        }
        self.builder.finish(ranking);
        if self.config.keep_helped {
            // Counted violators (when C leads the order), then robots with a human, then the
            // others, each in rank order.
            let helped = |i: usize| context.human_of.get(i).is_some_and(Option::is_some);
            let c_first = self.order.first() == Some(&Component::C);
            let counted = &self.counted;
            let leading = |i: usize| c_first && counted[i];
            self.rest.clear();
            self.rest.extend(ranking.iter().copied().filter(|&i| !leading(i) && !helped(i)));
            let mut k = 0;
            for j in 0..ranking.len() {
                let i = ranking[j];
                if leading(i) || helped(i) {
                    ranking[k] = i;
                    k += 1;
                }
            }
            // Stable: the violators keep their order in front, the helped robots theirs after.
            ranking[..k].sort_by_key(|&i| !leading(i));
            ranking.truncate(k);
            ranking.extend_from_slice(&self.rest);
        }
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // its scratch is cleared on every call
    }

    fn reasons(&self, context: &PriorityContext<'_>, i: usize) -> Reasons {
        let (u_hat, r_hat) = (self.config.uncertainty_threshold.get(), self.config.risk_threshold.get());
        let m = &context.metrics[i];
        let mut reasons = Reasons::default();
        for component in &self.order {
            match component {
                Component::C => reasons.constraint = self.counted.get(i).copied().unwrap_or(false),
                Component::U => {
                    reasons.uncertainty = f64::from(m.uncertainty) >= u_hat && m.uncertainty > 0.0
                }
                Component::R => reasons.risk = f64::from(m.risk) >= r_hat && m.risk > 0.0,
            }
        }
        reasons
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    fn m(constraint: bool, uncertainty: f32, risk: f32) -> RobotMetrics {
        RobotMetrics { constraint, uncertainty, risk, goal_risk: 0.0 }
    }

    fn rank(config: CurConfig, metrics: &[RobotMetrics], t: u64, humans: usize) -> Vec<usize> {
        let human_of = vec![None; metrics.len()];
        let held = vec![false; metrics.len()];
        let context =
            PriorityContext { t, metrics, human_of: &human_of, held: &held, humans, reachable: &[] };
        let mut out = Vec::new();
        CurPriority::new(config).expect("valid").rank(&context, &mut rng::stream(1, "t"), &mut out);
        out
    }

    fn cfg(order: &str) -> CurConfig {
        CurConfig { order: order.into(), ..CurConfig::default() }
    }

    #[test]
    fn keeping_helped_robots_ranks_them_after_violators_and_before_the_rest() {
        // Robot 0 violates; 1 and 3 are uncertain, 3 the most; 2 is risky only; 3 has no human,
        // 1 and 2 have one; robot 4 has a human and priority 0.
        let metrics = [
            m(true, 0.0, 0.0),
            m(false, 0.2, 0.0),
            m(false, 0.0, 0.9),
            m(false, 0.4, 0.0),
            m(false, 0.0, 0.0),
        ];
        let human_of = [None, Some(0), Some(1), None, Some(2)];
        let held = [false; 5];
        let rank = |keep_helped| {
            let context = PriorityContext {
                t: 0,
                metrics: &metrics,
                human_of: &human_of,
                held: &held,
                humans: 2,
                reachable: &[],
            };
            let mut out = Vec::new();
            CurPriority::new(CurConfig { keep_helped, ..cfg("CUR") }).expect("valid").rank(
                &context,
                &mut rng::stream(1, "t"),
                &mut out,
            );
            out
        };
        assert_eq!(rank(false), [0, 3, 1, 2]);
        assert_eq!(rank(true), [0, 1, 2, 3]);
    }

    #[test]
    fn reasons_name_the_components_that_rank_a_robot() {
        let metrics = [m(true, 0.0, 0.9), m(false, 0.3, 0.1), m(false, 0.3, 0.9)];
        let (human_of, held) = (vec![None; 3], vec![false; 3]);
        let letters = |config: CurConfig, t: u64| {
            let context = PriorityContext {
                t,
                metrics: &metrics,
                human_of: &human_of,
                held: &held,
                humans: 2,
                reachable: &[],
            };
            let mut p = CurPriority::new(config).expect("valid");
            let mut ranking = Vec::new();
            p.rank(&context, &mut rng::stream(1, "t"), &mut ranking);
            ranking.iter().map(|&i| (i, p.reasons(&context, i).letters())).collect::<Vec<_>>()
        };
        let config = CurConfig {
            uncertainty_threshold: NonNegative::try_from(0.2).expect("valid"),
            risk_threshold: Probability::try_from(0.5).expect("valid"),
            warmup: 10,
            ..cfg("CUR")
        };
        assert_eq!(letters(config.clone(), 20), [(0, "CR".into()), (2, "UR".into()), (1, "U".into())]);
        // During warmup the violator is not ranked; a component outside the order is no reason.
        assert_eq!(letters(config.clone(), 5), [(2, "UR".into()), (1, "U".into())]);
        let mut only_u = letters(CurConfig { order: "U".into(), ..config }, 20);
        only_u.sort();
        assert_eq!(only_u, [(1, "U".into()), (2, "U".into())]);
    }

    #[test]
    fn orders_compare_lexicographically() {
        let metrics = [
            m(false, 0.2, 0.9),
            m(true, 0.0, 0.0),
            m(false, 0.3, 0.1),
            m(false, 0.01, 0.7),
            m(false, 0.0, 0.2),
        ];
        assert_eq!(rank(cfg("CUR"), &metrics, 0, 2), vec![1, 2, 0, 3]);
        assert_eq!(rank(cfg("RCU"), &metrics, 0, 2), vec![0, 3, 1, 2]);
        assert_eq!(rank(cfg("UC"), &metrics, 0, 2), vec![2, 0, 1]);
        assert_eq!(rank(cfg("C"), &metrics, 0, 2), vec![1]);
        assert_eq!(rank(cfg("R"), &metrics, 0, 2), vec![0, 3]);
    }

    #[test]
    fn thresholds_zero_small_values_and_all_zero_robots_are_left_out() {
        let metrics = [m(false, 0.04, 0.49), m(false, 0.05, 0.5)];
        assert_eq!(rank(cfg("UR"), &metrics, 0, 1), vec![1]);
        let strict = CurConfig { uncertainty_threshold: NonNegative::try_from(0.5).expect("v"), ..cfg("U") };
        assert!(rank(strict, &metrics, 0, 1).is_empty());
    }

    #[test]
    fn violators_get_zero_priority_in_every_component_during_warmup() {
        // Robot 0 violates and is also uncertain and risky: during warmup none of it counts.
        let metrics = [m(true, 0.3, 0.9), m(false, 0.1, 0.0), m(true, 0.0, 0.0)];
        let warm = CurConfig { warmup: 10, ..cfg("CUR") };
        assert_eq!(rank(warm.clone(), &metrics, 9, 1), vec![1]);
        assert_eq!(rank(warm, &metrics, 10, 1), vec![0, 2, 1]);
    }

    #[test]
    fn the_violator_cap_counts_a_random_few() {
        let metrics: Vec<RobotMetrics> = (0..20).map(|_| m(true, 0.0, 0.0)).collect();
        let capped = CurConfig { violator_cap: Some(Probability::try_from(0.5).expect("p")), ..cfg("C") };
        let ranked = rank(capped, &metrics, 0, 4);
        assert_eq!(ranked.len(), 2, "half of M = 4");
        assert_ne!(ranked, vec![0, 1], "the cap must not favour low indices");
    }

    #[test]
    fn bad_orders_are_rejected() {
        for bad in ["", "CC", "CX", "cur"] {
            assert!(parse_order(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_order("RCU").expect("valid"), vec![Component::R, Component::C, Component::U]);
    }
}
