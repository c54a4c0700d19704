//! What an operator's station shows, read from a corrective app's world: every robot's
//! workpiece and tool, who is low confidence now and who comes next, and the round's timeline.
//! Plain data (serializable), for a page or any other display.

use bevy_ecs::prelude::*;
use serde::Serialize;

use crate::demonstrations::{FORCE, POSITION, Phase, TOOL};
use crate::paint::Sanded;
use crate::schedule::Segment;
use crate::ticks::{
    ActiveSchedule, Attending, ConfidenceState, CorrectiveModel, CurrentWorkpiece, ExecutionRecord, Operator,
    Progress, Round, SandingTask, ScheduledRobot,
};

/// One robot as the operator sees it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotView {
    /// Its index.
    pub robot: usize,
    /// Low confidence now: it needs the operator.
    pub low: bool,
    /// The operator is at it.
    pub attended: bool,
    /// Started and not finished.
    pub running: bool,
    /// It has finished its execution.
    pub finished: bool,
    /// Where it is along its execution, in [0, 1].
    pub progress: f64,
    /// Its place on the round's timeline (schedule time, s).
    pub time: f64,
    /// The stroke the tool is on (`None` travelling between strokes).
    pub pass: Option<usize>,
    /// The tool's position along the stroke (m).
    pub position: f64,
    /// The tool's force (N).
    pub force: f64,
    /// Whether the tool is on.
    pub tool_on: bool,
    /// Whether the tool is over paint that is left on a stroke the program does not know:
    /// where a correction is needed.
    pub over_paint: bool,
    /// `painted[pass][section]`.
    pub painted: Vec<Vec<bool>>,
    /// The paint left per section, in [0, 1] (0 where bare).
    pub left: Vec<Vec<f64>>,
    /// Seconds until it is next low confidence (`None`: low now, or not again this round).
    pub next_low_in: Option<f64>,
}

/// The station's view at one tick.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OperatorView {
    /// Rounds finished.
    pub round: usize,
    /// The tick of the round.
    pub tick: usize,
    /// Seconds into the round.
    pub seconds: f64,
    /// Strokes per workpiece, the first `variable_passes` of them partly painted.
    pub passes: usize,
    /// Partly painted strokes.
    pub variable_passes: usize,
    /// Stroke length (m).
    pub pass_length: f64,
    /// The robot low confidence now, if any (the first, if several are).
    pub low: Option<usize>,
    /// The robot that is low next and in how many seconds, if one is this round.
    pub next: Option<(usize, f64)>,
    /// The robots.
    pub robots: Vec<RobotView>,
}

/// A round's plan: each robot's timeline, in seconds, and the round's length.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RoundPlan {
    /// Rounds finished before it.
    pub round: usize,
    /// T_total (s).
    pub total_time: f64,
    /// Per robot, its stretches (start, end in s; low or high confidence).
    pub timelines: Vec<Vec<Segment>>,
}

/// The plan of the round in force, if one is.
pub fn round_plan(world: &World) -> Option<RoundPlan> {
    let schedule = world.resource::<ActiveSchedule>().schedule.as_ref()?;
    let model = &world.resource::<CorrectiveModel>().0;
    let conf = &world.resource::<ConfidenceState>().conf;
    let dt = world.resource::<SandingTask>().task.sample_period();
    let seconds = |s: Segment| Segment { start: s.start * dt, end: s.end * dt, low: s.low };
    Some(RoundPlan {
        round: world.resource::<Round>().number,
        total_time: schedule.total_time() * dt,
        timelines: (0..schedule.offsets.len())
            .map(|i| schedule.timeline(model, conf, i).into_iter().map(seconds).collect())
            .collect(),
    })
}

/// The view after the tick just run (positions as the robots are now).
pub fn operator_view(world: &mut World) -> Option<OperatorView> {
    let mut query = world.query::<(
        &ScheduledRobot,
        &Progress,
        &ExecutionRecord,
        Option<&CurrentWorkpiece>,
        Option<&Sanded>,
    )>();
    let mut operators = world.query::<(&Operator, &Attending)>();
    let world = &*world;
    let schedule = world.resource::<ActiveSchedule>().schedule.as_ref()?;
    let model = &world.resource::<CorrectiveModel>().0;
    let conf = &world.resource::<ConfidenceState>().conf;
    let task = &world.resource::<SandingTask>().task;
    let round = world.resource::<Round>();
    let dt = task.sample_period();
    let plans = schedule.plans(model, conf);
    let attended: Vec<usize> = operators.iter(world).filter_map(|(_, a)| a.robot).collect();
    let mut robots: Vec<RobotView> = query
        .iter(world)
        .map(|(robot, p, record, workpiece, sanded)| {
            let i = robot.index;
            let k = plans[i].sample(p.time).unwrap_or(if p.finished { model.len() - 1 } else { 0 });
            // A robot that waits for its start, or has finished, holds its tool off the workpiece.
            let running = p.started && !p.finished;
            let state = if running { record.executed.get(k).copied().unwrap_or([0.0; 3]) } else { [0.0; 3] };
            let pass = match model.phases[k] {
                Phase::Pass(pass) => Some(pass),
                Phase::Transit => None,
            };
            let painted = workpiece.map(|w| w.0.painted.clone()).unwrap_or_default();
            let left: Vec<Vec<f64>> = painted
                .iter()
                .enumerate()
                .map(|(pass, cells)| {
                    cells
                        .iter()
                        .enumerate()
                        .map(|(s, &paint)| match (paint, sanded) {
                            (false, _) => 0.0,
                            (true, Some(sanded)) => 1.0 - sanded.removed(task, pass, s),
                            (true, None) => 1.0,
                        })
                        .collect()
                })
                .collect();
            let tool_on = state[TOOL] > 0.5;
            let section = |x: f64| {
                ((x / task.pass_length * task.sections as f64).floor().max(0.0) as usize)
                    .min(task.sections.saturating_sub(1))
            };
            let over_paint = match (pass, p.running && tool_on) {
                (Some(pass), true) if pass < task.variable_passes => {
                    left.get(pass).and_then(|c| c.get(section(state[POSITION]))).is_some_and(|&l| l > 0.0)
                }
                _ => false,
            };
            let next_low_in = if p.low || p.finished {
                None
            } else {
                plans[i]
                    .low_regions()
                    .into_iter()
                    .map(|(start, _)| start)
                    .find(|&s| s >= p.time)
                    .map(|s| (s - p.time) * dt)
            };
            RobotView {
                robot: i,
                low: p.low,
                attended: attended.contains(&i),
                running,
                finished: p.finished,
                progress: (plans[i].reference_time(p.time) / model.len() as f64).clamp(0.0, 1.0),
                time: p.time * dt,
                pass,
                position: state[POSITION],
                force: state[FORCE],
                tool_on,
                over_paint,
                painted,
                left,
                next_low_in,
            }
        })
        .collect();
    robots.sort_by_key(|r| r.robot);
    let low = robots.iter().find(|r| r.low).map(|r| r.robot);
    let next =
        robots.iter().filter_map(|r| r.next_low_in.map(|s| (r.robot, s))).min_by(|a, b| a.1.total_cmp(&b.1));
    Some(OperatorView {
        round: round.number,
        tick: round.tick,
        seconds: round.tick as f64 * dt,
        passes: task.passes,
        variable_passes: task.variable_passes,
        pass_length: task.pass_length,
        low,
        next,
        robots,
    })
}
