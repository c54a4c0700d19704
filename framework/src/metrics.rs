//! The cumulative metrics of a run and the record of each step (metrics row and trace row).

use std::fmt::Write as _;

use bevy_ecs::prelude::*;

use crate::fleet::{FleetClock, Ranking, RobotStates, StepOutcome, StepOutcomes};
use crate::humans::{Duty, Reachability, ResetTimes, SwitchLatency};

/// Cumulative metrics from t = 0, as defined in docs/DESIGN.md, "Metrics".
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct FleetMetrics {
    /// Task successes.
    pub successes: u64,
    /// Completed hard resets.
    pub hard_resets: u64,
    /// Entries into a constraint state.
    pub violations: u64,
    /// Robot-timesteps in a constraint state, waiting for a human or being reset (the paper's
    /// idle time, §6.1, as its code logs it).
    pub idle_time: u64,
    /// Robot-timesteps with a human (teleop or reset).
    pub human_actions: u64,
    /// Changes of a robot's human (gaining, losing or changing one), summed over robots.
    pub switches: u64,
    /// Reward collected by the fleet.
    pub reward: f64,
    /// The part of `idle_time` with no human on the robot: constraint states waiting for help.
    pub waiting_time: u64,
}

impl FleetMetrics {
    /// The columns of `metrics.csv`, its header; new columns go last.
    pub const CSV_COLUMNS: [&'static str; 10] = [
        "t",
        "successes",
        "hard_resets",
        "violations",
        "idle_time",
        "human_actions",
        "switches",
        "reward",
        "rohe",
        "waiting_time",
    ];

    /// Return on human effort: successes per hundred human timesteps; `None` before any help.
    pub fn rohe(&self) -> Option<f64> {
        (self.human_actions > 0).then(|| self.successes as f64 / (self.human_actions as f64 / 100.0))
    }

    /// The `metrics.csv` row for timestep `t`, a field per [`FleetMetrics::CSV_COLUMNS`]:
    /// numbers in Rust's shortest round-trip form, ROHE empty before any help.
    pub fn csv_record(&self, t: u64) -> [String; 10] {
        [
            t.to_string(),
            self.successes.to_string(),
            self.hard_resets.to_string(),
            self.violations.to_string(),
            self.idle_time.to_string(),
            self.human_actions.to_string(),
            self.switches.to_string(),
            self.reward.to_string(),
            self.rohe().map_or_else(String::new, |r| r.to_string()),
            self.waiting_time.to_string(),
        ]
    }
}

/// Whether the Record set builds a trace row each step (off by default: it costs O(N) a step).
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraceEnabled(pub bool);

/// A part's request that whoever drives the app stop after the step under way, with the reason:
/// an environment or agent whose own code failed (a Python callback that raised), which cannot
/// return an error from the call it failed in. `fleet run` checks it after every step and stops
/// before writing that step, keeping the run's last saved state.
#[derive(Resource, Clone, Debug, Default)]
pub struct StopRequest(pub Option<String>);

/// A requirement of a part that the run did not meet, though it ran to its end (robots out of
/// reach for more robot-steps than the scene allows): whoever drives the app writes the run's
/// outputs as usual, then ends with an error that gives this reason. `None`: every requirement
/// met so far. The part keeps it current step by step.
#[derive(Resource, Clone, Debug, Default)]
pub struct UnmetRequirement(pub Option<String>);

/// The folder a run writes its outputs into (`DIR`, whatever its work folder is called while it
/// runs), for parts that keep a file beside them: a fleet's generated robot keys go to
/// `DIR.keys`. Set by the run's driver before the parts are installed; absent where nothing is
/// written (a check, an evaluation).
#[derive(Resource, Clone, Debug, PartialEq, Eq)]
pub struct RunFolder {
    /// The run's folder.
    pub dir: std::path::PathBuf,
    /// Whether the run continues an interrupted one (its files beside it are kept).
    pub resumed: bool,
}

/// A part that could not be set up while the app was built (a fleet that cannot listen at its
/// endpoint): the field at fault and why. The app's builder returns it as its error, before
/// anything slower (pretraining) is done.
#[derive(Resource, Clone, Debug)]
pub struct SetupFailure(pub crate::ConfigError);

/// What one step leaves behind for whoever drives the app: the metrics after it and, with
/// tracing on, its `trace.jsonl` line.
#[derive(Resource, Clone, Debug, Default)]
pub struct StepRecord {
    /// The step just finished.
    pub t: u64,
    /// Cumulative metrics after it.
    pub metrics: FleetMetrics,
    /// Its trace line (JSON, without newline), when tracing.
    pub trace: Option<String>,
}

/// Record: stores the step's metrics and trace line in [`StepRecord`] and advances the clock.
#[expect(
    clippy::too_many_arguments,
    reason = "a bevy system takes one parameter per resource or query it touches"
)]
pub fn record_step(
    mut clock: ResMut<FleetClock>,
    metrics: Res<FleetMetrics>,
    trace: Res<TraceEnabled>,
    ranking: Res<Ranking>,
    outcomes: Res<StepOutcomes>,
    robots: Res<RobotStates>,
    mut record: ResMut<StepRecord>,
    reachability: Res<Reachability>,
    reset_times: Res<ResetTimes>,
    latency: Res<SwitchLatency>,
    duty: Res<Duty>,
) {
    record.t = clock.t;
    record.metrics.clone_from(&metrics);
    let extra = TraceExtras {
        reachable: reachability.modelled.then_some(&reachability.reachable[..]),
        reset_length: reset_times.modelled.then_some(&reset_times.length[..]),
        latency: latency.modelled.then_some(&latency.latency[..]),
        off_duty: duty.modelled.then_some(&duty.off_duty[..]),
    };
    record.trace = trace.0.then(|| trace_line(clock.t, &ranking.0, &robots, &outcomes.0, extra));
    clock.t += 1;
}

/// The trace fields of the optional human models, written last and only when a model is on
/// ([`humans`](crate::humans)).
#[derive(Clone, Copy, Default)]
struct TraceExtras<'a> {
    /// The outage model: who is reachable.
    reachable: Option<&'a [bool]>,
    /// Drawn reset lengths: each resetting robot's (0 for the others).
    reset_length: Option<&'a [u32]>,
    /// The latency model: each robot's current assignment's latency (0 without a human).
    latency: Option<&'a [u32]>,
    /// Shifts or breaks: who is off duty, per human.
    off_duty: Option<&'a [bool]>,
}

/// One step's trace line.
fn trace_line(
    t: u64,
    rank: &[usize],
    robots: &RobotStates,
    outcomes: &[StepOutcome],
    extra: TraceExtras<'_>,
) -> String {
    let mut out = String::with_capacity(64 + 24 * robots.len());
    let _ = write!(out, "{{\"t\":{t},\"rank\":[");
    join(&mut out, rank.iter(), |o, r| {
        let _ = write!(o, "{r}");
    });
    out.push_str("],\"human_of\":[");
    join(&mut out, robots.human.iter(), |o, h| {
        let _ = write!(o, "{}", h.map_or(-1, |h| h as i64));
    });
    out.push_str("],\"mode\":[");
    join(&mut out, robots.mode.iter(), |o, m| {
        o.push('"');
        o.push_str(m.as_str());
        o.push('"');
    });
    out.push_str("],\"constraint\":[");
    join(&mut out, robots.constraint.iter(), |o, c| o.push_str(if *c { "true" } else { "false" }));
    out.push_str("],\"success\":[");
    join(&mut out, outcomes.iter(), |o, c| o.push_str(if c.success { "true" } else { "false" }));
    if let Some(reachable) = extra.reachable {
        out.push_str("],\"reachable\":[");
        join(&mut out, reachable.iter(), |o, c| o.push_str(if *c { "true" } else { "false" }));
    }
    if let Some(length) = extra.reset_length {
        out.push_str("],\"reset_length\":[");
        join(&mut out, length.iter().zip(&robots.mode), |o, (l, m)| {
            let _ = write!(o, "{}", if *m == crate::fleet::Mode::Reset { *l } else { 0 });
        });
    }
    if let Some(latency) = extra.latency {
        out.push_str("],\"latency\":[");
        join(&mut out, latency.iter(), |o, l| {
            let _ = write!(o, "{l}");
        });
    }
    if let Some(off_duty) = extra.off_duty {
        out.push_str("],\"available\":[");
        join(&mut out, off_duty.iter(), |o, off| o.push_str(if *off { "false" } else { "true" }));
    }
    out.push_str("]}");
    out
}

fn join<T>(out: &mut String, items: impl Iterator<Item = T>, mut each: impl FnMut(&mut String, T)) {
    for (k, item) in items.enumerate() {
        if k > 0 {
            out.push(',');
        }
        each(out, item);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fleet::Mode;

    #[test]
    fn rohe_is_successes_per_hundred_human_steps() {
        let mut m = FleetMetrics { successes: 3, human_actions: 0, ..Default::default() };
        assert_eq!(m.rohe(), None);
        m.human_actions = 50;
        assert_eq!(m.rohe(), Some(6.0));
    }

    #[test]
    fn csv_rows_leave_rohe_empty_before_any_help() {
        let m = FleetMetrics { successes: 2, reward: 2.0, ..Default::default() };
        assert_eq!(m.csv_record(7).join(","), "7,2,0,0,0,0,0,2,,0");
        let m = FleetMetrics {
            successes: 1,
            human_actions: 200,
            reward: 1.5,
            idle_time: 7,
            waiting_time: 3,
            ..Default::default()
        };
        assert_eq!(m.csv_record(8).join(","), "8,1,0,0,7,200,0,1.5,0.5,3");
        assert_eq!(FleetMetrics::CSV_COLUMNS[8..], ["rohe", "waiting_time"], "new columns go last");
    }

    #[test]
    fn trace_lines_are_json() {
        let robots = RobotStates {
            human: vec![None, Some(0)],
            mode: vec![Mode::Idle, Mode::Teleop],
            constraint: vec![true, false],
            ..RobotStates::new(2)
        };
        let outcomes = [StepOutcome::default(), StepOutcome { success: true, ..StepOutcome::default() }];
        let line = trace_line(4, &[1, 0], &robots, &outcomes, TraceExtras::default());
        assert_eq!(
            line,
            r#"{"t":4,"rank":[1,0],"human_of":[-1,0],"mode":["idle","teleop"],"constraint":[true,false],"success":[false,true]}"#
        );
        serde_json::from_str::<serde_json::Value>(&line).expect("valid JSON");
        // With the outage model, who is reachable comes last.
        let extra = TraceExtras { reachable: Some(&[true, false]), ..TraceExtras::default() };
        let line = trace_line(4, &[1, 0], &robots, &outcomes, extra);
        assert!(line.ends_with(r#""success":[false,true],"reachable":[true,false]}"#), "{line}");
        serde_json::from_str::<serde_json::Value>(&line).expect("valid JSON");
    }
}
