//! Signals on record: per step and robot, what the agent estimated (uncertainty, risk, goal risk),
//! what the priority function made of it (the robot's rank and its reasons), what the supervisor
//! would have done (on a sample of robot-steps) and what followed (the robot's mode, a violation,
//! a success, the episode's end). `fleet run --signals` writes them to `signals.bin`, and `fleet
//! signals` measures how well each estimate predicts what it stands for.
//!
//! Recording changes nothing a run computes: the estimates, the ranking and its reasons are read,
//! not recomputed, and the supervisor is asked with a copy of its random stream and its own
//! state restored after the question, so `metrics.csv`, `trace.jsonl` and every checkpoint keep
//! their bytes.
//!
//! # `signals.bin`
//!
//! Little-endian. A header of [`HEADER_BYTES`]: the magic `FLEETSIG`, the format (u32, 1), the
//! robots N (u32), the bytes of a record (u32, [`RECORD_BYTES`]), t_T (u32, the minimum teleop
//! time: `fleet signals`' default horizon for "a violation soon"), the episode horizon (u32) and
//! the risk and uncertainty thresholds of the priority function (f32 each, NaN when it has
//! none). Then, for every step from t = 0, N records in robot order:
//!
//! | bytes | field |
//! | --- | --- |
//! | 0..4 | uncertainty (f32) |
//! | 4..8 | risk (f32) |
//! | 8..12 | goal risk (f32) |
//! | 12..16 | the supervisor's disagreement with the policy's action (f32; NaN: not asked) |
//! | 16..20 | the robot's place in the ranking (u32, 0 = first; `u32::MAX`: not ranked) |
//! | 20..24 | its episode step at the start of the step (u32) |
//! | 24 | flags: bit 0 constraint state at the start, 1–3 ranked for C, U, R, 4 succeeded, 5 violated, 6 episode ended by a soft reset, 7 hard reset finished |
//! | 25 | mode after allocation: 0 robot, 1 teleop, 2 reset, 3 idle |
//! | 26..28 | zero |
//!
//! The disagreement is asked of every robot not in a constraint state on one step in
//! [`SAMPLE_EVERY`] (robot i at steps t with (t + i) mod [`SAMPLE_EVERY`] = 0): for a continuous
//! action space, the root mean square over dimensions of the difference of the two actions, each
//! dimension scaled by its half-range; for a discrete one, 1 when they differ, else 0.

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;

use crate::action::ActionSpace;
use crate::fleet::{AllocationMetrics, Mode, Ranking, RobotStates, StepOutcomes};
use crate::priority::{RankReasons, Reasons};
use crate::sets::{RecordSystems, ScoreSystems};

/// The file's first bytes.
pub const MAGIC: &[u8; 8] = b"FLEETSIG";
/// The format this version writes and reads.
pub const FORMAT: u32 = 1;
/// Bytes of the header.
pub const HEADER_BYTES: usize = 36;
/// Bytes of one robot's record of one step.
pub const RECORD_BYTES: usize = 28;
/// The supervisor is asked about each robot on one step in this many.
pub const SAMPLE_EVERY: u64 = 10;
/// The place of a robot that is not in the ranking.
pub const UNRANKED: u32 = u32::MAX;

/// A `signals.bin` that does not read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SignalsError {
    /// It does not start with the magic bytes.
    #[error("not a signals file (it does not start with FLEETSIG)")]
    NotSignals,
    /// Another format.
    #[error("signals format {0}, this `fleet` reads format {FORMAT}")]
    Format(u32),
    /// Records of another size.
    #[error("records of {0} bytes, format {FORMAT} has {RECORD_BYTES}")]
    RecordSize(u32),
    /// A record with a mode outside 0 to 3.
    #[error("a record with mode {0} (0 to 3)")]
    Mode(u8),
}

/// What a run's header records besides the sizes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalsHeader {
    /// N.
    pub robots: u32,
    /// t_T.
    pub min_teleop: u32,
    /// The episode horizon.
    pub horizon: u32,
    /// The priority function's risk threshold (NaN: none).
    pub risk_threshold: f32,
    /// Its uncertainty threshold (NaN: none).
    pub uncertainty_threshold: f32,
}

impl SignalsHeader {
    /// The header's bytes.
    pub fn to_bytes(&self) -> [u8; HEADER_BYTES] {
        let mut out = [0u8; HEADER_BYTES];
        out[..8].copy_from_slice(MAGIC);
        let words = [FORMAT, self.robots, RECORD_BYTES as u32, self.min_teleop, self.horizon];
        for (k, w) in words.iter().enumerate() {
            out[8 + 4 * k..12 + 4 * k].copy_from_slice(&w.to_le_bytes());
        }
        out[28..32].copy_from_slice(&self.risk_threshold.to_le_bytes());
        out[32..36].copy_from_slice(&self.uncertainty_threshold.to_le_bytes());
        out
    }

    /// Reads a header, or says what is wrong with it.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, SignalsError> {
        if bytes.len() < HEADER_BYTES || &bytes[..8] != MAGIC {
            return Err(SignalsError::NotSignals);
        }
        let word = |k: usize| u32::from_le_bytes(bytes[8 + 4 * k..12 + 4 * k].try_into().expect("4 bytes"));
        let float = |at: usize| f32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
        if word(0) != FORMAT {
            return Err(SignalsError::Format(word(0)));
        }
        if word(2) as usize != RECORD_BYTES {
            return Err(SignalsError::RecordSize(word(2)));
        }
        Ok(Self {
            robots: word(1),
            min_teleop: word(3),
            horizon: word(4),
            risk_threshold: float(28),
            uncertainty_threshold: float(32),
        })
    }
}

/// One robot's record of one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SignalRecord {
    /// The agent's uncertainty.
    pub uncertainty: f32,
    /// Its risk (the estimated probability of a violation).
    pub risk: f32,
    /// Its goal risk (the estimated probability of not reaching the goal).
    pub goal_risk: f32,
    /// The supervisor's disagreement with the policy's action, where it was asked.
    pub disagreement: Option<f32>,
    /// The robot's place in the ranking, if ranked.
    pub rank: Option<u32>,
    /// Why it is ranked.
    pub reasons: Reasons,
    /// Its episode step at the start of the step.
    pub episode_step: u32,
    /// In a constraint state at the start of the step.
    pub constraint: bool,
    /// Its mode after allocation.
    pub mode: Mode,
    /// It succeeded during the step.
    pub success: bool,
    /// It entered a constraint state during the step.
    pub violated: bool,
    /// Its episode ended with a soft reset (success or horizon) at the step's end.
    pub episode_end: bool,
    /// A hard reset finished at the step's end.
    pub hard_reset: bool,
}

impl SignalRecord {
    /// Its [`RECORD_BYTES`] bytes.
    pub fn write(&self, out: &mut Vec<u8>) {
        let disagreement = self.disagreement.unwrap_or(f32::NAN);
        for v in [self.uncertainty, self.risk, self.goal_risk, disagreement] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&self.rank.unwrap_or(UNRANKED).to_le_bytes());
        out.extend_from_slice(&self.episode_step.to_le_bytes());
        let bits = [
            self.constraint,
            self.reasons.constraint,
            self.reasons.uncertainty,
            self.reasons.risk,
            self.success,
            self.violated,
            self.episode_end,
            self.hard_reset,
        ];
        out.push(bits.iter().enumerate().fold(0u8, |b, (k, on)| b | (u8::from(*on) << k)));
        out.push(match self.mode {
            Mode::Robot => 0,
            Mode::Teleop => 1,
            Mode::Reset => 2,
            Mode::Idle => 3,
        });
        out.extend_from_slice(&[0, 0]);
    }

    /// Reads one record's bytes ([`RECORD_BYTES`] of them).
    pub fn read(bytes: &[u8]) -> Result<Self, SignalsError> {
        let float = |at: usize| f32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
        let word = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
        let bit = |k: u8| bytes[24] & (1 << k) != 0;
        let mode = match bytes[25] {
            0 => Mode::Robot,
            1 => Mode::Teleop,
            2 => Mode::Reset,
            3 => Mode::Idle,
            m => return Err(SignalsError::Mode(m)),
        };
        let disagreement = float(12);
        let rank = word(16);
        Ok(Self {
            uncertainty: float(0),
            risk: float(4),
            goal_risk: float(8),
            disagreement: (!disagreement.is_nan()).then_some(disagreement),
            rank: (rank != UNRANKED).then_some(rank),
            reasons: Reasons { constraint: bit(1), uncertainty: bit(2), risk: bit(3) },
            episode_step: word(20),
            constraint: bit(0),
            mode,
            success: bit(4),
            violated: bit(5),
            episode_end: bit(6),
            hard_reset: bit(7),
        })
    }
}

/// The current step's records, and its bytes once the step is recorded (present only when the
/// run records signals).
#[derive(Resource, Clone, Debug, Default)]
pub struct Signals {
    /// The header of the file.
    pub header: Option<SignalsHeader>,
    /// One record per robot, filled over the step.
    pub records: Vec<SignalRecord>,
    /// The step's records as `signals.bin` holds them, after Record.
    pub bytes: Vec<u8>,
}

/// Records the signals of every step into [`Signals`]; whoever drives the app writes
/// [`Signals::bytes`] after each step (and [`Signals::header`] first, once the first step has
/// filled in the environment's horizon). `risk_threshold` and `uncertainty_threshold` go into the
/// header (NaN: the priority function has none). Add it after [`FleetPlugin`](crate::FleetPlugin).
pub struct SignalsPlugin {
    /// The priority function's risk threshold.
    pub risk_threshold: f32,
    /// Its uncertainty threshold.
    pub uncertainty_threshold: f32,
}

impl Plugin for SignalsPlugin {
    fn build(&self, app: &mut App) {
        let config =
            app.world().get_resource::<crate::FleetConfig>().expect("SignalsPlugin comes after FleetPlugin");
        let header = SignalsHeader {
            robots: config.robots as u32,
            min_teleop: config.min_teleop,
            // The environment's system writes its horizon at the first step.
            horizon: 0,
            risk_threshold: self.risk_threshold,
            uncertainty_threshold: self.uncertainty_threshold,
        };
        app.insert_resource(Signals { header: Some(header), ..Default::default() });
        // Every ranked robot's reasons, not only the few a page shows.
        match app.world_mut().get_resource_mut::<RankReasons>() {
            Some(mut reasons) => reasons.top = usize::MAX,
            None => {
                app.insert_resource(RankReasons { top: usize::MAX, reasons: Vec::new() });
            }
        }
        app.add_systems(Update, note_estimates.in_set(ScoreSystems::Note))
            .add_systems(Update, note_outcomes.in_set(RecordSystems::Write));
    }
}

/// Score, once the ranking is made: the estimates, the ranking with its reasons, and the robots'
/// state at the start of the step.
pub fn note_estimates(
    mut signals: ResMut<Signals>,
    metrics: Res<AllocationMetrics>,
    ranking: Res<Ranking>,
    reasons: Res<RankReasons>,
    robots: Res<RobotStates>,
) {
    let n = robots.len();
    signals.records.resize(n, SignalRecord::default());
    for (i, record) in signals.records.iter_mut().enumerate() {
        let m = metrics.0.get(i).copied().unwrap_or_default();
        (record.uncertainty, record.risk, record.goal_risk) = (m.uncertainty, m.risk, m.goal_risk);
        record.rank = None;
        record.reasons = Reasons::default();
        record.episode_step = robots.episode_step[i];
        record.constraint = robots.constraint[i];
    }
    for (place, &i) in ranking.0.iter().enumerate() {
        signals.records[i].rank = Some(place as u32);
        if let Some(why) = reasons.reasons.get(place) {
            signals.records[i].reasons = *why;
        }
    }
}

/// Record: what followed, then the step's bytes; the samples of the supervisor are cleared for
/// the next step.
pub fn note_outcomes(mut signals: ResMut<Signals>, robots: Res<RobotStates>, outcomes: Res<StepOutcomes>) {
    let Signals { records, bytes, .. } = &mut *signals;
    bytes.clear();
    for (i, record) in records.iter_mut().enumerate() {
        let o = outcomes.0.get(i).copied().unwrap_or_default();
        record.mode = robots.mode[i];
        (record.success, record.violated, record.episode_end, record.hard_reset) =
            (o.success, o.violated, o.soft_reset, o.hard_reset);
        record.write(bytes);
        record.disagreement = None;
    }
}

/// Whether robot `i` is asked about at step `t`.
pub fn sampled(t: u64, i: usize) -> bool {
    (t + i as u64).is_multiple_of(SAMPLE_EVERY)
}

/// How far the supervisor's action `ours` is from the policy's `theirs` in `space` (see the
/// module's documentation).
pub fn disagreement(space: &ActionSpace, ours: &[f32], theirs: &[f32]) -> f32 {
    match space {
        ActionSpace::Continuous { low, high } => {
            let dims = low.len().max(1) as f32;
            let sum: f32 = ours
                .iter()
                .zip(theirs)
                .zip(low.iter().zip(high))
                .map(|((a, b), (lo, hi))| {
                    let half = ((hi - lo) / 2.0).max(f32::MIN_POSITIVE);
                    ((a - b) / half).powi(2)
                })
                .sum();
            (sum / dims).sqrt()
        }
        ActionSpace::Discrete { .. } => f32::from(u8::from(ours.first() != theirs.first())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_and_a_header_read_back_as_written() {
        let record = SignalRecord {
            uncertainty: 0.25,
            risk: 0.75,
            goal_risk: f32::MIN_POSITIVE,
            disagreement: Some(1.5),
            rank: Some(3),
            reasons: Reasons { constraint: false, uncertainty: true, risk: true },
            episode_step: 70_000,
            constraint: true,
            mode: Mode::Reset,
            success: false,
            violated: true,
            episode_end: false,
            hard_reset: true,
        };
        let mut bytes = Vec::new();
        record.write(&mut bytes);
        assert_eq!(bytes.len(), RECORD_BYTES);
        assert_eq!(SignalRecord::read(&bytes), Ok(record));
        let unranked = SignalRecord { rank: None, disagreement: None, ..SignalRecord::default() };
        bytes.clear();
        unranked.write(&mut bytes);
        assert_eq!(SignalRecord::read(&bytes), Ok(unranked));
        bytes[25] = 9;
        assert_eq!(SignalRecord::read(&bytes), Err(SignalsError::Mode(9)));

        let header = SignalsHeader {
            robots: 100,
            min_teleop: 5,
            horizon: 100,
            risk_threshold: 0.5,
            uncertainty_threshold: f32::NAN,
        };
        let read = SignalsHeader::from_bytes(&header.to_bytes()).expect("a header");
        assert_eq!((read.robots, read.min_teleop, read.horizon, read.risk_threshold), (100, 5, 100, 0.5));
        assert!(read.uncertainty_threshold.is_nan());
        let mut other = header.to_bytes();
        other[8] = 2;
        assert_eq!(SignalsHeader::from_bytes(&other), Err(SignalsError::Format(2)));
        assert!(SignalsError::Format(2).to_string().contains("format 2"));
        assert_eq!(SignalsHeader::from_bytes(b"metrics.csv is not this"), Err(SignalsError::NotSignals));
    }

    #[test]
    fn disagreement_scales_each_dimension_by_its_half_range_and_counts_discrete_differences() {
        let space = ActionSpace::Continuous { low: vec![-1.0, 0.0], high: vec![1.0, 10.0] };
        // (0.5 / 1)² and (5 / 5)²: √((0.25 + 1) / 2).
        let d = disagreement(&space, &[0.5, 10.0], &[0.0, 5.0]);
        assert!((d - (1.25f32 / 2.0).sqrt()).abs() < 1e-6, "{d}");
        assert_eq!(disagreement(&space, &[0.3, 2.0], &[0.3, 2.0]), 0.0);
        let discrete = ActionSpace::Discrete { n: 4 };
        assert_eq!(disagreement(&discrete, &[2.0], &[2.0]), 0.0);
        assert_eq!(disagreement(&discrete, &[1.0], &[2.0]), 1.0);
        assert!(sampled(0, 0) && sampled(7, 3) && !sampled(7, 4));
    }
}
