//! Different people: groups of humans, each with its own teleoperation quality, hard-reset time
//! and availability, and the matching that decides which free human goes to which robot.
//!
//! The paper's humans are interchangeable and always there. A [`TeamConfig`] splits the M humans
//! into groups, in index order (the first group's `humans` are humans 0, 1, …):
//!
//! - **teleoperation quality** ([`Teleop`]): the supervisor's action as it is (`Perfect`), with
//!   Gaussian noise of standard deviation σ times half of each dimension's range (`Noise(σ)`,
//!   continuous actions), or, with probability p per step, a uniformly random action instead
//!   (`Mistakes(p)`). What the human executes is what enters D: a careless operator's labels are
//!   careless. Draws come from the stream `"teleop-quality"`. A person at a seat of `fleet serve`
//!   acts as they do.
//! - **hard-reset time**: a group's own [`Steps`] (fixed or drawn), instead of the fleet's t_R
//!   ([`reset_time`](crate::reset_time)).
//! - **availability**: a shift (on duty `on` steps, then off `off` steps, repeating, shifted by
//!   `offset`) and breaks (a two-state Markov model per human: an on-duty human starts a break with
//!   probability `start` per step, ends it with probability `end`; stream `"breaks"`). A human
//!   off duty is away for the allocator: not assigned, and their robot released whatever held it,
//!   as for a person who left their seat.
//! - **matching** ([`MatchingChoice`]): Algorithm 1's order (the default), or the most skilled free
//!   human to the highest-ranked robot ([`SkilledFirst`](crate::SkilledFirst)).
//!
//! Without a team every human is perfect, always available, and resets in t_R steps.

use bevy_app::{App, Plugin, Update};
use bevy_ecs::prelude::*;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::config::ConfigError;
use crate::config::Probability;
use crate::environment::ActionSpace;
use crate::fleet::FleetClock;
use crate::humans::{Duty, TeleopQuality};
use crate::rng::{self, FleetRng, FleetSeed};
use crate::sets::FleetSystems;
use crate::snapshot::{StateAppExt, StateError, decode, encode};
use crate::steps::Steps;

/// The humans of a fleet, by group.
///
/// ```ron
/// team: Some((
///     groups: [
///         (humans: 5),
///         (humans: 5, teleop: Noise(0.5), reset_time: Some(Fixed(10)), shift: Some((on: 800, off: 200))),
///     ],
///     matching: SkilledFirst,
/// ))
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeamConfig {
    /// The groups, whose `humans` add up to M; humans are numbered group after group.
    pub groups: Vec<HumanGroup>,
    /// Which free human goes to which newly chosen robot.
    #[serde(default)]
    pub matching: MatchingChoice,
}

/// Humans who are alike.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanGroup {
    /// How many humans.
    pub humans: usize,
    /// How well they teleoperate.
    #[serde(default)]
    pub teleop: Teleop,
    /// Their hard resets' length; `None`: the scene's (`reset_time`, or `fleet.hard_reset`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reset_time: Option<Steps>,
    /// When they are on duty; `None`: always.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shift: Option<Shift>,
    /// Breaks they take while on duty; `None`: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub breaks: Option<Breaks>,
}

pub use crate::humans::Teleop;

/// A repeating shift: on duty for `on` steps, then off for `off`, starting `offset` steps into
/// the cycle at t = 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shift {
    /// Steps on duty per cycle, ≥ 1.
    pub on: u64,
    /// Steps off duty per cycle.
    pub off: u64,
    /// Where in the cycle t = 0 falls (0: at the start of a shift).
    #[serde(default)]
    pub offset: u64,
}

impl Shift {
    /// Whether the shift is on duty at step `t`.
    pub fn on_duty(&self, t: u64) -> bool {
        (t + self.offset) % (self.on + self.off) < self.on
    }
}

/// Breaks as a two-state Markov model per human.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Breaks {
    /// Chance per on-duty step of starting a break.
    pub start: Probability,
    /// Chance per step of ending one.
    pub end: Probability,
}

/// Which free human goes to which newly chosen robot.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum MatchingChoice {
    /// Algorithm 1: free humans by index to the chosen robots by rank ([`InOrder`](crate::InOrder)).
    #[default]
    InOrder,
    /// The most skilled free human (smallest [`Teleop::error`]) to the highest-ranked robot
    /// ([`SkilledFirst`](crate::SkilledFirst)).
    SkilledFirst,
}

impl TeamConfig {
    /// Checks the groups against M and the action space; an error's field is relative to the
    /// team (`groups[1].teleop`).
    pub fn check(&self, humans: usize, action: Option<&ActionSpace>) -> Result<(), ConfigError> {
        let total: usize = self.groups.iter().map(|g| g.humans).sum();
        if total != humans {
            return Err(ConfigError::new(
                "groups",
                format!("the groups have {total} humans, the fleet has M = {humans}: they must add up to M"),
            ));
        }
        for (k, g) in self.groups.iter().enumerate() {
            let at = |field: &str, message: String| {
                ConfigError::new(field, message).within(&format!("groups[{k}]"))
            };
            if g.humans == 0 {
                return Err(at("humans", "a group has at least one human".into()));
            }
            if let Teleop::Noise(sigma) = g.teleop {
                if !(sigma.is_finite() && sigma >= 0.0) {
                    return Err(at("teleop", format!("the noise must be a finite number ≥ 0, got {sigma}")));
                }
                if matches!(action, Some(ActionSpace::Discrete { .. })) {
                    return Err(at(
                        "teleop",
                        "noise needs continuous actions; this environment's are discrete (use Mistakes(p))"
                            .into(),
                    ));
                }
            }
            if let Some(steps) = &g.reset_time {
                steps.check_field("reset_time", 1).map_err(|e| e.within(&format!("groups[{k}]")))?;
            }
            if let Some(shift) = &g.shift
                && shift.on == 0
            {
                return Err(at("shift.on", "a shift is on duty at least one step".into()));
            }
        }
        Ok(())
    }

    /// Each human's group, by human index.
    pub fn group_of(&self) -> Vec<usize> {
        self.groups.iter().enumerate().flat_map(|(k, g)| std::iter::repeat_n(k, g.humans)).collect()
    }

    /// Whether any group's availability varies (a shift or breaks).
    pub fn varies_availability(&self) -> bool {
        self.groups.iter().any(|g| g.shift.is_some() || g.breaks.is_some())
    }

    /// Each human's reset time, where their group sets one.
    pub fn reset_times(&self) -> Vec<Option<Steps>> {
        self.group_of().into_iter().map(|k| self.groups[k].reset_time).collect()
    }

    /// Each human's teleoperation quality.
    pub fn teleop(&self) -> Vec<Teleop> {
        self.group_of().into_iter().map(|k| self.groups[k].teleop).collect()
    }
}

/// The team's availability model: shifts, breaks and the time off duty; who is off duty this
/// step is the core's [`Duty`], which it writes.
#[derive(Resource, Clone, Debug)]
pub struct TeamState {
    /// Per human: on a break.
    pub on_break: Vec<bool>,
    /// Human-steps off duty so far (reported when availability varies: [`Duty::modelled`]).
    pub off_duty_time: u64,
    shift: Vec<Option<Shift>>,
    breaks: Vec<Option<Breaks>>,
    breaks_rng: FleetRng,
}

/// Installs a team. Add it after the [`FleetPlugin`](crate::FleetPlugin); the run's reset times
/// ([`ResetTimePlugin`](crate::reset_time::ResetTimePlugin)) and matching
/// ([`Matching`](crate::Matching)) are installed beside it from the same config.
#[derive(Clone, Debug)]
pub struct TeamPlugin {
    /// The team.
    pub config: TeamConfig,
}

impl Plugin for TeamPlugin {
    fn build(&self, app: &mut App) {
        let seed = app.world().resource::<FleetSeed>().0;
        let humans = app.world().resource::<crate::FleetConfig>().humans;
        let groups = self.config.group_of();
        assert_eq!(groups.len(), humans, "invariant: a checked team has M humans");
        let teleop = self.config.teleop();
        if self.config.matching == MatchingChoice::SkilledFirst {
            let error: Vec<f64> = teleop.iter().map(|t| t.error()).collect();
            app.insert_resource(crate::Matching::new(crate::SkilledFirst::new(&error)));
        }
        app.world_mut().resource_mut::<TeleopQuality>().by_human = teleop;
        app.world_mut().resource_mut::<Duty>().modelled = self.config.varies_availability();
        app.insert_resource(TeamState {
            on_break: vec![false; humans],
            off_duty_time: 0,
            shift: groups.iter().map(|&k| self.config.groups[k].shift).collect(),
            breaks: groups.iter().map(|&k| self.config.groups[k].breaks).collect(),
            breaks_rng: rng::stream(seed, "breaks"),
        })
        .add_systems(Update, update_duty.in_set(FleetSystems::Observe))
        .add_state_part("team", save, restore);
    }
}

/// Observe: who is on duty this step, by shift and breaks.
pub fn update_duty(clock: Res<FleetClock>, mut team: ResMut<TeamState>, mut duty: ResMut<Duty>) {
    let TeamState { on_break, off_duty_time, shift, breaks, breaks_rng, .. } = &mut *team;
    let off_duty = &mut duty.off_duty;
    for h in 0..off_duty.len() {
        let on_shift = shift[h].is_none_or(|s| s.on_duty(clock.t));
        if let Some(b) = breaks[h] {
            // Breaks start only on duty; one under way may run past the shift's end.
            let p = if on_break[h] {
                b.end.get()
            } else if on_shift {
                b.start.get()
            } else {
                0.0
            };
            if p > 0.0 && breaks_rng.random::<f64>() < p {
                on_break[h] = !on_break[h];
            }
        }
        off_duty[h] = !on_shift || on_break[h];
        *off_duty_time += u64::from(off_duty[h]);
    }
}

type TeamSnapshot = (Vec<bool>, Vec<bool>, u64, FleetRng, FleetRng);

fn save(world: &World) -> Result<Vec<u8>, StateError> {
    let t = world.resource::<TeamState>();
    let off_duty = &world.resource::<Duty>().off_duty;
    let quality = &world.resource::<TeleopQuality>().rng;
    Ok(encode(&(
        off_duty.clone(),
        t.on_break.clone(),
        t.off_duty_time,
        quality.clone(),
        t.breaks_rng.clone(),
    )))
}

fn restore(world: &mut World, bytes: &[u8]) -> Result<(), StateError> {
    let (off_duty, on_break, off_duty_time, quality_rng, breaks_rng): TeamSnapshot = decode(bytes)?;
    let humans = world.resource::<Duty>().off_duty.len();
    if off_duty.len() != humans || on_break.len() != humans {
        return Err(StateError::Mismatch(format!(
            "the state has {} humans, the run {humans}",
            off_duty.len()
        )));
    }
    world.resource_mut::<Duty>().off_duty = off_duty;
    world.resource_mut::<TeleopQuality>().rng = quality_rng;
    let mut t = world.resource_mut::<TeamState>();
    (t.on_break, t.off_duty_time, t.breaks_rng) = (on_break, off_duty_time, breaks_rng);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn group(humans: usize) -> HumanGroup {
        HumanGroup { humans, teleop: Teleop::Perfect, reset_time: None, shift: None, breaks: None }
    }

    #[test]
    fn shifts_repeat_and_start_at_their_offset() {
        let s = Shift { on: 3, off: 2, offset: 0 };
        let duty: Vec<bool> = (0..10).map(|t| s.on_duty(t)).collect();
        assert_eq!(duty, [true, true, true, false, false, true, true, true, false, false]);
        let late = Shift { offset: 3, ..s };
        assert!(!late.on_duty(0) && !late.on_duty(1) && late.on_duty(2));
    }

    #[test]
    fn checks_name_the_group_and_field() {
        let team = |groups| TeamConfig { groups, matching: MatchingChoice::InOrder };
        assert_eq!(team(vec![group(2), group(2)]).check(4, None), Ok(()));
        assert_eq!(
            team(vec![group(2), group(1)]).check(4, None).err().map(|e| e.field).as_deref(),
            Some("groups")
        );
        assert_eq!(
            team(vec![group(4), group(0)]).check(4, None).err().map(|e| e.field).as_deref(),
            Some("groups[1].humans")
        );
        let noisy = HumanGroup { teleop: Teleop::Noise(f64::NAN), ..group(4) };
        assert_eq!(
            team(vec![noisy]).check(4, None).err().map(|e| e.field).as_deref(),
            Some("groups[0].teleop")
        );
        let noisy = HumanGroup { teleop: Teleop::Noise(0.2), ..group(4) };
        let discrete = ActionSpace::Discrete { n: 4 };
        assert_eq!(
            team(vec![noisy]).check(4, Some(&discrete)).err().map(|e| e.field).as_deref(),
            Some("groups[0].teleop")
        );
        let slow = HumanGroup { reset_time: Some(Steps::Fixed(0)), ..group(4) };
        assert_eq!(
            team(vec![slow]).check(4, None).err().map(|e| e.field).as_deref(),
            Some("groups[0].reset_time")
        );
        let never = HumanGroup { shift: Some(Shift { on: 0, off: 5, offset: 0 }), ..group(4) };
        assert_eq!(
            team(vec![never]).check(4, None).err().map(|e| e.field).as_deref(),
            Some("groups[0].shift.on")
        );
    }
}
