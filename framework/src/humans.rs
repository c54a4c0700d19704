//! What the human models decide and the core reads.
//!
//! The paper's humans are interchangeable, always there and perfect, and every robot can be
//! reached. [`FleetPlugin`](crate::FleetPlugin) inserts the resources below with exactly those
//! assumptions; each optional model's plugin writes the ones it models, and the core reads them
//! without knowing which model (if any) wrote them:
//!
//! | resource | what it says | written by | read by the core in |
//! |---|---|---|---|
//! | [`Reachability`] | per robot: the supervisors can reach it | [`connectivity`](crate::connectivity), in Observe | Score (the priority context), Allocate |
//! | [`Duty`] | per human: off duty (a shift, a break) | [`team`](crate::team), in Observe | Allocate |
//! | [`HumanStatus::away`](crate::HumanStatus) | a person is not at their seat | [`people`](crate::people), in [`AllocateSystems::Availability`] | [`AllocateSystems::Assign`] |
//! | [`SwitchLatency`] | each new assignment's latency, drawn | [`latency`](crate::latency), its distribution | [`AllocateSystems::Assign`] |
//! | [`ResetTimes`] | each reset's length, drawn by the human's distribution | [`reset_time`](crate::reset_time), [`team`](crate::team) | [`InterveneSystems::Perform`] |
//! | [`TeleopQuality`] | how well each human teleoperates | [`team`](crate::team) | [`InterveneSystems::Teleoperate`] |
//! | [`HumanInput`] | per robot: an answer from outside the program | [`people`](crate::people), in [`InterveneSystems::Request`] | Perform, Teleoperate, Aggregate |
//! | [`Drawings`] | the robots drawn for the people who hold them | the environment, in [`InterveneSystems::Draw`] | [`InterveneSystems::Request`] |
//!
//! The distributions (latency, reset length, teleoperation quality) are drawn by the core as it
//! needs them, each from its own seeded stream; a fixed distribution draws nothing, so a model
//! that is not installed never moves another stream. A model that is installed sets its
//! resource's `modelled` flag: the trace then carries its field and the summary its time.
//!
//! [`AllocateSystems::Availability`]: crate::AllocateSystems::Availability
//! [`AllocateSystems::Assign`]: crate::AllocateSystems::Assign
//! [`InterveneSystems::Draw`]: crate::InterveneSystems::Draw
//! [`InterveneSystems::Request`]: crate::InterveneSystems::Request
//! [`InterveneSystems::Perform`]: crate::InterveneSystems::Perform
//! [`InterveneSystems::Teleoperate`]: crate::InterveneSystems::Teleoperate

use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{FleetConfig, Probability};
use crate::drawing::Drawing;
use crate::fleet::Batch;
use crate::rng::{self, FleetRng};
use crate::steps::Steps;

/// Per robot: whether the supervisors can reach it this step (all, without an outage model).
#[derive(Resource, Clone, Debug)]
pub struct Reachability {
    /// Per robot: reachable this step.
    pub reachable: Vec<bool>,
    /// An outage model writes it (the trace then says who is reachable).
    pub modelled: bool,
}

/// Per human: off duty this step, off shift or on a break (nobody, without a team whose
/// availability varies). A human off duty is away for the allocator.
#[derive(Resource, Clone, Debug)]
pub struct Duty {
    /// Per human: off duty this step.
    pub off_duty: Vec<bool>,
    /// Availability varies (the trace then says who is available).
    pub modelled: bool,
}

/// How well a human teleoperates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum Teleop {
    /// The supervisor's action.
    #[default]
    Perfect,
    /// The supervisor's action plus Gaussian noise of this standard deviation, as a fraction of
    /// half of each dimension's range (continuous actions only).
    Noise(f64),
    /// With this probability per step, a uniformly random action instead of the supervisor's.
    Mistakes(Probability),
}

impl Teleop {
    /// How far from the supervisor the human acts, for the skilled-first matching: σ for noise,
    /// p for mistakes, 0 when perfect.
    pub fn error(self) -> f64 {
        match self {
            Teleop::Perfect => 0.0,
            Teleop::Noise(sigma) => sigma,
            Teleop::Mistakes(p) => p.get(),
        }
    }
}

/// Each human's quality of teleoperation (all perfect by default), drawn from the stream
/// `"teleop-quality"`.
#[derive(Resource, Clone, Debug)]
pub struct TeleopQuality {
    /// Per human: how they teleoperate.
    pub by_human: Vec<Teleop>,
    /// The draws of noise and mistakes.
    pub rng: FleetRng,
}

impl TeleopQuality {
    /// Every one of `humans` perfect, drawing (if ever) from the run's `seed`.
    pub fn perfect(humans: usize, seed: u64) -> Self {
        Self { by_human: vec![Teleop::Perfect; humans], rng: rng::stream(seed, "teleop-quality") }
    }
}

/// Each robot's current reset length, and each human's distribution it is drawn from (t_R for
/// everyone by default), from the stream `"reset-time"`.
#[derive(Resource, Clone, Debug)]
pub struct ResetTimes {
    /// Per robot: the length of its current (or last) hard reset.
    pub length: Vec<u32>,
    /// Per human: the distribution of the resets they perform.
    pub by_human: Vec<Steps>,
    /// The draws.
    pub rng: FleetRng,
    /// Reset lengths vary (the trace then has each resetting robot's).
    pub modelled: bool,
}

impl ResetTimes {
    /// Every reset of the fleet lasting `config.hard_reset` steps.
    pub fn fixed(config: &FleetConfig, seed: u64) -> Self {
        Self {
            length: vec![config.hard_reset; config.robots],
            by_human: vec![Steps::Fixed(config.hard_reset); config.humans],
            rng: rng::stream(seed, "reset-time"),
            modelled: false,
        }
    }

    /// Draws robot `r`'s next reset length, as human `human` performs it.
    pub fn draw(&mut self, r: usize, human: usize) {
        self.length[r] = self.by_human[human].draw(&mut self.rng);
    }
}

/// Each robot's current switching latency, and the distribution it is drawn from (always 0 by
/// default), from the stream `"switch-latency"`.
#[derive(Resource, Clone, Debug)]
pub struct SwitchLatency {
    /// Per robot: the latency of the current assignment (0 without a human).
    pub latency: Vec<u32>,
    /// Per robot: its human is still taking over this step.
    pub switching: Vec<bool>,
    /// Human-steps spent taking over robots so far.
    pub switching_time: u64,
    /// The distribution of a new assignment's latency.
    pub steps: Steps,
    /// The draws.
    pub rng: FleetRng,
    /// Latencies are modelled (the trace then has each robot's).
    pub modelled: bool,
}

impl SwitchLatency {
    /// No latency for any of `robots`.
    pub fn none(robots: usize, seed: u64) -> Self {
        Self {
            latency: vec![0; robots],
            switching: vec![false; robots],
            switching_time: 0,
            steps: Steps::Fixed(0),
            rng: rng::stream(seed, "switch-latency"),
            modelled: false,
        }
    }

    /// Draws the latency of a new assignment to robot `r`.
    pub fn draw(&mut self, r: usize) -> u32 {
        let l = self.steps.draw(&mut self.rng);
        self.latency[r] = l;
        self.switching[r] = l > 0;
        l
    }

    /// Counts this step's switching into [`switching_time`](Self::switching_time).
    pub fn count(&mut self) {
        self.switching_time += self.switching.iter().filter(|s| **s).count() as u64;
    }
}

/// Per robot: what a human outside the program (a person at a seat) answered this step. Without
/// people nothing is ever answered from outside, and every human acts as π_H.
#[derive(Resource, Clone, Debug)]
pub struct HumanInput {
    /// Per robot: `actions` holds this step's action from outside.
    pub answered: Vec<bool>,
    /// Per robot: the action from outside, where `answered`.
    pub actions: Batch,
    /// Per robot: teleoperated from outside and not answered in time: the robot's own policy
    /// acted, and no pair joins D.
    pub unanswered: Vec<bool>,
    /// Per robot: its hard reset waits for a confirmation from outside (it does not progress).
    pub reset_waiting: Vec<bool>,
}

impl HumanInput {
    /// No answer for any of `robots`.
    pub fn none(robots: usize) -> Self {
        Self {
            answered: vec![false; robots],
            actions: Batch::zeros(robots, 0),
            unanswered: vec![false; robots],
            reset_waiting: vec![false; robots],
        }
    }
}

/// The robots drawn this step for the humans who look at them (people at seats): the
/// environment draws, in [`InterveneSystems::Draw`](crate::InterveneSystems::Draw), every robot
/// whose human is `wanted` ([`Drawable::draw`](crate::Drawable::draw)).
#[derive(Resource, Clone, Debug, Default)]
pub struct Drawings {
    /// Per human: their robot is drawn (empty: nobody's).
    pub wanted: Vec<bool>,
    /// Per robot: its drawing this step, for the robots of the humans who want one.
    pub robots: Vec<Option<Drawing>>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_reset_times_and_no_latency_draw_nothing() {
        let config = FleetConfig { robots: 3, humans: 2, min_teleop: 1, hard_reset: 4, steps: 1 };
        let mut resets = ResetTimes::fixed(&config, 9);
        let mut latency = SwitchLatency::none(3, 9);
        for r in 0..3 {
            resets.draw(r, r % 2);
            assert_eq!((resets.length[r], latency.draw(r)), (4, 0));
        }
        assert_eq!(resets.rng, rng::stream(9, "reset-time"));
        assert_eq!(latency.rng, rng::stream(9, "switch-latency"));
    }
}
