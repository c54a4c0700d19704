//! The analytic supervisor π_H of block pushing.

use fleet_framework::rng::FleetRng;
use rand::Rng;

use fleet_framework::prelude::*;

use super::{BlockPush, BlockPushConfig, BlockSupervisorConfig, PUSHES};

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
///
/// On a table with walls it plans: the shortest way to the goal around the walls (and the disc)
/// on a grid of the table, and the push whose end lies nearest the goal along it; with
/// probability `multimodality`, any push that shortens the way.
#[derive(Clone, Debug)]
pub struct BlockPushSupervisor {
    config: BlockSupervisorConfig,
    /// The distance from the table's centre a cube's centre keeps (0: no disc).
    clearance: f32,
    /// How far one push is planned to move the cube.
    step: f32,
    /// The walls' planner, on a table with walls.
    planner: Option<Planner>,
}

/// The shortest way around walls on a grid over the allowed region of the table.
#[derive(Clone, Debug)]
struct Planner {
    /// The table, walls and cube.
    table: BlockPushConfig,
    /// Half-side of the region the grid covers (the allowed region).
    extent: f32,
    /// Grid cells per side.
    cells: usize,
    /// Which cells a cube's centre may be in.
    free: Vec<bool>,
}

/// Grid cell side, m.
const CELL: f32 = 0.02;

impl BlockPushSupervisor {
    /// A supervisor with `config` on a table without a keep-out disc.
    pub fn new(config: BlockSupervisorConfig) -> Self {
        Self { config, clearance: 0.0, step: 0.0, planner: None }
    }

    /// The supervisor of a table's configuration: its `supervisor` settings, and the clearance its
    /// keep-out disc needs (the disc, half a cube and a push's margin).
    pub fn for_table(table: &BlockPushConfig) -> Self {
        let clearance =
            if table.keep_out.get() > 0.0 { table.keep_out.get() + table.cube_size.get() } else { 0.0 };
        let mut supervisor = Self {
            config: table.supervisor.clone(),
            clearance,
            step: table.push_distance.get(),
            planner: None,
        };
        if !table.walls.is_empty() {
            let extent = table.table.get() / 2.0 - table.edge_band.get();
            let cells = (2.0 * extent / CELL).ceil() as usize;
            let mut planner = Planner { table: table.clone(), extent, cells, free: Vec::new() };
            planner.free = (0..cells * cells)
                .map(|c| {
                    let p = planner.centre(c);
                    let inside = p[0].abs() < extent - CELL / 2.0 && p[1].abs() < extent - CELL / 2.0;
                    inside && !supervisor.too_close(p) && planner.clear(p)
                })
                .collect();
            supervisor.planner = Some(planner);
        }
        supervisor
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
        if let Some(planner) = &self.planner {
            return self.choose_planned(planner, cube, goal, rng);
        }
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

    /// The push whose end lies nearest the goal along the way around the walls, as
    /// [`BlockPushSupervisor::choose`] on a table with walls; `None` of randomness: the best push.
    pub fn best(&self, cube: [f32; 2], goal: [f32; 2]) -> usize {
        match &self.planner {
            Some(planner) => {
                let values = self.push_values(planner, &planner.distances(goal), cube);
                argmin(&values).unwrap_or_else(|| push_toward(cube, goal))
            }
            None => push_toward(cube, goal),
        }
    }

    fn choose_planned(&self, planner: &Planner, cube: [f32; 2], goal: [f32; 2], rng: &mut FleetRng) -> usize {
        let field = planner.distances(goal);
        let values = self.push_values(planner, &field, cube);
        let Some(best) = argmin(&values) else { return push_toward(cube, goal) };
        let p = self.config.multimodality.get();
        if p == 0.0 || !rng.random_bool(p) {
            return best;
        }
        let here = planner.value(&field, cube);
        let good: Vec<usize> = (0..4).filter(|&k| values[k] < here - 1e-3).collect();
        if good.is_empty() { best } else { good[rng.random_range(0..good.len())] }
    }

    /// Each push's value: the way left to the goal from where it would leave the cube (a push
    /// towards a wall stalls at it), infinite for an end the cube may not be at.
    fn push_values(&self, planner: &Planner, field: &[f32], cube: [f32; 2]) -> [f32; 4] {
        std::array::from_fn(|k| {
            let d = PUSHES[k];
            let free = planner.table.free_travel(cube, d).min(self.step);
            let end = [cube[0] + d[0] * free, cube[1] + d[1] * free];
            if self.too_close(end) { f32::INFINITY } else { planner.value(field, end) }
        })
    }
}

/// The index of the smallest finite value (the first of equals).
fn argmin(values: &[f32; 4]) -> Option<usize> {
    (0..4).filter(|&k| values[k].is_finite()).min_by(|&a, &b| values[a].total_cmp(&values[b]))
}

impl Planner {
    fn centre(&self, cell: usize) -> [f32; 2] {
        let (row, col) = (cell / self.cells, cell % self.cells);
        [-self.extent + (col as f32 + 0.5) * CELL, -self.extent + (row as f32 + 0.5) * CELL]
    }

    fn cell(&self, p: [f32; 2]) -> usize {
        let index = |v: f32| (((v + self.extent) / CELL).floor().max(0.0) as usize).min(self.cells - 1);
        index(p[1]) * self.cells + index(p[0])
    }

    fn clear(&self, p: [f32; 2]) -> bool {
        self.table.free_of_walls(p)
    }

    /// The length of the shortest way from every cell to `goal`'s cell through free cells (eight
    /// neighbours, no corner cut past a wall), infinite where there is none.
    fn distances(&self, goal: [f32; 2]) -> Vec<f32> {
        let n = self.cells;
        let mut field = vec![f32::INFINITY; n * n];
        let start = self.cell(goal);
        field[start] = 0.0;
        let mut heap = std::collections::BinaryHeap::new();
        heap.push(Visit(0.0, start));
        while let Some(Visit(d, c)) = heap.pop() {
            if d > field[c] {
                continue;
            }
            let (row, col) = ((c / n) as isize, (c % n) as isize);
            for (dr, dc) in [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)] {
                let (r, q) = (row + dr, col + dc);
                if r < 0 || q < 0 || r >= n as isize || q >= n as isize {
                    continue;
                }
                let next = r as usize * n + q as usize;
                if !self.free[next] {
                    continue;
                }
                let diagonal = dr != 0 && dc != 0;
                if diagonal
                    && !(self.free[(row + dr) as usize * n + col as usize]
                        && self.free[row as usize * n + (col + dc) as usize])
                {
                    continue;
                }
                let nd = d + if diagonal { CELL * std::f32::consts::SQRT_2 } else { CELL };
                if nd < field[next] {
                    field[next] = nd;
                    heap.push(Visit(nd, next));
                }
            }
        }
        field
    }

    /// The way left from `p`: its cell's distance plus the way to the cell's centre.
    fn value(&self, field: &[f32], p: [f32; 2]) -> f32 {
        let c = self.cell(p);
        if !self.free[c] && !self.clear(p) {
            return f32::INFINITY;
        }
        let centre = self.centre(c);
        field[c] + ((p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2)).sqrt()
    }
}

/// A cell to visit at a distance, nearest first.
#[derive(PartialEq)]
struct Visit(f32, usize);

impl Eq for Visit {}

impl Ord for Visit {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        other.0.total_cmp(&self.0).then_with(|| other.1.cmp(&self.1))
    }
}

impl PartialOrd for Visit {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Supervisor<BlockPush> for BlockPushSupervisor {
    fn act(&mut self, env: &BlockPush, i: usize, rng: &mut FleetRng, action: &mut [f32]) {
        action[0] = self.choose(env.cube(i), env.goal(i), rng) as f32;
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // nothing changes between calls
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}
