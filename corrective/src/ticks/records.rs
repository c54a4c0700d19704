//! What each round leaves: its record, and how close the robots came to needing more operators
//! than there are.

use super::*;

/// The closest hand-over between low-confidence stretches of different robots, in ticks
/// (negative: they overlapped); `None` with fewer than two robots' stretches.
pub fn closest_handover(stretches: &[(usize, usize, usize)]) -> Option<i64> {
    let mut best: Option<i64> = None;
    for (i, a) in stretches.iter().enumerate() {
        for b in &stretches[i + 1..] {
            if a.0 != b.0 {
                let gap = (b.1 as i64 - a.2 as i64).max(a.1 as i64 - b.2 as i64);
                best = Some(best.map_or(gap, |x: i64| x.min(gap)));
            }
        }
    }
    best
}

/// How close more than `operators` robots came to being low confidence at once: minus the
/// ticks at which they were; otherwise the smallest radius r such that, around some tick t,
/// more than `operators` robots are low somewhere in [t − r, t + r]. `None` when fewer than
/// `operators + 1` robots were ever low.
pub fn closest_call(stretches: &[(usize, usize, usize)], operators: usize, ticks: usize) -> Option<i64> {
    let robots = stretches.iter().map(|s| s.0 + 1).max().unwrap_or(0);
    let low_robots = (0..robots).filter(|&r| stretches.iter().any(|s| s.0 == r)).count();
    if low_robots <= operators {
        return None;
    }
    let mut overlapping = 0i64;
    let mut best = i64::MAX;
    let mut distances = vec![0i64; robots];
    for t in 0..ticks as i64 {
        for (r, d) in distances.iter_mut().enumerate() {
            *d = stretches
                .iter()
                .filter(|s| s.0 == r)
                .map(|&(_, a, b)| {
                    if t < a as i64 {
                        a as i64 - t
                    } else if t >= b as i64 {
                        t - b as i64 + 1
                    } else {
                        0
                    }
                })
                .min()
                .unwrap_or(i64::MAX);
        }
        distances.sort_unstable();
        let radius = distances[operators];
        if radius == 0 {
            overlapping += 1;
        }
        best = best.min(radius);
    }
    Some(if overlapping > 0 { -overlapping } else { best })
}

/// One round of executions (one per robot; a pair for two robots): the schedule used and what
/// happened.
#[derive(Clone, Debug, PartialEq)]
pub struct PairRecord {
    /// T_total of the schedule, in samples.
    pub total_time: f64,
    /// The fastest serial schedule's T_total under the same confidence, in samples.
    pub serial_time: f64,
    /// Share of reference samples with high confidence when the schedule was made.
    pub high_confidence_fraction: f64,
    /// Steps at which a low-confidence robot had no operator (for two robots and one operator:
    /// both were low).
    pub overlaps: usize,
    /// Steps at which an operator corrected a robot.
    pub corrections: usize,
    /// Steps the pair took.
    pub executed_steps: usize,
    /// Where the schedule came from.
    pub source: ScheduleSource,
    /// The schedule, kept for the first and last pair of a trial only.
    pub schedule: Option<(Schedule, Vec<bool>)>,
    /// Reference samples, summed over the robots, that were high confidence where the
    /// workpiece needed a correction: the robot ran unsupervised where it should not have.
    pub wrongly_high: usize,
    /// Operator-steps with no low-confidence robot to attend.
    pub operator_idle: usize,
    /// Times an operator went to a different robot.
    pub switches: usize,
    /// Mean steps from the round's start until a robot finished.
    pub task_time: f64,
    /// Whether the adversary corrected this round.
    pub adversary: bool,
    /// The paint removed, averaged over the round's workpieces ([`crate::paint`]); `None` where
    /// the round was not simulated tick by tick.
    pub paint_removed: Option<f64>,
    /// The tool's force error (N), averaged over the round's workpieces
    /// ([`crate::paint::Sanded::force_error`]); `None` where the round was not simulated tick by
    /// tick.
    pub force_error: Option<f64>,
    /// The fewest steps between one robot leaving low confidence and another entering it
    /// (negative: an overlap); `None` without two robots' low stretches.
    pub closest_handover: Option<i64>,
    /// How close more robots than operators came to being low at once ([`closest_call`]).
    pub closest_call: Option<i64>,
}

/// One record per round.
#[derive(Resource, Clone, Debug, Default)]
pub struct PairLog(pub Vec<PairRecord>);

#[cfg(test)]
mod tests {
    use super::{closest_call, closest_handover};

    #[test]
    fn the_closest_hand_over_is_negative_for_an_overlap() {
        assert_eq!(closest_handover(&[(0, 0, 10), (1, 14, 20)]), Some(4));
        assert_eq!(closest_handover(&[(0, 0, 10), (1, 8, 20)]), Some(-2));
        assert_eq!(closest_handover(&[(0, 0, 10), (0, 11, 20)]), None, "the same robot twice");
        // One operator: a gap of 4 ticks (10 to 14) is a radius of 3 around its middle.
        assert_eq!(closest_call(&[(0, 0, 10), (1, 14, 20)], 1, 20), Some(3));
        assert_eq!(closest_call(&[(0, 0, 10), (1, 8, 20)], 1, 20), Some(-2));
        // Two operators: two robots low together is no call; a third nearby is.
        let three = [(0, 0, 10), (1, 5, 15), (2, 20, 30)];
        assert_eq!(closest_call(&three, 2, 30), Some(6));
        assert_eq!(closest_call(&three[..2], 2, 30), None);
        assert_eq!(closest_call(&[(0, 0, 10), (1, 5, 15), (2, 9, 12)], 2, 30), Some(-1));
    }
}
