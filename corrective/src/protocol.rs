//! A participant's session as a scene's `protocol` describes it: the two conditions, their
//! order, the executions, and who operates a session without a person. The session itself runs
//! in [`crate::session`]; the scene that holds a protocol is [`crate::driver::SandingScene`].

use serde::{Deserialize, Serialize};

use crate::CorrectiveError;
use crate::ticks::Corrector;

/// The two conditions of the pilot study.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Condition {
    /// The robots one after the other (the serial sampler).
    Serial,
    /// The scheduler's parallel schedules (the study's sampler).
    Parallel,
}

impl Condition {
    /// Its name in the outputs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Serial => "serial",
            Self::Parallel => "parallel",
        }
    }
}

/// The order of the conditions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Order {
    /// Even participants start with the serial condition, odd ones with the parallel one.
    #[default]
    Counterbalanced,
    /// Every participant starts with the serial condition.
    SerialFirst,
    /// Every participant starts with the parallel condition.
    ParallelFirst,
}

/// A participant's session, as a scene's `protocol` describes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProtocolConfig {
    /// Executions the simulated operator corrects before the session, to learn the confidence.
    pub warmup_executions: usize,
    /// Executions per condition (K, a multiple of the robots).
    pub executions: usize,
    /// The order of the conditions.
    pub order: Order,
    /// Whether the confidence and the model are updated between a condition's rounds.
    pub learning: bool,
    /// Whether both conditions sand the same workpieces, in the same order.
    pub same_workpieces: bool,
    /// How much faster than Δt_s of wall time a tick runs with a person operating (1: real time).
    pub time_scale: f64,
    /// Who operates a session without a person (`fleet schedule` without `--serve`).
    pub simulated_participant: SimulatedParticipant,
}

/// Who operates a session without a person: three kinds of simulated participant, to show what
/// the session's measures see of the operator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum SimulatedParticipant {
    /// The study's simulated operator: at a low-confidence robot it corrects where the workpiece
    /// needs it (pressing harder over paint, u ∈ [0.5, 1]), and misses a needed correction or
    /// gives an unneeded one (any u) at the study's `error_rate`.
    #[default]
    Good,
    /// Presses without looking at the workpiece: holds an input drawn uniformly from [−1, 1],
    /// drawn afresh about once a second (with probability Δt_s at each tick), whichever robot it
    /// is at ([`crate::session::Careless`]).
    Careless,
    /// Never touches the controls: every input is 0, so nothing is corrected.
    Absent,
}

impl SimulatedParticipant {
    /// Its name in the outputs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Good => "good",
            Self::Careless => "careless",
            Self::Absent => "absent",
        }
    }

    /// Where its corrections come from: the simulated operator's system, or the input a pace
    /// holds ([`Corrector::External`]).
    pub fn corrector(self) -> Corrector {
        match self {
            Self::Good => Corrector::Simulated,
            Self::Careless | Self::Absent => Corrector::External,
        }
    }
}

impl Default for ProtocolConfig {
    fn default() -> Self {
        Self {
            warmup_executions: 120,
            executions: 4,
            order: Order::Counterbalanced,
            learning: true,
            same_workpieces: true,
            time_scale: 1.0,
            simulated_participant: SimulatedParticipant::Good,
        }
    }
}

impl ProtocolConfig {
    /// Checks the values for a team of `robots`; the error names the field.
    pub fn check(&self, robots: usize) -> Result<(), CorrectiveError> {
        if self.executions == 0 || !self.executions.is_multiple_of(robots) {
            return Err(CorrectiveError::invalid(
                "executions",
                &format!(
                    "must be a positive multiple of the robots ({robots}): one execution per robot per round"
                ),
            ));
        }
        if !self.warmup_executions.is_multiple_of(robots) {
            return Err(CorrectiveError::invalid(
                "warmup_executions",
                &format!("must be a multiple of the robots ({robots})"),
            ));
        }
        if !(self.time_scale.is_finite() && self.time_scale > 0.0 && self.time_scale <= 100.0) {
            return Err(CorrectiveError::invalid("time_scale", "must be in (0, 100]"));
        }
        Ok(())
    }

    /// The conditions in the order participant `participant` meets them.
    pub fn order_of(&self, participant: usize) -> [Condition; 2] {
        let serial_first = match self.order {
            Order::Counterbalanced => participant.is_multiple_of(2),
            Order::SerialFirst => true,
            Order::ParallelFirst => false,
        };
        if serial_first {
            [Condition::Serial, Condition::Parallel]
        } else {
            [Condition::Parallel, Condition::Serial]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counterbalancing_alternates_the_order_and_the_checks_name_their_fields() {
        let p = ProtocolConfig::default();
        assert_eq!(p.order_of(0), [Condition::Serial, Condition::Parallel]);
        assert_eq!(p.order_of(1), [Condition::Parallel, Condition::Serial]);
        assert_eq!(p.order_of(2), p.order_of(0));
        let fixed = ProtocolConfig { order: Order::ParallelFirst, ..p.clone() };
        assert_eq!(fixed.order_of(0), fixed.order_of(1));
        let field = |p: ProtocolConfig| match p.check(2) {
            Err(CorrectiveError::Invalid(e)) => e.field,
            Ok(()) => String::new(),
        };
        assert_eq!(field(ProtocolConfig { executions: 3, ..p.clone() }), "executions");
        assert_eq!(field(ProtocolConfig { warmup_executions: 5, ..p.clone() }), "warmup_executions");
        assert_eq!(field(ProtocolConfig { time_scale: f64::NAN, ..p.clone() }), "time_scale");
        assert_eq!(field(p), "");
    }
}
