//! The systems of one tick, in the order of [`CorrectiveSystems`]: plan a round, sense, correct
//! (the simulated operator), adapt, advance, observe.

use super::*;
use crate::demonstrations::{FORCE, POSITION, Phase, TOOL};
use crate::paint::{Sanded, round_force_error, round_paint_removed};

/// Starts a round when none is in progress: conf(t), the schedule, a workpiece per robot.
#[allow(clippy::too_many_arguments)]
pub fn plan_round(
    mut round: ResMut<Round>,
    model: Res<CorrectiveModel>,
    mut state: ResMut<ConfidenceState>,
    team: Res<TeamConfig>,
    task: Res<SandingTask>,
    mut sampler: ResMut<Sampler>,
    mut rngs: ResMut<CorrectiveRngs>,
    mut active: ResMut<ActiveSchedule>,
    mut chosen: MessageWriter<ScheduleChosen>,
    mut robots: Query<(Entity, &ScheduledRobot, &mut Progress, &mut ExecutionRecord)>,
    mut operators: Query<&mut Attending>,
    mut commands: Commands,
) {
    if round.running {
        return;
    }
    let conf = state.model.confidence(&state.observations);
    state.conf = conf;
    let problem = Problem { model: &model.0, conf: &state.conf, team: team.0 };
    let out = sampler.0.choose(&problem, active.schedule.as_ref(), &mut rngs.sampling);
    active.feasible = problem.check(&out.schedule);
    chosen.write(ScheduleChosen {
        round: round.number,
        total_time: out.schedule.total_time(),
        source: out.source,
    });
    let n = model.0.len();
    let mut ordered: Vec<_> = robots.iter_mut().collect();
    ordered.sort_by_key(|(_, r, _, _)| r.index);
    for (entity, robot, mut progress, mut record) in ordered {
        let w = Workpiece::random(&task.task, task.correction_rate, &mut rngs.workpieces);
        commands.entity(entity).insert((CurrentWorkpiece(w), Sanded::new(&task.task)));
        *progress = Progress { started: out.schedule.offsets[robot.index] <= 0.0, ..Progress::default() };
        *record = ExecutionRecord { observed: vec![None; n], executed: model.0.mean.clone() };
    }
    for mut a in &mut operators {
        *a = Attending::default();
    }
    let total = out.schedule.total_time();
    active.schedule = Some(out.schedule);
    active.source = Some(out.source);
    let number = round.number;
    *round = Round { number, running: true, limit: 20 * (total.ceil() as usize + 10), ..Round::default() };
}

/// Which robots are low confidence; which operator is at which robot.
pub fn sense(
    mut round: ResMut<Round>,
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    team: Res<TeamConfig>,
    active: Res<ActiveSchedule>,
    mut robots: Query<(&ScheduledRobot, &mut Progress)>,
    mut operators: Query<(&Operator, &mut Attending)>,
) {
    let Some(schedule) = active.schedule.as_ref() else { return };
    let plans = schedule.plans(&model.0, &state.conf);
    let mut low = vec![false; team.0.robots];
    for (robot, mut p) in &mut robots {
        p.running = p.started && !p.finished;
        p.low = p.running && !plans[robot.index].conf(p.time);
        low[robot.index] = p.low;
    }
    let tick = round.tick;
    round.open.resize(team.0.robots, None);
    for (r, &l) in low.iter().enumerate() {
        match (l, round.open[r]) {
            (true, None) => round.open[r] = Some(tick),
            (false, Some(start)) => {
                round.stretches.push((r, start, tick));
                round.open[r] = None;
            }
            _ => {}
        }
    }
    let mut attended = vec![false; team.0.robots];
    let mut ops: Vec<_> = operators.iter_mut().collect();
    ops.sort_by_key(|(o, _)| o.index);
    for (operator, mut a) in ops {
        let at = match (team.0.strategy(), active.feasible.as_ref().and_then(Feasible::roster)) {
            (Coordination::Clock, Some(roster)) => roster.robot_of(operator.index, tick),
            // Paired, or a schedule without a proof: stay with a low robot, else take the
            // first low robot nobody attends.
            _ => match a.robot {
                Some(i) if low[i] => Some(i),
                _ => (0..team.0.robots).find(|&r| low[r] && !attended[r]),
            },
        };
        if let Some(r) = at {
            if a.last.is_some_and(|last| last != r) {
                round.switches += 1;
            }
            a.last = Some(r);
            attended[r] |= low[r];
        }
        a.robot = at;
        if !at.is_some_and(|r| low[r]) {
            round.operator_idle += 1;
        }
    }
    if low.iter().zip(&attended).any(|(&l, &a)| l && !a) {
        round.overlaps += 1;
    }
}

/// The simulated operator of the paper's study: at a low-confidence robot, corrects where the
/// workpiece needs it, missing a needed correction or giving an unneeded one at the error rate.
pub fn simulated_operator(
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    active: Res<ActiveSchedule>,
    mut rngs: ResMut<CorrectiveRngs>,
    operators: Query<(&Operator, &Attending, &OperatorModel)>,
    robots: Query<(&ScheduledRobot, &Progress, &CurrentWorkpiece)>,
    mut corrections: MessageWriter<Correction>,
) {
    let Some(schedule) = active.schedule.as_ref() else { return };
    let plans = schedule.plans(&model.0, &state.conf);
    let mut ops: Vec<_> = operators.iter().collect();
    ops.sort_by_key(|(o, _, _)| o.index);
    for (_, attending, operator) in ops {
        let Some(i) = attending.robot else { continue };
        let Some((_, p, workpiece)) = robots.iter().find(|(r, _, _)| r.index == i) else { continue };
        if !p.low {
            continue;
        }
        let k = plans[i].sample(p.time).unwrap_or(0);
        let needed = workpiece.0.needs_correction(model.0.phases[k], model.0.positions[k]);
        let draw: f64 = rngs.operator.random();
        let corrects = if needed { draw >= operator.error_rate } else { draw < operator.error_rate };
        if corrects {
            let u = if needed {
                0.5 + 0.5 * rngs.operator.random::<f64>()
            } else {
                2.0 * rngs.operator.random::<f64>() - 1.0
            };
            corrections.write(Correction { robot: i, u });
        }
    }
}

/// The operators' inputs from outside ([`ExternalInput`]): an operator at a low-confidence robot
/// whose input is not 0 corrects it with that input.
pub fn external_operator(
    input: Res<ExternalInput>,
    operators: Query<(&Operator, &Attending)>,
    robots: Query<(&ScheduledRobot, &Progress)>,
    mut corrections: MessageWriter<Correction>,
) {
    for (operator, attending) in &operators {
        let u = input.0.get(operator.index).copied().unwrap_or(0.0);
        let Some(i) = attending.robot else { continue };
        let low = robots.iter().any(|(r, p)| r.index == i && p.low);
        if low && u != 0.0 && u.is_finite() {
            corrections.write(Correction { robot: i, u: u.clamp(-1.0, 1.0) });
        }
    }
}

/// Adapt, after [`adapt`], when a [`TickLog`] is kept: the tick's row.
#[allow(clippy::too_many_arguments)]
pub fn log_tick(
    round: Res<Round>,
    model: Res<CorrectiveModel>,
    input: Res<ExternalInput>,
    corrector: Res<CorrectorInUse>,
    mut messages: MessageReader<Correction>,
    operators: Query<(&Operator, &Attending)>,
    robots: Query<(&ScheduledRobot, &Progress, &ExecutionRecord)>,
    state: Res<ConfidenceState>,
    active: Res<ActiveSchedule>,
    mut log: ResMut<TickLog>,
) {
    let Some(schedule) = active.schedule.as_ref() else {
        messages.clear();
        return;
    };
    let plans = schedule.plans(&model.0, &state.conf);
    let mut all: Vec<_> = robots.iter().collect();
    all.sort_by_key(|(r, _, _)| r.index);
    let attended = operators.iter().min_by_key(|(o, _)| o.index).and_then(|(_, a)| a.robot);
    let applied = |robot: usize| all.get(robot).is_some_and(|(_, p, _)| p.low) && attended == Some(robot);
    let corrected = messages.read().filter(|c| applied(c.robot)).last().map(|c| {
        let (_, p, _) = all[c.robot];
        (c.robot, c.u.clamp(-1.0, 1.0), plans[c.robot].sample(p.time).unwrap_or(0))
    });
    let (nominal_force, force) = match corrected {
        Some((robot, _, k)) => (Some(model.0.mean[k][1]), Some(all[robot].2.executed[k][1])),
        None => (None, None),
    };
    log.0.push(TickRow {
        round: round.number,
        tick: round.tick,
        low: all.iter().filter(|(_, p, _)| p.low).map(|(r, _, _)| r.index).collect(),
        attended,
        input: (corrector.0 == Corrector::External).then(|| input.0.first().copied().unwrap_or(0.0)),
        corrected,
        nominal_force,
        force,
        steps: all.iter().map(|(_, p, _)| p.step).collect(),
    });
}

/// Each robot's increment: a corrected robot's from its command (eq. 7), the others' by the
/// strategy (eq. 18 and Algorithm 1 when paired, tracking the clock otherwise); the corrections
/// observed on every low sample the step covers.
#[allow(clippy::too_many_arguments)]
pub fn adapt(
    mut round: ResMut<Round>,
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    team: Res<TeamConfig>,
    active: Res<ActiveSchedule>,
    mut messages: MessageReader<Correction>,
    operators: Query<&Attending>,
    mut robots: Query<(&ScheduledRobot, &mut Progress, &mut ExecutionRecord)>,
) {
    let Some(schedule) = active.schedule.as_ref() else {
        messages.clear();
        return;
    };
    let (m, conf) = (&model.0, &state.conf);
    let plans = schedule.plans(m, conf);
    let robots_n = team.0.robots;
    let attended: Vec<bool> = (0..robots_n).map(|r| operators.iter().any(|a| a.robot == Some(r))).collect();
    let mut input: Vec<Option<f64>> = vec![None; robots_n];
    for c in messages.read() {
        if let Some(slot) = input.get_mut(c.robot) {
            *slot = Some(c.u.clamp(-1.0, 1.0));
        }
    }
    let mut all: Vec<_> = robots.iter_mut().collect();
    all.sort_by_key(|(r, _, _)| r.index);
    let t: Vec<f64> = all.iter().map(|(_, p, _)| p.time).collect();
    let running: Vec<bool> = all.iter().map(|(_, p, _)| p.running).collect();
    let low: Vec<bool> = all.iter().map(|(_, p, _)| p.low).collect();
    let dt = 1.0;
    let mut step = vec![dt; robots_n];
    let mut corrected_any = false;
    for (i, (_, p, record)) in all.iter_mut().enumerate() {
        if !(p.low && attended[i]) {
            continue;
        }
        let k = plans[i].sample(t[i]).unwrap_or(0);
        let corrects = input[i].is_some();
        if let Some(u) = input[i] {
            corrected_any = true;
            let command = m.command(k, u);
            step[i] = dt * schedule.executions[i].gradients[k] / command[3];
            record.executed[k] = [command[0], command[1], command[2]];
        }
        let after = plans[i].reference_time(t[i] + step[i]);
        let last = (after.ceil() as usize).clamp(k + 1, m.len());
        for (z, _) in record.observed[k..last].iter_mut().zip(&conf[k..last]).filter(|(_, c)| !**c) {
            *z.get_or_insert(false) |= corrects;
        }
    }
    if corrected_any {
        round.corrections += 1;
    }
    let rates = |i: usize, ti: f64| if running[i] { plans[i].rates(ti) } else { Rates::IDLE };
    match team.0.strategy() {
        Coordination::Clock => {
            let target = (round.tick + 1) as f64;
            for i in (0..robots_n).filter(|&i| running[i] && !low[i]) {
                let r = rates(i, t[i]);
                step[i] = track(t[i], target, r.slower, r.faster, dt);
            }
        }
        _ => {
            let r = [rates(0, t[0]), rates(1, t[1])];
            paired_steps([t[0], t[1]], [running[0], running[1]], [low[0], low[1]], r, &mut step, dt);
        }
    }
    for (i, (_, p, _)) in all.iter_mut().enumerate() {
        p.step = step[i];
    }
}

/// The robots move; those that have not started wait for their offset (paired: their start
/// shifts with the first robot's deviation; clock: on the clock).
pub fn advance(
    mut round: ResMut<Round>,
    active: Res<ActiveSchedule>,
    team: Res<TeamConfig>,
    mut robots: Query<(&ScheduledRobot, &mut Progress)>,
) {
    let Some(schedule) = active.schedule.as_ref() else { return };
    let tick = round.tick;
    let mut all: Vec<_> = robots.iter_mut().collect();
    all.sort_by_key(|(r, _)| r.index);
    let first_running = all.first().is_some_and(|(_, p)| p.running);
    for (robot, p) in all.iter_mut() {
        let i = robot.index;
        if p.running {
            p.time += p.step;
            if p.time >= schedule.offsets[i] + schedule.executions[i].length() {
                p.finished = true;
                p.finished_at = tick + 1;
            }
        }
    }
    let first_time = all.first().map_or(0.0, |(_, p)| p.time);
    for (robot, p) in all.iter_mut().skip(1) {
        if !p.started {
            p.time = match team.0.strategy() {
                Coordination::Clock => (tick + 1) as f64,
                _ if first_running => first_time,
                _ => p.time + 1.0,
            };
            if p.time >= schedule.offsets[robot.index] {
                p.started = true;
            }
        }
    }
    round.tick += 1;
}

/// At a round's end: the observations join the confidence and the executed behaviours the model
/// (eq. 21, unless learning is off), and the round's record is logged.
#[allow(clippy::too_many_arguments)]
pub fn observe(
    mut round: ResMut<Round>,
    mut state: ResMut<ConfidenceState>,
    mut model: ResMut<CorrectiveModel>,
    team: Res<TeamConfig>,
    active: Res<ActiveSchedule>,
    task: Res<SandingTask>,
    robots: Query<(&ScheduledRobot, &Progress, &ExecutionRecord, &CurrentWorkpiece)>,
    sanded: Query<(&Sanded, &CurrentWorkpiece)>,
    mut log: ResMut<PairLog>,
    mut finished: MessageWriter<RoundFinished>,
) {
    let done = robots.iter().all(|(_, p, _, _)| p.finished);
    if !round.running || !(done || round.tick >= round.limit) {
        return;
    }
    let Some(schedule) = active.schedule.as_ref() else { return };
    let mut all: Vec<_> = robots.iter().collect();
    all.sort_by_key(|(r, _, _, _)| r.index);
    let conf = state.conf.clone();
    let m = &model.0;
    let wrongly_high: usize = all
        .iter()
        .map(|(_, _, _, w)| {
            (0..m.len()).filter(|&k| conf[k] && w.0.needs_correction(m.phases[k], m.positions[k])).count()
        })
        .sum();
    let task_time =
        all.iter().map(|(_, p, _, _)| p.finished_at as f64).sum::<f64>() / all.len().max(1) as f64;
    let problem = Problem { model: m, conf: &conf, team: team.0 };
    let end = round.tick;
    let open: Vec<(usize, usize)> =
        round.open.iter().enumerate().filter_map(|(r, o)| o.map(|s| (r, s))).collect();
    round.stretches.extend(open.into_iter().map(|(r, s)| (r, s, end)));
    log.0.push(PairRecord {
        closest_handover: closest_handover(&round.stretches),
        closest_call: closest_call(&round.stretches, team.0.operators, round.tick),
        total_time: schedule.total_time(),
        serial_time: problem.serial().total_time(),
        high_confidence_fraction: high_confidence_fraction(&conf),
        overlaps: round.overlaps,
        corrections: round.corrections,
        executed_steps: round.tick,
        source: active.source.unwrap_or(ScheduleSource::Serial),
        schedule: Some((schedule.clone(), conf.clone())),
        wrongly_high,
        operator_idle: round.operator_idle,
        switches: round.switches,
        task_time,
        adversary: false,
        paint_removed: Some(round_paint_removed(&task.task, sanded.iter().map(|(s, w)| (s, &w.0)))),
        force_error: Some(round_force_error(sanded.iter().map(|(s, w)| (s, &w.0)))),
    });
    finished.write(RoundFinished {
        round: round.number,
        overlaps: round.overlaps,
        corrections: round.corrections,
    });
    if state.learning {
        for (_, _, record, _) in &all {
            state.observations.record(&record.observed);
            model.0.append_execution(&record.executed);
        }
    }
    round.running = false;
    round.number += 1;
}

/// Advance, before the robots move: each running robot's tool abrades the section under it.
pub fn sand(
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    active: Res<ActiveSchedule>,
    task: Res<SandingTask>,
    mut robots: Query<(&ScheduledRobot, &Progress, &ExecutionRecord, &CurrentWorkpiece, &mut Sanded)>,
) {
    let Some(schedule) = active.schedule.as_ref() else { return };
    let plans = schedule.plans(&model.0, &state.conf);
    let seconds = task.task.sample_period();
    for (robot, progress, record, workpiece, mut sanded) in &mut robots {
        if !progress.running {
            continue;
        }
        let Some(k) = plans[robot.index].sample(progress.time) else { continue };
        let (Phase::Pass(pass), Some(executed)) = (model.0.phases[k], record.executed.get(k)) else {
            continue;
        };
        if executed[TOOL] > 0.5 {
            sanded.press(&task.task, &workpiece.0, pass, executed[POSITION], executed[FORCE], seconds);
        }
    }
}
