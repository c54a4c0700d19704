//! Any number of robots and operators: a real-time strategy whose worst cases compose, the
//! feasibility check that follows from it, and the roster of operators it builds.
//!
//! ## Why the paper's check does not extend
//! With eq. 18 and Algorithm 1 a high-confidence robot follows the robot that is being
//! corrected. With two robots that is one relation, and CHECK_MARGIN plays its worst case
//! exactly. With three robots a high robot's deviation depends on *which* robot was low before
//! (it followed robot a through a's region, then robot b through b's), so the deviation two
//! robots carry into the next region is not zero, as a pairwise check from their common start
//! assumes, and it is not the deviation of either pairwise worst case: the worst cases of
//! the pairs do not compose.
//!
//! ## The clock strategy
//! [`Coordination::Clock`] removes the coupling. The schedule is read against a common clock
//! (one tick of Δt_s per control step); every high-confidence robot tracks the clock — it moves
//! the increment that brings it back to where its execution puts it at the next tick, within
//! [ψ̇^S Δt_s, ψ̇^F Δt_s] (eq. 17–18 with the clock in place of the other robot); a robot being
//! corrected moves anywhere in that range. A robot's deviation from the clock then depends on
//! its own corrections alone, so the set of positions the robots can be in at a tick is the
//! product of each robot's own interval, and a per-robot bound is exact for the fleet.
//!
//! [`windows`] propagates that interval tick by tick (the ends of the interval within each
//! reference sample it covers, where the step is monotone in the position) and reports the
//! ticks at which the robot *may* be in a low-confidence region — the robot sweeps continuously
//! from its position at one tick to the next, so a region shorter than Δt_s between two ticks
//! counts. [`roster`] assigns operators to those windows, greedily by start; an operator who
//! moves to another robot needs `switch_time` ticks before their window begins. A schedule is
//! feasible when every window gets an operator: the roster is the proof, and at run time each
//! operator follows it, so every robot that turns low finds its operator there.
//!
//! Robots start at their offset on the clock (offsets are whole ticks), which a robot that is
//! still correcting does not delay; the windows account for it.

use serde::{Deserialize, Serialize};

use super::CorrectiveError;
use super::plan::{Execution, RobotPlan};

/// How the robots of a schedule adapt to corrections in real time, and which check goes with it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Coordination {
    /// [`Paired`](Self::Paired) for two robots, one operator and no switching time; otherwise
    /// [`Clock`](Self::Clock).
    #[default]
    Auto,
    /// The paper's: eq. 18 and Algorithm 1 in real time, Algorithm 2 as the check; two robots
    /// and one operator only.
    Paired,
    /// High-confidence robots track a common clock; any number of robots and operators.
    Clock,
}

/// The robots, the operators and how they coordinate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Team {
    /// Robots executing the task, one workpiece each per round.
    pub robots: usize,
    /// Operators correcting them.
    pub operators: usize,
    /// Steps (Δt_s) an operator needs to move from one robot to another.
    pub switch_time: usize,
    /// The real-time strategy and its check.
    pub coordination: Coordination,
}

impl Default for Team {
    fn default() -> Self {
        Self { robots: 2, operators: 1, switch_time: 0, coordination: Coordination::Auto }
    }
}

impl Team {
    /// Checks the values; the error names the field.
    pub fn check(&self) -> Result<(), CorrectiveError> {
        if self.robots == 0 {
            return Err(CorrectiveError::invalid("robots", "must be at least 1"));
        }
        if self.operators == 0 || self.operators > self.robots {
            return Err(CorrectiveError::invalid(
                "operators",
                &format!("must be between 1 and the number of robots ({})", self.robots),
            ));
        }
        if self.coordination == Coordination::Paired && !self.pairable() {
            return Err(CorrectiveError::invalid(
                "coordination",
                "Paired is the paper's strategy for 2 robots, 1 operator and switch_time 0; use Clock",
            ));
        }
        Ok(())
    }

    fn pairable(&self) -> bool {
        self.robots == 2 && self.operators == 1 && self.switch_time == 0
    }

    /// The strategy in force: `Auto` resolved.
    pub fn strategy(&self) -> Coordination {
        match self.coordination {
            Coordination::Auto if self.pairable() => Coordination::Paired,
            Coordination::Auto => Coordination::Clock,
            other => other,
        }
    }
}

/// The increment of a high-confidence robot at schedule time `t` that tracks the clock, which
/// reaches `target` after this step: eq. 18 with the clock as the other robot.
pub fn track(t: f64, target: f64, slower: f64, faster: f64, dt: f64) -> f64 {
    (target - t).clamp(slower * dt, faster * dt)
}

/// A run of ticks `[start, end)` at which a robot may be low confidence, relative to its start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// First tick.
    pub start: usize,
    /// One past the last tick.
    pub end: usize,
}

/// What the clock strategy allows of one execution: its low-confidence windows and the tick by
/// which it has surely finished, both counted from its start.
#[derive(Clone, Debug, PartialEq)]
pub struct Reach {
    /// Ticks at which the robot may be low confidence.
    pub windows: Vec<Window>,
    /// The first tick at which the robot has finished whatever the corrections.
    pub finish: usize,
}

/// The worst-case reach of one execution under the clock strategy (module doc): the interval
/// of local times the robot can be at, tick by tick, from its start until it has surely finished.
pub fn windows(execution: &Execution, conf: &[bool], gradient_min: &[f64], gradient_max: &[f64]) -> Reach {
    let b = &execution.boundaries;
    let g = &execution.gradients;
    let n = g.len();
    let length = execution.length();
    // Local low-confidence intervals [a, b).
    let mut low = Vec::new();
    let mut start = None;
    for k in 0..n {
        match (conf[k], start) {
            (false, None) => start = Some(b[k]),
            (true, Some(s)) => {
                low.push((s, b[k]));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        low.push((s, length));
    }
    let rates = |k: usize| (g[k] / gradient_max[k], g[k] / gradient_min[k]);
    // The step from local time x in sample k, at nominal local time `nominal` (after the step).
    let step_lo = |x: f64, k: usize, nominal: f64| {
        let (s, f) = rates(k);
        if conf[k] { x + track(x, nominal, s, f, 1.0) } else { x + s }
    };
    let step_hi = |x: f64, k: usize, nominal: f64| {
        let (s, f) = rates(k);
        if conf[k] { x + track(x, nominal, s, f, 1.0) } else { x + f }
    };
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    let mut tick = 0usize;
    let mut windows: Vec<Window> = Vec::new();
    let mut next_low = 0usize;
    // Ends of the sample holding `x` (the last sample holds |ψ_E|).
    let sample = |x: f64| execution.sample_at(x);
    // A robot cannot run longer than this: every step moves at least min(ψ̇^S) > 0.
    let slowest = (0..n).map(|k| rates(k).0).fold(f64::INFINITY, f64::min).max(1e-9);
    let limit = (length / slowest).ceil() as usize + 2;
    let fastest = (0..n).map(|k| rates(k).1).fold(0.0, f64::max);
    while lo < length && tick <= limit {
        let nominal = (tick + 1) as f64;
        let (k_lo, k_hi) = (sample(lo), sample(hi.min(length)));
        // Within a sample the step is monotone in the position, so each sample's extremes are at
        // its ends inside [lo, hi]. A step moves forward, so samples starting past the lowest
        // value found cannot lower it; samples ending more than the fastest step below the
        // highest value cannot raise it: only the samples near each end are visited.
        let mut new_lo = f64::INFINITY;
        for (k, &start) in b.iter().enumerate().take(k_hi + 1).skip(k_lo) {
            if start >= new_lo {
                break;
            }
            new_lo = new_lo.min(step_lo(lo.max(start), k, nominal));
        }
        let mut new_hi = f64::NEG_INFINITY;
        for k in (k_lo..=k_hi).rev() {
            let right = hi.min(b[k + 1]);
            if right + fastest <= new_hi {
                break;
            }
            new_hi = new_hi.max(step_hi(right, k, nominal));
        }
        let (new_lo, new_hi) = (new_lo.min(length), new_hi.min(length));
        // May the robot be low anywhere on [lo, new_hi] during this tick?
        while next_low < low.len() && low[next_low].1 <= lo {
            next_low += 1;
        }
        let possibly_low =
            low[next_low..].iter().take_while(|r| r.0 < new_hi.max(lo + 1e-12)).any(|r| r.1 > lo);
        if possibly_low {
            match windows.last_mut() {
                Some(w) if w.end == tick => w.end = tick + 1,
                _ => windows.push(Window { start: tick, end: tick + 1 }),
            }
        }
        lo = new_lo;
        hi = new_hi.max(new_lo);
        tick += 1;
    }
    Reach { windows, finish: tick }
}

/// One operator's shift at one robot, in ticks of the clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shift {
    /// The operator.
    pub operator: usize,
    /// The robot.
    pub robot: usize,
    /// First tick the operator is at the robot.
    pub start: usize,
    /// One past the last tick.
    pub end: usize,
}

/// Which operator is at which robot when: a proof that a schedule is feasible.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Roster {
    /// The shifts, ordered by start.
    pub shifts: Vec<Shift>,
}

impl Roster {
    /// The operator at `robot` at `tick`, if one is.
    pub fn operator_at(&self, robot: usize, tick: usize) -> Option<usize> {
        self.shifts.iter().find(|s| s.robot == robot && s.start <= tick && tick < s.end).map(|s| s.operator)
    }

    /// The robot `operator` is at at `tick`, if any (an operator's shifts never overlap).
    pub fn robot_of(&self, operator: usize, tick: usize) -> Option<usize> {
        self.shifts
            .iter()
            .find(|s| s.operator == operator && s.start <= tick && tick < s.end)
            .map(|s| s.robot)
    }

    /// Times an operator goes from one robot to another.
    pub fn switches(&self) -> usize {
        let operators = self.shifts.iter().map(|s| s.operator + 1).max().unwrap_or(0);
        (0..operators)
            .map(|o| {
                let robots: Vec<usize> =
                    self.shifts.iter().filter(|s| s.operator == o).map(|s| s.robot).collect();
                robots.windows(2).filter(|w| w[0] != w[1]).count()
            })
            .sum()
    }
}

/// Assigns `operators` to the windows of robots started at `offsets` (whole ticks), greedily by
/// start: an operator free at a window's start takes it, preferring the one last at the same
/// robot, then the one free longest; moving to another robot costs `switch_time` ticks before
/// the window. `None` when some window finds no operator.
pub fn roster(reaches: &[&Reach], offsets: &[usize], operators: usize, switch_time: usize) -> Option<Roster> {
    let mut all: Vec<(usize, usize, usize)> = reaches
        .iter()
        .zip(offsets)
        .enumerate()
        .flat_map(|(robot, (r, &offset))| {
            r.windows.iter().map(move |w| (w.start + offset, w.end + offset, robot))
        })
        .collect();
    all.sort_unstable();
    // Per operator: (last robot, the tick it is free from).
    let mut free: Vec<Option<(usize, usize)>> = vec![None; operators];
    let mut shifts = Vec::with_capacity(all.len());
    for (start, end, robot) in all {
        let ready = |o: &Option<(usize, usize)>| match *o {
            None => true,
            Some((last, from)) if last == robot => from <= start,
            Some((_, from)) => from + switch_time <= start,
        };
        let same = free.iter().position(|o| matches!(o, Some((last, _)) if *last == robot) && ready(o));
        let chosen = same.or_else(|| {
            (0..operators)
                .filter(|&o| ready(&free[o]))
                .min_by_key(|&o| free[o].map_or(0, |(_, from)| from + 1))
        })?;
        free[chosen] = Some((robot, end));
        shifts.push(Shift { operator: chosen, robot, start, end });
    }
    Some(Roster { shifts })
}

/// The clock-strategy plans' reaches, for a schedule's executions.
pub fn reaches(plans: &[RobotPlan<'_>]) -> Vec<Reach> {
    plans.iter().map(|p| windows(p.execution, p.conf, p.gradient_min, p.gradient_max)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 40 samples of gradient 1: low on [5, 15); corrections move the low part by a factor in
    /// [0.5, 1.5], the high parts by [0.8, 1.25].
    fn task() -> (Execution, Vec<bool>, Vec<f64>, Vec<f64>) {
        let conf: Vec<bool> = (0..40).map(|k| !(5..15).contains(&k)).collect();
        let min = conf.iter().map(|&c| if c { 0.8 } else { 2.0 / 3.0 }).collect();
        let max = conf.iter().map(|&c| if c { 1.25 } else { 2.0 }).collect();
        (Execution::new(vec![1.0; 40]), conf, min, max)
    }

    #[test]
    fn the_reach_bounds_every_trajectory_of_the_clock_strategy() {
        let (e, conf, min, max) = task();
        let reach = windows(&e, &conf, &min, &max);
        assert_eq!(reach.windows.len(), 1);
        let w = reach.windows[0];
        // Nominally low on ticks 5..15; a fast correction shortens nothing before the region,
        // a slow one (×0.5) stretches it: entry no earlier than tick 5, exit as late as 5 + 20.
        assert_eq!(w.start, 5);
        assert!(w.end >= 25, "{w:?}");
        // Every trajectory of random corrections stays inside the windows.
        let mut rng = fleet_framework::rng::stream(1, "reach");
        for _ in 0..200 {
            let mut x = 0.0;
            let mut tick = 0;
            while x < e.length() {
                let k = e.sample_at(x);
                let (s, f) = (1.0 / max[k], 1.0 / min[k]);
                let low = !conf[k];
                if low {
                    assert!((w.start..w.end).contains(&tick), "low at tick {tick}, outside {w:?}");
                }
                let step = if low {
                    s + rand::Rng::random::<f64>(&mut rng) * (f - s)
                } else {
                    track(x, (tick + 1) as f64, s, f, 1.0)
                };
                x += step;
                tick += 1;
            }
            assert!(tick <= reach.finish, "finished at {tick} after the bound {}", reach.finish);
        }
    }

    #[test]
    fn the_roster_serves_every_window_or_reports_none() {
        let a =
            Reach { windows: vec![Window { start: 0, end: 10 }, Window { start: 30, end: 40 }], finish: 50 };
        let b = Reach { windows: vec![Window { start: 0, end: 10 }], finish: 20 };
        // b started at 10 fits between a's windows; at 5 it overlaps a's first.
        let r = roster(&[&a, &b], &[0, 10], 1, 0).expect("fits");
        assert_eq!(r.shifts.len(), 3);
        assert_eq!(r.switches(), 2, "a, b, a");
        assert_eq!(r.operator_at(1, 12), Some(0));
        assert_eq!(r.operator_at(1, 25), None);
        assert_eq!((r.robot_of(0, 12), r.robot_of(0, 25), r.robot_of(0, 35)), (Some(1), None, Some(0)));
        assert!(roster(&[&a, &b], &[0, 5], 1, 0).is_none());
        assert!(roster(&[&a, &b], &[0, 5], 2, 0).is_some(), "a second operator takes it");
        // Switching takes 3 ticks: b must start 3 ticks after a's window and end 3 before a's next.
        assert!(roster(&[&a, &b], &[0, 10], 1, 3).is_none());
        assert!(roster(&[&a, &b], &[0, 13], 1, 3).is_some());
        assert!(roster(&[&a, &b], &[0, 18], 1, 3).is_none());
        assert!(roster(&[&a, &b], &[0, 10], 2, 3).is_some());
    }
}
