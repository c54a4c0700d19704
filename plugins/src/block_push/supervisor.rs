//! The analytic supervisor π_H of block pushing.

use fleet_framework::rng::FleetRng;
use rand::Rng;

use super::{BlockPushConfig, BlockSupervisorConfig, PUSHES};

/// The push along the axis with the larger error, towards the goal (ties go to x).
pub fn push_toward(cube: [f32; 2], goal: [f32; 2]) -> usize {
    let (ex, ez) = (goal[0] - cube[0], goal[1] - cube[1]);
    if ex.abs() >= ez.abs() {
        if ex >= 0.0 { 0 } else { 1 }
    } else if ez >= 0.0 {
        2
    } else {
        3
    }
}

/// π_H for block pushing: the push along the axis with the larger error; with probability
/// `multimodality`, a uniform choice among the pushes that reduce the error on their axis (the
/// equally reasonable choices different people make).
///
/// Around a keep-out disc at the table's centre it pushes towards a waypoint beside the disc
/// whenever the straight way to the goal passes too close to it, and never makes a push whose
/// planned end lies too close.
#[derive(Clone, Debug)]
pub struct BlockPushSupervisor {
    config: BlockSupervisorConfig,
    /// The distance from the table's centre a cube's centre keeps (0: no disc).
    clearance: f32,
    /// How far one push is planned to move the cube.
    step: f32,
}

impl BlockPushSupervisor {
    /// A supervisor with `config` on a table without a keep-out disc.
    pub fn new(config: BlockSupervisorConfig) -> Self {
        Self { config, clearance: 0.0, step: 0.0 }
    }

    /// The supervisor of a table's configuration: its `supervisor` settings, and the clearance its
    /// keep-out disc needs (the disc, half a cube and a push's margin).
    pub fn for_table(table: &BlockPushConfig) -> Self {
        let clearance = if table.keep_out > 0.0 { table.keep_out + table.cube_size } else { 0.0 };
        Self { config: table.supervisor.clone(), clearance, step: table.push_distance }
    }

    fn too_close(&self, p: [f32; 2]) -> bool {
        self.clearance > 0.0 && p[0] * p[0] + p[1] * p[1] < self.clearance * self.clearance
    }

    /// Where to head for: the goal, or a waypoint beside the disc when the segment from the cube
    /// to the goal passes within the clearance of the centre.
    fn target(&self, cube: [f32; 2], goal: [f32; 2]) -> [f32; 2] {
        if self.clearance == 0.0 {
            return goal;
        }
        let d = [goal[0] - cube[0], goal[1] - cube[1]];
        let len2 = d[0] * d[0] + d[1] * d[1];
        if len2 < 1e-12 {
            return goal;
        }
        // The point of the segment nearest the centre.
        let s = (-(cube[0] * d[0] + cube[1] * d[1]) / len2).clamp(0.0, 1.0);
        let near = [cube[0] + s * d[0], cube[1] + s * d[1]];
        let r = (near[0] * near[0] + near[1] * near[1]).sqrt();
        let margin = self.clearance + 2.0 * self.step;
        if r >= margin || s <= 0.0 {
            return goal;
        }
        // Beside the disc, on the side of the nearest point (or of the cube's left, when the
        // segment runs through the centre), by the clearance and two pushes.
        let side = if r > 1e-6 {
            [near[0] / r, near[1] / r]
        } else {
            let l = len2.sqrt();
            [-d[1] / l, d[0] / l]
        };
        [side[0] * margin, side[1] * margin]
    }

    /// The push for a cube at `cube` and goal `goal`.
    pub fn choose(&self, cube: [f32; 2], goal: [f32; 2], rng: &mut FleetRng) -> usize {
        let target = self.target(cube, goal);
        let planned = |k: usize| [cube[0] + PUSHES[k][0] * self.step, cube[1] + PUSHES[k][1] * self.step];
        let mut best = push_toward(cube, target);
        if self.too_close(planned(best)) {
            // The safe push that ends nearest the target, or else straight away from the centre.
            let away = if cube[0].abs() >= cube[1].abs() {
                if cube[0] >= 0.0 { 0 } else { 1 }
            } else if cube[1] >= 0.0 {
                2
            } else {
                3
            };
            let gap = |k: usize| {
                let q = planned(k);
                (q[0] - target[0]).powi(2) + (q[1] - target[1]).powi(2)
            };
            best = (0..4)
                .filter(|&k| !self.too_close(planned(k)))
                .min_by(|&a, &b| gap(a).total_cmp(&gap(b)))
                .unwrap_or(away);
        }
        let p = self.config.multimodality.get();
        if p == 0.0 || !rng.random_bool(p) {
            return best;
        }
        let error = [target[0] - cube[0], target[1] - cube[1]];
        let good: Vec<usize> = (0..4)
            .filter(|&k| {
                let d = PUSHES[k];
                let along = d[0] * error[0] + d[1] * error[1];
                along > 0.0 && along.abs() > 1e-3 && !self.too_close(planned(k))
            })
            .collect();
        if good.is_empty() { best } else { good[rng.random_range(0..good.len())] }
    }
}
