//! Paint removal: the simulation's own measure of how well a workpiece was sanded.
//!
//! The paper measured paint removal by imaging the workpieces after its pilot study; the
//! simulation measures it from what the tool did. Each tick the tool, where it is on and in a
//! stroke, abrades the section under it by force × Δt_s (N·s). A painted section is clean once it
//! has received what the demonstrator gives one: the paint force for the time the paint speed
//! takes to cross it. The nominal program, which sands every variable stroke alike, presses too
//! lightly and moves too fast over the paint of a variable stroke; an operator's correction
//! there (u > 0) presses harder and moves slower, and removes more.

use bevy_ecs::prelude::*;

use crate::demonstrations::{SandingTaskConfig, Workpiece};

/// The abrasion each section of a workpiece has received this round, `abrasion[pass][section]`
/// in N·s.
#[derive(Component, Clone, Debug, Default, PartialEq)]
pub struct Sanded {
    /// Abrasion per stroke and section.
    pub abrasion: Vec<Vec<f64>>,
    /// The force's deviation from the demonstrator's, summed over the ticks pressed (N).
    pub force_deviation: f64,
    /// Ticks the tool pressed on a stroke.
    pub pressed: usize,
}

impl Sanded {
    /// Nothing sanded yet on a workpiece of `task`.
    pub fn new(task: &SandingTaskConfig) -> Self {
        Self { abrasion: vec![vec![0.0; task.sections]; task.passes], force_deviation: 0.0, pressed: 0 }
    }

    /// Adds `force` (N) for `seconds` at `position` (m) along stroke `pass`.
    pub fn add(&mut self, task: &SandingTaskConfig, pass: usize, position: f64, force: f64, seconds: f64) {
        let Some(cells) = self.abrasion.get_mut(pass) else { return };
        let k = ((position / task.pass_length) * cells.len() as f64).floor();
        let k = (k.max(0.0) as usize).min(cells.len().saturating_sub(1));
        if let Some(cell) = cells.get_mut(k) {
            *cell += force.max(0.0) * seconds;
        }
    }

    /// The share of the paint removed from section `section` of stroke `pass`, in [0, 1].
    pub fn removed(&self, task: &SandingTaskConfig, pass: usize, section: usize) -> f64 {
        (self.abrasion[pass][section] / clean_abrasion(task)).min(1.0)
    }

    /// The paint removed from `workpiece`: the removed share of each painted section, averaged
    /// over its painted sections (1 for a workpiece without paint).
    pub fn paint_removed(&self, task: &SandingTaskConfig, workpiece: &Workpiece) -> f64 {
        let (mut sum, mut painted) = (0.0, 0usize);
        for (pass, cells) in workpiece.painted.iter().enumerate() {
            for (section, _) in cells.iter().enumerate().filter(|(_, p)| **p) {
                sum += self.removed(task, pass, section);
                painted += 1;
            }
        }
        if painted == 0 { 1.0 } else { sum / painted as f64 }
    }

    /// The tool pressed with `force` (N) for `seconds` at `position` (m) along stroke `pass` of
    /// `workpiece`: the abrasion ([`Self::add`]) and the force's deviation from the
    /// demonstrator's there ([`Self::force_error`]).
    pub fn press(
        &mut self,
        task: &SandingTaskConfig,
        workpiece: &Workpiece,
        pass: usize,
        position: f64,
        force: f64,
        seconds: f64,
    ) {
        self.add(task, pass, position, force, seconds);
        let wanted = demonstrated_force(task, workpiece.is_painted(pass, position));
        self.force_deviation += (force.max(0.0) - wanted).abs();
        self.pressed += 1;
    }

    /// The mean deviation of the tool's force from the demonstrator's at the same place
    /// ([`demonstrated_force`]), over the ticks the tool pressed on a stroke (N; 0 before it
    /// has). Pressing too lightly over paint and too hard on a clean surface both count: the
    /// operator's corrections move it both ways, where paint removed sees only the first and
    /// saturates once a section is clean.
    pub fn force_error(&self) -> f64 {
        if self.pressed == 0 { 0.0 } else { self.force_deviation / self.pressed as f64 }
    }
}

/// The abrasion that cleans a painted section: the demonstrator's paint force for the time the
/// paint speed takes to cross it (N·s).
pub fn clean_abrasion(task: &SandingTaskConfig) -> f64 {
    task.paint_force * (task.pass_length / task.sections as f64) / task.paint_speed
}

/// The force the demonstrator applies at a place (N): the paint force over paint, the clean
/// force elsewhere.
pub fn demonstrated_force(task: &SandingTaskConfig, painted: bool) -> f64 {
    if painted { task.paint_force } else { task.clean_force }
}

/// The mean force error ([`Sanded::force_error`]) over the robots' workpieces this round.
pub fn round_force_error<'a>(robots: impl Iterator<Item = (&'a Sanded, &'a Workpiece)>) -> f64 {
    let (sum, n) = robots.fold((0.0, 0usize), |(s, n), (sanded, _)| (s + sanded.force_error(), n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// The mean paint removed over the robots' workpieces this round.
pub fn round_paint_removed<'a>(
    task: &SandingTaskConfig,
    robots: impl Iterator<Item = (&'a Sanded, &'a Workpiece)>,
) -> f64 {
    let (sum, n) =
        robots.fold((0.0, 0usize), |(s, n), (sanded, w)| (s + sanded.paint_removed(task, w), n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demonstrations::{FORCE, POSITION, Phase, TOOL, demonstrate, demonstrations};
    use crate::warping::{TaskModel, WarpWeights};
    use fleet_framework::rng::stream;

    fn task() -> SandingTaskConfig {
        SandingTaskConfig { sample_rate: 4.0, ..Default::default() }
    }

    /// Sands `workpiece` with the behaviour `states` (position, force, tool) and `phases`,
    /// one sample per tick.
    fn sand_with(task: &SandingTaskConfig, states: &[[f64; 3]], phases: &[Phase]) -> Sanded {
        let mut sanded = Sanded::new(task);
        for (s, phase) in states.iter().zip(phases) {
            if let (Phase::Pass(p), true) = (phase, s[TOOL] > 0.5) {
                sanded.add(task, *p, s[POSITION], s[FORCE], task.sample_period());
            }
        }
        sanded
    }

    #[test]
    fn the_demonstrator_cleans_the_paint_and_the_nominal_program_leaves_some() {
        let task = task();
        let mut rng = stream(5, "paint");
        let workpiece = Workpiece::random(&task, 0.5, &mut rng);
        let demo = demonstrate(&task, &workpiece, &mut rng);
        let by_demonstrator = sand_with(&task, &demo.states, &demo.phases).paint_removed(&task, &workpiece);
        // The demonstrator's own speed varies by ±10% per section and its force by noise.
        assert!(by_demonstrator > 0.9, "the demonstrator removed {by_demonstrator}");

        let demos = demonstrations(&task, &mut stream(5, "demos"));
        let model = TaskModel::learn(&demos, &WarpWeights::default(), 2, 2.0);
        let nominal = sand_with(&task, &model.mean, &model.phases);
        let nominal_removed = nominal.paint_removed(&task, &workpiece);
        assert!(nominal_removed < by_demonstrator - 0.05, "nominal {nominal_removed} vs {by_demonstrator}");
        // The stroke painted throughout is sanded alike in every demonstration: the program cleans it.
        let full = task.passes - 1;
        let full_removed: f64 =
            (0..task.sections).map(|s| nominal.removed(&task, full, s)).sum::<f64>() / task.sections as f64;
        assert!(full_removed > 0.9, "the fully painted stroke: {full_removed}");

        // Pressing harder along the correction's direction removes more.
        let corrected: Vec<[f64; 3]> = (0..model.len())
            .map(|k| {
                let c = model.command(k, 1.0);
                [c[0], c[1], c[2]]
            })
            .collect();
        let corrected_removed = sand_with(&task, &corrected, &model.phases).paint_removed(&task, &workpiece);
        assert!(corrected_removed > nominal_removed, "corrected {corrected_removed} vs {nominal_removed}");

        // The force error: the demonstrator's own is its noise; the program's is larger;
        // pressing harder only over the paint of the variable strokes (what a good operator
        // does) brings it down, and pressing harder everywhere (a careless one) up.
        let error_of = |states: &[[f64; 3]], phases: &[Phase]| {
            let mut sanded = Sanded::new(&task);
            for (s, phase) in states.iter().zip(phases) {
                if let (Phase::Pass(p), true) = (phase, s[TOOL] > 0.5) {
                    sanded.press(&task, &workpiece, *p, s[POSITION], s[FORCE], task.sample_period());
                }
            }
            sanded.force_error()
        };
        let demo_error = error_of(&demo.states, &demo.phases);
        let nominal_error = error_of(&model.mean, &model.phases);
        let everywhere_error = error_of(&corrected, &model.phases);
        let targeted: Vec<[f64; 3]> = (0..model.len())
            .map(|k| {
                let u =
                    if workpiece.needs_correction(model.phases[k], model.positions[k]) { 1.0 } else { 0.0 };
                let c = model.command(k, u);
                [c[0], c[1], c[2]]
            })
            .collect();
        let targeted_error = error_of(&targeted, &model.phases);
        assert!(demo_error < task.force_noise, "the demonstrator's error {demo_error}");
        assert!(nominal_error > demo_error + 1.0, "nominal {nominal_error} vs {demo_error}");
        assert!(targeted_error < nominal_error, "targeted {targeted_error} vs nominal {nominal_error}");
        assert!(everywhere_error > nominal_error, "everywhere {everywhere_error} vs nominal {nominal_error}");
    }

    #[test]
    fn removal_saturates_and_a_bare_workpiece_counts_as_clean() {
        let task = task();
        let mut sanded = Sanded::new(&task);
        let section = task.pass_length / task.sections as f64;
        sanded.add(&task, 0, 0.5 * section, task.paint_force, 0.5 * section / task.paint_speed);
        assert!((sanded.removed(&task, 0, 0) - 0.5).abs() < 1e-12);
        sanded.add(&task, 0, 0.5 * section, task.paint_force, section / task.paint_speed);
        assert_eq!(sanded.removed(&task, 0, 0), 1.0);
        assert_eq!(sanded.removed(&task, 0, 1), 0.0);
        let bare = Workpiece {
            painted: vec![vec![false; task.sections]; task.passes],
            ..Workpiece::random(&task, 0.0, &mut stream(1, "w"))
        };
        assert_eq!(sanded.paint_removed(&task, &bare), 1.0);
    }
}
