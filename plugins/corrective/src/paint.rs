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

use crate::demonstrations::{FORCE, POSITION, Phase, SandingTaskConfig, TOOL, Workpiece};
use crate::ticks::{
    ActiveSchedule, ConfidenceState, CorrectiveModel, ExecutionRecord, Progress, SandingTask,
};
use crate::ticks::{CurrentWorkpiece, ScheduledRobot};

/// The abrasion each section of a workpiece has received this round, `abrasion[pass][section]`
/// in N·s.
#[derive(Component, Clone, Debug, Default, PartialEq)]
pub struct Sanded {
    /// Abrasion per stroke and section.
    pub abrasion: Vec<Vec<f64>>,
}

impl Sanded {
    /// Nothing sanded yet on a workpiece of `task`.
    pub fn new(task: &SandingTaskConfig) -> Self {
        Self { abrasion: vec![vec![0.0; task.sections]; task.passes] }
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
}

/// The abrasion that cleans a painted section: the demonstrator's paint force for the time the
/// paint speed takes to cross it (N·s).
pub fn clean_abrasion(task: &SandingTaskConfig) -> f64 {
    task.paint_force * (task.pass_length / task.sections as f64) / task.paint_speed
}

/// Advance, before the robots move: each running robot's tool abrades the section under it.
pub fn sand(
    model: Res<CorrectiveModel>,
    state: Res<ConfidenceState>,
    active: Res<ActiveSchedule>,
    task: Res<SandingTask>,
    mut robots: Query<(&ScheduledRobot, &Progress, &ExecutionRecord, &mut Sanded)>,
) {
    let Some(schedule) = active.schedule.as_ref() else { return };
    let plans = schedule.plans(&model.0, &state.conf);
    let seconds = task.task.sample_period();
    for (robot, progress, record, mut sanded) in &mut robots {
        if !progress.running {
            continue;
        }
        let Some(k) = plans[robot.index].sample(progress.time) else { continue };
        let (Phase::Pass(pass), Some(executed)) = (model.0.phases[k], record.executed.get(k)) else {
            continue;
        };
        if executed[TOOL] > 0.5 {
            sanded.add(&task.task, pass, executed[POSITION], executed[FORCE], seconds);
        }
    }
}

/// The mean paint removed over the robots' workpieces this round.
pub fn round_paint_removed<'a>(
    task: &SandingTaskConfig,
    robots: impl Iterator<Item = (&'a Sanded, &'a CurrentWorkpiece)>,
) -> f64 {
    let (sum, n) =
        robots.fold((0.0, 0usize), |(s, n), (sanded, w)| (s + sanded.paint_removed(task, &w.0), n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demonstrations::{demonstrate, demonstrations};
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
