//! The analytic supervisor π_H of block pushing.

use fleet_framework::rng::FleetRng;
use rand::Rng;

use super::{BlockSupervisorConfig, PUSHES};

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
#[derive(Clone, Debug)]
pub struct BlockPushSupervisor {
    config: BlockSupervisorConfig,
}

impl BlockPushSupervisor {
    /// A supervisor with `config`.
    pub fn new(config: BlockSupervisorConfig) -> Self {
        Self { config }
    }

    /// The push for a cube at `cube` and goal `goal`.
    pub fn choose(&self, cube: [f32; 2], goal: [f32; 2], rng: &mut FleetRng) -> usize {
        let best = push_toward(cube, goal);
        let p = self.config.multimodality.get();
        if p == 0.0 || !rng.random_bool(p) {
            return best;
        }
        let error = [goal[0] - cube[0], goal[1] - cube[1]];
        let good: Vec<usize> = (0..4)
            .filter(|&k| {
                let d = PUSHES[k];
                let along = d[0] * error[0] + d[1] * error[1];
                along > 0.0 && along.abs() > 1e-3
            })
            .collect();
        if good.is_empty() { best } else { good[rng.random_range(0..good.len())] }
    }
}
