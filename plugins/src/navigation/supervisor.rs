//! The analytic supervisor π_H of the navigation task.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use fleet_framework::prelude::*;

use super::Navigation;
use super::map::{Cell, Map};

/// How the supervisor chooses where to head.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum SupervisorRule {
    /// The public benchmark's rule for the default map: in column 1 above row 1 head for the
    /// centre of cell (1, 1); in row 1 left of column 18 head for the centre of (1, 18);
    /// otherwise head for the goal.
    #[default]
    PointBot,
    /// For any map: head for the centre of the next cell on a shortest 4-connected path of free
    /// cells to the nearest goal.
    ShortestPath,
}

impl SupervisorRule {
    /// Checks that the rule can steer on `map`.
    pub fn check(&self, map: &Map) -> Result<(), fleet_framework::ConfigError> {
        match self {
            SupervisorRule::PointBot if map.rows() < 2 || map.cols() < 19 => {
                Err(fleet_framework::ConfigError::new(
                    "",
                    format!(
                        "the PointBot rule steers through cells (1, 1) and (1, 18), outside this {} × {} map: use ShortestPath",
                        map.rows(),
                        map.cols()
                    ),
                ))
            }
            _ => Ok(()),
        }
    }
}

/// π_H for navigation: the action is the displacement to the current target, clipped to ±1 per
/// axis.
#[derive(Clone, Debug)]
pub struct NavigationSupervisor {
    rule: SupervisorRule,
    map: Map,
    goal: (f64, f64),
    /// Cells to the nearest goal, per cell (`u32::MAX` where unreachable); ShortestPath only.
    distance: Vec<u32>,
}

impl NavigationSupervisor {
    /// The supervisor for `map` with `rule`.
    pub fn new(map: &Map, rule: SupervisorRule) -> Self {
        let goal = Map::centre(map.goals()[0]);
        let distance = match rule {
            SupervisorRule::ShortestPath => distances_to_goal(map),
            SupervisorRule::PointBot => Vec::new(),
        };
        Self { rule, map: map.clone(), goal, distance }
    }

    /// Writes the action at position `p`.
    pub fn action_at(&self, p: [f64; 2], action: &mut [f32; 2]) {
        let target = match self.rule {
            SupervisorRule::PointBot => self.point_bot_target(p),
            SupervisorRule::ShortestPath => self.shortest_path_target(p),
        };
        for (k, a) in action.iter_mut().enumerate() {
            let t = if k == 0 { target.0 } else { target.1 };
            *a = (t - p[k]).clamp(-1.0, 1.0) as f32;
        }
    }

    fn point_bot_target(&self, p: [f64; 2]) -> (f64, f64) {
        match self.map.cell_of(p[0], p[1]) {
            Some(Cell { row, col: 1 }) if row > 1 => Map::centre(Cell { row: 1, col: 1 }),
            Some(Cell { row: 1, col }) if col < 18 => Map::centre(Cell { row: 1, col: 18 }),
            _ => self.goal,
        }
    }

    fn shortest_path_target(&self, p: [f64; 2]) -> (f64, f64) {
        let Some(cell) = self.map.cell_of(p[0], p[1]) else {
            return (p[0], p[1]);
        };
        let d = self.distance[cell.row * self.map.cols() + cell.col];
        if d == 0 || d == u32::MAX {
            return if d == 0 { Map::centre(cell) } else { (p[0], p[1]) };
        }
        neighbours(&self.map, cell)
            .filter(|n| self.distance[n.row * self.map.cols() + n.col] < d)
            .map(Map::centre)
            .next()
            .unwrap_or((p[0], p[1]))
    }
}

fn neighbours(map: &Map, c: Cell) -> impl Iterator<Item = Cell> + '_ {
    let (rows, cols) = (map.rows() as isize, map.cols() as isize);
    [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)].into_iter().filter_map(move |(dr, dc)| {
        let (r, k) = (c.row as isize + dr, c.col as isize + dc);
        (r >= 0 && k >= 0 && r < rows && k < cols).then_some(Cell { row: r as usize, col: k as usize })
    })
}

fn distances_to_goal(map: &Map) -> Vec<u32> {
    let mut distance = vec![u32::MAX; map.rows() * map.cols()];
    let mut queue = VecDeque::new();
    for &g in map.goals() {
        distance[g.row * map.cols() + g.col] = 0;
        queue.push_back(g);
    }
    while let Some(c) = queue.pop_front() {
        let d = distance[c.row * map.cols() + c.col];
        for n in neighbours(map, c) {
            let k = n.row * map.cols() + n.col;
            if !map.cell_is_obstacle(n) && distance[k] == u32::MAX {
                distance[k] = d + 1;
                queue.push_back(n);
            }
        }
    }
    distance
}

impl Supervisor<Navigation> for NavigationSupervisor {
    fn act(&mut self, env: &Navigation, i: usize, _rng: &mut FleetRng, action: &mut [f32]) {
        let mut a = [0.0f32; 2];
        self.action_at(env.position(i), &mut a);
        action.copy_from_slice(&a);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // nothing changes between calls
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn act(s: &NavigationSupervisor, p: [f64; 2]) -> [f32; 2] {
        let mut a = [0.0; 2];
        s.action_at(p, &mut a);
        a
    }

    #[test]
    fn point_bot_follows_the_corridor() {
        let s = NavigationSupervisor::new(&Map::default_map(), SupervisorRule::PointBot);
        assert_eq!(act(&s, [8.0, 60.0]), [-0.5, -1.0], "down column 1 towards (1, 1)");
        assert_eq!(act(&s, [20.0, 7.0]), [1.0, 0.5], "along row 1 towards (1, 18)");
        assert_eq!(act(&s, [92.0, 7.5]), [-1.0, 0.0], "from (1, 18) back to the goal");
        assert_eq!(act(&s, [92.0, 12.0]), [-1.0, -1.0], "outside both corridors: the goal");
    }

    #[test]
    fn shortest_path_works_on_any_map() {
        let map = Map::parse("#####\n#S  #\n### #\n#G  #\n#####").expect("valid");
        assert!(SupervisorRule::PointBot.check(&map).is_err());
        let s = NavigationSupervisor::new(&map, SupervisorRule::ShortestPath);
        let mut p = [7.5, 17.5];
        let mut reached = false;
        for _ in 0..40 {
            let a = act(&s, p);
            p = [p[0] + f64::from(a[0]), p[1] + f64::from(a[1])];
            assert!(!map.is_obstacle(p[0], p[1]), "walked into a wall at {p:?}");
            if map.is_goal(p[0], p[1]) {
                reached = true;
                break;
            }
        }
        assert!(reached);
    }
}
