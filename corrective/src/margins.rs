//! Real-time adaptation to corrections (eq. 17–18, Algorithm 1) and the margin check between
//! low-confidence regions (Algorithm 2, SUFFICIENT_MARGINS).
//!
//! Times here are schedule times: robot i at time t_i is where its scheduled execution puts it at
//! global time t_i. An increment of Δt_s follows the schedule; ψ̇^F Δt_s is the fastest and
//! ψ̇^S Δt_s the slowest the demonstrations allow (eq. 17).

pub use super::plan::Rates;
use super::plan::{RobotPlan, regions_of};

/// δt^resp of a robot responding to the other's deviation `delta` = t_i − t_other (eq. 18): as slow
/// as possible when ahead, the move that cancels the deviation when it can, else as fast as possible.
pub fn response(delta: f64, rates: Rates, dt: f64) -> f64 {
    if -delta < rates.slower * dt {
        rates.slower * dt
    } else if -delta < rates.faster * dt {
        -delta
    } else {
        rates.faster * dt
    }
}

/// HIGH-CONF (Algorithm 1): increments (δt_a, δt_b) of the robot ahead, `a` at `t_a`, and the
/// robot behind, `b` at `t_b`, when both are high confidence.
pub fn high_confidence(t_a: f64, t_b: f64, a: Rates, b: Rates, dt: f64) -> (f64, f64) {
    let delta = t_a - t_b;
    if b.faster * dt >= a.faster * dt + delta {
        // The robot behind can catch up with the one ahead at its fastest.
        (a.faster * dt, a.faster * dt + delta)
    } else {
        let db = b.faster * dt;
        (response(delta - db, a, dt), db)
    }
}

/// The increments of two paired robots at schedule times `t` (eq. 18 for the high one while the
/// other is low, Algorithm 1 while both are high, the fastest for a robot running alone); `step`
/// holds the low robots' increments on entry and every running robot's on return.
pub fn paired_steps(
    t: [f64; 2],
    running: [bool; 2],
    low: [bool; 2],
    rates: [Rates; 2],
    step: &mut [f64],
    dt: f64,
) {
    if running[0] && running[1] {
        match (low[0], low[1]) {
            (true, false) | (false, true) => {
                let (l, h) = if low[0] { (0, 1) } else { (1, 0) };
                step[h] = response(t[h] - (t[l] + step[l]), rates[h], dt);
            }
            (false, false) => {
                let (a, b) = if t[0] >= t[1] { (0, 1) } else { (1, 0) };
                let (da, db) = high_confidence(t[a], t[b], rates[a], rates[b], dt);
                step[a] = da;
                step[b] = db;
            }
            (true, true) => {}
        }
    } else {
        for i in (0..2).filter(|&i| running[i] && !low[i]) {
            step[i] = rates[i].faster * dt;
        }
    }
}

/// SUFFICIENT_MARGINS (Algorithm 2) for two robots, in steps of `dt`: no two robots are low
/// confidence at once, and for each pair of adjacent low-confidence regions of different robots
/// the worst case of corrections does not start the later region before the earlier one ends.
///
/// The regions are those of [`regions_of`], in continuous global time: a region starts where
/// its first low-confidence sample begins and ends where its last one ends. (Read off the grid
/// t_n alone, a low sample shorter than Δt_s between two grid steps would go unseen, and the
/// bounds of the others would be off by up to a step.) Two regions are adjacent when no other
/// region starts between them, so a hand-over without a gap is checked too.
pub fn sufficient_margins(plans: &[RobotPlan<'_>], dt: f64) -> bool {
    let regions = regions_of(plans);
    regions.windows(2).all(|pair| {
        let (previous, current) = (pair[0], pair[1]);
        previous.robot == current.robot
            || (current.start >= previous.end
                && check_margin(plans, previous.robot, previous.end, current.robot, current.start, dt))
    })
}

/// CHECK_MARGIN (Algorithm 2): from the time τ both robots run, play the worst case — the low
/// robot of the current region fast, the low robot of the previous region slow, the other one
/// responding (eq. 18) and both adapting with HIGH-CONF when high — and report whether robot
/// `ip` gets past `t_prev` (the end of its region) before robot `ic` reaches `t_cur`.
pub fn check_margin(plans: &[RobotPlan<'_>], ip: usize, t_prev: f64, ic: usize, t_cur: f64, dt: f64) -> bool {
    if ip == ic {
        return true;
    }
    let tau = plans[ip].offset.max(plans[ic].offset);
    // A region that ends before both robots run cannot overlap: the later robot's start shifts
    // with the earlier one's deviation.
    if t_prev < tau {
        return true;
    }
    let (mut tp, mut tc) = (tau, tau);
    loop {
        let (cp, cc) = (plans[ip].conf(tp), plans[ic].conf(tc));
        if !cc || !cp {
            if !cc {
                tc += plans[ic].rates(tc).faster * dt;
                tp += response(tp - tc, plans[ip].rates(tp), dt);
            } else {
                tp += plans[ip].rates(tp).slower * dt;
                tc += response(tc - tp, plans[ic].rates(tc), dt);
            }
        } else {
            let (dc, dp) = if tc - tp > 0.0 {
                high_confidence(tc, tp, plans[ic].rates(tc), plans[ip].rates(tp), dt)
            } else {
                let (dp, dc) = high_confidence(tp, tc, plans[ip].rates(tp), plans[ic].rates(tc), dt);
                (dc, dp)
            };
            tp += dp;
            tc += dc;
        }
        if tc >= t_cur {
            return false;
        }
        if tp >= t_prev {
            return true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{Execution, RobotPlan};

    #[test]
    fn the_response_of_eq_18() {
        let r = Rates { slower: 0.5, faster: 1.5 };
        assert_eq!(response(1.0, r, 1.0), 0.5, "ahead: as slow as possible");
        assert_eq!(response(-0.2, r, 1.0), 0.5, "slightly behind: still the slowest");
        assert_eq!(response(-0.8, r, 1.0), 0.8, "behind within reach: cancel the deviation");
        assert_eq!(response(-2.0, r, 1.0), 1.5, "far behind: as fast as possible");
        assert_eq!(response(-2.0, r, 0.5), 0.75, "scaled by Δt_s");
    }

    #[test]
    fn high_confidence_robots_catch_up_without_overtaking() {
        let a = Rates { slower: 0.5, faster: 1.5 };
        // The robot behind cannot catch up: it goes at its fastest, the one ahead waits for it.
        let (da, db) = high_confidence(5.0, 4.0, a, Rates { slower: 0.5, faster: 2.0 }, 1.0);
        assert_eq!((da, db), (1.0, 2.0));
        assert_eq!(5.0 + da, 4.0 + db);
        // It can: both end at the fastest move of the one ahead.
        let (da, db) = high_confidence(5.0, 4.0, a, Rates { slower: 0.5, faster: 3.0 }, 1.0);
        assert_eq!((da, db), (1.5, 2.5));
        // Far behind: the one ahead slows down as much as it can.
        let (da, db) = high_confidence(10.0, 4.0, a, Rates { slower: 0.5, faster: 2.0 }, 1.0);
        assert_eq!((da, db), (0.5, 2.0));
    }

    /// 40 reference samples: high, low on [5, 15), high; corrections may move the low part by
    /// a factor in [0.5, 1.5] of the mean gradient 1, the high parts have no flexibility.
    struct Task {
        conf: Vec<bool>,
        min: Vec<f64>,
        max: Vec<f64>,
        execution: Execution,
    }

    fn task() -> Task {
        let conf: Vec<bool> = (0..40).map(|k| !(5..15).contains(&k)).collect();
        let min = conf.iter().map(|&c| if c { 1.0 } else { 0.5 }).collect();
        let max = conf.iter().map(|&c| if c { 1.0 } else { 1.5 }).collect();
        Task { conf, min, max, execution: Execution::new(vec![1.0; 40]) }
    }

    fn plans(task: &Task, tau: f64) -> Vec<RobotPlan<'_>> {
        [0.0, tau]
            .iter()
            .map(|&offset| RobotPlan {
                execution: &task.execution,
                offset,
                conf: &task.conf,
                gradient_min: &task.min,
                gradient_max: &task.max,
            })
            .collect()
    }

    #[test]
    fn sufficient_margins_rejects_a_worst_case_overlap_and_accepts_enough_margin() {
        let task = task();
        // τ = 10: nominally robot 0 is low on [5, 15) and robot 1 on [15, 25), no overlap; but if
        // robot 0 is slowed to 2/3 of its pace, robot 1 (at its only pace) starts its region
        // at 15 while robot 0 has not yet left its own.
        let close = plans(&task, 10.0);
        assert!((0..=50).all(|n| close.iter().filter(|p| !p.conf(n as f64)).count() <= 1));
        assert!(!check_margin(&close, 0, 15.0, 1, 15.0, 1.0));
        assert!(!sufficient_margins(&close, 1.0));
        // τ = 13: three worst-case steps take robot 0 to 15, the end of its region, while robot 1
        // reaches 16 < 18, the start of its own.
        let wide = plans(&task, 13.0);
        assert!(check_margin(&wide, 0, 15.0, 1, 18.0, 1.0));
        assert!(sufficient_margins(&wide, 1.0));
        // τ = 12: robot 1 reaches 17 on the fifth step, when robot 0 is only at 15⅓.
        assert!(!sufficient_margins(&plans(&task, 12.0), 1.0));
        // The same robot twice, or a region over before both run, needs no margin.
        assert!(check_margin(&close, 1, 15.0, 1, 15.0, 1.0));
        assert!(check_margin(&plans(&task, 20.0), 0, 15.0, 1, 25.0, 1.0));
    }

    #[test]
    fn regions_are_read_in_continuous_time() {
        let task = task();
        let touching = plans(&task, 10.0);
        let regions = regions_of(&touching);
        let bounds: Vec<(usize, f64, f64)> = regions.iter().map(|r| (r.robot, r.start, r.end)).collect();
        assert_eq!(bounds, vec![(0, 5.0, 15.0), (1, 15.0, 25.0)], "a hand-over without a gap");
        assert!(!sufficient_margins(&touching, 1.0));
        // A single low sample 0.6 long that begins at 20.2 falls between the grid steps 20 and 21:
        // sampled on the grid it is never low, but robot 1 is low there.
        let mut gradients = vec![1.0; 40];
        gradients[0] = 1.2;
        let mut conf = vec![true; 40];
        conf[20] = false;
        gradients[20] = 0.6;
        let execution = Execution::new(gradients);
        let short = RobotPlan { execution: &execution, offset: 0.0, conf: &conf, ..touching[0] };
        let long = RobotPlan { offset: 8.0, ..touching[0] };
        assert_eq!(short.low_regions(), vec![(20.2, 20.2 + 0.6)]);
        assert!((0..=48).all(|n| short.conf(n as f64)), "the grid never sees it");
        assert!(!short.conf(20.5));
        assert!(!long.conf(20.5), "robot 1 is low on [13, 23)");
        assert!(!sufficient_margins(&[short, long], 1.0));
    }
}
