//! The sanding task and a generator of its demonstrations.
//!
//! A workpiece is sanded in `passes` strokes along its length. In the first `variable_passes`
//! strokes a share of the length is painted, in randomly chosen sections; the later strokes are
//! painted throughout. Over paint the operator presses harder and moves slower; between strokes
//! the tool is off and travels slowly back to the start. A demonstration records, at the sample
//! rate, the position along the stroke, the force and the tool state (eq. 1).

use rand::Rng;
use rand::seq::index::sample;
use serde::{Deserialize, Serialize};

use super::CorrectiveError;

/// One sample of a demonstration: position along the pass (m), force (N), tool on (1) or off (0).
pub type State = [f64; 3];

/// Index of the position in a [`State`].
pub const POSITION: usize = 0;
/// Index of the force in a [`State`].
pub const FORCE: usize = 1;
/// Index of the tool state in a [`State`].
pub const TOOL: usize = 2;

/// What the tool is doing at a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// Sanding stroke number `k` (0-based).
    Pass(usize),
    /// Travelling back to the start between strokes, tool off.
    Transit,
}

/// The sanding task and how its demonstrations are generated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SandingTaskConfig {
    /// Demonstrations n_d.
    pub demonstrations: usize,
    /// Sanding strokes per workpiece.
    pub passes: usize,
    /// The first this many strokes are partly painted; the rest are painted throughout.
    pub variable_passes: usize,
    /// Share of the length painted in a variable stroke of a demonstration.
    pub painted_fraction: f64,
    /// Sections a stroke is divided into; paint covers whole sections.
    pub sections: usize,
    /// Length of a stroke (m).
    pub pass_length: f64,
    /// Samples per second; the sample period is the scheduler's time step Δt_s.
    pub sample_rate: f64,
    /// Speed over bare material (m/s).
    pub clean_speed: f64,
    /// Speed over paint (m/s).
    pub paint_speed: f64,
    /// Speed travelling between strokes (m/s).
    pub transit_speed: f64,
    /// Relative spread of the operator's speed per section, uniform in ±spread.
    pub speed_spread: f64,
    /// Relative spread of the travel speed per transit, uniform in ±spread.
    pub transit_spread: f64,
    /// Force over bare material (N).
    pub clean_force: f64,
    /// Force over paint (N).
    pub paint_force: f64,
    /// Standard deviation of the force per sample (N).
    pub force_noise: f64,
}

impl Default for SandingTaskConfig {
    fn default() -> Self {
        Self {
            demonstrations: 6,
            passes: 4,
            variable_passes: 3,
            painted_fraction: 0.5,
            sections: 10,
            pass_length: 0.5,
            sample_rate: 10.0,
            clean_speed: 0.05,
            paint_speed: 0.025,
            transit_speed: 0.028,
            speed_spread: 0.1,
            transit_spread: 0.3,
            clean_force: 5.0,
            paint_force: 20.0,
            force_noise: 0.5,
        }
    }
}

impl SandingTaskConfig {
    /// Checks the values; the error names the field.
    pub fn check(&self) -> Result<(), CorrectiveError> {
        let bad = |field: &str, message: &str| Err(CorrectiveError::invalid(field, message));
        if self.demonstrations < 2 {
            return bad("demonstrations", "at least 2 demonstrations are needed for a variance");
        }
        if self.passes == 0 {
            return bad("passes", "must be at least 1");
        }
        if self.variable_passes > self.passes {
            return bad("variable_passes", "must not exceed passes");
        }
        if !(0.0..=1.0).contains(&self.painted_fraction) {
            return bad("painted_fraction", "must be a probability in [0, 1]");
        }
        if self.sections == 0 {
            return bad("sections", "must be at least 1");
        }
        for (field, value) in [
            ("pass_length", self.pass_length),
            ("sample_rate", self.sample_rate),
            ("clean_speed", self.clean_speed),
            ("paint_speed", self.paint_speed),
            ("transit_speed", self.transit_speed),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return bad(field, "must be positive");
            }
        }
        for (field, value) in [("speed_spread", self.speed_spread), ("transit_spread", self.transit_spread)] {
            if !(0.0..0.9).contains(&value) {
                return bad(field, "must be in [0, 0.9)");
            }
        }
        for (field, value) in [
            ("clean_force", self.clean_force),
            ("paint_force", self.paint_force),
            ("force_noise", self.force_noise),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return bad(field, "must not be negative");
            }
        }
        let samples = self.pass_length / (self.clean_speed * (1.0 + self.speed_spread)) * self.sample_rate;
        if samples < 4.0 {
            return bad("sample_rate", "a stroke must span at least 4 samples");
        }
        Ok(())
    }

    /// The sample period Δt_s (s).
    pub fn sample_period(&self) -> f64 {
        1.0 / self.sample_rate
    }
}

/// Which sections of each stroke of one workpiece are painted.
#[derive(Clone, Debug, PartialEq)]
pub struct Workpiece {
    /// `painted[pass][section]`.
    pub painted: Vec<Vec<bool>>,
    /// The first this many strokes are the variable ones that need corrections over paint.
    pub variable_passes: usize,
    /// Length of a stroke (m).
    pub pass_length: f64,
}

impl Workpiece {
    /// A workpiece whose variable strokes have `fraction` of their sections painted, chosen at
    /// random, and whose other strokes are painted throughout.
    pub fn random(config: &SandingTaskConfig, fraction: f64, rng: &mut impl Rng) -> Self {
        let count = ((fraction * config.sections as f64).round() as usize).min(config.sections);
        let painted = (0..config.passes)
            .map(|pass| {
                if pass < config.variable_passes {
                    let mut cells = vec![false; config.sections];
                    for k in sample(rng, config.sections, count) {
                        cells[k] = true;
                    }
                    cells
                } else {
                    vec![true; config.sections]
                }
            })
            .collect();
        Self { painted, variable_passes: config.variable_passes, pass_length: config.pass_length }
    }

    /// Whether the stroke `pass` is painted at `position`.
    pub fn is_painted(&self, pass: usize, position: f64) -> bool {
        let cells = &self.painted[pass];
        let k = ((position / self.pass_length) * cells.len() as f64).floor();
        cells[(k.max(0.0) as usize).min(cells.len() - 1)]
    }

    /// Whether the nominal program needs the operator's correction there: over paint in a
    /// variable stroke (the fully painted strokes are sanded alike in every demonstration).
    pub fn needs_correction(&self, phase: Phase, position: f64) -> bool {
        match phase {
            Phase::Pass(pass) => pass < self.variable_passes && self.is_painted(pass, position),
            Phase::Transit => false,
        }
    }
}

/// One demonstration X_i ∈ R^{m×T_i}, with the phase of every sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Demonstration {
    /// The state at each sample.
    pub states: Vec<State>,
    /// What the tool is doing at each sample.
    pub phases: Vec<Phase>,
}

impl Demonstration {
    /// T_i, in samples.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether the demonstration has no samples.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

/// One demonstration of the operator sanding `workpiece`.
pub fn demonstrate(config: &SandingTaskConfig, workpiece: &Workpiece, rng: &mut impl Rng) -> Demonstration {
    let dt = config.sample_period();
    let length = config.pass_length;
    let mut states = Vec::new();
    let mut phases = Vec::new();
    let jitter = |rng: &mut dyn rand::RngCore, spread: f64| 1.0 + spread * (2.0 * rng.random::<f64>() - 1.0);
    for pass in 0..config.passes {
        let factors: Vec<f64> = (0..config.sections).map(|_| jitter(rng, config.speed_spread)).collect();
        let mut x = 0.0;
        while x < length {
            let painted = workpiece.is_painted(pass, x);
            let cell = (((x / length) * config.sections as f64) as usize).min(config.sections - 1);
            let (speed, force) = if painted {
                (config.paint_speed, config.paint_force)
            } else {
                (config.clean_speed, config.clean_force)
            };
            let noise: f64 = rng.sample(rand_distr::StandardNormal);
            states.push([x, (force + config.force_noise * noise).max(0.0), 1.0]);
            phases.push(Phase::Pass(pass));
            x += speed * factors[cell] * dt;
        }
        if pass + 1 < config.passes {
            let speed = config.transit_speed * jitter(rng, config.transit_spread);
            let mut x = length;
            while x > 0.0 {
                states.push([x, 0.0, 0.0]);
                phases.push(Phase::Transit);
                x -= speed * dt;
            }
        }
    }
    Demonstration { states, phases }
}

/// n_d demonstrations, each on a fresh workpiece painted as the config says.
pub fn demonstrations(config: &SandingTaskConfig, rng: &mut impl Rng) -> Vec<Demonstration> {
    (0..config.demonstrations)
        .map(|_| {
            let workpiece = Workpiece::random(config, config.painted_fraction, rng);
            demonstrate(config, &workpiece, rng)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng::stream;

    #[test]
    fn demonstrations_slow_down_and_press_harder_over_paint() {
        let config = SandingTaskConfig { speed_spread: 0.0, force_noise: 0.0, ..Default::default() };
        let mut rng = stream(1, "demo");
        let workpiece = Workpiece::random(&config, 0.5, &mut rng);
        for pass in 0..3 {
            assert_eq!(workpiece.painted[pass].iter().filter(|&&p| p).count(), 5);
        }
        assert!(workpiece.painted[3].iter().all(|&p| p));
        let demo = demonstrate(&config, &workpiece, &mut rng);
        let samples_in = |phase: Phase| demo.phases.iter().filter(|&&p| p == phase).count();
        // Half painted at half speed: 5 s + 10 s; fully painted: 20 s; at 10 samples per second.
        assert_eq!(samples_in(Phase::Pass(0)), 150);
        assert_eq!(samples_in(Phase::Pass(3)), 200);
        assert!(samples_in(Phase::Transit) > 3 * 100);
        for (state, phase) in demo.states.iter().zip(&demo.phases) {
            match *phase {
                Phase::Pass(k) => {
                    let expected = if workpiece.is_painted(k, state[POSITION]) { 20.0 } else { 5.0 };
                    assert_eq!(state[FORCE], expected);
                    assert_eq!(state[TOOL], 1.0);
                }
                Phase::Transit => assert_eq!((state[FORCE], state[TOOL]), (0.0, 0.0)),
            }
        }
    }

    #[test]
    fn six_demonstrations_of_different_lengths_by_default() {
        let config = SandingTaskConfig::default();
        config.check().expect("defaults are valid");
        let demos = demonstrations(&config, &mut stream(2, "demo"));
        assert_eq!(demos.len(), 6);
        let lengths: Vec<usize> = demos.iter().map(Demonstration::len).collect();
        assert!(lengths.windows(2).any(|w| w[0] != w[1]), "{lengths:?}");
    }

    #[test]
    fn bad_values_name_their_field() {
        let err = SandingTaskConfig { painted_fraction: 1.5, ..Default::default() }.check();
        assert!(err.expect_err("fraction").to_string().contains("painted_fraction"));
        let err = SandingTaskConfig { paint_speed: -1.0, ..Default::default() }.check();
        assert!(err.expect_err("speed").to_string().contains("paint_speed"));
    }
}
