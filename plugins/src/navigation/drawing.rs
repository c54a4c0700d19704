//! How a person at a seat of `fleet serve` sees a robot of Navigation ([`Drawable::draw`]), and
//! the keys they teleoperate it with ([`Drawable::keys`]).

use super::*;

impl Drawable for Navigation {
    /// The map with its walls (each row's runs of obstacle cells), the goal cells and the robot.
    fn draw(&self, i: usize) -> Option<Drawing> {
        let (w, h) = self.map.size();
        let (w, h, cell) = (w as f32, h as f32, map::CELL as f32);
        let mut view =
            View::new("map", [0.0, w], [0.0, h]).rect([w / 2.0, h / 2.0], [w, h], 0.0, Role::Surface);
        for row in 0..self.map.rows() {
            let mut col = 0;
            while col < self.map.cols() {
                let start = col;
                while col < self.map.cols() && self.map.cell_is_obstacle(Cell { row, col }) {
                    col += 1;
                }
                if col > start {
                    let (x0, x1) = (start as f32 * cell, col as f32 * cell);
                    let y = (row as f32 + 0.5) * cell;
                    view = view.rect([(x0 + x1) / 2.0, y], [x1 - x0, cell], 0.0, Role::Constraint);
                } else {
                    col += 1;
                }
            }
        }
        for &goal in self.map.goals() {
            let (x, y) = Map::centre(goal);
            view = view.rect([x as f32, y as f32], [cell, cell], 0.0, Role::Goal);
        }
        let [x, y] = self.positions[i];
        Some(Drawing::from(view.circle([x as f32, y as f32], cell * 0.2, Role::Body)))
    }

    /// The arrow keys move the robot one unit (the largest action) along x or y.
    fn keys(&self) -> Vec<ActionKey> {
        vec![
            ActionKey::new("ArrowRight", "+x", vec![1.0, 0.0]),
            ActionKey::new("ArrowLeft", "−x", vec![-1.0, 0.0]),
            ActionKey::new("ArrowUp", "+y", vec![0.0, 1.0]),
            ActionKey::new("ArrowDown", "−y", vec![0.0, -1.0]),
        ]
    }
}
