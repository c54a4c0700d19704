//! An operator who tries to break the schedule: instead of correcting where the workpiece needs
//! it, they correct to move the robot as slowly or as fast as the demonstrations allow, at the
//! moments and with the signs that bring two low-confidence robots together.
//!
//! Each stretch of ticks a robot spends low confidence gets a *move*: slowest (u at the end of
//! the range that raises ψ̇ most), fastest, a switch from slowest to fastest after a random
//! number of ticks, a uniform random input each tick, or none. A round's moves are its plan.
//! The adversary scores a round by its closest call — how near more robots than operators came
//! to being low at once (negative when they were; [`super::ticks::closest_call`]) — keeps the
//! worst plan found and, every other round, replays it with one move changed (the other rounds
//! draw a fresh plan). Learning is usually frozen while it plays (the study's adversary rounds),
//! so it attacks the schedules the confidence allows.

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;
use rand::Rng;

use super::ticks::{
    ActiveSchedule, Attending, ConfidenceState, Correction, CorrectiveModel, CorrectiveSystems, Corrector,
    CorrectorInUse, Operator, PairLog, Progress, Round, ScheduledRobot,
};
use fleet_framework::rng::{FleetRng, stream};

/// How the adversary corrects one low-confidence stretch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Move {
    /// As slowly as the demonstrations allow.
    Slowest,
    /// As fast as they allow.
    Fastest,
    /// Slowest for this many ticks, then fastest.
    SlowThenFast(usize),
    /// A uniform input each tick.
    Random,
    /// No correction.
    None,
}

impl Move {
    fn draw(rng: &mut impl Rng) -> Self {
        match rng.random_range(0..5) {
            0 => Self::Slowest,
            1 => Self::Fastest,
            2 => Self::SlowThenFast(rng.random_range(1..40)),
            3 => Self::Random,
            _ => Self::None,
        }
    }
}

/// The adversary's memory.
#[derive(Resource, Debug)]
pub struct Adversary {
    rng: FleetRng,
    /// The moves of this round, in the order the stretches began.
    plan: Vec<Move>,
    /// The worst plan found and its closest hand-over.
    best: Option<(Vec<Move>, i64)>,
    /// Per robot: the index of its current stretch in the plan and the tick it began, if low.
    current: Vec<Option<(usize, usize)>>,
    /// Stretches begun this round.
    started: usize,
    /// The closest call of every round played (`i64::MAX` without one).
    pub closest: Vec<i64>,
}

/// Adds the adversary, one stream of its own.
#[derive(Clone, Copy, Debug)]
pub struct AdversaryPlugin {
    /// The run's seed.
    pub seed: u64,
    /// The trial.
    pub trial: usize,
}

impl Plugin for AdversaryPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(Adversary {
            rng: stream(self.seed, &format!("corrective-adversary-{}", self.trial)),
            plan: Vec::new(),
            best: None,
            current: Vec::new(),
            started: 0,
            closest: Vec::new(),
        })
        .add_systems(
            Update,
            adversary
                .in_set(CorrectiveSystems::Correct)
                .run_if(|c: Res<CorrectorInUse>| c.0 == Corrector::Adversary),
        );
    }
}

/// Writes the adversary's corrections for every low robot an operator is at.
#[expect(
    clippy::too_many_arguments,
    reason = "a bevy system takes one parameter per resource or query it touches"
)]
pub fn adversary(
    mut adversary: ResMut<Adversary>,
    round: Res<Round>,
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    active: Res<ActiveSchedule>,
    operators: Query<(&Operator, &Attending)>,
    robots: Query<(&ScheduledRobot, &Progress)>,
    log: Res<PairLog>,
    mut corrections: MessageWriter<Correction>,
) {
    let Some(schedule) = active.schedule.as_ref() else { return };
    let a = &mut *adversary;
    let n = robots.iter().count();
    if round.tick == 0 {
        // The previous round's score, and the next plan.
        if let (false, Some(record)) = (a.plan.is_empty(), log.0.last()) {
            let score = record.closest_call.unwrap_or(i64::MAX);
            a.closest.push(score);
            if a.best.as_ref().is_none_or(|(_, s)| score < *s) {
                a.best = Some((a.plan.clone(), score));
            }
        }
        a.plan = match &a.best {
            Some((plan, _)) if !plan.is_empty() && a.closest.len() % 2 == 1 => {
                let mut plan = plan.clone();
                let k = a.rng.random_range(0..plan.len());
                plan[k] = Move::draw(&mut a.rng);
                plan
            }
            _ => Vec::new(),
        };
        a.started = 0;
        a.current = vec![None; n];
    }
    let plans = schedule.plans(&model.0, &state.conf);
    let mut low: Vec<(usize, f64, bool)> = robots.iter().map(|(r, p)| (r.index, p.time, p.low)).collect();
    low.sort_by_key(|x| x.0);
    for &(r, _, is_low) in &low {
        match (is_low, a.current[r]) {
            (true, None) => {
                let index = a.started;
                a.started += 1;
                if index >= a.plan.len() {
                    let m = Move::draw(&mut a.rng);
                    a.plan.push(m);
                }
                a.current[r] = Some((index.min(a.plan.len() - 1), round.tick));
            }
            (false, Some(_)) => a.current[r] = None,
            _ => {}
        }
    }
    let mut ops: Vec<_> = operators.iter().collect();
    ops.sort_by_key(|(o, _)| o.index);
    for (_, attending) in ops {
        let Some(r) = attending.robot else { continue };
        let Some(&(_, t, true)) = low.get(r) else { continue };
        let Some((index, start)) = a.current[r] else { continue };
        let k = plans[r].sample(t).unwrap_or(0);
        // The input that makes the command's warp gradient largest (slowest) and smallest.
        let (up, down) = (model.0.command(k, 1.0)[3], model.0.command(k, -1.0)[3]);
        let slowest = if up >= down { 1.0 } else { -1.0 };
        let u = match a.plan[index] {
            Move::Slowest => Some(slowest),
            Move::Fastest => Some(-slowest),
            Move::SlowThenFast(d) => Some(if round.tick - start < d { slowest } else { -slowest }),
            Move::Random => Some(2.0 * a.rng.random::<f64>() - 1.0),
            Move::None => None,
        };
        if let Some(u) = u {
            corrections.write(Correction { robot: r, u });
        }
    }
}
